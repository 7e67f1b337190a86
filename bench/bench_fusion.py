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


def _write_files(recording, folder):
    """The session as XDF (the native format) and as interchange CSV."""
    from handfuse_app.interchange import write_imu_csv, write_kinect_csv
    from handfuse_app.session_xdf import IMU_CHANNELS, MOCAP_CHANNELS, SessionWriter

    imu, kinect = recording.imu, recording.kinect
    xdf = folder / "hour.xdf"
    with SessionWriter(str(xdf)) as writer:
        imu_id = writer.add_stream(name="IMU", type="IMU", channels=IMU_CHANNELS, rate_hz=200)
        kin_id = writer.add_stream(name="Kinect", type="Mocap", channels=MOCAP_CHANNELS,
                                   rate_hz=30)
        values = np.column_stack([imu.acc_g, imu.gyro_dps, np.zeros((len(imu), 3)),
                                  np.arange(len(imu))])
        writer.append(imu_id, imu.t_s, values)
        writer.append(kin_id, kinect.t_s, np.column_stack([kinect.pos_m, kinect.state]))
    write_imu_csv(folder / "imu.csv", imu)
    write_kinect_csv(folder / "kinect.csv", kinect)
    return xdf, folder


def _from_file(path) -> float:
    from handfuse_app.inputs import fuse, load_recording_path

    start = time.perf_counter()
    fuse(load_recording_path(path), pipeline_name="default")
    return time.perf_counter() - start


_PEAK_SCRIPT = """
import sys
from handfuse_app.inputs import fuse, load_recording_path
fuse(load_recording_path(sys.argv[1]), pipeline_name="default")
# VmHWM, not ru_maxrss: Linux carries ru_maxrss over from the (large) parent across exec
print([line.split()[1] for line in open("/proc/self/status") if line.startswith("VmHWM")][0])
"""


def _peak_memory_mb(path) -> float:
    """Peak resident memory of a fresh process that reads and fuses the file."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _PEAK_SCRIPT, str(path)], check=True,
                         capture_output=True, text=True).stdout
    return int(out.strip().splitlines()[-1]) / 1024.0  # kB -> MB


_IMPORT_SCRIPT = """
import handfuse_app.inputs, pipelines.kernels, scipy.signal, scipy.interpolate
print([line.split()[1] for line in open("/proc/self/status") if line.startswith("VmHWM")][0])
"""


def _import_memory_mb() -> float:
    """The same for the imports alone (numba, scipy...): the floor of any run."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _IMPORT_SCRIPT], check=True,
                         capture_output=True, text=True).stdout
    return int(out.strip().splitlines()[-1]) / 1024.0


def _live_latency(recording, seconds: float = 120.0) -> tuple[np.ndarray, np.ndarray]:
    """Per-IMU-sample processing time of the streaming fuser, and of the per-sample loop a
    user would write with ahrs + filterpy (Madgwick update + three Kalman updates)."""
    import ahrs
    from filterpy.kalman import KalmanFilter

    from pipelines.live import LiveFuser

    imu, kinect = recording.imu, recording.kinect
    n = int(np.searchsorted(imu.t_s, imu.t_s[0] + seconds))
    fuser = LiveFuser("live")
    ours = np.empty(n)
    k = 0
    for i in range(n):
        k_end = int(np.searchsorted(kinect.t_s, imu.t_s[i], side="right"))
        start = time.perf_counter()
        if k_end > k:
            fuser.push_kinect(kinect.slice(slice(k, k_end)))
            k = k_end
        fuser.push_imu(imu.slice(slice(i, i + 1)))
        ours[i] = time.perf_counter() - start
    madgwick = ahrs.filters.Madgwick(frequency=200.0, gain=0.05)
    filters = []
    dt = 1 / 200.0
    for _ in range(3):
        kf = KalmanFilter(dim_x=3, dim_z=1)
        kf.F = np.array([[1, dt, dt * dt / 2], [0, 1, dt], [0, 0, 1]])
        kf.H = np.array([[1.0, 0, 0]])
        filters.append(kf)
    q = np.array([1.0, 0, 0, 0])
    reference = np.empty(n)
    for i in range(n):
        start = time.perf_counter()
        q = madgwick.updateIMU(q, np.radians(imu.gyro_dps[i]), imu.acc_g[i])
        for kf in filters:
            kf.predict()
            kf.update(np.array([0.0]))
        reference[i] = time.perf_counter() - start
    return ours, reference


def main() -> None:
    import tempfile
    from pathlib import Path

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
    print("cost per hour of recording (in memory, default pipeline):")
    for minutes in (10, 60, 240):
        session = hour if minutes == 60 else _session(60.0 * minutes, seed=minutes)
        t = _handfuse(session)
        print(f"  {minutes:4d} min session: {t:6.2f} s, {t * 60 / minutes:5.2f} s per hour")
    with tempfile.TemporaryDirectory() as tmp:
        xdf, folder = _write_files(hour, Path(tmp))
        t_xdf = min(_from_file(xdf) for _ in range(2))
        t_csv = min(_from_file(folder) for _ in range(2))
        print(f"1-hour session from its XDF session file: {t_xdf:.2f} s (target <= 1 s); from "
              f"interchange CSV: {t_csv:.2f} s (target <= 2 s)")
        print(f"peak memory, 1-hour session from XDF: {_peak_memory_mb(xdf):.0f} MB "
              f"(target <= 500 MB); of which the imports alone: {_import_memory_mb():.0f} MB")
    ours, reference = _live_latency(hour)
    p50, p99 = np.percentile(ours, [50, 99]) * 1e3
    r50, r99 = np.percentile(reference, [50, 99]) * 1e3
    print(f"live, per IMU sample (streaming LiveFuser, 120 s of samples pushed one at a time): "
          f"p50 {p50:.3f} ms, p99 {p99:.3f} ms (target p99 <= 1 ms)")
    print(f"  baseline per-sample ahrs Madgwick + 3 filterpy Kalman updates: p50 {r50:.3f} ms, "
          f"p99 {r99:.3f} ms (baseline p99 / handfuse p99 = {r99 / p99:.2f}; the baseline does "
          "no latency handling, alignment or gating)")
