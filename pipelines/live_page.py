"""What a live page shows: the causal trajectory so far, redrawn as a whole.

The live trajectory's rows are strictly causal: each is the filter's best guess at its own
moment, corrected at every Kinect frame, so drawn as it stands the ink is a 30-Hz sawtooth,
and its per-sample plane and pen state, decided before the rest of the writing was seen,
tilt lines and join words. A page, though, is redrawn from everything recorded so far
(`record --live-page` once a second, `export --mode live` at the end), so it may look back
over that past: the positions are smoothed without phase lag, and the plane and the pen
strokes are found by the offline rules from the whole past. What the page at time T shows
still depends only on data up to T. The trajectory CSV keeps its causal rows.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from handfuse_app.samples import Trajectory
from pipelines.signals import OFFLINE, Signals
from pipelines.stages.lowpass import lowpass

# Handwriting's strokes have little above ~4 Hz at the wrist; the sawtooth of the filter's
# corrections sits at the Kinect's 30 Hz. On simulated words the page's pen-down F1 is 0.92
# unsmoothed and 0.93 at 4 Hz, and the jagged edges are gone; 6 Hz leaves a visible wobble.
PAGE_SMOOTH_HZ = 4.0
_SMOOTH_ORDER = 2
# a zero-phase filter needs a few samples more than its own length
_MIN_SAMPLES = 12


def smoothed_positions(trajectory: Trajectory, cutoff_hz: float = PAGE_SMOOTH_HZ) -> np.ndarray:
    """(n, 3) positions low-passed forwards and backwards over each run of known samples
    (unknown rows, NaN before the first Kinect frame, stay NaN)."""
    pos = np.array(trajectory.pos_m, dtype=float)
    if len(trajectory) < 2:
        return pos
    rate_hz = 1.0 / float(np.median(np.diff(trajectory.t_s)))
    known = np.all(np.isfinite(pos), axis=1)
    edges = np.diff(np.concatenate([[0], known.astype(np.int8), [0]]))
    for start, stop in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
        if stop - start >= _MIN_SAMPLES:
            pos[start:stop] = lowpass(pos[start:stop], cutoff_hz=cutoff_hz, rate_hz=rate_hz,
                                      order=_SMOOTH_ORDER, causal=False)
    return pos


def page_signals(trajectory: Trajectory, plane_stage, pen_stage) -> Signals:
    """The page's view of a live trajectory: smoothed positions, with the plane and pen
    state of the given stages run offline over it (plane_stage / pen_stage may be None:
    the track then keeps no pen state and strokes.extract falls back to the xz plane).
    Before the first known position there is no plane: plane_normal stays None."""
    smooth = replace(trajectory, pos_m=smoothed_positions(trajectory), pen=None, extra={})
    s = Signals(None, None, mode=OFFLINE, trajectory=smooth)
    if np.count_nonzero(np.all(np.isfinite(smooth.pos_m), axis=1)) < _MIN_SAMPLES:
        return s
    for stage in (plane_stage, pen_stage):
        if stage is not None:
            s = stage.run(s)
    return s


def pipeline_page(trajectory: Trajectory, pipeline) -> Signals:
    """page_signals with the plane and pen stages of a pipeline (engine.Pipeline)."""
    stages = {stage.stage_name: stage for stage in pipeline.stages}
    return page_signals(trajectory, stages.get("plane"), stages.get("pen"))
