"""Command-line inputs: the shared flags, loading a recording, running the pipeline.

fuse, export, plot and evaluate accept the same inputs (DESIGN.md section 5):
a SESSION (an .xdf file or a directory with imu.csv / kinect.csv), or --imu / --kinect
interchange files, or --utd INERTIAL.mat SKELETON.mat.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass
from pathlib import Path

from handfuse_app.errors import DataError, UsageError, one_line


def add_input_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("session", type="path", nargs="?", metavar="SESSION",
                        help="a session: .xdf file, or a directory with imu.csv and kinect.csv")
    parser.add_argument("--imu", type="path", metavar="F", help="interchange imu.csv")
    parser.add_argument("--kinect", type="path", metavar="F", help="interchange kinect.csv")
    parser.add_argument("--utd", type="path", nargs=2, metavar=("INERTIAL.mat", "SKELETON.mat"),
                        help="a UTD-MHAD trial (right-wrist IMU + skeleton)")
    parser.add_argument("--pipeline", type="path", default=None, metavar="NAME|PATH",
                        help="preset (default, thesis, live) or a pipeline YAML file "
                             "(default: default, or live with --mode live)")
    parser.add_argument("--mode", choices=("offline", "live"), default=None,
                        help="offline (smoothed) or live (strictly causal); default: offline, "
                             "or live for the live preset")
    parser.add_argument("--profile", metavar="NAME",
                        help="calibration profile to apply: NAME, NAME@SERIAL or NAME#N (the "
                             "newest calibration for the board unless one is named)")
    parser.add_argument("--profiles-dir", type="path", metavar="DIR",
                        help="profile directory (default: $HANDFUSE_PROFILES or the per-user "
                             "config directory)")


def load_recording_path(path) -> "Recording":  # noqa: F821
    """A session file (.xdf) or a directory holding imu.csv and/or kinect.csv."""
    path = Path(path)
    try:
        os.stat(path)
    except OSError as exc:  # a link loop or a too-long name is not "no such file"
        raise DataError(f"{path}: {(exc.strerror or 'cannot be read').lower()}") from exc
    if path.is_dir():
        recording = _load_session_dir(path)
        # as for --imu/--kinect: on two clocks the fusion ran without a word ("pen down 0%")
        if recording.imu is not None and recording.kinect is not None:
            _check_overlap(recording.imu, recording.kinect)
        return recording
    if path.suffix.lower() in (".xdf", ".xdfz"):
        from handfuse_app.session_xdf import read_session

        return read_session(path)
    if path.suffix.lower() == ".csv":
        raise DataError(f"{path}: a single CSV is not a session; {_single_csv_hint(path)}")
    if path.suffix.lower() == ".mat":  # as the Try-it trials are named
        raise DataError(f"{path}: a UTD-MHAD trial is given as --utd INERTIAL.mat "
                        "SKELETON.mat")
    raise DataError(f"{path}: unknown session format (expected .xdf or a directory with "
                    "imu.csv / kinect.csv)")


def _single_csv_hint(path: Path) -> str:
    """What to give instead: "use --imu and/or --kinect" sent the owner of a fused
    trajectory on to "missing column(s) ax, ay, ...", as a trajectory is no recording."""
    from handfuse_app.interchange import csv_kind

    kind = csv_kind(path)
    if kind in ("imu", "kinect") and (path.parent / "imu.csv").is_file() \
            and (path.parent / "kinect.csv").is_file():
        return f"the session is the directory holding it: {path.parent}"
    if kind == "trajectory":
        return ("it is a fused trajectory (what fuse and export --csv write): give the "
                "recording it was fused from")
    if kind == "imu":
        return f"use --imu {path} (with --kinect for the Kinect's file)"
    if kind == "kinect":
        return f"use --imu imu.csv --kinect {path}"
    return "use --imu and/or --kinect"


def _load_session_dir(path: Path) -> "Recording":  # noqa: F821
    from handfuse_app import interchange
    from handfuse_app.samples import Recording

    simulated = path / "truth.csv"
    if simulated.exists():
        try:
            from handfuse_app.simulator import load_session_dir
        except ImportError:
            load_session_dir = None
        if load_session_dir is not None:
            return load_session_dir(path)
    imu_path, kinect_path = path / "imu.csv", path / "kinect.csv"
    if not imu_path.exists() and not kinect_path.exists():
        raise DataError(f"{path}: directory has neither imu.csv nor kinect.csv")
    imu = interchange.read_imu_csv(imu_path) if imu_path.exists() else None
    kinect = interchange.read_kinect_csv(kinect_path) if kinect_path.exists() else None
    return Recording(imu, kinect, name=path.name)


def load_recording(args) -> "Recording":  # noqa: F821
    from handfuse_app import interchange
    from handfuse_app.samples import Recording

    given = [name for name, value in (("SESSION", args.session), ("--utd", args.utd))
             if value] + (["--imu/--kinect"] if (args.imu or args.kinect) else [])
    if len(given) > 1:
        both = " and ".join(given) if len(given) == 2 else \
            f"{', '.join(given[:-1])} and {given[-1]}"
        raise UsageError(f"give one input, not {len(given)}: {both} were given")
    if not given:
        raise UsageError("no input: give a SESSION, --imu/--kinect files or --utd INERTIAL "
                         "SKELETON")
    if args.session:
        return _as_given(load_recording_path(args.session), args.session)
    if args.utd:
        from handfuse_app.utd_mhad import load_utd

        return load_utd(*args.utd)
    if not args.imu:
        raise UsageError("--kinect needs --imu as well (Kinect-only fusion has nothing to "
                         "fuse); give --imu imu.csv")
    imu = interchange.read_imu_csv(args.imu)
    kinect = interchange.read_kinect_csv(args.kinect) if args.kinect else None
    if kinect is not None:
        _check_overlap(imu, kinect)
    return Recording(imu, kinect, meta={"input": str(args.imu)}, name=Path(args.imu).stem)


def _as_given(recording, path) -> "Recording":  # noqa: F821
    """The recording, named in messages by the path the user gave: its name is the last
    part only ('words', for 'export runs/monday/words'). A batch names its sessions by
    their names, as their outputs are."""
    from dataclasses import replace

    return replace(recording, meta={**recording.meta, "input": str(path)})


def input_label(recording) -> str:
    """What messages call the input: the path the user gave, else the recording's name."""
    return (recording.meta or {}).get("input", recording.name)


