"""The per-case table every accuracy-style benchmark prints: rows, medians, ratios."""

from __future__ import annotations

import numpy as np


def print_table(title: str, rows: dict, columns: list, baseline: str, *, case_width: int = 24,
                width: int = 9, digits: int = 2) -> dict:
    """Print one row per case, the median of each column and its ratio to the baseline
    column's median; returns the medians."""
    print(f"\n{title}")
    print(f"{'case':{case_width}s}" + "".join(f"{c:>{width}s}" for c in columns))
    for name, row in rows.items():
        print(f"{name:{case_width}s}" + "".join(f"{row[c]:{width}.{digits}f}" for c in columns))
    med = {c: float(np.nanmedian([r[c] for r in rows.values()])) for c in columns}
    print(f"{'median':{case_width}s}" + "".join(f"{med[c]:{width}.{digits}f}" for c in columns))
    print(f"{'median / ' + baseline:{case_width}s}" +
          "".join(f"{med[c] / med[baseline]:{width}.2f}" for c in columns))
    return med
