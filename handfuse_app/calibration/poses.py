"""The nine calibration poses, in plain words, and how to describe a pose the sensor reports.

Body frame of the MotionNet board: x toward its right edge, y toward its top end (the end
with the connector), z out of its face (the component side). At rest the accelerometer
reads +1 g along the axis pointing up, so a pose is named by its "up" vector in the body
frame. Instructions and reports name the ends alike, top and bottom: a prompt's "connector
end" beside a report's "top end up" read as two different ends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: A pose closer than this to one already taken adds little and is refused.
MIN_POSE_SEPARATION_DEG = 25.0

_AXIS_WORDS = {(0, 1): "right edge up", (0, -1): "left edge up",
               (1, 1): "top end up", (1, -1): "bottom end up",
               (2, 1): "face up", (2, -1): "face down"}


@dataclass(frozen=True)
class Pose:
    up_body: tuple[float, float, float]  # unit vector, body frame
    instruction: str


_H = float(np.sqrt(0.5))

#: Six faces plus three 45-degree tilts: every Frosio parameter is determined and the
#: geometry condition number is about 2.7 (see fit.geometry_condition_number).
PLANNED_POSES: tuple[Pose, ...] = (
    Pose((0.0, 0.0, 1.0), "Lay the sensor flat on the table, face (components) up."),
    Pose((0.0, 0.0, -1.0), "Turn it over: flat on the table, face down."),
    Pose((1.0, 0.0, 0.0), "Stand it on its left edge, so the right edge points up."),
    Pose((-1.0, 0.0, 0.0), "Stand it on its right edge, so the left edge points up."),
    Pose((0.0, 1.0, 0.0), "Stand it on its bottom end, so the top end (the one with the "
                        "connector) points up."),
    Pose((0.0, -1.0, 0.0), "Stand it upside down on its top end, bottom end up."),
    Pose((_H, 0.0, _H), "Face up, tilted sideways by 45 degrees: right edge raised "
                        "(lean it against something, halfway between flat and standing)."),
    Pose((0.0, -_H, _H), "Face up, tilted lengthwise by 45 degrees: bottom end raised, "
                         "top end down on the table."),
    Pose((-_H, _H, 0.0), "Stand it on its bottom-right corner, face vertical, tilted 45 "
                         "degrees so the top-left corner is the highest point."),
)


def unit(vector) -> np.ndarray:
    v = np.asarray(vector, float)
    return v / np.linalg.norm(v)


def angle_deg(a, b) -> float:
    """Angle between two direction vectors in degrees."""
    cos = float(np.clip(np.dot(unit(a), unit(b)), -1.0, 1.0))
    return float(np.degrees(np.arccos(cos)))


def closest_pose(up, taken) -> tuple[int, float] | None:
    """(index, angle_deg) of the taken direction nearest to ``up``, or None if none taken."""
    if len(taken) == 0:
        return None
    angles = [angle_deg(up, t) for t in taken]
    index = int(np.argmin(angles))
    return index, angles[index]


def describe_up(up) -> str:
    """Plain words for an up vector: 'face up', 'right edge up, tilted 44 deg toward face up'."""
    u = unit(up)
    order = np.argsort(-np.abs(u))
    first, second = int(order[0]), int(order[1])
    main = _AXIS_WORDS[(first, 1 if u[first] > 0 else -1)]
    tilt_deg = float(np.degrees(np.arccos(min(1.0, abs(u[first])))))
    if tilt_deg < 5.0:
        return main
    toward = _AXIS_WORDS[(second, 1 if u[second] > 0 else -1)]
    return f"{main}, tilted {tilt_deg:.0f} deg toward {toward}"
