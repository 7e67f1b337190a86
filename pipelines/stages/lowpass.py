"""Butterworth low-pass of accelerometer, gyroscope and Kinect (thesis stage 1)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import signal as sps

from handfuse_app.errors import number_text
from pipelines import limits
from pipelines.engine import param, stage
from pipelines.signals import Signals

# A Kinect gap longer than this many frame periods splits the track into segments that
# are filtered separately (a filter must not smear across an occlusion).
_GAP_FRAMES = 2.5


# A digital Butterworth needs its cutoff below the Nyquist frequency; above this fraction
# of it the filter is designed at the fraction instead.
_MAX_NYQUIST_FRACTION = 0.99


def _butter(order: int, cutoff_hz: float, rate_hz: float):
    nyquist_hz = 0.5 * rate_hz
    return sps.butter(order, min(cutoff_hz / nyquist_hz, _MAX_NYQUIST_FRACTION), btype="low")


def _clamped_cutoff_hz(cutoff_hz: float, rate_hz: float) -> float | None:
    """The cutoff _butter really uses when it is not the one asked for, else None."""
    usable_hz = _MAX_NYQUIST_FRACTION * 0.5 * rate_hz
    return usable_hz if cutoff_hz > usable_hz else None


def _nyquist_warning(cutoffs: list[tuple[str, float, float, str]]) -> str | None:
    """One line for every setting whose cutoff the recording's rate cannot carry:
    (setting, cutoff_hz, rate_hz, what was recorded at that rate)."""
    parts = []
    for name, cutoff_hz, rate_hz, what in cutoffs:
        used_hz = _clamped_cutoff_hz(cutoff_hz, rate_hz) if cutoff_hz > 0 else None
        if used_hz is not None:
            # 99.9 Hz at 200 Hz is clamped too, but it is not "above" 100 Hz
            nyquist_hz = 0.5 * rate_hz
            where = ("above" if cutoff_hz > nyquist_hz else
                     f"within {100 * (1 - _MAX_NYQUIST_FRACTION):.0f}% of")
            parts.append(f"{name} {number_text(cutoff_hz)} Hz is {where} the Nyquist frequency "
                         f"of the {rate_hz:.4g}-Hz {what} ({nyquist_hz:.4g} Hz); filtering "
                         f"at {used_hz:.4g} Hz")
    return "lowpass: " + "; ".join(parts) if parts else None


def lowpass(x: np.ndarray, *, cutoff_hz: float, rate_hz: float, order: int,
            causal: bool) -> np.ndarray:
    """Filter columns of x (n, k): zero-phase (filtfilt) offline, forward-only when causal.

    The causal filter starts in its steady state for the first sample, so a constant
    input passes unchanged (no start-up transient).
    """
    if x.shape[0] < 2 or cutoff_hz <= 0:
        return x.copy()
    b, a = _butter(order, cutoff_hz, rate_hz)
    if causal:
        zi = sps.lfilter_zi(b, a)[:, None] * x[:1]
        return sps.lfilter(b, a, x, axis=0, zi=zi)[0]
    padlen = min(3 * max(len(a), len(b)), x.shape[0] - 1)
    if order == 2 and x.dtype == np.float64 and x.ndim == 2 and x.shape[1] == 3 \
            and a[0] == 1.0:
        from pipelines.kernels import filtfilt_second_order

        # the usual case: the same numbers as scipy's filtfilt below, in a quarter of
        # the time
        return filtfilt_second_order(b, a, x, padlen, sps.lfilter_zi(b, a))
    return sps.filtfilt(b, a, x, axis=0, padlen=padlen)


def causal_delay_s(*, cutoff_hz: float, rate_hz: float, order: int,
                   at_hz: float = 1.0) -> float:
    """How far the causal filter delays a slow signal (its group delay at at_hz; the
    strokes of handwriting are slow): 0 when off. A Kinect latency fitted after it is
    the Kinect's own minus this delay of the IMU."""
    if cutoff_hz <= 0 or rate_hz <= 2 * at_hz:
        return 0.0
    _, delay_samples = sps.group_delay(_butter(order, cutoff_hz, rate_hz), w=[at_hz],
                                       fs=rate_hz)
    return float(delay_samples[0]) / rate_hz


