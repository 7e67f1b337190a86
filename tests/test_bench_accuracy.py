"""The accuracy bench's references. The perfect IMU: the live filter fed the simulator's
true acceleration must track better than with the real (simulated) IMU, or the reference is
measuring a frame or sign mistake rather than what better IMU processing could reach. The
wizard's calibration: it must be the board's own, or the 'cal' columns measure nothing."""

import numpy as np

from bench.bench_accuracy import _live_with_true_acceleration, _on, _rmse_cm, _wizard_calibration
from handfuse_app.inputs import fuse
from handfuse_app.simulator import simulate_session


def test_true_acceleration_tracks_better_than_the_imu():
    rec = simulate_session(shape="words", seed=0, kinect_drift_m=0.0)
    truth = rec.truth
    perfect = _live_with_true_acceleration(rec)
    live = fuse(rec, pipeline_name="live", mode="live").trajectory
    err_perfect_cm = _rmse_cm(_on(truth.t_s, perfect.t_s, perfect.pos_m), truth.pos_m,
                              truth.pen_down)
    err_live_cm = _rmse_cm(_on(truth.t_s, live.t_s, live.pos_m), truth.pos_m, truth.pen_down)
    # seed 0: 0.54 cm against 0.75 cm; a wrong sign or frame would be far worse than live
    assert err_perfect_cm < 0.8 * err_live_cm
    assert np.isfinite(perfect.pos_m[-1]).all()


def test_the_wizard_calibration_is_the_boards_own():
    from handfuse_app.simulation.session import true_calibration

    rec = simulate_session(shape="words", seed=3)
    truth, found = true_calibration(rec.meta), _wizard_calibration(rec)
    assert np.abs(found.offset_g - truth.offset_g).max() < 0.001  # g: offsets up to 0.05
    assert np.abs(found.scale - truth.scale).max() < 0.002  # scale errors up to 3 %
    assert not found.gyro_bias_calibrated  # taken from each recording's still start


def test_outage_analysis_carries_exactly_and_reproduces_the_live_filter():
    """bench.live_outage_sources: its integrator is exact for a constant acceleration, and
    the live filter's own state carried through the outages scores what the live pipeline
    does (where the live track is not held, the same track): the analysis re-runs that
    filter, not another."""
    from bench.live_outage_sources import _carried, _outage_errors, _session

    t_s = np.linspace(0.0, 1.0, 201)
    acc = np.tile([0.2, -0.1, 0.3], (t_s.size, 1))
    track = _carried(np.array([1.0, 2.0, 3.0]), np.array([0.1, 0.0, -0.2]), acc, t_s)
    expected = np.array([1.0, 2.0, 3.0]) + np.outer(t_s, [0.1, 0.0, -0.2]) + 0.5 * np.outer(
        t_s ** 2, [0.2, -0.1, 0.3])
    np.testing.assert_allclose(track, expected, atol=1e-12)

    row = _outage_errors(_session(2), None)
    assert abs(row["filter state"] - row["live"]) < 0.1  # cm
    # the truth's velocity at the last frame: a real part of the error
    assert row["true velocity"] < 0.8 * row["filter state"]
