"""The Kinect's latency behind the IMU, chosen by how well the filter predicts the Kinect.

The axes stage finds the latency by matching band-passed accelerations, which fails when
the motion is slow and smooth (a drawn rectangle: a few tenths of m/s^2 at 0.3 Hz). This
stage asks the fusion filter itself: for each candidate latency, run the forward filter
over the first stretch of the session and average the normalised innovations of the
Kinect frames. The latency under which the IMU-driven prediction meets the frames best is
the most likely one. Where the curve is flat and the axes stage's acceleration fit found
no latency either (slow, smooth motion pins none down), a typical Kinect latency is assumed.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from handfuse_app.samples import INFERRED, TRACKED
from pipelines import limits
from pipelines.engine import param, stage
from pipelines.signals import Signals
from pipelines.stages.sync import frame_arrival_index, frame_leads_s

# Innovations above this (a jumping joint) are clipped so one outlier cannot pick the lag.
_NIS_CLIP = 50.0
# The filter's first second (convergence from the prior) is left out of the score.
_SETTLE_S = 1.0


def _measurements(t_imu_s, kinect, lag_s, var_m2, inferred_factor):
    """Kinect frames on the IMU clock for one candidate latency: position, variance
    (infinite where no frame lands) and how long before its sample the frame was taken
    (as the sync stage puts them: a latency between two samples counts too)."""
    n = t_imu_s.size
    use = (kinect.state == TRACKED) | (kinect.state == INFERRED)
    target = frame_arrival_index(t_imu_s, kinect.t_s - lag_s)
    use &= (target < n) & (kinect.t_s - lag_s >= t_imu_s[0])
    pos = np.zeros((n, 3))
    var = np.full((n, 3), np.inf)
    frames = np.flatnonzero(use)
    pos[target[frames]] = kinect.pos_m[frames]
    factor = np.where(kinect.state[frames] == INFERRED, inferred_factor, 1.0)
    var[target[frames]] = var_m2 * factor[:, None]
    return pos, var, frame_leads_s(t_imu_s, target, kinect.t_s - lag_s, frames)


def innovation_scores(t_imu_s, acc_mps2, kinect, lags_s, *, sigma_m, inferred_factor=9.0):
    """Mean clipped normalised innovation of the Kinect frames per candidate latency."""
    from pipelines.kernels import kalman_pvb_innovations
    from pipelines.stages.kalman import Kalman, bias_walk, motion_noise

    cfg = Kalman.Settings()  # the recommended filter's noise model is the yardstick
    imu_ok, sigma_acc = motion_noise(acc_mps2, cfg)
    walk = bias_walk(cfg, len(t_imu_s))
    t = np.ascontiguousarray(t_imu_s)
    acc = np.ascontiguousarray(acc_mps2)
    settled = t >= t[0] + _SETTLE_S
    p0 = np.tile(np.array([1.0, 0.0, 0.0, 0.01, 0.0, 0.1]), (3, 1))
    scores = np.full(len(lags_s), np.nan)
    for i, lag in enumerate(lags_s):
        pos, var, lead = _measurements(t, kinect, lag, sigma_m ** 2, inferred_factor)
        measured = np.flatnonzero(np.isfinite(var[:, 0]))
        if measured.size < 10:
            continue
        x0 = np.zeros((3, 3))
        x0[:, 0] = pos[measured[0]]
        nis = kalman_pvb_innovations(
            x0, p0, t, acc, imu_ok, pos, var, lead, sigma_acc, cfg.vel_sigma_mps_per_sqrt_s,
            walk, cfg.gate_sigma, cfg.coast_decay_s)
        nis = nis[settled]
        nis = nis[np.isfinite(nis)]
        if nis.size:
            scores[i] = float(np.mean(np.minimum(nis, _NIS_CLIP)))
    return scores


@stage("latency")
class Latency:
    """Kinect latency refined by the filter's innovations over candidate delays."""

    @dataclass(frozen=True)
    class Settings:
        lag_min_s: float = param(-0.02, "smallest Kinect latency considered",
                                 at_least=-limits.LATENCY_S, at_most=limits.LATENCY_S)
        lag_max_s: float = param(0.16, "largest Kinect latency considered",
                                 at_least=-limits.LATENCY_S, at_most=limits.LATENCY_S)
        # each candidate is a filter run: 1e-9 s asked for 1.8e8 of them, a scan without end
        lag_step_s: float = param(0.01, "spacing of the candidates (refined between them)",
                                  at_least=0.001, at_most=limits.LATENCY_S)
        scan_s: float = param(120.0, "the first this many seconds of the session are used", above=0)
        min_contrast: float = param(0.3, "the best candidate must beat the worst by this "
                                    "share of its score, else the axes stage's latency stays",
                                    above=0)
        prior_s: float = param(0.05, "the latency assumed when neither this scan nor the "
                               "axes stage's acceleration fit pins it down (slow, smooth "
                               "strokes such as a drawn rectangle): about what the "
                               "motion shows on the UTD-MHAD trials (median 51 ms) and "
                               "what is reported for the Kinect's skeleton; 0 = none")

        def validate(self):
            if not self.lag_max_s > self.lag_min_s:
                return "lag_max_s", "must be > lag_min_s"
            return None

    def __init__(self, settings: Settings):
        self.settings = settings

    def run(self, s: Signals) -> Signals:
        # live mode keeps the axes stage's causal estimate: this scan looks ahead
        if s.causal or s.imu is None or s.kinect is None or s.acc_kinect_mps2 is None:
            return s
        from pipelines.stages.sync import robust_noise_sigma_m

        cfg = self.settings
        t = s.imu.t_s
        window = t <= t[0] + cfg.scan_s
        if not np.any(s.acc_kinect_mps2[window] != 0.0):  # no alignment: nothing to compare
            return s
        lags = np.arange(cfg.lag_min_s, cfg.lag_max_s + 0.5 * cfg.lag_step_s, cfg.lag_step_s)
        kinect = s.kinect.slice(s.kinect.t_s <= t[window][-1] + cfg.lag_max_s)
        sigma_m = np.maximum(robust_noise_sigma_m(kinect), 0.002)
        scores = innovation_scores(t[window], s.acc_kinect_mps2[window], kinect, lags,
                                   sigma_m=sigma_m)
        diagnostics = {"latency_scan": (lags, scores)}
        if np.isfinite(scores).sum() >= 3:
            best = int(np.nanargmin(scores))
            contrast = (np.nanmax(scores) - scores[best]) / scores[best]
            if contrast >= cfg.min_contrast and 0 < best < lags.size - 1:
                lag = float(lags[best])
                y0, y1, y2 = scores[best - 1:best + 2]
                curvature = y0 - 2.0 * y1 + y2
                if np.isfinite(curvature) and curvature > 0:  # parabola through the minimum
                    lag += 0.5 * cfg.lag_step_s * (y0 - y2) / curvature
                diagnostics["latency_s"] = lag
                return replace(s, latency_s=np.full(t.size, lag),
                               diagnostics=s.with_diagnostics(**diagnostics))
        fit = s.diagnostics.get("alignment")
        if cfg.prior_s and not getattr(fit, "latency_found", True):
            # no latency shows in the motion: a typical one is nearer the truth than none
            # (a rectangle drawn 50 ms late has a hook at every corner)
            diagnostics.update(latency_s=cfg.prior_s, latency_assumed=True)
            return replace(s, latency_s=np.full(t.size, cfg.prior_s),
                           diagnostics=s.with_diagnostics(**diagnostics))
        return replace(s, diagnostics=s.with_diagnostics(**diagnostics))
