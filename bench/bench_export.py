"""Page export speed: a 10-minute session (120,000 points in 300 strokes) on a 300-dpi letter page.

Baselines, measured in the same run on the same strokes: matplotlib (Agg) drawing them to
a PNG of the same size and dpi, and matplotlib writing them as SVG.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from handfuse_app.render import PageSpec, render_png_array, write_inkml, write_png, write_svg

DPI = 300
N_STROKES = 300
POINTS_PER_STROKE = 400  # 2 s of pen-down at 200 Hz: 300 of them make a 10-minute session
REPEATS = 3


def session_strokes(seed: int = 0) -> list[np.ndarray]:
    """Cursive-looking words, 30 lines of 10, filling a letter page at true scale (metres)."""
    rng = np.random.default_rng(seed)
    strokes = []
    for i in range(N_STROKES):
        line, word = divmod(i, 10)
        s = np.linspace(0.0, 1.0, POINTS_PER_STROKE)
        loops = rng.integers(3, 7)
        phase = 2 * np.pi * loops * s
        height_m = rng.uniform(0.003, 0.005)
        u = -0.09 + word * 0.018 + 0.015 * s - 0.0015 * np.sin(phase)
        v = 0.125 - line * 0.0085 + height_m * 0.5 * (1 - np.cos(phase))
        wobble = rng.normal(0, 2e-5, (POINTS_PER_STROKE, 2)).cumsum(axis=0)
        strokes.append(np.c_[u, v] + wobble)
    return strokes


def _best_s(fn) -> float:
    best = float("inf")
    for _ in range(REPEATS):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def _matplotlib_writer(strokes_m: list[np.ndarray], spec: PageSpec):
    """The same page drawn by matplotlib: letter-size figure, axes in mm, round caps."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    w_mm, h_mm = 215.9, 279.4
    ink_pt = spec.ink_width_mm / 25.4 * 72.0

    def write(path: Path) -> None:
        fig = Figure(figsize=(w_mm / 25.4, h_mm / 25.4), dpi=spec.dpi)
        ax = fig.add_axes((0, 0, 1, 1))
        ax.set_xlim(-w_mm / 2, w_mm / 2)
        ax.set_ylim(-h_mm / 2, h_mm / 2)
        ax.axis("off")
        ax.add_collection(LineCollection([s * 1000.0 for s in strokes_m], colors="#16224e",
                                         linewidths=ink_pt, capstyle="round", joinstyle="round"))
        fig.savefig(path, dpi=spec.dpi)

    return write


def main() -> None:
    strokes = session_strokes()
    # the export path passes each point's time (200 Hz): strokes are drawn as curves in time
    t_s = [2.0 * i + np.arange(POINTS_PER_STROKE) / 200.0 for i in range(N_STROKES)]
    spec = PageSpec(page="letter", dpi=DPI)
    n_points = sum(len(s) for s in strokes)
    print(f"case: {n_points} points in {len(strokes)} strokes, letter page at {DPI} dpi")
    baseline = _matplotlib_writer(strokes, spec)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        times = {
            "render_png_array": _best_s(lambda: render_png_array(strokes, spec)),
            "write_png": _best_s(lambda: write_png(out / "page.png", strokes, spec)),
            "write_svg": _best_s(lambda: write_svg(out / "page.svg", strokes, spec)),
            "write_png with times": _best_s(lambda: write_png(out / "timed.png", strokes, spec,
                                                              t_s_per_stroke=t_s)),
            "write_svg with times": _best_s(lambda: write_svg(out / "timed.svg", strokes, spec,
                                                              t_s_per_stroke=t_s)),
            "write_inkml": _best_s(lambda: write_inkml(out / "page.inkml", strokes, spec)),
            "matplotlib PNG (baseline)": _best_s(lambda: baseline(out / "mpl.png")),
            "matplotlib SVG (baseline)": _best_s(lambda: baseline(out / "mpl.svg")),
        }
        sizes_kb = {name: (out / name).stat().st_size / 1024
                    for name in ("page.png", "page.svg", "page.inkml", "mpl.png", "mpl.svg")}
    for name, seconds in times.items():
        print(f"  {name:28s} {seconds * 1000:8.1f} ms (best of {REPEATS})")
    for kind, ours in (("PNG", "write_png"), ("SVG", "write_svg")):
        base = times[f"matplotlib {kind} (baseline)"]
        print(f"  {kind}: {ours} takes {times[ours] / base:.2f}x the time of matplotlib {kind} "
              f"(speed-up {base / times[ours]:.1f}x); file {sizes_kb['page.' + kind.lower()]:.0f} KB "
              f"vs {sizes_kb['mpl.' + kind.lower()]:.0f} KB")

if __name__ == "__main__":
    main()
