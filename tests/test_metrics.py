"""Evaluation metrics on hand-made inputs with known answers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from handfuse_app.errors import DataError
from handfuse_app.metrics import (evaluate, in_intervals, kinect_cubic, kinect_hold,
                                  outage_intervals, pen_f1, plane_axes, stroke_errors)
from handfuse_app.samples import KinectStream, Trajectory, TruthTrack


def _kinect(t, pos, state):
    pos = np.array(pos, dtype=float)
    state = np.asarray(state, dtype=np.int8)
    pos[state == 0] = np.nan
    return KinectStream(np.asarray(t, dtype=float), pos, state)


def _desk_truth(n=401, rate_hz=100.0):
    """A wrist moving 0.2 m along Kinect x and 0.1 m along z on a desk, pen down mid-way."""
    t = np.arange(n) / rate_hz
    s = t / t[-1]
    pos = np.column_stack([0.2 * s, np.full(n, -0.3), 1.0 - 0.1 * s])
    pen = (s > 0.25) & (s < 0.75)
    return TruthTrack(t, pos, pen, plane_normal=np.array([0.0, 1.0, 0.0]))


def test_outage_intervals_span_from_last_to_next_usable_frame():
    k = _kinect(np.arange(10.0), np.zeros((10, 3)), [2, 2, 0, 0, 2, 2, 1, 0, 2, 0])
    np.testing.assert_array_equal(outage_intervals(k), [[1, 4], [6, 8], [8, 9]])
    k0 = _kinect([0.0, 1.0, 2.0], np.zeros((3, 3)), [0, 2, 2])
    np.testing.assert_array_equal(outage_intervals(k0), [[0, 1]])
    assert outage_intervals(_kinect([0.0, 1.0], np.zeros((2, 3)), [2, 1])).shape == (0, 2)
    mask = in_intervals(np.array([0.5, 1.0, 1.5, 3.9, 4.0, 7.0]), [[1, 4], [6, 8]])
    np.testing.assert_array_equal(mask, [False, False, True, True, False, True])


def test_pen_f1_known_values():
    assert pen_f1([1, 1, 0, 0], [1, 0, 1, 0]) == pytest.approx(0.5)
    assert pen_f1([1, 1, 0], [1, 1, 0]) == 1.0
    assert pen_f1([0, 0], [0, 0]) == 1.0
    assert pen_f1([0, 0, 0], [1, 1, 0]) == 0.0
    assert pen_f1([1, 1, 1, 1], [1, 0, 0, 0]) == pytest.approx(2 / 5)
    with pytest.raises(ValueError):
        pen_f1([1, 0], [1, 0, 1])


def test_baselines_hold_and_interpolate_tracked_frames_only():
    t = np.arange(6.0)
    pos = np.column_stack([t, np.zeros(6), np.zeros(6)])
    pos[3] = [100.0, 0, 0]  # an Inferred frame is not used by the baselines
    k = _kinect(t, pos, [2, 2, 0, 1, 2, 2])
    query = np.array([-1.0, 0.0, 0.5, 2.5, 3.5, 4.0, 9.0])
    np.testing.assert_allclose(kinect_hold(k, query)[:, 0], [0, 0, 0, 1, 1, 4, 5])
    # PCHIP of samples on a straight line is that line; outside the span it holds
    np.testing.assert_allclose(kinect_cubic(k, query)[:, 0], [0, 0, 0.5, 2.5, 3.5, 4, 5])
    with pytest.raises(DataError, match="no Tracked"):
        kinect_hold(_kinect(t, pos, [0, 1, 0, 1, 0, 1]), query)


def test_rmse_of_a_constant_offset_and_of_the_baselines():
    truth = _desk_truth()
    offset = np.array([0.03, 0.0, 0.04])  # |offset| = 5 cm
    traj = Trajectory(truth.t_s.copy(), truth.pos_m + offset)
    # Kinect at 10 Hz, 1 cm off in y, out from 1.0 to 2.0 s
    tk = np.arange(0.0, 4.01, 0.1)
    pos_k = np.column_stack([np.interp(tk, truth.t_s, truth.pos_m[:, i]) for i in range(3)])
    pos_k[:, 1] += 0.01
    state = np.where((tk > 0.95) & (tk < 2.05), 0, 2)
    result = evaluate(trajectory=traj, truth=truth, kinect=_kinect(tk, pos_k, state))
    fused = result["methods"]["fused"]
    for subset in ("all", "pen_down", "outage"):
        assert fused["rmse_m"][subset] == pytest.approx(0.05)
    np.testing.assert_allclose(fused["bbox_error_m"], [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(result["extent_true_m"], [0.1, 0.05], atol=0.003)
    assert result["outages_s"] == [pytest.approx([0.9, 2.1])]
    assert result["n_outage"] == 119  # 0.91 ... 2.09 s at 100 Hz
    # the motion is a straight line at constant speed, so PCHIP is exact up to the 1 cm offset
    cubic = result["methods"]["kinect_cubic"]["rmse_m"]
    assert cubic["all"] == pytest.approx(0.01, abs=1e-9)
    assert cubic["outage"] == pytest.approx(0.01, abs=1e-9)
    # holding lags: inside the outage the error grows linearly with the time since 0.9 s
    speed = np.hypot(0.2, 0.1) / 4.0
    t_out = truth.t_s[(truth.t_s > 0.9) & (truth.t_s < 2.1)]
    expected = np.sqrt(np.mean((speed * (t_out - 0.9)) ** 2 + 0.01 ** 2))
    assert result["methods"]["kinect_hold"]["rmse_m"]["outage"] == pytest.approx(expected,
                                                                                 rel=1e-6)
    assert result["ratios"]["kinect_cubic"]["all"] == pytest.approx(5.0, rel=1e-6)
    assert result["pen_f1"] is None
    json.dumps(result)  # plain JSON all the way down


def test_trajectory_times_are_interpolated_onto_the_truth():
    truth = _desk_truth()
    coarse = slice(None, None, 7)
    traj = Trajectory(truth.t_s[coarse], truth.pos_m[coarse],
                      pen=truth.pen_down[coarse])
    result = evaluate(trajectory=traj, truth=truth, kinect=None)
    assert result["methods"]["fused"]["rmse_m"]["all"] == pytest.approx(0.0, abs=1e-12)
    assert result["n_samples"] == int(np.sum(truth.t_s <= truth.t_s[coarse][-1]))
    assert result["methods"]["fused"]["rmse_m"]["outage"] is None
    assert "kinect_hold" not in result["methods"] and result["ratios"] == {}
    assert result["pen_f1"] > 0.97


def test_bounding_box_error_on_the_writing_plane():
    # a 0.216 x 0.279 rectangle traced on a desk; the estimate is 10 % too wide along x
    corners = np.array([[-0.108, 0.1395], [0.108, 0.1395], [0.108, -0.1395],
                        [-0.108, -0.1395], [-0.108, 0.1395]])
    s = np.linspace(0, 4, 801)
    u = np.interp(s, np.arange(5), corners[:, 0])
    v = np.interp(s, np.arange(5), corners[:, 1])
    pos = np.column_stack([u, np.full_like(u, -0.3), 1.0 - v])
    truth = TruthTrack(s, pos, np.ones(s.shape[0], dtype=bool))  # no normal: fitted
    est = pos.copy()
    est[:, 0] *= 1.1
    est[:, 1] += 0.05  # off the plane: no effect on the in-plane box
    result = evaluate(trajectory=Trajectory(s, est), truth=truth, kinect=None)
    np.testing.assert_allclose(np.abs(result["plane_normal"]), [0, 1, 0], atol=1e-9)
    np.testing.assert_allclose(result["extent_true_m"], [0.216, 0.279], atol=1e-9)
    np.testing.assert_allclose(result["methods"]["fused"]["bbox_error_m"], [0.0216, 0.0],
                               atol=1e-9)
    np.testing.assert_allclose(result["methods"]["fused"]["extent_m"], [0.2376, 0.279],
                               atol=1e-9)


def test_plane_axes_are_orthonormal_and_in_plane():
    for normal in ([0, 1, 0], [0, 0, 1], [1, 0, 0], [0.2, 0.9, 0.3]):
        axes = plane_axes(np.array(normal, dtype=float))
        n = np.array(normal) / np.linalg.norm(normal)
        np.testing.assert_allclose(axes @ axes.T, np.eye(2), atol=1e-12)
        np.testing.assert_allclose(axes @ n, [0, 0], atol=1e-12)


def test_no_time_overlap_is_a_data_error():
    truth = _desk_truth()
    traj = Trajectory(truth.t_s + 100.0, truth.pos_m)
    with pytest.raises(DataError, match="do not overlap"):
        evaluate(trajectory=traj, truth=truth, kinect=None)


def test_stroke_errors_count_lifts_drawn_and_strokes_broken():
    t = np.arange(0, 10, 0.01)
    truth = (t > 1) & (t < 9) & ~((t > 4) & (t < 5))  # two strokes, one lift between
    assert stroke_errors(truth, truth, t) == (0, 0)
    drawn = (t > 1) & (t < 9)  # the lift drawn as ink
    assert stroke_errors(drawn, truth, t) == (1, 0)
    broken = truth & ~((t > 2) & (t < 2.3)) & ~((t > 6) & (t < 6.05))
    assert stroke_errors(broken, truth, t) == (0, 1)  # 0.05 s is no break
    assert stroke_errors(np.zeros_like(truth), truth, t) == (0, 0)
