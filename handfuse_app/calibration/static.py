"""Finding where a sensor is still: a trailing-window test (live) and segments (offline).

Still means the standard deviation of every accelerometer and gyroscope axis over a
window (1 s by default) is under its threshold; a slow turn changes the accelerometer's
direction and fails the accelerometer test even when the gyro is quiet.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handfuse_app.samples import ImuStream


@dataclass(frozen=True)
class Stillness:
    """Thresholds of the stillness test. 3 mg / 0.1 deg/s noise sits well under them."""

    acc_std_g: float = 0.01
    gyro_std_dps: float = 1.0
    window_s: float = 1.0


@dataclass(frozen=True)
class StaticSegment:
    start: int  # sample index, inclusive
    stop: int  # exclusive
    acc_mean_g: np.ndarray
    gyro_mean_dps: np.ndarray
    acc_std_g: np.ndarray
    t_start_s: float
    t_stop_s: float

    @property
    def samples(self) -> int:
        return self.stop - self.start


def is_still(acc_g: np.ndarray, gyro_dps: np.ndarray, *, stillness: Stillness) -> bool:
    """Whether a window of samples (already cut to window_s) is still."""
    if len(acc_g) < 2:
        return False
    return bool(np.all(np.std(acc_g, axis=0) < stillness.acc_std_g)
                and np.all(np.std(gyro_dps, axis=0) < stillness.gyro_std_dps))


def _rolling_std(values: np.ndarray, width: int) -> np.ndarray:
    """Std of each column over windows [i, i + width), shape (n - width + 1, columns)."""
    centred = values - np.median(values, axis=0)  # keeps the running sums well scaled
    zero = np.zeros((1, values.shape[1]))
    s1 = np.vstack([zero, np.cumsum(centred, axis=0)])
    s2 = np.vstack([zero, np.cumsum(centred ** 2, axis=0)])
    mean = (s1[width:] - s1[:-width]) / width
    var = (s2[width:] - s2[:-width]) / width - mean ** 2
    return np.sqrt(np.maximum(var, 0.0))


def find_static_segments(imu: ImuStream, *, stillness: Stillness = Stillness(),
                         min_duration_s: float = 1.0, trim_s: float = 0.25,
                         gyro_std_threshold: float | None = None) -> list[StaticSegment]:
    """Runs of samples covered by consecutive still windows, at least ``min_duration_s`` long
    after trimming ``trim_s`` at each end (where a move begins or ends).

    ``gyro_std_threshold`` overrides the gyro threshold in the stream's own units (for raw
    counts of unknown sensitivity); by default it is ``stillness.gyro_std_dps``.
    """
    n = len(imu)
    rate_hz = imu.rate_hz
    width = max(2, int(round(stillness.window_s * rate_hz)))
    if n < width:
        return []
    gyro_limit = stillness.gyro_std_dps if gyro_std_threshold is None else gyro_std_threshold
    acc_ok = np.all(_rolling_std(imu.acc_g, width) < stillness.acc_std_g, axis=1)
    gyro_ok = np.all(_rolling_std(imu.gyro_dps, width) < gyro_limit, axis=1)
    window_still = (acc_ok & gyro_ok).astype(np.int8)
    # Each run of still windows [i0, i1] covers samples [i0, i1 + width); runs split by a
    # moving window stay apart even when their samples touch (a pose change cut out).
    edges = np.flatnonzero(np.diff(np.concatenate([[0], window_still, [0]])))
    edges[1::2] += width - 1
    trim = int(round(trim_s * rate_hz))
    segments = []
    for start, stop in zip(edges[::2], edges[1::2]):
        start, stop = start + trim, stop - trim
        if stop - start < max(2, int(round(min_duration_s * rate_hz))):
            continue
        segments.append(StaticSegment(
            start=int(start), stop=int(stop),
            acc_mean_g=imu.acc_g[start:stop].mean(axis=0),
            acc_std_g=imu.acc_g[start:stop].std(axis=0),
            gyro_mean_dps=imu.gyro_dps[start:stop].mean(axis=0),
            t_start_s=float(imu.t_s[start]), t_stop_s=float(imu.t_s[stop - 1])))
    return segments


def quiet_gyro_threshold(gyro: np.ndarray, *, width: int, factor: float = 4.0) -> float | None:
    """A gyro std threshold in the data's own units: ``factor`` times the 10th percentile of
    the windowed std (the sensor's own noise where it is quietest); None for a recording
    shorter than one window, which has no still window to find (find_static_segments)."""
    width = max(2, width)
    if len(gyro) < width:
        return None
    stds = np.max(_rolling_std(gyro, width), axis=1)
    return float(factor * np.percentile(stds, 10))
