"""What flows between pipeline stages: the recording plus everything derived so far.

Stages take a ``Signals`` and return a new one (``dataclasses.replace``); they never
mutate arrays they were given.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from handfuse_app.samples import ImuStream, KinectStream, Trajectory
from profiles.calibration import ImuCalibration

OFFLINE = "offline"
LIVE = "live"

STANDARD_GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True)
class Signals:
    imu: Optional[ImuStream]
    kinect: Optional[KinectStream]
    mode: str = OFFLINE
    calibration: ImuCalibration = field(default_factory=ImuCalibration.identity)
    #: body -> IMU earth orientation per IMU sample (n, 4)
    quat: Optional[np.ndarray] = None
    #: linear acceleration (gravity removed), IMU earth frame, m/s^2 (n, 3)
    acc_earth_mps2: Optional[np.ndarray] = None
    #: linear acceleration in the Kinect frame, m/s^2 (n, 3)
    acc_kinect_mps2: Optional[np.ndarray] = None
    #: first IMU sample whose gyroscope bias no profile or still start gave (None: known
    #: throughout); the orientation stage may learn it from there on
    gyro_bias_unknown_from: Optional[int] = None
    #: the leading IMU samples at rest (0: none or not looked for); the orientation stage
    #: takes the tilt through them from the accelerometer
    still_start_samples: int = 0
    #: the Kinect's delay behind the IMU in force at each IMU sample (n,), seconds
    latency_s: Optional[np.ndarray] = None
    #: Kinect positions held onto the IMU clock (n, 3) and their variances (n, 3), m^2
    #: (infinite where a sample carries no new measurement). The Kalman stage consumes
    #: them: its output no longer carries them (an hour's session holds 35 MB of them).
    kinect_on_imu_m: Optional[np.ndarray] = None
    kinect_var_m2: Optional[np.ndarray] = None
    #: how long before its IMU sample each of those measurements was taken (n,), seconds
    #: (0 where there is none): a frame lands on the first sample at or after it
    kinect_lead_s: Optional[np.ndarray] = None
    trajectory: Optional[Trajectory] = None
    #: unit normal of the writing plane (Kinect frame), pointing to the pen-up side,
    #: and a point on it
    plane_normal: Optional[np.ndarray] = None
    plane_point_m: Optional[np.ndarray] = None
    #: named results for reports and plots (latency, rotation, innovations, ...)
    diagnostics: dict = field(default_factory=dict)

    @property
    def causal(self) -> bool:
        return self.mode == LIVE

    def with_diagnostics(self, **items) -> dict:
        merged = dict(self.diagnostics)
        merged.update(items)
        return merged

    @property
    def warnings(self) -> tuple:
        """One-line messages stages left for the user (the commands print them)."""
        return tuple(self.diagnostics.get("warnings", ()))

    def with_warning(self, text: str) -> dict:
        """Diagnostics with ``text`` added to the warnings (a stage adds at most one per
        run: its run() is called once per pipeline run)."""
        return self.with_diagnostics(warnings=(*self.warnings, text))


def gyro_bias_unknown_mask(s) -> np.ndarray:
    """(n,) bool: the IMU samples whose gyro bias the orientation stage learns."""
    unknown = np.zeros(len(s.imu), dtype=bool)
    if s.gyro_bias_unknown_from is not None:
        unknown[s.gyro_bias_unknown_from:] = True
    return unknown
