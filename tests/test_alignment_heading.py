"""The IMU heading, which nothing holds without a magnetometer, re-fitted over long sessions."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from handfuse_app import metrics
from handfuse_app.inputs import fuse
from handfuse_app.simulator import simulate_session
from pipelines import alignment

PIPELINES = Path(__file__).resolve().parents[1] / "pipelines"
EXTRA_YAW_BIAS_DPS = 0.3  # on top of what the still start left: 90 degrees in 5 minutes


@pytest.fixture(scope="module")
def drifting():
    """5 minutes of words whose gyro reads 0.3 deg/s too much about the sensor's z (close to
    vertical while writing) after the still start: the still-start bias misses it."""
    rec = simulate_session(shape="words", seed=2, duration_s=300.0, n_random_outages=12)
    gyro = rec.imu.gyro_dps.copy()
    gyro[rec.imu.t_s > 2.0, 2] += EXTRA_YAW_BIAS_DPS
    return rec, replace(rec, imu=replace(rec.imu, gyro_dps=gyro))


def _without_heading(tmp_path, name):
    text = (PIPELINES / f"{name}.yaml").read_text()
    assert "heading_window_s: 60.0, " in text
    path = tmp_path / f"{name}_fixed_heading.yaml"
    path.write_text(text.replace("heading_window_s: 60.0, ", ""))
    return str(path)


def _slope_deg_per_s(diagnostics):
    centres, heading_deg = diagnostics["heading_drift_deg"]
    return np.polyfit(centres, heading_deg, 1)[0]


def test_heading_windows_measure_the_extra_turn(drifting):
    plain, biased = (fuse(r).signals.diagnostics for r in drifting)
    extra = _slope_deg_per_s(biased) - _slope_deg_per_s(plain)
    # the wrist is tilted 5-20 degrees: most of the body-z bias turns the heading
    assert 0.8 * EXTRA_YAW_BIAS_DPS < abs(extra) < 1.05 * EXTRA_YAW_BIAS_DPS


# measured: offline 1.30 vs 1.61 cm, live 3.8 vs 8.4 cm (the smoother absorbs much of it)
@pytest.mark.parametrize("name, mode, at_most", [("default", "offline", 0.85),
                                                 ("live", "live", 0.6)])
def test_heading_windows_keep_late_outages_bridged(drifting, tmp_path, name, mode, at_most):
    rec = drifting[1]
    truth = rec.truth
    late = metrics.in_intervals(truth.t_s, metrics.outage_intervals(rec.kinect)) & \
        (truth.t_s > 150.0)

    def late_rmse_m(pipeline):
        traj = fuse(rec, pipeline_name=pipeline, mode=mode).trajectory
        est = np.column_stack([np.interp(truth.t_s, traj.t_s, traj.pos_m[:, i])
                               for i in range(3)])
        return np.sqrt(np.mean(np.sum((est - truth.pos_m)[late] ** 2, axis=1)))

    assert late_rmse_m(name) < at_most * late_rmse_m(_without_heading(tmp_path, name))


def test_short_sessions_keep_one_rotation():
    rec = simulate_session(shape="words", seed=1)  # ~25 s: shorter than two windows
    assert "heading_drift_deg" not in fuse(rec).signals.diagnostics


def test_turning_by_steps_equals_turning_every_sample():
    rng = np.random.default_rng(0)
    t = np.arange(0, 10, 0.005)
    acc = rng.normal(size=(t.size, 3))
    rotation = alignment.about_vertical(0.3) @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    centres, heading = np.array([0.0, 10.0]), np.array([0.0, np.radians(2.0)])
    stepped = alignment.to_kinect_turning(acc, t, rotation, centres, heading, step_s=1.0)
    exact = np.stack([rotation @ alignment.about_vertical(h) @ a
                      for h, a in zip(np.interp(t, centres, heading), acc)])
    # held for 1 s, the heading is at most 0.1 degree off: 0.2 % of the acceleration
    assert np.max(np.linalg.norm(stepped - exact, axis=1) / np.linalg.norm(acc, axis=1)) < 2e-3


def test_the_thesis_axis_map_is_a_rotation_that_keeps_up_up():
    """Eq. 8 as printed (y_K = -z_E, for an earth z pointing down) in the z-up earth frame
    the gravity stage uses turned the Kinect's y upside down: a reflection, which pulled
    the thesis preset's fused height the wrong way wherever the IMU carried it."""
    from handfuse_app.simulation.session import kinect_from_earth
    from pipelines.stages.axes import THESIS_MAP

    assert np.isclose(np.linalg.det(THESIS_MAP), 1.0)
    np.testing.assert_allclose(THESIS_MAP @ [0.0, 0.0, 1.0], [0.0, 1.0, 0.0])  # up is Kinect y
    # the simulator's sensor with its axes lined up, as the thesis asks
    np.testing.assert_allclose(THESIS_MAP, kinect_from_earth(0.0), atol=1e-12)


def test_the_velocity_kernel_gives_numpys_running_sum_bit_for_bit():
    from pipelines.kernels import integrated_velocity

    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.004, 0.006, 500))
    acc = rng.normal(size=(500, 3))
    acc[0] = -1.0  # the first step is -0.0 in numpy: so it must be here
    expected = np.cumsum(acc * np.diff(t, prepend=t[0])[:, None], axis=0)
    for kernel in (integrated_velocity, integrated_velocity.py_func):
        got = kernel(t, acc).T
        assert np.array_equal(got, expected)
        assert np.array_equal(np.signbit(got), np.signbit(expected))


def test_turning_by_stacked_steps_gives_the_step_by_step_products():
    rng = np.random.default_rng(5)
    t = np.arange(20000) / 200.0
    t = np.delete(t, np.r_[1000:1500, 7000:7037])  # gaps: steps of other lengths
    acc = rng.normal(size=(t.size, 3))
    rotation = alignment.about_vertical(0.3) @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    centres = np.linspace(t[0], t[-1], 7)
    heading = rng.normal(0, 0.2, centres.size)
    expected = np.empty_like(acc)  # one 3x3 product per 2-s step, as it was written
    bounds = np.searchsorted(t, np.arange(t[0], t[-1] + 2.0, 2.0))
    bounds = np.append(np.unique(bounds), t.size)
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        if hi > lo:
            h = float(np.interp(0.5 * (t[lo] + t[hi - 1]), centres, heading))
            turned = rotation @ alignment.about_vertical(h)
            np.matmul(acc[lo:hi], turned.T, out=expected[lo:hi])
    got = alignment.to_kinect_turning(acc, t, rotation, centres, heading)
    assert np.array_equal(got, expected)
