"""The streaming LiveFuser gives the batch live answer, sample by sample."""

from dataclasses import replace
from pathlib import Path

import numpy as np

from handfuse_app.inputs import fuse
from pipelines.live import LiveFuser


def _stream(recording, *, imu_batch=7, pipeline="live"):
    fuser = LiveFuser(pipeline)
    imu, kinect = recording.imu, recording.kinect
    k = 0
    for start in range(0, len(imu), imu_batch):
        batch = imu.slice(slice(start, start + imu_batch))
        # frames that exist by the end of this batch arrive first (as from a driver)
        k_end = int(np.searchsorted(kinect.t_s, batch.t_s[-1], side="right"))
        if k_end > k:
            fuser.push_kinect(kinect.slice(slice(k, k_end)))
            k = k_end
        fuser.push_imu(batch)
    return fuser


def _same_track(a_m, b_m, atol_m=1e-5) -> bool:
    """Unknown (NaN, before the first Kinect frame) in the same rows, close elsewhere."""
    known = np.isfinite(a_m[:, 0])
    return np.array_equal(known, np.isfinite(b_m[:, 0])) and \
        np.max(np.abs(a_m[known] - b_m[known])) < atol_m


def _rmse_m(truth, t_s, pos_m, inside) -> float:
    """RMSE (m) of a track (t_s, pos_m) against the truth over the truth's rows inside."""
    est = np.column_stack([np.interp(truth.t_s, t_s, pos_m[:, i]) for i in range(3)])
    return float(np.sqrt(np.mean(np.sum((est - truth.pos_m) ** 2, axis=1)[inside])))


def _live_with(directory, kalman_setting: str) -> str:
    """A copy of the live preset in directory with one more kalman setting."""
    live_yaml = Path(__file__).resolve().parents[1] / "pipelines" / "live.yaml"
    path = directory / "live-with.yaml"
    path.write_text(live_yaml.read_text().replace(
        "kalman: {model: bias,", f"kalman: {{{kalman_setting}, model: bias,"))
    return str(path)


def test_stream_equals_batch_live():
    from handfuse_app.simulator import simulate_session

    # seed 0: a frame arrives just as the latency becomes known (not in every session)
    rec = simulate_session(shape="words", seed=0, n_words=4, n_random_outages=1)
    batch = fuse(rec, pipeline_name="live", mode="live").trajectory
    fuser = _stream(rec)
    stream = fuser.trajectory()
    assert len(stream) == len(batch)
    assert fuser.latency_s > 0  # the latency was estimated and applied
    assert _same_track(stream.pos_m, batch.pos_m)  # chunked vs whole-array rounding
    assert np.array_equal(stream.pen, batch.pen)
    # the frames that arrive just as the latency becomes known are too late for both
    assert 0 < fuser.late_frames <= 3
    t, pos = fuser.latest()
    assert t == rec.imu.t_s[-1] and np.allclose(pos, batch.pos_m[-1], atol=1e-6)


def test_stream_of_single_samples_at_50_hz_equals_batch_live():
    """One sample per push, as a slow link delivers them: the first push alone does not
    tell the sample rate (the filters must not assume one)."""
    from handfuse_app.simulator import simulate_session

    rec = simulate_session(shape="words", seed=2, n_words=2, imu_rate_hz=50.0)
    batch = fuse(rec, pipeline_name="live", mode="live").trajectory
    fuser = _stream(rec, imu_batch=1)
    stream = fuser.trajectory(with_pen=False)
    assert len(stream) == len(batch)
    assert _same_track(stream.pos_m, batch.pos_m)
    assert np.nanmax(batch.pos_m[:, 0]) - np.nanmin(batch.pos_m[:, 0]) > 0.05  # a moving track


