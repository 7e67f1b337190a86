"""Madgwick 6-DOF orientation (thesis stage 3)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal, Optional

import numpy as np

from handfuse_app import rows
from pipelines import limits, quaternion
from pipelines.engine import param, stage
from pipelines.signals import Signals, gyro_bias_unknown_mask


def sample_intervals_s(t_s: np.ndarray) -> np.ndarray:
    """Time since the previous sample; the first gets the median interval."""
    dt = np.empty_like(t_s)
    if t_s.size > 1:
        dt[1:] = np.diff(t_s)
        dt[0] = np.median(dt[1:])
    elif t_s.size:
        dt[0] = 0.0
    return dt


def rest_flags(acc_g: np.ndarray, fast: np.ndarray, *, window: int, acc_std_g: float,
               reference_g: np.ndarray) -> np.ndarray:
    """at_rest from the accelerometer (n, 3) and 'turning fast' per sample; reference_g
    (3,) is subtracted first (small numbers keep the running sums exact enough). A
    streaming caller passes the last window - 1 samples before the new ones and keeps
    the new flags."""
    from pipelines.kernels import rest_window_flags

    return rest_window_flags(np.asarray(acc_g, dtype=np.float64), np.asarray(fast, dtype=bool),
                             int(window), np.asarray(reference_g, dtype=np.float64),
                             acc_std_g ** 2)


def at_rest(acc_g: np.ndarray, gyro_dps: np.ndarray, *, window: int, gyro_max_dps: float,
            acc_std_g: float) -> np.ndarray:
    """Samples that end a window of rest: the angular rate stayed below gyro_max_dps and
    the accelerometer steady (its vector's standard deviation below acc_std_g) over the
    last `window` samples (only past samples: causal).

    The vector's spread, not |a| against 1 g: an uncalibrated accelerometer that reads
    1.05 g at rest still counts as resting, and a hand gliding without turning does not
    (its acceleration swings the reading's direction).
    """
    reference = acc_g[0] if acc_g.shape[0] else np.zeros(3)
    return rest_flags(acc_g, rows.norms(gyro_dps) >= gyro_max_dps,
                      window=window, acc_std_g=acc_std_g, reference_g=reference)


def rest_window_samples(settings, t_s: np.ndarray, *, causal: bool,
                        median_step_s: float | None = None) -> int:
    """The rest window in samples: from the median interval offline (median_step_s where
    the caller has it: an hour's takes ~10 ms), from the first interval in live mode
    (known from the second sample on)."""
    if causal:
        step_s = float(t_s[1] - t_s[0])
    else:
        step_s = float(np.median(np.diff(t_s)) if median_step_s is None else median_step_s)
    return max(2, int(round(settings.rest_window_s / step_s)))


@stage("madgwick")
class Madgwick:
    """Madgwick gradient-descent filter on accelerometer + gyroscope; quaternion output."""

    @dataclass(frozen=True)
    class Settings:
        beta_rad_per_s: float = param(0.1, "filter gain (rad/s); higher trusts the accelerometer more",
                                      at_least=0, at_most=limits.GAIN)
        init: Literal["identity", "accelerometer"] = param(
            "accelerometer", "identity (the thesis: needs a long static wait) or the tilt "
            "seen by the first accelerometer readings")
        # Offline the readings are averaged in the frame the sensor started in, each turned
        # there by the gyroscope: UTD-MHAD trials start mid-stroke, a plain mean of their
        # first 0.4 s tilted the start by 20-35 degrees, and the writing-sized gain kept
        # most of that.
        init_samples: Optional[int] = param(
            None, "offline, init: accelerometer: the first readings averaged, each turned into "
            "the frame the sensor started in by the gyroscope (None: those of the first "
            "init_window_s)", at_least=1)
        init_window_s: float = param(1.0, "offline: how long init_samples None averages over "
                                     "(long enough for a stroke's own acceleration to "
                                     "average out)", above=0)
        # While the sensor rests its accelerometer measures gravity alone, so the tilt can
        # be pulled in fast: after a fast flip the gyroscope saturates and a writing-sized
        # gain would take minutes to level the sensor again.
        beta_gyro_known_rad_per_s: Optional[float] = param(
            None, "the gain where the gyro bias is known (a still start or a profile gave "
            "it; none = beta_rad_per_s): the gyroscope alone then holds the tilt, and a "
            "lower gain lets the hand's own acceleration pull it less", at_least=0,
            at_most=limits.GAIN)
        rest_beta_rad_per_s: float = param(0.0, "gain while the sensor rests (0: the same "
                                           "as beta_rad_per_s)", at_least=0,
                                           at_most=limits.GAIN)
        rest_window_s: float = param(0.25, "rest: this long with ...", above=0)
        rest_gyro_dps: float = param(3.0, "... angular rate below this and ...", above=0)
        rest_acc_std_g: float = param(0.01, "... the accelerometer steady within this "
                                      "standard deviation (of its vector)", above=0)

        # Without a still start the gyroscope's bias (up to a few deg/s on MEMS parts) is
        # more than a writing-sized gain can hold the tilt against: it runs away by tens
        # of degrees within seconds, and the gravity it leaks swamps the IMU's motion.
        gyro_bias_gain_rad_per_s2: float = param(
            0.0, "where the calibrate stage found no gyro bias (no still start), learn it "
            "from the tilt error with this gain (0: off)", at_least=0, at_most=limits.GAIN)
        # Live, the still start's gyro bias is known only once the start is over: the
        # gyroscope integrated it meanwhile, and a 2-s start left a tilt of about 3 degrees
        # whose gravity leak (0.5 m/s^2) a writing-sized gain took many seconds to level.
        still_start_tilt: bool = param(
            True, "through a still start (calibrate: gyro_bias: still_start) the tilt is "
            "the accelerometer's mean so far (with init: accelerometer)")

    def __init__(self, settings: Settings):
        self.settings = settings

    def gains(self, gyro_bias_unknown: np.ndarray) -> np.ndarray:
        """The gain per sample (rad/s) outside rests, from where the gyro bias is
        unknown (n,) bool."""
        cfg = self.settings
        known_beta = cfg.beta_rad_per_s if cfg.beta_gyro_known_rad_per_s is None \
            else cfg.beta_gyro_known_rad_per_s
        return np.where(gyro_bias_unknown, cfg.beta_rad_per_s, known_beta)

    def bias_gains(self, n: int, unknown_from) -> np.ndarray:
        """The gyro-bias learning gain per sample (rad/s^2)."""
        gains = np.zeros(n)
        if unknown_from is not None and self.settings.gyro_bias_gain_rad_per_s2 > 0:
            gains[unknown_from:] = self.settings.gyro_bias_gain_rad_per_s2
        return gains

    def init_count(self, t_s: np.ndarray) -> int:
        """Offline: how many first samples the accelerometer init averages."""
        cfg = self.settings
        if cfg.init_samples is not None:
            return cfg.init_samples
        return max(1, int(np.searchsorted(t_s, t_s[0] + cfg.init_window_s, side="left")))

    def initial_quaternion(self, imu, *, causal: bool) -> np.ndarray:
        from pipelines.kernels import madgwick_imu

        acc_g = imu.acc_g
        if self.settings.init == "identity" or acc_g.shape[0] == 0:
            return np.array([1.0, 0.0, 0.0, 0.0])
        if causal:  # the first sample alone (averaging would look ahead)
            return quaternion.from_gravity(acc_g[0])
        count = self.init_count(imu.t_s)
        # each reading in the frame the sensor started in: the gyroscope alone (gain 0)
        turned = madgwick_imu(np.array([1.0, 0.0, 0.0, 0.0]),
                              np.radians(imu.gyro_dps[:count]), np.ascontiguousarray(acc_g[:count]),
                              sample_intervals_s(imu.t_s[:count]), 0.0)
        return quaternion.from_gravity(quaternion.rotate(turned, acc_g[:count]).mean(axis=0))

    def still_start_quaternions(self, acc_g: np.ndarray, still: int, *, causal: bool):
        """The orientation through the first `still` samples (at rest): the tilt of the
        accelerometer's mean, over the samples so far when causal; (still, 4)."""
        rest = acc_g[:still]
        if causal:
            mean = np.cumsum(rest, axis=0)  # the scale does not change the direction
        else:
            mean = np.broadcast_to(rest.mean(axis=0), rest.shape)
        return quaternion.from_gravity(mean)

    def run(self, s: Signals) -> Signals:
        if s.imu is None:
            return s
        from pipelines.kernels import madgwick_imu_bias

        cfg = self.settings
        imu = s.imu
        still = s.still_start_samples if cfg.still_start_tilt and cfg.init == "accelerometer" \
            else 0
        if still and not s.causal and still < self.init_count(imu.t_s):
            still = 0  # a shorter rest tells the tilt less well than the init samples do
        still = min(still, len(imu))
        if still:
            resting = self.still_start_quaternions(imu.acc_g, still, causal=s.causal)
            q0 = resting[-1]
        else:
            q0 = self.initial_quaternion(imu, causal=s.causal)
        beta = self.gains(gyro_bias_unknown_mask(s))
        dt_s = sample_intervals_s(imu.t_s)  # the first is the median interval
        if cfg.rest_beta_rad_per_s > 0 and len(imu) > 1:
            window = rest_window_samples(cfg, imu.t_s, causal=s.causal, median_step_s=dt_s[0])
            beta[at_rest(imu.acc_g, imu.gyro_dps, window=window, gyro_max_dps=cfg.rest_gyro_dps,
                         acc_std_g=cfg.rest_acc_std_g)] = cfg.rest_beta_rad_per_s
        bias_gain = self.bias_gains(len(imu), s.gyro_bias_unknown_from)
        # the filter runs from the end of the still start on (from q0)
        moving = slice(still, None)
        quat, bias_rads = madgwick_imu_bias(
            q0, np.zeros(3), np.radians(imu.gyro_dps[moving]),
            np.ascontiguousarray(imu.acc_g[moving]), dt_s[moving],
            beta[moving], bias_gain[moving])
        if still:
            quat = np.concatenate([resting, quat])
        # None where nothing was learnt (gain 0): the summary said 'learnt while moving
        # (0.0 deg/s)' of a bias left in
        return replace(s, quat=quat, diagnostics=s.with_diagnostics(
            gyro_bias_learnt_dps=np.degrees(bias_rads) if bias_gain.any() else None))
