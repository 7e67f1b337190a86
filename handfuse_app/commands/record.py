"""`handfuse-capture record`: record an IMU (and Kinects) into a crash-safe XDF session."""

from __future__ import annotations

import os
from urllib.parse import parse_qsl, urlencode, urlsplit

from handfuse_app.errors import UsageError
from handfuse_app.outputs import check_name

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

HELP = "record a session from a MotionNet IMU (and a Kinect) into an XDF file"


def add_arguments(parser) -> None:
    parser.add_argument("--imu", required=True, metavar="URL",
                        help="IMU device, e.g. motionnet+serial:///dev/rfcomm0?baud=115200, "
                             "motionnet+hid://VID:PID, sim://writing, replay://s.xdf (a "
                             "simulated or replayed session's IMU; stream=kinect is its "
                             "Kinect)")
    parser.add_argument("--kinect", action="append", default=[], metavar="URL",
                        help="Kinect wrist stream, e.g. kinect+lsl://?type=Mocap, "
                             "kinect+tcp://127.0.0.1:5555, or a simulated or replayed "
                             "session's: sim://writing?stream=kinect, "
                             "replay://s.xdf?stream=kinect (may be given more than once)")
    parser.add_argument("--out", type="path", required=True, metavar="SESSION.xdf",
                        help="session file to create (never overwritten)")
    # --duration-s as simulate spells it; --duration is the contract's name
    parser.add_argument("--duration", "--duration-s", dest="duration", type=float, metavar="S",
                        help="stop after S seconds (default: until Ctrl-C); --duration-s is "
                             "the same option")
    parser.add_argument("--profile", metavar="NAME",
                        help="calibration profile stored with the session and used live: "
                             "NAME, NAME@SERIAL or NAME#N (the newest calibration for the "
                             "board unless one is named)")
    parser.add_argument("--profiles-dir", type="path", metavar="DIR",
                        help="profile directory (default: $HANDFUSE_PROFILES or the per-user "
                             "config directory)")
    parser.add_argument("--note", action="append", default=[], metavar="TEXT",
                        help="a note for the markers stream (lines typed on stdin while "
                             "recording become notes too)")
    parser.add_argument("--live-page", type="path", metavar="PAGE.png",
                        help="re-render the live fused page into this PNG once a second "
                             "(less often once drawing it takes more than 5%% of a core; an "
                             "existing page is replaced only with --force)")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing --live-page PNG (the recording itself is "
                             "never overwritten)")
    parser.add_argument("--no-live", action="store_true",
                        help="no live fusion (saves CPU; the status line then shows no position)")
    parser.add_argument("--quiet", action="store_true", help="no status line")


class _StoppedEarly(BaseException):
    """SIGTERM or SIGHUP before the recording began (a BaseException, as Ctrl-C's: the
    warm-up's own errors are caught and ignored, this must not be)."""

    def __init__(self, reason: str, signum: int):
        super().__init__(reason)
        self.signum = signum


class _EarlyStop:
    """The stop signal handler until the recorder's loop takes over: it raises, and it
    remembers the signal, as a raise can be swallowed: one landing in a C callback (the
    warm-up's numba compiling, through ctypes) was printed as "Exception ignored" and the
    recording then ran on, SIGTERM and all, until killed."""

    def __init__(self):
        self.stopped: "_StoppedEarly | None" = None

    def __call__(self, reason: str, signum: int) -> None:
        self.stopped = _StoppedEarly(reason, signum)
        raise self.stopped

    def check(self) -> None:
        """Raise the stop that came earlier, if any (called between the start-up's steps)."""
        if self.stopped is not None:
            raise self.stopped

    def unraisable_hook(self, previous):
        """sys.unraisablehook that keeps quiet about a swallowed stop (check() acts on it;
        its traceback was no part of the one line the stop ends with)."""
        def hook(unraisable) -> None:
            if not isinstance(unraisable.exc_value, _StoppedEarly):
                previous(unraisable)
        return hook


