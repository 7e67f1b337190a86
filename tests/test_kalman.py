"""Kalman stages: oracle (filterpy) on identical inputs, and known behaviour."""

import numpy as np
import pytest

from pipelines.kernels import (kalman_pva, kalman_pvb_filter, kalman_pvb_fused_smoothed,
                               kalman_pvb_smooth, predict_ahead)


def _ok(t):
    return np.ones(t.size, dtype=bool)


def _inputs(seed=3, n=600):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.004, 0.006, n))
    dt = np.diff(t, prepend=t[0])
    truth = 0.1 * np.sin(2 * np.pi * 0.5 * t)
    acc = -(2 * np.pi * 0.5) ** 2 * truth + rng.normal(0, 0.05, n)
    pos = truth + rng.normal(0, 0.003, n)
    var = np.full(n, np.inf)
    var[::7] = 0.003 ** 2  # a Kinect frame every 7th sample, the rest held
    var[200:300] = np.inf  # an occlusion
    return t, dt, truth, acc, pos, var


def test_thesis_filter_matches_filterpy():
    filterpy = pytest.importorskip("filterpy.kalman")
    t, dt, _, acc, pos, var = _inputs()
    sigma_acc, acc_var = 0.3, 0.05 ** 2
    x0, p0 = np.array([pos[0], 0.0, 0.0]), np.eye(3)
    ours, ours_var, _, _ = kalman_pva(x0, p0, pos, var, acc, acc_var, dt, sigma_acc)

    kf = filterpy.KalmanFilter(dim_x=3, dim_z=2)
    kf.x = x0.copy()
    kf.P = p0.copy()
    reference = np.empty((t.size, 3))
    for k in range(t.size):
        if k > 0:
            h = dt[k]
            kf.F = np.array([[1, h, h * h / 2], [0, 1, h], [0, 0, 1]])
            g = np.array([[h * h / 2], [h], [1.0]])
            kf.Q = sigma_acc ** 2 * (g @ g.T)
            kf.predict()
        if np.isinf(var[k]):
            kf.update(np.array([acc[k]]), R=np.array([[acc_var]]), H=np.array([[0.0, 0, 1]]))
        else:
            kf.update(np.array([pos[k], acc[k]]), R=np.diag([var[k], acc_var]),
                      H=np.array([[1.0, 0, 0], [0, 0, 1]]))
        reference[k] = kf.x.ravel()
    assert np.max(np.abs(ours - reference)) < 1e-9



def test_thesis_preset_stages_match_filterpy_with_the_thesis_settings():
    """The kernel alone was checked (above); the stages around it choose what the thesis
    leaves open: the sigmas from the first 200 IMU samples (the Kinect's over its held
    positions, at least 2 mm), the tracked Kinect variance times 0.01, x0 = [first Kinect
    position, 0, 0], P0 = I, an infinite variance on held and occluded samples."""
    filterpy = pytest.importorskip("filterpy.kalman")
    from handfuse_app.samples import ImuStream, KinectStream
    from pipelines.engine import load_pipeline
    from pipelines.signals import Signals

    rng = np.random.default_rng(11)
    t = np.arange(900) / 200.0
    wrist = np.column_stack([0.08 * np.sin(2.4 * t), 0.01 * t, 0.05 * np.cos(3.1 * t)])
    acc = np.gradient(np.gradient(wrist, t, axis=0), t, axis=0) + rng.normal(0, 0.05, (900, 3))
    t_k = np.arange(135) / 30.0
    frames = np.column_stack([np.interp(t_k, t, wrist[:, j]) for j in range(3)])
    frames += rng.normal(0, 0.004, frames.shape)
    state = np.full(t_k.size, 2, dtype=np.int8)
    state[60:75] = 0  # half a second occluded
    frames[60:75] = np.nan
    stages = {st.stage_name: st for st in load_pipeline("thesis").stages}
    s = Signals(ImuStream(t, np.zeros((900, 3)), np.zeros((900, 3))),
                KinectStream(t_k, frames, state), acc_kinect_mps2=acc, latency_s=np.zeros(900))
    s = stages["sync"].run(s)
    held, var = s.kinect_on_imu_m, s.kinect_var_m2
    ours = stages["kalman"].run(s).trajectory.pos_m

    sigma_acc = acc[:200].std(axis=0)
    sigma_kinect = np.maximum(np.nanstd(held[:200], axis=0), 0.002)
    for j in range(3):
        kf = filterpy.KalmanFilter(dim_x=3, dim_z=2)
        first = np.flatnonzero(np.isfinite(var[:, j]))[0]
        kf.x, kf.P = np.array([held[first, j], 0.0, 0.0]), np.eye(3)
        kf.H = np.array([[1.0, 0, 0], [0, 0, 1]])
        reference = np.empty(900)
        for k in range(900):
            if k > 0:
                h = t[k] - t[k - 1]
                kf.F = np.array([[1, h, h * h / 2], [0, 1, h], [0, 0, 1]])
                g = np.array([[h * h / 2], [h], [1.0]])
                kf.Q = sigma_acc[j] ** 2 * (g @ g.T)
                kf.predict()
            r_kinect = 0.01 * sigma_kinect[j] ** 2 if np.isfinite(var[k, j]) else 1e30
            kf.update(np.array([held[k, j], acc[k, j]]),
                      R=np.diag([r_kinect, sigma_acc[j] ** 2]))
            reference[k] = kf.x[0]
        assert np.max(np.abs(ours[:, j] - reference)) < 1e-9, j


