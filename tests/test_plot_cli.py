"""`handfuse-capture plot` run as a user would, and the IMU-only dead reckoning behind it."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import run_cli, shared_data
from handfuse_app.deadreckon import integrate_position


def test_dead_reckoning_constant_acceleration():
    # p = p0 + a t^2 / 2 from rest; the trapezoid rule is exact for a linear velocity
    t = np.linspace(0.0, 2.0, 401)
    acc = np.tile([0.5, 0.0, -1.0], (t.size, 1))
    pos = integrate_position(t_s=t, acc_mps2=acc, start_pos_m=[1.0, 2.0, 3.0])
    assert pos[-1] == pytest.approx([1.0 + 0.25 * 4, 2.0, 3.0 - 0.5 * 4], abs=1e-9)


def test_dead_reckoning_start_index_and_no_acceleration():
    t = np.arange(10) * 0.01
    pos = integrate_position(t_s=t, acc_mps2=None, start_pos_m=[0.1, 0.2, 0.3], start_index=4)
    assert np.isnan(pos[:4]).all()
    assert pos[4:] == pytest.approx(np.tile([0.1, 0.2, 0.3], (6, 1)))


def test_plot_utd_trial(tmp_path):
    import cv2

    inertial = shared_data("utd-mhad", "a11_s1_t1_inertial.mat")
    skeleton = shared_data("utd-mhad", "a11_s1_t1_skeleton.mat")
    out = tmp_path / "fig.png"
    done = run_cli("plot", "--utd", inertial, skeleton, "--out", out, "--title", "triangle")
    assert done.returncode == 0, done.stderr
    image = cv2.imread(str(out))
    assert image.shape == (800, 1300, 3)  # plot_comparison's 13 x 8 in at 100 dpi
    assert str(out) in done.stdout and " stroke" in done.stdout


def test_plot_simulated_session_with_occlusions(tmp_path):
    session = tmp_path / "sim"
    made = run_cli("simulate", "--out", session, "--seed", "3", "--outages", "2")
    assert made.returncode == 0, made.stderr
    out = tmp_path / "fig.svg"
    done = run_cli("plot", session, "--out", out)
    assert done.returncode == 0, done.stderr
    assert "2 Kinect outages" in done.stdout
    text = out.read_text()
    assert text.lstrip().startswith("<?xml") and "</svg>" in text


def test_live_imu_only_curve_starts_where_the_live_alignment_began():
    """Live, the acceleration in the Kinect frame is zero until the first alignment fit:
    the IMU-only curve stood still there and read as a perfect IMU (a simulated triangle
    for its first 6 s while the wrist moved 27 cm)."""
    from handfuse_app.deadreckon import from_signals
    from handfuse_app.inputs import fuse
    from handfuse_app.simulator import simulate_session

    rec = simulate_session(shape="triangle", seed=3, duration_s=12.0)
    signals = fuse(rec, pipeline_name="live").signals
    aligned = signals.diagnostics["live_aligned_from"][0]
    assert aligned > 0
    curve = from_signals(signals)
    drawn = np.flatnonzero(np.all(np.isfinite(curve), axis=1))
    assert drawn[0] >= aligned and np.isnan(curve[:aligned]).all()
    offline = from_signals(fuse(rec, pipeline_name="default").signals)
    assert np.isfinite(offline[aligned // 2]).all()  # offline it starts at the first frame


def test_the_figure_summary_names_what_the_figure_leaves_out():
    from handfuse_app.commands.plot import figure_text

    facts = dict(strokes=1, occlusions=None, imu_flat=False, imu_from_s=None,
                 imu_clipped=False)
    assert figure_text(facts, live=True) == "1 stroke, no Kinect: live mode gives no positions"
    assert "the IMU's dead reckoning" in figure_text(facts, live=False)
    facts.update(occlusions=1, imu_from_s=1.04, imu_clipped=True)
    assert figure_text(facts, live=True) == (
        "1 stroke, 1 Kinect outage; IMU-only curve from 1.0 s (where the live alignment "
        "began), clipped to the axes as it drifts off")


def test_live_without_a_kinect_says_there_are_no_positions(tmp_path):
    """The warning said 'positions are IMU dead reckoning' over rows with no position, and
    numpy's All-NaN warning leaked from the plane of a track with none."""
    session = tmp_path / "sim"
    assert run_cli("simulate", "--out", session, "--seed", "1").returncode == 0
    (session / "kinect.csv").unlink()
    done = run_cli("plot", "--imu", session / "imu.csv", "--mode", "live", "--out",
                   tmp_path / "f.png")
    assert done.returncode == 0, done.stderr
    assert "live mode gives no positions" in done.stderr and "dead reckoning" not in \
        done.stderr.split("live mode gives no positions")[0]
    assert "RuntimeWarning" not in done.stderr
    assert "0 strokes, no Kinect: live mode gives no positions" in done.stdout


def test_plot_refuses_to_overwrite_and_bad_suffix(tmp_path):
    inertial = shared_data("utd-mhad", "a8_s1_t1_inertial.mat")
    skeleton = shared_data("utd-mhad", "a8_s1_t1_skeleton.mat")
    out = tmp_path / "fig.png"
    out.write_bytes(b"keep")
    done = run_cli("plot", "--utd", inertial, skeleton, "--out", out)
    assert done.returncode == 2 and out.read_bytes() == b"keep"
    assert len(done.stderr.strip().splitlines()) == 1 and "--out" in done.stderr
    done = run_cli("plot", "--utd", inertial, skeleton, "--out", tmp_path / "fig.gif")
    assert done.returncode == 2 and "fig.gif" in done.stderr
    assert "Traceback" not in done.stderr


