"""Pen-down / pen-up from the height above the writing plane, with hysteresis."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from pipelines.engine import param, stage
from pipelines.signals import Signals


def hysteresis(height_m: np.ndarray, *, down_m: float, up_m: float) -> np.ndarray:
    """True (pen down) from when height drops below down_m until it rises above up_m."""
    from pipelines.kernels import hysteresis as kernel

    return kernel(np.ascontiguousarray(height_m, dtype=float), down_m, up_m)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of runs of True."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


def clean_runs(pen: np.ndarray, t_s: np.ndarray, *, min_gap_s: float,
               min_stroke_s: float) -> np.ndarray:
    """Close pen-up gaps shorter than min_gap_s, then drop strokes shorter than min_stroke_s."""
    out = pen.copy()
    for start, stop in _runs(~out):
        if 0 < start and stop < out.size and t_s[stop - 1] - t_s[start] < min_gap_s:
            out[start:stop] = True
    for start, stop in _runs(out):
        if t_s[stop - 1] - t_s[start] < min_stroke_s:
            out[start:stop] = False
    return out


@stage("pen")
class Pen:
    """Pen state from height above the plane: down below down_m, up above up_m."""

    @dataclass(frozen=True)
    class Settings:
        down_m: float = param(0.006, "pen goes down when closer than this to the plane")
        up_m: float = param(0.008, "pen goes up when farther than this from the plane")
        surface_window_s: float = param(0.0, "the surface height is tracked as a low "
                                        "percentile over this window (slow drift); 0 = off "
                                        "(on simulated words it cost pen-down F1)")
        surface_percentile: float = param(20.0, "percentile of heights taken as the surface")
        min_gap_s: float = param(0.08, "shorter pen-ups are closed")
        min_stroke_s: float = param(0.08, "shorter strokes are dropped")
        spread_factor: float = param(1.0, "thresholds grow to this many times the robust "
                                     "spread of the writing layer (air writing is not flat)")

        def validate(self):
            if not 0 < self.down_m <= self.up_m:
                return "up_m", "need 0 < down_m <= up_m"
            if self.surface_window_s < 0:
                return "surface_window_s", "must be >= 0"
            if not 0 <= self.surface_percentile <= 100:
                return "surface_percentile", "must be between 0 and 100"
            return None

    def __init__(self, settings: Settings):
        self.settings = settings

    def _surface(self, t_s: np.ndarray, height_m: np.ndarray, causal: bool) -> np.ndarray:
        cfg = self.settings
        if cfg.surface_window_s <= 0 or t_s.size < 3:
            return np.zeros_like(height_m)
        rate_hz = 1.0 / np.median(np.diff(t_s))
        window = max(3, int(cfg.surface_window_s * rate_hz))
        # decimate for speed: the surface moves slowly
        step = max(1, int(rate_hz / 20))
        h = height_m[::step]
        w = max(3, window // step)
        # a trailing window in live mode (origin shifts it to end at the sample)
        origin = (w - 1) // 2 if causal else 0
        base = ndimage.percentile_filter(h, cfg.surface_percentile, size=w, mode="nearest",
                                         origin=origin)
        if causal:  # hold the last decimated value: never look ahead
            return base[np.arange(height_m.size) // step]
        return np.interp(np.arange(height_m.size), np.arange(0, height_m.size, step), base)

    def run(self, s: Signals) -> Signals:
        if s.trajectory is None or s.plane_normal is None:
            return s
        cfg = self.settings
        traj = s.trajectory
        normals = s.diagnostics.get("plane_normals") if s.causal else None
        if normals is not None:
            points = s.diagnostics["plane_points"]
            height = np.einsum("ij,ij->i", traj.pos_m - points, normals)
        else:
            height = (traj.pos_m - s.plane_point_m) @ s.plane_normal
        height = height - self._surface(traj.t_s, height, s.causal)
        down_m, up_m = cfg.down_m, cfg.up_m
        if not s.causal:
            layer = height[np.abs(height) < 5 * cfg.up_m + 3 * np.median(np.abs(height))]
            spread_m = 1.4826 * np.median(np.abs(layer - np.median(layer))) if layer.size else 0
            down_m = max(down_m, cfg.spread_factor * spread_m)
            up_m = max(up_m, down_m * cfg.up_m / cfg.down_m)
        pen = hysteresis(height, down_m=down_m, up_m=up_m)
        if not s.causal:  # both rules look ahead; live output keeps the raw hysteresis
            pen = clean_runs(pen, traj.t_s, min_gap_s=cfg.min_gap_s,
                             min_stroke_s=cfg.min_stroke_s)
        extra = dict(traj.extra)
        extra["height_m"] = height
        return replace(s, trajectory=replace(traj, pen=pen, extra=extra))