def run(args) -> int:
    from handfuse_app.errors import EXIT_INTERRUPTED
    from handfuse_app.recorder import install_stop_signals, restore_stop_signals

    # until the recorder's loop takes them over, SIGTERM and SIGHUP end the command with a
    # word (the warm-up and the devices' opening can take seconds), not silently
    import sys

    early = _EarlyStop()
    previous = install_stop_signals(early)
    previous_hook = sys.unraisablehook
    sys.unraisablehook = early.unraisable_hook(previous_hook)
    began = []

    def hand_over() -> None:
        early.check()
        restore_stop_signals(previous)
        began.append(True)

    try:
        return _record(args, hand_over, early.check)
    except _StoppedEarly as stopped:
        _say_nothing_recorded(args.out, str(stopped))
        return 128 + stopped.signum  # as the signal's default would have ended it
    except KeyboardInterrupt:
        if began:  # the recorder ends on Ctrl-C itself; one that got past it is not ours
            raise
        _say_nothing_recorded(args.out, "interrupted (Ctrl-C)")
        return EXIT_INTERRUPTED
    finally:
        restore_stop_signals(previous)
        sys.unraisablehook = previous_hook


def _say_nothing_recorded(out: str, reason: str) -> None:
    import sys

    held = f" ({out} holds only its headers)" if os.path.lexists(out) else ""
    sys.stderr.write(f"handfuse-capture record: {reason} before the recording began: "
                     f"nothing was recorded{held}\n")


def _record(args, hand_over_signals, check_stop) -> int:
    """The record command; hand_over_signals() is called just before the recorder's loop
    installs its own stop signals; check_stop() raises a stop signalled before then."""
    import io
    import sys

    from drivers.base import host_clock_s
    from drivers.registry import open_driver
    from handfuse_app.errors import EXIT_FAILURE, EXIT_INTERRUPTED
    from handfuse_app.recorder import Recorder, StatusLine, stdin_for_notes
    from handfuse_app.session_xdf import SessionWriter

    if args.live_page and args.no_live:
        raise UsageError("--live-page needs the live fusion; drop --no-live")
    if args.duration is not None and not 0 < args.duration < float("inf"):
        raise UsageError(f"--duration (--duration-s): must be a positive number of seconds, "
                         f"got {args.duration:g} (leave it out to record until Ctrl-C)")
    if any(not note.strip() for note in args.note):  # it was kept as a marker 'note: '
        raise UsageError("--note: empty; give the note's text")
    if os.path.lexists(args.out):
        raise UsageError(f"--out {args.out}: already exists; refusing to overwrite it (a "
                         "recording is never overwritten, not even with --force)")
    check_name("--out", args.out, "XDF")
    _check_directory("--out", args.out)
    if args.live_page:
        _check_live_page(args.live_page, args.out, force=args.force)
    elif args.force:
        raise UsageError("--force: only used with --live-page (the recording is never "
                         "overwritten)")

    drivers = [_driver("--imu", args.imu, open_driver)] + \
        [_driver("--kinect", url, open_driver) for url in args.kinect]
    require_kind("--imu", args.imu, drivers[0], "imu")
    for url, d in zip(args.kinect, drivers[1:]):
        require_kind("--kinect", url, d, "kinect")
        other = _other_session(args.imu, url)
        if other:
            sys.stderr.write(f"warning: --kinect {url}: {other}\n")
    if not args.no_live:
        # the live fusion's imports (numba, scipy) and its kernels' loading take about a
        # second, their compiling on a machine that has none cached half a minute: before
        # the devices open, or the first read waits for them with the samples piling up
        _warm_up_live_fusion(with_page=bool(args.live_page), quiet=args.quiet)
        check_stop()
    opened = []
    writer = None
    try:
        # the IMU last: what it sends while the others connect would arrive as one stale burst
        named = list(zip(["--imu"] + ["--kinect"] * len(args.kinect), [args.imu] + args.kinect,
                         drivers))
        for flag, url, d in named[1:] + named[:1]:
            if d is drivers[0]:  # how long it had to send, should it send nothing
                imu_opened_s = host_clock_s()
            _named_errors(flag, url, d.open)
            opened.append(d)
            check_stop()
            for warning in getattr(d, "warnings", ()):  # a replayed file read in part
                sys.stderr.write(f"warning: {flag} {url}: {warning}\n")
        calibration, profile_desc = _profile(args, drivers[0])
        writer = SessionWriter(args.out, file_info={"imu_url": args.imu,
                                                    "kinect_urls": " ".join(args.kinect)})
        status = StatusLine(io.StringIO() if args.quiet else None)
        recorder = Recorder(imu=drivers[0], kinects=drivers[1:], writer=writer,
                            duration_s=args.duration, status=status, calibration=calibration,
                            profile_desc=profile_desc, live_page=args.live_page,
                            notes=tuple(args.note), notes_stream=stdin_for_notes(),
                            live=not args.no_live)
        hand_over_signals()
        summary = recorder.run()
        imu_waited_s = host_clock_s() - imu_opened_s
    except BaseException:
        if writer is not None:
            writer.abandon()  # closed already if the recorder could; else 'repair' completes it
        raise
    finally:
        for d in reversed(opened):
            try:
                d.close()
            except Exception:  # noqa: BLE001 - closing must not hide the real error
                pass
    interrupted = summary.stop_reason.startswith("interrupted")
    if summary.imu_samples == 0:
        # the session stays (its notes, a Kinect's samples), but one without its IMU is no
        # recording: a failure (exit 1), said in place of the summary, as a stop before the
        # recording began says nothing was recorded
        try:
            sys.stderr.write("handfuse-capture record: "
                             f"{_no_imu_samples(args, summary, imu_waited_s, drivers[0])}\n")
            sys.stderr.flush()
        except OSError:  # the terminal hung up
            _drop_the_terminal()
        return EXIT_INTERRUPTED if interrupted else EXIT_FAILURE
    try:
        live = recorder.live
        if args.live_page and live.page_failure and live.pages_written == 0:
            sys.stderr.write(f"warning: --live-page {args.live_page}: no page was drawn "
                             f"({live.page_failure})\n")
        elif args.live_page and live.page_failure:
            sys.stderr.write(f"warning: --live-page {args.live_page}: it stopped being "
                             f"redrawn mid-way ({live.page_failure}); it shows the recording "
                             "only up to then\n")
        elif args.live_page and live.pages_written == 0:
            sys.stderr.write(f"warning: --live-page {args.live_page}: no page was drawn (no "
                             "Kinect position reached the live fusion)\n")
        print(_summary_line(summary, args.duration, live=not args.no_live), flush=True)
    except OSError:  # the terminal hung up: the session is closed, and its status stands
        _drop_the_terminal()
    return EXIT_INTERRUPTED if interrupted else 0


