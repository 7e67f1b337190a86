"""Estimate the IMU-earth -> Kinect rotation and the Kinect's latency from the data.

The IMU's velocity change in its earth frame (its linear acceleration integrated) and
the Kinect wrist track's velocity describe the same motion: v_k(t + L) = R v_e(t) within
a band that removes the integration drift, where R is a rotation (the unknown sensor
heading, and any Kinect tilt) and L the Kinect's delay. For each candidate L the best R
is Wahba's problem, solved in closed form by an SVD (Kabsch); L is the candidate whose
fit explains the most of the motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal as sps
from scipy.interpolate import CubicSpline

from handfuse_app.samples import KinectStream

# Analysis grid rate: plenty for hand motion, cheap for hour-long sessions.
_GRID_RATE_HZ = 50.0
# Least usable motion a fit is made from: 0.6 s (short trials with gaps).
_MIN_FIT_S = 0.6
_MIN_FIT_SAMPLES = int(_MIN_FIT_S * _GRID_RATE_HZ)
# The heading drifts by a fraction of a degree per second: its windows are analysed on a
# coarser grid (the band-passed velocities stay below its Nyquist frequency).
_HEADING_GRID_RATE_HZ = 10.0
# Tracked runs shorter than this give no usable second derivative.
_MIN_SEGMENT_S = 0.6
# Samples this close to a segment's ends are dropped (spline and filter end effects).
_EDGE_S = 0.3
_GAP_MARGIN_S = 0.1
# The rotation and latency are fitted on this much of a session (the heading drift over
# the rest is followed by heading_drift).
MAX_ANALYSIS_S = 900.0
# Weight of the 'level camera' prior (see _kabsch).
_LEVEL_PRIOR = 0.1
# The acceleration-level latency is used only when that fit explains this much.
_ACC_LAG_MIN_SCORE = 0.3


@dataclass(frozen=True)
class Alignment:
    rotation: np.ndarray  # (3, 3): kinect = rotation @ earth
    latency_s: float  # Kinect lags the IMU by this much
    score: float  # share of the motion explained, 0..1
    samples: int  # grid samples used
    latency_found: bool = True  # False: the accelerations did not agree; latency_s is 0
    # IMU over Kinect motion energy (RMS ratio) at the fitted lag: about 1 when both see the
    # same motion; near 0 when the Kinect's "motion" is only noise (a still start)
    energy_ratio: float = 1.0
    latency_score: float = 0.0  # share of the acceleration explained at latency_s
    # -1 / +1: latency_s is the lowest / highest lag tried (the best of the range, not a
    # minimum the motion pins down); 0 inside the range
    latency_edge: int = 0


def _time_span(t_s: np.ndarray, from_s: float, to_s: float) -> slice:
    """The samples of a sorted clock with from_s <= t_s <= to_s, as a slice: a boolean
    mask's copy of an hour's (n, 3) rows takes ~25 ms, a slice none."""
    return slice(int(np.searchsorted(t_s, from_s, side="left")),
                 int(np.searchsorted(t_s, to_s, side="right")))


def _kabsch(a_from: np.ndarray, a_to: np.ndarray, prior_weight: float = 0.0,
            energy: float | None = None) -> tuple[np.ndarray, float]:
    """Rotation R minimising sum |a_to - R a_from|^2, and trace(R H) (the fitted energy).

    prior_weight adds a pseudo-pair "earth up -> Kinect up" carrying that share of the
    data's energy (sqrt(sum |a_from|^2 sum |a_to|^2), energy where the caller has it): a
    level camera is the likely case, and planar desk writing barely excites the vertical
    axis.
    """
    h_data = a_from.T @ a_to  # sum of outer products from -> to
    if energy is None:
        energy = np.sqrt(np.sum(a_from ** 2) * np.sum(a_to ** 2))
    h = h_data + prior_weight * energy * np.outer([0.0, 0.0, 1.0], [0.0, 1.0, 0.0])
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rotation, float(np.trace(rotation @ h_data))


def _band(x: np.ndarray, low_hz: float, high_hz: float,
          rate_hz: float = _GRID_RATE_HZ) -> np.ndarray:
    """Zero-phase band-pass on the analysis grid."""
    sos = sps.butter(2, [low_hz / (0.5 * rate_hz), high_hz / (0.5 * rate_hz)],
                     btype="band", output="sos")
    return sps.sosfiltfilt(sos, x, axis=0, padlen=min(3 * 9, x.shape[0] - 1))


def kinect_motion(kinect: KinectStream, *, low_hz: float, high_hz: float, derivative: int,
                  t_end_s: float = np.inf, edge_s: float = _EDGE_S, differentiate: str = "spline",
                  rate_hz: float = _GRID_RATE_HZ) -> tuple[np.ndarray, np.ndarray]:
    """Band-passed wrist velocity (derivative 1) or acceleration (2) on a uniform grid:
    (t_s (m,), values (m, 3)), only where the Kinect tracked the wrist.

    One spline runs through all tracked frames, gaps included, so the band-pass sees one
    continuous signal like the IMU's does (filtering runs separately would give each its
    own edge transients); the samples near a gap or an end are then left out.

    differentiate "spline": the derivative of an interpolating cubic spline, then the
    band-pass; "linear": positions interpolated linearly, band-passed, then differenced.
    An interpolating spline overshoots between noisy frames and its end slopes swing
    wildly, which swamps slow motion (desk writing) and short fits; the band-pass alone
    does the smoothing in "linear".
    """
    from pipelines.stages.lowpass import _GAP_FRAMES

    use = kinect.tracked & (kinect.t_s <= t_end_s)
    # compress: the rows x[mask] gives, ~4x as fast for an (n, 3) array
    t_f, pos_f = kinect.t_s[use], kinect.pos_m.compress(use, axis=0)
    if t_f.size < 6 or t_f[-1] - t_f[0] < _MIN_SEGMENT_S:
        return np.empty(0), np.empty((0, 3))
    dt = 1.0 / rate_hz
    grid = np.arange(t_f[0], t_f[-1], dt)
    if differentiate == "spline":
        values = _band(CubicSpline(t_f, pos_f)(grid, derivative), low_hz, high_hz, rate_hz)
    else:
        pos_g = np.column_stack([np.interp(grid, t_f, pos_f[:, i] - pos_f[0, i])
                                 for i in range(3)])
        values = _band(pos_g, low_hz, high_hz, rate_hz)
        for _ in range(derivative):
            values = np.gradient(values, dt, axis=0)
    margin_s = edge_s
    # near a gap the spline's bridge is smooth; a short margin keeps short trials usable
    gap_margin_s = _GAP_MARGIN_S
    period_s = float(np.median(np.diff(kinect.t_s)))
    steps = np.diff(t_f)
    gaps = np.flatnonzero(steps > _GAP_FRAMES * period_s)
    keep = (grid > t_f[0] + margin_s) & (grid < t_f[-1] - margin_s)
    for g in gaps:
        keep &= (grid < t_f[g] - gap_margin_s) | (grid > t_f[g + 1] + gap_margin_s)
    return grid[keep], values.compress(keep, axis=0)


def _imu_motion(t_imu_s, acc_earth_mps2, low_hz, high_hz):
    """The IMU's earth-frame acceleration on the analysis grid and its velocity change,
    band-passed like the Kinect's velocity: (grid_s, acc (m, 3), vel (m, 3))."""
    step_s = 1.0 / _GRID_RATE_HZ
    grid = np.arange(t_imu_s[0], t_imu_s[-1], step_s)
    acc_grid = np.column_stack([np.interp(grid, t_imu_s, acc_earth_mps2[:, i])
                                for i in range(3)])
    return grid, acc_grid, _band(np.cumsum(acc_grid, axis=0) * step_s, low_hz, high_hz)


