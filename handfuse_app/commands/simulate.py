"""`handfuse-capture simulate`: write a simulated session with ground truth (or serve it live)."""

from __future__ import annotations

import importlib
import importlib.util
import math
import signal

from handfuse_app.errors import UsageError

HELP = "write a simulated session (imu.csv, kinect.csv, truth.csv, meta.json) with ground truth"

_SHAPES = ("rectangle", "triangle", "star", "words")
_PLANES = ("desk", "air", "tilted")
_SERVE_MODULE = "handfuse_app.serve"


def _serve_module():
    """handfuse_app.serve when it is installed, else None (it is optional)."""
    if importlib.util.find_spec(_SERVE_MODULE) is None:
        return None
    return importlib.import_module(_SERVE_MODULE)


def add_arguments(parser) -> None:
    parser.add_argument("--shape", choices=_SHAPES, default="rectangle",
                        help="what the wrist writes (default: rectangle, a US-letter border)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--out", metavar="DIR", help="new or empty directory to write into "
                                                      "(required unless --serve)")
    parser.add_argument("--plane", choices=_PLANES, default="desk",
                        help="desk (horizontal; the default), air (vertical, facing the "
                             "camera) or tilted")
    parser.add_argument("--duration-s", type=float, metavar="S",
                        help="session length; the shape repeats to fill it (default: as long "
                             "as --laps or --words take; not given with them)")
    parser.add_argument("--laps", type=int,
                        help="times a rectangle, triangle or star is traced (default 1; not "
                             "with --duration-s)")
    parser.add_argument("--words", type=int, metavar="N",
                        help="words written with --shape words (default 4; not with "
                             "--duration-s)")
    parser.add_argument("--latency-ms", type=float, default=50.0,
                        help="Kinect lag behind the IMU (default 50)")
    parser.add_argument("--outages", type=int, default=0, metavar="N",
                        help="random Kinect outages (default 0)")
    parser.add_argument("--outage-s", type=float, metavar="S",
                        help="length of each outage, with --outages (default 1.0)")
    parser.add_argument("--static-s", type=float, default=2.0, metavar="S",
                        help="the wrist rests this long before writing (default 2; the thesis "
                             "waited 30, real recordings may have 0)")
    parser.add_argument("--heading-deg", type=float, metavar="DEG",
                        help=f"sensor heading against the Kinect, -{MAX_HEADING_DEG:g} to "
                             f"{MAX_HEADING_DEG:g} (default: random)")
    parser.add_argument("--no-imu-errors", action="store_true",
                        help="ideal IMU: no offset, scale, bias, noise or quantisation")
    serve = _serve_module()
    if serve is not None:
        serve.add_serve_arguments(parser)
    if "--serve" not in parser._option_string_actions:
        parser.add_argument("--serve", action="store_true",
                            help="serve the session live (MotionNet on a pty, Kinect on LSL/TCP)"
                            + ("" if serve else "; not available in this installation"))


# Upper bounds keep a typo (1e9) from allocating tens of GB: the benchmarks simulate up to
# 4 h, a star lap takes at most ~14 s and a word ~6 s, so every bound stays within 6 h.
MAX_DURATION_S = 6 * 3600.0
MAX_STATIC_S = 600.0
MAX_LAPS = 1000
MAX_WORDS = 2000
MAX_OUTAGES = 1000  # each needs its length plus 1 s of tracking; placing them is quadratic
MAX_HEADING_DEG = 360.0  # a full turn either way; beyond it is a typo (1e20 was taken)

_FLOAT_FLAGS = ("duration_s", "latency_ms", "outage_s", "static_s", "heading_deg")


def _flag(dest: str) -> str:
    return "--" + dest.replace("_", "-")


def _shown(value) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)  # ints in full


def _at_most(dest: str, value, limit, unit: str = "") -> None:
    if value > limit:
        raise UsageError(f"{_flag(dest)}: at most {_shown(limit)}{unit}, got {_shown(value)}")


def _shape_flags(args) -> None:
    """--laps is for the polygons, --words for --shape words, and neither with --duration-s
    (the shape then repeats to fill the duration); --outage-s needs --outages. Given where
    they do nothing they would be ignored without a word. Fills in their defaults."""
    if args.shape == "words" and args.laps is not None:
        raise UsageError("--laps: not used with --shape words (choose how many with --words N)")
    if args.shape != "words" and args.words is not None:
        raise UsageError(f"--words: only used with --shape words (a {args.shape} is traced "
                         "--laps times)")
    for dest in ("laps", "words"):
        if args.duration_s is not None and getattr(args, dest) is not None:
            raise UsageError(f"{_flag(dest)}: not used with --duration-s (the shape repeats "
                             "to fill the duration); give one or the other")
    if args.outage_s is not None and args.outages == 0:
        raise UsageError("--outage-s: only used with --outages N (no outages are simulated "
                         "without it)")
    args.laps = 1 if args.laps is None else args.laps
    args.words = 4 if args.words is None else args.words
    args.outage_s = 1.0 if args.outage_s is None else args.outage_s