def _no_imu_samples(args, summary, waited_s: float, imu) -> str:
    """The last word on a session that holds no IMU sample: how long the IMU had, what to
    check (the driver's advice), and that the file is kept, with what it does hold."""
    held = f"{summary.markers} markers"
    if summary.kinect_samples:
        held = f"{_kinect_text(summary.kinect_samples)}, {held}"
    hint = imu.silence_hint()
    return (f"--imu {args.imu}: no IMU sample arrived from it in {waited_s:.1f} s"
            f"{': ' + hint if hint else ''}; {summary.path} is kept (it holds {held}): "
            "record again to another --out")


def _summary_line(summary, asked_s, *, live: bool) -> str:
    """The last line: the seconds of samples the file holds (a stop held up by the live
    fusion's start or cut short by a device is said as it is, not as the time asked)."""
    from handfuse_app.report import count, gaps_text, seconds_text

    kinect = _kinect_text(summary.kinect_samples)
    gaps = f"; {gaps_text(summary.imu_gaps_s)}" if len(summary.imu_gaps_s) else ""
    dropped = int(summary.stats.get("imu", {}).get("dropped_frames", 0))
    if dropped:  # frames the board sent that never arrived (its sequence numbers say so)
        gaps += f"; {count(dropped, 'frame')} dropped on the link"
    stop = summary.stop_reason
    late = summary.late_stop(asked_s)
    if late is not None:
        stop += f" {late}" + ("; --no-live records without it" if live else "")
    for lost in _lost_at_end(summary):
        stop += f"; {lost}"
    return (f"recorded {seconds_text(summary.stored_span_s)} s to {summary.path}: "
            f"{summary.imu_samples} IMU samples ({seconds_text(summary.imu_covered_s)} s of "
            f"them{gaps}), {kinect}, {summary.markers} markers ({stop})")


