"""Streaming fusion for recording: samples in as they arrive, fused positions out at once.

``LiveFuser`` runs the causal pipeline (``pipelines/live.yaml`` by default) incrementally:
each kernel keeps its state between batches (filter memories, the orientation, the
Kalman state), and the block-wise estimates (IMU -> Kinect rotation and latency, Kinect
noise) are refitted at the same block boundaries as the batch live mode, from the same
past data, so the stream gives the batch live answer (tests compare the two).

The Kinect lags the IMU by ``L``. The Kalman filter is advanced ("committed") only up to
``t - L``, where every frame that can concern it has arrived; the output at ``t`` is the
committed state carried forward on the IMU alone.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy import signal as sps

from handfuse_app.samples import INFERRED, TRACKED, ImuStream, KinectStream, Trajectory
from pipelines import alignment, quaternion
from pipelines.engine import load_pipeline
from pipelines.signals import LIVE, STANDARD_GRAVITY_MPS2, Signals
from pipelines.stages import calibrate as calibrate_stage
from pipelines.stages import orientation as orientation_stage
from pipelines.stages.kalman import (bias_walk, imu_only_span, last_measured_index,
                                     live_reach_s, motion_noise, prior_covariance,
                                     replay_due, replay_with_imu)
from pipelines.stages import sync as sync_stage
from pipelines.stages.lowpass import _butter
from profiles.calibration import ImuCalibration


class _Growing:
    """An append-only array that doubles its capacity (amortised O(1) appends)."""

    def __init__(self, width: tuple = (), dtype=float):
        self._data = np.empty((1024,) + width, dtype=dtype)
        self.size = 0

    def extend(self, rows: np.ndarray) -> None:
        need = self.size + len(rows)
        if need > len(self._data):
            grown = np.empty((max(need, 2 * len(self._data)),) + self._data.shape[1:],
                             dtype=self._data.dtype)
            grown[: self.size] = self._data[: self.size]
            self._data = grown
        self._data[self.size:need] = rows
        self.size = need

    @property
    def view(self) -> np.ndarray:
        return self._data[: self.size]


class LiveFuser:
    """Incremental causal fusion. Feed batches in time order; read ``latest()``."""

    def __init__(self, pipeline: str = "live", *, calibration: ImuCalibration | None = None):
        stages = {s.stage_name: s for s in load_pipeline(pipeline).stages}
        self._axes_stage = stages.get("axes")
        for needed in ("madgwick", "axes", "sync", "kalman"):
            if needed not in stages:
                raise ValueError(f"pipeline '{pipeline}' has no '{needed}' stage")
        if stages["kalman"].settings.model != "bias":
            raise ValueError("live fusion needs the 'bias' Kalman model")
        self._stages = stages
        self.calibration = calibration or ImuCalibration.identity()
        self._low = stages["lowpass"].settings if "lowpass" in stages else None
        self._gyro_bias = stages["calibrate"].settings.gyro_bias if "calibrate" in stages \
            else "profile"
        self._axes = stages["axes"].settings
        self._sync = stages["sync"].settings
        self._kf = stages["kalman"].settings
        self._madgwick = stages["madgwick"].settings
        self._beta = self._madgwick.beta_rad_per_s
        self._init_identity = stages["madgwick"].settings.init == "identity"
        self._still_tilt = self._madgwick.still_start_tilt and not self._init_identity
        # histories (the block-wise fits need the past)
        self._t = _Growing()
        self._acc_earth = _Growing((3,))
        self._acc_kinect = _Growing((3,))
        self._fit_score = _Growing()  # axes' live_fit_score: the score each sample is turned by
        self._up = _Growing((3,))  # axes' live_up_kinect: up in the Kinect frame, by that fit
        self._quat = _Growing((4,))
        self._out = _Growing((3,))
        self._sigma = _Growing((3,))
        self._xs = _Growing((3, 3))  # committed Kalman states
        self._meas_pos = _Growing((3,))  # the Kinect measurements they took, per sample
        self._meas_var = _Growing((3,))
        self._meas_lead = _Growing()  # how long before its sample each was taken
        self._bias_unknown = _Growing(dtype=bool)  # samples whose gyro bias is learnt
        self._last_measured = _Growing(dtype=np.int64)  # per sample: kalman.last_measured_index
        self._reach_s = _Growing()  # per committed sample: kalman.imu_only_reach_s
        self._recent_speed = (0.0, -np.inf)  # kalman.live_reach_s's carry: (peak, time)
        self._k_t = _Growing()
        self._k_pos = _Growing((3,))
        self._k_state = _Growing(dtype=np.int8)
        # kernel states
        self._zi = None
        self._q = None
        self._gyro_bias_rads = np.zeros(3)  # learnt while no still start gave it
        self._x = np.zeros((3, 3))
        self._P = prior_covariance(self._kf)
        self._committed = 0  # IMU samples the Kalman filter has consumed
        self._x_next = None  # a replayed state to continue from instead of the last one
        self._first_measured = np.inf  # the first IMU sample a Kinect frame landed on
        self._rotation = None
        # the first sample the IMU was aligned at and its rotation (the axes stage's
        # live_aligned_from); None once the filter has passed it
        self._aligned_from = None
        self._replay_pending = True
        self._current_fit = None  # the latest usable alignment fit
        self._previous_fit = None  # the last usable alignment fit
        self._latency_s = 0.0
        self._latency_frozen = False
        self._latency_from_s = np.inf  # samples after this time use the latency
        self._next_fit_s = None
        # Kinect noise in force after each time: [(from_s, sigma_m)]
        self._sigma_history = [(-np.inf, np.full(3, sync_stage._LIVE_DEFAULT_SIGMA_M))]
        self._next_sigma_s = None
        self.late_frames = 0  # frames that arrived after their sample was committed
        self._pending = []  # frames not yet given a latency: (t_s, pos, state)
        self._queued = []  # (corrected t_s, pos, var) waiting for their IMU sample
        self._rate_hz = None
        self._still = None  # still-start gyro bias state
        self._rest = None  # rest detection: window, reference, the last samples' acc and fast
        self._horizon = 0  # samples the output has relied on so far (running maximum)
        self._held = None  # a lone first IMU sample waiting for the next

    # -- input ----------------------------------------------------------------------
    def push_kinect(self, batch: KinectStream) -> None:
        if len(batch) == 0:
            return
        self._k_t.extend(batch.t_s)
        self._k_pos.extend(batch.pos_m)
        self._k_state.extend(batch.state)
        for t, pos, state in zip(batch.t_s, batch.pos_m, batch.state):
            usable = state > 0 and np.all(np.isfinite(pos)) and \
                (self._sync.use_inferred or state == TRACKED)
            if usable:
                self._pending.append((float(t), pos.copy(), int(state)))

    def push_imu(self, batch: ImuStream):
        """Process new IMU samples; returns their fused positions (k, 3).

        A lone first sample is held back until the next batch (the filters need the sample
        rate, which one sample does not tell); its position is returned as zeros, and the
        trajectory gets its real value once it has been processed.
        """
        if len(batch) == 0:
            return np.empty((0, 3))
        if self._t.size == 0 and self._held is None and len(batch) == 1:
            self._held = batch
            return np.zeros((1, 3))
        held = 0
        if self._held is not None:
            first, self._held = self._held, None
            held = 1
            batch = ImuStream(np.concatenate([first.t_s, batch.t_s]),
                              np.vstack([first.acc_g, batch.acc_g]),
                              np.vstack([first.gyro_dps, batch.gyro_dps]))
        start = self._t.size
        acc_g, gyro_dps = self._filter(batch)
        acc_g = self.calibration.apply_acc(acc_g)
        gyro_dps, bias_unknown, resting = self._still_start_bias(
            acc_g, self.calibration.apply_gyro(gyro_dps))
        quat = self._orientation(batch.t_s, acc_g, gyro_dps, bias_unknown, resting)
        from pipelines.kernels import earth_linear_acc

        acc_earth = earth_linear_acc(quat, np.ascontiguousarray(acc_g), STANDARD_GRAVITY_MPS2)
        self._t.extend(batch.t_s)
        self._bias_unknown.extend(bias_unknown)
        self._quat.extend(quat)
        self._acc_earth.extend(acc_earth)
        self._acc_kinect.extend(np.zeros_like(acc_earth))
        self._fit_score.extend(np.zeros(acc_earth.shape[0]))
        self._up.extend(np.zeros((acc_earth.shape[0], 3)))
        for i in range(start, self._t.size):
            self._at_sample(i)
        self._commit()
        positions = self._outputs(start)
        return positions[held:]

    # -- stages -----------------------------------------------------------------------
    def _filter(self, batch: ImuStream):
        x = np.hstack([batch.acc_g, batch.gyro_dps])
        if self._low is None:
            return batch.acc_g, batch.gyro_dps
        if self._rate_hz is None:
            self._rate_hz = batch.rate_hz if len(batch) > 1 else 200.0
            cut = np.array([self._low.acc_cutoff_hz] * 3 + [self._low.gyro_cutoff_hz] * 3)
            self._coeffs = []
            for column, cutoff in enumerate(cut):
                if cutoff > 0:
                    b, a = _butter(self._low.order, cutoff, self._rate_hz)
                    self._coeffs.append((column, b, a, sps.lfilter_zi(b, a) * x[0, column]))
        out = x.copy()
        for n, (column, b, a, zi) in enumerate(self._coeffs):
            out[:, column], zi = sps.lfilter(b, a, x[:, column], zi=zi)
            self._coeffs[n] = (column, b, a, zi)
        return out[:, :3], out[:, 3:]

    def _still_start_bias(self, acc_g, gyro_dps):
        """The calibrate stage's still_start rule, streamed: average the gyro while the
        sensor rests from the start; subtract that from the first moving sample on.
        Returns the corrected rates, which samples' bias is still unknown and which belong
        to the still start."""
        resting = np.zeros(len(gyro_dps), dtype=bool)
        if self._gyro_bias != "still_start":
            unknown = self._gyro_bias == "profile" and not np.any(self.calibration.gyro_bias_dps)
            return gyro_dps, np.full(len(gyro_dps), unknown), resting
        if self._still is None:
            self._still = {"gyro0": gyro_dps[0].copy(), "norm0": np.linalg.norm(acc_g[0]),
                           "sum": np.zeros(3), "count": 0, "bias": None, "unknown": False,
                           "acc_sum": np.zeros(3)}
        st = self._still
        out = gyro_dps.copy()
        unknown = np.zeros(len(out), dtype=bool)
        for k in range(len(out)):
            if st["bias"] is None:
                rate = np.linalg.norm(gyro_dps[k] - st["gyro0"])
                norm = np.linalg.norm(acc_g[k])
                if rate < calibrate_stage._STILL_GYRO_DPS and \
                        abs(norm - st["norm0"]) < calibrate_stage._STILL_ACC_G:
                    st["sum"] += gyro_dps[k]
                    st["count"] += 1
                    resting[k] = True
                    continue
                enough = st["count"] >= self._stages["calibrate"].settings.gyro_bias_samples
                st["bias"] = st["sum"] / st["count"] if enough else np.zeros(3)
                st["unknown"] = not enough
            out[k] -= st["bias"]
            unknown[k] = st["unknown"]
        return out, unknown, resting

    def _orientation(self, t_s, acc_g, gyro_dps, bias_unknown, resting):
        from pipelines.kernels import madgwick_imu_bias

        if self._q is None:
            self._q = np.array([1.0, 0, 0, 0]) if self._init_identity \
                else quaternion.from_gravity(acc_g[0])
            dt = np.empty_like(t_s)
            dt[1:] = np.diff(t_s)
            dt[0] = np.median(dt[1:]) if t_s.size > 1 else 1.0 / 200.0
        else:
            dt = np.diff(t_s, prepend=self._t.view[-1])
        beta = self._gains(t_s, acc_g, gyro_dps, bias_unknown)
        # the madgwick stage's still_start_tilt: a prefix of the batch while still
        still = int(resting.sum()) if self._still_tilt else 0
        if still:
            sums = self._still["acc_sum"] + np.cumsum(acc_g[:still], axis=0)
            self._still["acc_sum"] = sums[-1]
            resting_quat = quaternion.from_gravity(sums)
            self._q = resting_quat[-1]
        bias_gain = np.where(bias_unknown, self._madgwick.gyro_bias_gain_rad_per_s2, 0.0)
        moving = slice(still, None)
        quat, self._gyro_bias_rads = madgwick_imu_bias(
            self._q, self._gyro_bias_rads, np.radians(gyro_dps[moving]),
            np.ascontiguousarray(acc_g[moving]), dt[moving], beta[moving], bias_gain[moving])
        if still:
            quat = np.concatenate([resting_quat, quat])
        self._q = quat[-1]
        return quat

    def _gains(self, t_s, acc_g, gyro_dps, bias_unknown) -> np.ndarray:
        """The madgwick stage's gain per sample, its rest rule streamed."""
        cfg = self._madgwick
        beta = self._stages["madgwick"].gains(bias_unknown)
        if cfg.rest_beta_rad_per_s <= 0:
            return beta
        fast = np.linalg.norm(gyro_dps, axis=1) >= cfg.rest_gyro_dps
        if self._rest is None:  # the first batch holds at least two samples
            window = orientation_stage.rest_window_samples(cfg, t_s, causal=True)
            self._rest = {"window": window, "reference": acc_g[0].copy(),
                          "acc": np.empty((0, 3)), "fast": np.empty(0, dtype=bool)}
        st = self._rest
        acc_all = np.concatenate([st["acc"], acc_g])
        fast_all = np.concatenate([st["fast"], fast])
        rest = orientation_stage.rest_flags(acc_all, fast_all, window=st["window"],
                                            acc_std_g=cfg.rest_acc_std_g,
                                            reference_g=st["reference"])[st["fast"].size:]
        keep = st["window"] - 1
        st["acc"], st["fast"] = acc_all[-keep:], fast_all[-keep:]
        beta[rest] = cfg.rest_beta_rad_per_s
        return beta

    def _at_sample(self, i: int) -> None:
        """Block-wise refits whose boundary sample i has just crossed, then frame lags."""
        t = self._t.view
        if self._next_fit_s is None:
            self._next_fit_s = t[0] + self._axes.live_first_fit_s
            self._next_sigma_s = t[0] + sync_stage._LIVE_SIGMA_REFIT_S
        while t[i] > self._next_sigma_s:
            kinect = self._kinect_upto(self._next_sigma_s)
            if np.count_nonzero(kinect.state == TRACKED) > 30:
                self._sigma_history.append((self._next_sigma_s,
                                            sync_stage.robust_noise_sigma_m(kinect)))
            self._next_sigma_s += sync_stage._LIVE_SIGMA_REFIT_S
        while t[i] > self._next_fit_s:
            self._refit(self._next_fit_s, i)
            self._next_fit_s = self._axes_stage.next_fit_s(t[0], self._next_fit_s)
        if self._rotation is not None:
            self._acc_kinect.view[i] = self._acc_earth.view[i] @ self._rotation.T
            self._fit_score.view[i] = self._current_fit.score
            self._up.view[i] = self._rotation[:, 2]
            if self._aligned_from is None:
                self._aligned_from = (i, self._rotation.copy())
        # frames that arrived by this sample get this sample's latency; the filter may
        # already have passed their corrected time (the batch live mode drops them too)
        lag = self._latency_s if self._latency_frozen else 0.0
        passed = self._horizon  # the furthest the filter has been allowed before sample i
        self._horizon = max(self._horizon, int(np.searchsorted(
            t, t[i] - float(self._lag_at(t[i:i + 1])[0]), side="right")))
        while self._pending and self._pending[0][0] <= t[i]:
            t_k, pos, state = self._pending.pop(0)
            self._queued.append((t_k - lag, pos, state, passed))

    def _kinect_upto(self, t_end_s: float) -> KinectStream:
        n = int(np.searchsorted(self._k_t.view, t_end_s, side="right"))
        pos = self._k_pos.view[:n].copy()
        state = self._k_state.view[:n].copy()
        pos[state == 0] = np.nan
        return KinectStream(self._k_t.view[:n], pos, state)

    def _refit(self, boundary_s: float, i: int) -> None:
        t, acc_earth = self._t.view[: i + 1], self._acc_earth.view[: i + 1]
        kinect = self._kinect_upto(boundary_s)
        fit = None
        if self._axes_stage.refit_due(t[0], boundary_s, self._current_fit):
            fit = alignment.estimate(t, acc_earth, kinect, t_end_s=boundary_s,
                                     **self._axes_stage.fit_options(live=True))
        if self._axes_stage.usable(fit):
            self._current_fit = fit
            if not self._latency_frozen and self._axes_stage.latency_settles(
                    self._t.view[0], boundary_s, fit, self._previous_fit):
                self._latency_s = fit.latency_s
                self._latency_frozen = True
                self._latency_from_s = boundary_s
            self._previous_fit = fit
        if self._current_fit is not None:
            self._rotation = self._axes_stage.live_rotation(t, acc_earth, kinect, boundary_s,
                                                            self._current_fit)

    def _lag_at(self, t_s: np.ndarray) -> np.ndarray:
        return np.where(t_s > self._latency_from_s, self._latency_s, 0.0)

    def _sigma_at(self, t_s: float) -> np.ndarray:
        for from_s, sigma_m in reversed(self._sigma_history):
            if t_s > from_s:
                return sigma_m
        return self._sigma_history[0][1]

    def _commit(self) -> None:
        """Advance the Kalman filter over samples every relevant frame has reached."""
        t = self._t.view
        # the running maximum: when the latency first becomes known the horizon steps back,
        # but frames for samples before the old horizon count as late (dropped) anyway
        horizon = self._horizon
        if horizon <= self._committed:
            return
        lo, hi = self._committed, horizon
        pos = np.zeros((hi - lo, 3))
        var = np.full((hi - lo, 3), np.inf)
        lead = np.zeros(hi - lo)
        # each queued frame lands on the first IMU sample at/after its corrected time
        keep = []
        for item in self._queued:
            j = int(np.searchsorted(t, item[0], side="left"))
            if j >= hi:
                keep.append(item)
                continue
            if j < max(lo, item[3]):
                self.late_frames += 1
            else:
                var_m2 = self._sync.tracked_factor * self._sigma_at(t[j]) ** 2
                if item[2] == INFERRED:
                    var_m2 = self._sync.inferred_factor * var_m2
                pos[j - lo] = item[1]
                var[j - lo] = var_m2
                lead[j - lo] = t[j] - item[0]
                self._first_measured = min(self._first_measured, j)
        self._queued = keep
        self._meas_pos.extend(pos)  # kept for the page (pipelines.live_page)
        self._meas_var.extend(var)
        self._meas_lead.extend(lead)
        local = last_measured_index(var)
        before = int(self._last_measured.view[-1]) if self._last_measured.size else -1
        self._last_measured.extend(np.where(local >= 0, local + lo, before))
        split = self._replay_split(lo, hi)
        if split is None:
            self._filter_chunk(lo, hi, pos, var, lead)
        else:  # Kinect-only up to the first aligned sample, from the replayed state on
            if split > lo:
                self._filter_chunk(lo, split, pos[:split - lo], var[:split - lo],
                                   lead[:split - lo])
            self._replay(split)
            self._filter_chunk(split, hi, pos[split - lo:], var[split - lo:],
                               lead[split - lo:])
        self._committed = hi

    def _replay_split(self, lo: int, hi: int):
        """The first aligned sample if the chunk lo..hi-1 reaches it and it is yet to be
        met (kalman.live_filter's split), else None."""
        if not self._replay_pending or self._aligned_from is None:
            return None
        first = self._aligned_from[0]
        if first >= hi or first == 0:
            self._replay_pending = first >= hi
            return None
        self._replay_pending = False
        return first

    def _replay(self, first: int) -> None:
        """Where due, the Kalman state after sample first - 1 replaced by the replay of
        the time before it on the IMU (kalman.replay_with_imu)."""
        # the filter has just passed sample first - 1: the carry is its recent speed
        if not replay_due(self._recent_speed[0], self._kf):
            return
        self._x_next, self._P_last = replay_with_imu(
            self._t.view, self._acc_earth.view, self._aligned_from[1], self._meas_pos.view,
            self._meas_var.view, self._meas_lead.view,
            bias_walk(self._kf, first, self._bias_unknown.view[:first]), self._xs.view, first,
            self._kf)

    def _filter_chunk(self, lo: int, hi: int, pos, var, lead) -> None:
        """Advance the Kalman filter over samples lo..hi-1 (pos, var, lead: their
        measurements), from its state after sample lo - 1."""
        from pipelines.kernels import kalman_pvb_filter

        t = self._t.view
        acc = self._acc_kinect.view
        first = lo == 0
        # after the first chunk one sample of overlap: the kernel predicts from the previous
        chunk = slice(lo if first else lo - 1, hi)
        t_chunk, acc_chunk = t[chunk], acc[chunk]
        if not first:
            pos = np.vstack([np.zeros((1, 3)), pos])
            var = np.vstack([np.full((1, 3), np.inf), var])
            lead = np.concatenate([[0.0], lead])
        imu_ok, sigma_acc = motion_noise(acc_chunk, self._kf)
        x0, p0 = self._x, self._P
        if not first:
            x0 = self._xs.view[-1] if self._x_next is None else self._x_next
            p0 = self._P_last
            self._x_next = None
        xs, ps, _, _, p_final = kalman_pvb_filter(
            np.ascontiguousarray(x0), np.ascontiguousarray(p0), np.ascontiguousarray(t_chunk),
            np.ascontiguousarray(acc_chunk), imu_ok, pos, var, lead, sigma_acc,
            self._kf.vel_sigma_mps_per_sqrt_s,
            bias_walk(self._kf, t_chunk.size, self._bias_unknown.view[chunk]),
            self._kf.gate_sigma, self._kf.coast_decay_s)
        if not first:
            xs, ps = xs[1:], ps[1:]
        self._xs.extend(xs)
        self._sigma.extend(np.sqrt(ps[:, :, 0]))
        reach_s, self._recent_speed = live_reach_s(xs, ps, t[lo:hi], self._kf,
                                                   self._recent_speed,
                                                   self._fit_score.view[lo:hi])
        self._reach_s.extend(reach_s)
        self._P_last = p_final

    def _outputs(self, start: int) -> np.ndarray:
        from pipelines.kernels import predict_ahead

        t = self._t.view
        n = t.size
        index = np.arange(start, n)
        from_index = np.searchsorted(t, t[index] - self._lag_at(t[index]), side="right") - 1
        from_index = np.clip(np.minimum(from_index, index), 0, None)
        from_index = np.minimum(from_index, self._committed - 1)
        if self._committed == 0:
            positions = np.zeros((index.size, 3))
        else:
            from_index, to_index = imu_only_span(
                t, from_index, index, self._last_measured.view[from_index],
                self._kf.live_imu_only_max_s, self._reach_s.view)
            lo = int(from_index.min())
            xs = self._xs.view[lo:]
            acc = np.ascontiguousarray(self._acc_kinect.view[lo:])
            positions = predict_ahead(np.ascontiguousarray(xs), np.ascontiguousarray(t[lo:]),
                                      acc, np.any(acc != 0.0, axis=1), self._kf.coast_decay_s,
                                      from_index - lo, to_index - lo)
        # before the filter has had a Kinect frame, where the wrist is is not known
        positions[from_index < self._first_measured] = np.nan
        self._out.extend(positions)
        return positions

    # -- output -----------------------------------------------------------------------
    def latest(self):
        """(t_s, pos_m) of the newest fused sample, or None before any (pos_m is NaN
        until the first Kinect frame has reached the filter)."""
        if self._out.size == 0:
            return None
        return float(self._t.view[-1]), self._out.view[-1].copy()

    def trajectory(self, *, with_pen: bool = True) -> Trajectory:
        """Everything fused so far; with the causal plane and pen stages when asked."""
        traj = Trajectory(self._t.view.copy(), self._out.view.copy(), self._quat.view.copy())
        if not with_pen or "plane" not in self._stages or "pen" not in self._stages:
            return traj
        s = Signals(None, None, mode=LIVE, trajectory=traj,
                    diagnostics={"live_up_kinect": self._up.view})
        s = self._stages["plane"].run(s)
        s = self._stages["pen"].run(s)
        return replace(s.trajectory)

    def page(self) -> Signals:
        """Everything fused so far as a page shows it (pipelines.live_page): the filter's
        inputs smoothed over the whole past, plane and pen strokes from all of it."""
        from pipelines.live_page import FilterInputs, page_signals

        # samples the filter has not reached yet carry no measurement (as in batch live)
        waiting = self._t.size - self._committed
        rotation = None if self._current_fit is None else self._current_fit.rotation
        inputs = FilterInputs(self._t.view, self._acc_kinect.view,
                              np.vstack([self._meas_pos.view, np.zeros((waiting, 3))]),
                              np.vstack([self._meas_var.view, np.full((waiting, 3), np.inf)]),
                              np.concatenate([self._meas_lead.view, np.zeros(waiting)]),
                              self._acc_earth.view, rotation, self._bias_unknown.view,
                              self._kinect_upto(np.inf), self.latency_s)
        return page_signals(self.trajectory(with_pen=False), inputs, self._stages)

    @property
    def latency_s(self) -> float:
        return self._latency_s if self._latency_frozen else 0.0


def warm_up(pipeline: str = "live", *, with_page: bool = False) -> None:
    """Fuse three seconds of made-up writing once, so that the compiled kernels are loaded
    (from numba's cache; on a machine without one they compile, which takes seconds)
    before a recording's devices open rather than in its first read, where the samples
    would wait for them. with_page: draw a live page too (its smoother)."""
    t_s = np.arange(600) / 200.0
    circle = np.column_stack([np.cos(2 * np.pi * t_s), np.sin(2 * np.pi * t_s),
                              np.zeros_like(t_s)])
    acc_g = np.array([0.0, 0.0, 1.0]) - 0.05 * (2 * np.pi) ** 2 / STANDARD_GRAVITY_MPS2 * circle
    gyro_dps = np.zeros((t_s.size, 3))
    frames = slice(None, None, 7)
    fuser = LiveFuser(pipeline)
    fuser.push_kinect(KinectStream(t_s[frames], 0.05 * circle[frames],
                                   np.full(t_s[frames].size, TRACKED, dtype=np.int8)))
    fuser.push_imu(ImuStream(t_s, acc_g, gyro_dps))
    fuser.latest()
    if with_page:
        fuser.page()
