"""Find the writing plane (a desk, or the air in front of the camera)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from handfuse_app.rows import all_finite
from pipelines import planes
from pipelines.engine import param, stage
from pipelines.stages import pen as pen_stage
from pipelines.signals import Signals


# Live mode: the first fit after this much known track, early refits at least this far apart
_LIVE_FIRST_FIT_S = 1.0
_LIVE_MIN_REFIT_S = 0.5
# A track pins a plane down when it spreads at least this much in its second direction,
# and this much less in the third (live, only such a fit replaces the plane in force)
_MIN_SPREAD_M = 0.02
_MAX_FLATNESS = 0.35
# ... and a refit whose normal is within 60 degrees of the one in force is the same plane
_LIVE_SAME_PLANE_COS = 0.5
# Offline, which side is pen-up is read from heights off the writing layer within this
# long (simulated sessions: the same sides from 2 to 5 s)
_LAYER_WINDOW_S = 3.0


def _pins_plane(points_m: np.ndarray) -> bool:
    """Whether the track pins a plane down (a first stroke or two is nearly a line, and
    any plane through it fits it about as well)."""
    ratio, spread_m = planes.flatness(points_m)
    return ratio <= _MAX_FLATNESS and spread_m >= _MIN_SPREAD_M


# a wall is told from a desk by where the hand rests: only with this much rest seen
_MIN_REST_S = 0.5


def _resting_hand(speed_mps: np.ndarray, rest_mps: float, step_s: float) -> np.ndarray:
    """pen.resting_ends of speeds step_s apart: the Kinect's jitter on a still hand is no
    movement, only one lasting pen.MIN_MOVEMENT_S is."""
    return pen_stage.resting_ends(
        speed_mps, rest_mps,
        min_moving_samples=max(1, int(round(pen_stage.MIN_MOVEMENT_S / step_s))))


def _wall_normal(writing_m: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The level direction the writing spreads least along: a wall's normal, where the
    writing stands upright (for a desk it is merely the narrower side of the writing)."""
    e1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    if writing_m.shape[0] < 3:
        return e1
    flat = (writing_m - writing_m.mean(axis=0)) @ np.column_stack([e1, e2])
    _, vectors = np.linalg.eigh(flat.T @ flat)
    return vectors[0, 0] * e1 + vectors[1, 0] * e2


def _level_up(s: Signals) -> np.ndarray:
    """Up (against gravity) in the Kinect frame: from the IMU-to-Kinect rotation (a live
    page's, or the alignment's), or a level camera's y axis where there is none."""
    rotation = s.diagnostics.get("kinect_from_earth")
    if rotation is None:  # a failed alignment leaves its reason, no rotation
        rotation = getattr(s.diagnostics.get("alignment"), "rotation", None)
    return rotation[:, 2].copy() if rotation is not None else planes.AXIS_NORMALS["y"].copy()


