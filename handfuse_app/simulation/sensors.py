"""Sensor models: the MotionNet IMU's errors and the Kinect wrist joint's frames."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from handfuse_app.samples import INFERRED, NOT_TRACKED, TRACKED, KinectStream

# The typical MotionNet board (DESIGN.md section 6): +-4 g and +-500 deg/s in 16 bits.
ACC_LSB_PER_G = 8192.0
GYRO_LSB_PER_DPS = 65.5
_INT16 = (-32768, 32767)


@dataclass(frozen=True)
class ImuErrors:
    """Frosio model raw = S^-1 a + O (so that S (raw - O) calibrates), gyro bias, noise, ADC."""

    offset_g: np.ndarray  # O (3,)
    scale: np.ndarray  # S (3, 3), symmetric
    gyro_bias_dps: np.ndarray  # (3,)
    acc_noise_g: float
    gyro_noise_dps: float
    acc_lsb_per_g: Optional[float]  # None: no quantisation or saturation
    gyro_lsb_per_dps: Optional[float]

    @classmethod
    def none(cls) -> "ImuErrors":
        return cls(np.zeros(3), np.eye(3), np.zeros(3), 0.0, 0.0, None, None)

    @classmethod
    def random(cls, rng) -> "ImuErrors":
        scale = np.diag(1.0 + rng.uniform(-0.03, 0.03, size=3))
        cross = rng.uniform(-0.01, 0.01, size=3)
        for (i, j), c in zip(((0, 1), (0, 2), (1, 2)), cross):
            scale[i, j] = scale[j, i] = c
        bias = rng.uniform(0.5, 2.0, size=3) * rng.choice([-1.0, 1.0], size=3)
        return cls(rng.uniform(-0.05, 0.05, size=3), scale, bias, float(rng.uniform(0.003, 0.005)),
                   float(rng.uniform(0.1, 0.3)), ACC_LSB_PER_G, GYRO_LSB_PER_DPS)

    def apply(self, acc_g: np.ndarray, gyro_dps: np.ndarray, rng):
        """Raw readings from true specific force (g) and body rate (deg/s), both (n, 3)."""
        raw_acc = acc_g @ np.linalg.inv(self.scale).T + self.offset_g
        raw_gyro = gyro_dps + self.gyro_bias_dps
        if self.acc_noise_g:
            raw_acc = raw_acc + rng.normal(0.0, self.acc_noise_g, size=raw_acc.shape)
        if self.gyro_noise_dps:
            raw_gyro = raw_gyro + rng.normal(0.0, self.gyro_noise_dps, size=raw_gyro.shape)
        if self.acc_lsb_per_g:
            raw_acc = _adc(raw_acc, self.acc_lsb_per_g)
        if self.gyro_lsb_per_dps:
            raw_gyro = _adc(raw_gyro, self.gyro_lsb_per_dps)
        return raw_acc, raw_gyro

    def as_meta(self) -> dict:
        """The profile-JSON shape of DESIGN.md section 4, plus the noise and ADC settings."""
        return {"accelerometer": {"offset_g": self.offset_g.tolist(), "scale": self.scale.tolist(),
                                  "noise_g": self.acc_noise_g, "lsb_per_g": self.acc_lsb_per_g},
                "gyroscope": {"bias_dps": self.gyro_bias_dps.tolist(),
                              "noise_dps": self.gyro_noise_dps,
                              "lsb_per_dps": self.gyro_lsb_per_dps}}


def _adc(values: np.ndarray, lsb_per_unit: float) -> np.ndarray:
    """16-bit quantisation with saturation at the full-scale range."""
    return np.clip(np.round(values * lsb_per_unit), *_INT16) / lsb_per_unit


@dataclass(frozen=True)
class KinectModel:
    rate_hz: float = 30.0
    latency_s: float = 0.05
    noise_m: float = 0.004
    depth_noise_factor: float = 1.5  # depth (z) is the noisiest Kinect axis
    drift_m: float = 0.01  # RMS length of the slow systematic joint error (3-D)
    drift_period_s: tuple = (3.0, 20.0)
    jitter_s: float = 0.004
    inferred_edge_s: float = 0.15
    inferred_noise_factor: float = 3.0
    outlier_rate_hz: float = 0.05
    outlier_m: tuple = (0.03, 0.08)


def _drift_sines(rng, *, rms_m: float, period_s: tuple) -> dict:
    """A smooth random 3-D error: four slow sines per axis with RMS length rms_m."""
    amps, omegas, phases = np.zeros((3, 4)), np.ones((3, 4)), np.zeros((3, 4))
    if rms_m > 0:
        for axis in range(3):
            amp = rng.uniform(0.5, 1.0, size=4)
            omegas[axis] = 2.0 * np.pi / rng.uniform(*period_s, size=4)
            phases[axis] = rng.uniform(0.0, 2.0 * np.pi, size=4)
            amps[axis] = amp * rms_m / np.sqrt(3.0 * np.sum(amp ** 2) / 2.0)
    return {"amplitude_m": amps.tolist(), "omega_rad_s": omegas.tolist(),
            "phase_rad": phases.tolist()}


def systematic_error_m(sines: dict, t_s: np.ndarray) -> np.ndarray:
    """(n, 3) the slow systematic joint error described by sines (meta
    'kinect_drift_sines') at the capture times t_s."""
    t_s = np.asarray(t_s, dtype=float)
    out = np.zeros((t_s.shape[0], 3))
    for axis in range(3):
        angles = np.outer(t_s, sines["omega_rad_s"][axis]) + np.asarray(sines["phase_rad"][axis])
        out[:, axis] = np.sin(angles) @ np.asarray(sines["amplitude_m"][axis])
    return out


def kinect_frames(*, truth_at: Callable[[np.ndarray], np.ndarray], duration_s: float,
                  model: KinectModel, outages_s: np.ndarray, rng):
    """(KinectStream, facts for meta) for a session of duration_s.

    Frame k is captured at capture0 + k / rate (the camera clock is regular); its timestamp is
    capture + latency + jitter, its position the truth at capture plus drift and noise.
    """
    period = 1.0 / model.rate_hz
    phase = rng.uniform(0.0, period)
    n = int(np.floor((duration_s + model.latency_s - phase) / period)) + 1
    capture = phase - model.latency_s + np.arange(n) * period
    jitter_cap = min(3.0 * model.jitter_s, 0.45 * period)  # keeps timestamps increasing
    jitter = np.clip(rng.normal(0.0, model.jitter_s, size=n) if model.jitter_s else np.zeros(n),
                     -jitter_cap, jitter_cap)
    stamp = capture + model.latency_s + jitter
    keep = (stamp >= 0.0) & (stamp <= duration_s)
    capture, stamp = capture[keep], stamp[keep]
    n = stamp.shape[0]

    sines = _drift_sines(rng, rms_m=model.drift_m, period_s=model.drift_period_s)
    pos = truth_at(capture) + systematic_error_m(sines, capture)
    sigma = model.noise_m * np.array([1.0, 1.0, model.depth_noise_factor])
    noise = rng.normal(0.0, 1.0, size=(n, 3)) * sigma

    state = np.full(n, TRACKED, dtype=np.int8)
    for start, end in np.asarray(outages_s, dtype=float).reshape(-1, 2):
        near = (stamp >= start - model.inferred_edge_s) & (stamp <= end + model.inferred_edge_s)
        state[near] = INFERRED
        state[(stamp >= start) & (stamp <= end)] = NOT_TRACKED
    noise[state == INFERRED] *= model.inferred_noise_factor
    pos += noise

    outliers = []
    n_out = rng.poisson(model.outlier_rate_hz * duration_s) if model.outlier_rate_hz > 0 else 0
    candidates = np.flatnonzero(state == TRACKED)
    if n_out and candidates.size:
        for idx in np.sort(rng.choice(candidates, size=min(n_out, candidates.size),
                                      replace=False)):
            direction = rng.normal(size=3)
            offset = direction / np.linalg.norm(direction) * rng.uniform(*model.outlier_m)
            rows = [idx] + ([idx + 1] if rng.random() < 0.5 and idx + 1 < n
                            and state[idx + 1] == TRACKED else [])
            pos[rows] += offset
            outliers += [{"t_s": float(stamp[r]), "offset_m": offset.tolist()} for r in rows]
    pos[state == NOT_TRACKED] = np.nan
    facts = {"kinect_capture_t0_s": float(capture[0]) if n else None,
             "kinect_outliers": outliers, "kinect_drift_sines": sines}
    return KinectStream(stamp, pos, state, source="simulator"), facts
