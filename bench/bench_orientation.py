"""Orientation: handfuse's tilt error next to the ahrs package's Madgwick on the same data.

There is no real recording with optical ground truth here, so two stand-ins:
- simulated sessions, where the simulator knows the true attitude;
- the imucal calibration session (a real sensor put down in six static poses): while the
  sensor rests, the true 'up' in the sensor frame is what its accelerometer reads on
  average, and a good filter's gravity direction stays on it.
Both filters get identical inputs: the samples after handfuse's low-pass and calibration
stages. The baseline is ahrs' Madgwick as a user would call it (its default gain and
start), and with handfuse's gain.
"""

from __future__ import annotations

import json

import numpy as np

SEEDS = (0, 1, 2, 3, 4)
_IMUCAL_RATE_HZ = 204.8
_STATIC_POSES = ("x_p", "x_a", "y_p", "y_a", "z_p", "z_a")
_SETTLE_S = 0.5  # the start of each static pose is left out (the hand just let go)


def _gravity_in_body(quat: np.ndarray) -> np.ndarray:
    """Earth 'up' expressed in the sensor frame, per quaternion (body -> earth)."""
    from pipelines.quaternion import to_matrix

    return to_matrix(quat)[:, 2, :]


def _tilt_error_deg(quat: np.ndarray, up_body: np.ndarray) -> np.ndarray:
    up = up_body / np.linalg.norm(up_body, axis=-1, keepdims=True)
    dot = np.sum(_gravity_in_body(quat) * up, axis=-1)
    return np.degrees(np.arccos(np.clip(dot, -1.0, 1.0)))


def _estimates(recording) -> dict:
    """Quaternions of handfuse (default preset) and of ahrs' Madgwick on the same samples."""
    import ahrs

    from handfuse_app.inputs import fuse
    from pipelines.engine import load_pipeline

    signals = fuse(recording, pipeline_name="default").signals
    imu = signals.imu  # after low-pass and calibration: what the orientation stage saw
    beta = next(step.settings.beta_rad_per_s for step in load_pipeline("default").stages
                if step.stage_name == "madgwick")
    gyro_rad_s, acc_g = np.radians(imu.gyro_dps), imu.acc_g
    return {
        "handfuse": signals.quat,
        "ahrs (its defaults)": ahrs.filters.Madgwick(gyr=gyro_rad_s, acc=acc_g,
                                                     frequency=imu.rate_hz).Q,
        f"ahrs (gain {beta:g})": ahrs.filters.Madgwick(gyr=gyro_rad_s, acc=acc_g,
                                                       frequency=imu.rate_hz, gain=beta).Q,
    }


def _simulated() -> dict:
    from handfuse_app.simulator import simulate_session

    rows = {}
    for plane in ("desk", "air"):
        for seed in SEEDS:
            rec = simulate_session(shape="words", seed=seed, plane=plane)
            truth_up = _gravity_in_body(rec.truth.quat)
            rows[f"{plane} words seed {seed}"] = {
                name: float(np.sqrt(np.mean(_tilt_error_deg(q, truth_up) ** 2)))
                for name, q in _estimates(rec).items()}
    return rows


def _imucal_static(folder) -> dict | None:
    from handfuse_app.samples import ImuStream, Recording

    csv_path = folder / "example_ferraris_session.csv"
    ranges_path = folder / "example_ferraris_session_list.json"
    if not csv_path.exists() or not ranges_path.exists():
        return None
    table = np.genfromtxt(csv_path, delimiter=",", names=True)
    ranges = json.loads(ranges_path.read_text())
    t_s = table["n_samples"] / _IMUCAL_RATE_HZ
    acc_g = np.column_stack([table[f"acc_{a}"] for a in "xyz"]) / 9.80665
    gyro_dps = np.column_stack([table[f"gyr_{a}"] for a in "xyz"])
    rec = Recording(ImuStream(t_s, acc_g, gyro_dps, source=str(csv_path)), None,
                    name="imucal")
    estimates = _estimates(rec)
    settle = int(_SETTLE_S * _IMUCAL_RATE_HZ)
    rows = {}
    for pose in _STATIC_POSES:
        span = slice(ranges[pose]["start"] + settle, ranges[pose]["end"])
        up = acc_g[span].mean(axis=0)  # at rest the accelerometer reads 'up'
        rows[f"imucal static pose {pose}"] = {
            name: float(np.sqrt(np.mean(_tilt_error_deg(q[span], up) ** 2)))
            for name, q in estimates.items()}
    return rows


def _table(title: str, rows: dict) -> None:
    from bench.tables import print_table

    baseline = "ahrs (its defaults)"
    print_table(f"{title} (tilt error RMS, degrees; ratios against '{baseline}')", rows,
                list(next(iter(rows.values()))), baseline, case_width=28, width=22, digits=3)


def main() -> None:
    from pathlib import Path

    _table("Simulated writing, against the simulator's true attitude", _simulated())
    folder = Path(__file__).resolve().parents[2] / "shared" / "data" / "imucal"
    rows = _imucal_static(folder)
    if rows is None:
        print(f"\nimucal static poses: skipped ({folder} is absent)")
        return
    _table("Real sensor at rest (imucal session), against its own accelerometer 'up'", rows)