def tracked_segments(t_s: np.ndarray, tracked: np.ndarray) -> list[np.ndarray]:
    """Index arrays of runs of tracked samples without long gaps."""
    index = np.flatnonzero(tracked)
    if index.size == 0:
        return []
    period_s = np.median(np.diff(t_s)) if t_s.size > 1 else 1.0
    breaks = np.flatnonzero((np.diff(index) > 1) | (np.diff(t_s[index]) > _GAP_FRAMES * period_s))
    return np.split(index, breaks + 1)


@stage("lowpass")
class LowPass:
    """2nd-order Butterworth low-pass; zero-phase offline, causal in live mode."""

    @dataclass(frozen=True)
    class Settings:
        acc_cutoff_hz: float = param(6.0, "accelerometer cutoff (0 = off)",
                                     at_least=limits.MIN_CUTOFF_HZ, zero_is_off=True)
        gyro_cutoff_hz: float = param(6.0, "gyroscope cutoff (0 = off)",
                                      at_least=limits.MIN_CUTOFF_HZ, zero_is_off=True)
        kinect_cutoff_hz: float = param(2.0, "Kinect position cutoff (0 = off)",
                                        at_least=limits.MIN_CUTOFF_HZ, zero_is_off=True)
        order: int = param(2, "Butterworth order", at_least=1, at_most=8)

    def __init__(self, settings: Settings):
        self.settings = settings

    def run(self, s: Signals) -> Signals:
        cfg = self.settings
        imu, kinect = s.imu, s.kinect
        # each rate once: a median interval of an hour's IMU clock takes ~10 ms
        imu_rate_hz = imu.rate_hz if imu is not None and len(imu) > 1 else None
        kinect_rate_hz = kinect.rate_hz if kinect is not None and len(kinect) > 1 else None
        cutoffs = []
        if imu_rate_hz is not None:
            cutoffs += [("acc_cutoff_hz", cfg.acc_cutoff_hz, imu_rate_hz, "IMU recording"),
                        ("gyro_cutoff_hz", cfg.gyro_cutoff_hz, imu_rate_hz, "IMU recording")]
        if kinect_rate_hz is not None:
            cutoffs.append(("kinect_cutoff_hz", cfg.kinect_cutoff_hz, kinect_rate_hz,
                            "Kinect track"))
        warning = _nyquist_warning(cutoffs)
        if imu_rate_hz is not None:
            imu = replace(
                imu,
                acc_g=lowpass(imu.acc_g, cutoff_hz=cfg.acc_cutoff_hz, rate_hz=imu_rate_hz,
                              order=cfg.order, causal=s.causal),
                gyro_dps=lowpass(imu.gyro_dps, cutoff_hz=cfg.gyro_cutoff_hz,
                                 rate_hz=imu_rate_hz, order=cfg.order, causal=s.causal))
        if kinect_rate_hz is not None and cfg.kinect_cutoff_hz > 0:
            pos_m = kinect.pos_m.copy()
            for seg in tracked_segments(kinect.t_s, kinect.tracked):
                pos_m[seg] = lowpass(kinect.pos_m[seg], cutoff_hz=cfg.kinect_cutoff_hz,
                                     rate_hz=kinect_rate_hz, order=cfg.order, causal=s.causal)
            kinect = replace(kinect, pos_m=pos_m)
        diagnostics = s.with_warning(warning) if warning else s.diagnostics
        if s.causal:  # what the live latency fit sees is shifted by these delays
            delays = {"imu": 0.0, "kinect": 0.0}
            if imu_rate_hz is not None:
                delays["imu"] = causal_delay_s(cutoff_hz=cfg.acc_cutoff_hz,
                                               rate_hz=imu_rate_hz, order=cfg.order)
            if kinect_rate_hz is not None:
                delays["kinect"] = causal_delay_s(cutoff_hz=cfg.kinect_cutoff_hz,
                                                  rate_hz=kinect_rate_hz, order=cfg.order)
            diagnostics = dict(diagnostics, filter_delay_s=delays)
        return replace(s, imu=imu, kinect=kinect, diagnostics=diagnostics)
