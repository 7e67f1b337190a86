"""Pen-down / pen-up from the height above the writing plane, with hysteresis.

Offline the height is also read against the recording itself: the thresholds grow with the
spread of the writing layer and with the split between writing and resting heights, slow drift
of the fused height is removed (not in the air, where the strokes themselves swing in depth),
the resting hand before the first and after the last movement is pen-up, and each pen-up is
widened to where the hand stops (a pen leaves and meets the paper when the hand is slowest,
while the height is still too small to tell; in air drawing the arm raise and drop end and
start there). Live output uses the plain hysteresis: the other rules look ahead. In both the
pen lifts across a stall of the IMU stream, where no position is known.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from handfuse_app.rows import norms
from pipelines import limits, planes
from pipelines.engine import param, stage
from pipelines.signals import Signals


def hysteresis(height_m: np.ndarray, *, down_m: float, up_m: float) -> np.ndarray:
    """True (pen down) from when height drops below down_m until it rises above up_m;
    a start between the two is pen up."""
    from pipelines.kernels import hysteresis as kernel

    return kernel(np.ascontiguousarray(height_m, dtype=float), down_m, up_m)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of runs of True."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


def _run_bounds(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def _fill(n: int, starts: np.ndarray, stops: np.ndarray) -> np.ndarray:
    """Union of the [start, stop) intervals as a mask (they may overlap)."""
    count = np.bincount(starts, minlength=n + 1) - np.bincount(stops, minlength=n + 1)
    return np.cumsum(count[:n]) > 0


def clean_runs(pen: np.ndarray, t_s: np.ndarray, *, min_gap_s: float,
               min_stroke_s: float) -> np.ndarray:
    """Close pen-up gaps shorter than min_gap_s, then drop strokes shorter than min_stroke_s."""
    n = pen.size
    starts, stops = _run_bounds(~pen)
    inner = (starts > 0) & (stops < n)
    short = inner & (t_s[np.maximum(stops - 1, 0)] - t_s[np.minimum(starts, n - 1)] < min_gap_s)
    out = pen | _fill(n, starts[short], stops[short]) if short.any() else pen.copy()
    starts, stops = _run_bounds(out)
    short = t_s[np.maximum(stops - 1, 0)] - t_s[np.minimum(starts, n - 1)] < min_stroke_s
    return out & ~_fill(n, starts[short], stops[short]) if short.any() else out


def two_cluster_split(values: np.ndarray, *, bins: int = 256) -> float:
    """The value that best splits values into two groups (Otsu: largest between-group
    variance); nan when there are too few finite values."""
    values = values[np.isfinite(values)]
    if values.size < 2 or values.min() == values.max():
        return float("nan")
    hist, edges = np.histogram(values, bins=bins)
    centres = (edges[:-1] + edges[1:]) / 2.0
    w_low = np.cumsum(hist).astype(float)
    w_high = w_low[-1] - w_low
    s_low = np.cumsum(hist * centres)
    mean_low = s_low / np.maximum(w_low, 1.0)
    mean_high = (s_low[-1] - s_low) / np.maximum(w_high, 1.0)
    between = w_low * w_high * (mean_low - mean_high) ** 2
    return float(edges[np.argmax(between) + 1])


def sampled_speed_mps(t_s: np.ndarray, pos_m: np.ndarray, smooth_s: float, *,
                      max_samples: int = 50_000) -> tuple[np.ndarray, np.ndarray]:
    """(indices, speeds) of the hand's speed over smooth_s (as _speed) at an even subsample
    of at most ~max_samples (an hour holds 720k; a speed distribution needs no more)."""
    n = t_s.size
    if n < 4:
        return np.zeros(0, dtype=int), np.zeros(0)
    dt_s = sample_step_s(t_s)
    lag = min(max(1, int(round(smooth_s / (2.0 * dt_s)))), max(1, (n - 1) // 2))
    idx = np.arange(lag, n - lag, max(1, n // max_samples))
    d = pos_m[idx + lag] - pos_m[idx - lag]
    speed = np.sqrt(np.einsum("ij,ij->i", d, d)) / (2.0 * lag * dt_s)
    speed[~np.isfinite(speed)] = np.inf
    return idx, speed


def fast_speed_mps(speed_mps: np.ndarray) -> float:
    """The hand's fast speed: the 95th percentile of the known (finite) speeds, 0 for none
    (an arm drawing in the air reaches 2-3 m/s, handwriting about 0.25 m/s)."""
    known = speed_mps[np.isfinite(speed_mps)]
    return float(np.percentile(known, 95)) if known.size else 0.0


def masked_running_mean(values: np.ndarray, mask: np.ndarray, width: int) -> np.ndarray:
    """Centred running mean of values[mask] over width samples, interpolated where a window
    holds none of them."""
    weight = ndimage.uniform_filter1d(mask.astype(float), width, mode="nearest")
    total = ndimage.uniform_filter1d(np.where(mask, values, 0.0), width, mode="nearest")
    ok = weight > 1e-6
    if not ok.any():
        return np.zeros_like(values)
    out = np.empty_like(values)
    out[ok] = total[ok] / weight[ok]
    if not ok.all():
        idx = np.arange(values.size)
        out[~ok] = np.interp(idx[~ok], idx[ok], out[ok])
    return out


def _first_stop(outward: np.ndarray, dip_share: float, phase_factor: float) -> np.ndarray:
    """Per row (speeds from an edge outward): the first local minimum past the edge that is
    at most dip_share of the fastest speed before it, or the slowest sample when there is
    none, or the edge itself (0) when that is the row's last sample, the end of the reach
    (inf marks samples out of reach). A slow phase that goes on past that minimum (speed below
    phase_factor times it) counts as one stop at its slowest sample."""
    mid = outward[:, 1:-1]
    fastest = np.maximum.accumulate(outward, axis=1)[:, 1:-1]
    minimum = (mid <= outward[:, :-2]) & (mid < outward[:, 2:]) & (mid <= dip_share * fastest)
    found = minimum.any(axis=1)
    first = np.argmax(minimum, axis=1) + 1
    rows = np.arange(outward.shape[0])
    cols = np.arange(outward.shape[1])
    # the slow phase ends where the speed first climbs past phase_factor times the stop's
    ends = (cols > first[:, None]) & (outward >= outward[rows, first][:, None] * phase_factor)
    phase_end = np.where(ends.any(axis=1), np.argmax(ends, axis=1), outward.shape[1])
    in_phase = (cols >= first[:, None]) & (cols < phase_end[:, None])
    slowest = np.argmin(np.where(in_phase, outward, np.inf), axis=1)
    # a speed still falling at the end of the reach is no stop: the hand stops farther on,
    # mostly at a corner of the shape with the pen on the paper (moved there, the edges
    # of simulated rectangles, triangles and stars took 1 s of a side off the page)
    fallback = np.argmin(outward, axis=1)
    fallback[fallback == outward.shape[1] - 1] = 0
    return np.where(found, slowest, fallback)


def widen_to_stops(pen: np.ndarray, t_s: np.ndarray, speed_mps: np.ndarray, *,
                   max_s: float, max_share: float = 1.0, dip_share: float = 0.5,
                   phase_factor: float = 1.5, stay: np.ndarray | None = None,
                   last_rest: int | None = None) -> np.ndarray:
    """Move each pen-up edge outward to where the hand next slows down to a stop, at most
    max_s away (the hand slows to put the pen on the paper and to lift it off; the first
    such dip, not the slowest moment, since a corner of the shape can be slower still; a
    stop is a speed minimum at most dip_share of the fastest speed between it and the
    edge; a slow phase going on past it, below phase_factor times its speed, is one stop at
    its slowest), taking at most max_share of the pen-down run on that side (no stroke is
    swallowed whole). An edge whose speed still falls at max_s, with no stop before,
    stays, and so does an edge at a sample where stay is True (the hand already stopped
    there). A run that goes on into the hand's final rest (from sample last_rest) is
    no stroke kept whole: the hand landing there, as a page drawn mid-session ends."""
    n = pen.size
    starts, ends = _run_bounds(~pen)  # pen-up runs [start, end)
    if n < 3 or starts.size == 0 or max_s <= 0:
        return pen
    dt_s = sample_step_s(t_s)
    width = max(2, int(round(max_s / dt_s)))
    # every ~10 ms is fine enough for a stop, and halves the work at 200 Hz
    step = max(1, int(round(0.01 / dt_s)))
    reach = np.arange(0, width + 1, step)
    padded = np.concatenate([np.full(width, np.inf), speed_mps, np.full(width, np.inf)])
    # pen-down runs before each start and after each end
    down_before = starts - np.concatenate([[0], ends[:-1]])
    down_after = np.concatenate([starts[1:], [n]]) - ends
    if last_rest is not None:
        down_after = np.where(np.concatenate([starts[1:], [n]]) == last_rest, n, down_after)
    new_starts, new_ends = starts.copy(), ends.copy()
    # in blocks of edges: a flickering track has many, and each row is a window of speeds
    for lo in range(0, starts.size, 2048):
        part = slice(lo, lo + 2048)
        # speeds going back from each start and ahead from each run's last sample
        back = padded[(starts[part] + width)[:, None] - reach]
        back[reach > np.floor(max_share * down_before[part])[:, None]] = np.inf
        moved = reach[_first_stop(back, dip_share, phase_factor)]
        new_starts[part] -= moved if stay is None else np.where(stay[starts[part]], 0, moved)
        ahead = padded[(ends[part] - 1 + width)[:, None] + reach]
        ahead[reach > np.floor(max_share * down_after[part])[:, None]] = np.inf
        moved = reach[_first_stop(ahead, dip_share, phase_factor)]
        new_ends[part] += moved if stay is None else np.where(stay[ends[part] - 1], 0, moved)
    return pen & ~_fill(n, new_starts, new_ends)


def track_speed_mps(pos_m: np.ndarray, dt_s: float, smooth_s: float) -> np.ndarray:
    """Speed (m/s) over smooth_s: the distance between the positions half of it before and
    after each sample (one pass; noise shorter than that averages out); inf where unknown."""
    n = pos_m.shape[0]
    lag = min(max(1, int(round(smooth_s / (2.0 * dt_s)))), max(1, (n - 1) // 2))
    d = pos_m[2 * lag:] - pos_m[:-2 * lag]
    speed = np.empty(n)
    speed[lag:n - lag] = np.sqrt(np.einsum("ij,ij->i", d, d)) / (2.0 * lag * dt_s)
    speed[:lag], speed[n - lag:] = speed[lag], speed[n - lag - 1]
    speed[~np.isfinite(speed)] = np.inf
    return speed


# a movement lasts at least this long; shorter blips of speed are no movement
MIN_MOVEMENT_S = 0.15


def _sampled_finite(height_m: np.ndarray) -> np.ndarray:
    """The finite heights of at most ~50k evenly spread samples: plenty for a distribution
    (an hour holds 720k)."""
    sampled = height_m[::max(1, height_m.size // 50_000)]
    return sampled[np.isfinite(sampled)]


# the offline pen thresholds: at most this many times those of the writing layer as
# detrended (see Pen._offline)
_DETRENDED_MARGIN = 1.25

# no IMU sample for this long (a Bluetooth stall) lifts the pen: nothing is known there,
# and a stroke drawn across it is a straight line the hand never drew
IMU_GAP_S = 0.1


def lift_across_gaps(pen: np.ndarray, t_s: np.ndarray, gap_s: float = IMU_GAP_S):
    """pen with the first sample after each time gap longer than gap_s up (in place)."""
    if t_s.size > 1:
        pen[1:][np.diff(t_s) > gap_s] = False
    return pen


def resting_ends(speed_mps: np.ndarray, rest_speed_mps: float, *,
                 min_moving_samples: int = 1) -> np.ndarray:
    """The samples before the hand first moves faster than rest_speed_mps and after it
    last does (the hand waiting to write, or done). Only a movement lasting at least
    min_moving_samples counts: a blip (a Kinect glitch, a smoother settling at the start
    of the track) is no movement. An unknown speed (inf: the position not known yet, as
    live before the first Kinect frame) is no sign of motion."""
    starts, stops = _run_bounds(np.isfinite(speed_mps) & (speed_mps >= rest_speed_mps))
    if min_moving_samples > 1 and starts.size:
        # dips shorter than a movement join its parts (a stroke can start slowly), then
        # what is still shorter is dropped
        joined = np.flatnonzero(starts[1:] - stops[:-1] >= min_moving_samples)
        starts = starts[np.concatenate([[0], joined + 1])]
        stops = stops[np.concatenate([joined, [stops.size - 1]])]
        long_enough = stops - starts >= min_moving_samples
        starts, stops = starts[long_enough], stops[long_enough]
    rest = np.zeros(speed_mps.size, dtype=bool)
    if starts.size == 0:
        return ~rest
    rest[:starts[0]] = True
    rest[stops[-1]:] = True
    return rest


# a sweep's path against its reach: the lifts between words and lines of simulated words
# 1.02-1.1, a word's movement from stop to stop 3-5
_SWEEP_PATH_FACTOR = 1.5


def swept_lifts(height_m: np.ndarray, pos_m: np.ndarray, speed_mps: np.ndarray, *,
                down_m: float, rest_speed_mps: float, sweep_m: float) -> np.ndarray:
    """The samples higher than down_m within a sweep: a movement between two stops (slower
    than rest_speed_mps) that ends at least sweep_m from where it started, nearly straight
    (its path at most _SWEEP_PATH_FACTOR times that). A pen carried to the next word or
    line goes there in one straight move, stop to stop, while writing turns back within
    centimetres (a word's movement: a path 3-5 times its reach); there the hysteresis
    band's upper threshold is not waited for."""
    n = height_m.size
    starts, stops = _run_bounds(np.isfinite(speed_mps) & (speed_mps >= rest_speed_mps))
    if sweep_m <= 0 or starts.size == 0:
        return np.zeros(n, dtype=bool)
    reach_m = norms(pos_m[stops - 1] - pos_m[starts])
    # the path from the first sample to each one: a movement's path is a difference of two
    # (an hour holds thousands of movements)
    path_to_m = np.concatenate([[0.0], np.nancumsum(norms(np.diff(pos_m, axis=0)))])
    path_m = path_to_m[stops - 1] - path_to_m[starts]
    swept = (reach_m >= sweep_m) & (path_m <= _SWEEP_PATH_FACTOR * reach_m)
    return _fill(n, starts[swept], stops[swept]) & (height_m > down_m)


def sample_step_s(t_s: np.ndarray) -> float:
    """Median sample spacing, from at most ~20k neighbouring pairs."""
    k = max(1, t_s.size // 20_000)
    return float(np.median(t_s[1::k] - t_s[:-1:k]))


@stage("pen")
class Pen:
    """Pen state from height above the plane: down below down_m, up above up_m (offline
    with the thresholds, drift, rest and stop rules of the module docstring)."""

    @dataclass(frozen=True)
    class Settings:
        # a pen a metre off the paper is no pen: everything would be ink
        down_m: float = param(0.008, "pen goes down when closer than this to the plane",
                              above=0, at_most=1.0)
        up_m: float = param(0.010, "pen goes up when farther than this from the plane",
                            at_most=1.0)
        surface_window_s: float = param(0.0, "the surface height is tracked as a low "
                                        "percentile over this window (slow drift); 0 = off "
                                        "(on simulated words it cost pen-down F1)", at_least=0,
                                        at_most=limits.WINDOW_S)
        surface_percentile: float = param(20.0, "percentile of heights taken as the surface",
                                          at_least=0, at_most=100)
        min_gap_s: float = param(0.08, "shorter pen-ups are closed", at_least=0)
        min_stroke_s: float = param(0.08, "shorter strokes are dropped", at_least=0)
        spread_factor: float = param(1.0, "thresholds grow to this many times the robust "
                                     "spread of the writing layer (air writing is not flat)",
                                     at_least=0)
        split_share: float = param(0.75, "offline: down_m grows to this share of the height "
                                   "that splits the recording into a writing and a resting "
                                   "group (air drawing: the arm rests far from the plane); "
                                   "0 = off")
        split_min_speed_mps: float = param(1.0, "offline: the split sets the pen threshold "
                                           "only when the hand's 95th-percentile speed is "
                                           "at least this (an arm drawing in the air, 2-3 "
                                           "m/s); slower (handwriting on a desk, about "
                                           "0.25 m/s) it only finds the layer whose drift is "
                                           "removed: a hand resting far away must not hide "
                                           "the pen lifts", at_least=0)
        detrend_window_s: float = param(3.0, "offline: the mean pen-down height over this "
                                        "window is taken as the surface (removes slow drift "
                                        "of the fused height); 0 = off", at_least=0)
        # stops are looked for every 10 ms: a shorter reach holds too few to find one in
        # (0.015 s was a traceback), and 1e6 s a search without end
        stop_window_s: float = param(1.0, "offline: pen-up edges move out to where the hand "
                                     "next stops, at most this far; 0 = off", at_least=0.05,
                                     at_most=limits.WINDOW_S, zero_is_off=True)
        stop_max_share: float = param(0.4, "offline: widening takes at most this share of "
                                      "the stroke on either side (at most 0.5: every "
                                      "stroke keeps a part)", at_least=0, at_most=0.5)
        stop_dip_share: float = param(0.6, "offline: a stop is a speed minimum at most this "
                                      "share of the fastest speed between it and the edge "
                                      "(smaller wiggles are passed over; an arm's raise can "
                                      "flow into the first stroke, slowing to only 55 %)",
                                      above=0, at_most=1)
        stop_phase_factor: float = param(1.5, "offline: a slow phase that goes on past the "
                                         "stop (speed below this many times the stop's) "
                                         "counts as one stop at its slowest moment", at_least=1)
        rest_speed_mps: float = param(0.03, "offline: the hand slower than this from the "
                                      "start until it first moves (and after it last "
                                      "moves) is waiting, pen up (a hover can be "
                                      "estimated too low); 0 = off", at_least=0)
        rest_share: float = param(0.1, "offline: the resting hand is also what is slower "
                                  "than this share of the session's fast (95th "
                                  "percentile) speed (an arm hanging after air drawing "
                                  "still sways at 0.1-0.3 m/s); 0 = off", at_least=0)
        sweep_m: float = param(0.10, "offline: in a movement from stop to stop that ends "
                               "this far from its start (a pen carried to the next line) "
                               "the pen is up wherever higher than down_m; 0 = off",
                               at_least=0)
        speed_smooth_s: float = param(0.05, "speed is averaged over this long before its "
                                      "minima are looked for", at_least=0)
        min_movement_s: float = param(MIN_MOVEMENT_S, "offline: the resting hand ends only where it "
                                      "moves this long (a blip, such as a Kinect glitch, "
                                      "or a smoother settling at the start of a live "
                                      "page, is no movement)", at_least=0)

        def validate(self):
            if not self.down_m <= self.up_m:
                return "up_m", "need 0 < down_m <= up_m"
            if not 0 <= self.split_share < 1:
                return "split_share", "must be >= 0 and < 1"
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

    def _thresholds(self, height_m: np.ndarray) -> tuple[float, float, float]:
        """Offline thresholds from the recording's own height distribution: (down_m from
        the layer's spread, the same from the split between writing and resting heights,
        up_m / down_m)."""
        cfg = self.settings
        ratio = cfg.up_m / cfg.down_m
        finite = _sampled_finite(height_m)
        if finite.size == 0:
            return cfg.down_m, cfg.down_m, ratio
        down_m = self._layer_down_m(finite)
        split_m = two_cluster_split(finite) if cfg.split_share > 0 else float("nan")
        split_down_m = max(down_m, cfg.split_share * split_m) if np.isfinite(split_m) else down_m
        return down_m, split_down_m, ratio

    def _layer_down_m(self, finite_m: np.ndarray) -> float:
        """down_m from the spread of the writing layer in the finite heights finite_m
        (_sampled_finite); cfg.down_m where there are none."""
        cfg = self.settings
        if finite_m.size == 0:
            return cfg.down_m
        layer = finite_m[np.abs(finite_m) < 5 * cfg.up_m + 3 * np.median(np.abs(finite_m))]
        return max(cfg.down_m, cfg.spread_factor * planes.robust_spread(layer))

    def _offline(self, t_s: np.ndarray, pos_m: np.ndarray, height_m: np.ndarray,
                 imu_still: np.ndarray | None = None) -> np.ndarray:
        cfg = self.settings
        dt_s = sample_step_s(t_s) if t_s.size > 1 else 1.0
        speed = track_speed_mps(pos_m, dt_s, cfg.speed_smooth_s) if t_s.size > 3 else None
        # a percentile needs no more than ~50k samples (an hour holds 720k)
        fast_mps = 0.0 if speed is None else \
            fast_speed_mps(speed[::max(1, speed.size // 50_000)])
        down_m, split_down_m, ratio = self._thresholds(height_m)
        # the split finds the writing layer however thick it is (air drawing, a tilted
        # plane); on a desk the pen lifts lie below a split with a hand resting far away,
        # so there it only finds the layer the drift is measured on
        air = fast_mps >= cfg.split_min_speed_mps
        pen = hysteresis(height_m, down_m=split_down_m, up_m=split_down_m * ratio)
        if air:
            down_m = split_down_m
        # in the air the strokes' own depth swings (tens of cm within a second) are no
        # drift, and at the ends of a short session the running mean would carry them onto
        # the resting hand; the fused drift is far below the split there anyway
        if cfg.detrend_window_s > 0 and pen.any() and not air:
            # the surface moves slowly: estimate it at ~20 Hz
            step = max(1, int(0.05 / dt_s))
            width = max(3, int(round(cfg.detrend_window_s / (dt_s * step))))
            coarse = np.arange(0, height_m.size, step)
            h = height_m[coarse]
            ok = pen[coarse] & np.isfinite(h)
            surface_m = masked_running_mean(np.where(ok, h, 0.0), ok, width)
            # held between coarse samples: the steps are far below the thresholds
            height_m = height_m - np.repeat(surface_m, step)[:height_m.size]
            # the thresholds follow the layer as detrended: its spread before was mostly
            # the drift just taken out, and a lift no higher than that drift stayed ink.
            # With a margin for the drift's bumps a 3-s mean cannot follow, and never
            # above the thresholds before (simulated words seeds 0-79 and triangles,
            # stars, rectangles seeds 0-39: 3 lifts drawn and 6 strokes broken, against
            # 13 and 6 before; the detrended spread alone: none and 11; 1.25 times it
            # unbounded: 4 and 2, but 3-s live pages lost their first strokes, page F1
            # 0.86 -> 0.64 over words seeds 0-5)
            down_m = min(down_m,
                         _DETRENDED_MARGIN * self._layer_down_m(_sampled_finite(height_m)))
        pen = hysteresis(height_m, down_m=down_m, up_m=down_m * ratio)
        if speed is not None:
            rest_mps = max(cfg.rest_speed_mps, cfg.rest_share * fast_mps)
            movement = max(1, int(round(cfg.min_movement_s / dt_s)))
            resting = np.zeros(pen.size, dtype=bool)
            if rest_mps > 0:
                resting |= resting_ends(speed, rest_mps, min_moving_samples=movement)
                pen = pen & ~swept_lifts(height_m, pos_m, speed, down_m=down_m,
                                         rest_speed_mps=rest_mps, sweep_m=cfg.sweep_m)
            if imu_still is not None and rest_mps > 0:
                # the IMU still before the hand first moves and after it last does
                resting |= resting_ends((~imu_still).astype(float), 0.5,
                                        min_moving_samples=movement)
            pen = pen & ~resting
            # a lift whose height edge finds the hand already stopped, between its
            # movements, leaves the paper there: widened, it went back to the stroke's
            # slow point before (air words seed 22 lost 0.5 s of its last word)
            stopped = (speed < rest_mps) & ~resting if rest_mps > 0 else None
            # where the final rest begins: a run ending there is the hand landing (a page
            # drawn mid-session), no stroke the widening keeps part of
            last_rest = int(np.flatnonzero(~resting)[-1]) + 1 if resting[-1] and not \
                resting.all() else None
            pen = widen_to_stops(pen, t_s, speed, max_s=cfg.stop_window_s,
                                 max_share=cfg.stop_max_share, dip_share=cfg.stop_dip_share,
                                 phase_factor=cfg.stop_phase_factor, stay=stopped,
                                 last_rest=last_rest)
        return clean_runs(pen, t_s, min_gap_s=cfg.min_gap_s, min_stroke_s=cfg.min_stroke_s)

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
        # where the track is held or bridged the wrist is not known: far off the paper (and
        # out of the height statistics)
        guessed = s.diagnostics.get("position_guessed")
        known = np.where(guessed, np.inf, height) if guessed is not None and guessed.any() \
            else height
        if s.causal:  # every other rule looks ahead
            pen = hysteresis(known, down_m=cfg.down_m, up_m=cfg.up_m)
        else:
            pen = self._offline(traj.t_s, traj.pos_m, known, s.diagnostics.get("imu_still"))
        lift_across_gaps(pen, traj.t_s)
        extra = dict(traj.extra)
        extra["height_m"] = height
        return replace(s, trajectory=replace(traj, pen=pen, extra=extra))
