"""Accuracy of a trajectory against ground truth, next to Kinect-only baselines.

Baselines (what fusion has to beat), both from the Tracked frames only (state 2):
``kinect_hold``, the last Tracked position held (the thesis' zero-order-hold up-sampling on
its own), and ``kinect_cubic``, piecewise-cubic Hermite interpolation (PCHIP) through them.
PCHIP rather than a global C2 spline: a spline through 30 Hz frames with millimetres of
noise swings by 15-20 cm across a 1-s outage, which would make any fusion look good.
Every estimate is compared on the truth's sample times.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from handfuse_app.errors import DataError
from handfuse_app.samples import TRACKED, KinectStream, Trajectory, TruthTrack

SUBSETS = ("all", "pen_down", "outage")
BASELINES = ("kinect_hold", "kinect_cubic")


def outage_intervals(kinect: KinectStream) -> np.ndarray:
    """(k, 2) [start_s, end_s] spans without a usable frame, one per run of unusable frames.

    A span runs from the last usable frame before the run to the first usable one after it
    (from the run's first / to its last timestamp at either end of the stream).
    """
    usable = kinect.tracked
    t = kinect.t_s
    bad = ~usable
    if not bad.any():
        return np.empty((0, 2))
    edges = np.diff(np.concatenate([[0], bad.astype(np.int8), [0]]))
    firsts, lasts = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    starts = np.where(firsts > 0, t[np.maximum(firsts - 1, 0)], t[firsts])
    ends = np.where(lasts < len(t) - 1, t[np.minimum(lasts + 1, len(t) - 1)], t[lasts])
    return np.column_stack([starts, ends])


def in_intervals(t_s: np.ndarray, intervals: np.ndarray) -> np.ndarray:
    """Mask of times strictly inside any [start, end] interval."""
    mask = np.zeros(t_s.shape[0], dtype=bool)
    for start, end in np.asarray(intervals).reshape(-1, 2):
        mask |= (t_s > start) & (t_s < end)
    return mask


def pen_f1(pen_est, pen_true) -> float:
    """F1 score of pen-down samples (pen down is the positive class); 1.0 if neither has any."""
    est = np.asarray(pen_est, dtype=bool)
    true = np.asarray(pen_true, dtype=bool)
    if est.shape != true.shape:
        raise ValueError(f"pen_f1: shapes differ ({est.shape} vs {true.shape})")
    tp = int(np.sum(est & true))
    wrong = int(np.sum(est ^ true))
    return 1.0 if tp + wrong == 0 else 2.0 * tp / (2.0 * tp + wrong)


def inner_runs(mask: np.ndarray) -> list:
    """[start, stop) of the runs of True that neither start nor end the session."""
    from handfuse_app.strokes import runs

    return [(a, b) for a, b in runs(mask) if a > 0 and b < mask.size]


def stroke_errors(pen_est, pen_true, t_s, *, min_break_s: float = 0.1) -> tuple[int, int]:
    """What a page shows wrong that a per-sample F1 hides: (lifts drawn, strokes broken).
    A lift is drawn where the estimate has the pen down over most of a pen lift between
    strokes (a straight line the hand moved in the air); a stroke is broken by a pen-up of
    the estimate at least min_break_s long lying (nine tenths of it) within one stroke."""
    est = np.asarray(pen_est, dtype=bool)
    true = np.asarray(pen_true, dtype=bool)
    drawn = sum(1 for a, b in inner_runs(~true) if est[a:b].mean() > 0.5)
    broken = sum(1 for a, b in inner_runs(~est)
                 if true[a:b].mean() > 0.9 and t_s[b - 1] - t_s[a] >= min_break_s)
    return drawn, broken


def _tracked_frames(kinect: KinectStream):
    keep = (kinect.state == TRACKED) & np.all(np.isfinite(kinect.pos_m), axis=1)
    if not keep.any():
        raise DataError(f"{kinect.source}: no Tracked (state 2) frame for the Kinect baselines")
    return kinect.t_s[keep], kinect.pos_m[keep]


def kinect_hold(kinect: KinectStream, t_s: np.ndarray) -> np.ndarray:
    """Last Tracked Kinect position at each time (the first one before the first frame)."""
    tk, pk = _tracked_frames(kinect)
    idx = np.clip(np.searchsorted(tk, t_s, side="right") - 1, 0, tk.size - 1)
    return pk[idx]


def kinect_cubic(kinect: KinectStream, t_s: np.ndarray) -> np.ndarray:
    """PCHIP through the Tracked Kinect frames; held constant outside their span."""
    from scipy.interpolate import PchipInterpolator

    tk, pk = _tracked_frames(kinect)
    if tk.size < 2:
        return kinect_hold(kinect, t_s)
    return PchipInterpolator(tk, pk, axis=0)(np.clip(t_s, tk[0], tk[-1]))


def plane_axes(normal: np.ndarray) -> np.ndarray:
    """(2, 3) in-plane unit axes: the first as close to Kinect x as the plane allows."""
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    e1 = ref - (ref @ n) * n
    e1 /= np.linalg.norm(e1)
    return np.vstack([e1, np.cross(n, e1)])


def _fit_normal(points: np.ndarray) -> np.ndarray:
    centred = points - points.mean(axis=0)
    return np.linalg.svd(centred, full_matrices=False)[2][-1]


def _interp_rows(t_from: np.ndarray, values: np.ndarray, t_to: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t_to, t_from, values[:, i]) for i in range(values.shape[1])])


def _rmse(err_m: np.ndarray, mask: np.ndarray) -> Optional[float]:
    ok = mask & np.all(np.isfinite(err_m), axis=1)
    if not ok.any():
        return None
    return float(np.sqrt(np.mean(np.sum(err_m[ok] ** 2, axis=1))))


def _extent(points: np.ndarray, axes: np.ndarray) -> list:
    finite = points[np.all(np.isfinite(points), axis=1)]
    if finite.shape[0] == 0:
        return [math.nan, math.nan]
    uv = finite @ axes.T
    return (uv.max(axis=0) - uv.min(axis=0)).tolist()


def _clean(value):
    """NaN -> None, recursively, so that the result is valid JSON."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _ratio(a, b):
    return None if a is None or b is None or b == 0 else a / b


def evaluate(*, trajectory: Trajectory, truth: TruthTrack, kinect: Optional[KinectStream],
             plane_normal=None) -> dict:
    """RMSE (all, pen-down, in Kinect outages) and pen-down bounding-box errors.

    The estimates are interpolated onto the truth times that lie within the trajectory's
    span. The bounding box is taken on the writing plane (plane_normal, else the truth's,
    else fitted to the pen-down truth) along two in-plane axes. Lengths in metres; None
    where a subset is empty.
    """
    t_traj = np.asarray(trajectory.t_s, dtype=float)
    inside = (truth.t_s >= t_traj[0]) & (truth.t_s <= t_traj[-1])
    if inside.sum() < 2:
        raise DataError("trajectory and truth do not overlap in time "
                        f"(trajectory {t_traj[0]:.2f}-{t_traj[-1]:.2f} s, truth "
                        f"{truth.t_s[0]:.2f}-{truth.t_s[-1]:.2f} s)")
    t = truth.t_s[inside]
    true_pos = truth.pos_m[inside]
    pen = np.asarray(truth.pen_down, dtype=bool)[inside]

    estimates = {"fused": _interp_rows(t_traj, trajectory.pos_m, t)}
    outages = np.empty((0, 2))
    if kinect is not None:
        estimates["kinect_hold"] = kinect_hold(kinect, t)
        estimates["kinect_cubic"] = kinect_cubic(kinect, t)
        outages = outage_intervals(kinect)
    masks = {"all": np.ones(t.shape[0], dtype=bool), "pen_down": pen,
             "outage": in_intervals(t, outages)}

    if plane_normal is not None:
        normal = np.asarray(plane_normal, dtype=float)
    elif truth.plane_normal is not None:
        normal = np.asarray(truth.plane_normal, dtype=float)
    elif pen.sum() >= 3:
        normal = _fit_normal(true_pos[pen])
    else:
        normal = np.array([0.0, 1.0, 0.0])  # the desk: Kinect up
    axes = plane_axes(normal)
    extent_true = _extent(true_pos[pen], axes) if pen.any() else [math.nan, math.nan]

    methods = {}
    for name, est in estimates.items():
        err = est - true_pos
        extent = _extent(est[pen], axes) if pen.any() else [math.nan, math.nan]
        methods[name] = {
            "rmse_m": {subset: _rmse(err, mask) for subset, mask in masks.items()},
            "extent_m": extent,
            "bbox_error_m": [abs(a - b) for a, b in zip(extent, extent_true)],
            "n_valid": int(np.sum(np.all(np.isfinite(est), axis=1))),
        }
    ratios = {}
    for base in BASELINES:
        if base in methods:
            fused, other = methods["fused"], methods[base]
            ratios[base] = {s: _ratio(fused["rmse_m"][s], other["rmse_m"][s]) for s in SUBSETS}
            ratios[base]["bbox"] = _ratio(sum(fused["bbox_error_m"]),
                                          sum(other["bbox_error_m"]))
    f1 = None
    if trajectory.pen is not None:
        pen_est = np.interp(t, t_traj, np.asarray(trajectory.pen, dtype=float)) >= 0.5
        f1 = pen_f1(pen_est, pen)
    return _clean({
        "n_samples": int(t.shape[0]), "t_start_s": float(t[0]), "t_end_s": float(t[-1]),
        "n_pen_down": int(pen.sum()), "n_outage": int(masks["outage"].sum()),
        "outages_s": outages.tolist(), "plane_normal": (normal / np.linalg.norm(normal)).tolist(),
        "plane_axes": axes.tolist(), "extent_true_m": extent_true,
        "methods": methods, "ratios": ratios, "pen_f1": f1,
    })