def _check_overlap(imu, kinect) -> None:
    if kinect.t_s[-1] < imu.t_s[0] or kinect.t_s[0] > imu.t_s[-1]:
        raise DataError(f"{kinect.source}: times {kinect.t_s[0]:.3f}-{kinect.t_s[-1]:.3f} s do "
                        f"not overlap {imu.source} ({imu.t_s[0]:.3f}-{imu.t_s[-1]:.3f} s); "
                        "both files must use the same clock")


@dataclass(frozen=True)
class FusionResult:
    recording: object
    signals: object  # pipelines.signals.Signals after the last stage
    pipeline: object

    @property
    def trajectory(self):
        return self.signals.trajectory


def calibration_from_args(args, recording, *, say=None):
    """The calibration --profile names for the recording's board, else the one `record
    --profile` stored in the session (recorded_calibration); say(text) is given one line
    on which one that is."""
    from profiles.calibration import ImuCalibration

    meta = recording.meta if recording is not None else {}
    stored = recorded_calibration(meta)
    if getattr(args, "profile", None) is None:  # --profile "" is a bad name, not none
        if stored is None:
            return ImuCalibration.identity()
        calibration, name = stored
        text = (f"calibration: stored with the recording (profile '{name}'); "
                "--profile default fuses without it")
    else:
        import numpy as np

        from profiles.store import recording_serial, resolve_calibration_described

        serial = recording_serial(meta) if recording is not None else None
        calibration, text = resolve_calibration_described(args.profile, args.profiles_dir,
                                                          serial=serial)
        if stored is not None:
            same = all(np.allclose(getattr(calibration, f), getattr(stored[0], f), atol=1e-6)
                       for f in ("offset_g", "scale", "gyro_bias_dps"))
            text += (", as stored with the recording" if same else
                     f", in place of the one stored with the recording ('{stored[1]}')")
    if say is not None:
        say(text)
    return calibration


