"""Put the Kinect on the IMU clock with a measurement variance per sample (thesis stage 5).

Each Kinect frame is held (zero-order hold) onto the IMU samples; only the IMU sample at
which a frame arrives carries it as a measurement, all held and occluded samples get an
infinite variance. The frame time is first corrected for the Kinect's latency; how far
before its sample the frame was taken goes along (Signals.kinect_lead_s).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal, Optional

import numpy as np

from handfuse_app.rows import column_medians
from handfuse_app.samples import INFERRED, TRACKED
from pipelines import limits
from pipelines.engine import param, stage
from pipelines.signals import Signals


# Live mode: noise assumed until enough frames were seen, and how often it is re-estimated.
_LIVE_DEFAULT_SIGMA_M = 0.01
_LIVE_SIGMA_REFIT_S = 5.0


def robust_noise_sigma_m(kinect) -> np.ndarray:
    """Per-axis white-noise level of the tracked joint, from the median absolute second
    difference of consecutive tracked frames (motion at 30 Hz contributes little)."""
    from pipelines.stages.lowpass import tracked_segments

    diffs = [np.diff(kinect.pos_m[seg], n=2, axis=0)
             for seg in tracked_segments(kinect.t_s, kinect.state == TRACKED) if seg.size > 3]
    if not diffs:
        return np.full(3, 0.01)
    d2 = np.concatenate(diffs)
    # second difference of white noise has variance 6 sigma^2; MAD -> sigma: x 1.4826
    return 1.4826 * column_medians(np.abs(d2 - column_medians(d2))) / np.sqrt(6.0)


def frame_arrival_index(t_imu_s: np.ndarray, t_frames_s: np.ndarray) -> np.ndarray:
    """First IMU sample at or after each frame time (len(t_imu) when after the end)."""
    return np.searchsorted(t_imu_s, t_frames_s, side="left")


def frame_leads_s(t_imu_s: np.ndarray, target: np.ndarray, taken_s: np.ndarray,
                  frames: np.ndarray) -> np.ndarray:
    """(n,) per IMU sample, how long before it the frame landing there was taken
    (Signals.kinect_lead_s): frames (indices) taken at taken_s land on samples target
    (frame_arrival_index); 0 where none lands, the last frame's where several do."""
    lead_s = np.zeros(t_imu_s.size)
    lead_s[target[frames]] = t_imu_s[target[frames]] - taken_s[frames]
    return lead_s


