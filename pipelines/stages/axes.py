"""Map IMU-earth acceleration onto the Kinect axes (thesis eqs. 7-9, or estimated)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal, Optional

import numpy as np

from pipelines import alignment, limits
from pipelines.engine import param, stage
from pipelines.signals import Signals

# Thesis eqs. 7-9: x_kinect = -x_earth, z_kinect = y_earth, and y_kinect = z_earth. The
# thesis prints y_kinect = -z_earth for an earth frame "where z is pointed downward", but its
# eq. 6 (subtract 1 g on z) and the Madgwick frame have z up, as here: in that frame its
# minus sign would point the Kinect's y down (the map a reflection, not a rotation), so the
# IMU would pull the fused height the wrong way (in the page's xz plane nothing changes).
THESIS_MAP = np.array([[-1.0, 0.0, 0.0],
                       [0.0, 0.0, 1.0],
                       [0.0, 1.0, 0.0]])


# Kinect track before a live heading window that its band-pass runs in on
_HEADING_LEAD_IN_S = 5.0
# Live refits no closer than this (see live_refit_s).
_LIVE_REFIT_MIN_S = 0.25


# Live fits that leave out more of the newest track than this (s) never see a trial's
# motion: the IMU would go unused without a word
_MAX_EDGE_S = 10.0


@stage("axes")
class Axes:
    """IMU earth -> Kinect frame: the thesis' fixed map, or rotation and latency from data."""

    @dataclass(frozen=True)
    class Settings:
        mapping: Literal["thesis", "estimate", "identity"] = param(
            "estimate", "thesis: eqs. 7-9 (the user keeps the axes parallel); estimate: "
            "rotation and Kinect latency fitted to the Kinect track's acceleration")
        lag_min_s: float = param(-0.05, "smallest Kinect latency considered",
                                 at_least=-limits.LATENCY_S, at_most=limits.LATENCY_S)
        lag_max_s: float = param(0.2, "largest Kinect latency considered",
                                 at_least=-limits.LATENCY_S, at_most=limits.LATENCY_S)
        fit_low_hz: float = param(0.3, "motion is compared in this band (low edge) ...",
                                  at_least=limits.MIN_CUTOFF_HZ)
        fit_high_hz: float = param(2.5, "... to this high edge")
        lag_fit_low_hz: Optional[float] = param(None, "the latency is fitted on accelerations "
                                                 "in this band (low edge; None: twice "
                                                 "fit_low_hz) ...",
                                                 at_least=limits.MIN_CUTOFF_HZ)
        lag_fit_high_hz: Optional[float] = param(None, "... to this high edge (None: twice "
                                                  "fit_high_hz)")
        level_prior: float = param(0.1, "weight of the 'level camera' prior in the rotation "
                                   "fit, as a share of the motion's energy (it steadies "
                                   "fits from little or planar motion)", at_least=0)
        min_score: float = param(0.3, "fits explaining less of the motion are not used",
                                 at_least=0, at_most=1)
        min_energy_ratio: float = param(0.0, "fits where the IMU saw less than this share "
                                        "of the Kinect's motion (RMS velocity) are not used: "
                                        "a still start's Kinect noise fits any rotation")
        max_energy_ratio: float = param(np.inf, "... or more than this multiple of it",
                                        infinite=True)
        live_first_fit_s: float = param(3.0, "live mode: first estimate after this long", above=0,
                                        at_most=alignment.MAX_ANALYSIS_S)
        live_latency_after_s: float = param(10.0, "live mode: the latency is fixed from the "
                                            "first fit after this much data (early fits "
                                            "on little motion get it wrong)")
        live_latency_agree_s: float = param(np.inf, "live mode: ... and only once two "
                                            "successive fits' latencies agree this closely "
                                            "(a latency once fixed stays)", infinite=True)
        # each refit reads all the data so far: far more often than this, refitting takes
        # longer than the recording (1e-9 s hung an export, 0.01 s ran slower than real time)
        live_refit_s: float = param(10.0, "live mode: re-estimate at most this far apart, "
                                    "from past data (early on: after a quarter of the time so far)",
                                    at_least=_LIVE_REFIT_MIN_S)
        kinect_derivative: Literal["spline", "linear"] = param(
            "spline", "how the Kinect track is differentiated for the fit: interpolating "
            "spline, or linear interpolation with the band-pass smoothing (robust to frame "
            "noise; better for slow motion and short live fits)")
        live_min_refit_s: float = param(0.5, "live mode: early re-estimates at least this "
                                        "far apart", at_least=_LIVE_REFIT_MIN_S)
        live_edge_s: float = param(0.3, "live mode: the newest track this long is left out "
                                   "of a fit (spline end effects); less keeps short trials "
                                   "usable early", at_least=0, at_most=_MAX_EDGE_S)
        # windows start every half window: 1e-9 s asked for 2e10 of them (173 GiB)
        heading_window_s: float = param(0.0, "the IMU's heading, which nothing holds without "
                                        "a magnetometer, is re-fitted about the vertical over "
                                        "windows this long (live: the latest one) in sessions "
                                        "longer than two of them (0: one rotation throughout)",
                                        at_least=1.0, zero_is_off=True)

        def validate(self):
            if self.lag_max_s <= self.lag_min_s:
                return "lag_max_s", "must be larger than lag_min_s"
            if self.max_energy_ratio < self.min_energy_ratio:
                return "max_energy_ratio", "must be >= min_energy_ratio (no fit could pass)"
            if not 0 < self.fit_low_hz < self.fit_high_hz < 25:
                return "fit_high_hz", "need 0 < fit_low_hz < fit_high_hz < 25"
            lag_low = 2 * self.fit_low_hz if self.lag_fit_low_hz is None else self.lag_fit_low_hz
            lag_high = 2 * self.fit_high_hz if self.lag_fit_high_hz is None \
                else self.lag_fit_high_hz
            if not 0 < lag_low < lag_high < 25:
                return "lag_fit_high_hz", "need 0 < lag_fit_low_hz < lag_fit_high_hz < 25"
            return None

    def __init__(self, settings: Settings):
        self.settings = settings

    def next_fit_s(self, t0_s: float, boundary_s: float) -> float:
        """Live mode: the block boundary after boundary_s. Refits come quickly while little
        has been seen (after a quarter of the time so far, at least live_min_refit_s apart),
        then every live_refit_s."""
        cfg = self.settings
        return boundary_s + min(cfg.live_refit_s,
                                max(cfg.live_min_refit_s, 0.25 * (boundary_s - t0_s)))

    def fit_options(self, live: bool) -> dict:
        """Keyword arguments of alignment.estimate for this mode."""
        cfg = self.settings
        options = dict(lag_min_s=cfg.lag_min_s, lag_max_s=cfg.lag_max_s, low_hz=cfg.fit_low_hz,
                       high_hz=cfg.fit_high_hz, differentiate=cfg.kinect_derivative,
                       lag_low_hz=cfg.lag_fit_low_hz, lag_high_hz=cfg.lag_fit_high_hz,
                       level_prior=cfg.level_prior)
        if live:
            options["edge_s"] = cfg.live_edge_s
        return options

    def latency_settles(self, t0_s: float, boundary_s: float, fit, previous) -> bool:
        """Live mode: whether the latency of this usable fit (the one before: previous)
        is to be fixed from now on."""
        cfg = self.settings
        if not fit.latency_found or boundary_s - t0_s < cfg.live_latency_after_s:
            return False
        if not np.isfinite(cfg.live_latency_agree_s):
            return True
        return previous is not None and previous.latency_found and \
            abs(fit.latency_s - previous.latency_s) <= cfg.live_latency_agree_s

    def _heading(self, t_imu_s, acc_earth_mps2, kinect, fit, **span):
        cfg = self.settings
        return alignment.heading_drift(
            t_imu_s, acc_earth_mps2, kinect, rotation=fit.rotation, latency_s=fit.latency_s,
            low_hz=cfg.fit_low_hz, high_hz=cfg.fit_high_hz, differentiate=cfg.kinect_derivative,
            min_score=cfg.min_score, **span)

    def to_kinect(self, s: Signals, fit) -> tuple[np.ndarray, dict]:
        """Offline: the earth-frame acceleration in the Kinect frame, the heading re-fitted
        window by window in long sessions; and diagnostics."""
        cfg = self.settings
        t, acc_e = s.imu.t_s, s.acc_earth_mps2
        if cfg.heading_window_s > 0 and t[-1] - t[0] > 2 * cfg.heading_window_s:
            centres, heading = self._heading(t, acc_e, s.kinect, fit,
                                             window_s=cfg.heading_window_s)
            if centres.size:
                acc_k = alignment.to_kinect_turning(acc_e, t, fit.rotation, centres, heading)
                return acc_k, {"heading_drift_deg": (centres, np.degrees(heading))}
        return acc_e @ fit.rotation.T, {}

    def live_rotation(self, t_imu_s, acc_earth_mps2, kinect, boundary_s: float, fit):
        """Live mode: the rotation for the block after boundary_s: the fit's, turned by the
        heading drift over the latest heading window once a session is that long."""
        cfg = self.settings
        t0 = t_imu_s[0]
        if not cfg.heading_window_s > 0 or boundary_s - t0 <= 2 * cfg.heading_window_s:
            return fit.rotation
        t_start_s = boundary_s - cfg.heading_window_s
        # the latest minute and a lead-in for the band-pass, not the whole history
        recent = kinect.slice(slice(int(np.searchsorted(
            kinect.t_s, t_start_s - _HEADING_LEAD_IN_S)), None))
        centres, heading = self._heading(t_imu_s, acc_earth_mps2, recent, fit, window_s=None,
                                         t_start_s=t_start_s, t_end_s=boundary_s,
                                         edge_s=cfg.live_edge_s)
        if not centres.size:
            return fit.rotation
        return fit.rotation @ alignment.about_vertical(heading[-1])

    def refit_due(self, t0_s: float, boundary_s: float, current) -> bool:
        """Live mode: whether a block boundary calls for a new fit. Once the fit has seen
        all the data it analyses (alignment.MAX_ANALYSIS_S), it would only come out the
        same again: the heading windows follow the drift from then on."""
        return current is None or boundary_s - t0_s <= alignment.MAX_ANALYSIS_S + \
            self.settings.live_refit_s

    def _fit(self, s: Signals, t_end_s: float):
        cfg = self.settings
        fit = alignment.estimate(s.imu.t_s, s.acc_earth_mps2, s.kinect, t_end_s=t_end_s,
                                 **self.fit_options(s.causal))
        return fit if self.usable(fit) else None

    def unusable_reason(self, fit) -> str:
        """Why a fit is not used, in words: a 10-min recording whose fit scored 0.08 was
        said to show 'too little motion'."""
        cfg = self.settings
        if fit is None:
            return "too little motion seen by both sensors"
        if fit.score < cfg.min_score:
            return (f"the IMU explains {fit.score:.0%} of the Kinect's motion, "
                    f"{cfg.min_score:.0%} is needed: too little motion, or not one wrist and "
                    "one session")
        return (f"the IMU saw {fit.energy_ratio:.2f} times as much motion as the Kinect, "
                f"{cfg.min_energy_ratio:g}-{cfg.max_energy_ratio:g} is needed")

    def usable(self, fit) -> bool:
        cfg = self.settings
        return fit is not None and fit.score >= cfg.min_score and \
            cfg.min_energy_ratio <= fit.energy_ratio <= cfg.max_energy_ratio

    def run(self, s: Signals) -> Signals:
        if s.imu is None or s.acc_earth_mps2 is None:
            return s
        n = len(s.imu)
        acc_e = s.acc_earth_mps2
        cfg = self.settings
        if cfg.mapping == "thesis":
            return replace(s, acc_kinect_mps2=acc_e @ THESIS_MAP.T, latency_s=np.zeros(n))
        if cfg.mapping == "identity" or s.kinect is None:
            return replace(s, acc_kinect_mps2=acc_e.copy(), latency_s=np.zeros(n))
        if not s.causal:
            fit = alignment.estimate(s.imu.t_s, s.acc_earth_mps2, s.kinect, t_end_s=np.inf,
                                     **self.fit_options(False))
            if not self.usable(fit):
                return replace(s, acc_kinect_mps2=np.zeros_like(acc_e), latency_s=np.zeros(n),
                               diagnostics=s.with_diagnostics(
                                   alignment=f"no IMU-to-Kinect alignment "
                                             f"({self.unusable_reason(fit)}): the IMU was "
                                             "not used for position"))
            acc_k, heading = self.to_kinect(s, fit)
            return replace(s, acc_kinect_mps2=acc_k, latency_s=np.full(n, fit.latency_s),
                           diagnostics=s.with_diagnostics(alignment=fit, **heading))
        return self._run_causal(s)

    def _run_causal(self, s: Signals) -> Signals:
        """Block-wise estimates, each from data up to its block start only.

        Until the first estimate the IMU acceleration is not used (zero), so the filter
        runs on the Kinect alone; the first latency the data pins down is kept from then on
        (a changing delay would re-order measurements), the rotation is refined at every
        block. The first aligned sample and its rotation go to the diagnostic
        live_aligned_from (the Kalman stage replays the time before it on the IMU), the
        score of the fit each sample is turned by to live_fit_score (how far the Kalman
        stage lets the IMU alone carry the track), and the up it puts in the Kinect frame
        to live_up_kinect (zero before the first fit: the plane stage levels by it).
        """
        cfg = self.settings
        t = s.imu.t_s
        acc_k = np.zeros_like(s.acc_earth_mps2)
        latency = np.zeros(t.size)
        fits = []
        boundary = t[0] + cfg.live_first_fit_s
        frozen_latency = None
        previous = None
        current = None
        aligned_from = None
        score = np.zeros(t.size)  # the score of the fit in use at each sample (0: none)
        up = np.zeros((t.size, 3))  # earth up in the Kinect frame as that fit puts it
        while boundary <= t[-1]:
            fit = self._fit(s, boundary) if self.refit_due(t[0], boundary, current) else None
            next_boundary = self.next_fit_s(t[0], boundary)
            if fit is not None:
                current = fit
                if frozen_latency is None and self.latency_settles(t[0], boundary, fit, previous):
                    frozen_latency = fit.latency_s
                previous = fit
                fits.append((boundary, fit))
            # the block (boundary, next_boundary], by index: a mask per block is O(n) each
            block = slice(*np.searchsorted(t, [boundary, next_boundary], side="right"))
            if current is not None:
                score[block] = current.score
                rotation = self.live_rotation(t, s.acc_earth_mps2, s.kinect, boundary, current)
                acc_k[block] = s.acc_earth_mps2[block] @ rotation.T
                up[block] = rotation[:, 2]
                if aligned_from is None and block.stop > block.start:
                    aligned_from = (block.start, rotation)
            if frozen_latency is not None:
                latency[block] = frozen_latency
            boundary = next_boundary
        return replace(s, acc_kinect_mps2=acc_k, latency_s=latency,
                       diagnostics=s.with_diagnostics(alignment=fits[-1][1] if fits else None,
                                                      alignment_blocks=len(fits),
                                                      live_aligned_from=aligned_from,
                                                      live_fit_score=score,
                                                      live_up_kinect=up))
