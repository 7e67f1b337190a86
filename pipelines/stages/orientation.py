"""Madgwick 6-DOF orientation (thesis stage 3)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from pipelines import quaternion
from pipelines.engine import param, stage
from pipelines.signals import Signals


def sample_intervals_s(t_s: np.ndarray) -> np.ndarray:
    """Time since the previous sample; the first gets the median interval."""
    dt = np.empty_like(t_s)
    if t_s.size > 1:
        dt[1:] = np.diff(t_s)
        dt[0] = np.median(dt[1:])
    elif t_s.size:
        dt[0] = 0.0
    return dt


@stage("madgwick")
class Madgwick:
    """Madgwick gradient-descent filter on accelerometer + gyroscope; quaternion output."""

    @dataclass(frozen=True)
    class Settings:
        beta_rad_per_s: float = param(0.1, "filter gain (rad/s); higher trusts the accelerometer more")
        init: Literal["identity", "accelerometer"] = param(
            "accelerometer", "identity (the thesis: needs a long static wait) or the tilt "
            "seen by the first accelerometer readings")
        init_samples: int = param(20, "accelerometer samples averaged for init: accelerometer")

        def validate(self):
            if self.beta_rad_per_s < 0:
                return "beta_rad_per_s", "must be >= 0"
            if self.init_samples < 1:
                return "init_samples", "must be >= 1"
            return None

    def __init__(self, settings: Settings):
        self.settings = settings

    def initial_quaternion(self, acc_g: np.ndarray, *, causal: bool) -> np.ndarray:
        if self.settings.init == "identity" or acc_g.shape[0] == 0:
            return np.array([1.0, 0.0, 0.0, 0.0])
        # live: the first sample alone (averaging would look ahead)
        count = 1 if causal else self.settings.init_samples
        return quaternion.from_gravity(acc_g[:count].mean(axis=0))

    def run(self, s: Signals) -> Signals:
        if s.imu is None:
            return s
        from pipelines.kernels import madgwick_imu

        imu = s.imu
        q0 = self.initial_quaternion(imu.acc_g, causal=s.causal)
        quat = madgwick_imu(q0, np.radians(imu.gyro_dps), np.ascontiguousarray(imu.acc_g),
                            sample_intervals_s(imu.t_s), self.settings.beta_rad_per_s)
        return replace(s, quat=quat)
