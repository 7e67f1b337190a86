"""Offline fusion speed: handfuse's default pipeline against a reference built from
well-known libraries (ahrs Madgwick + filterpy KalmanFilter + scipy filtfilt), on the same
synthetic session, in the same run. Also: cost per hour of recording at several lengths.
"""

from __future__ import annotations

import time

import numpy as np


def _session(duration_s: float, seed: int = 0):
    from handfuse_app.simulator import simulate_session

    return simulate_session(shape="words", seed=seed, duration_s=duration_s,
                            n_random_outages=max(1, int(duration_s // 60)))


def _handfuse(recording) -> float:
    from handfuse_app.inputs import fuse

    start = time.perf_counter()
    fuse(recording, pipeline_name="default")
    return time.perf_counter() - start


def _reference(recording, *, seconds_cap: float) -> tuple[float, float]:
    """The thesis assembled from ahrs + filterpy + scipy, on the first seconds_cap of data.

    Returns (wall seconds, seconds of recording processed); the per-hour cost is scaled.
    """
    import ahrs
    from filterpy.kalman import KalmanFilter
    from scipy import signal

    imu, kinect = recording.imu, recording.kinect
    n = int(np.searchsorted(imu.t_s, imu.t_s[0] + seconds_cap))
    start = time.perf_counter()
    rate_hz = imu.rate_hz
    b, a = signal.butter(2, 6.0 / (0.5 * rate_hz))
    acc = signal.filtfilt(b, a, imu.acc_g[:n], axis=0)
    gyro = signal.filtfilt(b, a, imu.gyro_dps[:n], axis=0)
    q = ahrs.filters.Madgwick(gyr=np.radians(gyro), acc=acc, frequency=rate_hz, gain=0.1).Q
    w, x, y, z = q.T
    rot = np.array([[w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
                    [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
                    [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z]])
    acc_e = np.einsum("ijn,nj->ni", rot, acc) - [0, 0, 1.0]
    held = np.column_stack([np.interp(imu.t_s[:n], kinect.t_s, np.nan_to_num(kinect.pos_m[:, i]))
                            for i in range(3)])
    dt = 1.0 / rate_hz
    for axis in range(3):
        kf = KalmanFilter(dim_x=3, dim_z=2)
        kf.F = np.array([[1, dt, dt * dt / 2], [0, 1, dt], [0, 0, 1]])
        kf.H = np.array([[1.0, 0, 0], [0, 0, 1]])
        g = np.array([[dt * dt / 2], [dt], [1.0]])
        kf.Q = 0.1 * g @ g.T
        kf.R = np.diag([1e-4, 0.01])
        for k in range(n):
            kf.predict()
            kf.update(np.array([held[k, axis], acc_e[k, axis] * 9.80665]))
    return time.perf_counter() - start, imu.t_s[n - 1] - imu.t_s[0]


def main() -> None:
    print("warm-up (compiles and caches the numba kernels on a first run) ...", flush=True)
    _handfuse(_session(60.0))
    hour = _session(3600.0)
    wall = min(_handfuse(hour) for _ in range(2))
    ref_wall, ref_span = _reference(hour, seconds_cap=120.0)
    ref_per_hour = ref_wall * 3600.0 / ref_span
    print(f"1-hour session (200 Hz IMU, 30 Hz Kinect), default pipeline: {wall:.2f} s "
          f"({3600 / wall:.0f}x real time; target <= 1 s)")
    print(f"reference ahrs + filterpy + filtfilt (measured on {ref_span:.0f} s, scaled to 1 h): "
          f"{ref_per_hour:.1f} s -> handfuse is {ref_per_hour / wall:.0f}x faster (target >= 30x)")
    for minutes in (10, 60, 240):
        session = hour if minutes == 60 else _session(60.0 * minutes, seed=minutes)
        t = _handfuse(session)
        print(f"  {minutes:4d} min session: {t:6.2f} s, {t * 60 / minutes:5.2f} s per hour")
