"""The ground truth a trajectory was fused with, noted in its CSV: `evaluate` then tells
another session's truth from its own.

fuse and export of a simulated session write one comment line above the header, the
truth's position at a few of its sample times in millimetres
(``# source truth (t s, x y z mm): 0.000 -124 -295 781; 1.735 ...``). A session's own
truth, a part of it or a copy written with fewer digits lies within a millimetre of those
points at their times; another session's wrist is centimetres away.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np

_TAG = "source truth (t s, x y z mm): "
_POINTS = 8
# fewer points inside the truth given than this tell nothing (a truth cut to a second)
_MIN_POINTS = 3
# the points are rounded to the millimetre; another simulated session (another seed,
# length, shape or plane) had its wrist 4-26 cm away at the same times
OTHER_SESSION_M = 0.01


def comment(truth) -> str:
    """The comment line (without '# ') for a trajectory fused from a session with this
    truth."""
    rows = np.unique(np.linspace(0, len(truth.t_s) - 1, _POINTS).round().astype(int))
    return _TAG + "; ".join(f"{truth.t_s[i]:.3f} " + " ".join(f"{v * 1000:.0f}"
                                                             for v in truth.pos_m[i])
                            for i in rows)


def read_points(path) -> Optional[np.ndarray]:
    """(n, 4) rows of t_s, x_m, y_m, z_m from a trajectory CSV's comment lines; None
    without one (a trajectory from an interchange pair, a recording, an older version),
    or with one that does not parse (edited by hand): there is nothing to compare then."""
    try:
        with open(Path(path), encoding="utf-8-sig", errors="replace") as f:
            for line in f:
                text = line.strip()
                if text and not text.startswith("#"):
                    return None  # the header: the comments are over
                if text[1:].strip().startswith(_TAG):
                    return _parse(text[1:].strip()[len(_TAG):])
    except OSError:
        pass  # the trajectory's reader has said what is wrong with it
    return None


def _parse(text: str) -> Optional[np.ndarray]:
    try:
        points = np.array([[float(v) for v in point.split()] for point in text.split(";")])
    except ValueError:
        return None
    if points.ndim != 2 or points.shape[1] != 4 or not np.all(np.isfinite(points)):
        return None
    return np.column_stack([points[:, 0], points[:, 1:] / 1000.0])


def offset_m(points: np.ndarray, truth) -> Optional[tuple[float, int]]:
    """(median distance in metres of the truth from the points inside its span, how many
    points that is); None when too few lie inside to tell."""
    distance_m = distances_m(points[:, 0], points[:, 1:], truth)
    if distance_m.size < _MIN_POINTS:
        return None
    return float(np.median(distance_m)), int(distance_m.size)


def distances_m(t_s: np.ndarray, pos_m: np.ndarray, truth) -> np.ndarray:
    """The distances of positions (n, 3) at times t_s from the truth at the same times,
    for those inside the truth's span and known."""
    inside = (t_s >= truth.t_s[0]) & (t_s <= truth.t_s[-1])
    at = np.column_stack([np.interp(t_s[inside], truth.t_s, truth.pos_m[:, i])
                          for i in range(3)])
    distance_m = np.linalg.norm(at - pos_m[inside], axis=1)
    return distance_m[np.isfinite(distance_m)]
