"""The comparison figure: a valid image of the promised size, for full and minimal inputs."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from handfuse_app.errors import DataError, UsageError
from handfuse_app.plotting import _limits, plot_comparison


def square_track(n: int = 2000, rate_hz: float = 100.0):
    t = np.arange(n) / rate_hz
    phase = 2 * np.pi * t / t[-1]
    pos = np.c_[0.1 * np.cos(phase), 0.02 * np.sin(3 * phase), 1.5 + 0.1 * np.sin(phase)]
    return t, pos


def test_full_figure_is_a_png_of_the_expected_size_and_reports_clipping(tmp_path):
    t, truth = square_track()
    rng = np.random.default_rng(3)
    fused = truth + rng.normal(0, 0.002, truth.shape)
    imu = truth + np.c_[0.05 * t**2, -0.02 * t**2, 0.0 * t]  # drifts off in x and y only
    kinect_t = t[::3]
    kinect = truth[::3] + rng.normal(0, 0.005, (len(kinect_t), 3))
    kinect[100:150] = np.nan
    path = tmp_path / "cmp.png"
    info = plot_comparison(path, t_s=t, fused_m=fused, imu_only_m=imu, kinect_t_s=kinect_t,
                           kinect_m=kinect, occlusions_s=[(3.0, 4.5)],
                           plane_strokes_m=[truth[:, [0, 2]]], truth_t_s=t, truth_m=truth,
                           title="rectangle", figsize_in=(10, 6), dpi=80)
    assert info == {"imu_clipped": True}
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        assert im.format == "PNG" and im.size == (800, 480)
        pixels = np.asarray(im.convert("RGB")).astype(int)
    # The thesis colours are there: fused blue (tab:blue = 31, 119, 180) and Kinect red.
    assert (np.abs(pixels - [31, 119, 180]).sum(axis=2) < 30).sum() > 500
    assert (np.abs(pixels - [214, 39, 40]).sum(axis=2) < 30).sum() > 200


def test_minimal_inputs_do_not_crash(tmp_path):
    t, truth = square_track(500)
    path = tmp_path / "min.png"
    info = plot_comparison(path, t_s=t, fused_m=truth, imu_only_m=None, kinect_t_s=None,
                           kinect_m=None, occlusions_s=[], plane_strokes_m=None, dpi=50)
    assert info == {"imu_clipped": False}
    with Image.open(path) as im:
        assert im.size == (650, 400)


def test_imu_inside_the_range_is_not_marked_clipped(tmp_path):
    t, truth = square_track(300)
    info = plot_comparison(tmp_path / "x.png", t_s=t, fused_m=truth, imu_only_m=truth + 0.001,
                           occlusions_s=[], dpi=30)
    assert info == {"imu_clipped": False}


def test_empty_and_nan_inputs_still_make_a_figure(tmp_path):
    plot_comparison(tmp_path / "empty.png", t_s=[], fused_m=np.zeros((0, 3)), plane_strokes_m=[],
                    dpi=30)
    plot_comparison(tmp_path / "nan.svg", t_s=np.arange(5.0), fused_m=np.full((5, 3), np.nan),
                    dpi=30)
    assert (tmp_path / "empty.png").stat().st_size > 0
    assert (tmp_path / "nan.svg").read_text().lstrip().startswith("<?xml")


@pytest.mark.parametrize("title", ["$\\foo$", "$^$", "a $ b"])
def test_a_title_with_dollar_signs_is_text_not_mathtext(tmp_path, title):
    t, truth = square_track(300)
    path = tmp_path / "title.svg"
    plot_comparison(path, t_s=t, fused_m=truth, occlusions_s=[], title=title, dpi=30)
    assert f"<!-- {title} -->" in path.read_text()  # matplotlib names each text it draws


def test_limits_cover_the_reference_data_with_a_margin():
    lo, hi = _limits([np.array([0.0, 10.0, np.nan]), np.array([-2.0, 5.0])])
    assert lo < -2.0 and hi > 10.0 and hi - lo == pytest.approx(12.0 * 1.16)
    assert _limits([np.array([np.nan])]) is None
    lo, hi = _limits([np.array([3.0, 3.0])])  # constant: at least 1 cm of span
    assert hi - lo > 1.0 and lo < 3.0 < hi


def test_bad_shapes_name_the_argument(tmp_path):
    t, truth = square_track(100)
    with pytest.raises(DataError, match="imu_only_m"):
        plot_comparison(tmp_path / "x.png", t_s=t, fused_m=truth, imu_only_m=truth[:50])
    with pytest.raises(DataError, match="kinect_t_s"):
        plot_comparison(tmp_path / "x.png", t_s=t, fused_m=truth, kinect_m=truth)
    with pytest.raises(DataError, match=r"occlusions_s\[0\]"):
        plot_comparison(tmp_path / "x.png", t_s=t, fused_m=truth, occlusions_s=[(2.0, 1.0)])


def test_unwritable_path_is_a_usage_error(tmp_path):
    t, truth = square_track(100)
    with pytest.raises(UsageError, match="cannot write"):
        plot_comparison(tmp_path / "no" / "x.png", t_s=t, fused_m=truth, dpi=20)


def test_a_long_legend_entry_does_not_squeeze_the_time_axes(tmp_path, monkeypatch):
    """'Kinect (taken 56 ms before its stamps)' over the time axes made the layout narrow
    them by a third, leaving a wide gap before the writing plane."""
    from matplotlib.figure import Figure

    widths = {}
    save = Figure.savefig

    def measure(fig, path, **kwargs):
        save(fig, path, **kwargs)  # the layout is done on drawing
        widths[path.name] = fig.axes[0].get_position().width

    monkeypatch.setattr(Figure, "savefig", measure)
    t = np.linspace(0, 10, 500)
    track = np.column_stack([np.sin(t), np.cos(t), t / 10]) * 0.1
    for name, label in (("short.png", "Kinect"),
                        ("long.png", "Kinect (taken 56 ms before its stamps)")):
        plot_comparison(tmp_path / name, t_s=t, fused_m=track, imu_only_m=track,
                        kinect_t_s=t, kinect_m=track, truth_t_s=t, truth_m=track,
                        occlusions_s=[(2.0, 3.0)], kinect_label=label, title="t")
    assert widths["long.png"] == pytest.approx(widths["short.png"], rel=0.01), widths


def test_a_pdf_figure_embeds_truetype_not_type3_fonts(tmp_path):
    """matplotlib's default writes its text as Type 3 fonts, which the PDF checks of
    conferences and journals (IEEE PDF eXpress, ACM's) refuse: a figure from plot --out
    fig.pdf could not go into a paper as it was."""
    t, truth = square_track(300)
    path = tmp_path / "fig.pdf"
    plot_comparison(path, t_s=t, fused_m=truth, title="words", dpi=30)
    data = path.read_bytes()  # matplotlib writes its font dictionaries uncompressed
    # TrueType outlines, whole or as a composite (CID) font, embedded
    assert data.startswith(b"%PDF") and (b"/Subtype /TrueType" in data
                                         or b"/Subtype /CIDFontType2" in data)
    assert b"/FontFile2" in data and b"/Type3" not in data
