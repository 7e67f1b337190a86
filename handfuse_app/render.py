"""Handwriting pages from plane strokes: PNG, SVG and InkML.

Input everywhere is ``strokes_m``: a list of (k, 2) arrays of points in metres on the
writing plane, u to the right and v up. The renderer knows nothing about sensors.

Page coordinates (SVG, InkML, ``Layout.to_page_mm``) are millimetres from the page's
top-left corner, x to the right and y down, so all three outputs line up exactly:

    x_mm = offset_x_mm + scale_mm_per_m * u_m
    y_mm = offset_y_mm - scale_mm_per_m * v_m

At true scale (``fit=False``) ``scale_mm_per_m`` is 1000 (1 m of wrist motion is 1000 mm
on paper) and the strokes' bounding box is centred on the page; with ``fit=True`` they are
scaled uniformly to fill the area inside the margins. The bounding box is that of the
strokes as drawn: a curve through timed samples can swing beyond them (at a sharp jump by
centimetres), and it is the curve that has to stay inside the margins.
"""

from __future__ import annotations

import numbers
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence
from xml.sax.saxutils import escape

import numpy as np

from handfuse_app.errors import DataError, UsageError, number_text

PAGE_SIZES_MM = {"letter": (215.9, 279.4), "a4": (210.0, 297.0)}  # portrait (w, h)
ORIENTATIONS = ("portrait", "landscape", "auto")
DPI_RANGE = (10.0, 1200.0)  # 1200 dpi A4 is already ~140 Mpx
INK_WIDTH_RANGE_MM = (0.05, 20.0)

PAPER_RGB = (255, 255, 255)
INK_RGB = (22, 34, 78)  # blue-black
INK_HEX = "#%02x%02x%02x" % INK_RGB

# Strokes may overrun the page edge by this much before we call them "outside": a
# page-sized rectangle drawn at true scale sits exactly on the edge.
_EDGE_TOLERANCE_MM = 0.5
_SUBPIXEL_BITS = 4  # cv2 `shift`: coordinates in 1/16 px
# Polyline simplification tolerance in pixels: far below what the eye (or a printer) sees,
# and it halves the number of thick anti-aliased segments OpenCV has to fill.
_SIMPLIFY_PX = 0.2
# Strokes with times are drawn as a curve through their samples with chords at most this
# long on paper: 50-Hz air drawing put on a page is otherwise visibly faceted.
_CURVE_STEP_MM = 0.4
_CURVE_MAX_PIECES = 32
# Anti-aliasing by drawing on a finer canvas: at most 4 x 4 sub-pixels, at most ~100 MB.
_SUPERSAMPLE_MAX = 4
_SUPERSAMPLE_BUDGET_PX = 100e6
# SVG paths keep every turn larger than 10 um, the precision they are written with.
_SVG_TOLERANCE_MM = 0.01
# Keep fixed-point coordinates inside int32 (cv2 clips lines to the image itself).
_CLAMP_PX = 1.0e7


@dataclass(frozen=True)
class PageSpec:
    """How to lay strokes out on paper. Invalid values raise UsageError naming the option."""

    page: str = "letter"
    dpi: float = 150
    margin_mm: float = 10.0
    fit: bool = False
    ink_width_mm: float = 0.6
    orientation: str = "auto"

    def __post_init__(self) -> None:
        if not isinstance(self.page, str) or self.page.lower() not in PAGE_SIZES_MM:
            raise UsageError(f"--page: must be one of {', '.join(PAGE_SIZES_MM)}, got {self.page!r}")
        object.__setattr__(self, "page", self.page.lower())
        _check_number("--dpi", self.dpi, *DPI_RANGE)
        portrait_w_mm = PAGE_SIZES_MM[self.page][0]
        _check_number("--margin-mm", self.margin_mm, 0.0, portrait_w_mm / 2 - 1.0,
                      f" (the {self.page} page's short side is {portrait_w_mm:g} mm: the widest "
                      "margins leave 2 mm to draw on)")
        if not isinstance(self.fit, (bool, np.bool_)):
            raise UsageError(f"--fit: must be true or false, got {self.fit!r}")
        _check_number("--ink-width-mm", self.ink_width_mm, *INK_WIDTH_RANGE_MM)
        if not isinstance(self.orientation, str) or self.orientation.lower() not in ORIENTATIONS:
            raise UsageError(f"--orientation: must be one of {', '.join(ORIENTATIONS)}, "
                             f"got {self.orientation!r}")
        object.__setattr__(self, "orientation", self.orientation.lower())


