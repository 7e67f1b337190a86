"""Rotate acceleration into the IMU earth frame and remove gravity (thesis eqs. 5-6)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from handfuse_app.errors import ConfigError
from pipelines.engine import stage
from pipelines.signals import STANDARD_GRAVITY_MPS2, Signals


@stage("gravity")
class Gravity:
    """A_E = T A_B, then subtract 1 g on earth z; result in m/s^2."""

    @dataclass(frozen=True)
    class Settings:
        pass

    def __init__(self, settings: Settings):
        self.settings = settings

    def run(self, s: Signals) -> Signals:
        if s.imu is None:
            return s
        if s.quat is None:
            raise ConfigError("pipeline: stage 'gravity' needs an orientation stage "
                              "(madgwick) before it")
        from pipelines.kernels import earth_linear_acc

        return replace(s, acc_earth_mps2=earth_linear_acc(
            np.ascontiguousarray(s.quat), np.ascontiguousarray(s.imu.acc_g),
            STANDARD_GRAVITY_MPS2))
