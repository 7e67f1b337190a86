"""`handfuse-capture simulate`: write a simulated session with ground truth (or serve it live)."""

from __future__ import annotations

import importlib
import importlib.util
import math
import signal

from handfuse_app.errors import KeywordValueError, UsageError, number_text

HELP = "write a simulated session (imu.csv, kinect.csv, truth.csv, meta.json) with ground truth"

_SHAPES = ("rectangle", "triangle", "star", "words")
_PLANES = ("desk", "air", "tilted")
# how the summary line names each plane
_WHERE = {"desk": "on the desk", "air": "in the air (an upright plane facing the camera)",
          "tilted": "on a sloping board"}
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
    parser.add_argument("--out", type="path", metavar="DIR",
                        help="new or empty directory to write into (required unless --serve)")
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
                        help=f"words written with --shape words (default {DEFAULT_WORDS}; "
                             "not with --duration-s)")
    parser.add_argument("--latency-ms", type=float, default=50.0,
                        help="Kinect lag behind the IMU (default 50)")
    parser.add_argument("--outages", type=int, default=0, metavar="N",
                        help="random Kinect outages (default 0)")
    parser.add_argument("--outage-s", type=float, metavar="S",
                        help="length of each outage, with --outages (default 1.0)")
    parser.add_argument("--static-s", type=float, default=DEFAULT_STATIC_S, metavar="S",
                        help="the wrist rests this long before writing (default 2; the thesis "
                             "waited 30, real recordings may have 0)")
    parser.add_argument("--heading-deg", type=float, metavar="DEG",
                        help=f"sensor heading against the Kinect, -{MAX_HEADING_DEG:g} to "
                             f"{MAX_HEADING_DEG:g} (default: random; 0 lines the sensor's axes "
                             "up with the camera's, as the thesis' fixed mapping needs)")
    parser.add_argument("--no-imu-errors", action="store_true",
                        help="ideal IMU: no offset, scale, bias, noise or quantisation")
    serve = _serve_module()
    if serve is not None:
        known = set(parser._option_string_actions)
        serve.add_serve_arguments(parser)
        # (flag, dest, default) of the serving flags: run() refuses them without --serve
        parser.set_defaults(_serve_flags=[(a.option_strings[0], a.dest, a.default)
                                          for a in parser._actions if a.option_strings
                                          and a.option_strings[0] not in known
                                          and a.dest != "serve"])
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
# words written when neither --words nor --duration-s says: they fit one sheet of three
# lines (seeds 0-7; four took two, written over each other on the page)
DEFAULT_WORDS = 3
MAX_OUTAGES = 1000  # each needs its length plus 1 s of tracking; placing them is quadratic
MAX_HEADING_DEG = 360.0  # a full turn either way; beyond it is a typo (1e20 was taken)

DEFAULT_STATIC_S = 2.0  # simulate_session's default, also where a sim:// URL cannot set it

_FLOAT_FLAGS = ("duration_s", "latency_ms", "outage_s", "static_s", "heading_deg")

#: simulate's flags (their argparse dests) -> simulate_session keywords
SESSION_KEYWORDS = {"shape": "shape", "seed": "seed", "plane": "plane",
                    "duration_s": "duration_s", "laps": "laps", "words": "n_words",
                    "outages": "n_random_outages", "outage_s": "outage_len_s",
                    "static_s": "static_start_s", "heading_deg": "heading_deg"}


def _flag(dest: str) -> str:
    return "--" + dest.replace("_", "-")


class FlagNames:
    """How messages name simulate's values: as its command-line flags. A sim:// URL names
    the same values as its parameters (drivers/sim.py), so both share the checks below."""

    def subject(self, dest: str) -> str:
        """What a message about dest starts with: '--outages:'."""
        return _flag(dest) + ":"

    def given(self, dest: str, value: str = "") -> str | None:
        """How the user gives dest (and a value): '--shape words'; None if they cannot."""
        return f"{_flag(dest)} {value}".rstrip()


FLAGS = FlagNames()


def _shown(value) -> str:
    return number_text(value) if isinstance(value, float) else str(value)  # ints in full


def check_values(given: dict, names=FLAGS) -> None:
    """A UsageError for a value simulate cannot take, or one given where it would do
    nothing. ``given`` maps simulate's flag dests to values; None or absent: not given."""
    def fail(dest: str, problem: str):
        raise UsageError(f"{names.subject(dest)} {problem}")

    def at_most(dest: str, limit, unit: str = "") -> None:
        value = given.get(dest)
        if value is not None and value > limit:
            fail(dest, f"must be at most {_shown(limit)}{unit}, got {_shown(value)}")

    def at_least(dest: str, lowest) -> None:
        value = given.get(dest)
        if value is not None and value < lowest:
            fail(dest, f"must be >= {lowest}, got {_shown(value)}")

    for dest in _FLOAT_FLAGS:  # inf / nan would write a broken session
        value = given.get(dest)
        if value is not None and not math.isfinite(value):
            fail(dest, f"must be a finite number, got {number_text(value)}")
    for dest, choices in (("shape", _SHAPES), ("plane", _PLANES)):  # argparse checks flags
        if given.get(dest) is not None and given[dest] not in choices:
            fail(dest, f"must be one of {', '.join(choices)}, got '{given[dest]}'")
    duration_s = given.get("duration_s")
    if duration_s is not None and not duration_s > 0:
        fail("duration_s", f"must be positive, got {number_text(duration_s)}")
    at_most("duration_s", MAX_DURATION_S, " s (6 h)")
    at_least("seed", 0)
    latency_ms = given.get("latency_ms")
    if latency_ms is not None and not 0 <= latency_ms <= 1000:  # a Kinect lags by tens of ms
        fail("latency_ms", f"must be between 0 and 1000, got {number_text(latency_ms)}")
    at_least("outages", 0)
    at_most("outages", MAX_OUTAGES)
    outage_s = given.get("outage_s")
    if outage_s is not None and not outage_s > 0:
        fail("outage_s", f"must be positive, got {number_text(outage_s)}")
    at_most("outage_s", MAX_DURATION_S, " s (6 h)")
    heading_deg = given.get("heading_deg")
    if heading_deg is not None and not abs(heading_deg) <= MAX_HEADING_DEG:
        fail("heading_deg", f"must be between -{MAX_HEADING_DEG:g} and {MAX_HEADING_DEG:g}, "
                            f"got {number_text(heading_deg)}")
    at_least("static_s", 0)
    at_most("static_s", MAX_STATIC_S, " s (10 min)")
    at_least("laps", 1)
    at_most("laps", MAX_LAPS)
    at_least("words", 1)
    at_most("words", MAX_WORDS)
    _check_combinations(given, names, fail)


