"""The in-memory data model shared by drivers, sessions, pipelines and export.

All arrays are numpy; times are seconds on one clock; units are in the field names.
The containers are frozen: stages return new ones (``dataclasses.replace``) and never
mutate their inputs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

# Kinect tracking states (DESIGN.md section 4).
NOT_TRACKED = 0
INFERRED = 1
TRACKED = 2


@dataclass(frozen=True)
class ImuStream:
    """Wrist IMU samples in the sensor body frame, uncalibrated.

    t_s (n,) strictly increasing; acc_g (n, 3) in g; gyro_dps (n, 3) in deg/s;
    mag (n, 3) in device units or None; seq (n,) device sequence numbers or None.
    """

    t_s: np.ndarray
    acc_g: np.ndarray
    gyro_dps: np.ndarray
    mag: Optional[np.ndarray] = None
    seq: Optional[np.ndarray] = None
    source: str = "imu"

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def rate_hz(self) -> float:
        """Median sample rate (robust to gaps)."""
        if len(self) < 2:
            return float("nan")
        return float(1.0 / np.median(np.diff(self.t_s)))

    def slice(self, index) -> "ImuStream":
        pick = lambda a: None if a is None else a[index]  # noqa: E731
        return ImuStream(self.t_s[index], self.acc_g[index], self.gyro_dps[index],
                         pick(self.mag), pick(self.seq), self.source)


@dataclass(frozen=True)
class KinectStream:
    """Tracked joint (right wrist unless told otherwise) in Kinect camera space.

    t_s (n,) strictly increasing, same clock as the IMU; pos_m (n, 3) metres, NaN where
    state is NOT_TRACKED; state (n,) int8 0 NotTracked, 1 Inferred, 2 Tracked.
    """

    t_s: np.ndarray
    pos_m: np.ndarray
    state: np.ndarray
    source: str = "kinect"
    joint: str = "WristRight"

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def rate_hz(self) -> float:
        if len(self) < 2:
            return float("nan")
        return float(1.0 / np.median(np.diff(self.t_s)))

    @property
    def tracked(self) -> np.ndarray:
        """Boolean mask of samples with a usable position (Tracked or Inferred)."""
        from handfuse_app.rows import all_finite

        return (self.state > NOT_TRACKED) & all_finite(self.pos_m)

    def slice(self, index) -> "KinectStream":
        return KinectStream(self.t_s[index], self.pos_m[index], self.state[index],
                            self.source, self.joint)


@dataclass(frozen=True)
class TruthTrack:
    """Ground truth from the simulator: wrist position (Kinect frame) and pen state."""

    t_s: np.ndarray
    pos_m: np.ndarray
    pen_down: np.ndarray
    quat: Optional[np.ndarray] = None  # body -> IMU earth, scalar first
    plane_normal: Optional[np.ndarray] = None  # writing plane normal, Kinect frame


@dataclass(frozen=True)
class Recording:
    """What a session, an interchange pair or a UTD-MHAD trial loads into."""

    imu: Optional[ImuStream]
    kinect: Optional[KinectStream]
    truth: Optional[TruthTrack] = None
    meta: dict = field(default_factory=dict)
    name: str = "recording"


@dataclass(frozen=True)
class Trajectory:
    """Fused output: one row per IMU sample (or per Kinect frame when there is no IMU).

    pos_m (n, 3) in the Kinect frame; quat (n, 4) body -> IMU earth, Hamilton, scalar
    first; sigma_m (n, 3) standard deviations; pen (n,) bool, True when the pen is down.
    ``extra`` holds further named per-row columns (written after the contract columns).
    """

    t_s: np.ndarray
    pos_m: np.ndarray
    quat: Optional[np.ndarray] = None
    sigma_m: Optional[np.ndarray] = None
    pen: Optional[np.ndarray] = None
    extra: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.t_s.shape[0])
