"""Fuse the IMU acceleration with the Kinect position (thesis stage 6, and better)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal, NamedTuple, Optional

import numpy as np

from handfuse_app import rows
from handfuse_app.errors import DataError
from handfuse_app.samples import Trajectory
from pipelines import limits
from pipelines.engine import param, stage
from pipelines.kinect_losses import bound_imu_only, jumped_away_and_back
from pipelines.signals import Signals, gyro_bias_unknown_mask


def motion_noise(acc_mps2: np.ndarray, cfg) -> tuple[np.ndarray, np.ndarray]:
    """Where the IMU drives the bias model, and the acceleration noise per sample.

    A row of exact zeros is what the axes stage writes where no IMU-to-Kinect rotation
    is known yet (a real reading is never exactly zero on all three axes).
    """
    imu_ok = rows.any_nonzero(acc_mps2)
    sigma = np.hypot(cfg.acc_sigma_mps2, cfg.acc_sigma_fraction * rows.norms(acc_mps2))
    sigma[~imu_ok] = cfg.coast_sigma_mps2
    return imu_ok, sigma


# the offline smoother re-runs the filter one block at a time instead of storing it all
_SMOOTHER_BLOCK_SAMPLES = 4096


def _robust_sigma(x: np.ndarray) -> np.ndarray:
    """Per-column white-noise level from first differences (MAD; motion barely shows).
    From at most ~100k of the differences, evenly spread: plenty for a median, and an
    hour's session does not pay for sorting all of them."""
    step = max(1, x.shape[0] // 100_000)
    sigma = np.empty(x.shape[1])
    for i in range(x.shape[1]):
        d = x[1::step, i] - x[:-1:step, i]  # np.diff(x[:, i])[::step], only where it is read
        d -= np.median(d)
        sigma[i] = 1.4826 * np.median(np.abs(d, out=d)) / np.sqrt(2.0)
    return sigma


def first_measured(var_m2: np.ndarray) -> int:
    """Index of the first IMU sample carrying a Kinect measurement (n if none does)."""
    measured = np.isfinite(var_m2[:, 0])
    return int(np.argmax(measured)) if measured.any() else var_m2.shape[0]


def last_measured_index(var_m2: np.ndarray) -> np.ndarray:
    """Per sample, the latest sample at or before it carrying a Kinect measurement (-1:
    none yet)."""
    index = np.where(np.isfinite(var_m2[:, 0]), np.arange(var_m2.shape[0]), -1)
    return np.maximum.accumulate(index) if index.size else index


def imu_only_span(t_s, from_index, to_index, last_measured, max_s: float,
                  reach_s: np.ndarray | None = None):
    """Live: (from, to) sample pairs for predict_ahead that carry the track on the IMU
    alone at most max_s past the filter's last Kinect measurement (last_measured: its
    sample for each from_index; -1 none), and at most reach_s[last measurement] where
    given (see imu_only_reach_s). Farther on the position is held where the IMU left it:
    dead reckoning from the IMU alone drifts off (simulated 4-s outages, python -m bench
    accuracy: 2.67 x the error of holding the last frame)."""
    known = last_measured >= 0
    last = np.maximum(last_measured, 0)
    limit_s = np.full(last.shape, float(max_s))
    if reach_s is not None:
        # counted in the filter's own time: the track it carries ahead over the latency
        # (to_index less from_index) is not yet without frames
        ahead_s = t_s[to_index] - t_s[from_index]
        limit_s = np.minimum(limit_s, reach_s[last] + ahead_s)
    finite = known & np.isfinite(limit_s)
    limit = np.searchsorted(t_s, t_s[last] + np.where(finite, limit_s, 0.0), side="right") - 1
    to_index = np.where(finite, np.minimum(to_index, limit), to_index)
    return np.minimum(from_index, to_index), to_index


# Kinect frames come this late anyway past the latency (jitter, a dropped frame): the IMU
# carries the track over it whatever it knows
_FRAMES_LATE_S = 0.1


def imu_only_reach_s(recent_speed_mps: np.ndarray, ps: np.ndarray,
                     max_sigma_bias_mps2: float, fast_mps: float,
                     fit_score: np.ndarray | None = None, min_score: float = 0.0) -> np.ndarray:
    """(n,) how long after each sample the IMU alone may carry the track: only over the
    frames' usual lateness (_FRAMES_LATE_S) where the filter does not know the
    accelerometer bias to max_sigma_bias_mps2 yet (standard deviation, the largest axis
    of the covariances ps (n, 3, 6)), or where the alignment fit the IMU is turned by
    scores below min_score (fit_score (n,): axes' live_fit_score), and the hand has not
    moved as fast as fast_mps lately (recent_speed_mps: hand_recent_speed_mps); no limit
    (inf) elsewhere. An unknown bias b carries the track b t^2 / 2 off (16 cm in a second
    at the prior 0.32 m/s^2), farther than a writing hand moves; a hand drawing in the air
    moves farther still."""
    unsure = ps[:, :, 5].max(axis=1) > max_sigma_bias_mps2 ** 2
    if fit_score is not None and min_score > 0:
        unsure |= fit_score < min_score
    return np.where(unsure & (recent_speed_mps < fast_mps), _FRAMES_LATE_S, np.inf)


# how long the speed of a past stroke counts as the hand's recent speed (a drawing arm
# turning slows down for a moment, a writing hand never reaches its speed)
_RECENT_SPEED_S = 1.0


def hand_recent_speed_mps(xs: np.ndarray, t_s: np.ndarray, carry: tuple = (0.0, -np.inf)):
    """(n,) the hand's recent speed in the filter's states xs (n, 3, 3): the decaying peak
    (kernels.decaying_peak) of their speed over _RECENT_SPEED_S, continued from carry
    (peak, time)."""
    from pipelines.kernels import decaying_peak

    speed = np.sqrt(np.einsum("ij,ij->i", xs[:, :, 1], xs[:, :, 1]))
    return decaying_peak(speed, t_s, _RECENT_SPEED_S, *carry)


def live_reach_s(xs: np.ndarray, ps: np.ndarray, t_s: np.ndarray, cfg,
                 carry: tuple = (0.0, -np.inf),
                 fit_score: np.ndarray | None = None) -> tuple[np.ndarray, tuple]:
    """(imu_only_reach_s of the filter's states xs (n, 3, 3) and covariances ps at t_s,
    the alignment scores fit_score (n,), the carry for the next chunk): the hand's recent
    speed as hand_recent_speed_mps, continued from carry (peak, time)."""
    recent = hand_recent_speed_mps(xs, t_s, carry)
    reach = imu_only_reach_s(recent, ps, cfg.live_imu_only_bias_sigma_mps2,
                             cfg.live_imu_only_fast_mps, fit_score,
                             cfg.live_imu_only_min_score)
    return reach, ((float(recent[-1]), float(t_s[-1])) if t_s.size else carry)


def replay_due(recent_speed_mps_before: float, cfg) -> bool:
    """Live: whether the time before the first aligned sample is replayed on the IMU
    (replay_with_imu), given the hand's recent speed just before it. Not for a fast arm:
    drawing in the air turns the wrist far in a second, and a bias learnt over it on a
    rotation fitted from that second misleads the gaps after it (UTD-MHAD 0.58x -> 0.62x
    hold)."""
    return cfg.live_replay_s > 0 and recent_speed_mps_before < cfg.live_imu_only_fast_mps


def replay_with_imu(t_s, acc_earth_mps2, rotation, pos_m, var_m2, lead_s, bias_walk_mps2,
                    xs_before, aligned_from: int, cfg) -> tuple[np.ndarray, np.ndarray]:
    """Live: the filter's state (x (3, 3), P (3, 6)) at sample aligned_from - 1 had it had
    the IMU, rotated by the first fit's rotation, over the last cfg.live_replay_s before
    it. The fit at aligned_from saw those samples anyway, so this is still causal; the
    filter then meets its first outage with the accelerometer bias learnt (a still start
    shows it plainly) instead of its prior. The replay starts from the prior covariance,
    at the Kinect-only state xs_before (n, 3, 3) just before the window (its bias zero),
    or at the origin from the session's first sample. Arrays are the whole session's
    (at least up to aligned_from); bias_walk_mps2 (n,) as bias_walk."""
    end = aligned_from
    start = int(np.searchsorted(t_s[:end], t_s[end] - cfg.live_replay_s, side="left"))
    window = slice(max(start - 1, 0), end)  # from the state at start - 1 where start > 0
    acc = np.ascontiguousarray(acc_earth_mps2[window] @ rotation.T)
    imu_ok, sigma_acc = motion_noise(acc, cfg)
    prior = prior_covariance(cfg)
    args = BiasFilterArgs(np.zeros((3, 3)), prior, t_s[window], acc, imu_ok, pos_m[window],
                          var_m2[window], lead_s[window], sigma_acc,
                          cfg.vel_sigma_mps_per_sqrt_s, bias_walk_mps2[window],
                          cfg.gate_sigma, cfg.coast_decay_s)
    x = None
    if start > 0:  # the Kinect-only state there, its frame already in it; the bias unknown
        x = np.zeros((3, 3))
        x[:, :2] = xs_before[start - 1, :, :2]
    xs, _, _, _, p_final = filter_span(args, 1 if start > 0 else 0, end - window.start, x,
                                       prior)
    return xs[-1].copy(), p_final


class BiasFilterArgs(NamedTuple):
    """The arguments of the bias-model kernels, in their order (kalman_pvb_filter(*args);
    kalman_pvb_fused_smoothed(*args, block))."""

    x0: np.ndarray
    p0: np.ndarray
    t_s: np.ndarray
    acc_mps2: np.ndarray
    imu_ok: np.ndarray
    pos_m: np.ndarray
    var_m2: np.ndarray
    lead_s: np.ndarray
    sigma_acc: np.ndarray
    sigma_vel: float
    sigma_bias: np.ndarray
    gate: float
    decay_s: float


def filter_span(args: BiasFilterArgs, lo: int, hi: int, x=None, p=None):
    """kernels.kalman_pvb_filter over samples lo..hi-1 of args: (xs, ps, nis, inflation,
    final P) of those samples. From args' prior where lo is 0, else continuing from the
    state x (3, 3), P (3, 6) after sample lo - 1: the kernel starts a run without a
    prediction, so that run begins one sample early, at that state, without its
    measurement."""
    from pipelines.kernels import kalman_pvb_filter

    start = max(lo - 1, 0)
    span = slice(start, hi)
    var = np.array(args.var_m2[span])
    x0, p0 = args.x0, args.p0
    if lo > 0:
        var[0] = np.inf
        x0, p0 = x, p
    xs, ps, nis, inflation, p_final = kalman_pvb_filter(
        np.ascontiguousarray(x0), np.ascontiguousarray(p0), args.t_s[span],
        args.acc_mps2[span], args.imu_ok[span], args.pos_m[span], var, args.lead_s[span],
        args.sigma_acc[span], args.sigma_vel, args.sigma_bias[span], args.gate, args.decay_s)
    skip = lo - start
    return xs[skip:], ps[skip:], nis[skip:], inflation[skip:], p_final


def live_filter(args: BiasFilterArgs, acc_earth_mps2, aligned_from, cfg):
    """The live forward filter (kernels.kalman_pvb_filter's first four results) over
    args, with the time before the first aligned sample replayed on the IMU where due
    (replay_due, replay_with_imu); aligned_from: (that sample, its rotation) as the axes
    stage's diagnostic live_aligned_from, None where the IMU was never aligned."""
    from pipelines.kernels import kalman_pvb_filter

    if aligned_from is None or aligned_from[0] == 0:
        return kalman_pvb_filter(*args)[:4]
    first, rotation = aligned_from
    head = filter_span(args, 0, first)
    x, p = head[0][-1], head[4]
    if replay_due(hand_recent_speed_mps(head[0], args.t_s[:first])[-1], cfg):
        x, p = replay_with_imu(args.t_s, acc_earth_mps2, rotation, args.pos_m, args.var_m2,
                               args.lead_s, args.sigma_bias, head[0], first, cfg)
    tail = filter_span(args, first, args.t_s.size, x, p)
    return tuple(np.concatenate([a, b]) for a, b in zip(head[:4], tail[:4]))


def measured_variances(pos_m: np.ndarray, var_m2: np.ndarray) -> np.ndarray:
    """var_m2, infinite where the position is not finite: the filters read a position only
    where its variance is finite."""
    unusable = np.isfinite(var_m2) & ~np.isfinite(pos_m)
    return np.where(unusable, np.inf, var_m2) if unusable.any() else var_m2


def bias_walk(cfg, n: int, gyro_bias_unknown=None) -> np.ndarray:
    """(n,) the accelerometer bias's random walk per sample: bias_sigma_mps2_per_sqrt_s
    where the gyro bias is being learnt (gyro_bias_unknown, None: everywhere), else
    bias_sigma_gyro_known_mps2_per_sqrt_s (if set)."""
    known = None
    if cfg.bias_sigma_gyro_known_mps2_per_sqrt_s is not None and gyro_bias_unknown is not None:
        known = ~np.asarray(gyro_bias_unknown, dtype=bool)
    if known is None or not known.any():
        # one value: a read-only view of it, not an hour's array (the kernels only read it)
        return np.broadcast_to(float(cfg.bias_sigma_mps2_per_sqrt_s), (n,))
    walk = np.full(n, cfg.bias_sigma_mps2_per_sqrt_s)
    walk[known] = cfg.bias_sigma_gyro_known_mps2_per_sqrt_s
    return walk


def prior_covariance(cfg) -> np.ndarray:
    """(3, 6) the bias model's prior covariance per axis, packed [pp, pv, pb, vv, vb, bb]:
    position as initial_sigma_m (1 m where unset), velocity 0.1 m/s, bias 0.32 m/s^2."""
    init_var = 1.0 if cfg.initial_sigma_m is None else cfg.initial_sigma_m ** 2
    return np.tile(np.array([init_var, 0.0, 0.0, 0.01, 0.0, 0.1]), (3, 1))


def bias_filter_inputs(t_s, acc_mps2, pos_m, var_m2, lead_s, cfg, *, causal: bool,
                       gyro_bias_unknown=None) -> BiasFilterArgs:
    """The bias-model kernels' arguments for settings cfg: the prior at the first Kinect
    position (at the origin when causal: nothing is known before a frame arrives); lead_s
    as Signals.kinect_lead_s (None: every frame taken at its sample); gyro_bias_unknown
    (n,) bool where the orientation learns the gyro bias (None: everywhere)."""
    x0 = np.zeros((3, 3))
    measured = np.flatnonzero(np.isfinite(var_m2[:, 0]))
    if not causal and measured.size:
        x0[:, 0] = pos_m[measured[0]]
    p0 = prior_covariance(cfg)
    acc = np.ascontiguousarray(acc_mps2)
    imu_ok, sigma_acc = motion_noise(acc, cfg)
    lead_s = np.zeros(len(t_s)) if lead_s is None else np.ascontiguousarray(lead_s, dtype=float)
    sigma_bias = bias_walk(cfg, len(t_s), gyro_bias_unknown)
    return BiasFilterArgs(x0, p0, np.ascontiguousarray(t_s), acc, imu_ok,
                          np.ascontiguousarray(pos_m), np.ascontiguousarray(var_m2), lead_s,
                          sigma_acc,
                          cfg.vel_sigma_mps_per_sqrt_s, sigma_bias, cfg.gate_sigma,
                          cfg.coast_decay_s)


def smoothed_bias_model(t_s, acc_mps2, pos_m, var_m2, lead_s, cfg,
                        gyro_bias_unknown=None) -> tuple:
    """The offline filter and RTS smoother of the bias model over given inputs:
    (position (n, 3), variance (n, 3), bias, nis, inflation); see
    kernels.kalman_pvb_fused_smoothed."""
    from pipelines.kernels import kalman_pvb_fused_smoothed

    return kalman_pvb_fused_smoothed(
        *bias_filter_inputs(t_s, acc_mps2, pos_m, var_m2, lead_s, cfg, causal=False,
                            gyro_bias_unknown=gyro_bias_unknown),
        _SMOOTHER_BLOCK_SAMPLES)


def bound_offline_imu_only(t_s, position_m, var_m2, cfg) -> np.ndarray:
    """kinect_losses.bound_imu_only with the settings cfg: held or bridged samples."""
    return bound_imu_only(t_s, position_m, var_m2, reach_s=cfg.end_imu_only_max_s,
                          max_gap_s=cfg.gap_imu_only_max_s)


def smoothed_without_jumps(t_s, acc_mps2, pos_m, var_m2, lead_s, cfg,
                           gyro_bias_unknown=None) -> tuple:
    """smoothed_bias_model's result, smoothed again without the frames of a joint that
    jumped away and back (jumped_away_and_back) if there were any; the variances used
    (those frames infinite) and those frames (n,) bool."""
    result = smoothed_bias_model(t_s, acc_mps2, pos_m, var_m2, lead_s, cfg, gyro_bias_unknown)
    jumped = jumped_away_and_back(t_s, pos_m, var_m2, result[0], lead_s,
                                  min_step_m=cfg.jump_m, max_s=cfg.jump_max_s)
    if jumped.any():
        var_m2 = np.where(jumped[:, None], np.inf, var_m2)
        result = smoothed_bias_model(t_s, acc_mps2, pos_m, var_m2, lead_s, cfg,
                                     gyro_bias_unknown)
    return result, var_m2, jumped


@stage("kalman")
class Kalman:
    """Per-axis Kalman filter: the thesis' [p, v, a] model or [p, v, bias] with the IMU as input."""

    @dataclass(frozen=True)
    class Settings:
        model: Literal["thesis", "bias"] = param(
            "bias", "thesis: state [p, v, a], measurements [Kinect p, IMU a] (eqs. 10-15); "
            "bias: state [p, v, accelerometer bias], IMU acceleration drives the prediction")
        smoother: bool = param(True, "offline: Rauch-Tung-Striebel smoothing of the whole "
                               "session (ignored in live mode)")
        # thesis model
        sigma_samples: int = param(200, "thesis: IMU acceleration std over this many first "
                                   "samples sets Q and R", at_least=2)
        # bias model
        acc_sigma_mps2: float = param(0.5, "bias: acceleration noise driving the prediction "
                                      "(sensor noise plus orientation error), m/s^2", above=0,
                                      at_most=limits.ACC_MPS2)
        acc_sigma_fraction: float = param(0.15, "bias: plus this fraction of |a| (scale and "
                                          "alignment errors grow with the motion)", at_least=0,
                                          at_most=10.0)
        vel_sigma_mps_per_sqrt_s: float = param(0.02, "bias: velocity random walk", above=0,
                                                at_most=limits.SPEED_MPS)
        bias_sigma_mps2_per_sqrt_s: float = param(0.05, "bias: accelerometer bias random walk",
                                                  above=0, at_most=limits.ACC_MPS2)
        bias_sigma_gyro_known_mps2_per_sqrt_s: Optional[float] = param(
            None, "bias: the same where the gyro bias is known (a still start or a profile "
            "gave it, not learnt while writing): the tilt's error, whose gravity leak the "
            "bias takes up, then wanders far less; none = bias_sigma_mps2_per_sqrt_s",
            above=0, at_most=limits.ACC_MPS2)
        gate_sigma: float = param(4.0, "bias: innovations beyond this many sigmas (per axis, "
                                  "on average) are down-weighted", above=0)
        coast_decay_s: float = param(0.15, "bias: where the IMU is not usable (not aligned "
                                     "yet), the velocity decays with this time constant", above=0)
        coast_sigma_mps2: float = param(3.0, "bias: acceleration noise while coasting", above=0,
                                        at_most=limits.ACC_MPS2)
        live_imu_only_max_s: float = param(
            1.0, "bias, live: the track is carried on the IMU alone at most this long past "
            "the last Kinect frame, then held (the IMU alone beats holding the last frame "
            "over simulated 1-s outages, not over 4-s ones: python -m bench accuracy); "
            "inf = never held", above=0, infinite=True)
        live_imu_only_bias_sigma_mps2: float = param(
            0.1, "bias, live: ... and only once the filter knows the accelerometer bias to "
            "this (standard deviation; its prior is 0.32), or the hand moves faster than "
            "live_imu_only_fast_mps: in an outage just after the IMU was aligned (or "
            "before) that the replay (live_replay_s) did not teach the bias, a writing "
            "hand is held at the last frame (simulated words seeds 5 and 21 without the "
            "replay: 6-7 cm inside such outages, 3 cm holding); inf = off", above=0,
            infinite=True)
        live_imu_only_min_score: float = param(
            0.8, "bias, live: ... and only while the alignment fit the IMU is turned by "
            "explains at least this share of the motion (its score, the summary's "
            "'alignment fit'), or the hand moves faster than live_imu_only_fast_mps (a "
            "recording whose fit scored 0.66 ran up to 32 cm off in 2-s outages; held, at "
            "most 5 cm); 0 = off", at_least=0, at_most=1.0)
        live_imu_only_fast_mps: float = param(
            0.5, "bias, live: ... a hand this fast (drawing in the air: UTD-MHAD's circles "
            "reach 3 m/s; handwriting about 0.1 m/s) follows the IMU even so", at_least=0)
        live_replay_s: float = param(
            10.0, "bias, live: when the IMU is first aligned, the filter replays up to "
            "this long before it on the IMU (the alignment fit saw those samples, so "
            "this stays causal), unless the hand moves faster than live_imu_only_fast_mps: "
            "an outage soon after then starts with the accelerometer bias learnt (a still "
            "start shows it) instead of its prior; 0 = off", at_least=0.1, at_most=900.0,
            zero_is_off=True)  # a replay without an IMU sample in it was a traceback
        end_imu_only_max_s: float = param(
            1.0, "bias, offline: before the first and after the last Kinect frame, where "
            "no frame on the far side anchors the smoother, the track follows the IMU alone "
            "at most this long, then holds (and so from either side of a gap longer than "
            "gap_imu_only_max_s); inf = never held", above=0, infinite=True)
        gap_imu_only_max_s: float = param(
            11.0, "bias, offline: a Kinect gap up to this long is filled by the smoother on "
            "the IMU; in a longer one a straight line joins the points end_imu_only_max_s "
            "into it from either side (simulated words, python -m bench accuracy: the "
            "smoother alone beats holding the last frame over 10-s gaps, not over 12-s "
            "ones); inf = always the IMU", above=0, infinite=True)
        jump_m: float = param(0.05, "bias, offline: a Kinect step at least this far off the "
                              "IMU-driven track's own move that is undone within jump_max_s "
                              "marks the frames between as a jumped joint, left out (a "
                              "joint that snapped away for a second pulled the track with "
                              "it); 0 = off", at_least=0)
        jump_max_s: float = param(5.0, "bias, offline: ... undone within this long", above=0)
        initial_sigma_m: Optional[float] = param(None, "prior position sigma (None: P0 = I, "
                                                 "the thesis)", above=0,
                                                 at_most=limits.KINECT_RANGE_M)

    def __init__(self, settings: Settings):
        self.settings = settings

    def run(self, s: Signals) -> Signals:
        if s.imu is None:
            raise DataError("pipeline: the Kalman stage needs IMU data")
        acc = s.acc_kinect_mps2
        if acc is None:
            raise DataError("pipeline: the Kalman stage needs the axes stage before it")
        n = acc.shape[0]
        if s.kinect_on_imu_m is None:  # IMU only: dead reckoning from the origin
            pos = np.zeros((n, 3))
            var = np.full((n, 3), np.inf)
        else:
            pos, var = s.kinect_on_imu_m, measured_variances(s.kinect_on_imu_m,
                                                             s.kinect_var_m2)
        if self.settings.model == "thesis":
            return self._thesis(s, acc, pos, var)
        return self._bias(s, acc, pos, var)

    @staticmethod
    def _first_position(pos, var):
        measured = np.flatnonzero(np.isfinite(var[:, 0]))
        return pos[measured[0]] if measured.size else np.zeros(3)

    def _thesis(self, s, acc, pos, var) -> Signals:
        from pipelines.kernels import kalman_pva

        m = self.settings.sigma_samples
        sigma_acc = np.maximum(np.std(acc[:m], axis=0), 1e-6)
        t = s.imu.t_s
        dt = np.diff(t, prepend=t[0])
        p_init = self._first_position(pos, var)
        out = np.empty((acc.shape[0], 3))
        sig = np.empty((acc.shape[0], 3))
        for axis in range(3):
            x0 = np.array([p_init[axis], 0.0, 0.0])
            p0 = np.eye(3) if self.settings.initial_sigma_m is None else \
                np.diag([self.settings.initial_sigma_m ** 2, 1.0, 1.0])
            xs, vs, _, _ = kalman_pva(x0, p0, pos[:, axis], np.ascontiguousarray(var[:, axis]),
                                      np.ascontiguousarray(acc[:, axis]), sigma_acc[axis] ** 2,
                                      dt, sigma_acc[axis])
            out[:, axis] = xs[:, 0]
            sig[:, axis] = np.sqrt(vs[:, 0])
        return replace(s, trajectory=Trajectory(t.copy(), out, s.quat, sig),
                       kinect_on_imu_m=None, kinect_var_m2=None, kinect_lead_s=None,
                       diagnostics=s.with_diagnostics(acc_sigma_mps2=sigma_acc))

    def _bias(self, s, acc, pos, var) -> Signals:
        from pipelines.kernels import kalman_pvb_filter, predict_ahead

        cfg = self.settings
        t = np.ascontiguousarray(s.imu.t_s)
        acc = np.ascontiguousarray(acc)
        if not s.causal and cfg.smoother:
            (position, var_s, bias, nis, inflation), var, jumped = smoothed_without_jumps(
                t, acc, pos, var, s.kinect_lead_s, cfg, gyro_bias_unknown_mask(s))
            guessed = bound_offline_imu_only(t, position, var, cfg)
            return self._result(replace(s, diagnostics=s.with_diagnostics(
                position_guessed=guessed, kinect_jumped_frames=int(jumped.sum()))), t, acc,
                position, np.sqrt(var_s, out=var_s), bias, nis, inflation)
        inputs = bias_filter_inputs(t, acc, pos, var, s.kinect_lead_s, cfg, causal=s.causal,
                                    gyro_bias_unknown=gyro_bias_unknown_mask(s))
        imu_ok = inputs.imu_ok
        if s.causal:
            xs, ps, nis, inflation = live_filter(inputs, s.acc_earth_mps2,
                                                 s.diagnostics.get("live_aligned_from"), cfg)
            latency = s.latency_s if s.latency_s is not None else np.zeros(t.size)
            from_index = np.searchsorted(t, t - latency, side="right") - 1
            from_index = np.clip(np.minimum(from_index, np.arange(t.size)), 0, None)
            reach_s = live_reach_s(xs, ps, t, cfg,
                                   fit_score=s.diagnostics.get("live_fit_score"))[0]
            from_index, to_index = imu_only_span(
                t, from_index, np.arange(t.size), last_measured_index(inputs.var_m2)[from_index],
                cfg.live_imu_only_max_s, reach_s)
            position = predict_ahead(xs, t, acc, imu_ok, cfg.coast_decay_s, from_index,
                                     to_index)
            # before the filter has had a Kinect frame, where the wrist is is not known
            position[from_index < first_measured(var)] = np.nan
            sigma = np.sqrt(ps[from_index, :, 0])
            # what the filter consumed: a page of the whole track smooths over it
            # (pipelines.live_page)
            s = replace(s, diagnostics=s.with_diagnostics(
                live_measurements=(inputs.pos_m, inputs.var_m2, inputs.lead_s)))
            bias = xs[:, :, 2]
        else:
            xs, ps, nis, inflation, _ = kalman_pvb_filter(*inputs)
            position, sigma, bias = xs[:, :, 0].copy(), np.sqrt(ps[:, :, 0]), xs[:, :, 2]
            guessed = bound_offline_imu_only(t, position, var, cfg)
            s = replace(s, diagnostics=s.with_diagnostics(position_guessed=guessed))
        return self._result(s, t, acc, np.ascontiguousarray(position), sigma,
                            np.ascontiguousarray(bias), nis, inflation)

    @staticmethod
    def _result(s, t, acc, position, sigma, bias, nis, inflation) -> Signals:
        # the stage's arrays are never mutated later, so the trajectory shares the IMU clock
        trajectory = Trajectory(t, position, s.quat, sigma)
        return replace(s, trajectory=trajectory, kinect_on_imu_m=None, kinect_var_m2=None,
                       kinect_lead_s=None,
                       diagnostics=s.with_diagnostics(
                           innovation_nis=nis, kinect_inflation=inflation, acc_bias_mps2=bias,
                           acc_noise_mps2=_robust_sigma(acc)))
