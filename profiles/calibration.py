"""The IMU calibration a profile carries and the pipeline applies.

Accelerometer (Frosio et al. 2009, the thesis' eq. 2): calibrated ``a = S (v - O)`` with
S a symmetric 3x3 matrix and O an offset in g. Gyroscope: ``w = v - bias``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ImuCalibration:
    offset_g: np.ndarray  # O, (3,)
    scale: np.ndarray  # S, (3, 3), symmetric
    gyro_bias_dps: np.ndarray  # (3,)

    @classmethod
    def identity(cls) -> "ImuCalibration":
        return cls(np.zeros(3), np.eye(3), np.zeros(3))

    def apply_acc(self, acc_g: np.ndarray) -> np.ndarray:
        """Calibrated acceleration for raw readings (n, 3) in g."""
        return (np.asarray(acc_g) - self.offset_g) @ self.scale.T

    def apply_gyro(self, gyro_dps: np.ndarray) -> np.ndarray:
        return np.asarray(gyro_dps) - self.gyro_bias_dps

    @property
    def gyro_bias_calibrated(self) -> bool:
        """False for an all-zero bias: how a profile stores "not calibrated" (a calibration
        from gyro counts of unknown size), which fusion then estimates from the recording."""
        return bool(np.any(self.gyro_bias_dps))

    @property
    def is_identity(self) -> bool:
        return (not np.any(self.offset_g) and np.array_equal(self.scale, np.eye(3))
                and not np.any(self.gyro_bias_dps))