def _scan(t_k, kinect_values, grid, imu_values, lags, rotation=None, prior=_LEVEL_PRIOR):
    """Fit score (share of the motion explained) per candidate lag, the rotations, and the
    IMU / Kinect RMS ratios."""
    scores = np.full(lags.size, -np.inf)
    rotations = [None] * lags.size
    ratios = np.full(lags.size, np.nan)
    imu_columns = [np.ascontiguousarray(imu_values[:, j]) for j in range(3)]  # once, not per lag
    # C order, as a masked copy of it would be: np.sum adds in memory order
    kinect_values = np.ascontiguousarray(kinect_values)
    for i, lag in enumerate(lags):
        t_e = t_k - lag  # IMU time matching each Kinect sample
        valid = (t_e >= grid[0]) & (t_e <= grid[-1])
        count = np.count_nonzero(valid)
        if count < _MIN_FIT_SAMPLES:
            continue
        a_e = np.column_stack([np.interp(t_e[valid], grid, column) for column in imu_columns])
        # the same rows as kinect_values[valid], without a boolean mask's slow row copy
        a_k = kinect_values if count == valid.size else \
            np.take(kinect_values, np.flatnonzero(valid), axis=0)
        energy_e, energy_k = np.sum(a_e ** 2), np.sum(a_k ** 2)
        norm = np.sqrt(energy_e * energy_k)
        if norm <= 0:
            continue
        if rotation is None:
            rotations[i], fitted = _kabsch(a_e, a_k, prior, energy=norm)
        else:
            rotations[i], fitted = rotation, float(np.sum(a_k * (a_e @ rotation.T)))
        scores[i] = fitted / norm
        ratios[i] = np.sqrt(energy_e / energy_k)
    return scores, rotations, ratios


