"""Apply the accelerometer calibration and remove the gyroscope bias (thesis stage 2)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from pipelines.engine import param, stage
from pipelines.signals import Signals

# A sample counts as still when its angular rate and |a| stay this close to the first
# sample's (comparing with the first sample keeps the test causal, and an uncalibrated
# bias or offset does not matter).
_STILL_GYRO_DPS = 3.0
_STILL_ACC_G = 0.03


def still_samples(acc_g: np.ndarray, gyro_dps: np.ndarray) -> np.ndarray:
    """Mask of samples that look like the (resting) first sample."""
    rate = np.linalg.norm(gyro_dps - gyro_dps[:1], axis=1)
    norm = np.linalg.norm(acc_g, axis=1)
    return (rate < _STILL_GYRO_DPS) & (np.abs(norm - norm[:1]) < _STILL_ACC_G)


def still_lead(acc_g: np.ndarray, gyro_dps: np.ndarray) -> int:
    """Number of leading still samples (all of them if the sensor never moves)."""
    n = acc_g.shape[0]
    window = 1024  # look at a growing prefix: an hour's session need not be scanned
    while True:
        still = still_samples(acc_g[:window], gyro_dps[:window])
        if not still.all():
            return int(np.argmin(still))
        if window >= n:
            return int(n)
        window *= 4


@stage("calibrate")
class Calibrate:
    """a = S (v - O) from the profile; gyro bias from the profile or the first samples."""

    @dataclass(frozen=True)
    class Settings:
        gyro_bias: Literal["profile", "first_samples", "still_start"] = param(
            "profile", "profile: the profile's bias; first_samples: mean of the first "
            "gyro_bias_samples (the thesis); still_start: mean of the leading still samples, "
            "kept only if there are at least gyro_bias_samples of them")
        gyro_bias_samples: int = param(200, "samples averaged for the gyro bias", at_least=1)

    def __init__(self, settings: Settings):
        self.settings = settings

    def run(self, s: Signals) -> Signals:
        if s.imu is None:
            return s
        cal = s.calibration
        # without a profile the readings pass through as they are (no copies of an hour)
        acc_g = s.imu.acc_g if cal.is_identity else cal.apply_acc(s.imu.acc_g)
        gyro_dps = s.imu.gyro_dps if cal.is_identity else cal.apply_gyro(s.imu.gyro_dps)
        n = self.settings.gyro_bias_samples
        bias_dps = np.zeros(3)
        unknown_from = None
        lead = 0  # leading still samples (still_start only)
        warning = None
        if self.settings.gyro_bias == "first_samples":
            bias_dps = gyro_dps[:n].mean(axis=0)
            if n > len(s.imu):  # the mean then runs over the writing too
                warning = (f"calibrate: gyro_bias_samples {n} is more than the recording's "
                           f"{len(s.imu)} samples: the gyro bias is their mean, motion and all")
        elif self.settings.gyro_bias == "profile":
            unknown_from = None if np.any(cal.gyro_bias_dps) else 0
        elif self.settings.gyro_bias == "still_start":
            lead = still_lead(acc_g, gyro_dps)
            if lead >= n:
                bias_dps = gyro_dps[:lead].mean(axis=0)
            elif lead < len(s.imu):
                # too short a rest: not even a profile's bias is today's (it changes with
                # every power-up and with temperature), so it is learnt from here on
                unknown_from = lead
            if n > len(s.imu):  # the summary's 'no still start' then blamed the recording
                warning = (f"calibrate: gyro_bias_samples {n} is more than the recording's "
                           f"{len(s.imu)} samples: no still start can be that long, so the "
                           "gyro bias is learnt while moving")
            if s.causal:  # live: the bias is known only once the still start is over
                gyro_dps = gyro_dps.copy()
                gyro_dps[lead:] -= bias_dps
                bias_dps = np.zeros(3)
        if np.any(bias_dps):
            gyro_dps = gyro_dps - bias_dps
        # why the bias is unknown, for the summary line
        unknown = {"profile": "no gyro bias in a profile", "still_start": "no still start"}
        diagnostics = s.with_warning(warning) if warning else s.diagnostics
        return replace(s, imu=replace(s.imu, acc_g=acc_g, gyro_dps=gyro_dps),
                       gyro_bias_unknown_from=unknown_from, still_start_samples=lead,
                       diagnostics=dict(diagnostics, gyro_bias_start_dps=bias_dps,
                                        gyro_bias_unknown=unknown.get(self.settings.gyro_bias)))