def _bias_run(seed=3, gate=1e9):
    t, _, truth, acc, pos, var = _inputs(seed)
    a3 = np.column_stack([acc, acc, acc]) + np.array([0.0, 0.2, -0.1])  # biased axes
    p3 = np.column_stack([pos, pos, pos])
    v3 = np.column_stack([var, var, var])
    x0 = np.zeros((3, 3))
    x0[:, 0] = pos[0]
    p0 = np.tile([1.0, 0, 0, 0.01, 0, 0.1], (3, 1))
    return t, truth, a3, p3, v3, x0, p0


def _assert_bias_filter_matches_filterpy(axis, lead):
    """kalman_pvb_filter on _bias_run against filterpy on one axis. A frame taken lead
    before its sample is compared with the state carried back that far: measurement row
    [1, -lead, -lead^2/2] on [p, v, b], the known acceleration's share taken off."""
    filterpy = pytest.importorskip("filterpy.kalman")
    t, _, a3, p3, v3, x0, p0 = _bias_run()
    sa, sv, sb = 0.5, 0.02, 0.05
    xs, _, _, _, _ = kalman_pvb_filter(x0, p0, t, a3, _ok(t), p3, v3, lead,
                                       np.full(t.size, sa), sv, np.full(t.size, sb), 1e9, 0.15)
    kf = filterpy.KalmanFilter(dim_x=3, dim_z=1, dim_u=1)
    kf.x = x0[axis].reshape(3, 1).copy()
    kf.P = np.array([[1.0, 0, 0], [0, 0.01, 0], [0, 0, 0.1]])
    for k in range(t.size):
        if k > 0:
            h = t[k] - t[k - 1]
            kf.F = np.array([[1, h, -h * h / 2], [0, 1, -h], [0, 0, 1]])
            kf.B = np.array([[h * h / 2], [h], [0.0]])
            g = np.array([[h * h / 2], [h], [0.0]])
            kf.Q = sa ** 2 * (g @ g.T) + np.diag([0, sv ** 2 * h, sb ** 2 * h])
            kf.predict(u=np.array([[0.5 * (a3[k - 1, axis] + a3[k, axis])]]))
        if np.isfinite(v3[k, axis]):
            back = lead[k]
            kf.update(np.array([p3[k, axis] - 0.5 * back * back * a3[k, axis]]),
                      R=np.array([[v3[k, axis]]]), H=np.array([[1.0, -back, -0.5 * back * back]]))
        assert np.allclose(xs[k, axis], kf.x.ravel(), atol=1e-9, rtol=0)


def test_bias_filter_matches_filterpy_per_axis():
    _assert_bias_filter_matches_filterpy(1, np.zeros(_bias_run()[0].size))


def test_bias_filter_with_frames_between_samples_matches_filterpy():
    t, _, _, _, v3, _, _ = _bias_run()
    rng = np.random.default_rng(11)
    lead = np.where(np.isfinite(v3[:, 0]), rng.uniform(0.0, 0.005, t.size), 0.0)
    _assert_bias_filter_matches_filterpy(2, lead)


