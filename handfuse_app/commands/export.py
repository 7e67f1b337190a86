"""`handfuse-capture export`: fused strokes as a handwriting page (PNG, SVG, InkML) and CSV."""

from __future__ import annotations

HELP = "export fused strokes as a handwriting page (PNG, SVG, InkML) and/or trajectory CSV"

_OUTPUT_FLAGS = {"png": "--png", "svg": "--svg", "inkml": "--inkml", "csv": "--csv",
                 "page_csv": "--page-csv"}
_SUFFIXES = {"png": (".png",), "svg": (".svg",), "inkml": (".inkml", ".xml"), "csv": (".csv",),
             "page_csv": (".csv",)}
# --batch --jobs: a bound beyond which a value is a typo, and the most workers per core
# that still help (each is a forked process holding a session of its own)
MAX_JOBS = 1024
JOBS_PER_CORE = 4


def add_arguments(parser) -> None:
    from handfuse_app.inputs import add_input_arguments

    add_input_arguments(parser)
    out = parser.add_argument_group("outputs (at least one; never overwritten without --force)")
    out.add_argument("--png", type="path",
                     metavar="PAGE.png", help="raster page (OpenCV, anti-aliased)")
    out.add_argument("--svg", type="path", metavar="PAGE.svg", help="vector page in millimetres")
    out.add_argument("--inkml", type="path",
                     metavar="PAGE.inkml", help="W3C InkML traces (mm and seconds)")
    out.add_argument("--csv", type="path", metavar="trajectory.csv", help="the fused trajectory")
    out.add_argument("--page-csv", type="path", metavar="page_track.csv",
                     help="the track the page is drawn from, as a trajectory CSV: with --mode "
                          "live the live filter's inputs smoothed over the whole run (the "
                          "causal rows are --csv), offline the same as --csv; evaluate "
                          "scores either")
    out.add_argument("--force", action="store_true", help="overwrite outputs that exist")
    page = parser.add_argument_group("page")
    page.add_argument("--page", choices=("letter", "a4"), default="letter",
                      help="paper size (default: %(default)s)")
    page.add_argument("--dpi", type=float, default=150.0, metavar="N",
                      help="PNG resolution (default: %(default)g)")
    page.add_argument("--fit", action="store_true",
                      help="scale the strokes to fill the page (default: true physical scale)")
    page.add_argument("--margin-mm", type=float, default=None, metavar="MM",
                      help="with --fit: the margin left around the fitted strokes "
                           "(default: 10)")
    page.add_argument("--ink-width-mm", type=float, default=0.6, metavar="MM",
                      help="pen width (default: %(default)g)")
    page.add_argument("--orientation", choices=("auto", "portrait", "landscape"),
                      default="auto", help="page orientation (default: %(default)s)")
    strokes = parser.add_argument_group("strokes")
    strokes.add_argument("--plane", choices=("fit", "x", "y", "z"), default=None,
                         help="writing plane: default the pipeline's (the default pipeline "
                              "fits it, the thesis uses xz); fit: fit it to the fused track; "
                              "x/y/z: the plane normal to that Kinect axis (y = xz plane)")
    strokes.add_argument("--all-points", action="store_true",
                         help="draw the whole track, ignoring the pen state")
    batch = parser.add_argument_group("batch")
    batch.add_argument("--batch", nargs="+", metavar="DIR_OR_GLOB",
                       help="export many sessions: session directories, .xdf files, UTD-MHAD "
                            "*_inertial.mat files, directories of them, or quoted globs")
    batch.add_argument("--out-dir", type="path",
                       metavar="D", help="with --batch: where <name>.png etc. go")
    batch.add_argument("--formats", default=None, metavar="LIST",
                       help="with --batch: comma-separated of png,svg,inkml,csv,page_csv "
                            "(<name>.page.csv: as --page-csv) (default: png,svg)")
    batch.add_argument("--summary", type="path", default=None, metavar="SUMMARY.csv",
                       help="with --batch: a table of the sessions, one row each (source, "
                            "outputs, truth, calibration, the numbers of export's summary "
                            "line, warnings or the error), as CSV")
    batch.add_argument("--jobs", type=int, default=None, metavar="N",
                       help=f"with --batch: worker processes, 1 to {MAX_JOBS} (default: all "
                            f"cores); never more than the sessions, nor than "
                            f"{JOBS_PER_CORE} per core (a note says so)")


def _options(args):
    from handfuse_app.batch import ExportOptions
    from handfuse_app.render import PageSpec

    from handfuse_app.errors import UsageError

    if args.margin_mm is not None and not args.fit:
        raise UsageError("--margin-mm: only used with --fit (at true scale the strokes are "
                         "centred on the page as they are)")
    margin = {} if args.margin_mm is None else {"margin_mm": args.margin_mm}
    spec = PageSpec(page=args.page, dpi=args.dpi, fit=args.fit, ink_width_mm=args.ink_width_mm,
                    orientation=args.orientation, **margin)
    return ExportOptions(spec=spec, plane=args.plane, all_points=args.all_points,
                         pipeline=args.pipeline, mode=args.mode, profile=args.profile,
                         profiles_dir=args.profiles_dir)