# a device silent this long before the stop was lost, not between two batches
_LOST_AT_END_S = 2.0


def _lost_at_end(summary) -> list[str]:
    """The devices that sent nothing in the last seconds before the stop ('the IMU sent
    nothing in its last 18.6 s: lost at 6.7 s and not back'); the summary said only
    'duration reached' of a recording whose devices had gone 18 s before."""
    from handfuse_app.recorder import kinect_name

    names = ["the IMU"] + [kinect_name(i) for i in range(len(summary.kinect_samples))]
    lost = []
    for name, silent_s in zip(names, summary.silent_at_end_s):
        if silent_s is not None and silent_s >= _LOST_AT_END_S:
            lost.append(f"{name} sent nothing in its last {silent_s:.1f} s: lost at "
                        f"{summary.elapsed_s - silent_s:.1f} s and not back")
    return lost


def _kinect_text(counts: list) -> str:
    """The Kinect samples a session holds, one count per Kinect."""
    return ("no Kinect" if not counts else f"{counts[0]} Kinect samples" if len(counts) == 1
            else "Kinect samples " + " + ".join(str(n) for n in counts) + " (one per Kinect)")


def _drop_the_terminal() -> None:
    """stdout and stderr to /dev/null: Python's own flush at exit would fail on the hung-up
    terminal too, and exit 120 for a session that was closed well."""
    import os
    import sys

    sys.stdout = sys.stderr = open(os.devnull, "w")


# the schemes whose one URL is both devices of a session, told apart by stream=imu|kinect
# (drivers.playback), and what a user calls that session
_TWO_STREAM_SOURCES = {"sim": "simulation", "replay": "recording"}


def _other_session(imu_url: str, kinect_url: str) -> str:
    """Where --imu and --kinect are the two streams of simulations or recordings that
    differ (seed 3 and seed 4 were recorded as one session without a word): what that
    means and the URL of the IMU's own Kinect; "" otherwise."""
    imu, kinect = urlsplit(imu_url), urlsplit(kinect_url)
    source = _TWO_STREAM_SOURCES.get(imu.scheme)
    if source is None or kinect.scheme != imu.scheme:
        return ""

    def session(parts):  # the URL without its stream choice, order-free
        query = sorted((k, v) for k, v in parse_qsl(parts.query) if k != "stream")
        return parts.netloc, parts.path, query

    if session(imu) == session(kinect):
        return ""
    return (f"not the {source} --imu plays, so the wrist it tracks is another"
            f"{_stream_hint(imu_url, 'kinect')}")


def require_kind(flag: str, url: str, driver, wanted: str) -> None:
    """A UsageError unless the driver a URL opened gives the kind of stream the flag
    takes ('--imu sim://writing?stream=kinect: is a Kinect stream, not an IMU (the same
    simulation's IMU: sim://writing)'); shared with calibrate --device."""
    if driver.kind != wanted:
        raise UsageError(f"{flag} {url}: is {_kind_name(driver.kind)}, not "
                         f"{_kind_name(wanted)}{_stream_hint(url, wanted)}")


def _stream_hint(url: str, wanted: str) -> str:
    """For a simulated or replayed session's URL given as the wrong one of the pair: the
    URL of the other stream."""
    parts = urlsplit(url)
    source = _TWO_STREAM_SOURCES.get(parts.scheme)
    if source is None:
        return ""
    query = [(k, v) for k, v in parse_qsl(parts.query) if k != "stream"]
    if wanted == "kinect":
        query.append(("stream", "kinect"))
    # the URL as typed up to its query (urlunsplit drops the // before an empty host:
    # replay:///abs/s.xdf came back as replay:/abs/s.xdf)
    base = url.split("?", 1)[0]
    fixed = base + (f"?{urlencode(query, safe=',/')}" if query else "")
    return f" (the same {source}'s {'Kinect' if wanted == 'kinect' else 'IMU'}: {fixed})"


