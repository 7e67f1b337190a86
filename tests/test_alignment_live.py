"""Live alignment fits: made from little, recent data, and refused when they fit noise."""

import numpy as np
import pytest

from handfuse_app.inputs import fuse
from handfuse_app.simulator import simulate_session
from pipelines import alignment
from pipelines.engine import load_pipeline


def _angle_deg(a, b):
    return float(np.degrees(np.arccos(np.clip((np.trace(a.T @ b) - 1) / 2, -1, 1))))


def _live_axes():
    return next(s for s in load_pipeline("live").stages if s.stage_name == "axes")


@pytest.fixture(scope="module")
def session():
    rec = simulate_session(shape="words", seed=3)
    signals = fuse(rec, pipeline_name="live", mode="live").signals
    return rec, signals


def _fit(session, t_end_s, **options):
    rec, s = session
    return alignment.estimate(s.imu.t_s, s.acc_earth_mps2, rec.kinect, t_end_s=t_end_s,
                              **options)


def test_still_start_fit_is_refused(session):
    axes = _live_axes()
    # 1.5 s into the 2-s still start: the Kinect's apparent motion is frame noise
    fit = _fit(session, 1.5, **axes.fit_options(live=True))
    assert fit is None or not axes.usable(fit)


def test_short_live_fit_finds_the_rotation(session):
    rec, _ = session
    axes = _live_axes()
    truth = np.array(rec.meta["R_kinect_from_earth"])
    fit = _fit(session, 5.0, **axes.fit_options(live=True))  # 3 s of writing
    assert axes.usable(fit)
    assert 0.7 < fit.energy_ratio < 1.4
    assert _angle_deg(fit.rotation, truth) < 15.0


def test_linear_differentiation_beats_the_spline_on_slow_motion(session):
    rec, _ = session
    truth = np.array(rec.meta["R_kinect_from_earth"])
    common = dict(lag_min_s=-0.05, lag_max_s=0.2, edge_s=0.1)
    linear = _fit(session, 5.0, differentiate="linear", **common)
    spline = _fit(session, 5.0, differentiate="spline", **common)
    # the interpolating spline's overshoot between noisy frames dominates desk-writing speeds
    assert linear.score > spline.score
    assert _angle_deg(linear.rotation, truth) < _angle_deg(spline.rotation, truth)


def test_latency_is_fixed_only_once_two_fits_agree():
    axes = _live_axes()
    agree = axes.settings.live_latency_agree_s
    assert np.isfinite(agree)
    first = alignment.Alignment(np.eye(3), 0.09, 0.9, 100)
    close = alignment.Alignment(np.eye(3), 0.09 + 0.5 * agree, 0.9, 100)
    far = alignment.Alignment(np.eye(3), 0.09 + 3 * agree, 0.9, 100)
    unknown = alignment.Alignment(np.eye(3), 0.0, 0.9, 100, latency_found=False)
    late = axes.settings.live_latency_after_s + 1.0
    assert not axes.latency_settles(0.0, late, first, None)
    assert not axes.latency_settles(0.0, late, far, first)
    assert not axes.latency_settles(0.0, late, close, unknown)
    assert axes.latency_settles(0.0, late, close, first)
    assert not axes.latency_settles(0.0, 0.5 * axes.settings.live_latency_after_s, close, first)


def test_slow_strokes_give_a_latency_in_the_low_acceleration_band():
    rec = simulate_session(shape="rectangle", seed=0)  # Kinect 50 ms behind
    s = fuse(rec, pipeline_name="live", mode="live").signals
    options = _live_axes().fit_options(live=True)
    live = alignment.estimate(s.imu.t_s, s.acc_earth_mps2, rec.kinect, **options)
    doubled = alignment.estimate(s.imu.t_s, s.acc_earth_mps2, rec.kinect,
                                 **dict(options, lag_low_hz=None, lag_high_hz=None))
    # a rectangle's straight strokes carry little acceleration above 3 Hz
    assert not doubled.latency_found
    # the IMU's causal 20-Hz low-pass delays it by about 10 ms of the 50
    assert live.latency_found and 0.0 < live.latency_s < 0.08
    assert s.latency_s[-1] > 0  # and the live run fixed one
