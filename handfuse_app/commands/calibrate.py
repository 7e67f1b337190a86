"""`handfuse-capture calibrate (--device URL | --from FILE) --profile NAME`."""

from __future__ import annotations

HELP = "nine-pose accelerometer / gyro calibration into a per-user profile"

# A wizard session a person can sit through: more is a typo, not a plan.
MAX_POSES = 100
MAX_CAPTURE_S = 600.0
# A pose is captured once the stillness test's 1-s window is still, and that window is part
# of the capture (--from's static segments are at least 1 s too): less would be silently
# 1 s, and a few samples do not average a 3 mg noise down to the fit's needs.
MIN_CAPTURE_S = 1.0

# Flags of one source, with their defaults: given with the other source they would do nothing.
DEVICE_ONLY = {"poses": 9, "capture_s": 3.0}
FROM_ONLY = {"acc_lsb_per_g": None, "gyro_lsb_per_dps": None, "rate_hz": 204.8}

EPILOG = ("Exit status 0 when a calibration was saved; 2 for bad input, including a "
          "recording or poses that cannot support a fit (one line says what is missing); "
          "1 when you decline to save a good fit or quit the wizard.")


def add_arguments(parser) -> None:
    parser.epilog = EPILOG
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--device", metavar="URL",
                        help="live sensor, e.g. motionnet+serial:///dev/rfcomm0 or "
                             "sim://nine-pose?speed=10")
    source.add_argument("--from", type="path", dest="from_file", metavar="FILE",
                        help="a recording: imu.csv, a session .xdf, imucal's annotated "
                             "session (part,samples,acc_*,gyr_*; raw counts) or its Ferraris "
                             "session (n_samples,...; m/s^2, poses from <stem>_list.json); its "
                             "static segments are the poses")
    parser.add_argument("--profile", metavar="NAME", required=True,
                        help="the user's profile the calibration is added to")
    parser.add_argument("--profiles-dir", type="path", metavar="DIR",
                        help="profile directory (default: $HANDFUSE_PROFILES or the per-user "
                             "config directory)")
    parser.add_argument("--model", choices=("auto", "frosio9", "axis6"), default="auto",
                        help="frosio9: offset + symmetric S (9 poses); axis6: offset + scale "
                             "per axis (6 poses); auto: frosio9 when the poses allow it")
    parser.add_argument("--yes", action="store_true",
                        help="answer yes to every question (save without asking)")
    parser.add_argument("--serial", metavar="SERIAL",
                        help="the board's serial to file the calibration under (default: "
                             "what the device or recording says, else 'unknown')")
    parser.add_argument("--poses", type=int, metavar="N",
                        help=f"--device: poses the wizard takes (9 to {MAX_POSES}; default 9)")
    parser.add_argument("--capture-s", type=float, metavar="S",
                        help=f"--device: seconds captured per pose ({MIN_CAPTURE_S:g} to "
                             f"{MAX_CAPTURE_S:g}; default 3): at least the {MIN_CAPTURE_S:g}-s "
                             "window that finds the sensor still, over which it is averaged")
    parser.add_argument("--acc-lsb-per-g", type=float, metavar="X",
                        help="--from: accelerometer counts per g (raw counts are otherwise "
                             "detected and a standard sensitivity assumed)")
    parser.add_argument("--gyro-lsb-per-dps", type=float, metavar="X",
                        help="--from: gyroscope counts per deg/s, for raw counts")
    parser.add_argument("--rate-hz", type=float, metavar="HZ",
                        help="--from: sample rate of a table without a time column "
                             "(default 204.8, imucal's)")


