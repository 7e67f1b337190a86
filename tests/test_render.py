"""Known answers for the page renderer: where ink lands, page sizes, file formats."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from PIL import Image

from handfuse_app.errors import DataError, UsageError
from handfuse_app.render import (INKML_NS, PageSpec, encode_indexed_png, layout, render_png_array,
                                 write_inkml, write_png, write_svg)

LETTER_M = (0.2159, 0.2794)
SVG_NS = "{http://www.w3.org/2000/svg}"
INK = "{%s}" % INKML_NS


def rectangle(w_m: float, h_m: float, centre_m=(0.0, 0.0)) -> list[np.ndarray]:
    cu, cv = centre_m
    return [np.array([[cu - w_m / 2, cv - h_m / 2], [cu + w_m / 2, cv - h_m / 2],
                      [cu + w_m / 2, cv + h_m / 2], [cu - w_m / 2, cv + h_m / 2],
                      [cu - w_m / 2, cv - h_m / 2]])]


def ink_mask(img: np.ndarray) -> np.ndarray:
    return img.min(axis=2) < 128


def test_letter_rectangle_at_true_scale_lands_on_the_page_edges():
    # Deliberately off-centre in plane coordinates: true scale centres the bounding box.
    img = render_png_array(rectangle(*LETTER_M, centre_m=(0.7, -1.3)), PageSpec(page="letter", dpi=100))
    assert img.shape == (1100, 850, 3) and img.dtype == np.uint8
    ink = ink_mask(img)
    cols = np.flatnonzero(ink[550])  # a row through the middle: only the two side edges
    rows = np.flatnonzero(ink[:, 425])
    assert cols.min() <= 2 and cols.max() >= 847 and np.all((cols <= 2) | (cols >= 847))
    assert rows.min() <= 2 and rows.max() >= 1097 and np.all((rows <= 2) | (rows >= 1097))
    assert not ink[5:-5, 5:-5].any()  # blank paper inside
    assert (img[500:600, 400:450] == 255).all()


def test_true_scale_places_a_small_square_at_its_physical_size():
    spec = PageSpec(dpi=100)
    img = render_png_array(rectangle(0.1, 0.05), spec)
    cols = np.flatnonzero(ink_mask(img)[550])
    # 100 mm wide centred on 215.9 mm: edges at 57.95 mm and 157.95 mm = 228.1 px and 621.9 px
    assert abs(cols.min() - 228) <= 2 and abs(cols.max() - 621) <= 2
    lay = layout(rectangle(0.1, 0.05), spec)
    assert lay.scale_mm_per_m == 1000.0 and not lay.outside_page and lay.warnings == ()


def test_v_up_maps_to_the_top_of_the_page():
    stroke = [np.array([[0.0, 0.0], [0.0, 0.05]])]  # a 5 cm stroke going up from the centre
    lay = layout(stroke + [np.array([[0.0, -0.05], [0.0, -0.049]])], PageSpec())
    top = lay.to_page_mm(np.array([[0.0, 0.05]]))[0]
    assert top[1] == pytest.approx(279.4 / 2 - 50.0)


def test_fit_fills_the_margins():
    spec = PageSpec(page="letter", dpi=100, fit=True, margin_mm=10, orientation="portrait")
    lay = layout(rectangle(0.02, 0.01), spec)  # 2:1, so the width is the limit
    assert lay.ink_bbox_mm[0] == pytest.approx(10.0) and lay.ink_bbox_mm[2] == pytest.approx(205.9)
    assert lay.scale_mm_per_m == pytest.approx(195.9 / 0.02)  # mm on paper per m
    cols = np.flatnonzero(ink_mask(render_png_array(rectangle(0.02, 0.01), spec))[550])
    # 10 mm = 39.4 px; 205.9 mm = 810.6 px
    assert abs(cols.min() - 39) <= 2 and abs(cols.max() - 810) <= 2


def test_fit_handles_a_straight_line_with_zero_height():
    lay = layout([np.array([[0.0, 0.3], [0.01, 0.3]])], PageSpec(fit=True, orientation="portrait"))
    assert lay.ink_bbox_mm[2] - lay.ink_bbox_mm[0] == pytest.approx(215.9 - 20.0)
    assert lay.ink_bbox_mm[1] == pytest.approx(279.4 / 2)


@pytest.mark.parametrize("page, size_px", [("letter", (850, 1100)), ("a4", (827, 1169))])
def test_page_sizes(page, size_px):
    img = render_png_array(rectangle(0.01, 0.01), PageSpec(page=page, dpi=100))
    assert (img.shape[1], img.shape[0]) == size_px


def test_auto_orientation_turns_wide_strokes_landscape_only_when_needed():
    wide_that_fits = layout(rectangle(0.15, 0.05), PageSpec())
    assert wide_that_fits.orientation == "portrait"
    wide = layout(rectangle(0.25, 0.15), PageSpec())
    assert wide.orientation == "landscape" and (wide.page_w_mm, wide.page_h_mm) == (279.4, 215.9)
    assert not wide.outside_page and wide.warnings == ()
    assert layout(rectangle(0.15, 0.05), PageSpec(fit=True)).orientation == "landscape"
    forced = layout(rectangle(0.25, 0.15), PageSpec(orientation="portrait"))
    assert forced.orientation == "portrait" and forced.outside_page


def test_too_big_at_true_scale_warns_and_suggests_fit():
    lay = layout(rectangle(0.412, 0.2), PageSpec(orientation="portrait"))
    assert lay.outside_page
    assert lay.warnings == ("strokes are 412 mm wide, wider than the letter portrait page "
                            "(215.9 mm); use --fit",)
    assert not layout(rectangle(0.412, 0.2), PageSpec(orientation="portrait", fit=True)).outside_page


@pytest.mark.parametrize("kwargs, option", [
    ({"page": "a5"}, "--page"), ({"dpi": 0}, "--dpi"), ({"dpi": float("nan")}, "--dpi"),
    ({"dpi": "300"}, "--dpi"), ({"dpi": 100000}, "--dpi"), ({"margin_mm": -1}, "--margin-mm"),
    ({"margin_mm": 200}, "--margin-mm"), ({"ink_width_mm": 0}, "--ink-width-mm"),
    ({"orientation": "sideways"}, "--orientation"), ({"fit": "yes"}, "--fit"),
])
def test_bad_spec_values_raise_usage_error_naming_the_option(kwargs, option):
    with pytest.raises(UsageError) as info:
        PageSpec(**kwargs)
    assert str(info.value).startswith(option + ":") and "\n" not in str(info.value)


def test_the_widest_margin_says_what_it_leaves():
    # "(a a4 page is 210 mm wide: 1 mm is left to draw on)": margins of 104 mm leave 2 mm;
    # and "210 mm wide" was said of a landscape page too, 297 mm wide
    for orientation in ("portrait", "landscape"):
        with pytest.raises(UsageError) as info:
            PageSpec(page="a4", margin_mm=1000, orientation=orientation)
        assert str(info.value) == ("--margin-mm: must be between 0 and 104 (the a4 page's "
                                   "short side is 210 mm: the widest margins leave 2 mm to "
                                   "draw on), got 1000")


def test_a_number_out_of_range_is_quoted_as_typed():
    # "--dpi 0" was answered "got 0.0"
    with pytest.raises(UsageError, match=r"--dpi: must be between 10 and 1200, got 0$"):
        PageSpec(dpi=0.0)
    with pytest.raises(UsageError, match=r"got 1e6$"):
        PageSpec(dpi=1e6)


def test_spec_normalises_case():
    assert PageSpec(page="A4", orientation="Landscape") == PageSpec(page="a4", orientation="landscape")


def test_bad_stroke_shapes_raise_data_error():
    with pytest.raises(DataError, match=r"strokes_m\[1\]"):
        layout([np.zeros((3, 2)), np.zeros((3, 3))], PageSpec())
    with pytest.raises(DataError, match="list"):
        layout(np.zeros((5, 2)), PageSpec())


@pytest.mark.parametrize("strokes", [[], [np.zeros((1, 2))], [np.full((4, 2), np.nan)],
                                     [np.zeros((0, 2))]])
def test_empty_input_gives_a_blank_page_and_a_warning(strokes, tmp_path):
    spec = PageSpec(dpi=50)
    img = render_png_array(strokes, spec)
    assert img.shape == (550, 425, 3) and (img == 255).all()
    lay = write_png(tmp_path / "p.png", strokes, spec)
    assert any("blank" in w for w in lay.warnings)
    assert write_svg(tmp_path / "p.svg", strokes, spec).n_strokes == 0
    assert ET.parse(tmp_path / "p.svg").getroot().findall(f".//{SVG_NS}path") == []
    write_inkml(tmp_path / "p.ink", strokes, spec)
    assert ET.parse(tmp_path / "p.ink").getroot().findall(f"{INK}trace") == []


def test_non_finite_points_split_strokes():
    stroke = np.array([[0, 0], [0.01, 0], [np.nan, 0], [0.02, 0], [0.03, 0], [np.inf, 1],
                       [0.04, 0]], dtype=float)
    lay = layout([stroke], PageSpec())
    assert lay.n_strokes == 2 and lay.n_points == 4  # the lone last point is no stroke


def test_png_file_has_dpi_and_matches_the_array(tmp_path):
    strokes = rectangle(0.05, 0.08)
    spec = PageSpec(dpi=120)
    path = tmp_path / "page.png"
    write_png(path, strokes, spec)
    with Image.open(path) as im:
        assert im.info["dpi"] == pytest.approx((120, 120), abs=0.05)  # stored as px per metre
        assert im.size == (1020, 1320)
        pixels = np.asarray(im.convert("RGB"))
    assert np.array_equal(pixels[:, :, ::-1], render_png_array(strokes, spec))


def test_encode_indexed_png_round_trips():
    index = np.arange(256, dtype=np.uint8).reshape(16, 16)
    palette = np.stack([np.arange(256)] * 3, axis=1)
    from io import BytesIO
    with Image.open(BytesIO(encode_indexed_png(index, palette_rgb=palette, dpi=300))) as im:
        assert im.mode == "P" and np.array_equal(np.asarray(im.convert("L")), index)
        assert im.info["dpi"] == pytest.approx((300, 300), abs=0.01)


def test_svg_size_viewbox_paths_and_coordinates(tmp_path):
    strokes = rectangle(0.1, 0.05) + [np.array([[0.0, 0.0], [0.01, 0.02], [0.02, 0.0]])]
    path = tmp_path / "page.svg"
    lay = write_svg(path, strokes, PageSpec(page="a4", ink_width_mm=0.5))
    root = ET.parse(path).getroot()
    assert root.get("width") == "210mm" and root.get("height") == "297mm"
    assert root.get("viewBox") == "0 0 210 297"
    paths = root.findall(f".//{SVG_NS}path")
    assert len(paths) == lay.n_strokes == 2
    for p in paths:
        assert p.get("fill") == "none" and p.get("stroke-linecap") == "round"
        assert p.get("stroke-linejoin") == "round"
    numbers = np.array(paths[0].get("d").lstrip("M").split(), dtype=float).reshape(-1, 2)
    # The rectangle's bounding box spans u -0.05..0.05 and v -0.025..0.025 (the triangle is
    # inside it), so it sits centred: x 55..155 mm; its first corner (-0.05, -0.025) is the
    # bottom-left, y = 148.5 + 25 mm.
    np.testing.assert_allclose(numbers[0], [55.0, 173.5], atol=0.006)
    np.testing.assert_allclose(numbers[2], [155.0, 123.5], atol=0.006)


def test_inkml_parses_with_one_trace_per_stroke_and_times(tmp_path):
    strokes = [np.array([[0.0, 0.0], [0.01, 0.0], [0.01, 0.01]]), np.array([[0.02, 0.0], [0.03, 0.0]])]
    times = [np.array([0.0, 0.1, 0.2]), np.array([1.0, 1.5])]
    path = tmp_path / "page.inkml"
    write_inkml(path, strokes, PageSpec(), t_s_per_stroke=times)
    root = ET.parse(path).getroot()
    assert root.tag == f"{INK}ink"
    names = [c.get("name") for c in root.iter(f"{INK}channel")]
    assert names == ["X", "Y", "T"]
    assert {c.get("units") for c in root.iter(f"{INK}channel")} == {"mm", "s"}
    traces = root.findall(f"{INK}trace")
    assert len(traces) == 2
    points = [[float(v) for v in p.split()] for p in traces[1].text.split(",")]
    assert len(points) == 2 and points[1][2] == pytest.approx(1.5)
    assert points[1][0] - points[0][0] == pytest.approx(10.0, abs=0.01)  # 1 cm at true scale


def test_inkml_without_times_has_no_t_channel(tmp_path):
    path = tmp_path / "page.inkml"
    write_inkml(path, rectangle(0.05, 0.05), PageSpec())
    root = ET.parse(path).getroot()
    assert [c.get("name") for c in root.iter(f"{INK}channel")] == ["X", "Y"]
    assert len(root.findall(f"{INK}trace")) == 1


def test_inkml_times_must_match_points(tmp_path):
    with pytest.raises(DataError, match=r"t_s_per_stroke\[0\]"):
        write_inkml(tmp_path / "x.inkml", [np.zeros((3, 2))], PageSpec(), t_s_per_stroke=[np.zeros(2)])


def test_unwritable_path_is_a_usage_error(tmp_path):
    with pytest.raises(UsageError, match="cannot write"):
        write_png(tmp_path / "missing" / "p.png", rectangle(0.01, 0.01), PageSpec(dpi=20))


def test_a_page_left_blank_at_true_scale_says_so():
    """A 50-cm circle centred on a letter page passes around it: the page was blank and
    the warning said only 'larger than the page'."""
    angle = np.linspace(0.0, 2.0 * np.pi, 400)
    ring = [0.25 * np.column_stack([np.cos(angle), np.sin(angle)])]
    lay = layout(ring, PageSpec(orientation="portrait"))
    assert lay.warnings == ("strokes are 500 x 500 mm and none of them falls on the letter "
                            "portrait page (215.9 x 279.4 mm): the page is blank; use --fit",)
    assert not ink_mask(render_png_array(ring, PageSpec(orientation="portrait", dpi=30))).any()
    # a stroke that only crosses the page, none of its points on it, is drawn: no such word
    line = [np.array([[-1.0, 0.0], [1.0, 0.01]])]
    assert layout(line, PageSpec()).outside_page
    assert not any("blank" in w for w in layout(line, PageSpec()).warnings)


def test_huge_drift_does_not_crash():
    strokes = [np.array([[0.0, 0.0], [5.0e4, 3.0e4], [0.0, 1.0]])]  # 50 km of dead reckoning
    spec = PageSpec(dpi=30, orientation="portrait")
    img = render_png_array(strokes, spec)
    assert img.shape == (330, 255, 3) and ink_mask(img).any()
    assert layout(strokes, spec).warnings[0].startswith("strokes are 50000000 x 30000000 mm")


def test_big_pages_fall_back_to_opencv_antialiasing_with_the_same_geometry(monkeypatch):
    import handfuse_app.render as render

    strokes = rectangle(0.1, 0.05)
    supersampled = ink_mask(render_png_array(strokes, PageSpec(dpi=100)))
    monkeypatch.setattr(render, "_SUPERSAMPLE_BUDGET_PX", 1.0)  # every page is "too big"
    direct = render_png_array(strokes, PageSpec(dpi=100))
    assert direct.dtype == np.uint8 and 0 < direct.min() < 128  # ink, anti-aliased edges
    cols_a, cols_b = np.flatnonzero(supersampled[550]), np.flatnonzero(ink_mask(direct)[550])
    assert abs(cols_a.min() - cols_b.min()) <= 1 and abs(cols_a.max() - cols_b.max()) <= 1


def test_inkml_times_stay_with_their_points_across_a_nan_split(tmp_path):
    stroke = np.array([[0.0, 0.0], [0.01, 0.0], [np.nan, np.nan], [0.02, 0.0], [0.03, 0.0]])
    path = tmp_path / "split.inkml"
    write_inkml(path, [stroke], PageSpec(), t_s_per_stroke=[np.array([0.0, 0.1, 0.2, 0.3, 0.4])])
    traces = ET.parse(path).getroot().findall(f"{INK}trace")
    t_values = [[float(p.split()[2]) for p in tr.text.split(",")] for tr in traces]
    assert t_values == [[0.0, 0.1], [0.3, 0.4]]


def _coarse_circle(radius_m=0.05, samples=16, rate_hz=50.0):
    """A circle sampled like 50-Hz air drawing: 16 samples per turn, times given."""
    t = np.arange(samples + 1) / rate_hz
    angle = 2 * np.pi * t / t[-1]
    return [radius_m * np.column_stack([np.cos(angle), np.sin(angle)])], [t]


def _svg_points_mm(path) -> np.ndarray:
    d = ET.parse(path).getroot().find(f"{SVG_NS}g").find(f"{SVG_NS}path").get("d")
    return np.array(d[1:].split(), dtype=float).reshape(-1, 2)


def test_timed_strokes_are_drawn_as_curves_through_their_samples(tmp_path):
    strokes, times = _coarse_circle()
    spec = PageSpec()
    write_svg(tmp_path / "plain.svg", strokes, spec)
    write_svg(tmp_path / "timed.svg", strokes, spec, t_s_per_stroke=times)
    plain = _svg_points_mm(tmp_path / "plain.svg")
    curve = _svg_points_mm(tmp_path / "timed.svg")
    centre = np.array(layout(strokes, spec).to_page_mm(np.zeros((1, 2))))[0]

    def radius_error_mm(points, between):
        # chords: the midpoints between samples are where a polyline cuts inside the circle
        pts = (points[:-1] + points[1:]) / 2 if between else points
        return np.max(np.abs(np.linalg.norm(pts - centre, axis=1) - 50.0))

    assert len(plain) == 17 and radius_error_mm(plain, between=True) > 0.9  # faceted
    assert len(curve) > 100 and radius_error_mm(curve, between=True) < 0.1
    # the samples themselves are on the curve, unchanged
    assert all(np.min(np.linalg.norm(curve - p, axis=1)) < 0.01 for p in plain)


def test_strokes_without_times_keep_their_corners(tmp_path):
    # a polygon is a polygon: only points with times are joined by a curve
    write_svg(tmp_path / "r.svg", rectangle(0.1, 0.1), PageSpec())
    assert len(_svg_points_mm(tmp_path / "r.svg")) == 5


def test_png_of_timed_strokes_has_ink_on_the_curve_not_the_chords():
    strokes, times = _coarse_circle()
    spec = PageSpec(dpi=300)
    lay = layout(strokes, spec)
    img = render_png_array(strokes, spec, t_s_per_stroke=times)
    # the middle of an arc between two samples: on the circle, 0.96 mm outside the chord
    angle = np.pi / 16
    on_arc = lay.to_page_mm(np.array([[0.05 * np.cos(angle), 0.05 * np.sin(angle)]]))[0]
    on_chord = lay.to_page_mm(np.array([[0.05 * np.cos(angle) * np.cos(angle),
                                         0.05 * np.sin(angle) * np.cos(angle)]]))[0]
    ink = ink_mask(img)
    row_col = [tuple(np.floor(mm * 300 / 25.4).astype(int))[::-1] for mm in (on_arc, on_chord)]
    assert ink[row_col[0]] and not ink[row_col[1]]
