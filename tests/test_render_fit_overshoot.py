"""Pages are laid out by the curve they draw, not only by its samples.

A timed stroke is drawn as a cubic spline through its samples, and at a sharp jump (a
tracking glitch: 5 cm in one 5-ms sample) the spline swings centimetres beyond them.
Fitted, that swing has to stay inside the margins; at true scale it counts for the
"larger than the page" warning. A stroke whose curve stays within its samples' box keeps
exactly the page it had.
"""

from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET

import numpy as np
from PIL import Image

from handfuse_app.render import PageSpec, layout, render_png_array, write_png, write_svg

SVG_NS = "{http://www.w3.org/2000/svg}"
SVG_ROUNDING_MM = 0.005  # SVG coordinates are written to 0.01 mm


def jump_stroke(jump_u_m=0.05, jump_v_m=0.05, scale=1.0):
    """60 samples at 200 Hz: slow writing, then the track jumps up (and right) in one sample.
    The spline through it overshoots the jump by about 9 % above and below."""
    t_s = np.arange(60) / 200.0
    s = np.linspace(0.0, 1.0, 60)
    after = t_s >= t_s[30]
    u = 0.02 * s + jump_u_m * after
    v = 0.01 * np.sin(2 * np.pi * s) + jump_v_m * after
    return [scale * np.column_stack([u, v])], [t_s]


def svg_points_mm(path) -> np.ndarray:
    d = ET.parse(path).getroot().find(f"{SVG_NS}g").find(f"{SVG_NS}path").get("d")
    return np.array(d[1:].split(), dtype=float).reshape(-1, 2)


def inside_margins(lo_mm, hi_mm, lay, margin_mm, slack_mm) -> bool:
    return bool(np.all(np.asarray(lo_mm) >= margin_mm - slack_mm)
                and hi_mm[0] <= lay.page_w_mm - margin_mm + slack_mm
                and hi_mm[1] <= lay.page_h_mm - margin_mm + slack_mm)


def test_fitted_svg_path_of_a_sharp_jump_stays_inside_the_margins(tmp_path):
    strokes, times = jump_stroke()
    spec = PageSpec(fit=True)
    lay = write_svg(tmp_path / "jump.svg", strokes, spec, t_s_per_stroke=times)
    drawn = svg_points_mm(tmp_path / "jump.svg")
    lo_mm, hi_mm = drawn.min(axis=0), drawn.max(axis=0)
    # (before: y from -1.24 mm, off the paper, to 217.14 mm on a 215.9-mm landscape page)
    assert inside_margins(lo_mm, hi_mm, lay, spec.margin_mm, SVG_ROUNDING_MM), (lo_mm, hi_mm)
    # still fitted: the swing, not the samples, reaches (all but) the margins
    assert hi_mm[1] - lo_mm[1] > lay.page_h_mm - 2 * spec.margin_mm - 0.5
    # and the layout says where the ink is
    assert np.allclose(lay.ink_bbox_mm[1::2], [lo_mm[1], hi_mm[1]], atol=0.5)


def test_fitted_png_ink_of_a_sharp_jump_stays_inside_the_margins_where_the_svg_draws(tmp_path):
    strokes, times = jump_stroke()
    spec = PageSpec(fit=True, dpi=150)
    lay = write_png(tmp_path / "jump.png", strokes, spec, t_s_per_stroke=times)
    write_svg(tmp_path / "jump.svg", strokes, spec, t_s_per_stroke=times)
    ink = np.asarray(Image.open(tmp_path / "jump.png").convert("L")) < 255
    rows, cols = np.nonzero(ink)
    mm_per_px = 25.4 / spec.dpi
    ink_lo_mm = np.array([cols.min(), rows.min()]) * mm_per_px
    ink_hi_mm = np.array([cols.max() + 1, rows.max() + 1]) * mm_per_px
    # the ink is the centreline widened by half the pen, and anti-aliasing adds a pixel
    slack_mm = spec.ink_width_mm / 2 + mm_per_px
    assert inside_margins(ink_lo_mm, ink_hi_mm, lay, spec.margin_mm, slack_mm), \
        (ink_lo_mm, ink_hi_mm)
    # PNG and SVG draw the same curve
    drawn = svg_points_mm(tmp_path / "jump.svg")
    assert np.allclose(ink_lo_mm, drawn.min(axis=0) - spec.ink_width_mm / 2, atol=mm_per_px)
    assert np.allclose(ink_hi_mm, drawn.max(axis=0) + spec.ink_width_mm / 2, atol=mm_per_px)


def test_true_scale_warns_when_the_drawn_curve_is_taller_than_the_page(tmp_path):
    # samples 104 x 260 mm fit the 215.9 x 279.4 mm letter page; the curve is ~306 mm tall
    strokes, times = jump_stroke(jump_u_m=0.0, scale=0.26 / 0.05)
    spec = PageSpec()
    assert layout(strokes, spec).warnings == ()  # the samples alone fit
    lay = write_svg(tmp_path / "tall.svg", strokes, spec, t_s_per_stroke=times)
    assert lay.scale_mm_per_m == 1000.0 and lay.outside_page
    assert len(lay.warnings) == 1
    assert lay.warnings[0].startswith("strokes are 306 mm tall, taller than the letter portrait")
    drawn = svg_points_mm(tmp_path / "tall.svg")
    assert np.ptp(drawn[:, 1]) > 279.4  # what the warning says is what is drawn


def smooth_stroke():
    """A flowing diagonal written at 50 Hz (chords of several mm, so drawn as a curve);
    u and v both keep increasing, so its first and last samples are its farthest points."""
    t_s = np.arange(16) / 50.0
    s = t_s / t_s[-1]
    u = 0.06 * s + 0.004 * np.sin(4 * np.pi * s)
    v = 0.03 * s - 0.002 * np.sin(4 * np.pi * s)
    return [np.column_stack([u, v])], [t_s]


# Recorded from the renderer before pages were laid out by their curve (commit 4dcf4d0).
SMOOTH_PAGES = {  # fit: (scale mm/m, offset mm, sha256 of the PNG pixels, of the SVG text)
    True: (4323.333333333333, (10.0, 172.8),
           "f6d6655cb3fb04a2", "368f86928c9a81ef"),
    False: (1000.0, (77.95, 154.7),
            "2e6facec686788f5", "8f8bf6c835d096b1"),
}


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:16]


def test_a_smooth_stroke_keeps_exactly_the_page_it_had(tmp_path):
    strokes, times = smooth_stroke()
    assert np.all(np.diff(strokes[0], axis=0) > 0)
    for fit, (scale, offset_mm, png_digest, svg_digest) in SMOOTH_PAGES.items():
        spec = PageSpec(dpi=100, fit=fit)
        lay = write_svg(tmp_path / "smooth.svg", strokes, spec, t_s_per_stroke=times)
        assert (lay.scale_mm_per_m, lay.offset_mm) == (scale, offset_mm)
        # its curve reaches no farther than its samples: the same layout either way
        assert layout(strokes, spec, t_s_per_stroke=times) == layout(strokes, spec) == lay
        assert _digest((tmp_path / "smooth.svg").read_bytes()) == svg_digest
        img = render_png_array(strokes, spec, t_s_per_stroke=times)
        assert _digest(img.tobytes()) == png_digest