def run(args) -> int:
    from handfuse_app.calibration.console import Console
    from handfuse_app.errors import UsageError, number_text
    from profiles import store

    store.check_name(args.profile)
    store.check_not_bundled(args.profile)  # before the poses, not after them
    if args.serial is not None:
        store.check_serial(args.serial, "--serial")
    _source_flags(args)
    if not args.from_file and not 9 <= args.poses <= MAX_POSES:
        raise UsageError(f"--poses: between 9 and {MAX_POSES}, got {args.poses}")
    if not args.from_file and not MIN_CAPTURE_S <= args.capture_s <= MAX_CAPTURE_S:  # nan too
        raise UsageError(f"--capture-s: must be between {MIN_CAPTURE_S:g} and "
                         f"{MAX_CAPTURE_S:g} s, got {number_text(args.capture_s)} (a pose is "
                         f"averaged over at least the {MIN_CAPTURE_S:g}-s window that finds "
                         "the sensor still; fewer samples leave too much noise in the fit)")
    directory = store.profiles_directory(args.profiles_dir)
    store.check_no_case_twin(args.profile, directory)  # before the poses, not after them
    store.check_can_save(directory)
    # a damaged profile the calibration would be added to is named before the poses: after
    # them the fit was lost ("carol.yaml: damaged profile" once all nine were captured)
    entry = store.find_profile(args.profile, directory)
    if entry is not None and not entry.bundled:
        store.read_profile_file(entry.path, expected_name=args.profile)
    console = Console()
    if not args.from_file and not args.yes and not console.interactive:
        # the wizard's poses took minutes, then 'Nothing saved: no terminal to ask at'
        # (a line piped in is read as a wizard command during the poses, not as the answer)
        raise UsageError("--device: no terminal to ask at the end whether to save the "
                         "calibration; add --yes to save a good fit without asking")
    if args.from_file:
        captures, gyro_known, serial, source = _from_file(args, console)
    else:
        captures, serial, source = _from_device(args, console)
        gyro_known = True
        if captures is None:
            return 1
    serial = args.serial or serial or "unknown"

    from handfuse_app.calibration.conclude import conclude

    def save(record):
        return store.add_calibration(args.profile, serial=serial, record=record,
                                     directory=directory)

    return conclude(captures, console=console, requested_model=args.model,
                    gyro_calibrated=gyro_known, source=source, profile=args.profile,
                    serial=serial, save=save, assume_yes=args.yes)


def _source_flags(args) -> None:
    """Fill in the defaults of the flags the source uses; a flag of the other source is a
    UsageError (--rate-hz with --device, --poses with --from)."""
    from handfuse_app.errors import UsageError

    used, unused, other = ((FROM_ONLY, DEVICE_ONLY, "--device") if args.from_file
                           else (DEVICE_ONLY, FROM_ONLY, "--from"))
    for dest in unused:
        if getattr(args, dest) is not None:
            raise UsageError(f"--{dest.replace('_', '-')}: only used with {other}")
    for dest, default in used.items():
        if getattr(args, dest) is None:
            setattr(args, dest, default)


def _from_file(args, console):
    from handfuse_app.calibration.offline import poses_from_recording
    from handfuse_app.calibration.source import load_calibration_source
    from handfuse_app.calibration.static import Stillness, quiet_gyro_threshold
    from handfuse_app.report import count

    loaded = load_calibration_source(args.from_file, acc_lsb_per_g=args.acc_lsb_per_g,
                                     gyro_lsb_per_dps=args.gyro_lsb_per_dps,
                                     rate_hz=args.rate_hz)
    for note in loaded.notes:
        console.say(f"note: {note}")
    imu = loaded.imu
    stillness = Stillness()
    gyro_threshold = None
    if not loaded.gyro_units_known:  # counts of unknown size: judge against its own noise
        gyro_threshold = quiet_gyro_threshold(imu.gyro_dps,
                                              width=int(stillness.window_s * imu.rate_hz))
    found = poses_from_recording(imu, stillness=stillness, gyro_std_threshold=gyro_threshold)
    dropped = f", {found.duplicates} dropped as repeats of a longer one" if found.duplicates else ""
    console.say(f"{args.from_file}: {count(found.segments, 'static segment')}{dropped}; "
                f"{count(len(found.captures), 'distinct pose')}, in seconds from the recording's "
                "start:")
    from handfuse_app.calibration.poses import describe_up

    # a session file's clock is the host's LSL clock (hours since boot): 47848.67 s says
    # nothing about where in the recording a pose was
    t0_s = float(imu.t_s[0]) if len(imu.t_s) else 0.0
    for k, capture in enumerate(found.captures, start=1):
        console.say(f"  pose {k}: {capture.t_start_s - t0_s:.2f}-{capture.t_stop_s - t0_s:.2f} "
                    f"s, {capture.samples} samples, {describe_up(capture.up)}")
    return found.captures, loaded.gyro_units_known, loaded.serial, str(args.from_file)


def _from_device(args, console):
    from drivers.registry import open_driver
    from handfuse_app.calibration.wizard import Wizard, WizardSettings
    from handfuse_app.commands.record import require_kind

    driver = open_driver(args.device)
    # a Kinect URL ran into the poses and ended in a traceback ('no attribute acc_g')
    require_kind("--device", args.device, driver, "imu")
    settings = WizardSettings(poses=args.poses, capture_s=args.capture_s)
    with driver:
        serial = driver.info.get("serial")
        captures = Wizard(driver, console=console, settings=settings).run()
    return captures, serial, args.device