def _best_lag(lags, scores) -> tuple[int, float]:
    best = int(np.argmax(scores))
    lag = float(lags[best])
    if 0 < best < lags.size - 1 and np.all(np.isfinite(scores[best - 1:best + 2])):
        y0, y1, y2 = scores[best - 1:best + 2]  # parabolic refinement between grid lags
        curvature = y0 - 2 * y1 + y2
        if curvature < 0:
            lag += 0.5 * (lags[1] - lags[0]) * (y0 - y2) / curvature
    return best, lag


def estimate(t_imu_s: np.ndarray, acc_earth_mps2: np.ndarray, kinect: KinectStream, *,
             lag_min_s: float, lag_max_s: float, low_hz: float = 0.3, high_hz: float = 2.5,
             t_end_s: float = np.inf, max_analysis_s: float = MAX_ANALYSIS_S,
             edge_s: float = _EDGE_S,
             differentiate: str = "spline", lag_low_hz: float | None = None,
             lag_high_hz: float | None = None, level_prior: float = _LEVEL_PRIOR
             ) -> Alignment | None:
    """Best rotation and latency using data up to t_end_s (None if there is too little).

    The rotation comes from velocities (the IMU's acceleration integrated once and
    band-passed like the Kinect's velocity; the band's low edge removes the integration
    drift). The latency is then found on accelerations with that rotation, where a
    delay shows sharply; if the accelerations are too noisy to agree, the latency is
    taken as zero (the velocity fit's lag is too broad to trust, and a wrong shift costs
    more than none).

    edge_s: how much of the track's ends is left out (spline end effects); short live fits
    use less. differentiate: see kinect_motion. lag_low_hz / lag_high_hz: the band of the
    acceleration-level latency fit (default twice the velocity band). level_prior: weight
    of the level-camera prior (see _kabsch).
    """
    t_k, vel_k = kinect_motion(kinect, low_hz=low_hz, high_hz=high_hz, derivative=1,
                               t_end_s=t_end_s, edge_s=edge_s, differentiate=differentiate)
    if t_k.size < _MIN_FIT_SAMPLES:
        return None
    if t_k[-1] - t_k[0] > max_analysis_s:  # long sessions: the first stretch is plenty
        keep = t_k <= t_k[0] + max_analysis_s
        t_k, vel_k = t_k[keep], vel_k[keep]
    upto = _time_span(t_imu_s, -np.inf, min(t_end_s, t_k[-1] + lag_max_s + 1.0))
    if upto.stop - upto.start < 4:
        return None
    grid, acc_grid, vel_e = _imu_motion(t_imu_s[upto], acc_earth_mps2[upto], low_hz, high_hz)
    step_s = 1.0 / _GRID_RATE_HZ
    lags = np.arange(lag_min_s, lag_max_s + 0.5 * step_s, step_s)
    scores, rotations, ratios = _scan(t_k, vel_k, grid, vel_e, lags, prior=level_prior)
    if not np.any(np.isfinite(scores)):
        return None
    best, _ = _best_lag(lags, scores)
    rotation, score = rotations[best], float(scores[best])
    # latency refined on accelerations, rotation fixed
    acc_low_hz = 2 * low_hz if lag_low_hz is None else lag_low_hz
    acc_high_hz = 2 * high_hz if lag_high_hz is None else lag_high_hz
    t_a, acc_k = kinect_motion(kinect, low_hz=acc_low_hz, high_hz=acc_high_hz, derivative=2,
                               t_end_s=min(t_end_s, t_k[-1]), edge_s=edge_s,
                               differentiate=differentiate)
    lag, found, lag_score, edge = 0.0, False, 0.0, 0
    if t_a.size >= _MIN_FIT_SAMPLES:
        acc_scores, _, _ = _scan(t_a, acc_k, grid, _band(acc_grid, acc_low_hz, acc_high_hz), lags,
                              rotation)
        if np.any(np.isfinite(acc_scores)) and np.max(acc_scores) >= _ACC_LAG_MIN_SCORE:
            best_acc, lag = _best_lag(lags, acc_scores)
            found, lag_score = True, float(np.max(acc_scores))
            edge = -1 if best_acc == 0 else (1 if best_acc == lags.size - 1 else 0)
    return Alignment(rotation, float(lag), score, int(t_k.size), found, float(ratios[best]),
                     lag_score, edge)


