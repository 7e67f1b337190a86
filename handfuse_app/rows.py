"""Per-row tests and norms, and per-column medians, of (n, k) sample arrays, a column
at a time.

numpy reduces along a short last axis row by row: on an hour's (720000, 3) samples
np.all(np.isfinite(x), axis=1) takes ~10x as long as combining the three columns, and
np.linalg.norm(x, axis=1) ~3x as long; np.median(x, axis=0) partitions the strided
columns at half the speed of contiguous copies. These give the same results as those
calls (the norm with the same additions in the same order: numpy adds a row of fewer than
eight values one after the other, so the bits are the same).
"""

from __future__ import annotations

import numpy as np


def all_finite(x: np.ndarray) -> np.ndarray:
    """(n,) bool: np.all(np.isfinite(x), axis=1)."""
    out = np.isfinite(x[:, 0])
    for column in range(1, x.shape[1]):
        out &= np.isfinite(x[:, column])
    return out


def any_nonzero(x: np.ndarray) -> np.ndarray:
    """(n,) bool: np.any(x != 0, axis=1)."""
    out = x[:, 0] != 0
    for column in range(1, x.shape[1]):
        out |= x[:, column] != 0
    return out


def norms(x: np.ndarray) -> np.ndarray:
    """(n,) np.linalg.norm(x, axis=1)."""
    if x.dtype.kind != "f" or not 0 < x.shape[1] < 8:  # numpy sums longer rows pairwise
        return np.linalg.norm(x, axis=1)
    out = x[:, 0] * x[:, 0]
    for column in range(1, x.shape[1]):
        out += x[:, column] * x[:, column]
    return np.sqrt(out, out=out)


def column_medians(x: np.ndarray) -> np.ndarray:
    """(k,) np.median(x, axis=0)."""
    return np.array([np.median(x[:, column]) for column in range(x.shape[1])])