def test_a_frame_between_samples_is_compared_at_its_own_time():
    # a wrist at 3 m/s (UTD-MHAD's circles reach it), exact IMU and Kinect; each frame is
    # taken up to a sample interval before the sample it lands on
    t = np.arange(0, 2.0, 0.02)
    rng = np.random.default_rng(5)
    lead = np.zeros(t.size)
    lead[::3] = rng.uniform(0.0, 0.02, t[::3].size)
    speed = 3.0
    pos = np.zeros((t.size, 3))
    pos[:, 0] = speed * (t - lead)  # where the wrist was when the frame was taken
    var = np.full((t.size, 3), np.inf)
    var[::3] = 1e-6
    acc = np.zeros((t.size, 3))
    x0 = np.zeros((3, 3))
    x0[0, 1] = speed
    p0 = np.tile([1e-4, 0, 0, 0.01, 0, 0.1], (3, 1))
    args = (x0, p0, t, acc, _ok(t), pos, var)
    rest = (np.full(t.size, 0.5), 0.02, np.full(t.size, 0.05), 4.0, 0.15)
    at_frame_times = kalman_pvb_filter(*args, lead, *rest)[0][:, 0, 0]
    at_samples = kalman_pvb_filter(*args, np.zeros(t.size), *rest)[0][:, 0, 0]
    settled = t > 0.5
    truth = speed * t
    assert np.max(np.abs(at_frame_times - truth)[settled]) < 0.001
    # taken at their samples, the frames pull the track back by about speed x mean lead
    assert np.mean(truth - at_samples) > 0.01


def test_the_innovations_kernel_gives_the_filters_nis_exactly():
    from pipelines.kernels import kalman_pvb_innovations

    t, truth, a3, p3, v3, x0, p0 = _bias_run()
    args = (x0, p0, t, a3, _ok(t), p3, v3, np.zeros(t.size), np.full(t.size, 0.5), 0.02,
            np.full(t.size, 0.05), 2.0, 0.15)
    nis = kalman_pvb_filter(*args)[2]
    assert np.isfinite(nis).any() and np.isnan(nis).any()
    assert np.array_equal(kalman_pvb_innovations(*args), nis, equal_nan=True)
    assert np.array_equal(kalman_pvb_innovations.py_func(*args), nis, equal_nan=True)


def test_bias_state_learns_a_constant_accelerometer_bias():
    t, truth, a3, p3, v3, x0, p0 = _bias_run()
    xs, ps, _, _, _ = kalman_pvb_filter(x0, p0, t, a3, _ok(t), p3, v3, np.zeros(t.size), np.full(t.size, 0.5), 0.02, np.full(t.size, 0.05), 1e9, 0.15)
    sm, _ = kalman_pvb_smooth(xs, ps, t, a3, _ok(t), np.full(t.size, 0.5), 0.02, np.full(t.size, 0.05), 0.15, False)
    assert abs(np.median(sm[:, 1, 2]) - 0.2) < 0.08
    assert abs(np.median(sm[:, 2, 2]) + 0.1) < 0.08


def test_smoother_beats_filter_and_python_kernels_agree():
    t, truth, a3, p3, v3, x0, p0 = _bias_run()
    args = (x0, p0, t, a3, _ok(t), p3, v3, np.zeros(t.size), np.full(t.size, 0.5), 0.02, np.full(t.size, 0.05), 4.0, 0.15)
    xs, ps, nis, infl, _ = kalman_pvb_filter(*args)
    xs_py, ps_py, _, _, _ = kalman_pvb_filter.py_func(*args)
    assert np.allclose(xs, xs_py, atol=1e-12) and np.allclose(ps, ps_py, atol=1e-12)
    sm, var = kalman_pvb_smooth(xs, ps, t, a3, _ok(t), np.full(t.size, 0.5), 0.02, np.full(t.size, 0.05), 0.15, False)
    sm_py, var_py = kalman_pvb_smooth.py_func(xs, ps, t, a3, _ok(t), np.full(t.size, 0.5), 0.02, np.full(t.size, 0.05), 0.15, False)
    assert np.allclose(sm, sm_py, atol=1e-10) and np.allclose(var, var_py, atol=1e-12)
    err_filter = np.sqrt(np.mean((xs[:, 0, 0] - truth) ** 2))
    err_smooth = np.sqrt(np.mean((sm[:, 0, 0] - truth) ** 2))
    assert err_smooth < 0.8 * err_filter
    assert np.all(var[:, 0] <= ps[:, 0, 0] * (1 + 1e-6))  # smoothing never adds uncertainty


