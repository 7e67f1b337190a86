"""Cheap plausibility checks on the samples of an XDF chunk, and what damage costs.

XDF carries no checksums, so bytes overwritten in the middle of a session read back as
samples unless something looks at them. What a reader can check without slowing down a
clean file: every record carries its timestamp byte (our writer always stamps), stamps
are finite and do not run backwards, a stamp has a neighbour close in time (a garbage
double almost never lands within seconds of a real one), and values are of a physical
size. NaN passes where the recorder writes it for "no value" (untracked Kinect rows, no
magnetometer), not in an IMU's accelerometer and gyroscope channels; infinities and absurd
magnitudes never do.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

# Stamps may step back this much (dejittered LSL clocks wobble); more is damage.
BACKWARDS_TOLERANCE_S = 1.0
# A stamp needs a neighbour at most this far away (or this many sample periods).
NEIGHBOUR_GAP_S = 10.0
NEIGHBOUR_GAP_PERIODS = 100
# No sensor channel reads beyond this in its own unit; a random double mostly does.
MAX_ABS_VALUE = 1e12
# Nor does one read a nonzero value this close to zero (again a random double often does).
MIN_ABS_NONZERO = 1e-30


@dataclass
class Damage:
    """Bytes the reader skipped, and what repair writes in their place."""

    offset: int  # first bad byte
    skipped_bytes: int
    span: tuple  # (start, end) of the file bytes repair replaces
    replacement: bytes  # the chunk's good samples re-packed, or nothing
    lost_s: Optional[float] = None  # seconds of samples lost (None: not known yet)


def _neighbour_gap_s(rate_hz: float) -> float:
    return max(NEIGHBOUR_GAP_S, NEIGHBOUR_GAP_PERIODS / rate_hz) if rate_hz > 0 else np.inf


def _applies(required: Optional[np.ndarray], values: np.ndarray) -> bool:
    """A channel mask that matches the records (a stream without channel labels has none)."""
    return (required is not None and values.ndim == 2 and required.size == values.shape[1]
            and bool(required.any()))


def _values_look_clean(values: np.ndarray, required: Optional[np.ndarray]) -> bool:
    """One pass each for the largest and smallest value (NaN ignored), and one for NaN in
    the ``required`` channels."""
    if values.size == 0 or values.dtype.kind != "f":
        return True
    # per channel first: a boolean pass, no copy of the required columns (an hour is 720k
    # rows); only where there is a NaN at all (a clean IMU has none): numpy reduces the
    # short rows of an (n, 10) mask over axis 0 some 20x slower than the whole mask
    if _applies(required, values):
        nan = np.isnan(values)
        if nan.any() and nan.any(axis=0)[required].any():
            return False
    top = np.fmax.reduce(values, axis=None)
    bottom = np.fmin.reduce(values, axis=None)
    if np.isnan(top):  # every value NaN: nothing to judge
        return True
    # tiny values are looked for only once a chunk fails a cheap check (a pass of its
    # own; overwritten bytes nearly always break a stamp in the same chunk as well)
    return bool(-MAX_ABS_VALUE <= bottom and top <= MAX_ABS_VALUE)


def _bad_values(values: np.ndarray, required: Optional[np.ndarray]) -> np.ndarray:
    """Per record: some value infinite or of an absurd size, or a required one NaN."""
    if values.dtype.kind != "f":
        return np.zeros(values.shape[0], dtype=bool)
    magnitude = np.abs(values.reshape(values.shape[0], -1))
    bad = (magnitude > MAX_ABS_VALUE) | ((magnitude < MIN_ABS_NONZERO) & (magnitude > 0))
    if _applies(required, values):
        bad[:, required] |= np.isnan(magnitude[:, required])
    return bad.any(axis=1)


def implausible_records(t_s: np.ndarray, values: Optional[np.ndarray],
                        stamped: Optional[np.ndarray], *, last_t_s: Optional[float],
                        rate_hz: float, required: Optional[np.ndarray] = None
                        ) -> Optional[np.ndarray]:
    """None when every record is plausible (the cheap check a clean file pays);
    otherwise a boolean mask of the records to drop.

    ``stamped``: which records carry their own timestamp byte (None: all); ``last_t_s``:
    the stream's newest good stamp before these; ``values`` None for string streams;
    ``required``: per channel, whether NaN there is damage (an IMU reading always has its
    accelerometer and gyroscope values; a Kinect row may be NaN: not tracked).
    """
    gap_s = _neighbour_gap_s(rate_hz)
    with np.errstate(invalid="ignore", over="ignore"):
        step_s = np.diff(t_s)
        start_ok = last_t_s is None or t_s[0] >= last_t_s - BACKWARDS_TOLERANCE_S
        if ((stamped is None or stamped.all()) and np.isfinite(t_s).all() and start_ok
                and np.all((step_s >= -BACKWARDS_TOLERANCE_S) & (step_s <= gap_s))
                and (values is None or _values_look_clean(values, required))):
            return None
        return _drop_mask(t_s, values, stamped, last_t_s=last_t_s, gap_s=gap_s,
                          required=required)


def _drop_mask(t_s, values, stamped, *, last_t_s, gap_s, required) -> np.ndarray:
    candidate = np.isfinite(t_s) if stamped is None else stamped & np.isfinite(t_s)
    if values is not None:
        candidate &= ~_bad_values(values, required)
    index = np.flatnonzero(candidate)
    stamps = t_s[index]
    # a stamp with a close neighbour is real; an isolated one is garbage
    step_s = np.diff(stamps)
    close = (step_s >= -BACKWARDS_TOLERANCE_S) & (step_s <= gap_s)
    has_neighbour = np.zeros(index.size, dtype=bool)
    has_neighbour[:-1] |= close
    has_neighbour[1:] |= close
    if index.size and last_t_s is not None:
        after_last = stamps[0] - last_t_s
        has_neighbour[0] |= -BACKWARDS_TOLERANCE_S <= after_last <= gap_s
    if index.size == 1 and last_t_s is None:
        has_neighbour[0] = True  # a lone first sample: nothing to compare it with
    index, stamps = index[has_neighbour], stamps[has_neighbour]
    # then no running backwards beyond the tolerance
    newest = np.maximum.accumulate(np.concatenate([[-np.inf if last_t_s is None
                                                     else last_t_s], stamps]))[:-1]
    index = index[stamps >= newest - BACKWARDS_TOLERANCE_S]
    drop = np.ones(t_s.shape[0], dtype=bool)
    drop[index] = False
    return drop


def damage_warning(path: str, damage: list) -> str:
    """One line: how much was skipped, where, the samples' time lost, what helps."""
    first = damage[0]
    total = sum(d.skipped_bytes for d in damage)
    lost_s = sum(d.lost_s for d in damage)
    where = f"at byte {first.offset}"
    if len(damage) > 1:
        where += f" and {len(damage) - 1} more place{'s' if len(damage) > 2 else ''}"
    return (f"{path}: damaged data skipped: {total} bytes {where}, about {lost_s:.3f} s of "
            f"samples lost; the rest was read ('handfuse-capture repair {path}' writes a "
            "copy without the damaged bytes)")
