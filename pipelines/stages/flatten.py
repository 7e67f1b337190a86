"""Offline: the slow wander of the writing layer's height taken out of the fused track.

While the pen is down the wrist moves along the paper, so the fused track's height above
the writing plane should stay level there. What it does instead over a second or more is
the Kinect joint's slow systematic error along the plane's normal, which the IMU cannot
see (its acceleration is far below the accelerometer's own slow error). That part is
removed from the whole track: the running mean of the pen-down heights off the plane that
fits them best, carried across the pen lifts, so the lifts keep their height. The error's
part within the plane is not seen by the writing and stays. Live output is left as it is:
the causal plane and pen state are too rough for it (tried on simulated writing: a
trailing mean on them took the pen-down error from 0.77x to 1.09x hold; on the plane of
all past pen-down samples by least squares, to 0.76x).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pipelines import planes
from pipelines.engine import param, stage
from pipelines.signals import Signals
from pipelines.stages import pen as pen_stage

# the wander is slow: its mean is estimated at ~100 Hz (an hour holds 720k samples)
_STEP_S = 0.01
# a plane's three coefficients need no more pen-down samples than this
_FIT_POINTS = 50_000


@stage("flatten")
class Flatten:
    """Offline: the slow wander of the pen-down heights off their plane taken out of the track."""

    @dataclass(frozen=True)
    class Settings:
        window_s: float = param(1.0, "offline: the pen-down heights are averaged over this "
                                "long (simulated writing, pen-down error against holding "
                                "the last frame: 0.66x off, 0.59x at 0.5 and 1 s, 0.60x "
                                "at 2 s); 0 = off", at_least=0, at_most=600.0)
        air_speed_mps: float = param(1.0, "offline: a hand whose fast (95th-percentile) "
                                     "speed is at least this draws in the air, with no "
                                     "paper to keep it level (its strokes swing in depth): "
                                     "left as it is (as plane: air_speed_mps); 0 = never",
                                     at_least=0)
        speed_smooth_s: float = param(0.05, "speed is measured over this long", at_least=0)

    def __init__(self, settings: Settings):
        self.settings = settings

    def run(self, s: Signals) -> Signals:
        cfg = self.settings
        traj = s.trajectory
        if s.causal or cfg.window_s <= 0 or traj is None or traj.pen is None \
                or s.plane_normal is None or traj.t_s.size < 4:
            return s
        if cfg.air_speed_mps > 0:
            _, speed = pen_stage.sampled_speed_mps(traj.t_s, traj.pos_m, cfg.speed_smooth_s)
            if pen_stage.fast_speed_mps(speed) >= cfg.air_speed_mps:
                return s
        normal = s.plane_normal
        # a held or bridged position is no measurement of where the wrist was
        guessed = s.diagnostics.get("position_guessed")
        dt_s = pen_stage.sample_step_s(traj.t_s)
        step = max(1, int(round(_STEP_S / dt_s)))
        pos = traj.pos_m[::step]
        down = traj.pen[::step].copy()
        if guessed is not None:
            down &= ~guessed[::step]
        # heights off the plane that fits the pen-down samples best (the plane stage's,
        # tilted by least squares): what that plane explains is the paper, however the
        # Kinect's error bent it; a tilted plane counted as wander moved whole strokes
        point = s.plane_point_m
        u, v = planes.page_axes(normal)
        rows = np.flatnonzero(down)
        rows = rows[::max(1, rows.size // _FIT_POINTS)]
        rel = pos[rows] - point
        rel = rel[np.all(np.isfinite(rel), axis=1)]
        if len(rel) < 3:
            return s
        basis = np.column_stack([np.ones(len(rel)), rel @ u, rel @ v])
        coef = np.linalg.lstsq(basis, rel @ normal, rcond=None)[0]
        # the height off that plane along the normal, as one product per coarse sample
        off_plane = normal - coef[1] * u - coef[2] * v
        residual_m = pos @ off_plane - (point @ off_plane + coef[0])
        down &= np.isfinite(residual_m)
        residual_m[~down] = 0.0
        width = max(3, int(round(cfg.window_s / (step * dt_s))))
        surface_m = pen_stage.masked_running_mean(residual_m, down, width)
        # between the coarse samples linearly (a bridged gap's straight line stays straight)
        surface_m = np.interp(np.arange(traj.t_s.size), np.arange(0, traj.t_s.size, step),
                              surface_m)
        pos = traj.pos_m.copy()
        for axis in range(3):  # an (n, 3) temporary is 17 MB an hour
            pos[:, axis] -= surface_m * normal[axis]
        extra = dict(traj.extra)
        if "height_m" in extra:
            extra["height_m"] = extra["height_m"] - surface_m
        return replace(s, trajectory=replace(traj, pos_m=pos, extra=extra))