@stage("sync")
class Sync:
    """Zero-order hold of the Kinect onto the IMU clock; variance by the chosen rule."""

    @dataclass(frozen=True)
    class Settings:
        sigma: Literal["first_samples", "robust"] = param(
            "robust", "Kinect noise: std of the first sigma_samples held samples (the "
            "thesis; assumes a static start) or a robust estimate from the whole track")
        sigma_samples: int = param(200, "IMU samples used by sigma: first_samples", at_least=2)
        kinect_sigma_m: Optional[float] = param(None, "fixed Kinect noise instead of estimating",
                                                above=0, at_most=limits.KINECT_RANGE_M)
        min_sigma_m: float = param(0.002, "floor for the estimated Kinect noise", above=0,
                                   at_most=limits.KINECT_RANGE_M)
        tracked_factor: float = param(1.0, "variance multiplier while Tracked (the thesis "
                                      "hand-tunes this far below 1)", above=0,
                                      at_most=limits.VARIANCE_FACTOR)
        inferred_factor: float = param(9.0, "variance multiplier while Inferred", above=0,
                                       at_most=limits.VARIANCE_FACTOR)
        use_inferred: bool = param(True, "use Inferred frames at all")

    def __init__(self, settings: Settings):
        self.settings = settings

    def _causal_sigma_m(self, kinect, t_imu: np.ndarray) -> np.ndarray:
        """Per-IMU-sample noise estimate from the frames received so far (every 5 s)."""
        out = np.full((t_imu.size, 3), _LIVE_DEFAULT_SIGMA_M)
        boundary = t_imu[0] + _LIVE_SIGMA_REFIT_S
        while boundary <= t_imu[-1]:
            past = kinect.slice(kinect.t_s <= boundary)
            if np.count_nonzero(past.state == TRACKED) > 30:
                out[t_imu > boundary] = robust_noise_sigma_m(past)
            boundary += _LIVE_SIGMA_REFIT_S
        return out

    def place(self, t_imu: np.ndarray, kinect, latency: np.ndarray, *, causal: bool):
        """The frames on the IMU clock: (held positions (n, 3), variances (n, 3), infinite
        where no frame lands, leads (n,) as Signals.kinect_lead_s, the noise sigma (3,),
        the number of measurements), each frame corrected by the latency (n,) in force
        at the sample it arrives at."""
        cfg = self.settings
        n = t_imu.size
        arrival = frame_arrival_index(t_imu, kinect.t_s)
        lag_s = latency[np.minimum(arrival, n - 1)]
        target = frame_arrival_index(t_imu, kinect.t_s - lag_s)
        usable = kinect.tracked & (target < n)
        if causal:
            # live: a frame whose (latency-corrected) sample the filter had already passed
            # when the frame arrived is too late to use (only at the moment the latency
            # first becomes known)
            horizon = np.maximum.accumulate(
                np.searchsorted(t_imu, t_imu - latency, side="right"))
            passed = horizon[np.clip(arrival - 1, 0, n - 1)]
            usable &= (arrival == 0) | (target >= passed)
        if not cfg.use_inferred:
            usable &= kinect.state == TRACKED

        held = np.full((n, 3), np.nan)
        is_measurement = np.zeros(n, dtype=bool)
        state_at = np.zeros(n, dtype=np.int8)
        frames = np.flatnonzero(usable)
        # last frame wins where several land on one IMU sample (np.take: the rows
        # kinect.pos_m[frames] gives, ~7x as fast)
        held[target[frames]] = np.take(kinect.pos_m, frames, axis=0)
        lead_s = frame_leads_s(t_imu, target, kinect.t_s - lag_s, frames)
        state_at[target[frames]] = kinect.state[frames]
        is_measurement[target[frames]] = True
        # zero-order hold forward (before the first frame: the first frame)
        index = np.where(is_measurement, np.arange(n), 0)
        np.maximum.accumulate(index, out=index)
        if frames.size:
            first = target[frames[0]]
            index[:first] = first
            # np.take copies whole rows; indexing an (n, 3) array with held[index] took
            # ~7x as long on an hour's session
            held = np.take(held, index, axis=0)

        if cfg.kinect_sigma_m is not None:
            sigma_m = np.full(3, cfg.kinect_sigma_m)
        elif cfg.sigma == "first_samples":
            sigma_m = np.nanstd(held[: cfg.sigma_samples], axis=0)
        elif causal:
            sigma_m = self._causal_sigma_m(kinect, t_imu)
        else:
            sigma_m = robust_noise_sigma_m(kinect)
        sigma_m = np.maximum(np.nan_to_num(sigma_m, nan=cfg.min_sigma_m), cfg.min_sigma_m)
        var_tracked = np.broadcast_to(cfg.tracked_factor * sigma_m ** 2, (n, 3))
        var = np.full((n, 3), np.inf)
        tracked = is_measurement & (state_at == TRACKED)
        inferred = is_measurement & (state_at == INFERRED)
        var[tracked] = var_tracked[tracked]
        var[inferred] = cfg.inferred_factor * var_tracked[inferred]
        if sigma_m.ndim == 2:
            sigma_m = sigma_m[-1]
        return held, var, lead_s, sigma_m, int(is_measurement.sum())

    def run(self, s: Signals) -> Signals:
        if s.imu is None or s.kinect is None:
            return s
        n = s.imu.t_s.size
        latency = s.latency_s if s.latency_s is not None else np.zeros(n)
        held, var, lead_s, sigma_m, count = self.place(s.imu.t_s, s.kinect, latency,
                                                       causal=s.causal)
        return replace(s, kinect_on_imu_m=held, kinect_var_m2=var, kinect_lead_s=lead_s,
                       diagnostics=s.with_diagnostics(
                           kinect_sigma_m=sigma_m,
                           kinect_measurements=count))
