"""Find the writing plane (a desk, or the air in front of the camera)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from pipelines import planes
from pipelines.engine import param, stage
from pipelines.signals import Signals


@stage("plane")
class Plane:
    """Writing plane: a fixed Kinect plane (the thesis' xz) or fitted to the track."""

    @dataclass(frozen=True)
    class Settings:
        normal: Literal["fit", "x", "y", "z"] = param(
            "fit", "fit: trimmed PCA of the fused track; x/y/z: the plane normal to that "
            "Kinect axis (y = the thesis' xz plane, a level desk)")
        inlier_m: float = param(0.03, "points this close to the plane count as on it")
        fit_middle_share: float = param(1.0, "fit to this share of the samples in the middle "
                                        "of the session (the approach from and return to a "
                                        "resting hand at the ends would tilt the plane)")
        live_refit_s: float = param(5.0, "live mode: refit this often, from past samples")

        def validate(self):
            if not self.inlier_m > 0:
                return "inlier_m", "must be > 0"
            if not 0.1 <= self.fit_middle_share <= 1.0:
                return "fit_middle_share", "must be between 0.1 and 1"
            if not self.live_refit_s > 0:
                return "live_refit_s", "must be > 0"
            return None

    def __init__(self, settings: Settings):
        self.settings = settings

    def run(self, s: Signals) -> Signals:
        if s.trajectory is None:
            return s
        pos = s.trajectory.pos_m
        cfg = self.settings
        if cfg.normal != "fit":
            normal = planes.AXIS_NORMALS[cfg.normal].copy()
            point = np.nanmedian(pos, axis=0)
            point = point - normal * (np.nanpercentile((pos - point) @ normal, 5))
            return replace(s, plane_normal=normal, plane_point_m=point)
        if not s.causal:
            n = len(pos)
            cut = int(round(0.5 * (1.0 - cfg.fit_middle_share) * n))
            middle = pos[cut:n - cut] if n - 2 * cut >= 3 else pos
            normal, point, _ = planes.fit_plane(middle, inlier_m=cfg.inlier_m)
            # the ends (approach, rest) tell best which side the pen-up side is
            heights = pos @ normal - point @ normal
            normal = planes.orient_to_pen_up(normal, heights[np.isfinite(heights)])
            return replace(s, plane_normal=normal, plane_point_m=point)
        # live: per-sample plane from past samples only (refit every live_refit_s)
        t = s.trajectory.t_s
        normals = np.tile(planes.AXIS_NORMALS["y"], (t.size, 1))
        points = np.repeat(pos[:1], t.size, axis=0)
        boundary = t[0] + cfg.live_refit_s
        while boundary <= t[-1]:
            past = t <= boundary
            normal, point, _ = planes.fit_plane(pos[past], inlier_m=cfg.inlier_m)
            later = t > boundary
            normals[later], points[later] = normal, point
            boundary += cfg.live_refit_s
        return replace(s, plane_normal=normals[-1], plane_point_m=points[-1],
                       diagnostics=s.with_diagnostics(plane_normals=normals, plane_points=points))
