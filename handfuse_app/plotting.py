"""The thesis-style comparison figure (thesis Figs. 7 and 10): x, y, z over time plus the plane view.

Colours follow the thesis: IMU-only dead reckoning green, Kinect red, fused blue; ground
truth (from the simulator) black dashed; Kinect occlusions shaded grey.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from handfuse_app.errors import DataError, UsageError

COLOURS = {"imu": "tab:green", "kinect": "tab:red", "fused": "tab:blue", "truth": "black"}
AXES = ("x", "y", "z")
_MARGIN = 0.08  # fraction of the data range added above and below when clipping
_MIN_SPAN_CM = 1.0  # never zoom a nearly constant axis closer than this


def _track(name: str, pos_m, n: Optional[int]) -> Optional[np.ndarray]:
    """A (n, 3) float array in cm, or None; DataError naming the argument otherwise."""
    if pos_m is None:
        return None
    pos = np.asarray(pos_m, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3 or (n is not None and pos.shape[0] != n):
        want = f"({n}, 3)" if n is not None else "(m, 3)"
        raise DataError(f"{name}: expected shape {want}, got {pos.shape}")
    return pos * 100.0


def _times(name: str, t_s) -> np.ndarray:
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1:
        raise DataError(f"{name}: expected a 1-D array of seconds, got shape {t.shape}")
    return t


def _timed_track(t_name: str, t_s, pos_name: str, pos_m):
    """(times, positions in cm) of an optional track with its own clock, or (None, None)."""
    if pos_m is None:
        return None, None
    if t_s is None:
        raise DataError(f"{t_name}: needed with {pos_name}")
    t = _times(t_name, t_s)
    return t, _track(pos_name, pos_m, len(t))


def _limits(columns: list[np.ndarray]) -> Optional[tuple[float, float]]:
    """y-limits covering the finite values of the reference curves, with a margin."""
    finite = [c[np.isfinite(c)] for c in columns if c is not None]
    finite = [c for c in finite if c.size]
    if not finite:
        return None
    lo = min(float(c.min()) for c in finite)
    hi = max(float(c.max()) for c in finite)
    pad = max(hi - lo, _MIN_SPAN_CM) * _MARGIN
    if hi - lo < _MIN_SPAN_CM:
        mid = (hi + lo) / 2.0
        lo, hi = mid - _MIN_SPAN_CM / 2.0, mid + _MIN_SPAN_CM / 2.0
    return lo - pad, hi + pad


def plot_comparison(path, *, t_s, fused_m, imu_only_m=None, kinect_t_s=None, kinect_m=None,
                    occlusions_s: Sequence[tuple[float, float]] = (),
                    plane_strokes_m: Optional[Sequence[np.ndarray]] = None,
                    truth_t_s=None, truth_m=None, title: str = "", kinect_label: str = "Kinect",
                    figsize_in: tuple[float, float] = (13.0, 8.0), dpi: float = 100) -> dict:
    """Write the comparison figure to ``path`` (format from the suffix: .png, .svg, .pdf).

    t_s (n,) with fused_m (n, 3) and imu_only_m (n, 3) in metres, Kinect frame;
    kinect_t_s (m,) with kinect_m (m, 3) (NaN rows are gaps); truth_t_s with truth_m;
    occlusions_s a list of (t0_s, t1_s); plane_strokes_m a list of (k, 2) strokes in
    metres on the writing plane (None: the fused track projected on the Kinect xz plane,
    as in thesis Fig. 7e); kinect_label the Kinect's legend entry. The image is
    ``figsize_in * dpi`` pixels.
    Returns ``{"imu_clipped": bool}``: whether the IMU-only curve ran off the axes.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    t = _times("t_s", t_s)
    fused = _track("fused_m", fused_m, len(t))
    imu = _track("imu_only_m", imu_only_m, len(t))
    kt, kinect = _timed_track("kinect_t_s", kinect_t_s, "kinect_m", kinect_m)
    tt, truth = _timed_track("truth_t_s", truth_t_s, "truth_m", truth_m)
    spans = []
    for i, span in enumerate(occlusions_s or ()):
        t0, t1 = (float(v) for v in span)
        if not (np.isfinite(t0) and np.isfinite(t1) and t1 >= t0):
            raise DataError(f"occlusions_s[{i}]: expected (t0, t1) with t0 <= t1, got {span!r}")
        spans.append((t0, t1))

    fig = Figure(figsize=figsize_in, dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(3, 2, width_ratios=(1.7, 1.0))
    time_axes = [fig.add_subplot(grid[0, 0])]
    time_axes += [fig.add_subplot(grid[i, 0], sharex=time_axes[0]) for i in (1, 2)]
    plane_ax = fig.add_subplot(grid[:, 1])

    imu_clipped = False
    for i, (ax, name) in enumerate(zip(time_axes, AXES)):
        for span in spans:
            ax.axvspan(*span, color="0.6", alpha=0.3, linewidth=0)
        if imu is not None:
            ax.plot(t, imu[:, i], color=COLOURS["imu"], linewidth=1.0)
        if kinect is not None:
            ax.plot(kt, kinect[:, i], color=COLOURS["kinect"], linewidth=1.0)
        ax.plot(t, fused[:, i], color=COLOURS["fused"], linewidth=1.2)
        if truth is not None:
            ax.plot(tt, truth[:, i], color=COLOURS["truth"], linewidth=1.0, linestyle="--")
        limits = _limits([fused[:, i]] + [c[:, i] for c in (kinect, truth) if c is not None])
        if limits is None:
            ax.text(0.5, 0.5, "no finite positions", transform=ax.transAxes, ha="center",
                    va="center", color="0.4")
        else:
            ax.set_ylim(*limits)
            if imu is not None:
                col = imu[:, i][np.isfinite(imu[:, i])]
                imu_clipped |= bool(col.size and (col.min() < limits[0] or col.max() > limits[1]))
        ax.set_ylabel(f"{name} (cm)")
        ax.grid(True, alpha=0.3)
        if i < 2:
            ax.tick_params(labelbottom=False)
    time_axes[-1].set_xlabel("t (s since the start)")

    legend = []  # (handle, label), in the order the thesis figures list them
    if imu is not None:
        legend.append((Line2D([], [], color=COLOURS["imu"]),
                       "IMU-only (clipped)" if imu_clipped else "IMU-only"))
    if kinect is not None:
        legend.append((Line2D([], [], color=COLOURS["kinect"]), kinect_label))
    legend.append((Line2D([], [], color=COLOURS["fused"]), "fused"))
    if truth is not None:
        legend.append((Line2D([], [], color=COLOURS["truth"], linestyle="--"), "truth"))
    if spans:
        legend.append((Patch(facecolor="0.6", alpha=0.3), "Kinect occluded"))
    handles, labels = zip(*legend)
    # under the whole figure: over the time axes alone, a long entry ('Kinect (taken 56 ms
    # before its stamps)') made the layout squeeze them to make room for it
    fig.legend(handles, labels, loc="outside lower center", ncol=len(handles), frameon=False)

    _plane_view(plane_ax, plane_strokes_m, fused, kinect)
    if title:  # the user's text as typed: '$' is not a mathtext delimiter ('cost $5 and $6')
        fig.suptitle(title, parse_math=False)
    from matplotlib import rc_context

    try:
        # TrueType, not matplotlib's Type 3 default: the PDF checks of conferences and
        # journals (IEEE PDF eXpress, ACM's) refuse a PDF with Type 3 fonts in it
        with rc_context({"pdf.fonttype": 42, "ps.fonttype": 42}):
            fig.savefig(path, dpi=dpi)
    except OSError as exc:
        # worded as the other commands' outputs ('cannot write the plot ([Errno 2] No
        # such file or directory: ...)' repeated the path), a full disk exit 1 as theirs
        from handfuse_app.outputs import write_error

        raise write_error(path, "plot", exc) from exc
    except ValueError as exc:
        raise UsageError(f"{path}: cannot write the plot ({exc})") from exc
    return {"imu_clipped": imu_clipped}


def _plane_view(ax, plane_strokes_m, fused_cm: np.ndarray, kinect_cm: Optional[np.ndarray]) -> None:
    """Strokes on the writing plane in cm, equal aspect (thesis Fig. 7e).

    Without strokes, the fused (and Kinect) tracks projected on the Kinect xz plane; the
    IMU-only track is left out here, its drift would shrink the rest to a dot.
    """
    from handfuse_app.report import count

    if plane_strokes_m is not None:
        from matplotlib.collections import LineCollection

        from handfuse_app.render import clean_strokes

        strokes_cm = [s * 100.0 for s in clean_strokes(plane_strokes_m, name="plane_strokes_m")]
        drawn = len(strokes_cm)
        ax.add_collection(LineCollection(strokes_cm, colors=COLOURS["fused"], linewidths=1.2))
        ax.autoscale_view()
        ax.set_title(f"writing plane ({count(drawn, 'stroke')})")
        ax.set_xlabel("u (cm)")
        ax.set_ylabel("v (cm)")
        if not drawn:
            ax.text(0.5, 0.5, "no strokes", transform=ax.transAxes, ha="center", va="center",
                    color="0.4")
    else:
        if kinect_cm is not None:
            ax.plot(kinect_cm[:, 0], kinect_cm[:, 2], color=COLOURS["kinect"], linewidth=0.8)
        ax.plot(fused_cm[:, 0], fused_cm[:, 2], color=COLOURS["fused"], linewidth=1.2)
        ax.set_title("fused track on the Kinect xz plane")
        ax.set_xlabel("x (cm)")
        ax.set_ylabel("z (cm)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