def _check_combinations(given: dict, names, fail) -> None:
    """--laps is for the polygons, --words for --shape words, and neither with --duration-s
    (the shape then repeats to fill the duration); --outage-s needs --outages; a duration
    must outlast the static start. Given where they do nothing they would be ignored
    without a word."""
    shape = given.get("shape") or "rectangle"
    if shape == "words" and given.get("laps") is not None:
        words = names.given("words", "N")
        fail("laps", f"not used with {names.given('shape', 'words')}"
                     + (f" (choose how many with {words})" if words else ""))
    if shape != "words" and given.get("words") is not None:
        fail("words", f"only used with {names.given('shape', 'words')} (a {shape} is traced "
                      f"{names.given('laps')} times)")
    duration_s = given.get("duration_s")
    for dest in ("laps", "words"):
        if duration_s is not None and given.get(dest) is not None:
            fail(dest, f"not used with {names.given('duration_s')} (the shape repeats to fill "
                       "the duration); give one or the other")
    if given.get("outage_s") is not None and not given.get("outages"):
        fail("outage_s", f"only used with {names.given('outages', 'N')} (no outages are "
                         "simulated without it)")
    static_s = given.get("static_s")
    static_s = DEFAULT_STATIC_S if static_s is None else static_s
    if duration_s is not None and duration_s <= static_s:
        static = names.given("static_s")
        fail("duration_s", f"must be longer than the {static_s:g} s static start"
                           + (f" ({static})" if static else "")
                           + f", got {number_text(duration_s)}")


def session_error(error, names=FLAGS) -> UsageError:
    """simulate_session's complaint about one of its keywords, naming the value as the user
    gave it (simulate's flag, or a sim:// URL's parameter)."""
    dest = {keyword: dest for dest, keyword in SESSION_KEYWORDS.items()}.get(error.keyword)
    if dest is None or names.given(dest) is None:
        return UsageError(str(error))
    return UsageError(f"{names.subject(dest)} {error.problem}")


def run(args) -> int:
    check_values(vars(args))
    _check_mode_flags(args)
    args.laps = 1 if args.laps is None else args.laps
    args.words = DEFAULT_WORDS if args.words is None else args.words
    args.outage_s = 1.0 if args.outage_s is None else args.outage_s
    try:
        return _serve_or_write(args)
    except KeywordValueError as exc:
        raise session_error(exc) from exc


def _check_mode_flags(args) -> None:
    """Served, the session is not written, and written, it is not served: a flag of the
    other way would be ignored without a word."""
    if getattr(args, "serve", False):
        if args.out:
            raise UsageError("--out: not used with --serve (a served session is not written; "
                             "leave out --serve to write it)")
        # liblsl refuses an empty name, and said so in a RuntimeError traceback
        if not getattr(args, "no_lsl", False) and getattr(args, "lsl_name", None) == "":
            raise UsageError("--lsl-name: an LSL stream needs a name (or give --no-lsl)")
        return
    for flag, dest, default in getattr(args, "_serve_flags", ()):
        if getattr(args, dest) != default:
            raise UsageError(f"{flag}: only used with --serve (without it the session is "
                             "written to --out)")


def _serve_or_write(args) -> int:
    if getattr(args, "serve", False):
        serve = _serve_module()
        if serve is None:
            raise UsageError("--serve: serving a simulated session live is not available in "
                             "this installation (handfuse_app.serve is missing); use --out DIR")
        return int(serve.run_serve(args) or 0)
    if not args.out:
        raise UsageError("--out DIR is required (where to write the session)")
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
    from handfuse_app.report import count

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
    print(f"{meta['shape']} {_WHERE.get(meta['plane'], meta['plane'])}, seed {meta['seed']}: "
          f"{meta['duration_s']:.1f} s, {len(recording.imu)} IMU samples at "
          f"{meta['imu_rate_hz']:g} Hz, {len(recording.kinect)} Kinect frames, "
          f"{count(len(meta['outages_s']), 'outage')}, "
          f"{count(len(meta['kinect_outliers']), 'outlier frame')}, "
          f"heading {meta['heading_deg']:.1f} deg, latency {meta['kinect_latency_s'] * 1e3:.0f} ms"
          + ("" if meta["imu_errors"] else ", ideal IMU"))
    if meta.get("sheets", 1) > 1:
        print(f"note: the words filled {meta['sheets']} sheets of three lines, each written at "
              "the same place on the desk, so a page of the session draws them over each other "
              "(fewer --words or a shorter --duration-s keeps them to one)")
    return 0
