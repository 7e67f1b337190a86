"""Recovered calibration errors of `calibrate --from` on seeded simulated nine-pose sessions.

Each session: offsets up to 50 mg, scale errors up to 3 %, cross-axis terms up to 1 %,
3 mg noise, int16 quantisation (8192 LSB/g), gyro bias up to 3 deg/s, 4 s per pose. The
command is run as a user would (on an interchange imu.csv); the profile it saves is compared
with the truth and applied to an unseen static recording of the same board. Baselines
measured in the same run: the six-parameter fit on the same poses, and no calibration.
"""

from __future__ import annotations

import contextlib
import io
import tempfile
from pathlib import Path

import numpy as np

from handfuse_app.calibration.assess import assess
from handfuse_app.calibration.fit import AXIS6, rms_norm_error_mg
from handfuse_app.calibration.offline import poses_from_recording
from handfuse_app.calibration.simulate import (nine_pose_ups, random_sensor_errors,
                                               simulate_session)
from handfuse_app.calibration.static import find_static_segments
from handfuse_app.cli import main as cli_main
from handfuse_app.interchange import write_imu_csv
from profiles.calibration import ImuCalibration
from profiles.store import resolve_calibration

SEEDS = range(100, 110)
TARGETS = {"offset_mg": 1.0, "scale": 0.001, "bias_dps": 0.05, "static_mg": 2.0}


def _errors(cal: ImuCalibration, truth, check) -> dict:
    segments = find_static_segments(check)
    means = np.array([cal.apply_acc(check.acc_g[s.start:s.stop]).mean(axis=0)
                      for s in segments])
    return {"offset_mg": 1000 * np.max(np.abs(cal.offset_g - truth.offset_g)),
            "scale": np.max(np.abs(cal.scale - truth.scale)),
            "bias_dps": np.max(np.abs(cal.gyro_bias_dps - truth.gyro_bias_dps)),
            "static_mg": rms_norm_error_mg(means)}


def _calibrate_with_cli(imu, directory: Path) -> ImuCalibration:
    path = directory / "imu.csv"
    write_imu_csv(path, imu)
    with contextlib.redirect_stdout(io.StringIO()) as out:
        code = cli_main(["calibrate", "--from", str(path), "--profile", "bench", "--yes",
                         "--serial", "SIM", "--profiles-dir", str(directory)])
    if code != 0:
        raise RuntimeError(f"calibrate --from failed ({code}):\n{out.getvalue()}")
    return resolve_calibration("bench", str(directory), "SIM")


def main() -> None:
    rows = {"frosio9 (calibrate --from)": [], "axis6 baseline": [], "uncalibrated": []}
    for seed in SEEDS:
        truth = random_sensor_errors(np.random.default_rng(seed))
        imu = simulate_session(errors=truth, ups=nine_pose_ups(extra=0), seed=seed, hold_s=4.0)
        check = simulate_session(errors=truth,
                                 ups=list(np.random.default_rng(seed + 1000).normal(size=(12, 3))),
                                 seed=seed + 2000, hold_s=3.0)
        with tempfile.TemporaryDirectory() as tmp:
            frosio = _calibrate_with_cli(imu, Path(tmp))
        axis6 = assess(poses_from_recording(imu).captures, model=AXIS6).calibration
        rows["frosio9 (calibrate --from)"].append(_errors(frosio, truth, check))
        rows["axis6 baseline"].append(_errors(axis6, truth, check))
        rows["uncalibrated"].append(_errors(ImuCalibration.identity(), truth, check))
    keys = list(TARGETS)
    print(f"{len(SEEDS)} seeded sessions; worst (and mean) over sessions")
    print(f"{'':28s}" + "".join(f"{k:>22s}" for k in keys))
    print(f"{'target':28s}" + "".join(f"{'< ' + format(TARGETS[k], 'g'):>22s}" for k in keys))
    for name, errors in rows.items():
        cells = []
        for k in keys:
            values = np.array([e[k] for e in errors])
            cells.append(f"{values.max():10.4f} ({values.mean():8.4f})")
        print(f"{name:28s}" + "".join(f"{c:>22s}" for c in cells))
    ours = rows["frosio9 (calibrate --from)"]
    margins = {k: TARGETS[k] / max(e[k] for e in ours) for k in keys}
    print("margin to target (target / worst): "
          + ", ".join(f"{k} x{m:.1f}" for k, m in margins.items()))
    base = rows["axis6 baseline"]
    print("worst error vs axis6 baseline (baseline / ours): "
          + ", ".join(f"{k} x{max(e[k] for e in base) / max(e[k] for e in ours):.1f}"
                      for k in keys))
    print("all targets met" if all(m > 1 for m in margins.values()) else "TARGETS MISSED")
