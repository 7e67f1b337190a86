"""Madgwick stage: oracle (the ahrs package) and physics."""

import numpy as np
import pytest
from scipy.io import loadmat

from conftest import shared_data
from pipelines import quaternion
from pipelines.kernels import madgwick_imu, madgwick_imu_bias


def _example():
    data = loadmat(shared_data("madgwick-example", "ExampleData.mat"))
    return data["Gyroscope"].astype(float), data["Accelerometer"].astype(float)


def test_matches_ahrs_madgwick_on_example_data():
    ahrs = pytest.importorskip("ahrs")
    gyro_dps, acc_g = _example()
    rate_hz = 256.0
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    reference = ahrs.filters.Madgwick(gyr=np.radians(gyro_dps), acc=acc_g, frequency=rate_hz,
                                      gain=0.1, q0=q0).Q
    ours = madgwick_imu(q0, np.radians(gyro_dps[1:]), acc_g[1:], np.full(len(acc_g) - 1,
                        1.0 / rate_hz), 0.1)
    assert np.max(np.abs(ours - reference[1:])) < 1e-6


def test_compiled_kernel_equals_python_kernel():
    gyro_dps, acc_g = _example()
    args = (np.array([1.0, 0, 0, 0]), np.radians(gyro_dps[:2000]), acc_g[:2000],
            np.full(2000, 1 / 256.0), 0.05)
    assert np.allclose(madgwick_imu(*args), madgwick_imu.py_func(*args), atol=1e-12)


def test_ninety_degree_turn_about_z():
    # 1 s at 90 deg/s about z with gravity on z: heading turns by exactly 90 degrees
    n = 1000
    gyro = np.tile([0.0, 0.0, np.radians(90.0)], (n, 1))
    acc = np.tile([0.0, 0.0, 1.0], (n, 1))
    q = madgwick_imu(np.array([1.0, 0, 0, 0]), gyro, acc, np.full(n, 1e-3), 0.1)[-1]
    expected = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    assert quaternion.angle_between_deg(q, expected) < 0.05


def test_static_tilted_sensor_converges_from_identity():
    # sensor tilted 30 degrees about x: accelerometer reads g in (0, sin, cos)
    tilt = np.radians(30.0)
    acc = np.tile([0.0, np.sin(tilt), np.cos(tilt)], (4000, 1))
    gyro = np.tile([1e-9, 0.0, 0.0], (4000, 1))
    q = madgwick_imu(np.array([1.0, 0, 0, 0]), gyro, acc, np.full(4000, 1 / 200.0), 0.1)[-1]
    up_in_body = quaternion.to_matrix(q).T @ np.array([0, 0, 1.0])
    assert np.allclose(up_in_body, acc[0], atol=1e-3)


def test_init_from_accelerometer_is_level():
    acc = np.array([0.3, -0.4, 0.866])
    q = quaternion.from_gravity(acc)
    assert np.allclose(quaternion.to_matrix(q) @ (acc / np.linalg.norm(acc)), [0, 0, 1],
                       atol=1e-12)


@pytest.mark.parametrize("window", [2, 5, 50])
def test_rest_detection_looks_only_back(window):
    from pipelines.stages.orientation import at_rest

    rng = np.random.default_rng(4)
    n = 400
    gyro = rng.normal(0, 1.0, (n, 3))
    gyro[100:180] += 40.0  # a movement
    acc = np.tile([0.0, 0.0, 1.05], (n, 1)) + rng.normal(0, 0.002, (n, 3))  # 5 % scale error
    acc[250:260, 2] += 0.2  # a knock
    rest = at_rest(acc, gyro, window=window, gyro_max_dps=3.0 * np.sqrt(3), acc_std_g=0.01)
    gyro_ok = np.linalg.norm(gyro, axis=1) < 3.0 * np.sqrt(3)
    for i in range(n):
        past = slice(max(0, i - window + 1), i + 1)
        spread = np.sqrt(np.sum(np.var(acc[past], axis=0)))
        expected = gyro_ok[past].all() and spread < 0.01
        assert rest[i] == expected, i
    assert rest[:100].mean() > 0.9 and not rest[100:180].any()


