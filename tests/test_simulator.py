"""The simulator's physics, sensor models and files, checked against known answers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from handfuse_app.errors import DataError, UsageError
from handfuse_app.samples import INFERRED, NOT_TRACKED, TRACKED
from handfuse_app.simulation.attitude import quat_to_matrix
from handfuse_app.simulation.path import CursiveStroke, Move, _plateau
from handfuse_app.simulator import (GRAVITY_M_S2, kinect_from_earth, load_session_dir,
                                    read_truth_csv, simulate_session, true_calibration,
                                    write_session_dir)

CLEAN_KINECT = dict(kinect_noise_m=0.0, kinect_drift_m=0.0, kinect_jitter_s=0.0,
                    kinect_outlier_rate_hz=0.0)


def _qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


@pytest.fixture(scope="module")
def clean():
    return {shape: simulate_session(shape=shape, seed=7, imu_errors=False, **CLEAN_KINECT)
            for shape in ("rectangle", "words")}


@pytest.mark.parametrize("shape", ["rectangle", "words"])
def test_static_start_reads_one_g_and_no_rotation(clean, shape):
    rec = clean[shape]
    static = rec.imu.t_s < rec.meta["static_start_s"]
    np.testing.assert_allclose(np.linalg.norm(rec.imu.acc_g[static], axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(rec.imu.gyro_dps[static], 0.0, atol=1e-12)
    # the IMU earth frame has zero yaw at t = 0: R(q0) maps body x into the vertical x-z plane
    r0 = quat_to_matrix(rec.truth.quat[:1])[0]
    assert abs(r0[1, 0]) < 1e-12


def test_static_start_gyro_reads_the_bias_with_errors_on():
    rec = simulate_session(seed=3)
    static = rec.imu.t_s < rec.meta["static_start_s"]
    bias = np.array(rec.meta["calibration"]["gyroscope"]["bias_dps"])
    np.testing.assert_allclose(rec.imu.gyro_dps[static].mean(axis=0), bias, atol=0.05)
    acc = true_calibration(rec.meta).apply_acc(rec.imu.acc_g[static])
    np.testing.assert_allclose(np.linalg.norm(acc, axis=1).mean(), 1.0, atol=1e-3)


@pytest.mark.parametrize("shape", ["rectangle", "words"])
def test_integrating_the_imu_reproduces_the_truth_path(clean, shape):
    rec = clean[shape]
    t = rec.imu.t_s
    dt = t[1] - t[0]
    r_ke = np.array(rec.meta["R_kinect_from_earth"])
    acc_earth = np.einsum("nij,nj->ni", quat_to_matrix(rec.truth.quat), rec.imu.acc_g) - [0, 0, 1]
    acc_k = acc_earth @ r_ke.T * GRAVITY_M_S2
    def trapezoid(y):
        return np.vstack([np.zeros(3), np.cumsum((y[1:] + y[:-1]) / 2 * dt, axis=0)])

    pos = rec.truth.pos_m[0] + trapezoid(trapezoid(acc_k))
    first = t < 8.0
    err = np.linalg.norm(pos[first] - rec.truth.pos_m[first], axis=1)
    assert err.max() < 1e-3  # 1 mm after 8 s of pure double integration
    moved = np.linalg.norm(rec.truth.pos_m[first] - rec.truth.pos_m[0], axis=1).max()
    assert moved > 0.05  # and the hand really went somewhere


def test_gyro_integrates_to_the_true_orientation(clean):
    rec = clean["words"]
    w = np.deg2rad(rec.imu.gyro_dps)
    dt = rec.imu.t_s[1] - rec.imu.t_s[0]
    q = rec.truth.quat[0]
    worst = 0.0
    for k in range(len(w) - 1):
        mid = (w[k] + w[k + 1]) / 2.0
        angle = np.linalg.norm(mid) * dt
        axis = mid / np.linalg.norm(mid) if angle > 0 else np.zeros(3)
        q = _qmul(q, np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis]))
        dot = min(1.0, abs(float(q @ rec.truth.quat[k + 1])))
        worst = max(worst, np.rad2deg(2 * np.arccos(dot)))
    assert worst < 0.01
    assert np.abs(rec.imu.gyro_dps).max() > 5.0  # the wrist does rotate


def test_kinect_frames_are_truth_delayed_by_the_latency():
    rec = simulate_session(seed=4, kinect_latency_s=0.08, **CLEAN_KINECT)
    k = rec.kinect
    truth = np.column_stack([np.interp(k.t_s - 0.08, rec.truth.t_s, rec.truth.pos_m[:, i])
                             for i in range(3)])
    assert np.abs(k.pos_m - truth).max() < 1e-4
    # without the delay the error is centimetres, so the test would notice a missing latency
    undelayed = np.column_stack([np.interp(k.t_s, rec.truth.t_s, rec.truth.pos_m[:, i])
                                 for i in range(3)])
    assert np.abs(k.pos_m - undelayed).max() > 0.005


def test_kinect_noise_is_as_configured():
    rec = simulate_session(seed=4, shape="star", kinect_noise_m=0.004, kinect_drift_m=0.0,
                           kinect_jitter_s=0.0, kinect_outlier_rate_hz=0.0)
    k = rec.kinect
    truth = np.column_stack([np.interp(k.t_s - 0.05, rec.truth.t_s, rec.truth.pos_m[:, i])
                             for i in range(3)])
    sd = (k.pos_m - truth).std(axis=0)
    np.testing.assert_allclose(sd, [0.004, 0.004, 0.006], rtol=0.15)
    assert abs(k.rate_hz - 30.0) < 0.1


def test_rectangle_pen_down_box_is_us_letter(clean):
    truth = clean["rectangle"].truth
    meta = clean["rectangle"].meta
    axes = np.column_stack([meta["plane_u_axis"], meta["plane_v_axis"]])
    uv = truth.pos_m[truth.pen_down] @ axes
    np.testing.assert_allclose(uv.max(axis=0) - uv.min(axis=0), [0.216, 0.279], atol=1e-9)
    height = (truth.pos_m[truth.pen_down] - meta["plane_origin_m"]) @ meta["plane_normal"]
    np.testing.assert_allclose(height, 0.0, atol=1e-12)
    assert not truth.pen_down[truth.t_s < meta["static_start_s"]].any()


def test_words_lift_the_pen_between_strokes(clean):
    rec = clean["words"]
    pen = rec.truth.pen_down
    starts = np.flatnonzero(np.diff(pen.astype(int)) == 1)
    assert len(starts) >= 4  # at least one stroke per word
    height = (rec.truth.pos_m - rec.meta["plane_origin_m"]) @ rec.meta["plane_normal"]
    assert 0.015 <= height[~pen].max() <= 0.03
    lo, hi = rec.truth.pos_m[pen].min(axis=0), rec.truth.pos_m[pen].max(axis=0)
    assert (hi - lo).max() < 0.279


def test_plane_air_is_vertical_and_facing_the_camera():
    rec = simulate_session(shape="words", plane="air", seed=2, imu_errors=False)
    np.testing.assert_allclose(rec.meta["plane_normal"], [0, 0, 1], atol=1e-12)
    z = rec.truth.pos_m[rec.truth.pen_down, 2]
    np.testing.assert_allclose(z, z[0], atol=1e-12)


def test_heading_sets_the_earth_to_kinect_rotation():
    r = kinect_from_earth(0.0)
    np.testing.assert_allclose(r @ [1, 0, 0], [-1, 0, 0])  # thesis eq. 7
    np.testing.assert_allclose(r @ [0, 1, 0], [0, 0, 1])  # thesis eq. 9
    np.testing.assert_allclose(r @ [0, 0, 1], [0, 1, 0])  # earth up is Kinect up
    r30 = kinect_from_earth(30.0)
    np.testing.assert_allclose(r30 @ r30.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r30) == pytest.approx(1.0)
    np.testing.assert_allclose(r30 @ [0, 0, 1], [0, 1, 0], atol=1e-12)
    rec = simulate_session(seed=11)
    assert -180 <= rec.meta["heading_deg"] <= 180
    np.testing.assert_allclose(rec.meta["R_kinect_from_earth"],
                               kinect_from_earth(rec.meta["heading_deg"]))


def test_seed_reproduces_and_changes():
    a = simulate_session(seed=5, shape="words", n_random_outages=1)
    b = simulate_session(seed=5, shape="words", n_random_outages=1)
    c = simulate_session(seed=6, shape="words", n_random_outages=1)
    np.testing.assert_array_equal(a.imu.acc_g, b.imu.acc_g)
    np.testing.assert_array_equal(a.kinect.pos_m, b.kinect.pos_m)
    assert a.meta == b.meta
    assert a.imu.acc_g.shape != c.imu.acc_g.shape or not np.array_equal(a.imu.acc_g, c.imu.acc_g)


def test_outages_are_not_tracked_with_inferred_edges():
    rec = simulate_session(seed=8, outages_s=[(4.0, 5.0)], n_random_outages=1)
    k = rec.kinect
    assert len(rec.meta["outages_s"]) == 2
    for start, end in rec.meta["outages_s"]:
        inside = (k.t_s >= start) & (k.t_s <= end)
        assert inside.sum() >= 28
        assert np.all(k.state[inside] == NOT_TRACKED)
        assert np.all(np.isnan(k.pos_m[inside]))
        edge = (k.t_s > end) & (k.t_s < end + 0.1)
        assert np.all(k.state[edge] == INFERRED)
    assert np.all(np.isfinite(k.pos_m[k.state > NOT_TRACKED]))


def test_outliers_are_recorded_jumps_on_tracked_frames():
    rec = simulate_session(seed=9, duration_s=120, kinect_outlier_rate_hz=0.2,
                           kinect_noise_m=0.0, kinect_drift_m=0.0, kinect_jitter_s=0.0)
    outliers = rec.meta["kinect_outliers"]
    assert len(outliers) >= 10
    k = rec.kinect
    for item in outliers:
        row = int(np.argmin(np.abs(k.t_s - item["t_s"])))
        assert k.state[row] == TRACKED
        true = [np.interp(item["t_s"] - 0.05, rec.truth.t_s, rec.truth.pos_m[:, i])
                for i in range(3)]
        np.testing.assert_allclose(k.pos_m[row] - true, item["offset_m"], atol=1e-4)
        assert 0.03 <= np.linalg.norm(item["offset_m"]) <= 0.08


def test_imu_errors_follow_the_frosio_model():
    rec = simulate_session(seed=12)
    cal = rec.meta["calibration"]
    scale = np.array(cal["accelerometer"]["scale"])
    np.testing.assert_allclose(scale, scale.T)
    assert np.abs(np.diag(scale) - 1).max() <= 0.03
    assert np.abs(scale - np.diag(np.diag(scale))).max() <= 0.01
    assert np.abs(cal["accelerometer"]["offset_g"]).max() <= 0.05
    assert 0.5 <= np.abs(cal["gyroscope"]["bias_dps"]).min()
    # 16-bit quantisation at 8192 LSB/g and 65.5 LSB/(deg/s)
    np.testing.assert_allclose(rec.imu.acc_g * 8192, np.round(rec.imu.acc_g * 8192), atol=1e-6)
    np.testing.assert_allclose(rec.imu.gyro_dps * 65.5, np.round(rec.imu.gyro_dps * 65.5),
                               atol=1e-6)


def test_duration_fills_and_long_sessions_are_cheap():
    rec = simulate_session(seed=1, duration_s=600.0, shape="words", n_random_outages=5)
    assert rec.imu.t_s[-1] == pytest.approx(600.0)
    assert len(rec.meta["outages_s"]) == 5
    assert rec.truth.pen_down[rec.imu.t_s > 500].mean() > 0.3  # still writing near the end


def test_segment_derivatives_match_finite_differences():
    rng = np.random.default_rng(0)
    stroke = CursiveStroke(2.0, np.zeros(3), 4, 0.1, 0.03, 0.2, 0.04,
                           ((0.004, 1.3, 0.5),), ramp_s=0.3)
    move = Move(1.0, np.zeros(3), np.array([0.1, 0.05, 0.0]), bump_m=0.02)
    for seg in (stroke, move):
        t = np.sort(rng.uniform(0.01, seg.duration_s - 0.01, 50))
        h = 1e-5
        p, v, a = seg.evaluate(t)
        p1, v1, _ = seg.evaluate(t + h)
        p0, v0, _ = seg.evaluate(t - h)
        np.testing.assert_allclose(v, (p1 - p0) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(a, (v1 - v0) / (2 * h), atol=1e-4)
    s, ds, dds = _plateau(np.array([0.0, 2.0]), 2.0, 0.3)
    np.testing.assert_allclose([s[0], s[1], ds[0], ds[1], dds[0], dds[1]], [0, 1, 0, 0, 0, 0])


def test_bad_arguments_are_usage_errors():
    with pytest.raises(UsageError, match="shape"):
        simulate_session(shape="circle")
    with pytest.raises(UsageError, match="plane"):
        simulate_session(plane="wall")
    with pytest.raises(UsageError, match="outages"):
        simulate_session(duration_s=6.0, n_random_outages=5)
    with pytest.raises(UsageError, match="outages_s"):
        simulate_session(outages_s=[(5.0, 4.0)])


def test_session_dir_round_trip(tmp_path):
    rec = simulate_session(seed=2, shape="triangle", n_random_outages=1)
    out = write_session_dir(tmp_path / "s", rec)
    assert sorted(p.name for p in out.iterdir()) == ["imu.csv", "kinect.csv", "meta.json",
                                                    "truth.csv"]
    back = load_session_dir(out)
    np.testing.assert_allclose(back.imu.acc_g, rec.imu.acc_g, atol=1e-6)
    np.testing.assert_allclose(back.kinect.pos_m, rec.kinect.pos_m, atol=1e-6, equal_nan=True)
    np.testing.assert_array_equal(back.kinect.state, rec.kinect.state)
    np.testing.assert_allclose(back.truth.pos_m, rec.truth.pos_m, atol=1e-7)
    np.testing.assert_array_equal(back.truth.pen_down, rec.truth.pen_down)
    np.testing.assert_allclose(back.truth.quat, rec.truth.quat, atol=1e-8)
    np.testing.assert_allclose(back.truth.plane_normal, rec.truth.plane_normal, atol=1e-9)
    assert back.meta == json.loads(json.dumps(rec.meta))
    truth = read_truth_csv(out / "truth.csv")
    assert truth.t_s.shape == rec.truth.t_s.shape
    with pytest.raises(UsageError, match="refusing to overwrite"):
        write_session_dir(out, rec)


def test_a_damaged_meta_json_is_one_line_naming_it(tmp_path, capsys):
    # export of a session whose meta.json held a list, was a directory, or whose
    # plane_normal was not three numbers (with truth.csv not naming one) ended in a
    # traceback: AttributeError, IsADirectoryError, ValueError
    from handfuse_app.cli import main

    out = write_session_dir(tmp_path / "s", simulate_session(seed=2, shape="triangle"))
    meta_path = out / "meta.json"
    meta = json.loads(meta_path.read_text())
    truth = out / "truth.csv"
    truth.write_text("".join(line for line in truth.read_text().splitlines(keepends=True)
                             if "plane_normal" not in line))
    cases = [("[]", "not a JSON object ({...}), as the simulator writes"),
             (json.dumps({**meta, "plane_normal": "x"}),
              'plane_normal is "x", not three finite numbers'),
             (json.dumps({**meta, "plane_normal": [0, 0]}),
              "plane_normal is [0, 0], not three finite numbers"),
             (None, "cannot read (Is a directory)")]
    for text, problem in cases:
        if text is None:
            meta_path.unlink()
            meta_path.mkdir()
        else:
            meta_path.write_text(text)
        assert main(["export", str(out), "--png", str(tmp_path / "p.png")]) == 2
        assert capsys.readouterr().err == f"handfuse-capture export: {meta_path}: {problem}\n"
    assert not (tmp_path / "p.png").exists()


def test_truth_csv_errors_name_the_file(tmp_path):
    bad = tmp_path / "truth.csv"
    bad.write_text("t,x,y\n0,1,2\n")
    with pytest.raises(DataError, match="truth.csv: missing column"):
        read_truth_csv(bad)
    with pytest.raises(DataError, match="no such file"):
        read_truth_csv(tmp_path / "nope.csv")
    # a bad cell is named by its row and column, as in imu.csv ("could not convert string
    # '' to float64 at row 2, column 2." was numpy's), and a NaN is refused
    header = "# ground truth written by handfuse simulate\nt,x,y,z,pen\n"
    bad.write_text(header + "0,0.1,0.2,1.0,0\n0.005,,0.2,1.0,0\n")
    with pytest.raises(DataError, match=r"truth.csv: row 4, column 'x': '' is not a number"):
        read_truth_csv(bad)
    bad.write_text(header + "0,0.1,0.2,1.0,0\n0.005,nan,0.2,1.0,0\n")
    with pytest.raises(DataError, match=r"truth.csv: row 4, column 'x': value is nan"):
        read_truth_csv(bad)
    with pytest.raises(DataError, match="neither imu.csv nor kinect.csv"):
        load_session_dir(tmp_path)


def test_kinect_drift_is_slow_and_of_the_configured_size():
    rec = simulate_session(seed=13, duration_s=300.0, kinect_noise_m=0.0, kinect_jitter_s=0.0,
                           kinect_outlier_rate_hz=0.0, kinect_drift_m=0.01)
    k = rec.kinect
    truth = np.column_stack([np.interp(k.t_s - 0.05, rec.truth.t_s, rec.truth.pos_m[:, i])
                             for i in range(3)])
    drift = k.pos_m - truth
    rms = np.sqrt(np.mean(np.sum(drift ** 2, axis=1)))
    assert 0.006 < rms < 0.014  # kinect_drift_m is the RMS length of the 3-D error
    # slow: it hardly changes from one frame to the next
    assert np.abs(np.diff(drift, axis=0)).max() < 0.001
    # the meta describes it exactly (the accuracy bench's floor is computed from it)
    from handfuse_app.simulation.sensors import systematic_error_m

    described = systematic_error_m(rec.meta["kinect_drift_sines"], k.t_s - 0.05)  # no jitter
    assert np.max(np.abs(described - drift)) < 2e-4  # the truth's interpolation between samples


def test_ahrs_madgwick_follows_the_true_orientation():
    # an independent oracle for the frame conventions: ahrs' q is body -> earth, z up
    ahrs = pytest.importorskip("ahrs")
    rec = simulate_session(shape="words", seed=3, imu_errors=False)
    filt = ahrs.filters.Madgwick(gyr=np.deg2rad(rec.imu.gyro_dps), acc=rec.imu.acc_g * 9.80665,
                                 frequency=200.0, q0=rec.truth.quat[0], gain=0.01)
    dot = np.clip(np.abs(np.sum(filt.Q * rec.truth.quat, axis=1)), 0.0, 1.0)
    assert np.rad2deg(2 * np.arccos(dot)).max() < 2.0


def test_kinect_rows_are_captured_on_a_regular_clock_and_stamped_late_with_jitter():
    rec = simulate_session(seed=14, kinect_jitter_s=0.004, kinect_noise_m=0.0,
                           kinect_drift_m=0.0, kinect_outlier_rate_hz=0.0)
    k, meta = rec.kinect, rec.meta
    capture = meta["kinect_capture_t0_s"] + np.arange(len(k)) / meta["kinect_rate_hz"]
    truth = np.column_stack([np.interp(capture, rec.truth.t_s, rec.truth.pos_m[:, i])
                             for i in range(3)])
    assert np.abs(k.pos_m - truth).max() < 1e-4
    late = k.t_s - capture - meta["kinect_latency_s"]
    assert 0.003 < late.std() < 0.005 and np.abs(late).max() <= 0.012 + 1e-12
    assert np.all(np.diff(k.t_s) > 0)


def test_words_that_fill_a_second_sheet_are_said_to_overlap_on_the_page(tmp_path):
    """A sheet holds three lines; later words go on a fresh sheet at the same place on the
    desk, so a page of the whole session draws them over the first: simulate says so, and
    its default number of words fits on one sheet."""
    from conftest import run_cli

    assert simulate_session(shape="words", seed=1, n_words=3).meta["sheets"] == 1
    assert simulate_session(shape="words", seed=1, n_words=8).meta["sheets"] == 3
    many = run_cli("simulate", "--shape", "words", "--seed", "1", "--words", "8",
                   "--out", str(tmp_path / "many"))
    assert many.returncode == 0, many.stderr
    assert "the words filled 3 sheets" in many.stdout
    default = run_cli("simulate", "--shape", "words", "--seed", "1", "--outages", "2",
                      "--out", str(tmp_path / "default"))
    assert default.returncode == 0, default.stderr
    assert "sheets" not in default.stdout
    assert json.loads((tmp_path / "default" / "meta.json").read_text())["sheets"] == 1
    # the simulated devices of record (sim://writing?shape=words) write as many
    from drivers.sim import simulated_recording
    assert simulated_recording(shape="words", seed=3).meta["sheets"] == 1
