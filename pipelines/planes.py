"""Writing-plane geometry: robust plane fit and the page axes on it."""

from __future__ import annotations

import numpy as np

AXIS_NORMALS = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]),
                "z": np.array([0.0, 0.0, 1.0])}

_RANSAC_POINTS = 4000
_RANSAC_TRIALS = 200


def _orient(normal: np.ndarray, heights: np.ndarray) -> np.ndarray:
    """Point the normal to the pen-up side: where the far-off points lie; with no clear
    side, up for a desk-like plane and away from the camera for a wall-like one."""
    far = heights[np.abs(heights) > 3 * np.median(np.abs(heights)) + 1e-9]
    if far.size > 0.02 * heights.size and abs(np.mean(np.sign(far))) > 0.3:
        return normal if np.mean(np.sign(far)) > 0 else -normal
    ref = AXIS_NORMALS["y"] if abs(normal[1]) > 0.7 else AXIS_NORMALS["z"]
    return normal if normal @ ref >= 0 else -normal


def fit_plane(points_m: np.ndarray, *, inlier_m: float, seed: int = 0
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RANSAC plane through the densest layer of points, refined by PCA on its inliers.

    Returns (unit normal pointing to the pen-up side, a point on the plane, inlier mask).
    """
    pts = points_m[np.all(np.isfinite(points_m), axis=1)]
    rng = np.random.default_rng(seed)
    sample = pts if len(pts) <= _RANSAC_POINTS else pts[rng.choice(len(pts), _RANSAC_POINTS,
                                                                      replace=False)]
    best_count, best = -1, None
    for _ in range(_RANSAC_TRIALS):
        a, b, c = sample[rng.choice(len(sample), 3, replace=False)]
        normal = np.cross(b - a, c - a)
        norm = np.linalg.norm(normal)
        if norm < 1e-9:
            continue
        normal /= norm
        count = int(np.sum(np.abs((sample - a) @ normal) < inlier_m))
        if count > best_count:
            best_count, best = count, (normal, a)
    if best is None:  # degenerate (all points on a line or one point)
        return AXIS_NORMALS["y"].copy(), pts.mean(axis=0), np.ones(len(points_m), bool)
    normal, point = best
    for _ in range(3):  # refine: PCA of the inliers
        inliers = np.abs((sample - point) @ normal) < inlier_m
        centre = sample[inliers].mean(axis=0)
        normal = np.linalg.svd(sample[inliers] - centre)[2][-1]
        point = centre
    heights = (pts - point) @ normal
    normal = _orient(normal, heights)
    mask = np.abs((points_m - point) @ normal) < inlier_m
    return normal, point, mask


def page_axes(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """In-plane unit axes (u to the writer's right, v away from / up for the writer).

    u is Kinect +x (the sensor's left, the right of a writer facing it) projected on the
    plane; v = normal x u. On a desk (normal up) v points towards the camera, on a wall
    facing the camera (normal towards the writer) v points up.
    """
    x = AXIS_NORMALS["x"]
    u = x - (x @ normal) * normal
    if np.linalg.norm(u) < 1e-6:  # plane faces sideways: use Kinect -z instead
        z = -AXIS_NORMALS["z"]
        u = z - (z @ normal) * normal
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


def project(points_m: np.ndarray, normal: np.ndarray, point_m: np.ndarray) -> np.ndarray:
    """Page coordinates (k, 2) in metres of 3-D points on (or near) the plane."""
    u, v = page_axes(normal)
    rel = points_m - point_m
    return np.column_stack([rel @ u, rel @ v])