def test_streamed_rest_gain_equals_the_batch_stage(tmp_path):
    # a sensor put down tilted after a flip: the rest gain relevels it the same either way
    from dataclasses import replace

    from handfuse_app.simulator import simulate_session
    from pipelines.quaternion import to_matrix

    preset = (Path(__file__).resolve().parents[1] / "pipelines" / "live.yaml").read_text()
    assert "rest_beta_rad_per_s" not in preset
    pipeline = tmp_path / "live_rest.yaml"
    assert "init: accelerometer," in preset
    pipeline.write_text(preset.replace("init: accelerometer,",
                                       "init: accelerometer, rest_beta_rad_per_s: 0.5,"))

    rec = simulate_session(shape="words", seed=3, n_words=2)
    imu = rec.imu
    tilted = np.tile([0.0, 0.87, -0.5], (800, 1))  # 120 degrees from level, resting
    t_rest = imu.t_s[-1] + (1 + np.arange(800)) / imu.rate_hz
    imu = replace(imu, t_s=np.concatenate([imu.t_s, t_rest]),
                  acc_g=np.concatenate([imu.acc_g, tilted]),
                  gyro_dps=np.concatenate([imu.gyro_dps, np.zeros((800, 3)) + 0.1]),
                  seq=None)
    rec = replace(rec, imu=imu)
    batch = fuse(rec, pipeline_name=str(pipeline), mode="live").signals.quat
    fuser = _stream(rec, imu_batch=5, pipeline=str(pipeline))
    stream = fuser._quat.view
    assert np.allclose(stream, batch, atol=1e-9)
    up = to_matrix(stream[-1]).T @ [0.0, 0.0, 1.0]
    assert np.degrees(np.arccos(np.clip(up @ tilted[0] / np.linalg.norm(tilted[0]), -1, 1))) < 3


def test_streamed_gyro_bias_learning_equals_batch_live():
    # no still start: the live preset learns the gyro bias, streamed the same as in batch
    from handfuse_app.simulator import simulate_session

    rec = simulate_session(shape="words", seed=0, n_words=2, static_start_s=0.0)
    result = fuse(rec, pipeline_name="live", mode="live")
    # the wrist starts moving before the 100 still samples the bias needs
    assert 0 <= result.signals.gyro_bias_unknown_from < 100
    fuser = _stream(rec, imu_batch=9)
    assert np.allclose(fuser._quat.view, result.signals.quat, atol=1e-9)
    assert np.allclose(np.degrees(fuser._gyro_bias_rads),
                       result.signals.diagnostics["gyro_bias_learnt_dps"], atol=1e-9)
    assert _same_track(fuser.trajectory().pos_m, result.trajectory.pos_m)


def test_streamed_heading_windows_equal_batch_live():
    # past two heading windows (2 min) each block's heading comes from the latest minute
    from handfuse_app.simulator import simulate_session

    rec = simulate_session(shape="words", seed=4, duration_s=150.0)
    result = fuse(rec, pipeline_name="live", mode="live")
    fuser = _stream(rec, imu_batch=50)
    assert _same_track(fuser.trajectory(with_pen=False).pos_m, result.trajectory.pos_m)
    axes = fuser._axes_stage
    turned = axes.live_rotation(rec.imu.t_s, result.signals.acc_earth_mps2, rec.kinect,
                                rec.imu.t_s[-1], fuser._current_fit)
    assert not np.allclose(turned, fuser._current_fit.rotation)  # the heading was re-fitted


def test_position_is_unknown_until_the_first_kinect_frame(tmp_path):
    # not the camera's origin: a page drawn from it had a 1-m line from there to the desk
    from handfuse_app.interchange import read_trajectory_csv, write_trajectory_csv
    from handfuse_app.simulator import simulate_session

    rec = simulate_session(shape="words", seed=0, n_words=1)
    traj = fuse(rec, pipeline_name="live", mode="live").trajectory
    first_frame_s = rec.kinect.t_s[0]
    before = traj.t_s < first_frame_s
    assert before.any() and np.all(np.isnan(traj.pos_m[before]))
    assert not traj.pen[before].any()
    assert np.all(np.isfinite(traj.pos_m[traj.t_s > first_frame_s + 0.1]))
    fuser = _stream(rec)
    assert _same_track(fuser.trajectory().pos_m, traj.pos_m)
    # and trajectory.csv carries it as empty x,y,z that read back as unknown
    write_trajectory_csv(tmp_path / "t.csv", traj)
    back = read_trajectory_csv(tmp_path / "t.csv")
    assert np.array_equal(np.isnan(back.pos_m), np.isnan(traj.pos_m))
    assert not back.pen[before].any()