def _rest_flags_by_cumsums(acc_g, fast, window, acc_std_g, reference_g):
    """rest_flags as it was written in numpy (trailing sums as differences of cumsums)."""
    def trailing(x):
        c = np.cumsum(x)
        out = c.copy()
        out[window:] -= c[:-window]
        return out
    count = np.minimum(np.arange(1, acc_g.shape[0] + 1), window)
    var = np.zeros(acc_g.shape[0])
    for axis in range(3):
        a = acc_g[:, axis] - reference_g[axis]
        mean = trailing(a) / count
        var += trailing(a * a) / count - mean * mean
    return (trailing(fast.astype(np.float64)) == 0) & (var < acc_std_g ** 2)


@pytest.mark.parametrize("window", [1, 3, 50, 5000])
def test_the_rest_kernel_gives_the_numpy_flags_exactly(window):
    from pipelines.kernels import rest_window_flags
    from pipelines.stages.orientation import rest_flags

    rng = np.random.default_rng(window)
    n = 3000
    # a still sensor: the variance sits near the threshold, where rounding would show
    acc = np.tile([0.1, -0.2, 1.0], (n, 1)) + rng.normal(0, 0.01, (n, 3))
    fast = rng.random(n) < 0.01
    expected = _rest_flags_by_cumsums(acc, fast, window, 0.017, acc[0])
    assert 0 < expected.sum() < n
    assert np.array_equal(rest_flags(acc, fast, window=window, acc_std_g=0.017,
                                     reference_g=acc[0]), expected)
    assert np.array_equal(rest_window_flags.py_func(acc, fast, window, acc[0], 0.017 ** 2),
                          expected)


def _flipped_sensor(n=1200, rate_hz=200.0):
    """Resting upside-down-ish (120 degrees from level) after a flip the gyro missed."""
    from handfuse_app.samples import ImuStream

    tilt = np.radians(120.0)
    acc = np.tile([0.0, np.sin(tilt), np.cos(tilt)], (n, 1))
    gyro = np.tile([0.2, -0.1, 0.1], (n, 1))  # a little residual bias, deg/s
    return ImuStream(np.arange(n) / rate_hz, acc, gyro), acc[0]


def test_rest_gain_levels_a_flipped_sensor_in_seconds():
    from dataclasses import replace

    from pipelines.signals import Signals
    from pipelines.stages.orientation import Madgwick

    imu, up = _flipped_sensor()
    signals = Signals(imu=imu, kinect=None)
    errors = {}
    for rest_beta in (0.0, 0.5):
        stage = Madgwick(replace(Madgwick.Settings(), beta_rad_per_s=0.01, init="identity",
                                 rest_beta_rad_per_s=rest_beta))
        q = stage.run(signals).quat[-1]  # after 6 s at rest
        up_est = quaternion.to_matrix(q).T @ np.array([0, 0, 1.0])
        errors[rest_beta] = np.degrees(np.arccos(np.clip(up_est @ up, -1, 1)))
    assert errors[0.5] < 2.0  # levelled
    assert errors[0.0] > 100.0  # the writing gain alone has hardly started


def test_rest_gain_settings_are_validated():
    from pipelines.engine import parse_pipeline
    from handfuse_app.errors import ConfigError

    with pytest.raises(ConfigError, match="rest_window_s"):
        parse_pipeline({"schema": 1, "stages": [{"madgwick": {"rest_window_s": 0}}]}, "p.yaml")


def _biased_turns(bias_dps, seconds=60.0, rate_hz=200.0):
    """A level sensor turning back and forth about up, then pitching: gyro reads rate + bias."""
    t = np.arange(int(seconds * rate_hz)) / rate_hz
    yaw_rate = np.radians(40.0) * np.sin(2 * np.pi * 0.2 * t)
    gyro_true = np.column_stack([np.zeros_like(t), np.zeros_like(t), yaw_rate])
    acc = np.tile([0.0, 0.0, 1.0], (t.size, 1))
    return gyro_true + np.radians(bias_dps), acc, np.full(t.size, 1.0 / rate_hz)


def _tilt_deg(q):
    up_in_body = np.einsum("nji,j->ni", quaternion.to_matrix(q), [0.0, 0.0, 1.0])
    return np.degrees(np.arccos(np.clip(up_in_body[:, 2], -1, 1)))