def recorded_calibration(meta: dict):
    """(calibration, profile name) that `record --profile` stored in a session's IMU
    header (meta 'profile', as read_session gives it), or None where there is none. It
    was the profile's calibration for the recording's board when it was recorded: later
    calibrations into the same profile do not change what the session was recorded with."""
    desc = meta.get("profile")
    if not desc:
        return None
    from profiles.calibration import ImuCalibration
    from profiles.schema import gyro_bias_problem, offset_problem, scale_problem

    name = str(desc.get("name", "")) if isinstance(desc, dict) else ""
    if isinstance(desc, dict) and not {"accelerometer", "gyroscope"} & desc.keys():
        return None  # a name alone: nothing to apply
    where = f"{meta.get('path', 'the session')}: the calibration stored with it ('{name}')"
    try:
        acc, gyro = desc["accelerometer"], desc["gyroscope"]
        offset_g = _numbers(acc["offset_g"], 3)
        scale = _numbers(acc["scale"], 9).reshape(3, 3)
        bias_dps = _numbers(gyro["bias_dps"], 3)
    except (KeyError, TypeError, ValueError) as exc:
        raise DataError(f"{where} is damaged ({one_line(exc)}); --profile NAME gives "
                        "another, --profile default none") from exc
    for what, problem in (("its offset", offset_problem(offset_g)),
                          ("its scale matrix", scale_problem(scale)),
                          ("its gyro bias", gyro_bias_problem(bias_dps))):
        if problem:
            raise DataError(f"{where}: {what} {problem}; --profile NAME gives another, "
                            "--profile default none")
    return ImuCalibration(offset_g, scale, bias_dps), name


def _numbers(text, count: int):
    """count finite numbers from a header's space-separated text."""
    import numpy as np

    values = np.array([float(x) for x in str(text).split()])
    if values.size != count or not np.all(np.isfinite(values)):
        raise ValueError(f"expected {count} finite numbers, got {str(text)[:40]!r}")
    return values


def fusion_pipeline(pipeline_name: str):
    """The pipeline a name or file gives, refused (ConfigError) when it cannot make a
    trajectory."""
    from pipelines.engine import load_pipeline

    pipeline = load_pipeline(pipeline_name)
    if "kalman" not in pipeline.stage_names:  # the only stage that makes a trajectory
        from handfuse_app.errors import ConfigError

        raise ConfigError(f"{pipeline.source}: stages: no 'kalman' stage, so the pipeline "
                          "would produce no trajectory")
    return pipeline


def fuse(recording, *, pipeline_name: str = "default", mode: str | None = None,
         calibration=None, pipeline=None) -> FusionResult:
    """Run a pipeline on a recording (the library entry point behind `fuse`): the one
    pipeline_name gives, or an already loaded `pipeline`."""
    from pipelines.signals import Signals
    from profiles.calibration import ImuCalibration

    if pipeline is None:
        pipeline = fusion_pipeline(pipeline_name)
    mode = resolved_mode(pipeline, mode)
    require_imu(recording)
    signals = Signals(recording.imu, recording.kinect, mode=mode,
                      calibration=calibration or ImuCalibration.identity())
    return FusionResult(recording, pipeline.run(signals), pipeline)


def resolved_mode(pipeline, mode: str | None) -> str:
    """--mode as given, else live for the live preset and offline for any other."""
    if mode is not None:
        return mode
    return "live" if pipeline.name == "live" else "offline"


