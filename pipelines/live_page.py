"""What a live page shows: the causal run so far, smoothed and segmented as a whole.

The live trajectory's rows are strictly causal: each is the filter's best guess at its own
moment, corrected at every Kinect frame, so drawn as it stands the ink is a 30-Hz sawtooth
that an outage bends, and its per-sample plane and pen state, decided before the rest of
the writing was seen, tilt lines and join words. A page, though, is redrawn from
everything recorded so far (`record --live-page`, `export --mode live`), so it may look
back over that past: the filter's own inputs (the IMU acceleration as the live alignment
turned it, the Kinect frames it took) are smoothed by the offline Rauch-Tung-Striebel pass,
and the plane and pen strokes found by the offline rules. The page at time T still depends
only on data up to T; the trajectory rows stay causal.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from handfuse_app.samples import KinectStream, Trajectory
from pipelines.signals import OFFLINE, Signals, gyro_bias_unknown_mask

# fewer known positions than this draw no page (no plane can be fitted)
_MIN_KNOWN = 12


@dataclass(frozen=True)
class FilterInputs:
    """What the live Kalman filter consumed, one row per IMU sample: the acceleration in
    the Kinect frame (zero before the first alignment) and the Kinect measurement
    (position, variance; inf where none); and, for the rows before the first alignment,
    the earth-frame acceleration with the IMU-to-Kinect rotation known now (None: none
    yet). lead_s: how long before its row each measurement was taken; gyro_bias_unknown:
    the rows whose gyro bias the orientation learnt (None: all)."""

    t_s: np.ndarray
    acc_kinect_mps2: np.ndarray
    pos_m: np.ndarray
    var_m2: np.ndarray
    lead_s: np.ndarray
    acc_earth_mps2: Optional[np.ndarray] = None
    rotation: Optional[np.ndarray] = None
    gyro_bias_unknown: Optional[np.ndarray] = None
    #: the Kinect frames so far and the latency known now: the page places every frame
    #: with it (placed_now), where the filter placed those before it was known with none
    kinect: Optional[KinectStream] = None
    latency_s: float = 0.0

    def acceleration(self) -> np.ndarray:
        """The acceleration to smooth with: the rows the live filter had to run without
        the IMU (no rotation known yet) turned by the rotation known now, so that the
        start is not drawn from the Kinect alone (a still hand would scribble)."""
        acc = self.acc_kinect_mps2
        if self.rotation is None or self.acc_earth_mps2 is None:
            return acc
        unaligned = ~np.any(acc != 0.0, axis=1)
        if not unaligned.any():
            return acc
        acc = acc.copy()
        acc[unaligned] = self.acc_earth_mps2[unaligned] @ self.rotation.T
        return acc


def smoothed_track(inputs: FilterInputs, kalman_settings) -> np.ndarray:
    """(n, 3) positions from the offline smoother over the live filter's inputs, without
    the frames of a joint that jumped away and back (as offline); NaN before the first
    Kinect measurement, in a long gap past a second from either side
    (kinect_losses.bound_imu_only) and, in an outage still going on, past the IMU-only limit
    after the last one (nothing is known there: the IMU alone drifts off, and a page drew
    it as a stroke running away while the Kinect was lost)."""
    from pipelines.stages.kalman import bound_offline_imu_only, smoothed_without_jumps

    measured = np.flatnonzero(np.isfinite(inputs.var_m2[:, 0]))
    position = np.full((inputs.t_s.size, 3), np.nan)
    if measured.size == 0 or inputs.t_s.size < 2:
        return position
    pos = np.where(np.isfinite(inputs.var_m2), inputs.pos_m, 0.0)
    # as offline: a joint that jumped away and back is left out
    (position, _, _, _, _), var, _ = smoothed_without_jumps(
        inputs.t_s, inputs.acceleration(), pos, inputs.var_m2, inputs.lead_s,
        kalman_settings, inputs.gyro_bias_unknown)
    # a long gap as offline: the IMU alone carries the track a second into it from
    # either side; the page draws nothing between
    guessed = bound_offline_imu_only(inputs.t_s, position, var, kalman_settings)
    position[guessed] = np.nan
    position[:measured[0]] = np.nan
    limit_s = inputs.t_s[measured[-1]] + kalman_settings.live_imu_only_max_s
    position[inputs.t_s > limit_s] = np.nan
    return position


# the IMU's acceleration varies less than this (RMS about its mean over _STILL_WINDOW_S)
# while the hand is still: its noise is 0.03-0.05 m/s^2, writing moves it by 0.5-2 m/s^2
_STILL_MPS2 = 0.15
_STILL_WINDOW_S = 0.25
# ... and the track moves less than this over _STILL_MOVE_WINDOW_S: a hand drawing a
# straight line at a steady speed accelerates as little as a still one (simulated
# triangles: the IMU alone called 95 % of the drawing still, and the live page showed 1 %
# of it); the track's jitter and its settling at the start before the IMU is aligned
# stay below it (2 cm did not: a recording stopped in its still start drew ink)
_STILL_MOVE_M = 0.03
_STILL_MOVE_WINDOW_S = 0.5


def imu_still(t_s: np.ndarray, acc_mps2: np.ndarray,
              pos_m: Optional[np.ndarray] = None) -> np.ndarray:
    """(n,) where the hand is still by the IMU: the acceleration's RMS deviation from its
    running mean over _STILL_WINDOW_S below _STILL_MPS2 (an uncalibrated board's offset
    and the tilt's gravity leak are constant over that long: they do not count), and
    where the track pos_m (n, 3) is known, moving less than _STILL_MOVE_M over
    _STILL_MOVE_WINDOW_S about the sample."""
    from scipy import ndimage

    from pipelines.stages.pen import sample_step_s

    if t_s.size < 3:
        return np.zeros(t_s.size, dtype=bool)
    step_s = sample_step_s(t_s)
    width = max(3, int(round(_STILL_WINDOW_S / step_s)))
    mean = ndimage.uniform_filter1d(acc_mps2, width, axis=0, mode="nearest")
    square = ndimage.uniform_filter1d(acc_mps2 ** 2, width, axis=0, mode="nearest")
    variance = np.clip(square - mean ** 2, 0.0, None).sum(axis=1)
    still = variance < _STILL_MPS2 ** 2
    if pos_m is not None:
        half = max(1, int(round(0.5 * _STILL_MOVE_WINDOW_S / step_s)))
        index = np.arange(t_s.size)
        later = pos_m[np.minimum(index + half, t_s.size - 1)]
        earlier = pos_m[np.maximum(index - half, 0)]
        moved_m = np.linalg.norm(later - earlier, axis=1)
        still &= ~(moved_m >= _STILL_MOVE_M)  # unknown (NaN): the IMU's word alone
    return still


def placed_now(inputs: FilterInputs, sync_stage) -> FilterInputs:
    """The inputs with every Kinect frame so far placed on the IMU clock with the latency
    known now, and the noise estimated from all of them (sync_stage.place as offline: the
    live filter's noise, re-estimated every 5 s over the frames so far, made each page of
    a 10-min session cost 0.4 s, against 13 ms). Until the live fit fixes the latency the
    filter places frames with none, and a drawing arm outruns that: UTD-MHAD's live pages,
    whose latencies of 100-190 ms were fixed 2-3 s into 3-4-s trials, strayed 5.2 cm RMS
    from the Kinect (median over the 31 trials; 15 cm at worst, an X without its second
    stroke), 2.5 cm placed now (offline 2.0 cm)."""
    if inputs.kinect is None or len(inputs.kinect) == 0 or not inputs.latency_s:
        return inputs  # no latency known: placed as the filter placed them
    held, var, lead, _, _ = sync_stage.place(
        inputs.t_s, inputs.kinect, np.full(inputs.t_s.size, inputs.latency_s), causal=False)
    return replace(inputs, pos_m=held, var_m2=var, lead_s=lead)


def page_signals(trajectory: Trajectory, inputs: FilterInputs, stages: dict) -> Signals:
    """The page's view of a live run: the trajectory's rows (times, quaternions) with
    the smoothed positions (rows without inputs keep theirs), then the plane and pen
    stages of ``stages`` ({name: stage}) run offline. Before enough positions are known
    there is no plane: plane_normal stays None."""
    if "sync" in stages:
        inputs = placed_now(inputs, stages["sync"])
    pos = np.array(trajectory.pos_m, dtype=float)
    n = min(inputs.t_s.size, len(trajectory))
    pos[:n] = smoothed_track(inputs, stages["kalman"].settings)[:n]
    # the rotation tells the plane stage where up is (a short session's level desk); the
    # IMU, where the hand is still before and after it moves (before the IMU is aligned
    # the track is the Kinect's alone, whose jitter reads as motion to the pen stage)
    diagnostics = {"kinect_from_earth": inputs.rotation}
    if inputs.acc_earth_mps2 is not None and inputs.t_s.size:
        still = np.zeros(len(trajectory), dtype=bool)
        still[:n] = imu_still(inputs.t_s, inputs.acc_earth_mps2, pos[:inputs.t_s.size])[:n]
        diagnostics["imu_still"] = still
    s = Signals(None, None, mode=OFFLINE,
                trajectory=replace(trajectory, pos_m=pos, pen=None, extra={}),
                diagnostics=diagnostics)
    if not drawable(s):
        return s
    for name in ("plane", "pen"):
        if name in stages:
            s = stages[name].run(s)
    return s


def drawable(signals: Signals) -> bool:
    """Whether enough positions are known to fit a plane and draw a page."""
    pos = signals.trajectory.pos_m
    return np.count_nonzero(np.all(np.isfinite(pos), axis=1)) >= _MIN_KNOWN


def result_page(signals: Signals, pipeline) -> Signals:
    """page_signals of a batch live run (the Signals its pipeline returned); a run whose
    filter left no inputs to smooth (the thesis model) is drawn as it is."""
    if "live_measurements" not in signals.diagnostics:
        return signals
    measured_pos, measured_var, measured_lead = signals.diagnostics["live_measurements"]
    fit = signals.diagnostics.get("alignment")
    latency_s = 0.0 if signals.latency_s is None or not signals.latency_s.size else \
        float(signals.latency_s[-1])
    inputs = FilterInputs(signals.imu.t_s, signals.acc_kinect_mps2, measured_pos, measured_var,
                          measured_lead,
                          signals.acc_earth_mps2, getattr(fit, "rotation", None),
                          gyro_bias_unknown_mask(signals), signals.kinect, latency_s)
    return page_signals(signals.trajectory, inputs,
                        {stage.stage_name: stage for stage in pipeline.stages})
