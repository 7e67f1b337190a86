"""A simulated MotionNet going through static poses, with known Frosio-model errors.

The raw accelerometer reading is ``v = S^-1 f + O + noise`` (f the specific force in the
body frame, 1 g up at rest), so that ``S (v - O)`` recovers f, as the fit assumes; the gyro
reads the body rate plus a bias and noise. Both are quantised to int16 counts and
converted back with the nominal sensitivities, as the board's driver does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handfuse_app.calibration.poses import PLANNED_POSES, unit
from handfuse_app.samples import ImuStream

ACC_LSB_PER_G = 8192.0  # typical board, +-4 g
GYRO_LSB_PER_DPS = 65.5  # +-500 deg/s
RATE_HZ = 200.0

#: Further well-spread poses (cube corners) the simulated user offers after the nine,
#: so that redone or refused poses can be made up for.
EXTRA_UPS = ((1.0, 1.0, 1.0), (-1.0, -1.0, -1.0), (1.0, -1.0, -1.0), (-1.0, 1.0, 1.0),
             (1.0, 1.0, -1.0))


@dataclass(frozen=True)
class SensorErrors:
    """The truth a simulated session is generated from (what a calibration should find)."""

    offset_g: np.ndarray  # O, (3,)
    scale: np.ndarray  # S, (3, 3) symmetric: a = S (v - O)
    gyro_bias_dps: np.ndarray  # (3,)
    acc_noise_g: float = 0.003
    gyro_noise_dps: float = 0.1


def random_sensor_errors(rng: np.random.Generator, *, max_offset_g: float = 0.05,
                         max_scale_error: float = 0.03, max_cross_axis: float = 0.01,
                         max_gyro_bias_dps: float = 3.0, acc_noise_g: float = 0.003,
                         gyro_noise_dps: float = 0.1) -> SensorErrors:
    scale = np.diag(1.0 + rng.uniform(-max_scale_error, max_scale_error, 3))
    for i, j in ((0, 1), (0, 2), (1, 2)):
        scale[i, j] = scale[j, i] = rng.uniform(-max_cross_axis, max_cross_axis)
    return SensorErrors(offset_g=rng.uniform(-max_offset_g, max_offset_g, 3), scale=scale,
                        gyro_bias_dps=rng.uniform(-max_gyro_bias_dps, max_gyro_bias_dps, 3),
                        acc_noise_g=acc_noise_g, gyro_noise_dps=gyro_noise_dps)


def nine_pose_ups(*, repeat: int | None = None, extra: int = len(EXTRA_UPS)) -> list[np.ndarray]:
    """Up vectors of the planned nine poses, pose ``repeat`` (1-based) taken twice in a row,
    then ``extra`` further poses."""
    ups = [unit(p.up_body) for p in PLANNED_POSES]
    if repeat is not None:
        ups.insert(repeat, ups[repeat - 1])
    return ups + [unit(u) for u in EXTRA_UPS[:extra]]


def _rotation_to_up(up_body: np.ndarray, yaw_rad: float):
    """Body -> world rotation that puts ``up_body`` on world +z, turned by yaw about z."""
    from scipy.spatial.transform import Rotation

    tilt, _ = Rotation.align_vectors([[0.0, 0.0, 1.0]], [up_body])
    return Rotation.from_rotvec([0.0, 0.0, yaw_rad]) * tilt


def _smooth_ramp(fraction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """s(x) rising 0 -> 1 with zero slope at both ends, and ds/dx."""
    return 0.5 - 0.5 * np.cos(np.pi * fraction), 0.5 * np.pi * np.sin(np.pi * fraction)


def place_poses(ups: list[np.ndarray], *, rng: np.random.Generator) -> list:
    """Body -> world rotations of the sensor laid in each pose: a person places it a few
    degrees off the instruction, at any heading."""
    from scipy.spatial.transform import Rotation

    waypoints = []
    for up in ups:
        jitter = Rotation.from_rotvec(rng.normal(0.0, np.radians(2.0), 3))
        waypoints.append(jitter * _rotation_to_up(up, rng.uniform(-np.pi, np.pi)))
    return waypoints


@dataclass(frozen=True)
class PoseTrack:
    """Where the sensor is at every sample, and when it holds which pose."""

    rotations: object  # scipy Rotation, body -> world, one per sample
    rate_rad_s: np.ndarray  # (n, 3) body angular rate
    hold_start: np.ndarray  # (poses,) first sample of each pose's hold


def _move(start, end, n_samples: int, rate_hz: float):
    """Rotations and body rates of a smooth turn from ``start`` to ``end``."""
    from scipy.spatial.transform import Rotation

    rotvec = (start.inv() * end).as_rotvec()  # in the body frame
    s, ds_dx = _smooth_ramp(np.arange(n_samples) / n_samples)
    return (start * Rotation.from_rotvec(s[:, None] * rotvec),
            (ds_dx * rate_hz / n_samples)[:, None] * rotvec)


def pose_track(waypoints: list, ups: list[np.ndarray], *, hold_s: float, move_s: float,
               rate_hz: float, start=None) -> PoseTrack:
    """The sensor held ``hold_s`` in each pose, moved ``move_s`` between them; from the
    rotation ``start`` (where it is now) it first moves to the first pose."""
    from scipy.spatial.transform import Rotation

    n_hold, n_move = int(round(hold_s * rate_hz)), int(round(move_s * rate_hz))
    rotations, rates, hold_start, n = [], [], [], 0
    if start is not None:
        rotation, rate = _move(start, waypoints[0], n_move, rate_hz)
        rotations.append(rotation)
        rates.append(rate)
        n += n_move
    for k, pose in enumerate(waypoints):
        hold_start.append(n)
        rotations.append(Rotation.from_quat(np.repeat(pose.as_quat()[None], n_hold, axis=0)))
        rates.append(np.zeros((n_hold, 3)))
        n += n_hold
        if k + 1 == len(waypoints):
            break
        target = waypoints[k + 1]
        legs = [(pose, target)]
        if np.allclose(ups[k], ups[k + 1]):  # same pose again: lift it and put it back
            lifted = pose * Rotation.from_rotvec([np.radians(70.0), 0.0, 0.0])
            legs = [(pose, lifted), (lifted, target)]
        n_leg = n_move // len(legs)
        for leg_start, leg_end in legs:
            rotation, rate = _move(leg_start, leg_end, n_leg, rate_hz)
            rotations.append(rotation)
            rates.append(rate)
            n += n_leg
    return PoseTrack(Rotation.concatenate(rotations), np.vstack(rates), np.array(hold_start))


def _quantise(values: np.ndarray, lsb_per_unit: float) -> np.ndarray:
    counts = np.clip(np.round(values * lsb_per_unit), -32768, 32767)
    return counts / lsb_per_unit


def sensor_readings(track: PoseTrack, *, errors: SensorErrors, rng: np.random.Generator,
                    rate_hz: float = RATE_HZ, t0_s: float = 0.0, seq0: int = 0) -> ImuStream:
    """What the board reads along ``track``, its first sample at ``t0_s`` numbered ``seq0``."""
    n = len(track.rotations)
    force_g = track.rotations.inv().apply([0.0, 0.0, 1.0])  # at rest: 1 g along world up
    acc_g = force_g @ np.linalg.inv(errors.scale).T + errors.offset_g
    acc_g = acc_g + rng.normal(0.0, errors.acc_noise_g, (n, 3))
    gyro_dps = np.degrees(track.rate_rad_s) + errors.gyro_bias_dps
    gyro_dps = gyro_dps + rng.normal(0.0, errors.gyro_noise_dps, (n, 3))
    t_s = t0_s + np.arange(n) / rate_hz
    return ImuStream(t_s, _quantise(acc_g, ACC_LSB_PER_G), _quantise(gyro_dps, GYRO_LSB_PER_DPS),
                     seq=(seq0 + np.arange(n, dtype=np.int64)) % 65536, source="sim://nine-pose")


def simulate_session(*, errors: SensorErrors, ups: list[np.ndarray], seed: int,
                     hold_s: float = 6.0, move_s: float = 2.0, rate_hz: float = RATE_HZ,
                     t0_s: float = 0.0) -> ImuStream:
    """Static poses of ``hold_s`` each (the up vectors given) joined by smooth moves."""
    rng = np.random.default_rng(seed)
    track = pose_track(place_poses(ups, rng=rng), ups, hold_s=hold_s, move_s=move_s,
                       rate_hz=rate_hz)
    return sensor_readings(track, errors=errors, rng=rng, rate_hz=rate_hz, t0_s=t0_s)