def session_file_warnings(recording) -> list[str]:
    """A session file read only in part (cut off at the end, or damaged bytes skipped),
    or never closed."""
    warnings = []
    meta = recording.meta or {}
    if meta.get("damage_warning"):
        warnings.append(meta["damage_warning"])
    if meta.get("truncated"):
        path = meta.get("path", recording.name)
        warnings.append(f"{path}: the session file is cut off (a recorder stopped abruptly); "
                        f"its whole samples were read ('handfuse-capture repair {path}' "
                        "writes a closed copy)")
    elif meta.get("unclosed"):  # ended between two chunks: not cut off, but never closed
        path = meta.get("path", recording.name)
        # beside damage skipped, 'every sample in it was read' contradicted that line
        read = "the rest of it was read" if meta.get("damage_warning") else \
            "every sample in it was read"
        warnings.append(f"{path}: the session file was not closed (a recorder stopped "
                        f"abruptly, or is still recording); {read} "
                        f"('handfuse-capture repair {path}' writes a closed copy)")
    return warnings


def require_imu(recording) -> None:
    """DataError unless the recording has the IMU samples fusion needs; a session file
    is named with what it does hold."""
    meta = recording.meta or {}
    if recording.imu is None:
        if "path" in meta:  # a session file
            raise DataError(f"{meta['path']}: no IMU samples to fuse ({_session_holds(meta)})")
        raise DataError(f"{input_label(recording)}: no IMU data; fusion needs at least "
                        "imu.csv")
    if len(recording.imu) < 10:
        from handfuse_app.report import count

        raise DataError(f"{recording.imu.source}: only "
                        f"{count(len(recording.imu), 'IMU sample')}; need at least 10")
    import numpy as np  # here, not at the top: `--help` must not pay for numpy

    for what, values in (("accelerometer", recording.imu.acc_g),
                         ("gyroscope", recording.imu.gyro_dps)):
        if not np.isfinite(values).all():  # every reader refuses these; a last guard
            row = int(np.argmax(~np.all(np.isfinite(values), axis=1)))
            raise DataError(f"{recording.imu.source}: IMU sample {row}: the {what} reading "
                            "is not a finite number")


def _session_holds(meta: dict) -> str:
    streams = meta.get("streams") or []
    if not streams:
        size = meta.get("size_bytes")
        return f"no stream header in its {size} bytes" if size is not None else \
            "no stream header"
    return "streams: " + ", ".join(f"{s.get('type') or '?'} {s.get('sample_count', 0)} samples"
                                   for s in streams)


def input_warnings(recording, *, live: bool = False) -> list[str]:
    """What a user should know about the input before trusting the output (fused live or
    offline)."""
    warnings = session_file_warnings(recording)
    if (recording.meta or {}).get("trial_mismatch"):
        warnings.append(recording.meta["trial_mismatch"])
    kinects = (recording.meta or {}).get("kinect_streams") or ()
    if len(kinects) > 1:  # the first was fused without a word
        names = ", ".join(f"'{k.source}'" for k in kinects)
        warnings.append(f"{input_label(recording)}: {len(kinects)} Kinect streams ({names}): "
                        f"fused with the first, '{kinects[0].source}'")
    if recording.kinect is None and live:  # the live filter starts at a frame
        warnings.append(f"{input_label(recording)}: no Kinect track: live mode gives no "
                        "positions, only the orientation (it places the IMU by the Kinect; "
                        "offline, without --mode live, dead-reckons the IMU alone)")
    elif recording.kinect is None:
        warnings.append(f"{input_label(recording)}: no Kinect track: positions are IMU dead "
                        "reckoning and drift within seconds (orientation is reliable)")
    short = _span_mismatch(recording.imu, recording.kinect)
    if short:
        warnings.append(short)
    if recording.imu is not None and _gyro_looks_like_rad_s(recording.imu):
        warnings.append(f"{recording.imu.source}: the hand moves but the gyroscope never "
                        "reads 3: it looks like rad/s, and imu.csv wants deg/s (multiply by "
                        "57.2958)")
    return warnings


