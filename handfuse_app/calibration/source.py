"""The IMU stream of a recording to calibrate from, in g and deg/s, and what was assumed.

Reads interchange ``imu.csv``, session files, and the two table layouts imucal ships
(no time column): its annotated session (``part,samples,acc_x..acc_z,gyr_x..gyr_z``, raw
counts are detected from the accelerometer's magnitude at rest and said so) and its
Ferraris session (``n_samples,acc_x..acc_z,gyr_x..gyr_z`` in m/s^2 and deg/s, with the pose
sample ranges in a sibling ``<stem>_list.json``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from handfuse_app.errors import DataError, UsageError, number_text
from handfuse_app.samples import ImuStream

G_MS2 = 9.80665
#: Common accelerometer sensitivities (+-2, 4, 8, 16 g); an estimate within 10 % snaps to one.
STANDARD_ACC_LSB_PER_G = (16384.0, 8192.0, 4096.0, 2048.0)
_TABLE_COLUMNS = ("acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z")
#: imucal's section names: six static poses (axis up / down) and three rotations.
STATIC_POSES = ("x_p", "x_a", "y_p", "y_a", "z_p", "z_a")
ROTATIONS = ("x_rot", "y_rot", "z_rot")
#: What the session reader takes as a file (a directory is the other kind of session).
SESSION_SUFFIXES = (".xdf", ".xdfz")
CSV_LAYOUTS = ("handfuse imu.csv (t,ax,ay,az,gx,gy,gz)",
               "imucal annotated session (part,samples,acc_x..acc_z,gyr_x..gyr_z)",
               "imucal Ferraris session (n_samples,acc_x..acc_z,gyr_x..gyr_z in m/s^2, "
               "deg/s)")


@dataclass(frozen=True)
class CalibrationSource:
    imu: ImuStream  # acceleration in g; gyro in deg/s unless gyro_units_known is False
    gyro_units_known: bool
    serial: str | None
    notes: list[str] = field(default_factory=list)  # what was assumed, for the user


@dataclass(frozen=True)
class _Read:
    imu: ImuStream
    serial: str | None = None
    rate_assumed: bool = False  # a table without times: sample index / --rate-hz
    units_fixed: bool = False  # the layout states its units; imu is already in g, deg/s
    notes: tuple[str, ...] = ()


def _read_table(path: Path, index_column: str, *, rate_hz: float) -> ImuStream:
    """An imucal table: rows ordered by the sample index column, channels as recorded."""
    from handfuse_app.interchange import _columns, _parse_matrix, _read_table as read_csv

    header, body, header_line = read_csv(path)
    names = (index_column,) + _TABLE_COLUMNS
    index = _columns(path, header, names)
    data = _parse_matrix(path, None, index, header_line, len(header), body=body)
    if data.size == 0:
        raise DataError(f"{path}: no data rows after the header")
    data = data[np.argsort(data[:, 0], kind="stable")]
    if np.any(np.diff(data[:, 0]) <= 0):
        raise DataError(f"{path}: column '{index_column}' repeats an index")
    return ImuStream(data[:, 0] / rate_hz, data[:, 1:4], data[:, 4:7], source=str(path))


def _section_list(path: Path, csv_path: Path, first: int, last: int) -> dict[str, range]:
    """imucal's section list: {name: {"start": i, "end": j}}, j exclusive, in the table's
    sample index; every name known, no two sections overlapping, all inside the table."""
    def no_repeats(pairs):
        names = [name for name, _ in pairs]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise DataError(f"{path}: section(s) {', '.join(repeated)} given more than once")
        return dict(pairs)

    try:
        raw = json.loads(path.read_text(encoding="utf-8-sig"), object_pairs_hook=no_repeats)
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    except (ValueError, UnicodeDecodeError) as exc:  # JSONDecodeError is a ValueError
        raise DataError(f"{path}: not valid JSON ({exc})") from exc
    known = STATIC_POSES + ROTATIONS
    if not isinstance(raw, dict):
        raise DataError(f"{path}: expected an object of sections {{name: {{start, end}}}}")
    sections = {}
    for name, value in raw.items():
        if name not in known:
            raise DataError(f"{path}: unknown section '{name}' (expected {', '.join(known)})")
        bounds = [value.get(k) if isinstance(value, dict) else None for k in ("start", "end")]
        if not all(isinstance(b, int) and not isinstance(b, bool) for b in bounds):
            raise DataError(f"{path}: section '{name}' needs whole-number 'start' and 'end'")
        start, end = bounds
        if not start < end:
            raise DataError(f"{path}: section '{name}' is empty (start {start} >= end {end})")
        if start < first or end > last + 1:
            raise DataError(f"{path}: section '{name}' ({start}-{end}) reaches beyond "
                            f"{csv_path.name}, whose samples are {first}-{last}")
        sections[name] = range(start, end)
    ordered = sorted(sections.items(), key=lambda item: item[1].start)
    for (name_a, a), (name_b, b) in zip(ordered, ordered[1:]):
        if b.start < a.stop:
            raise DataError(f"{path}: sections '{name_a}' ({a.start}-{a.stop}) and "
                            f"'{name_b}' ({b.start}-{b.stop}) overlap")
    if not any(name in sections for name in STATIC_POSES):
        raise DataError(f"{path}: no static pose section ({', '.join(STATIC_POSES)})")
    return sections


def _read_ferraris(path: Path, *, rate_hz: float) -> _Read:
    """imucal's Ferraris session, converted to g; only its labelled static poses are kept
    when the sibling section list exists, else the whole recording (poses found as still)."""
    imu = _read_table(path, "n_samples", rate_hz=rate_hz)
    acc_g = imu.acc_g / G_MS2
    median_norm = float(np.median(np.linalg.norm(acc_g, axis=1)))
    if not 0.7 < median_norm < 1.3:  # a misnamed raw or g table would fit nonsense
        raise DataError(f"{path}: the n_samples layout is imucal's m/s^2, but the median |a| "
                        f"is {number_text(median_norm * G_MS2, 3)} (expected about 9.8)")
    imu = ImuStream(imu.t_s, acc_g, imu.gyro_dps, source=imu.source)
    notes = [f"imucal Ferraris layout: accelerometer in m/s^2 (dividing by {G_MS2}), "
             "gyroscope in deg/s"]
    list_path = path.with_name(f"{path.stem}_list.json")
    if not list_path.is_file():
        notes.append(f"no {list_path.name} beside it: the poses are the static segments "
                     "found in the whole recording")
        return _Read(imu, rate_assumed=True, units_fixed=True, notes=tuple(notes))
    index = np.rint(imu.t_s * rate_hz).astype(np.int64)  # n_samples back, exactly
    sections = _section_list(list_path, path, int(index[0]), int(index[-1]))
    keep = np.zeros(len(imu), bool)
    for name in (n for n in STATIC_POSES if n in sections):
        rows = (index >= sections[name].start) & (index < sections[name].stop)
        if not rows.any():  # the index column has a gap there
            raise DataError(f"{list_path}: section '{name}' holds no rows of {path.name}")
        keep |= rows
    poses = [n for n in STATIC_POSES if n in sections]
    rotations = [n for n in ROTATIONS if n in sections]
    # Rows outside the static poses (moves, rotations) are cut out; the gaps between the
    # kept ranges read as moves to the static-segment finder, so poses stay apart.
    notes.append(f"poses labelled in {list_path.name}: {', '.join(poses)}; "
                 f"{int((~keep).sum())} other row(s) left out"
                 + (f" (rotations {', '.join(rotations)} are not static poses)"
                    if rotations else ""))
    return _Read(imu.slice(keep), rate_assumed=True, units_fixed=True, notes=tuple(notes))


def _read_any(path: Path, *, rate_hz: float) -> _Read:
    if not path.exists():
        raise DataError(f"{path}: no such file or directory")
    if path.suffix.lower() == ".csv":
        from handfuse_app.interchange import IMU_COLUMNS, _read_header, read_imu_csv

        header, _ = _read_header(path)
        has = set(header)
        if set(IMU_COLUMNS) <= has:
            return _Read(read_imu_csv(path))
        if set(_TABLE_COLUMNS) <= has and "samples" in has:
            return _Read(_read_table(path, "samples", rate_hz=rate_hz), rate_assumed=True)
        if set(_TABLE_COLUMNS) <= has and "n_samples" in has:
            return _read_ferraris(path, rate_hz=rate_hz)
        shown = ",".join(header)
        shown = shown if len(shown) <= 60 else shown[:57] + "..."
        raise DataError(f"{path}: header '{shown}' is not a layout calibrate reads; "
                        f"expected {'; '.join(CSV_LAYOUTS)}")
    if not path.is_dir() and path.suffix.lower() not in SESSION_SUFFIXES:
        # the session reader names only sessions: calibrate's CSV tables went unmentioned
        raise DataError(f"{path}: not a recording calibrate reads; expected a session .xdf, "
                        "a directory with imu.csv, or a .csv in one of these layouts: "
                        f"{'; '.join(CSV_LAYOUTS)}")
    from handfuse_app.inputs import load_recording_path

    recording = load_recording_path(path)  # a session file or directory
    if recording.imu is None:
        # a recorder that heard nothing from its board still writes the (empty) stream
        empty = any(s.get("type") == "IMU" for s in recording.meta.get("streams", []))
        raise DataError(f"{path}: " + ("its IMU stream holds no samples to calibrate from"
                                       if empty else "has no IMU stream to calibrate from"))
    from profiles.store import recording_serial

    return _Read(recording.imu, serial=recording_serial(recording.meta))


_MAX_RATE_HZ = 10_000.0


def load_calibration_source(path, *, acc_lsb_per_g: float | None = None,
                            gyro_lsb_per_dps: float | None = None,
                            rate_hz: float = 204.8) -> CalibrationSource:
    """The recording at ``path`` with acceleration in g. ``rate_hz`` is used only for tables
    without a time column (imucal's sessions are 204.8 Hz)."""
    path = Path(path)
    for name, value in (("--acc-lsb-per-g", acc_lsb_per_g),
                        ("--gyro-lsb-per-dps", gyro_lsb_per_dps), ("--rate-hz", rate_hz)):
        if value is not None and not (np.isfinite(value) and value > 0):
            raise UsageError(f"{name}: must be a positive number, got {number_text(value)}")
    if not rate_hz <= _MAX_RATE_HZ:  # 1e9 Hz made every pose a few nanoseconds long
        raise UsageError(f"--rate-hz: must be at most {_MAX_RATE_HZ:g} Hz (a wrist IMU "
                         f"samples at 50-1000 Hz), got {number_text(rate_hz)}")
    read = _read_any(path, rate_hz=rate_hz)
    imu, serial = read.imu, read.serial
    if len(imu) < 2:  # no sample rate to find stillness over: a NaN window, a traceback
        raise DataError(f"{path}: {'no IMU samples' if len(imu) == 0 else 'only 1 IMU sample'}"
                        "; each pose needs a few seconds of them, held still")
    notes = [f"no time column: assuming {rate_hz:g} Hz (--rate-hz)"] if read.rate_assumed else []
    notes += read.notes
    if read.units_fixed:
        given = [name for name, value in (("--acc-lsb-per-g", acc_lsb_per_g),
                                          ("--gyro-lsb-per-dps", gyro_lsb_per_dps))
                 if value is not None]
        if given:
            raise UsageError(f"{' and '.join(given)}: {path} is not in raw counts (its layout "
                             "states m/s^2 and deg/s)")
        return CalibrationSource(imu=imu, gyro_units_known=True, serial=serial, notes=notes)
    acc_factor, gyro_factor, gyro_known = 1.0, 1.0, True
    median_norm = float(np.median(np.linalg.norm(imu.acc_g, axis=1)))
    if acc_lsb_per_g is not None:
        acc_factor = 1.0 / acc_lsb_per_g
        # a wrong sensitivity scales the noise past the stillness test too: 'found 0 distinct
        # static poses ... (hold each orientation still ...)' blamed the poses, not the flag
        median_g = median_norm * acc_factor
        if not 0.5 < median_g < 2.0:
            raise UsageError(f"--acc-lsb-per-g {number_text(acc_lsb_per_g)}: {path} then "
                             f"reads a median |a| of {number_text(median_g, 3)} g, not about "
                             f"1 g (its median is {number_text(median_norm, 4)} as recorded)")
    elif 7.0 < median_norm < 13.0:
        acc_factor = 1.0 / G_MS2
        notes.append(f"accelerometer looks like m/s^2 (median |a| = {median_norm:.2f}); "
                     f"dividing by {G_MS2}")
    elif median_norm > 20.0:
        nearest = min(STANDARD_ACC_LSB_PER_G, key=lambda lsb: abs(lsb - median_norm))
        lsb = nearest if abs(nearest - median_norm) < 0.1 * nearest else median_norm
        acc_factor = 1.0 / lsb
        gyro_known = gyro_lsb_per_dps is not None
        notes.append(f"accelerometer looks like raw counts (median |a| = {median_norm:.0f}); "
                     f"assuming {lsb:g} counts per g (set --acc-lsb-per-g to override)")
        if not gyro_known:
            notes.append("gyroscope in raw counts of unknown sensitivity: its bias is not "
                         "calibrated (set --gyro-lsb-per-dps)")
    if gyro_lsb_per_dps is not None:
        gyro_factor = 1.0 / gyro_lsb_per_dps
    imu = ImuStream(imu.t_s, np.asarray(imu.acc_g, float) * acc_factor,
                    np.asarray(imu.gyro_dps, float) * gyro_factor, imu.mag, imu.seq, imu.source)
    return CalibrationSource(imu=imu, gyro_units_known=gyro_known, serial=serial, notes=notes)