def _kind_name(kind: str) -> str:
    """A driver's kind in words ("an IMU"; a third-party driver's own kind as it is)."""
    return {"imu": "an IMU", "kinect": "a Kinect stream"}.get(kind, f"a {kind} device")


def _profile(args, imu):
    """(calibration, header description) of --profile, or (None, None) without one."""
    if args.profile is None:  # --profile "" is a bad name, not none
        return None, None
    from profiles.store import resolve_calibration
    serial = imu.info.get("serial") or None
    cal = resolve_calibration(args.profile, args.profiles_dir, serial=serial)
    vec = lambda a: " ".join(f"{float(x):.9g}" for x in a)  # noqa: E731
    desc = {"name": args.profile, "serial": serial or "",
            "accelerometer": {"offset_g": vec(cal.offset_g),
                              "scale": vec(cal.scale.reshape(-1))},
            "gyroscope": {"bias_dps": vec(cal.gyro_bias_dps)}}
    return cal, desc


def _check_directory(flag: str, path: str) -> None:
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise UsageError(f"{flag} {path}: directory {directory} does not exist")
    if not os.access(directory, os.W_OK):
        raise UsageError(f"{flag} {path}: directory {directory} is not writable")


def _check_live_page(page: str, out: str, *, force: bool) -> None:
    """The live page is rewritten once a second: with force it may replace an earlier page
    (a PNG), never anything else, least of all the recording."""
    if os.path.abspath(page) == os.path.abspath(out):
        raise UsageError(f"--live-page {page}: is the recording (--out)")
    check_name("--live-page", page, "PNG")
    _check_directory("--live-page", page)
    if os.path.lexists(page):
        if os.path.isdir(page):
            raise UsageError(f"--live-page {page}: is a directory")
        with open(page, "rb") as f:
            if f.read(len(_PNG_SIGNATURE)) != _PNG_SIGNATURE:
                raise UsageError(f"--live-page {page}: exists and is not a PNG image; "
                                 "refusing to overwrite it")
        if not force:  # a page exported by hand was replaced without a word
            # worded as every other output that --force may overwrite
            raise UsageError(f"--live-page {page}: file exists (use --force to overwrite)")
    from handfuse_app.outputs import check_writable

    check_writable("--live-page", page)


def _warm_up_live_fusion(*, with_page: bool, quiet: bool) -> None:
    """pipelines.live.warm_up, saying what the wait is for when it lasts."""
    import sys
    import threading

    from handfuse_app.first_run import NOTE_AFTER_S, kernels_cached, note_wanted

    note = threading.Timer(NOTE_AFTER_S, lambda: sys.stderr.write(
        "preparing the live fusion: its kernels are compiled on the first run on a machine "
        "(about half a minute, once; --no-live records without it) ...\n"))
    note.daemon = True
    # with the kernels cached a slow start is a busy machine, not compiling: no note (it
    # told of half a minute's compiling on a machine that had them)
    if note_wanted(sys.stderr, quiet) and not kernels_cached():
        note.start()
    try:
        from pipelines.live import warm_up

        warm_up(with_page=with_page)
    except Exception:  # noqa: BLE001 - the live view must never stop a recording
        pass  # (the recorder's own live view then says what is wrong with it)
    finally:
        note.cancel()


def _driver(flag: str, url: str, open_driver):
    """The driver a URL names; a bad URL or query is one line naming the flag and URL."""
    return _named_errors(flag, url, lambda: open_driver(url))


def _named_errors(flag: str, url: str, call):
    """call(), with an error that does not name the URL prefixed by flag and URL: a bad
    URL (exit 2), or a device that cannot be opened, keeping its exit status ('cannot
    connect to the Kinect bridge at 127.0.0.1:1' named neither)."""
    from handfuse_app.errors import DriverError

    try:
        return call()
    except (UsageError, DriverError) as exc:
        if url in str(exc):
            raise
        named = (UsageError if isinstance(exc, UsageError) else DriverError)(
            f"{flag} {url}: {exc}")
        named.exit_code = exc.exit_code
        raise named from exc
