"""Fused trajectory -> pen-down strokes in page coordinates on the writing plane."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipelines import planes


@dataclass(frozen=True)
class Strokes:
    """Pen-down strokes: (k, 2) arrays in metres (u to the writer's right, v up the page),
    with the times of their points."""

    points_m: list
    t_s: list
    plane_normal: np.ndarray
    plane_point_m: np.ndarray

    def __len__(self) -> int:
        return len(self.points_m)


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of each run of True in mask."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


def plane_of(signals) -> tuple[np.ndarray, np.ndarray]:
    """The fitted writing plane, or the thesis' xz plane through the track."""
    if signals.plane_normal is not None:
        return signals.plane_normal, signals.plane_point_m
    return planes.AXIS_NORMALS["y"].copy(), _middle(signals.trajectory.pos_m)


def override_plane(signals, axis: str):
    """Project onto the plane normal to a Kinect axis instead of the fitted one."""
    normal = planes.AXIS_NORMALS[axis].copy()
    return normal, _middle(signals.trajectory.pos_m)


def _middle(pos_m: np.ndarray) -> np.ndarray:
    """The median point of a track's finite rows (the origin for a track with none: a live
    track without a Kinect has no position at all)."""
    finite = np.all(np.isfinite(pos_m), axis=1)
    return np.median(pos_m[finite], axis=0) if finite.any() else np.zeros(3)


def extract(signals, *, plane: tuple[np.ndarray, np.ndarray] | None = None,
            all_points: bool = False) -> Strokes:
    """Pen-down runs projected on the plane (every point when there is no pen state)."""
    traj = signals.trajectory
    normal, point = plane if plane is not None else plane_of(signals)
    pen = traj.pen if (traj.pen is not None and not all_points) else np.ones(len(traj), bool)
    page = planes.project(traj.pos_m, normal, point)
    points, times = [], []
    for start, stop in runs(pen):
        if stop - start >= 2:
            points.append(page[start:stop])
            times.append(traj.t_s[start:stop])
    return Strokes(points, times, normal, point)
