"""`handfuse-capture demo` (what `make demo` runs): outputs, accuracy line, owning its directory."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import pytest

from conftest import run_cli

OUTPUTS = ("page.png", "page.svg", "trajectory.csv", "comparison.png", "session/imu.csv",
           "session/kinect.csv", "session/truth.csv", "session/meta.json")


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    done = run_cli("demo", "--out", out)
    return out, done


def test_demo_writes_everything_and_says_where(demo):
    import cv2

    out, done = demo
    assert done.returncode == 0, done.stderr
    for name in OUTPUTS:
        assert (out / name).stat().st_size > 0, name
        # every output is named in what the demo prints (the session by its directory)
        shown = str(out / name) if "/" not in name else str(out / "session")
        assert shown in done.stdout, name
    page = cv2.imread(str(out / "page.png"))
    assert page.shape == (1650, 1275, 3)  # letter at 150 dpi
    svg = ET.parse(out / "page.svg").getroot()
    assert svg.get("viewBox") == "0 0 215.9 279.4"
    assert len(svg.findall(".//{http://www.w3.org/2000/svg}path")) >= 1
    assert cv2.imread(str(out / "comparison.png")) is not None


def test_demo_accuracy_line(demo):
    _, done = demo
    lines = [ln for ln in done.stdout.splitlines() if ln.startswith("accuracy vs ground truth")]
    assert len(lines) == 1
    # the simulated rectangle is the US-letter page border
    assert "true 21.6 x 27.9 cm" in lines[0]
    fused, kinect = (float(v) for v in re.findall(
        r"fused ([\d.]+) cm, Kinect alone ([\d.]+) cm", lines[0])[0])
    assert 0.0 < fused < 10.0 and 0.0 < kinect < 20.0


def test_demo_rerun_replaces_only_its_own_files(demo):
    out, first = demo
    assert first.returncode == 0, first.stderr
    mine = out / "notes.txt"
    mine.write_text("keep me")
    again = run_cli("demo", "--out", out)
    assert again.returncode == 0, again.stderr
    assert mine.read_text() == "keep me"
    assert all((out / name).exists() for name in OUTPUTS)


def test_demo_refuses_a_directory_it_did_not_write(tmp_path):
    (tmp_path / "thesis.tex").write_text("precious")
    done = run_cli("demo", "--out", tmp_path)
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1 and str(tmp_path) in done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["thesis.tex"]


def test_demo_refuses_a_stranger_in_its_session_dir(demo):
    out, _ = demo
    stranger = out / "session" / "mine.csv"
    stranger.write_text("x")
    try:
        done = run_cli("demo", "--out", out)
        assert done.returncode == 2 and "mine.csv" in done.stderr
        assert (out / "page.png").exists()  # nothing was deleted
    finally:
        stranger.unlink()