def test_a_long_outage_is_held_after_a_second_of_imu_alone_streamed_as_in_batch(tmp_path):
    """Past live_imu_only_max_s (1 s) without a Kinect frame the live track stops
    following the IMU alone and holds: a 4-s outage stays within hold-the-last-frame
    error instead of drifting tens of centimetres; the stream does the same."""
    from handfuse_app import metrics
    from handfuse_app.simulator import simulate_session

    rec = simulate_session(shape="words", seed=2, outages_s=[(8.0, 12.0)])
    batch = fuse(rec, pipeline_name="live", mode="live").trajectory
    truth = rec.truth
    inside = (truth.t_s > 8.0) & (truth.t_s < 12.0)

    def outage_rmse_m(pos_m):
        return _rmse_m(truth, batch.t_s, pos_m, inside)

    hold_m = outage_rmse_m(metrics.kinect_hold(rec.kinect, batch.t_s))
    assert outage_rmse_m(batch.pos_m) < 1.5 * hold_m
    # held from 1 s after the last frame the filter had until the frames come back
    still = (batch.t_s > 9.2) & (batch.t_s < 12.0)
    assert np.ptp(batch.pos_m[still], axis=0).max() < 1e-9
    assert _same_track(_stream(rec).trajectory().pos_m, batch.pos_m)
    # never held, the IMU alone drifts off (seed 2: 10 cm, against 8 cm holding the last
    # frame and 7 cm held after a second)
    never = _live_with(tmp_path, "live_imu_only_max_s: .inf")
    drifting = fuse(rec, pipeline_name=never, mode="live").trajectory
    assert outage_rmse_m(drifting.pos_m) > 1.15 * hold_m
    assert outage_rmse_m(drifting.pos_m) > 1.3 * outage_rmse_m(batch.pos_m)


def test_a_weak_alignment_holds_an_outage_streamed_as_in_batch(tmp_path):
    """live_imu_only_min_score: with the bar above every fit's score the writing hand is
    held from the first outage sample on, in batch and stream alike; with it off the IMU
    carries the track."""
    from handfuse_app.simulator import simulate_session

    rec = simulate_session(shape="words", seed=2, outages_s=[(8.0, 9.0)])
    strict = _live_with(tmp_path, "live_imu_only_min_score: 1.0")
    batch = fuse(rec, pipeline_name=strict, mode="live")
    scores = batch.signals.diagnostics["live_fit_score"]
    assert 0.5 < scores.max() < 1.0  # fitted, scored, below the bar
    pos = batch.trajectory.pos_m
    inside = (batch.trajectory.t_s > 8.3) & (batch.trajectory.t_s < 9.0)
    assert np.ptp(pos[inside], axis=0).max() < 1e-9  # held
    assert _same_track(_stream(rec, pipeline=strict).trajectory().pos_m, pos)
    free = fuse(rec, pipeline_name=_live_with(tmp_path, "live_imu_only_min_score: 0"),
                mode="live").trajectory.pos_m
    assert np.ptp(free[inside], axis=0).max() > 0.005  # the IMU moves it