@stage("plane")
class Plane:
    """Writing plane: a fixed Kinect plane (the thesis' xz) or fitted to the track."""

    @dataclass(frozen=True)
    class Settings:
        normal: Literal["fit", "x", "y", "z"] = param(
            "fit", "fit: trimmed PCA of the fused track; x/y/z: the plane normal to that "
            "Kinect axis (y = the thesis' xz plane, a level desk)")
        inlier_m: float = param(0.03, "points this close to the plane count as on it", above=0)
        fit_middle_share: float = param(1.0, "fit to this share of the samples in the middle "
                                        "of the session (the approach from and return to a "
                                        "resting hand at the ends would tilt the plane) "
                                        "where fit_moving does not apply or pins no plane "
                                        "down", at_least=0.1, at_most=1.0)
        # as the axes stage's live_refit_s; a refit every 1e-9 s never came to the end
        live_refit_s: float = param(5.0, "live mode: refit this often, from past samples",
                                    at_least=0.25)
        live_level_m: float = param(0.0, "live mode: a fit's normal is drawn towards level "
                                    "(up, from the live alignment) as if the writing "
                                    "spread this much (RMS) less along any tilt from it: a "
                                    "line of words hardly shows how the paper tilts across "
                                    "it; 0 = off", at_least=0, at_most=1.0)
        air_speed_mps: float = param(
            1.0, "offline fit: when the hand's fast (95th-percentile) speed is at least this "
            "(an arm drawing in the air, 2-3 m/s; handwriting about 0.25 m/s) and the "
            "resting hand lies within air_rest_spreads of the fitted plane, the plane facing "
            "the camera is kept instead if the hand rests farther off it (the arm's large "
            "strokes can tilt the fit until the resting hand and the raise lie in it, and "
            "the pen stage tells them from the drawing by height); 0 = off", at_least=0)
        air_rest_spreads: float = param(2.5, "offline fit: the fitted plane is kept while "
                                        "the resting hand lies at least this many robust "
                                        "spreads of the drawing's heights off it (UTD-MHAD: "
                                        "3.6-48 where the fit works, 0.5-1.5 where not)",
                                        at_least=0)
        level_unpinned: bool = param(
            True, "offline fit of writing slower than air_speed_mps: where the track does "
            "not pin a plane down (a session of a few strokes is nearly a line, and its "
            "approach to the paper tilts any plane through it), the plane is the one of "
            "the fitted, the level (normal to gravity, from the IMU-to-Kinect alignment) "
            "and, for upright writing, an upright one (a wall: normal to the level "
            "direction the writing spreads least along) that the resting hand lies "
            "farthest off (in robust spreads of the writing's heights)")
        fit_moving: bool = param(True, "offline fit of writing slower than air_speed_mps: "
                                 "the samples from the hand's first movement to its last "
                                 "(faster than rest_speed_mps and rest_share of its fast "
                                 "speed for pen.MIN_MOVEMENT_S) are fitted where they pin a "
                                 "plane down: the hand resting off the paper is no writing, "
                                 "and the middle of the session leaves the first and last "
                                 "words out")
        rest_speed_mps: float = param(0.03, "offline fit: for the span fitted, the hand "
                                      "slower than this is resting too (as the pen stage's "
                                      "rest_speed_mps)", at_least=0)
        rest_share: float = param(0.1, "offline fit: the hand slower than this share of "
                                  "its fast speed before it first moves and after it last "
                                  "moves is resting (as the pen stage's rest_share)", at_least=0)
        speed_smooth_s: float = param(0.05, "speed is measured over this long", at_least=0)

    def __init__(self, settings: Settings):
        self.settings = settings

    def _excursions(self, t_s, pos_m, heights_m):
        """Heights off the writing layer nearby (desk writing), at ~50 Hz: the heights
        less their running mean over the moving samples (the resting ends take the level
        of the writing next to them). A plane tilted by the Kinect's slow error puts whole
        strokes centimetres off it; the pen lifts and the hand waiting above the paper
        stay short excursions to the pen-up side."""
        cfg = self.settings
        if t_s.size < 4:
            return heights_m
        # at ~50 Hz: a vote on the side needs no more (an hour holds 720k samples)
        step = max(1, int(round(0.02 / pen_stage.sample_step_s(t_s))))
        t_s, pos_m, heights_m = t_s[::step], pos_m[::step], heights_m[::step]
        n = t_s.size
        if n < 4:
            return heights_m
        dt_s = pen_stage.sample_step_s(t_s)
        speed = pen_stage.track_speed_mps(pos_m, dt_s, cfg.speed_smooth_s)
        # a percentile needs no more samples
        fast_mps = pen_stage.fast_speed_mps(speed[::max(1, n // 50_000)])
        if fast_mps >= cfg.air_speed_mps:  # in the air the strokes themselves swing in depth
            return heights_m
        resting = _resting_hand(speed, cfg.rest_share * fast_mps, dt_s)
        layer = ~resting & np.isfinite(heights_m)
        if not layer.any():
            return heights_m
        width = max(3, int(round(_LAYER_WINDOW_S / dt_s)))
        base = pen_stage.masked_running_mean(np.where(layer, heights_m, 0.0), layer, width)
        return heights_m - base

    def _air_normal(self, pos_m: np.ndarray, fit_span: tuple, normal: np.ndarray,
                    sampled: tuple) -> np.ndarray:
        """The fitted normal, or for a hand drawing in the air whose resting hand lies in
        that plane the camera's axis if it rests farther off the camera's plane (sampled:
        the hand's speed on an even subsample of the track, and its fast speed)."""
        cfg = self.settings
        idx, speed, fast_mps = sampled
        resting = pen_stage.resting_ends(speed, cfg.rest_share * fast_mps)
        # the writing layer: the samples the plane was fitted to (fit_span: their index
        # range), the rest left out
        writing = (idx >= fit_span[0]) & (idx < fit_span[1]) & ~resting
        pts = pos_m[idx]
        fitted = planes.rest_contrast(pts @ normal, resting, writing)
        if fitted >= cfg.air_rest_spreads:
            return normal
        camera = planes.AXIS_NORMALS["z"]
        return camera.copy() if planes.rest_contrast(pts @ camera, resting, writing) > fitted \
            else normal

    def _moving_span(self, t_s: np.ndarray, idx: np.ndarray, speed_mps: np.ndarray,
                     fast_mps: float) -> tuple[int, int] | None:
        """[start, stop) of the samples from the hand's first movement to its last (speeds
        sampled at idx): the hand waiting off the paper before and after is no writing,
        and the middle half of a session, which kept it out, left the first and last
        words out too. None where fit_moving is off or the hand is not seen resting
        (nothing tells where the writing starts)."""
        cfg = self.settings
        rest_mps = max(cfg.rest_speed_mps, cfg.rest_share * fast_mps)
        if not cfg.fit_moving or idx.size < 2 or rest_mps <= 0:
            return None
        step_s = float(np.median(np.diff(t_s[idx])))
        resting = _resting_hand(speed_mps, rest_mps, step_s)
        moving = np.flatnonzero(~resting)
        if moving.size < 3 or moving.size == resting.size:
            return None
        return int(idx[moving[0]]), int(idx[moving[-1]]) + 1

    def _middle(self, pos_m: np.ndarray, lo: int, hi: int, share: float
                ) -> tuple[np.ndarray, tuple]:
        """(points, their [start, stop) index range): share of the known samples in the
        middle of pos_m[lo:hi] (a slice when all are known: no copy of an hour)."""
        known = all_finite(pos_m[lo:hi])
        rows = None if known.all() else np.flatnonzero(known) + lo
        n = hi - lo if rows is None else rows.size
        cut = int(round(0.5 * (1.0 - share) * n))
        cut = cut if n - 2 * cut >= 3 else 0
        if rows is None:
            return pos_m[lo + cut:hi - cut], (lo + cut, hi - cut)
        span = (int(rows[cut]), int(rows[n - cut - 1]) + 1) if n else (lo, lo)
        return pos_m[rows[cut:n - cut]], span

    def run(self, s: Signals) -> Signals:
        if s.trajectory is None:
            return s
        pos = s.trajectory.pos_m
        cfg = self.settings
        if cfg.normal != "fit":
            normal = planes.AXIS_NORMALS[cfg.normal].copy()
            point = np.nanmedian(pos, axis=0)
            # on the low layer (the 5th percentile of heights): a desk under the hand
            point = point + normal * (np.nanpercentile((pos - point) @ normal, 5))
            return replace(s, plane_normal=normal, plane_point_m=point)
        if not s.causal:
            # where the track was held or bridged (kinect_losses.bound_imu_only) it
            # shows no writing
            guessed = s.diagnostics.get("position_guessed")
            if guessed is not None and guessed.any():
                pos = np.where(guessed[:, None], np.nan, pos)
            idx, speed = pen_stage.sampled_speed_mps(s.trajectory.t_s, pos, cfg.speed_smooth_s)
            fast_mps = pen_stage.fast_speed_mps(speed)
            air = cfg.air_speed_mps > 0 and fast_mps >= cfg.air_speed_mps
            # an arm drawing in the air raises and drops itself, tens of centimetres:
            # only the middle of its session is the drawing
            moving = None if air else self._moving_span(s.trajectory.t_s, idx, speed, fast_mps)
            if moving is not None:
                middle, span = self._middle(pos, *moving, share=1.0)
            if moving is None or not _pins_plane(middle):
                # too little writing to pin a plane down (a short session): the choice
                # below between the fit, a level desk and a wall was measured on the
                # middle of the whole session, and the approach alone tilts a fit of
                # the moving part (3-s words, live pages 0.86 -> 0.65 median)
                middle, span = self._middle(pos, 0, pos.shape[0], cfg.fit_middle_share)
            n = span[1] - span[0]
            normal, point, _ = planes.fit_plane(middle, inlier_m=cfg.inlier_m)
            if air and n:
                normal = self._air_normal(pos, span, normal, (idx, speed, fast_mps))
            elif not air and cfg.level_unpinned and not _pins_plane(middle):
                # the hand rests off the paper along its normal (above a desk, in front
                # of a wall): the right plane puts it farthest off the writing
                up = _level_up(s)
                step_s = float(np.median(np.diff(s.trajectory.t_s[idx]))) if idx.size > 1 \
                    else 1.0
                resting = _resting_hand(speed, cfg.rest_share * fast_mps, step_s)
                pts = pos[idx]
                writing = pts[~resting & all_finite(pts)]
                candidates = {"fit": normal, "up": up}
                wall = _wall_normal(writing, up)
                # upright writing, and a resting hand to tell the wall's side by
                if np.count_nonzero(resting) * step_s >= _MIN_REST_S and \
                        planes.robust_spread(writing @ up) > planes.robust_spread(writing @ wall):
                    candidates["wall"] = wall
                contrast = {name: planes.rest_contrast(pts @ v, resting, ~resting)
                            for name, v in candidates.items()}
                best = max(contrast, key=contrast.get)  # a tie keeps the fit
                if best == "up":  # a desk's pen-up side is up: no vote on it
                    return replace(s, plane_normal=up, plane_point_m=point)
                normal = candidates[best]
            # the pen-up side is where the hand leaves the writing layer: the approach,
            # the hand waiting above the paper, the pen lifts
            off_layer = self._excursions(s.trajectory.t_s, pos, pos @ normal - point @ normal)
            normal = planes.orient_to_pen_up(normal, off_layer[np.isfinite(off_layer)])
            return replace(s, plane_normal=normal, plane_point_m=point)
        # live: per-sample plane from past samples only. Until the first fit: a level desk
        # through the first known position (the hand waiting on it); refits come quickly
        # while little has been seen (after a quarter of the time so far, at least
        # _LIVE_MIN_REFIT_S apart), then every live_refit_s. Level is up as the live
        # alignment in force puts it (before one, a level camera's y axis).
        t = s.trajectory.t_s
        normals = np.tile(planes.AXIS_NORMALS["y"], (t.size, 1))
        known = np.flatnonzero(np.all(np.isfinite(pos), axis=1))
        if known.size == 0:
            return s
        ups = s.diagnostics.get("live_up_kinect")
        points = np.repeat(pos[known[:1]], t.size, axis=0)
        boundary = t[known[0]] + _LIVE_FIRST_FIT_S
        previous = normals[0]  # the level desk assumed until the first fit
        pinned = False
        while boundary <= t[-1]:
            upto = int(np.searchsorted(t, boundary, side="right"))
            level = planes.AXIS_NORMALS["y"]
            if ups is not None and upto > 0 and np.any(ups[upto - 1] != 0.0):
                level = ups[upto - 1]
            if not pinned:  # still the level desk, now as the IMU sees level
                normals[upto:] = previous = level
            if _pins_plane(pos[:upto]):
                pinned = True
                normal, point, _ = planes.fit_plane(pos[:upto], inlier_m=cfg.inlier_m,
                                                    level=level, level_m=cfg.live_level_m)
                # the paper's pen-up side does not turn over between refits: a fit of
                # about the plane in force keeps its side (the vote can flip on a track
                # that the Kinect's slow error bends)
                if normal @ previous < -_LIVE_SAME_PLANE_COS:
                    normal = -normal
                previous = normal
                normals[upto:], points[upto:] = normal, point
            boundary += min(cfg.live_refit_s,
                            max(_LIVE_MIN_REFIT_S, 0.25 * (boundary - t[known[0]])))
        return replace(s, plane_normal=normals[-1], plane_point_m=points[-1],
                       diagnostics=s.with_diagnostics(plane_normals=normals, plane_points=points))