def _check_number(option: str, value, low: float, high: float, why: str = "") -> None:
    """A UsageError unless low <= value <= high; why, where given, explains the range."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise UsageError(f"{option}: must be a number, got {value!r}")
    if not (low <= float(value) <= high):  # also rejects NaN
        raise UsageError(f"{option}: must be between {number_text(low)} and "
                         f"{number_text(high)}{why}, got {number_text(float(value))}")


@dataclass(frozen=True)
class Layout:
    """Where strokes land on the page (millimetres, origin top-left, y down)."""

    page: str
    orientation: str  # resolved: "portrait" or "landscape"
    page_w_mm: float
    page_h_mm: float
    scale_mm_per_m: float
    offset_mm: tuple[float, float]
    ink_bbox_mm: Optional[tuple[float, float, float, float]]  # x0, y0, x1, y1 of drawn centrelines
    outside_page: bool
    n_strokes: int
    n_points: int
    warnings: tuple[str, ...]

    def to_page_mm(self, points_m: np.ndarray) -> np.ndarray:
        """(k, 2) plane points in metres -> (k, 2) page points in mm."""
        points_m = np.asarray(points_m, dtype=float)
        out = np.empty_like(points_m)
        out[:, 0] = self.offset_mm[0] + self.scale_mm_per_m * points_m[:, 0]
        out[:, 1] = self.offset_mm[1] - self.scale_mm_per_m * points_m[:, 1]
        return out

    def size_px(self, dpi: float) -> tuple[int, int]:
        """(width, height) of the raster page in pixels."""
        return (max(1, round(self.page_w_mm * dpi / 25.4)),
                max(1, round(self.page_h_mm * dpi / 25.4)))


# ---------------------------------------------------------------------------- preparing

def clean_strokes(strokes_m: Sequence[np.ndarray], *, name: str = "strokes_m") -> list[np.ndarray]:
    """Validated float (k, 2) strokes, split at non-finite points, each of 2+ points.

    ``name`` is what a DataError calls the argument.
    """
    return _clean(strokes_m, name=name)[0]


def _clean(strokes_m, t_s_per_stroke=None, *, name: str = "strokes_m"):
    """Validate, split at non-finite points, drop pieces shorter than 2 points.

    Returns (strokes, times) where times is None or a list parallel to strokes.
    """
    if isinstance(strokes_m, np.ndarray) and strokes_m.ndim == 2:
        raise DataError(f"{name}: expected a list of (k, 2) arrays, got one array; wrap it in a list")
    strokes_m = list(strokes_m)
    if t_s_per_stroke is not None:
        t_s_per_stroke = list(t_s_per_stroke)
        if len(t_s_per_stroke) != len(strokes_m):
            raise DataError(f"t_s_per_stroke: {len(t_s_per_stroke)} time arrays for "
                            f"{len(strokes_m)} strokes")
    strokes, times = [], ([] if t_s_per_stroke is not None else None)
    for i, raw in enumerate(strokes_m):
        pts = np.asarray(raw, dtype=float)
        if pts.size == 0:
            continue
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise DataError(f"{name}[{i}]: expected (k, 2) points, got shape {pts.shape}")
        ok = np.isfinite(pts).all(axis=1)
        t = None
        if times is not None:
            t = np.asarray(t_s_per_stroke[i], dtype=float).reshape(-1)
            if t.shape[0] != pts.shape[0]:
                raise DataError(f"t_s_per_stroke[{i}]: {t.shape[0]} times for {pts.shape[0]} points")
            ok &= np.isfinite(t)
        if ok.all():
            runs = [(0, len(pts))]
        else:
            edges = np.flatnonzero(np.diff(np.concatenate(([0], ok.astype(np.int8), [0]))))
            runs = zip(edges[0::2], edges[1::2])
        for start, stop in runs:
            if stop - start >= 2:
                strokes.append(pts[start:stop])
                if times is not None:
                    times.append(t[start:stop])
    return strokes, times


def _prepare(strokes_m, spec: PageSpec, t_s_per_stroke=None):
    """(strokes, times, curves, layout): the cleaned strokes, their times (or None), the
    curve each is drawn as (None: through its points as they are) and the page layout."""
    if not isinstance(spec, PageSpec):
        raise UsageError(f"spec: expected a PageSpec, got {type(spec).__name__}")
    strokes, times = _clean(strokes_m, t_s_per_stroke)
    curves = _curves(strokes, times, _largest_scale_mm_per_m(strokes, spec))
    return strokes, times, curves, _layout_clean(strokes, curves, spec)


def _pieces(pts_m: np.ndarray, scale_mm_per_m: float) -> np.ndarray:
    """How many chords each sample interval of a stroke is drawn with at this scale."""
    chord_mm = np.linalg.norm(np.diff(pts_m, axis=0), axis=1) * scale_mm_per_m
    return np.clip(np.ceil(chord_mm / _CURVE_STEP_MM), 1, _CURVE_MAX_PIECES).astype(int)


@dataclass(frozen=True)
class _Curve:
    """A stroke's curve in time through its samples (a C2 cubic spline, so the wrist's
    velocity stays continuous), and how far it can swing between them as drawn."""

    spline: object  # scipy.interpolate.CubicSpline over the stroke's times
    lo_m: np.ndarray  # (2,) least u, v the curve reaches between samples where it is drawn
    hi_m: np.ndarray  # (2,) greatest u, v


def _curves(strokes: list, times: Optional[list], largest_scale_mm_per_m: float) -> list:
    """Per stroke, the _Curve it is drawn as, or None where it is drawn through its points:
    without times (a polygon stays a polygon), with fewer than 3 points, with times that
    do not increase, or when no sample interval is long enough on paper to be split even
    at the largest scale the page can have (the page is then drawn exactly as sampled)."""
    if times is None:
        return [None] * len(strokes)
    from scipy.interpolate import CubicSpline

    out = []
    for pts, t in zip(strokes, times):
        curved = _pieces(pts, largest_scale_mm_per_m) > 1
        if len(pts) < 3 or not curved.any() or np.any(np.diff(t) <= 0):
            out.append(None)
            continue
        spline = CubicSpline(t, pts, axis=0)
        # Exact bounds from where the spline turns, not from points drawn at some scale:
        # the fitted scale then cannot feed back on the extent it is fitted to.
        turns_m = _turning_values_m(spline, curved)
        out.append(_Curve(spline, turns_m.min(axis=0), turns_m.max(axis=0)))
    return out


def _turning_values_m(spline, intervals: np.ndarray) -> np.ndarray:
    """(2k, 2): for each chosen sample interval, u where du/dt = 0 and v where dv/dt = 0
    inside it (two candidates per interval and axis; the interval's start where none).

    A cubic piece c0 x^3 + c1 x^2 + c2 x + c3 (x = time since the interval's start, up to
    its length h) is at its extremes at its ends (samples) or where 3 c0 x^2 + 2 c1 x + c2
    = 0. A candidate that is not a root inside (0, h) is replaced by x = 0, the sample,
    and any x in [0, h] gives a point on the curve: no candidate can reach beyond it.
    """
    c = spline.c[:, intervals, :]  # (4, k, 2)
    h = np.diff(spline.x)[intervals][:, None]
    a, b, lin = 3.0 * c[0], 2.0 * c[1], c[2]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # the roots as q / a and lin / q: no cancellation, and lin / q is the one root of
        # a linear derivative (a = 0)
        q = -0.5 * (b + np.copysign(np.sqrt(b * b - 4.0 * a * lin), b))
        candidates = (q / a, lin / q)
    values = []
    for x in candidates:
        x = np.where(np.isfinite(x) & (x > 0.0) & (x < h), x, 0.0)
        values.append(((c[0] * x + c[1]) * x + c[2]) * x + c[3])
    return np.concatenate(values)


def _through_samples(strokes: list, curves: list, scale_mm_per_m: float) -> list:
    """Strokes as drawn: each _Curve split into chords of at most _CURVE_STEP_MM on paper
    (up to _CURVE_MAX_PIECES per sample interval); the rest as they are."""
    out = []
    for pts, curve in zip(strokes, curves):
        pieces = None if curve is None else _pieces(pts, scale_mm_per_m)
        if pieces is None or np.all(pieces == 1):
            out.append(pts)
            continue
        # each sample interval i gets pieces[i] sub-steps j / pieces[i], j = 0, 1, ...;
        # the samples themselves are kept
        t = curve.spline.x
        interval = np.repeat(np.arange(len(pieces)), pieces)
        first_step = np.cumsum(pieces) - pieces
        fraction = (np.arange(len(interval)) - first_step[interval]) / pieces[interval]
        t_new = np.append(t[interval] + fraction * np.diff(t)[interval], t[-1])
        out.append(curve.spline(t_new))
    return out


def layout(strokes_m: Sequence[np.ndarray], spec: PageSpec, *,
           t_s_per_stroke: Optional[Sequence[np.ndarray]] = None) -> Layout:
    """The millimetre transform for these strokes on this page, with user-facing warnings.
    With t_s_per_stroke it is that of the pages drawing them as curves in time."""
    return _prepare(strokes_m, spec, t_s_per_stroke)[3]


def _page_mm(spec: PageSpec, orientation: str) -> tuple[float, float]:
    """(width, height) of the page in mm; orientation is "portrait" or "landscape"."""
    portrait_w_mm, portrait_h_mm = PAGE_SIZES_MM[spec.page]
    if orientation == "landscape":
        return portrait_h_mm, portrait_w_mm
    return portrait_w_mm, portrait_h_mm


def _fit_scale_mm_per_m(extent_mm: np.ndarray, page_mm: tuple[float, float],
                        margin_mm: float) -> float:
    """The scale that makes an extent (u, v), in mm at true scale, fill the page inside
    its margins."""
    room_mm = np.array(page_mm) - 2.0 * margin_mm
    used = extent_mm > 1e-9  # a straight horizontal/vertical line has one zero extent
    if not used.any():
        return 1000.0
    return 1000.0 * float(np.min(room_mm[used] / extent_mm[used]))


def _largest_scale_mm_per_m(strokes: list, spec: PageSpec) -> float:
    """A bound on the scale the page of these strokes gets: 1000 at true scale, else the
    larger of the samples' fits to the page either way up. A curve only adds extent, so
    the fit to it is no larger, and an interval split into chords at the page's scale is
    also split at this one (where its curve's turns are counted)."""
    if not spec.fit or not strokes:
        return 1000.0
    every = np.concatenate(strokes)
    extent_mm = (every.max(axis=0) - every.min(axis=0)) * 1000.0
    return max(_fit_scale_mm_per_m(extent_mm, _page_mm(spec, turn), spec.margin_mm)
               for turn in ("portrait", "landscape"))


def _drawn_bounds_m(strokes: list, curves: list) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) in metres of the strokes as drawn: samples and the curves between them."""
    every = np.concatenate(strokes)
    lo_m, hi_m = every.min(axis=0), every.max(axis=0)
    for curve in curves:
        if curve is not None:
            lo_m, hi_m = np.minimum(lo_m, curve.lo_m), np.maximum(hi_m, curve.hi_m)
    return lo_m, hi_m


def _layout_clean(strokes: list[np.ndarray], curves: list, spec: PageSpec) -> Layout:
    warnings: list[str] = []
    portrait_w_mm, portrait_h_mm = PAGE_SIZES_MM[spec.page]
    n_points = int(sum(len(s) for s in strokes))
    if strokes:
        lo_m, hi_m = _drawn_bounds_m(strokes, curves)
    else:
        lo_m = hi_m = np.zeros(2)
        warnings.append("no strokes with 2 or more finite points; the page is blank")
    extent_mm = (hi_m - lo_m) * 1000.0

    orientation = spec.orientation
    if orientation == "auto":
        wide = extent_mm[0] > extent_mm[1]
        fits_portrait = (extent_mm[0] <= portrait_w_mm + _EDGE_TOLERANCE_MM
                         and extent_mm[1] <= portrait_h_mm + _EDGE_TOLERANCE_MM)
        # Fitted strokes always fit; landscape then just makes wide writing bigger.
        orientation = "landscape" if wide and (spec.fit or not fits_portrait) else "portrait"
    page_w_mm, page_h_mm = _page_mm(spec, orientation)

    scale = 1000.0
    if spec.fit and strokes:
        scale = _fit_scale_mm_per_m(extent_mm, (page_w_mm, page_h_mm), spec.margin_mm)

    centre_m = (lo_m + hi_m) / 2.0
    offset_mm = (page_w_mm / 2.0 - scale * centre_m[0], page_h_mm / 2.0 + scale * centre_m[1])
    bbox = None
    outside = False
    if strokes:
        x0, x1 = offset_mm[0] + scale * lo_m[0], offset_mm[0] + scale * hi_m[0]
        y0, y1 = offset_mm[1] - scale * hi_m[1], offset_mm[1] - scale * lo_m[1]
        bbox = (float(x0), float(y0), float(x1), float(y1))
        too_wide = x1 - x0 > page_w_mm + _EDGE_TOLERANCE_MM
        too_tall = y1 - y0 > page_h_mm + _EDGE_TOLERANCE_MM
        outside = bool(too_wide or too_tall)  # centred, so only the size can overflow
        name = f"{spec.page} {orientation}"
        if outside and not any(_crosses_page(stroke, scale, offset_mm, page_w_mm, page_h_mm)
                               for stroke in _through_samples(strokes, curves, scale)):
            # a big circle centred on the page passes around it: a blank page said only
            # "larger than the page"
            warnings.append(f"strokes are {x1 - x0:.0f} x {y1 - y0:.0f} mm and none of them "
                            f"falls on the {name} page ({page_w_mm:g} x {page_h_mm:g} mm): "
                            "the page is blank; use --fit")
        elif too_wide and too_tall:
            warnings.append(f"strokes are {x1 - x0:.0f} x {y1 - y0:.0f} mm, larger than the {name} "
                            f"page ({page_w_mm:g} x {page_h_mm:g} mm); use --fit")
        elif too_wide:
            warnings.append(f"strokes are {x1 - x0:.0f} mm wide, wider than the {name} page "
                            f"({page_w_mm:g} mm); use --fit")
        elif too_tall:
            warnings.append(f"strokes are {y1 - y0:.0f} mm tall, taller than the {name} page "
                            f"({page_h_mm:g} mm); use --fit")
    return Layout(page=spec.page, orientation=orientation, page_w_mm=page_w_mm,
                  page_h_mm=page_h_mm, scale_mm_per_m=scale,
                  offset_mm=(float(offset_mm[0]), float(offset_mm[1])), ink_bbox_mm=bbox,
                  outside_page=outside, n_strokes=len(strokes), n_points=n_points,
                  warnings=tuple(warnings))


def _crosses_page(stroke_m: np.ndarray, scale: float, offset_mm, page_w_mm: float,
                  page_h_mm: float) -> bool:
    """Whether any segment of a stroke (n, 2) passes over the page at this layout
    (Liang-Barsky clipping of every segment against the page at once)."""
    xy = np.column_stack([offset_mm[0] + scale * stroke_m[:, 0],
                          offset_mm[1] - scale * stroke_m[:, 1]])
    start, delta = xy[:-1], np.diff(xy, axis=0)
    enter, leave = np.zeros(len(start)), np.ones(len(start))
    for axis, size in ((0, page_w_mm), (1, page_h_mm)):
        d, p0 = delta[:, axis], start[:, axis]
        with np.errstate(divide="ignore", invalid="ignore"):
            t_low, t_high = (0.0 - p0) / d, (size - p0) / d
        moving = d != 0
        enter = np.where(moving, np.maximum(enter, np.minimum(t_low, t_high)), enter)
        leave = np.where(moving, np.minimum(leave, np.maximum(t_low, t_high)), leave)
        still_out = ~moving & ((p0 < 0) | (p0 > size))  # parallel to this edge, beyond it
        leave = np.where(still_out, -1.0, leave)
    return bool(np.any(enter <= leave))


# ---------------------------------------------------------------------------- raster

def _supersampling(w_px: int, h_px: int) -> int:
    """How many sub-pixels per pixel side to draw on, within the memory budget."""
    return int(max(1, min(_SUPERSAMPLE_MAX, (_SUPERSAMPLE_BUDGET_PX / (w_px * h_px)) ** 0.5)))


def _coverage(strokes: list[np.ndarray], lay: Layout, spec: PageSpec) -> np.ndarray:
    """Ink coverage 0 (paper) .. 255 (ink), anti-aliased, shape (h_px, w_px).

    Strokes are filled solid on a canvas `f` times finer and box-averaged down: the union
    of overlapping segments stays exact (OpenCV's LINE_AA blends every overlapping
    segment edge again, which leaves dark beads at the joints) and it is faster too.
    Pages too big for the budget are drawn at f = 1 with LINE_AA instead.
    """
    import cv2

    w_px, h_px = lay.size_px(spec.dpi)
    if not strokes:
        return np.zeros((h_px, w_px), dtype=np.uint8)
    f = _supersampling(w_px, h_px)
    px_per_mm = spec.dpi / 25.4 * f
    one = float(1 << _SUBPIXEL_BITS)
    fixed = []
    for stroke in strokes:
        # -0.5: OpenCV's integer coordinate is a pixel centre; page mm 0 is the pixel edge.
        px = np.clip(lay.to_page_mm(stroke) * px_per_mm - 0.5, -_CLAMP_PX, _CLAMP_PX)
        fixed.append(np.round(_simplified(px, _SIMPLIFY_PX * f) * one).astype(np.int32))
    thickness = max(1, int(round(spec.ink_width_mm * px_per_mm)))
    canvas = np.zeros((h_px * f, w_px * f), dtype=np.uint8)
    # Thick polylines in OpenCV get round caps and round joins.
    cv2.polylines(canvas, fixed, False, 255, thickness, cv2.LINE_AA if f == 1 else cv2.LINE_8,
                  shift=_SUBPIXEL_BITS)
    if f == 1:
        return canvas
    return cv2.resize(canvas, (w_px, h_px), interpolation=cv2.INTER_AREA)


def _palette() -> np.ndarray:
    """256 colours from paper (0) to ink (255), RGB uint8."""
    a = np.arange(256, dtype=float)[:, None] / 255.0
    paper, ink = np.array(PAPER_RGB, float), np.array(INK_RGB, float)
    return np.round(paper + (ink - paper) * a).astype(np.uint8)


def render_png_array(strokes_m: Sequence[np.ndarray], spec: PageSpec, *,
                     t_s_per_stroke: Optional[Sequence[np.ndarray]] = None) -> np.ndarray:
    """The page as a BGR uint8 image (h_px, w_px, 3): white paper, blue-black ink.
    With t_s_per_stroke (times per point) strokes are drawn as curves in time."""
    strokes, _, curves, lay = _prepare(strokes_m, spec, t_s_per_stroke)
    import cv2

    cover = _coverage(_through_samples(strokes, curves, lay.scale_mm_per_m), lay, spec)
    lut_bgr = np.ascontiguousarray(_palette()[:, ::-1]).reshape(1, 256, 3)
    return cv2.LUT(cv2.cvtColor(cover, cv2.COLOR_GRAY2BGR), lut_bgr)


def write_png(path, strokes_m: Sequence[np.ndarray], spec: PageSpec, *,
              t_s_per_stroke: Optional[Sequence[np.ndarray]] = None) -> Layout:
    """Write the page as an indexed PNG with its DPI in a pHYs chunk; returns the Layout.
    With t_s_per_stroke (times per point) strokes are drawn as curves in time."""
    strokes, _, curves, lay = _prepare(strokes_m, spec, t_s_per_stroke)
    cover = _coverage(_through_samples(strokes, curves, lay.scale_mm_per_m), lay, spec)
    _write_atomic(path, encode_indexed_png(cover, palette_rgb=_palette(), dpi=spec.dpi), "PNG")
    return lay


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return (struct.pack(">I", len(data)) + kind + data
            + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))


def encode_indexed_png(index: np.ndarray, *, palette_rgb: np.ndarray, dpi: float,
                       level: int = 3) -> bytes:
    """PNG bytes for an 8-bit palette image (PNG colour type 3) with a pHYs chunk.

    OpenCV's PNG writer cannot store a resolution and has no palette mode; a page is
    naturally a palette image (paper-to-ink ramp), which is a third of the data of BGR.
    pHYs stores pixels per metre (unit byte 1), so ``dpi`` is rounded to dpi / 0.0254.
    Every row uses filter type 0 (none): mostly-white pages compress well without it.
    """
    index = np.ascontiguousarray(index, dtype=np.uint8)
    h, w = index.shape
    palette_rgb = np.asarray(palette_rgb, dtype=np.uint8).reshape(-1, 3)
    rows = np.zeros((h, w + 1), dtype=np.uint8)  # leading 0 = filter type per row
    rows[:, 1:] = index
    ppm = int(round(dpi / 0.0254))
    return b"".join((
        b"\x89PNG\r\n\x1a\n",
        _png_chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 3, 0, 0, 0)),
        _png_chunk(b"pHYs", struct.pack(">IIB", ppm, ppm, 1)),
        _png_chunk(b"PLTE", palette_rgb.tobytes()),
        _png_chunk(b"IDAT", zlib.compress(rows.tobytes(), level)),
        _png_chunk(b"IEND", b""),
    ))


def _write_atomic(path, data, what: str) -> None:
    """Write bytes or text via a temporary file, so a failed export leaves no half page."""
    from handfuse_app.outputs import replace_safely, write_error

    def write(target: Path) -> None:
        if isinstance(data, str):
            target.write_text(data, encoding="utf-8")
        else:
            target.write_bytes(data)

    try:
        replace_safely(path, write)
    except OSError as exc:
        raise write_error(path, what, exc) from exc


# ---------------------------------------------------------------------------- vector

def _coords(points_mm: np.ndarray, sep: str, pair_sep: str) -> str:
    """'x y<sep>x y ...' with 0.01 mm (10 um) resolution, formatted in one % call."""
    flat = points_mm.ravel().tolist()
    template = pair_sep.join(["%.2f" + sep + "%.2f"] * len(points_mm))
    return template % tuple(flat)


def _simplified(points: np.ndarray, tolerance: float) -> np.ndarray:
    """Douglas-Peucker simplification that always keeps both end points."""
    import cv2

    pts = points.astype(np.float32)
    simple = cv2.approxPolyDP(pts, tolerance, False).reshape(-1, 2)
    if not np.array_equal(simple[-1], pts[-1]):
        simple = np.vstack([simple, pts[-1:]])  # cv2 drops the end of a closed loop
    return simple


def _describe(lay: Layout) -> str:
    return (f"handfuse page: {lay.page} {lay.orientation} {lay.page_w_mm:g} x {lay.page_h_mm:g} mm, "
            f"{lay.scale_mm_per_m:.6g} mm on paper per m of wrist motion")


def write_svg(path, strokes_m: Sequence[np.ndarray], spec: PageSpec, *,
              t_s_per_stroke: Optional[Sequence[np.ndarray]] = None) -> Layout:
    """Write the page as SVG in millimetres (one <path> per stroke); returns the Layout.
    With t_s_per_stroke (times per point) strokes are drawn as curves in time."""
    strokes, _, curves, lay = _prepare(strokes_m, spec, t_s_per_stroke)
    strokes = _through_samples(strokes, curves, lay.scale_mm_per_m)
    w, h = lay.page_w_mm, lay.page_h_mm
    parts = [
        '<?xml version="1.0" encoding="UTF-8"?>\n',
        f'<svg xmlns="http://www.w3.org/2000/svg" version="1.1" width="{w:g}mm" height="{h:g}mm" '
        f'viewBox="0 0 {w:g} {h:g}">\n',
        f"<desc>{escape(_describe(lay))}</desc>\n",
        f'<rect x="0" y="0" width="{w:g}" height="{h:g}" fill="#ffffff"/>\n',
        f'<g stroke="{INK_HEX}" stroke-width="{spec.ink_width_mm:g}">\n',
    ]
    for stroke in strokes:
        # After "M x y" further pairs are implicit line-tos (SVG path grammar).
        points_mm = _simplified(lay.to_page_mm(stroke), _SVG_TOLERANCE_MM)
        parts.append(f'<path fill="none" stroke-linecap="round" stroke-linejoin="round" '
                     f'd="M{_coords(points_mm, " ", " ")}"/>\n')
    parts.append("</g>\n</svg>\n")
    _write_atomic(path, "".join(parts), "SVG")
    return lay


INKML_NS = "http://www.w3.org/2003/InkML"


def write_inkml(path, strokes_m: Sequence[np.ndarray], spec: PageSpec, *,
                t_s_per_stroke: Optional[Sequence[np.ndarray]] = None) -> Layout:
    """Write W3C InkML: one <trace> per stroke, X/Y in page mm (y down), T in s if given.

    ``t_s_per_stroke``, when given, is a list parallel to ``strokes_m`` of (k,) times in
    seconds, one per point. Returns the Layout.
    """
    strokes, times, _, lay = _prepare(strokes_m, spec, t_s_per_stroke)
    channels = ['<channel name="X" type="decimal" units="mm"/>',
                '<channel name="Y" type="decimal" units="mm"/>']
    if times is not None:
        channels.append('<channel name="T" type="decimal" units="s"/>')
    parts = [
        '<?xml version="1.0" encoding="UTF-8"?>\n',
        f'<ink xmlns="{INKML_NS}">\n',
        '<definitions>\n<context xml:id="page">\n<traceFormat xml:id="pageFormat">\n',
        "\n".join(channels), "\n</traceFormat>\n</context>\n",
        f'<brush xml:id="pen"><brushProperty name="width" value="{spec.ink_width_mm:g}" units="mm"/>'
        f'<brushProperty name="color" value="{INK_HEX}"/></brush>\n</definitions>\n',
        f'<annotation type="description">{escape(_describe(lay))}</annotation>\n',
    ]
    for i, stroke in enumerate(strokes):
        xy = lay.to_page_mm(stroke)
        if times is None:
            body = _coords(xy, " ", ", ")
        else:
            body = ", ".join(f"{x:.2f} {y:.2f} {t:.4f}" for (x, y), t in zip(xy.tolist(), times[i].tolist()))
        parts.append(f'<trace contextRef="#page" brushRef="#pen">{body}</trace>\n')
    parts.append("</ink>\n")
    _write_atomic(path, "".join(parts), "InkML")
    return lay
