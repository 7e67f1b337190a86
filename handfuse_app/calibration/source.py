"""The IMU stream of a recording to calibrate from, in g and deg/s, and what was assumed.

Reads interchange ``imu.csv``, session files, and multi-pose calibration tables in the
style of imucal (``part,samples,acc_x..acc_z,gyr_x..gyr_z``, no time column). Raw counts
are detected from the accelerometer's magnitude at rest and said so.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from handfuse_app.errors import DataError, UsageError
from handfuse_app.samples import ImuStream

G_MS2 = 9.80665
#: Common accelerometer sensitivities (+-2, 4, 8, 16 g); an estimate within 10 % snaps to one.
STANDARD_ACC_LSB_PER_G = (16384.0, 8192.0, 4096.0, 2048.0)
_TABLE_COLUMNS = ("acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z")


@dataclass(frozen=True)
class CalibrationSource:
    imu: ImuStream  # acceleration in g; gyro in deg/s unless gyro_units_known is False
    gyro_units_known: bool
    serial: str | None
    notes: list[str] = field(default_factory=list)  # what was assumed, for the user


def _read_table(path: Path, *, rate_hz: float) -> ImuStream:
    """An imucal-style table: rows grouped by pose label, ordered by the ``samples`` index."""
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            rows = list(csv.reader(handle))
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    header = [h.strip() for h in rows[0]]
    missing = [c for c in ("samples",) + _TABLE_COLUMNS if c not in header]
    if missing:
        raise DataError(f"{path}: missing column(s) {', '.join(missing)}")
    pick = [header.index(c) for c in ("samples",) + _TABLE_COLUMNS]
    try:
        data = np.array([[float(row[i]) for i in pick] for row in rows[1:] if row], float)
    except (ValueError, IndexError) as exc:
        raise DataError(f"{path}: a row has a missing or non-numeric value ({exc})") from exc
    if data.size == 0 or not np.all(np.isfinite(data)):
        raise DataError(f"{path}: no data rows, or values that are not finite")
    data = data[np.argsort(data[:, 0], kind="stable")]
    if np.any(np.diff(data[:, 0]) <= 0):
        raise DataError(f"{path}: column 'samples' repeats an index")
    return ImuStream(data[:, 0] / rate_hz, data[:, 1:4], data[:, 4:7], source=str(path))


def _read_any(path: Path, *, rate_hz: float) -> tuple[ImuStream, str | None, bool]:
    """(stream, board serial if known, whether it was a table without times)."""
    if not path.exists():
        raise DataError(f"{path}: no such file or directory")
    if path.suffix.lower() == ".csv":
        with open(path, "rb") as handle:
            head = handle.read(4096)
        if b"acc_x" in head:
            return _read_table(path, rate_hz=rate_hz), None, True
        from handfuse_app.interchange import read_imu_csv

        return read_imu_csv(path), None, False
    from handfuse_app.inputs import load_recording_path

    recording = load_recording_path(path)  # a session file or directory
    if recording.imu is None:
        raise DataError(f"{path}: has no IMU stream to calibrate from")
    from profiles.store import recording_serial

    return recording.imu, recording_serial(recording.meta), False


def load_calibration_source(path, *, acc_lsb_per_g: float | None = None,
                            gyro_lsb_per_dps: float | None = None,
                            rate_hz: float = 204.8) -> CalibrationSource:
    """The recording at ``path`` with acceleration in g. ``rate_hz`` is used only for tables
    without a time column (imucal's sessions are 204.8 Hz)."""
    path = Path(path)
    for name, value in (("--acc-lsb-per-g", acc_lsb_per_g),
                        ("--gyro-lsb-per-dps", gyro_lsb_per_dps), ("--rate-hz", rate_hz)):
        if value is not None and not (np.isfinite(value) and value > 0):
            raise UsageError(f"{name}: must be a positive number, got {value}")
    imu, serial, is_table = _read_any(path, rate_hz=rate_hz)
    notes = [f"no time column: assuming {rate_hz:g} Hz (--rate-hz)"] if is_table else []
    acc_factor, gyro_factor, gyro_known = 1.0, 1.0, True
    median_norm = float(np.median(np.linalg.norm(imu.acc_g, axis=1)))
    if acc_lsb_per_g is not None:
        acc_factor = 1.0 / acc_lsb_per_g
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
