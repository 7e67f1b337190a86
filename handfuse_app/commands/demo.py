"""`handfuse-capture demo` (what `make demo` runs): the whole job on a simulated session.

A US-letter rectangle is written on a desk, simulated with exact ground truth and two
Kinect outages, fused with the default pipeline and exported; the accuracy against the
truth is printed next to the Kinect-alone baselines. The demo owns its output directory:
it leaves a marker file listing what it wrote, and a re-run removes only those files.
"""

from __future__ import annotations

HELP = "run the whole job on a simulated US-letter rectangle and say where the outputs are"

MARKER = ".handfuse-demo.json"
SESSION_DIR = "session"
OUTPUTS = ("trajectory.csv", "page.png", "page.svg", "comparison.png")
_OUTAGES = 2
_OUTAGE_S = 1.0


def add_arguments(parser) -> None:
    parser.add_argument("--out", type="path", default="out/demo", metavar="DIR",
                        help="output directory, owned by the demo (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="simulation seed (default 0)")


def _owned_files(out, marker) -> list:
    """The files a previous demo run listed in its marker (paths inside ``out`` only)."""
    import json
    from pathlib import PurePosixPath

    from handfuse_app.errors import UsageError

    try:
        names = json.loads(marker.read_text(encoding="utf-8"))["files"]
        if not all(isinstance(n, str) for n in names):
            raise TypeError("file names are not strings")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"--out {out}: {marker.name} is not a demo marker ({exc}); remove "
                         "the directory or choose another") from exc
    owned = []
    for name in names:
        rel = PurePosixPath(name)
        if rel.is_absolute() or ".." in rel.parts:
            raise UsageError(f"--out {out}: {marker.name} lists {name!r}, outside the directory")
        owned.append(out / rel)
    return owned


def _clear_previous(out) -> None:
    """Make ``out`` ready: new, empty, or holding a previous demo (whose files go)."""
    from handfuse_app.errors import UsageError

    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a directory")
    if not out.exists() or not any(out.iterdir()):
        return
    marker = out / MARKER
    if not marker.is_file():
        raise UsageError(f"--out {out}: the directory exists and was not written by the demo "
                         f"(no {MARKER}); choose another --out")
    owned = set(_owned_files(out, marker))
    session = out / SESSION_DIR
    # write_session_dir wants an empty directory: check before deleting anything
    strangers = [p for p in session.iterdir() if p not in owned] if session.is_dir() else []
    if strangers:
        raise UsageError(f"--out {out}: {strangers[0]} was not written by the demo; move it "
                         "away or choose another --out")
    for path in owned:
        if path.is_file():
            path.unlink()
    if session.is_dir():
        session.rmdir()
    marker.unlink()


def _write_marker(out, files) -> None:
    import json

    names = sorted(str(p.relative_to(out).as_posix()) for p in files)
    (out / MARKER).write_text(json.dumps({"written_by": "handfuse-capture demo",
                                          "files": names}, indent=1) + "\n", encoding="utf-8")


def _cm(value_m) -> str:
    return "?" if value_m is None else f"{value_m * 100:.1f}"


def _box(extent_m) -> str:
    return f"{_cm(extent_m[0])} x {_cm(extent_m[1])} cm"


def accuracy_line(result: dict) -> str:
    """One line from metrics.evaluate: pen-down RMSE and the page box, fused vs Kinect."""
    m = result["methods"]
    fused = m["fused"]
    text = f"accuracy vs ground truth: pen-down RMSE fused {_cm(fused['rmse_m']['pen_down'])} cm"
    if "kinect_cubic" in m:
        text += (f", Kinect alone {_cm(m['kinect_cubic']['rmse_m']['pen_down'])} cm "
                 f"(interpolated) / {_cm(m['kinect_hold']['rmse_m']['pen_down'])} cm (held)")
    text += f"; box fused {_box(fused['extent_m'])}"
    if "kinect_cubic" in m:
        text += f", Kinect {_box(m['kinect_cubic']['extent_m'])}"
    return text + f", true {_box(result['extent_true_m'])}"


def run(args) -> int:
    from handfuse_app.report import count

    import sys
    from pathlib import Path

    from handfuse_app.batch import ExportOptions, export_result
    from handfuse_app.commands.plot import write_comparison
    from handfuse_app.errors import UsageError
    from handfuse_app.inputs import fuse, load_recording_path
    from handfuse_app.metrics import evaluate
    from handfuse_app.render import PageSpec
    from handfuse_app.report import summary_line
    from handfuse_app.simulator import simulate_session, write_session_dir

    if args.seed < 0:
        raise UsageError(f"--seed: must be >= 0, got {args.seed}")
    out = Path(args.out)
    _clear_previous(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot create the directory ({exc.strerror})") from exc
    session = out / SESSION_DIR
    planned = [out / name for name in OUTPUTS] + [session / name for name in
                                                  ("imu.csv", "kinect.csv", "truth.csv",
                                                   "meta.json")]
    _write_marker(out, planned)  # first, so that an interrupted run can be cleared too

    simulated = simulate_session(shape="rectangle", seed=args.seed, plane="desk",
                                 n_random_outages=_OUTAGES, outage_len_s=_OUTAGE_S)
    write_session_dir(session, simulated)
    _write_marker(out, [out / n for n in OUTPUTS] + sorted(session.iterdir()))
    recording = load_recording_path(session)  # what `fuse out/demo/session` would read
    result = fuse(recording, pipeline_name="default")
    # Fitted, so the whole drawing shows even when it overshoots the page it should fill;
    # the accuracy line gives the true-scale sizes.
    spec = PageSpec(page="letter", dpi=150, fit=True, margin_mm=10.0)
    report = export_result(result, {"png": out / "page.png", "svg": out / "page.svg",
                                    "csv": out / "trajectory.csv"},
                           ExportOptions(spec=spec))
    write_comparison(out / "comparison.png", result,
                     title=f"demo: US-letter rectangle, seed {args.seed}, pipeline default")
    accuracy = evaluate(trajectory=result.trajectory, truth=recording.truth,
                        kinect=recording.kinect)

    meta = simulated.meta
    print(f"handfuse demo: a US-letter rectangle written on a desk, simulated with ground "
          f"truth (seed {args.seed}, {meta['duration_s']:.1f} s, "
          f"{count(len(meta['outages_s']), 'Kinect outage')} of {_OUTAGE_S:g} s)")
    print(f"  session:     {session}/ (imu.csv, kinect.csv, truth.csv, meta.json)")
    print(f"  trajectory:  {out / 'trajectory.csv'}")
    print(f"  page:        {out / 'page.png'}  {out / 'page.svg'}  (letter, fitted at "
          f"{report.layout.scale_mm_per_m / 10:.0f}% of true size, "
          f"{count(report.n_strokes, 'stroke')})")
    print(f"  comparison:  {out / 'comparison.png'}")
    for warning in report.warnings:
        sys.stderr.write(f"warning: {warning}\n")
    print(summary_line(result))
    print(accuracy_line(accuracy))
    print(f"more: handfuse-capture evaluate {out / 'trajectory.csv'} {session}")
    return 0