@pytest.mark.parametrize("block", [1, 7, 64, 600, 1000])
def test_block_wise_smoother_equals_the_stored_one(block):
    # the memory-lean offline path re-runs the filter per block: same answer for any block
    t, _, a3, p3, v3, x0, p0 = _bias_run()
    p3 = p3.copy()
    p3[406] += 0.08  # a jump, so the gating (coupled over axes) is exercised
    ok = _ok(t)
    ok[:50] = False  # and the coasting model
    sa = np.full(t.size, 0.5)
    args = (x0, p0, t, a3, ok, p3, v3, np.zeros(t.size), sa, 0.02, np.full(t.size, 0.05), 4.0, 0.15)
    xs, ps, nis, infl, _ = kalman_pvb_filter(*args)
    sm, var = kalman_pvb_smooth(xs, ps, t, a3, ok, sa, 0.02, np.full(t.size, 0.05), 0.15, False)
    pos, var_b, bias, nis_b, infl_b = kalman_pvb_fused_smoothed(*args, block)
    # the stored path keeps covariances in float32, the block-wise one in float64
    assert np.allclose(pos, sm[:, :, 0], atol=1e-7, rtol=0)
    assert np.allclose(bias, sm[:, :, 2], atol=1e-5, rtol=0)
    assert np.allclose(var_b, var, rtol=1e-5, atol=0)
    assert np.array_equal(np.isnan(nis_b), np.isnan(nis))
    assert np.allclose(infl_b, infl, rtol=1e-6) and infl_b.max() > 10
    whole = kalman_pvb_fused_smoothed(*args, t.size)
    assert np.array_equal(pos, whole[0]) and np.array_equal(var_b, whole[1])


def test_jumping_joint_is_down_weighted():
    t, truth, a3, p3, v3, x0, p0 = _bias_run()
    p3 = p3.copy()
    jump = 406  # a Kinect frame (every 7th sample)
    assert np.isfinite(v3[jump, 0])
    p3[jump] += 0.08  # the joint jumps 8 cm for one frame
    gated = kalman_pvb_filter(x0, p0, t, a3, _ok(t), p3, v3, np.zeros(t.size), np.full(t.size, 0.5), 0.02, np.full(t.size, 0.05), 4.0, 0.15)
    ungated = kalman_pvb_filter(x0, p0, t, a3, _ok(t), p3, v3, np.zeros(t.size), np.full(t.size, 0.5), 0.02, np.full(t.size, 0.05), 1e9, 0.15)
    pull_gated = abs(gated[0][jump, 0, 0] - truth[jump])
    pull_ungated = abs(ungated[0][jump, 0, 0] - truth[jump])
    assert gated[3][jump] > 10  # variance inflated
    assert pull_gated < 0.3 * pull_ungated


def test_predict_ahead_from_own_index_is_identity():
    t, _, a3, p3, v3, x0, p0 = _bias_run()
    xs, _, _, _, _ = kalman_pvb_filter(x0, p0, t, a3, _ok(t), p3, v3, np.zeros(t.size), np.full(t.size, 0.5), 0.02, np.full(t.size, 0.05), 4.0, 0.15)
    same = predict_ahead(xs, t, a3, _ok(t), 0.15, np.arange(t.size), np.arange(t.size))
    assert np.array_equal(same, xs[:, :, 0])
    # from 10 samples back with zero-error inputs the propagation is exact kinematics
    back = np.clip(np.arange(t.size) - 10, 0, None)
    ahead = predict_ahead(xs, t, a3, _ok(t), 0.15, back, np.arange(t.size))
    i = 300
    j = back[i]
    p, v, b = xs[j, 0]
    for k in range(j + 1, i + 1):
        dt = t[k] - t[k - 1]
        u = 0.5 * (a3[k - 1, 0] + a3[k, 0]) - b
        p += dt * v + 0.5 * dt * dt * u
        v += dt * u
    assert ahead[i, 0] == pytest.approx(p, abs=1e-12)


def test_without_a_usable_imu_the_track_slows_down_in_a_gap():
    # a wrist moving at 1 m/s, then a Kinect gap; no IMU: coasting must not fly on at 1 m/s
    t = np.arange(400) * 0.005
    pos = np.column_stack([1.0 * t, np.zeros_like(t), np.zeros_like(t)])
    var = np.full((t.size, 3), np.inf)
    var[:200:7] = 1e-6
    acc = np.zeros((t.size, 3))
    x0 = np.zeros((3, 3))
    p0 = np.tile([1.0, 0, 0, 0.01, 0, 0.1], (3, 1))
    walk = np.full(t.size, 0.05)
    args = (x0, p0, t, acc, np.zeros(t.size, bool), pos, var, np.zeros(t.size),
            np.full(t.size, 3.0), 0.02, walk)
    coast = kalman_pvb_filter(*args, 4.0, 0.15)[0]
    v_start = coast[199, 0, 1]
    assert v_start > 0.5  # it was tracking the motion (damped between frames)
    travelled = coast[-1, 0, 0] - coast[199, 0, 0]
    assert travelled == pytest.approx(v_start * 0.15 * (1 - np.exp(-1.0 / 0.15)), rel=0.05)
    smooth, _ = kalman_pvb_smooth(coast.copy(), kalman_pvb_filter(*args, 4.0, 0.15)[1], t, acc,
                                  np.zeros(t.size, bool), np.full(t.size, 3.0), 0.02, walk,
                                  0.15, False)
    assert np.all(np.isfinite(smooth))


