"""The true wrist attitude q(t) (body -> IMU earth) and its exact body angular rate.

Attitude is built from ZYX Euler angles (yaw psi, pitch theta, roll phi), each an analytic
function of time with an analytic derivative, so the gyroscope signal is exact rather than a
finite difference. The IMU earth frame is the one a filter started from the first
accelerometer reading with zero yaw uses: yaw is 0 at t = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def quat_from_euler_zyx(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """q = qz(yaw) qy(pitch) qx(roll), Hamilton, scalar first, (n, 4)."""
    cy, sy = np.cos(yaw / 2.0), np.sin(yaw / 2.0)
    cp, sp = np.cos(pitch / 2.0), np.sin(pitch / 2.0)
    cr, sr = np.cos(roll / 2.0), np.sin(roll / 2.0)
    return np.column_stack([cr * cp * cy + sr * sp * sy,
                            sr * cp * cy - cr * sp * sy,
                            cr * sp * cy + sr * cp * sy,
                            cr * cp * sy - sr * sp * cy])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) of unit quaternions (n, 4): v_earth = R v_body."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=1)


def body_rate_zyx(pitch, roll, dyaw, dpitch, droll) -> np.ndarray:
    """Body-frame angular velocity (n, 3) in rad/s for R = Rz(yaw) Ry(pitch) Rx(roll)."""
    sp, cp = np.sin(pitch), np.cos(pitch)
    sr, cr = np.sin(roll), np.cos(roll)
    return np.column_stack([droll - dyaw * sp,
                            dpitch * cr + dyaw * cp * sr,
                            -dpitch * sr + dyaw * cp * cr])


def _smoothstep(t_s: np.ndarray, start_s: float, length_s: float):
    """C2 ramp 0 -> 1 over [start, start + length] and its derivative."""
    x = np.clip((t_s - start_s) / length_s, 0.0, 1.0)
    return x ** 3 * (10.0 - 15.0 * x + 6.0 * x * x), 30.0 * x * x * (1.0 - x) ** 2 / length_s


@dataclass(frozen=True)
class WristAttitude:
    """Fixed tilt + slow wander (starting after the static start) + yaw and pitch with strokes."""

    roll0_rad: float
    pitch0_rad: float
    yaw_per_m: float  # yaw follows the writer's left-right hand position (rad per metre)
    pitch_per_m: float  # pitch follows up-the-page position
    wander: tuple  # per angle (yaw, pitch, roll): ((amp_rad, omega_rad_s, phase_rad), ...)
    start_s: float  # wander fades in from here (the end of the static start)

    @classmethod
    def random(cls, rng, *, tilt_deg: tuple, start_s: float) -> "WristAttitude":
        tilt = np.deg2rad(rng.uniform(*tilt_deg, size=2)) * rng.choice([-1.0, 1.0], size=2)
        wander = tuple(tuple((np.deg2rad(rng.uniform(0.5, 1.5)),
                              2.0 * np.pi * rng.uniform(0.03, 0.3),
                              rng.uniform(0.0, 2.0 * np.pi)) for _ in range(3))
                       for _ in range(3))
        return cls(float(tilt[0]), float(tilt[1]),
                   float(np.deg2rad(rng.uniform(40.0, 100.0)) * rng.choice([-1.0, 1.0])),
                   float(np.deg2rad(rng.uniform(10.0, 40.0)) * rng.choice([-1.0, 1.0])),
                   wander, float(start_s))

    def evaluate(self, t_s: np.ndarray, *, uv_m: np.ndarray, duv_m_s: np.ndarray,
                 uv0_m: np.ndarray):
        """(q (n, 4), body rate (n, 3) rad/s) from the in-plane hand position and velocity.

        uv0_m is the hand position at t = 0, where yaw is zero.
        """
        ramp, dramp = _smoothstep(t_s, self.start_s, 2.0)
        angles, rates = [], []
        for terms in self.wander:
            f = np.zeros_like(t_s)
            df = np.zeros_like(t_s)
            for amp, omega, phase in terms:
                f += amp * np.sin(omega * t_s + phase)
                df += amp * omega * np.cos(omega * t_s + phase)
            angles.append(ramp * f)
            rates.append(dramp * f + ramp * df)
        du, dv = uv_m[:, 0] - uv0_m[0], uv_m[:, 1] - uv0_m[1]
        yaw = angles[0] + self.yaw_per_m * du
        pitch = self.pitch0_rad + angles[1] + self.pitch_per_m * dv
        roll = self.roll0_rad + angles[2]
        dyaw = rates[0] + self.yaw_per_m * duv_m_s[:, 0]
        dpitch = rates[1] + self.pitch_per_m * duv_m_s[:, 1]
        q = quat_from_euler_zyx(yaw, pitch, roll)
        return q, body_rate_zyx(pitch, roll, dyaw, dpitch, rates[2])
