"""IMU-only dead reckoning: what the wrist position would be without the Kinect.

This is the green curve of the thesis' Figs. 7 and 10: the linear acceleration in the
Kinect frame integrated twice, starting at rest from a known position. It drifts, and
that drift is the point of the comparison.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from handfuse_app.errors import DataError


def _cumulative_trapezoid(t_s: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """Running integral of (n, 3) samples over t_s, zero at the first sample."""
    dt = np.diff(t_s)[:, None]
    steps = 0.5 * (rate[1:] + rate[:-1]) * dt
    return np.vstack([np.zeros((1, rate.shape[1])), np.cumsum(steps, axis=0)])


def integrate_position(*, t_s, acc_mps2, start_pos_m, start_index: int = 0) -> np.ndarray:
    """Positions (n, 3) in metres from accelerations (n, 3) in m/s^2 on the clock t_s (n,).

    Starts at ``start_pos_m`` with zero velocity at ``start_index``; rows before it are NaN
    (nothing is known about them). ``acc_mps2`` None means no acceleration (the IMU-only
    track then stays put). Non-finite accelerations count as zero.
    """
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise DataError(f"t_s: expected a non-empty 1-D array of seconds, got shape {t.shape}")
    n = t.size
    if acc_mps2 is None:
        acc = np.zeros((n, 3))
    else:
        acc = np.asarray(acc_mps2, dtype=float)
        if acc.shape != (n, 3):
            raise DataError(f"acc_mps2: expected shape ({n}, 3), got {acc.shape}")
        acc = np.where(np.isfinite(acc), acc, 0.0)
    start = np.asarray(start_pos_m, dtype=float).reshape(3)
    if not 0 <= start_index < n:
        raise DataError(f"start_index: {start_index} is outside 0..{n - 1}")
    out = np.full((n, 3), np.nan)
    tail_t, tail_acc = t[start_index:], acc[start_index:]
    velocity = _cumulative_trapezoid(tail_t, tail_acc)
    out[start_index:] = start + _cumulative_trapezoid(tail_t, velocity)
    return out


def from_signals(signals) -> Optional[np.ndarray]:
    """Dead reckoning on the IMU clock from the first tracked Kinect position (None
    without an IMU). Without a Kinect, it starts from the fused track's first row. Live,
    it starts where the live alignment began: before it the acceleration in the Kinect
    frame is unknown (zero), and a curve standing still there would read as a perfect IMU."""
    if signals.imu is None or len(signals.imu) == 0:
        return None
    t = np.asarray(signals.imu.t_s, dtype=float)
    kinect = signals.kinect
    start_index = 0
    if signals.causal and kinect is not None:
        aligned = signals.diagnostics.get("live_aligned_from")
        if aligned is None:  # never aligned: nothing to integrate
            return np.full((t.size, 3), np.nan)
        start_index = int(aligned[0])
    if kinect is not None and np.any(kinect.tracked):
        tracked = np.flatnonzero(kinect.tracked)
        later = tracked[kinect.t_s[tracked] >= t[start_index]]
        first = int(later[0] if later.size else tracked[-1])
        start_pos = kinect.pos_m[first]
        start_index = max(start_index, min(int(np.searchsorted(t, kinect.t_s[first])), t.size - 1))
    elif signals.trajectory is not None and len(signals.trajectory):
        start_pos = signals.trajectory.pos_m[0]
    else:
        start_pos = np.zeros(3)
    return integrate_position(t_s=t, acc_mps2=signals.acc_kinect_mps2, start_pos_m=start_pos,
                              start_index=start_index)