def test_bias_learning_holds_the_tilt_a_gyro_bias_runs_away_with():
    bias_dps = np.array([1.5, -2.0, 0.7])
    gyro, acc, dt = _biased_turns(bias_dps)
    n = len(dt)
    q0 = np.array([1.0, 0, 0, 0])
    plain = madgwick_imu(q0, gyro, acc, dt, 0.01)
    learnt, bias_rads = madgwick_imu_bias(q0, np.zeros(3), gyro, acc, dt, np.full(n, 0.01),
                                          np.full(n, 0.4))
    # 2.5 deg/s of horizontal bias against a 0.57 deg/s gain: the plain filter tilts away
    assert _tilt_deg(plain)[-1] > 20
    assert np.max(_tilt_deg(learnt)[n // 2:]) < 1.0
    # the horizontal components are observable (up is body z here), the vertical is not
    assert np.allclose(np.degrees(bias_rads[:2]), bias_dps[:2], atol=0.05)


def test_bias_learning_off_is_plain_madgwick_and_compiles_alike():
    gyro, acc, dt = _biased_turns([0.5, 0.5, 0.5], seconds=5.0)
    n = len(dt)
    q0 = np.array([1.0, 0, 0, 0])
    off, bias = madgwick_imu_bias(q0, np.zeros(3), gyro, acc, dt, np.full(n, 0.05), np.zeros(n))
    assert np.array_equal(off, madgwick_imu(q0, gyro, acc, dt, 0.05)) and not np.any(bias)
    args = (q0, np.zeros(3), gyro, acc, dt, np.full(n, 0.05), np.full(n, 0.3))
    (q_jit, b_jit), (q_py, b_py) = madgwick_imu_bias(*args), madgwick_imu_bias.py_func(*args)
    assert np.allclose(q_jit, q_py, atol=1e-12) and np.allclose(b_jit, b_py, atol=1e-12)


def test_stream_in_chunks_carries_the_learnt_bias():
    gyro, acc, dt = _biased_turns([1.0, -1.0, 0.0], seconds=10.0)
    n = len(dt)
    beta, gain = np.full(n, 0.01), np.full(n, 0.4)
    whole, bias_whole = madgwick_imu_bias(np.array([1.0, 0, 0, 0]), np.zeros(3), gyro, acc, dt,
                                          beta, gain)
    q, b, parts = np.array([1.0, 0, 0, 0]), np.zeros(3), []
    for start in range(0, n, 333):
        part = slice(start, start + 333)
        out, b = madgwick_imu_bias(q, b, gyro[part], acc[part], dt[part], beta[part], gain[part])
        q = out[-1]
        parts.append(out)
    assert np.allclose(np.concatenate(parts), whole, atol=1e-12)
    assert np.allclose(b, bias_whole, atol=1e-12)


def test_bias_learning_ignores_samples_with_the_hand_accelerating():
    # a reading 0.3 g off 1 g is the motion's, not gravity's: the bias stays unlearnt
    gyro, acc, dt = _biased_turns([1.5, -2.0, 0.0], seconds=20.0)
    n = len(dt)
    accelerating = acc * 1.3
    _, bias = madgwick_imu_bias(np.array([1.0, 0, 0, 0]), np.zeros(3), gyro, accelerating, dt,
                                np.full(n, 0.01), np.full(n, 0.4))
    assert not np.any(bias)


def test_the_summary_says_why_the_gyro_bias_was_learnt(tmp_path):
    """A pipeline that takes the gyro bias from a profile, run without one, learns it while
    moving: the summary says no profile gave it (it said 'no still start', though the
    session has one)."""
    from handfuse_app.inputs import fuse
    from handfuse_app.report import summary_line
    from handfuse_app.simulator import simulate_session
    from pipelines.engine import PRESET_DIR

    rec = simulate_session(shape="words", seed=1, n_words=1)  # a 2-s still start
    assert "gyro bias learnt" not in summary_line(fuse(rec))
    pipeline = tmp_path / "profile-bias.yaml"
    pipeline.write_text((PRESET_DIR / "default.yaml").read_text().replace(
        "gyro_bias: still_start", "gyro_bias: profile"))
    line = summary_line(fuse(rec, pipeline_name=str(pipeline)))
    assert "no gyro bias in a profile: gyro bias learnt while moving" in line
    still = simulate_session(shape="words", seed=1, n_words=1, static_start_s=0.0)
    assert "no still start: gyro bias learnt while moving" in summary_line(fuse(still))


def test_the_summary_says_a_gyro_bias_nothing_learnt_was_left_in(tmp_path):
    """With the learning gain 0 the bias stays in the gyroscope: the summary said 'gyro
    bias learnt while moving (0.0 deg/s)'."""
    from handfuse_app.inputs import fuse
    from handfuse_app.report import summary_line
    from handfuse_app.simulator import simulate_session
    from pipelines.engine import PRESET_DIR

    pipeline = tmp_path / "no-learning.yaml"
    pipeline.write_text((PRESET_DIR / "default.yaml").read_text().replace(
        "gyro_bias_gain_rad_per_s2: 0.05", "gyro_bias_gain_rad_per_s2: 0"))
    still = simulate_session(shape="words", seed=1, n_words=1, static_start_s=0.0)
    line = summary_line(fuse(still, pipeline_name=str(pipeline)))
    assert "no still start: gyro bias not corrected (madgwick: gyro_bias_gain_rad_per_s2 0)" \
        in line and "learnt" not in line


def _still_then_turning(bias_dps=(2.0, -1.5, 0.5), still_s=2.0, rate_hz=200.0, seed=0):
    """A sensor resting tilted 10 degrees for still_s, then turning about up at 30 deg/s;
    the gyro reads its rate plus bias_dps, both sensors a little noise."""
    from handfuse_app.samples import ImuStream

    rng = np.random.default_rng(seed)
    t = np.arange(int((still_s + 1.0) * rate_hz)) / rate_hz
    tilt = np.radians(10.0)
    acc = np.tile([0.0, np.sin(tilt), np.cos(tilt)], (t.size, 1))
    gyro = np.tile(np.asarray(bias_dps, float), (t.size, 1))
    gyro[t >= still_s] += 30.0 * np.array([0.0, np.sin(tilt), np.cos(tilt)])
    return ImuStream(t, acc + rng.normal(0, 0.002, acc.shape),
                     gyro + rng.normal(0, 0.05, gyro.shape)), int(np.sum(t < still_s))


def _up_error_deg(q, acc_g):
    """Angle between the orientation's up (body frame) and a resting accelerometer's."""
    up = quaternion.to_matrix(q).T @ np.array([0.0, 0.0, 1.0])
    a = acc_g / np.linalg.norm(acc_g)
    return float(np.degrees(np.arccos(np.clip(up @ a, -1.0, 1.0))))


@pytest.mark.parametrize("mode", ["live", "offline"])
def test_the_tilt_through_a_still_start_is_the_accelerometers(mode):
    # offline the init averages the same resting readings, with the rule or without it:
    # there the rule is only checked to hold
    """Live, the still start's gyro bias is known only once the start is over: the
    gyroscope alone would have tilted the sensor by its bias meanwhile."""
    from dataclasses import replace

    from pipelines.signals import Signals
    from pipelines.stages.calibrate import Calibrate
    from pipelines.stages.orientation import Madgwick

    imu, still = _still_then_turning()
    calibrated = Calibrate(replace(Calibrate.Settings(), gyro_bias="still_start",
                                   gyro_bias_samples=100)).run(Signals(imu, None, mode=mode))
    assert calibrated.still_start_samples == still
    errors = {}
    for tilt_rule in (True, False):
        stage = Madgwick(replace(Madgwick.Settings(), beta_rad_per_s=0.01,
                                 init="accelerometer", still_start_tilt=tilt_rule))
        q = stage.run(calibrated).quat
        errors[tilt_rule] = _up_error_deg(q[still - 1], imu.acc_g[:still].mean(axis=0))
        if tilt_rule:  # and the turn after it keeps the sensor level about up
            assert _up_error_deg(q[-1], imu.acc_g[:still].mean(axis=0)) < 0.5
    assert errors[True] < 0.1
    if mode == "live":  # without the rule 2.5 deg/s of horizontal bias ran on for 2 s
        assert 2.5 < errors[False] < 3.5  # docs/pipelines.md's "about 3 degrees"


def test_offline_init_averages_the_readings_in_the_first_samples_frame():
    """A sensor tipping over at 30 deg/s from the first sample on: averaged as they came,
    the first readings tilt the start by half the turn made meanwhile."""
    from dataclasses import replace

    from handfuse_app.samples import ImuStream
    from pipelines.signals import Signals
    from pipelines.stages.orientation import Madgwick

    rate_hz, rate_dps = 200.0, 30.0
    t = np.arange(int(2 * rate_hz)) / rate_hz
    tilt = np.radians(rate_dps) * t  # about body x, from level
    acc = np.column_stack([np.zeros_like(t), np.sin(tilt), np.cos(tilt)])
    gyro = np.tile([rate_dps, 0.0, 0.0], (t.size, 1))
    signals = Signals(ImuStream(t, acc, gyro), None, mode="offline")
    stage = Madgwick(replace(Madgwick.Settings(), beta_rad_per_s=0.0, init="accelerometer"))
    q0 = stage.run(signals).quat[0]
    # as they came: 1.6 degrees over the first 20 samples (the old init), 15 over a second
    assert _up_error_deg(q0, acc[0]) < 0.3


def test_utd_trials_start_level_offline():
    """Real trials that start mid-stroke: the gravity left in the earth-frame acceleration,
    averaged over a trial that starts and ends with the hand slow, shows a tilted start
    (a plain mean of the first 0.4 s: 3.2-5.6 m/s^2 on these, some 20-35 degrees)."""
    from handfuse_app.utd_mhad import load_utd
    from pipelines.engine import load_pipeline
    from pipelines.signals import Signals

    leaks = []
    for trial in ("a8_s1_t1", "a9_s1_t1", "a10_s2_t3", "a11_s2_t4"):
        inertial = shared_data("utd-mhad", f"{trial}_inertial.mat")
        rec = load_utd(inertial, str(inertial).replace("_inertial", "_skeleton"))
        s = Signals(rec.imu, rec.kinect, mode="offline")
        for stage in load_pipeline("default").stages:
            s = stage.run(s)
            if stage.stage_name == "gravity":
                break
        leaks.append(np.linalg.norm(s.acc_earth_mps2[:, :2].mean(axis=0)))
    assert np.median(leaks) < 1.5


def test_an_empty_recording_has_no_orientation():
    from handfuse_app.samples import ImuStream
    from pipelines.signals import Signals
    from pipelines.stages.orientation import Madgwick

    empty = ImuStream(np.empty(0), np.empty((0, 3)), np.empty((0, 3)))
    for mode in ("offline", "live"):
        assert Madgwick(Madgwick.Settings()).run(Signals(empty, None, mode=mode)).quat.shape \
            == (0, 4)


@pytest.mark.parametrize("still_start_s, gain", [(2.0, 0.005), (0.0, 0.01)])
def test_live_gain_is_lower_where_the_gyro_bias_is_known(still_start_s, gain):
    """The live preset halves the Madgwick gain where a still start gave the gyro bias;
    without one the bias is learnt while writing and the full gain stays. The stream
    uses the same gains as batch (the quaternions are equal)."""
    from handfuse_app.inputs import fuse
    from handfuse_app.simulator import simulate_session
    from pipelines.engine import load_pipeline
    from pipelines.live import LiveFuser
    from pipelines.signals import gyro_bias_unknown_mask

    rec = simulate_session(shape="words", seed=0, static_start_s=still_start_s,
                           duration_s=6.0)
    stage = next(s for s in load_pipeline("live").stages if s.stage_name == "madgwick")
    signals = fuse(rec, pipeline_name="live", mode="live").signals
    writing = rec.imu.t_s > still_start_s + 0.5
    assert np.all(stage.gains(gyro_bias_unknown_mask(signals))[writing] == gain)
    fuser = LiveFuser("live")
    fuser.push_kinect(rec.kinect)
    for start in range(0, len(rec.imu), 50):
        fuser.push_imu(rec.imu.slice(slice(start, start + 50)))
    assert np.allclose(fuser._quat.view, signals.quat, atol=1e-9)
