"""Writing-plane geometry: robust plane fit and the page axes on it."""

from __future__ import annotations

import numpy as np

from handfuse_app.rows import all_finite

AXIS_NORMALS = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]),
                "z": np.array([0.0, 0.0, 1.0])}

_PCA_POINTS = 20000


def orient_to_pen_up(normal: np.ndarray, heights: np.ndarray) -> np.ndarray:
    """Point the normal to the pen-up side: where the far-off points lie; with no clear
    side, up for a desk-like plane and away from the camera for a wall-like one."""
    far = heights[np.abs(heights) > 3 * np.median(np.abs(heights)) + 1e-9]
    if far.size > 0.02 * heights.size and abs(np.mean(np.sign(far))) > 0.3:
        return normal if np.mean(np.sign(far)) > 0 else -normal
    ref = AXIS_NORMALS["y"] if abs(normal[1]) > 0.7 else AXIS_NORMALS["z"]
    return normal if normal @ ref >= 0 else -normal


def robust_spread(values: np.ndarray) -> float:
    """The standard deviation the median absolute deviation of values implies (0 for
    none): a spread a few far-off points do not widen."""
    return float(1.4826 * np.median(np.abs(values - np.median(values)))) if values.size \
        else 0.0


def rest_contrast(heights_m: np.ndarray, resting: np.ndarray, writing: np.ndarray) -> float:
    """How far the resting hand lies off the writing layer: the gap between their median
    heights in robust spreads of the layer (0 when either is empty)."""
    rest, layer = heights_m[resting], heights_m[writing]
    rest, layer = rest[np.isfinite(rest)], layer[np.isfinite(layer)]
    if rest.size == 0 or layer.size == 0:
        return 0.0
    return float(abs(np.median(rest) - np.median(layer)) / max(robust_spread(layer), 1e-6))


def fit_plane(points_m: np.ndarray, *, inlier_m: float, trim_share: float = 0.0,
              level: np.ndarray | None = None, level_m: float = 0.0
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plane of the writing: PCA of the track, refitted without the points farthest off it.

    The least-variance direction of the track is the plane normal (writing spreads in
    the plane; pen lifts and the arm's approach are short excursions off it). With trim_share > 0 one refit
    drops that share of points farthest from the first plane. It is off by default:
    on air-drawn UTD-MHAD tracks the two smallest variances are close, and trimming
    flips the plane to the wrong one. The plane passes through the dense layer (the
    median height of the kept points). Returns (unit normal pointing to the pen-up side,
    a point on the plane, mask of points within inlier_m of it).

    With level (a unit vector, up) and level_m > 0 the normal is drawn towards level as if
    the writing spread level_m (RMS) less along any tilt from it: a line of words shows
    little of how the paper tilts across it, and the Kinect's slow error bends it by as
    much (PCA alone put simulated desks 4-15 degrees off level live).
    """
    finite = all_finite(points_m)
    pts = points_m.compress(finite, axis=0)  # points_m[finite], ~4x as fast
    if len(pts) > _PCA_POINTS:  # long sessions: an even subsample is plenty
        pts = pts[:: len(pts) // _PCA_POINTS + 1]
    if len(pts) < 3:
        return AXIS_NORMALS["y"].copy(), (pts.mean(axis=0) if len(pts) else np.zeros(3)), finite
    keep = np.ones(len(pts), dtype=bool)
    for _ in range(2 if trim_share > 0 else 1):
        centre = pts[keep].mean(axis=0)  # PCA about the mean (a median skews it)
        rel = pts[keep] - centre
        if level is not None and level_m > 0:  # a tilt by theta costs level_m^2 sin^2 theta
            tilt = np.eye(3) - np.outer(level, level)
            scatter = rel.T @ rel / len(rel) + level_m ** 2 * tilt
            normal = np.linalg.eigh(scatter)[1][:, 0]
        else:
            normal = np.linalg.svd(rel, full_matrices=False)[2][-1]
        distance = np.abs((pts - centre) @ normal)
        keep = distance <= np.quantile(distance, 1.0 - trim_share)
    point = np.median(pts[keep], axis=0)
    normal = orient_to_pen_up(normal, (pts - point) @ normal)
    # heights as one (n,) product: a long session's (n, 3) temporaries are not small
    mask = finite & (np.abs(points_m @ normal - point @ normal) < inlier_m)
    return normal, point, mask


def flatness(points_m: np.ndarray) -> tuple[float, float]:
    """(least / middle spread, middle spread in m) of the finite points: a plane is only
    pinned down when the track spreads in two directions and far less in the third (a
    first stroke or two is a line, and any plane through it fits)."""
    pts = points_m.compress(all_finite(points_m), axis=0)
    if len(pts) > _PCA_POINTS:
        pts = pts[:: len(pts) // _PCA_POINTS + 1]
    if len(pts) < 3:
        return 1.0, 0.0
    spreads = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False) / np.sqrt(len(pts))
    return float(spreads[2] / max(spreads[1], 1e-12)), float(spreads[1])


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
