"""Estimate the IMU-earth -> Kinect rotation and the Kinect's latency from the data.

The IMU's linear acceleration in its earth frame, a_e(t), and the second derivative of
the Kinect wrist track, a_k(t), describe the same motion: a_k(t + L) = R a_e(t), where R
is a rotation (the unknown sensor heading, and any Kinect tilt) and L the Kinect's delay.
For each candidate L the best R is Wahba's problem, solved in closed form by an SVD
(Kabsch); L is the candidate whose fit explains the most of the acceleration energy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal as sps
from scipy.interpolate import CubicSpline

from handfuse_app.samples import KinectStream

# Analysis grid rate: plenty for hand motion, cheap for hour-long sessions.
_GRID_RATE_HZ = 50.0
# Tracked runs shorter than this give no usable second derivative.
_MIN_SEGMENT_S = 0.6
# Samples this close to a segment's ends are dropped (spline and filter end effects).
_EDGE_S = 0.15


@dataclass(frozen=True)
class Alignment:
    rotation: np.ndarray  # (3, 3): kinect = rotation @ earth
    latency_s: float  # Kinect lags the IMU by this much
    score: float  # share of acceleration energy explained, 0..1
    samples: int  # grid samples used


def _kabsch(a_from: np.ndarray, a_to: np.ndarray) -> tuple[np.ndarray, float]:
    """Rotation R minimising sum |a_to - R a_from|^2, and trace(R H) (the fitted energy)."""
    h = a_from.T @ a_to  # sum of outer products from -> to
    u, sv, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    fix = np.diag([1.0, 1.0, d])
    rotation = vt.T @ fix @ u.T
    return rotation, float(np.sum(sv * np.diag(fix)))


def _smooth(x: np.ndarray, cutoff_hz: float) -> np.ndarray:
    b, a = sps.butter(2, cutoff_hz / (0.5 * _GRID_RATE_HZ))
    return sps.filtfilt(b, a, x, axis=0, padlen=min(9, x.shape[0] - 1))


def kinect_acceleration(kinect: KinectStream, *, cutoff_hz: float,
                        t_end_s: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """Second derivative of the tracked wrist on a uniform grid: (t_s (m,), acc (m, 3))."""
    from pipelines.stages.lowpass import tracked_segments

    times, accs = [], []
    dt = 1.0 / _GRID_RATE_HZ
    for seg in tracked_segments(kinect.t_s, kinect.tracked & (kinect.t_s <= t_end_s)):
        t_seg = kinect.t_s[seg]
        if seg.size < 6 or t_seg[-1] - t_seg[0] < _MIN_SEGMENT_S:
            continue
        grid = np.arange(t_seg[0], t_seg[-1], dt)
        pos = _smooth(CubicSpline(t_seg, kinect.pos_m[seg])(grid), cutoff_hz)
        acc = np.gradient(np.gradient(pos, dt, axis=0), dt, axis=0)
        keep = (grid > t_seg[0] + _EDGE_S) & (grid < t_seg[-1] - _EDGE_S)
        times.append(grid[keep])
        accs.append(acc[keep])
    if not times:
        return np.empty(0), np.empty((0, 3))
    return np.concatenate(times), np.concatenate(accs)


def estimate(t_imu_s: np.ndarray, acc_earth_mps2: np.ndarray, kinect: KinectStream, *,
             lag_min_s: float, lag_max_s: float, cutoff_hz: float = 3.0,
             t_end_s: float = np.inf, max_analysis_s: float = 900.0) -> Alignment | None:
    """Best rotation and latency using data up to t_end_s (None if there is too little)."""
    t_k, acc_k = kinect_acceleration(kinect, cutoff_hz=cutoff_hz, t_end_s=t_end_s)
    if t_k.size < _GRID_RATE_HZ:  # under a second of usable motion
        return None
    if t_k[-1] - t_k[0] > max_analysis_s:  # long sessions: the most energetic stretch
        keep = t_k <= t_k[0] + max_analysis_s
        t_k, acc_k = t_k[keep], acc_k[keep]
    # IMU acceleration smoothed to the same bandwidth, on a uniform grid
    upto = t_imu_s <= t_end_s
    t_imu, acc_e = t_imu_s[upto], acc_earth_mps2[upto]
    if t_imu.size < 4:
        return None
    grid = np.arange(t_imu[0], t_imu[-1], 1.0 / _GRID_RATE_HZ)
    acc_grid = np.column_stack([np.interp(grid, t_imu, acc_e[:, i]) for i in range(3)])
    acc_grid = _smooth(acc_grid, cutoff_hz)
    step_s = 1.0 / _GRID_RATE_HZ
    lags = np.arange(lag_min_s, lag_max_s + 0.5 * step_s, step_s)
    energy_k = np.sum(acc_k ** 2)
    scores = np.full(lags.size, -np.inf)
    fits = [None] * lags.size
    for i, lag in enumerate(lags):
        t_e = t_k - lag  # IMU time matching each Kinect acceleration sample
        valid = (t_e >= grid[0]) & (t_e <= grid[-1])
        if valid.sum() < _GRID_RATE_HZ:
            continue
        a_e = np.column_stack([np.interp(t_e[valid], grid, acc_grid[:, j]) for j in range(3)])
        a_k = acc_k[valid]
        rotation, fitted = _kabsch(a_e, a_k)
        norm = np.sqrt(np.sum(a_e ** 2) * np.sum(a_k ** 2))
        if norm > 0:
            scores[i] = fitted / norm
            fits[i] = (rotation, int(valid.sum()))
    best = int(np.argmax(scores))
    if not np.isfinite(scores[best]) or energy_k <= 0:
        return None
    lag = lags[best]
    if 0 < best < lags.size - 1 and np.all(np.isfinite(scores[best - 1:best + 2])):
        # parabolic refinement between grid lags
        y0, y1, y2 = scores[best - 1:best + 2]
        curvature = y0 - 2 * y1 + y2
        if curvature < 0:
            lag += 0.5 * step_s * (y0 - y2) / curvature
    rotation, used = fits[best]
    return Alignment(rotation, float(lag), float(scores[best]), used)