def test_warm_up_loads_every_kernel_a_recording_first_calls():
    """record warms the live fusion up before the devices open, so that its first read does
    not wait for the kernels (half a minute to compile on a machine with none cached): in a
    fresh interpreter, warm_up leaves each kernel the first push and the live page call
    loaded, and a real first push then loads none."""
    import subprocess
    import sys

    script = """
import numpy as np
from numba.core.registry import CPUDispatcher
import pipelines.kernels as kernels
from pipelines.live import LiveFuser, warm_up

def loaded():
    return {name for name, f in vars(kernels).items()
            if isinstance(f, CPUDispatcher) and f.signatures}

warm_up(with_page=True)
after_warm_up = loaded()
from handfuse_app.simulator import simulate_session
rec = simulate_session(shape="words", seed=1, n_words=2)
fuser = LiveFuser("live")
fuser.push_kinect(rec.kinect)
fuser.push_imu(rec.imu)
fuser.latest()
fuser.page()
print(sorted(after_warm_up))
print(sorted(loaded() - after_warm_up))
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=600, cwd=Path(__file__).resolve().parents[1])
    assert done.returncode == 0, done.stderr
    warmed, missed = done.stdout.strip().splitlines()[-2:]
    for kernel in ("madgwick_imu_bias", "earth_linear_acc", "kalman_pvb_filter",
                   "predict_ahead", "kalman_pvb_fused_smoothed"):
        assert kernel in warmed
    assert missed == "[]", f"kernels a first push still loads: {missed}"


def test_an_outage_just_after_the_imu_is_aligned_streamed_as_in_batch(tmp_path):
    """Simulated words seed 5 lose the Kinect at 4.0 s, a tenth of a second after the live
    alignment turned the IMU on. Had the filter only its prior for the accelerometer bias
    (0.32 m/s^2, 16 cm off in a second), the IMU alone would take the track 9.9 cm off
    inside the outage against 3.0 cm for holding. The time before the alignment is
    replayed on the IMU, so the bias is learnt from the still start: the track follows the
    writing through the outage, in the stream as in batch. Without the replay the track
    is held instead (the filter does not know the bias), and without either it runs off."""
    from handfuse_app import metrics
    from handfuse_app.simulator import simulate_session

    rec = simulate_session(shape="words", seed=5, n_random_outages=3, duration_s=30.0)
    start, end = metrics.outage_intervals(rec.kinect)[0]
    assert 3.9 < start < 4.1
    truth = rec.truth
    inside = (truth.t_s > start) & (truth.t_s < end)

    def outage_rmse_m(traj):
        return _rmse_m(truth, traj.t_s, traj.pos_m, inside)

    batch = fuse(rec, pipeline_name="live", mode="live").trajectory
    hold_m = outage_rmse_m(replace(batch, pos_m=metrics.kinect_hold(rec.kinect, batch.t_s)))
    assert outage_rmse_m(batch) < 0.5 * hold_m
    assert _same_track(_stream(rec).trajectory().pos_m, batch.pos_m)

    no_replay = _live_with(tmp_path, "live_replay_s: 0")
    held_track = fuse(rec, pipeline_name=no_replay, mode="live").trajectory
    assert outage_rmse_m(held_track) < 1.5 * hold_m
    # held 0.1 s after the last frame the filter had (the frames' usual lateness), until
    # the live latency is fixed (0.9 s into the outage) and the track is carried on by it
    held = (held_track.t_s > start + 0.25) & (held_track.t_s < start + 0.8)
    assert np.ptp(held_track.pos_m[held], axis=0).max() < 1e-9
    assert _same_track(_stream(rec, pipeline=no_replay).trajectory().pos_m, held_track.pos_m)
    # without the hold rule either the IMU alone runs off
    off = _live_with(tmp_path, "live_replay_s: 0, live_imu_only_bias_sigma_mps2: .inf")
    assert outage_rmse_m(fuse(rec, pipeline_name=off, mode="live").trajectory) > 2 * hold_m


def test_the_replay_learns_the_bias_a_still_start_shows():
    """Two seconds of a resting hand, its IMU acceleration (earth frame) off by a constant
    that the rotation turns: replayed on the IMU, the filter ends them knowing the offset
    in the Kinect frame, where the Kinect-only filter knows nothing of it."""
    from pipelines.engine import load_pipeline
    from pipelines.stages.kalman import bias_walk, replay_with_imu

    cfg = next(s for s in load_pipeline("live").stages if s.stage_name == "kalman").settings
    rng = np.random.default_rng(0)
    t_s = np.arange(400) / 200.0
    offset_earth = np.array([0.2, -0.1, 0.15])
    acc_earth = offset_earth + rng.normal(0.0, 0.02, size=(t_s.size, 3))
    rotation = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    pos = np.tile([0.1, 0.2, 0.9], (t_s.size, 1)) + rng.normal(0.0, 0.004, size=(t_s.size, 3))
    var = np.full((t_s.size, 3), np.inf)
    var[::7] = 0.004 ** 2  # a frame every seventh sample, about 30 Hz
    kinect_only = np.zeros((t_s.size, 3, 3))
    kinect_only[:, :, 0] = [0.1, 0.2, 0.9]
    x, p = replay_with_imu(t_s, acc_earth, rotation, pos, var, np.zeros(t_s.size),
                           bias_walk(cfg, t_s.size), kinect_only, t_s.size - 1, cfg)
    assert np.allclose(x[:, 2], rotation @ offset_earth, atol=0.03)
    assert np.all(np.sqrt(p[:, 5]) < 0.1)  # the prior's 0.32 m/s^2 is gone
    assert np.allclose(x[:, 0], [0.1, 0.2, 0.9], atol=0.005)


def test_a_drawing_arm_is_not_replayed(tmp_path):
    """UTD-MHAD's arm moves at 1-3 m/s before its first alignment: a bias learnt over that
    second on a rotation fitted from it misleads the gaps after it (the bench's UTD-MHAD
    live ratio 0.58x -> 0.62x hold), so the live track is as without the replay."""
    from conftest import shared_data
    from handfuse_app.utd_mhad import load_utd

    inertial = shared_data("utd-mhad", "a9_s1_t1_inertial.mat")
    rec = load_utd(inertial, str(inertial).replace("_inertial", "_skeleton"))
    result = fuse(rec, pipeline_name="live", mode="live")
    assert result.signals.diagnostics["live_aligned_from"] is not None
    no_replay = fuse(rec, pipeline_name=_live_with(tmp_path, "live_replay_s: 0"), mode="live")
    assert np.array_equal(result.trajectory.pos_m, no_replay.trajectory.pos_m, equal_nan=True)