def heading_drift(t_imu_s: np.ndarray, acc_earth_mps2: np.ndarray, kinect: KinectStream, *,
                  rotation: np.ndarray, latency_s: float, window_s: float | None, low_hz: float,
                  high_hz: float, differentiate: str = "spline", t_start_s: float = -np.inf,
                  t_end_s: float = np.inf, edge_s: float = _EDGE_S, min_score: float = 0.5
                  ) -> tuple[np.ndarray, np.ndarray]:
    """How far the IMU's earth frame has turned about its vertical since `rotation` was
    fitted: (window centres_s (k,), heading_rad (k,)), one per half-overlapping window of
    window_s between t_start_s and t_end_s, so that kinect = rotation @ Rz(heading) @ earth.

    Without a magnetometer nothing holds the heading: a gyro bias of 0.01 deg/s left over
    from the still start turns it by 18 degrees in half an hour. Per window the best
    turn about the vertical has a closed form (the velocities' 2-D cross-covariance);
    windows whose turned fit explains less than min_score of the motion are left out.
    window_s None: one window over all the data in the span.
    """
    from pipelines.kernels import integrated_velocity

    rate_hz = _HEADING_GRID_RATE_HZ
    min_samples = int(_MIN_FIT_S * rate_hz)
    t_k, vel_k = kinect_motion(kinect, low_hz=low_hz, high_hz=high_hz, derivative=1,
                               t_end_s=t_end_s, edge_s=edge_s, differentiate=differentiate,
                               rate_hz=rate_hz)
    keep = t_k >= t_start_s
    t_k, vel_k = t_k[keep], vel_k[keep]
    empty = (np.empty(0), np.empty(0))
    if t_k.size < min_samples:
        return empty
    upto = _time_span(t_imu_s, t_k[0] - latency_s - 1.0, min(t_end_s, t_k[-1] + 1.0))
    if upto.stop - upto.start < 4:
        return empty
    t_imu, acc_e = t_imu_s[upto], acc_earth_mps2[upto]
    # integrated at the IMU's own rate, then sampled: velocity is smooth enough for a
    # coarse grid, acceleration is not
    vel_imu = integrated_velocity(np.ascontiguousarray(t_imu), acc_e)
    grid = np.arange(t_imu[0], t_imu[-1], 1.0 / rate_hz)
    vel_e = _band(np.column_stack([np.interp(grid, t_imu, vel_imu[i]) for i in range(3)]),
                  low_hz, high_hz, rate_hz)
    t_e = t_k - latency_s
    valid = (t_e >= grid[0]) & (t_e <= grid[-1])
    t_k, vel_k, t_e = t_k[valid], vel_k[valid], t_e[valid]
    a = np.column_stack([np.interp(t_e, grid, vel_e[:, j]) for j in range(3)])  # earth
    b = vel_k @ rotation  # the Kinect's velocity brought back to the earth frame
    # per sample terms of sum b . Rz(h) a = cos h * sum(cc) + sin h * sum(cs) + sum(zz)
    terms = np.column_stack([b[:, 0] * a[:, 0] + b[:, 1] * a[:, 1],
                             b[:, 1] * a[:, 0] - b[:, 0] * a[:, 1], b[:, 2] * a[:, 2],
                             np.sum(a * a, axis=1), np.sum(b * b, axis=1)])
    running = np.vstack([np.zeros(5), np.cumsum(terms, axis=0)])
    if window_s is None:
        window_s = t_k[-1] - t_k[0] + 1e-9
    starts = np.arange(t_k[0], t_k[-1] - window_s + 1e-6, window_s / 2)
    lo = np.searchsorted(t_k, starts)
    hi = np.searchsorted(t_k, starts + window_s)
    sums = running[hi] - running[lo]
    heading = np.arctan2(sums[:, 1], sums[:, 0])
    explained = np.hypot(sums[:, 0], sums[:, 1]) + sums[:, 2]
    norm = np.sqrt(np.maximum(sums[:, 3] * sums[:, 4], 1e-300))
    good = (hi - lo >= min_samples) & (explained / norm >= min_score)
    return (starts + window_s / 2)[good], np.unwrap(heading[good])


