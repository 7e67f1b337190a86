"""Quaternion helpers (Hamilton, scalar first, body -> earth), vectorised over rows."""

from __future__ import annotations

import numpy as np


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) (or (3, 3)) of unit quaternions (n, 4) (or (4,)).

    This is the thesis' matrix T of eq. 5: earth = T @ body.
    """
    q = np.asarray(q, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = w * w + x * x - y * y - z * z
    m[..., 0, 1] = 2 * (x * y - w * z)
    m[..., 0, 2] = 2 * (x * z + w * y)
    m[..., 1, 0] = 2 * (x * y + w * z)
    m[..., 1, 1] = w * w - x * x + y * y - z * z
    m[..., 1, 2] = 2 * (y * z - w * x)
    m[..., 2, 0] = 2 * (x * z - w * y)
    m[..., 2, 1] = 2 * (y * z + w * x)
    m[..., 2, 2] = w * w - x * x - y * y + z * z
    return m


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate body-frame vectors v (n, 3) into the earth frame with q (n, 4)."""
    return np.einsum("nij,nj->ni", to_matrix(q), v)


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b, row-wise."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, float), -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def conjugate(q: np.ndarray) -> np.ndarray:
    return np.asarray(q, float) * np.array([1.0, -1.0, -1.0, -1.0])


def from_gravity(acc: np.ndarray) -> np.ndarray:
    """The tilt-only orientation (zero heading) whose earth z axis is the measured 'up';
    row-wise for (n, 3) readings.

    A resting accelerometer reads +1 g along earth z expressed in the body frame, so the
    quaternion is the shortest rotation taking the normalised reading onto (0, 0, 1).
    """
    a = np.asarray(acc, float)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    # cross(a, up) and dot(a, up) for up = (0, 0, 1)
    q = np.stack([1.0 + a[..., 2], a[..., 1], -a[..., 0], np.zeros_like(a[..., 0])], axis=-1)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    # upside down (dot = -1): any horizontal axis will do
    flipped = norm[..., 0] < 1e-6
    q = np.where(flipped[..., None], np.array([0.0, 1.0, 0.0, 0.0]), q / np.where(
        flipped[..., None], 1.0, norm))
    return q


def angle_between_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle of a^-1 b for unit quaternions, degrees, row-wise."""
    d = np.abs(np.sum(np.asarray(a) * np.asarray(b), axis=-1))
    return np.degrees(2.0 * np.arccos(np.clip(d, -1.0, 1.0)))
