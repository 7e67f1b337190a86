"""Where the offline smoother cannot trust what it has: the IMU alone far from any Kinect
frame (a recording that starts or ends without the Kinect, a long gap), and a Kinect joint
that jumped away and came back."""

from __future__ import annotations

import numpy as np

from handfuse_app.rows import norms


def bound_imu_only(t_s, position_m, var_m2, *, reach_s: float,
                   max_gap_s: float) -> np.ndarray:
    """Offline, in place: where the smoother has the IMU alone, it carries position_m (n, 3)
    at most reach_s from the nearest Kinect measurement when nothing anchors the far side:
    before the first and after the last measurement the track is then held, and in a gap
    longer than max_gap_s a straight line joins the points reach_s into it from either
    side. The IMU alone drifts off: in simulated words (python -m bench accuracy) a 5-s
    loss at the end came out 3.3 x the error of holding the last frame, a 20-s gap 3.7 x.
    Without any measurement the track is the IMU's alone and is left as it is.

    Returns the samples held or bridged (n,) bool: where the wrist went is not known there.
    """
    guessed = np.zeros(t_s.size, dtype=bool)
    measured = np.flatnonzero(np.isfinite(var_m2[:, 0]))
    if measured.size == 0 or not np.isfinite(reach_s):
        return guessed
    t_measured = t_s[measured]
    first = int(np.searchsorted(t_s, t_measured[0] - reach_s, side="left"))
    last = int(np.searchsorted(t_s, t_measured[-1] + reach_s, side="right")) - 1
    position_m[:first] = position_m[first]
    position_m[last + 1:] = position_m[last]
    guessed[:first] = guessed[last + 1:] = True
    for gap in np.flatnonzero(np.diff(t_measured) > max(max_gap_s, 2 * reach_s)):
        a = int(np.searchsorted(t_s, t_measured[gap] + reach_s, side="right")) - 1
        b = int(np.searchsorted(t_s, t_measured[gap + 1] - reach_s, side="left"))
        share = (t_s[a:b + 1] - t_s[a]) / (t_s[b] - t_s[a])
        position_m[a:b + 1] = position_m[a] + share[:, None] * (position_m[b] - position_m[a])
        guessed[a + 1:b] = True
    return guessed


# Kinect frames this close in time are neighbours (30 Hz: 33 ms; UTD-MHAD: 50 ms)
_NEIGHBOUR_FRAMES_S = 0.1
# a step counts as a jump only beyond this many standard deviations of the frames' noise
_JUMP_SIGMAS = 8.0
# ... and a joint away for less than this is left to the filter's gate: a few frames out of
# place, as the uneven frame times of fast motion in UTD-MHAD give (three frames over
# 0.15 s in a8_s1_t3 cut a stroke of its X when left out)
_JUMP_MIN_S = 0.25


def jumped_away_and_back(t_s, pos_m, var_m2, track_m, lead_s=None, *, min_step_m: float,
                         max_s: float) -> np.ndarray:
    """Offline: the measurement samples (n,) bool of stretches where the Kinect joint
    jumped away and came back. A jump is a step between neighbouring frames at least
    min_step_m (and _JUMP_SIGMAS of their noise) beyond what the smoothed track track_m
    moved, which the IMU drives; the next such step that undoes it within max_s closes
    the stretch. The smoother gives in to a lasting jump within a few tenths of a second
    (a simulated 13-cm jump for 1 s: 12 cm off), and cannot tell it from motion.
    lead_s (as Signals.kinect_lead_s): the track is read at the frames' own times (fast
    motion moves centimetres in the slip of a frame to its IMU sample)."""
    drop = np.zeros(var_m2.shape[0], dtype=bool)
    measured = np.flatnonzero(np.isfinite(var_m2[:, 0]))
    if measured.size < 3 or min_step_m <= 0:
        return drop
    t_frame = t_s[measured] if lead_s is None else t_s[measured] - lead_s[measured]
    track_at_frames = np.column_stack([np.interp(t_frame, t_s, track_m[:, axis])
                                       for axis in range(3)])
    # np.take: the rows pos_m[measured] gives, ~7x as fast for an (n, 3) array
    step = np.diff(np.take(pos_m, measured, axis=0), axis=0) - np.diff(track_at_frames, axis=0)
    size_m = norms(step)
    var = var_m2[measured]
    sigmas2 = np.sum(step ** 2 / (var[1:] + var[:-1]), axis=1)
    jumps = np.flatnonzero((size_m >= min_step_m) & (sigmas2 > _JUMP_SIGMAS ** 2) &
                           (np.diff(t_frame) < _NEIGHBOUR_FRAMES_S))
    i = 0
    while i + 1 < jumps.size:
        away, back = jumps[i], jumps[i + 1]
        undone = np.linalg.norm(step[away] + step[back]) < 0.5 * min(size_m[away], size_m[back])
        if undone and _JUMP_MIN_S <= t_frame[back + 1] - t_frame[away + 1] <= max_s:
            drop[measured[away + 1:back + 1]] = True
            i += 2
        else:
            i += 1
    return drop