def _check(args) -> None:
    for dest in _FLOAT_FLAGS:  # inf / nan would write a broken session
        value = getattr(args, dest)
        if value is not None and not math.isfinite(value):
            raise UsageError(f"{_flag(dest)}: must be a finite number, got {value:g}")
    if args.duration_s is not None and not args.duration_s > 0:
        raise UsageError(f"--duration-s: must be positive, got {args.duration_s:g}")
    if args.duration_s is not None:
        _at_most("duration_s", args.duration_s, MAX_DURATION_S, " s (6 h)")
    if args.seed < 0:
        raise UsageError(f"--seed: must be >= 0, got {args.seed}")
    if not 0 <= args.latency_ms <= 1000:  # a Kinect lags by tens of milliseconds
        raise UsageError(f"--latency-ms: must be between 0 and 1000, got {args.latency_ms:g}")
    if args.outages < 0:
        raise UsageError(f"--outages: must be >= 0, got {args.outages}")
    _at_most("outages", args.outages, MAX_OUTAGES)
    if args.outage_s is not None and not args.outage_s > 0:
        raise UsageError(f"--outage-s: must be positive, got {args.outage_s:g}")
    if args.outage_s is not None:
        _at_most("outage_s", args.outage_s, MAX_DURATION_S, " s (6 h)")
    if args.heading_deg is not None and not abs(args.heading_deg) <= MAX_HEADING_DEG:
        raise UsageError(f"--heading-deg: must be between -{MAX_HEADING_DEG:g} and "
                         f"{MAX_HEADING_DEG:g}, got {args.heading_deg:g}")
    if args.static_s < 0:
        raise UsageError(f"--static-s: must be >= 0, got {args.static_s:g}")
    _at_most("static_s", args.static_s, MAX_STATIC_S, " s (10 min)")
    if args.laps is not None and args.laps < 1:
        raise UsageError(f"--laps: must be >= 1, got {args.laps}")
    if args.laps is not None:
        _at_most("laps", args.laps, MAX_LAPS)
    if args.words is not None and args.words < 1:
        raise UsageError(f"--words: must be >= 1, got {args.words}")
    if args.words is not None:
        _at_most("words", args.words, MAX_WORDS)
    _shape_flags(args)


def run(args) -> int:
    _check(args)
    if getattr(args, "serve", False):
        serve = _serve_module()
        if serve is None:
            raise UsageError("--serve: serving a simulated session live is not available in "
                             "this installation (handfuse_app.serve is missing); use --out DIR")
        return int(serve.run_serve(args) or 0)
    if not args.out:
        raise UsageError("--out DIR is required (where to write the session)")
    static_s = args.static_s
    if args.duration_s is not None and args.duration_s <= static_s:
        raise UsageError(f"--duration-s: must be longer than the {static_s:g} s static start "
                         f"(--static-s), "
                         f"got {args.duration_s:g}")
    # `timeout` and service managers stop with SIGTERM: unwind as on Ctrl-C so that the
    # half-written session is removed rather than left behind (under its hidden name)
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        return _write(args)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _write(args) -> int:
    from handfuse_app.simulator import simulate_session, write_session_dir

    static_s = args.static_s
    recording = simulate_session(shape=args.shape, seed=args.seed, duration_s=args.duration_s,
                                 kinect_latency_s=args.latency_ms / 1000.0,
                                 n_random_outages=args.outages, outage_len_s=args.outage_s,
                                 static_start_s=static_s, heading_deg=args.heading_deg,
                                 plane=args.plane, imu_errors=not args.no_imu_errors,
                                 laps=args.laps, n_words=args.words)
    out = write_session_dir(args.out, recording)
    meta = recording.meta
    print(f"wrote {out}/ (imu.csv, kinect.csv, truth.csv, meta.json)")
    print(f"{meta['shape']} on the {meta['plane']}, seed {meta['seed']}: "
          f"{meta['duration_s']:.1f} s, {len(recording.imu)} IMU samples at "
          f"{meta['imu_rate_hz']:g} Hz, {len(recording.kinect)} Kinect frames, "
          f"{len(meta['outages_s'])} outage(s), {len(meta['kinect_outliers'])} outlier frame(s), "
          f"heading {meta['heading_deg']:.1f} deg, latency {meta['kinect_latency_s'] * 1e3:.0f} ms"
          + ("" if meta["imu_errors"] else ", ideal IMU"))
    return 0