def _check_outputs(outputs: dict, force: bool, inputs: set) -> None:
    """Refuse to overwrite, and catch a bad directory before the (slower) fusion."""
    from pathlib import Path

    from handfuse_app.errors import UsageError
    from handfuse_app.outputs import check_output

    seen = {}
    for fmt, name in outputs.items():
        flag, path = _OUTPUT_FLAGS[fmt], Path(name)
        key = str(path.resolve())
        if key in seen:
            raise UsageError(f"{flag} {path}: the same file as {seen[key]}")
        seen[key] = flag
        check_output(flag, path, force=force, inputs=inputs,
                     holds=(_SUFFIXES[fmt][0].lstrip(".").upper(), _SUFFIXES[fmt]))


def _describe(fmt: str, path: str, report, spec) -> str:
    from handfuse_app.report import count

    lay = report.layout
    if fmt in ("csv", "page_csv") or lay is None:
        return f"wrote {path}"
    scale = "fitted" if spec.fit else "true scale"
    size = ""
    if fmt == "png":
        w, h = lay.size_px(spec.dpi)
        size = f", {w} x {h} px at {spec.dpi:g} dpi"
    return (f"wrote {path} ({lay.page} {lay.orientation}{size}, "
            f"{count(report.n_strokes, 'stroke')}, "
            f"{scale})")


def _run_single(args, options) -> int:
    import sys

    from handfuse_app.batch import export_result
    from handfuse_app.errors import UsageError
    from handfuse_app.inputs import fuse_from_args
    from handfuse_app.report import summary_line

    outputs = {fmt: getattr(args, fmt) for fmt in _OUTPUT_FLAGS if getattr(args, fmt)}
    # before 'no output': --out-dir is one
    for flag in ("out_dir", "jobs", "formats", "summary"):
        if getattr(args, flag) is not None:
            raise UsageError(f"--{flag.replace('_', '-')}: only used with --batch")
    if not outputs:
        raise UsageError("no output: give at least one of --png, --svg, --inkml, --csv, "
                         "--page-csv")
    from handfuse_app.outputs import input_files

    result = fuse_from_args(args, check_outputs=lambda: _check_outputs(
        outputs, args.force, input_files(args)))
    report = export_result(result, outputs, options)
    for warning in report.warnings:
        sys.stderr.write(f"warning: {warning}\n")
    for fmt, path in report.written:
        print(_describe(fmt, path, report, options.spec))
    print(summary_line(result, report.page_pen_share))
    return 0