def _span_mismatch(imu, kinect) -> str | None:
    """Where one stream covers less than half of the other's time: a file cut short or the
    wrong pair of files (an imu.csv of 0.4 s beside a 12-s kinect.csv was fused over its
    0.4 s without a word: rows are the IMU's samples)."""
    if imu is None or kinect is None or len(imu) < 2 or len(kinect) < 2:
        return None
    imu_s, kinect_s = imu.t_s[-1] - imu.t_s[0], kinect.t_s[-1] - kinect.t_s[0]
    shorter, longer = sorted([(imu_s, imu), (kinect_s, kinect)], key=lambda pair: pair[0])
    if shorter[0] >= 0.5 * longer[0]:
        return None
    return (f"{shorter[1].source} spans {shorter[1].t_s[0]:.2f}-{shorter[1].t_s[-1]:.2f} s, "
            f"{longer[1].source} {longer[1].t_s[0]:.2f}-{longer[1].t_s[-1]:.2f} s: the "
            "fused track holds only where both run (a file cut short, or not one "
            "session's pair?)")


def _gyro_looks_like_rad_s(imu) -> bool:
    """The accelerometer sees the hand move while the angular rate stays tiny: a gyroscope
    in rad/s (a wrist writing turns at 10-20 deg/s, which reads 0.2-0.3 in rad/s; a
    sensor at rest reads its noise on both)."""
    if len(imu) < 20:
        return False
    import numpy as np

    from handfuse_app.rows import norms

    moving_g = np.percentile(norms(imu.acc_g - np.median(imu.acc_g, axis=0)), 99)
    return bool(moving_g > 0.05 and np.percentile(norms(imu.gyro_dps), 99.9) < 3.0)


def fuse_from_args(args, *, check_outputs=None) -> FusionResult:
    """Load and fuse the input the shared flags name. check_outputs() runs once the input,
    the pipeline and the profile have been read, before the fusion: a bad one is named
    before an output that exists (the user told to add --force learnt only then that the
    input was bad, or the pipeline file mistyped)."""
    import sys

    recording = load_recording(args)
    require_imu(recording)  # before the warnings: an unusable input is one error line
    pipeline = fusion_pipeline(args.pipeline)
    said = []  # which calibration: told after the warnings, as before
    calibration = calibration_from_args(args, recording, say=said.append)
    if check_outputs is not None:
        check_outputs()
    for warning in input_warnings(recording,
                                  live=resolved_mode(pipeline, args.mode) == "live"):
        sys.stderr.write(f"warning: {warning}\n")
    for line in said:
        print(line)
    result = fuse(recording, pipeline=pipeline, mode=args.mode, calibration=calibration)
    for warning in stage_warnings(result):
        sys.stderr.write(f"warning: {warning}\n")
    return result


def stage_warnings(result: FusionResult) -> list[str]:
    """What the pipeline's stages had to say, each naming the pipeline file; and that the
    default preset run causally is not the live preset (simulated words seed 1 with two
    outages: pen-down 1.92 cm against the live preset's 1.81), nor the live preset run
    offline the default (no smoother: 1.05 cm against 0.70)."""
    from handfuse_app.report import pipeline_file

    warnings = [f"{result.pipeline.source}: {w}" for w in result.signals.warnings]
    preset = pipeline_file(result.pipeline) is None
    if result.signals.causal and result.pipeline.name == "default" and preset:
        warnings.append("--pipeline default --mode live runs the offline preset's settings "
                        "causally; the live preset is tuned for that (--mode live alone)")
    if not result.signals.causal and result.pipeline.name == "live" and preset:
        warnings.append("--pipeline live --mode offline runs the live preset's settings "
                        "offline, its smoother off; the default preset is tuned for that (no "
                        "--pipeline)")
    return warnings