def test_plot_needs_out(tmp_path):
    done = run_cli("plot", tmp_path)
    assert done.returncode == 2 and "--out" in done.stderr


def test_the_title_names_a_pipeline_file_as_the_summary_line_does(tmp_path, monkeypatch):
    """With --pipeline mine.yaml the summary said 'pipeline default (mine.yaml, offline)'
    and the figure's title only 'pipeline default (offline)'."""
    import shutil

    from handfuse_app import plotting
    from handfuse_app.commands.plot import write_comparison
    from handfuse_app.inputs import fuse
    from handfuse_app.report import summary_line
    from handfuse_app.simulator import simulate_session
    from pipelines.engine import PRESET_DIR

    mine = tmp_path / "mine.yaml"
    shutil.copy(PRESET_DIR / "default.yaml", mine)  # a copy calls itself 'default' too
    result = fuse(simulate_session(shape="triangle", seed=0, duration_s=6.0),
                  pipeline_name=str(mine))
    titles = []

    def plot_comparison(path, *, title, **_):
        titles.append(title)
        return {"imu_clipped": False}

    monkeypatch.setattr(plotting, "plot_comparison", plot_comparison)
    write_comparison(tmp_path / "fig.png", result)
    assert titles[0].endswith(": pipeline default (mine.yaml, offline)"), titles
    assert summary_line(result).startswith("pipeline default (mine.yaml, offline); ")


def test_a_figure_that_cannot_be_written_reads_as_the_other_outputs(tmp_path, monkeypatch,
                                                                       capsys):
    """'cannot write the plot ([Errno 2] No such file or directory: '/proc/x.png')': the
    path twice, in Python's words; export and fuse give the reason alone, and a full disk
    exits 1 ('writing ... failed')."""
    import errno
    import os

    from matplotlib.figure import Figure

    from handfuse_app.cli import main

    session = tmp_path / "sim"
    assert main(["simulate", "--out", str(session), "--duration-s", "5"]) == 0
    out = tmp_path / "fig.png"
    for code, status, said in ((errno.ENOENT, 2, "cannot write the plot file"),
                               (errno.ENOSPC, 1, "writing the plot file failed")):
        def savefig(self, path, **_):
            raise OSError(code, os.strerror(code), str(path))

        monkeypatch.setattr(Figure, "savefig", savefig)
        capsys.readouterr()
        assert main(["plot", str(session), "--out", str(out)]) == status
        assert capsys.readouterr().err.splitlines() == [
            f"handfuse-capture plot: {out}: {said} ({os.strerror(code)})"]


def test_the_kinect_is_drawn_where_its_frames_were_taken(tmp_path, monkeypatch):
    """At its stamps the fused track led the Kinect by the latency (120 ms on a UTD-MHAD
    X) and the figure read as misaligned."""
    from handfuse_app import plotting
    from handfuse_app.commands.plot import write_comparison
    from handfuse_app.inputs import fuse
    from handfuse_app.simulator import simulate_session

    rec = simulate_session(shape="words", seed=2, kinect_latency_s=0.07)
    result = fuse(rec, pipeline_name="default")
    latency_s = result.signals.diagnostics["latency_s"]
    assert abs(latency_s - 0.07) < 0.015
    drawn = {}

    def plot_comparison(path, **kwargs):
        drawn.update(kwargs)
        return {"imu_clipped": False}

    monkeypatch.setattr(plotting, "plot_comparison", plot_comparison)
    write_comparison(tmp_path / "fig.png", result)
    t0 = result.trajectory.t_s[0]
    np.testing.assert_allclose(drawn["kinect_t_s"], rec.kinect.t_s - latency_s - t0)
    assert drawn["kinect_label"] == f"Kinect (taken {latency_s * 1000:.0f} ms before its stamps)"


def test_no_imu_only_curve_is_drawn_where_the_summary_says_none_is(tmp_path, monkeypatch):
    """An IMU at rest beside a moving Kinect finds no alignment: the line said 'no IMU-only
    curve', and the figure drew a flat green 'IMU-only' line at the first Kinect position."""
    from dataclasses import replace

    from handfuse_app import plotting
    from handfuse_app.commands.plot import figure_text, write_comparison
    from handfuse_app.inputs import fuse
    from handfuse_app.simulator import simulate_session

    rec = simulate_session(shape="words", seed=1, n_words=1)
    n = len(rec.imu)
    still = replace(rec.imu, acc_g=np.tile([0.0, 0.0, 1.0], (n, 1)), gyro_dps=np.zeros((n, 3)))
    result = fuse(replace(rec, imu=still))
    drawn = {}

    def plot_comparison(path, **kwargs):
        drawn.update(kwargs)
        return {"imu_clipped": False}

    monkeypatch.setattr(plotting, "plot_comparison", plot_comparison)
    facts = write_comparison(tmp_path / "fig.png", result)
    assert "no IMU-only curve" in figure_text(facts, live=False)
    assert drawn["imu_only_m"] is None