def test_a_joint_that_jumps_away_and_back_is_left_out_not_followed(tmp_path):
    """The Kinect wrist snapped 13 cm away for a second: offline and on the live page the
    frames between the jump and its return are left out (kalman: jump_m), and the summary
    says so; kept, the smoother gives in to them within a few tenths of a second."""
    from dataclasses import replace
    from pathlib import Path

    from handfuse_app import metrics
    from handfuse_app.inputs import fuse
    from handfuse_app.report import summary_line
    from handfuse_app.simulator import simulate_session

    rec = simulate_session(shape="words", seed=3)
    k, truth = rec.kinect, rec.truth
    away = (k.t_s > 10.0) & (k.t_s < 11.0)
    rec = replace(rec, kinect=replace(k, pos_m=k.pos_m + np.outer(away, [0.12, 0.0, 0.06])))
    inside = (truth.t_s > 10.0) & (truth.t_s < 11.0)

    def rmse_m(t_s, pos_m):
        est = np.column_stack([np.interp(truth.t_s, t_s, pos_m[:, i]) for i in range(3)])
        return float(np.sqrt(np.mean(np.sum((est - truth.pos_m) ** 2, axis=1)[inside])))

    hold_m = rmse_m(truth.t_s, metrics.kinect_hold(rec.kinect, truth.t_s))
    result = fuse(rec)
    assert rmse_m(result.trajectory.t_s, result.trajectory.pos_m) < 0.2 * hold_m
    assert f"{int(away.sum())} Kinect frames left out where the joint jumped" in \
        summary_line(result)
    default_yaml = Path(__file__).resolve().parents[1] / "pipelines" / "default.yaml"
    kept = tmp_path / "kept.yaml"
    kept.write_text(default_yaml.read_text().replace("kalman: {model: bias,",
                                                     "kalman: {jump_m: 0, model: bias,"))
    followed = fuse(rec, pipeline_name=str(kept)).trajectory
    assert rmse_m(followed.t_s, followed.pos_m) > 0.7 * hold_m
    # the live page, smoothed over the past, leaves them out too
    from pipelines.live_page import result_page

    live = fuse(rec, pipeline_name="live", mode="live")
    page = result_page(live.signals, live.pipeline).trajectory
    assert rmse_m(page.t_s, page.pos_m) < 0.2 * hold_m


def test_jump_detection_leaves_fast_real_motion_alone():
    """Fast motion the IMU saw (a 2-m/s swing) is no jump: nothing is left out."""
    from pipelines.kinect_losses import jumped_away_and_back

    t = np.arange(0.0, 3.0, 0.005)
    track = np.column_stack([0.3 * np.sin(2 * np.pi * t), np.zeros_like(t), np.ones_like(t)])
    var = np.full((t.size, 3), np.inf)
    var[::7] = 0.004 ** 2  # a frame every 35 ms
    noisy = track + np.random.default_rng(1).normal(0, 0.004, track.shape)
    assert not jumped_away_and_back(t, noisy, var, track, min_step_m=0.05, max_s=5.0).any()
    jumped = noisy.copy()
    jumped[(t > 1.0) & (t < 1.5)] += [0.1, 0.0, 0.0]
    drop = jumped_away_and_back(t, jumped, var, track, min_step_m=0.05, max_s=5.0)
    assert np.array_equal(drop, np.isfinite(var[:, 0]) & (t > 1.0) & (t < 1.5))


