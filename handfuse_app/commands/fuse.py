"""`handfuse-capture fuse`: fuse a recording into trajectory.csv."""

HELP = "fuse a recording (IMU + Kinect) into a trajectory CSV"


def add_arguments(parser) -> None:
    from handfuse_app.inputs import add_input_arguments

    add_input_arguments(parser)
    parser.add_argument("--out", type="path", required=True, metavar="trajectory.csv",
                        help="where to write the fused trajectory (not overwritten unless "
                             "--force)")
    parser.add_argument("--force", action="store_true", help="overwrite --out if it exists")


def run(args) -> int:
    from pathlib import Path

    from handfuse_app.inputs import fuse_from_args
    from handfuse_app.outputs import check_output, input_files, write_trajectory_output
    from handfuse_app.report import summary_line

    out = Path(args.out)

    def check_out():
        check_output("--out", out, force=args.force, inputs=input_files(args),
                     holds=("CSV",))

    result = fuse_from_args(args, check_outputs=check_out)
    write_trajectory_output(out, result, command="fuse")
    print(f"wrote {out} ({len(result.trajectory)} rows); {summary_line(result)}")
    return 0
