"""`handfuse-capture export` run as a user would: outputs, page sizes, scale, errors."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from conftest import run_cli, shared_data

SVG_NS = "{http://www.w3.org/2000/svg}"
INKML_NS = "{http://www.w3.org/2003/InkML}"
RECT_W_M, RECT_H_M = 0.20, 0.10


def _rectangle(t_s: np.ndarray) -> np.ndarray:
    """A 20 x 10 cm rectangle on a desk (Kinect xz plane) traced at constant speed in 8 s
    after a 1-s rest, then at rest again."""
    w, h = RECT_W_M, RECT_H_M
    s = np.clip((t_s - 1.0) / 8.0, 0.0, 1.0) * 2 * (w + h)
    u = np.select([s < w, s < w + h, s < 2 * w + h], [s, w, w - (s - w - h)], 0.0)
    v = np.select([s < w, s < w + h, s < 2 * w + h], [0.0, s - w, h], h - (s - 2 * w - h))
    return np.column_stack([u, np.full_like(u, -0.3), 2.0 + v])


def write_session(path, *, lost_frames=()):
    """imu.csv (a still sensor) and kinect.csv (the rectangle at 30 Hz) in ``path``."""
    path.mkdir(parents=True, exist_ok=True)
    t_imu = np.arange(0.0, 10.0, 1 / 200.0)
    rows = "\n".join(f"{t:.6f},0,0,1,0,0,0" for t in t_imu)
    (path / "imu.csv").write_text("# hand-made for tests\nt,ax,ay,az,gx,gy,gz\n" + rows + "\n")
    t_k = np.arange(0.0, 10.0, 1 / 30.0)
    lines = []
    for i, (t, p) in enumerate(zip(t_k, _rectangle(t_k))):
        lines.append(f"{t:.6f},,,,0" if i in lost_frames else
                     f"{t:.6f},{p[0]:.6f},{p[1]:.6f},{p[2]:.6f},2")
    (path / "kinect.csv").write_text("t,x,y,z,state\n" + "\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    return write_session(tmp_path_factory.mktemp("export") / "rect")


def _svg_paths(path):
    root = ET.parse(path).getroot()
    return root, root.findall(f".//{SVG_NS}path")


def _path_points(element) -> np.ndarray:
    return np.array(re.findall(r"-?\d+(?:\.\d+)?", element.get("d")), float).reshape(-1, 2)


def _pen_runs(csv_path) -> int:
    """Pen-down runs of 2+ rows in an exported trajectory.csv: the strokes a page shows."""
    lines = [ln for ln in csv_path.read_text().splitlines() if not ln.startswith("#")]
    header = lines[0].split(",")
    pen = np.array([int(ln.split(",")[header.index("pen")]) for ln in lines[1:]])
    edges = np.diff(np.concatenate([[0], pen, [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return int(np.sum(stops - starts >= 2))


def test_all_outputs_true_scale(session, tmp_path):
    import cv2

    out = {k: tmp_path / f"page.{k}" for k in ("png", "svg", "inkml", "csv")}
    done = run_cli("export", session, "--png", out["png"], "--svg", out["svg"], "--inkml",
                   out["inkml"], "--csv", out["csv"], "--dpi", "100", "--all-points",
                   "--orientation", "portrait")
    assert done.returncode == 0, done.stderr
    for path in out.values():
        assert path.stat().st_size > 0
        assert str(path) in done.stdout
    assert "pipeline default" in done.stdout
    image = cv2.imread(str(out["png"]))
    assert image.shape == (1100, 850, 3)  # letter at 100 dpi: 8.5 x 11 in
    assert image.min() < 100  # there is ink
    root, paths = _svg_paths(out["svg"])
    assert root.get("viewBox") == "0 0 215.9 279.4" and root.get("width") == "215.9mm"
    assert len(paths) == 1  # --all-points: the whole track is one stroke
    points = _path_points(paths[0])
    extent_mm = points.max(axis=0) - points.min(axis=0)
    # true scale: the 20 x 10 cm rectangle is 200 x 100 mm on paper (fusion noise aside)
    assert extent_mm == pytest.approx([RECT_W_M * 1000, RECT_H_M * 1000], abs=6.0)
    traces = ET.parse(out["inkml"]).getroot().findall(f"{INKML_NS}trace")
    assert len(traces) == 1
    header = [ln for ln in out["csv"].read_text().splitlines() if not ln.startswith("#")][0]
    assert header.startswith("t,x,y,z")


def test_fit_a4_fills_page(session, tmp_path):
    svg = tmp_path / "fit.svg"
    done = run_cli("export", session, "--svg", svg, "--page", "a4", "--fit", "--margin-mm",
                   "20", "--all-points", "--orientation", "landscape")
    assert done.returncode == 0, done.stderr
    root, paths = _svg_paths(svg)
    assert root.get("viewBox") == "0 0 297 210"
    points = _path_points(paths[0])
    extent_mm = points.max(axis=0) - points.min(axis=0)
    # 2:1 rectangle in 257 x 170 mm of room: the width is the limit
    assert extent_mm[0] == pytest.approx(297 - 40, abs=0.1)
    assert extent_mm[1] == pytest.approx((297 - 40) / 2, rel=0.08)


def test_utd_trial_paths_match_pen_strokes(tmp_path):
    import cv2

    inertial = shared_data("utd-mhad", "a9_s1_t1_inertial.mat")
    skeleton = shared_data("utd-mhad", "a9_s1_t1_skeleton.mat")
    png, svg, csv = tmp_path / "a9.png", tmp_path / "a9.svg", tmp_path / "a9.csv"
    done = run_cli("export", "--utd", inertial, skeleton, "--png", png, "--svg", svg, "--csv",
                   csv, "--page", "a4", "--dpi", "72", "--fit", "--orientation", "portrait")
    assert done.returncode == 0, done.stderr
    image = cv2.imread(str(png))
    assert image.shape == (842, 595, 3)  # A4 at 72 dpi
    _, paths = _svg_paths(svg)
    assert len(paths) == _pen_runs(csv) >= 1
    assert f"{len(paths)} stroke{'' if len(paths) == 1 else 's'}," in done.stdout


def test_plane_override_and_page_warning(session, tmp_path):
    svg = tmp_path / "x.svg"
    # the desk rectangle seen on the plane normal to z (the camera's xy plane) is a line
    # 20 cm wide; at true scale it fits the page, but it is drawn edge-on, which is said
    # (it was drawn without a word)
    done = run_cli("export", session, "--svg", svg, "--plane", "z", "--all-points")
    assert done.returncode == 0, done.stderr
    extent_mm = np.ptp(_path_points(_svg_paths(svg)[1][0]), axis=0)
    assert extent_mm[0] == pytest.approx(RECT_W_M * 1000, abs=6.0)
    assert extent_mm[1] < 20.0
    warnings = [line for line in done.stderr.splitlines() if line.startswith("warning")]
    assert len(warnings) == 1 and "--plane z: the writing lies" in warnings[0]
    assert "edge-on" in warnings[0]
    # on the desk's own plane (normal y) no such warning
    done = run_cli("export", session, "--svg", tmp_path / "y.svg", "--plane", "y", "--fit")
    assert done.returncode == 0 and "edge-on" not in done.stderr, done.stderr


def test_oversized_strokes_warn(tmp_path):
    inertial = shared_data("utd-mhad", "a9_s1_t1_inertial.mat")
    skeleton = shared_data("utd-mhad", "a9_s1_t1_skeleton.mat")
    # in-the-air motions span more than a page: true scale says so on stderr
    done = run_cli("export", "--utd", inertial, skeleton, "--svg", tmp_path / "big.svg",
                   "--all-points", "--page", "a4")
    assert done.returncode == 0, done.stderr
    warnings = [ln for ln in done.stderr.splitlines() if ln]
    assert warnings and all(ln.startswith("warning: ") for ln in warnings)
    assert "--fit" in warnings[0]


def test_existing_output_is_not_overwritten(session, tmp_path):
    png = tmp_path / "page.png"
    png.write_bytes(b"mine")
    done = run_cli("export", session, "--png", png)
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0 and "--png" in done.stderr and str(png) in done.stderr
    assert png.read_bytes() == b"mine"
    forced = run_cli("export", session, "--png", png, "--force")
    assert forced.returncode == 0, forced.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("flags, named", [
    ((), "--png"),  # no output at all
    (("--png", "{d}/p.png", "--dpi", "0"), "--dpi"),
    (("--png", "{d}/p.png", "--dpi", "many"), "--dpi"),
    (("--svg", "{d}/p.svg", "--page", "a3"), "--page"),
    (("--svg", "{d}/p.svg", "--fit", "--margin-mm", "-1"), "--margin-mm"),
    (("--svg", "{d}/p.svg", "--margin-mm", "5"), "--margin-mm: only used with --fit"),
    (("--svg", "{d}/p.svg", "--ink-width-mm", "0"), "--ink-width-mm"),
    (("--svg", "{d}/p.svg", "--plane", "w"), "--plane"),
    (("--svg", "{d}/no/such/dir/p.svg",), "--svg"),
    (("--svg", "{d}/p.svg", "--csv", "{d}/p.svg"), "--csv"),
    (("--svg", "{d}/p.svg", "--jobs", "2"), "--jobs"),
    (("--svg", "{d}/p.svg", "--formats", "png"), "--formats"),
    (("--png", "{d}/page.jpg",),
     "--png {d}/page.jpg: the file would hold PNG; name it {d}/page.png"),
    (("--svg", "{d}/page.png",), "--svg"),
])
def test_bad_flags_one_line(session, tmp_path, flags, named):
    args = [f.format(d=tmp_path) for f in flags]
    named = named.format(d=tmp_path)
    done = run_cli("export", session, *args)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and named in lines[0], done.stderr
    assert "Traceback" not in done.stderr
    assert not list(tmp_path.iterdir())  # nothing half-written


def test_bad_input_files_one_line(tmp_path):
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "imu.csv").write_text("t,ax,ay\n0,1,2\n")
    done = run_cli("export", broken, "--png", tmp_path / "p.png")
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "imu.csv" in lines[0] and "Traceback" not in done.stderr
    not_mat = tmp_path / "x_inertial.mat"
    not_mat.write_text("not a mat file")
    done = run_cli("export", "--utd", not_mat, not_mat, "--svg", tmp_path / "p.svg")
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1 and str(not_mat) in done.stderr
    assert not (tmp_path / "p.png").exists() and not (tmp_path / "p.svg").exists()


def test_an_input_is_named_by_the_path_given(session, tmp_path):
    """'export runs/monday/alone' said 'alone: no Kinect track', the directory's last part
    (and 'fuse --imu .../imu.csv' said 'imu: ...'): other messages name the path given."""
    import shutil

    alone = tmp_path / "runs" / "monday" / "alone"
    alone.mkdir(parents=True)
    shutil.copy(session / "imu.csv", alone)
    done = run_cli("export", "runs/monday/alone", "--svg", "p.svg", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "warning: runs/monday/alone: no Kinect track: " in done.stderr
    done = run_cli("fuse", "--imu", "runs/monday/alone/imu.csv", "--out", "t.csv", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "warning: runs/monday/alone/imu.csv: no Kinect track: " in done.stderr
    kinect_only = tmp_path / "runs" / "kinect"
    kinect_only.mkdir()
    shutil.copy(session / "kinect.csv", kinect_only)
    done = run_cli("plot", "runs/kinect", "--out", "k.png", cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr == ("handfuse-capture plot: runs/kinect: no IMU data; fusion needs at "
                           "least imu.csv\n")


def test_one_svg_path_per_pen_stroke_with_an_occlusion(tmp_path):
    session = write_session(tmp_path / "lost", lost_frames=range(120, 150))  # 1 s lost
    svg, csv = tmp_path / "p.svg", tmp_path / "p.csv"
    done = run_cli("export", session, "--svg", svg, "--csv", csv)
    assert done.returncode == 0, done.stderr
    _, paths = _svg_paths(svg)
    assert len(paths) == _pen_runs(csv)


def test_plane_fit_matches_the_default_pipelines_plane(session, tmp_path):
    # the default pipeline fits the plane itself; --plane fit refits it on the same track
    extents = []
    for flags in ((), ("--plane", "fit")):
        svg = tmp_path / f"p{len(flags)}.svg"
        done = run_cli("export", session, "--svg", svg, "--all-points", *flags)
        assert done.returncode == 0, done.stderr
        extents.append(np.ptp(_path_points(_svg_paths(svg)[1][0]), axis=0))
    assert extents[1] == pytest.approx(extents[0], abs=0.5)


def test_page_csv_is_the_live_pages_track_and_evaluate_scores_it(tmp_path):
    """--page-csv writes the track a live page is drawn from (the causal rows smoothed over
    the whole run), which evaluate scores: simulated words' page gets its strokes right
    where the causal rows, lagging and jittering, do not; offline it is the --csv."""
    session = tmp_path / "words"
    assert run_cli("simulate", "--shape", "words", "--seed", "1", "--out", session).returncode == 0
    rows, page = tmp_path / "rows.csv", tmp_path / "page.csv"
    done = run_cli("export", session, "--mode", "live", "--csv", rows, "--page-csv", page)
    assert done.returncode == 0, done.stderr
    assert f"wrote {page}" in done.stdout
    assert "page track" in page.read_text().splitlines()[0]

    def f1(track):
        scored = run_cli("evaluate", track, session, "--json")
        assert scored.returncode == 0, scored.stderr
        import json
        return json.loads(scored.stdout)["pen_f1"]

    assert f1(page) > 0.9 > f1(rows)
    offline_rows, offline_page = tmp_path / "off.csv", tmp_path / "off_page.csv"
    done = run_cli("export", session, "--csv", offline_rows, "--page-csv", offline_page)
    assert done.returncode == 0, done.stderr
    assert offline_rows.read_text().splitlines()[1:] == offline_page.read_text().splitlines()[1:]
    again = run_cli("export", session, "--page-csv", offline_page)
    assert again.returncode == 2 and "--page-csv" in again.stderr
    misnamed = run_cli("export", session, "--page-csv", tmp_path / "page.txt")
    assert misnamed.returncode == 2
    assert f"would hold CSV; name it {tmp_path / 'page.csv'}" in misnamed.stderr


def test_the_thesis_presets_fixed_plane_warns_of_writing_in_the_air(tmp_path):
    """The thesis preset draws on the Kinect's xz plane: writing in the air facing the
    camera came out as a zig-zag seen from above without a word, and --plane z, which
    draws it face-on, was the one warned of."""
    session = tmp_path / "air"
    assert run_cli("simulate", "--shape", "words", "--seed", "1", "--plane", "air",
                   "--out", session).returncode == 0
    done = run_cli("export", session, "--pipeline", "thesis", "--png", tmp_path / "a.png")
    assert done.returncode == 0, done.stderr
    assert "warning: the thesis pipeline draws on the plane normal to the Kinect's y axis" \
        in done.stderr and "edge-on; --plane fit draws it on the writing's own" in done.stderr
    for plane in ("z", "fit"):
        done = run_cli("export", session, "--pipeline", "thesis", "--plane", plane, "--png",
                       tmp_path / f"{plane}.png")
        assert done.returncode == 0 and "edge-on" not in done.stderr, done.stderr
    done = run_cli("export", session, "--png", tmp_path / "d.png")  # the default fits
    assert done.returncode == 0 and "edge-on" not in done.stderr, done.stderr


@pytest.mark.parametrize("trial", ["a8_s1_t2", "a9_s1_t2"])
def test_the_thesis_preset_warns_of_every_utd_trial_it_draws_edge_on(tmp_path, trial):
    """29 of the 31 UTD-MHAD trials were warned of; these two, as edge-on, were not: a
    plane through their whole thesis track, approach and retreat too, lay 59-60 degrees
    off xz (the default preset's fit: 84-90)."""
    inertial = shared_data("utd-mhad", f"{trial}_inertial.mat")
    skeleton = shared_data("utd-mhad", f"{trial}_skeleton.mat")
    done = run_cli("export", "--utd", inertial, skeleton, "--pipeline", "thesis", "--fit",
                   "--png", tmp_path / "t.png")
    assert done.returncode == 0, done.stderr
    assert "edge-on; --plane fit draws it on the writing's own" in done.stderr, done.stderr


def test_out_dir_without_batch_is_named_before_no_output(tmp_path):
    # 'no output: give at least one of --png, ...' to a user who gave --out-dir, not --batch
    session = tmp_path / "s"
    assert run_cli("simulate", "--out", session).returncode == 0
    done = run_cli("export", session, "--out-dir", tmp_path / "pages")
    assert done.returncode == 2
    assert done.stderr.strip() == "handfuse-capture export: --out-dir: only used with --batch"