def _run_batch(args, options) -> int:
    import os
    import sys
    from pathlib import Path

    from handfuse_app.batch import FORMATS, collect_inputs, run_batch
    from handfuse_app.errors import UsageError
    from handfuse_app.report import count, pipeline_label

    given = [flag for fmt, flag in _OUTPUT_FLAGS.items() if getattr(args, fmt)]
    if given:
        raise UsageError(f"{given[0]}: not used with --batch (outputs are <name>.<format> in "
                         "--out-dir; choose them with --formats)")
    if args.session or args.imu or args.kinect or args.utd:
        raise UsageError("--batch: give the sessions after --batch, not as SESSION/--imu/--utd")
    if not args.out_dir:
        raise UsageError("--out-dir: required with --batch")
    if any(not pattern.strip() for pattern in args.batch):
        # Path('') is the current directory: a blank pattern would export whatever is there
        raise UsageError("--batch: a session, directory or glob is empty or blank")
    given = "png,svg" if args.formats is None else args.formats
    formats = [f.strip().lower().replace("-", "_") for f in given.split(",") if f.strip()]
    unknown = [f for f in formats if f not in FORMATS]
    if unknown:
        raise UsageError(f"--formats: {unknown[0]} is not one of {', '.join(FORMATS)}")
    if not formats:
        raise UsageError(f"--formats: give at least one of {', '.join(FORMATS)}")
    twice = sorted({f for f in formats if formats.count(f) > 1})
    if twice:  # as a flag given twice is: the user may have meant another format
        raise UsageError(f"--formats: {twice[0]} is given twice")
    if args.jobs is not None and not 1 <= args.jobs <= MAX_JOBS:
        raise UsageError(f"--jobs: must be between 1 and {MAX_JOBS}, got {args.jobs}")
    out_dir = Path(args.out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"--out-dir {out_dir}: exists and is not a directory")

    inputs, bad = collect_inputs(args.batch, formats=formats, out_dir=out_dir)
    if not inputs and bad:
        raise UsageError(f"--batch: {bad[0].name}: {bad[0].message}")
    if not inputs:
        raise UsageError("--batch: no sessions found in what was given")
    _refuse_overwriting_inputs(inputs)
    if not args.force:
        existing = [p for item in inputs for p in item.outputs.values() if Path(p).exists()]
        if existing:
            more = f" and {len(existing) - 1} more" if len(existing) > 1 else ""
            raise UsageError(f"--out-dir: {existing[0]} exists{more} (use --force to overwrite)")
    if args.summary is not None:
        _check_summary(Path(args.summary), inputs, args.force, out_dir)
    from handfuse_app.inputs import fusion_pipeline, resolved_mode

    # a bad --pipeline is one error, not one per session
    pipeline = fusion_pipeline(options.pipeline)
    mode = resolved_mode(pipeline, options.mode)
    if options.profile is not None:  # ... and so is a profile that is not there
        from profiles import store

        store.load_profile(store.parse_selector(options.profile)[0],
                           store.profiles_directory(options.profiles_dir))
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out-dir {out_dir}: cannot create it ({exc.strerror})") from exc

    def report(result) -> None:
        if result.ok:
            print(f"ok {result.name}: {result.message} ({result.wall_s:.1f} s)", flush=True)
            if result.calibration:
                print(f"{result.name}: {result.calibration}", flush=True)
            for warning in result.warnings:
                named = warning.startswith(f"{result.name}: ")  # not 'r6e: r6e: no Kinect'
                sys.stderr.write(f"warning: {'' if named else result.name + ': '}{warning}\n")
        elif result.skipped:
            sys.stderr.write(f"skipped {result.name}: {result.message}\n")
        else:
            sys.stderr.write(f"handfuse-capture export: {result.name}: {result.message}\n")

    for result in bad:
        report(result)
    summary = run_batch(inputs, options, jobs=_worker_count(args.jobs, len(inputs)),
                        on_result=report)
    skipped = sum(result.skipped for result in bad)
    failed = len(summary.failed) + len(bad) - skipped
    # the sessions' own lines do not say it: was mine.yaml used, offline or live?
    line = (f"batch: {count(len(inputs) + len(bad), 'input')}, "
            f"{len(inputs) - len(summary.failed)} exported, {failed} failed, "
            + (f"{skipped} skipped (no session), " if skipped else "") +
            f"{pipeline_label(pipeline, mode)}, into "
            f"{out_dir}/ in {summary.wall_s:.2f} s wall")
    if summary.jobs > 1:
        line += (f" with {summary.jobs} worker processes; one process would have needed "
                 f"{summary.one_process_s:.2f} s (start-up {summary.preload_s:.2f} s + the "
                 f"sessions' summed CPU {summary.summed_cpu_s:.2f} s): measured speed-up "
                 f"{summary.speed_up():.2f}x")
    else:
        line += " in one process"
    if args.summary is not None:
        from handfuse_app.batch import summary_rows, write_summary_csv

        write_summary_csv(args.summary, summary_rows(
            inputs, summary.results, bad, pipeline=pipeline, mode=mode))
        line += f"; the sessions' table in {args.summary}"
    print(line)
    codes = [r.exit_code for r in bad] + [summary.exit_code]
    return 2 if 2 in codes else max(codes)


def _check_summary(path, inputs, force: bool, out_dir) -> None:
    """--summary is checked as any output, and is none of the batch's own outputs; it may
    go into the --out-dir the batch is about to make."""
    from pathlib import Path

    from handfuse_app.errors import UsageError
    from handfuse_app.outputs import check_name, check_output, input_files_of

    outputs = {Path(p).resolve(): item.name for item in inputs for p in item.outputs.values()}
    if path.resolve() in outputs:
        raise UsageError(f"--summary {path}: is an output of session "
                         f"{outputs[path.resolve()]} (give another name)")
    if out_dir.exists() or path.parent.resolve() != out_dir.resolve():
        check_output("--summary", path, force=force, holds=("CSV",),
                     inputs=set().union(*(input_files_of(item.source) for item in inputs)))
    else:
        check_name("--summary", path, "CSV")


def _worker_count(requested, n_sessions: int) -> int:
    """Workers for the batch: --jobs (default all cores), no more than the sessions
    (silently: the rest would idle), nor than JOBS_PER_CORE per core (with a note:
    more only add memory and switching)."""
    import os
    import sys

    cores = os.cpu_count() or 1
    wanted = min(cores if requested is None else requested, n_sessions)
    cap = JOBS_PER_CORE * cores
    if wanted > cap:
        sys.stderr.write(f"note: --jobs {requested}: using {cap} worker processes (at most "
                         f"{JOBS_PER_CORE} per core; this machine has {cores})\n")
        return cap
    return max(wanted, 1)


def run(args) -> int:
    options = _options(args)
    if args.batch:
        return _run_batch(args, options)
    return _run_single(args, options)


def _refuse_overwriting_inputs(inputs) -> None:
    """A batch output that is one of the batch's input files, or any other recording, is
    refused before anything is written (even with --force)."""
    from pathlib import Path

    from handfuse_app.errors import UsageError
    from handfuse_app.outputs import input_files_of, is_recording

    read = set().union(*(input_files_of(item.source) for item in inputs))
    for item in inputs:
        for name in item.outputs.values():
            if Path(name).resolve() in read or is_recording(Path(name)):
                raise UsageError(f"--out-dir: {name} would replace a recording (a recording "
                                 "is never overwritten, not even with --force)")