def test_the_bias_walks_slower_where_the_gyro_bias_is_known():
    """Once a still start or a profile gave the gyro bias, the tilt's error (and the gravity
    leak the bias state takes up) wanders far less than while the bias is learnt."""
    from dataclasses import replace

    from handfuse_app.samples import ImuStream
    from pipelines.signals import Signals
    from pipelines.signals import gyro_bias_unknown_mask
    from pipelines.stages.kalman import Kalman, bias_walk

    t = np.arange(100) * 0.01
    imu = ImuStream(t, np.tile([0.0, 0.0, 1.0], (100, 1)), np.zeros((100, 3)))
    learnt_from_30 = gyro_bias_unknown_mask(Signals(imu, None, gyro_bias_unknown_from=30))
    assert not learnt_from_30[:30].any() and learnt_from_30[30:].all()
    assert not gyro_bias_unknown_mask(Signals(imu, None)).any()
    cfg = Kalman.Settings()
    assert np.all(bias_walk(cfg, 100, learnt_from_30) == cfg.bias_sigma_mps2_per_sqrt_s)
    cfg = replace(cfg, bias_sigma_gyro_known_mps2_per_sqrt_s=0.01)
    walk = bias_walk(cfg, 100, learnt_from_30)
    assert np.all(walk[:30] == 0.01) and np.all(walk[30:] == cfg.bias_sigma_mps2_per_sqrt_s)
    # nothing said about the gyro bias: the walk of a bias being learnt
    assert np.all(bias_walk(cfg, 100) == cfg.bias_sigma_mps2_per_sqrt_s)


def test_the_imu_alone_carries_an_outage_only_once_the_bias_is_learnt_or_the_hand_is_fast():
    from pipelines.stages.kalman import imu_only_reach_s

    ps = np.zeros((4, 3, 6), dtype=np.float32)
    ps[:, :, 5] = [[0.1], [0.1], [0.001], [0.001]]  # bias variance: unknown, unknown, known
    recent = np.array([0.2, 2.0, 0.2, 2.0])  # writing, drawing in the air
    reach = imu_only_reach_s(recent, ps, 0.1, 0.5)
    assert reach[0] == pytest.approx(0.1)  # only over the frames' usual lateness
    assert np.isinf(reach[1:]).all()


def test_the_imu_alone_carries_no_outage_of_a_writing_hand_on_a_weak_alignment():
    """A recording whose live fit scored 0.66 ran 15-30 cm off in 2-s outages."""
    from pipelines.stages.kalman import imu_only_reach_s

    ps = np.full((3, 3, 6), 0.001, dtype=np.float32)  # the bias known everywhere
    recent = np.array([0.2, 0.2, 2.0])  # writing, writing, drawing in the air
    score = np.array([0.95, 0.66, 0.66])
    reach = imu_only_reach_s(recent, ps, 0.1, 0.5, score, 0.8)
    assert np.isinf(reach[0]) and reach[1] == pytest.approx(0.1) and np.isinf(reach[2])
    assert np.isinf(imu_only_reach_s(recent, ps, 0.1, 0.5, score, 0.0)).all()  # 0 = off


def test_decaying_peak_streams_as_in_one_pass():
    from pipelines.kernels import decaying_peak

    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.004, 0.006, 500))
    speed = rng.uniform(0.0, 1.0, 500)
    whole = decaying_peak(speed, t, 1.0, 0.0, t[0])
    first = decaying_peak(speed[:200], t[:200], 1.0, 0.0, -np.inf)
    rest = decaying_peak(speed[200:], t[200:], 1.0, first[-1], t[199])
    assert np.array_equal(np.concatenate([first, rest]), whole)
    assert np.allclose(decaying_peak.py_func(speed, t, 1.0, 0.0, t[0]), whole)
    assert np.all(whole >= speed)
    # a second after a lone peak it has decayed to 1/e of it
    spike = np.zeros(t.size)
    spike[100] = 1.0
    later = int(np.searchsorted(t, t[100] + 1.0))
    assert decaying_peak(spike, t, 1.0, 0.0, t[0])[later] == pytest.approx(
        np.exp(-(t[later] - t[100])), rel=1e-9)


def test_the_reach_without_frames_counts_from_the_filters_own_time():
    # the track carried ahead over a 50-ms latency is not yet without frames: a 0.1-s
    # reach past the last frame ends 0.15 s after it at the output
    from pipelines.stages.kalman import imu_only_span

    t = np.arange(100) * 0.01
    to_index = np.arange(100)
    from_index = np.maximum(to_index - 5, 0)
    last = np.full(100, 10)  # the last frame landed at 0.1 s
    _, to = imu_only_span(t, from_index, to_index, last, 1.0, np.full(100, 0.104))
    assert to[-1] == 25 and np.array_equal(to[:26], np.arange(26))
    _, to = imu_only_span(t, from_index, to_index, last, 1.0)  # the 1-s limit alone
    assert np.array_equal(to, to_index)