def about_vertical(heading_rad: float) -> np.ndarray:
    """Rz(heading): the turn about the IMU earth frame's vertical."""
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def to_kinect_turning(acc_earth_mps2: np.ndarray, t_s: np.ndarray, rotation: np.ndarray,
                      centres_s: np.ndarray, heading_rad: np.ndarray,
                      step_s: float = 2.0) -> np.ndarray:
    """rotation @ Rz(heading(t)) @ a per sample, the heading interpolated between window
    centres and held for step_s at a time (it turns by a fraction of a degree per second:
    one 3x3 product per step is as good as one per sample, and far cheaper)."""
    acc = np.ascontiguousarray(acc_earth_mps2)
    out = np.empty_like(acc)
    bounds = np.searchsorted(t_s, np.arange(t_s[0], t_s[-1] + step_s, step_s))
    bounds = np.append(np.unique(bounds), t_s.size)
    lows, highs = bounds[:-1], bounds[1:]
    lows, highs = lows[highs > lows], highs[highs > lows]
    headings = np.interp(0.5 * (t_s[lows] + t_s[highs - 1]), centres_s, heading_rad)
    # transposed views, as turned.T was per step: numpy picks its product by the layout
    turned_t = np.array([rotation @ about_vertical(float(h)) for h in headings]
                        ).transpose(0, 2, 1)
    # runs of steps of one length as one stacked product: numpy makes the same 2-D product
    # per step, without a Python-level call for each of an hour's 1800 steps
    lengths = highs - lows
    run_starts = np.flatnonzero(np.diff(lengths, prepend=-1) != 0)
    for first, last in zip(run_starts, np.append(run_starts[1:], lengths.size)):
        length, lo, hi = int(lengths[first]), int(lows[first]), int(highs[last - 1])
        np.matmul(acc[lo:hi].reshape(-1, length, 3), turned_t[first:last],
                  out=out[lo:hi].reshape(-1, length, 3))
    return out
