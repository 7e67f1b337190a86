"""The Frosio fit, the six-parameter fit and the verdict, on seeded data with known answers."""

import numpy as np
import pytest

from handfuse_app.calibration.assess import PoseCapture, assess
from handfuse_app.calibration.fit import (AXIS6, FROSIO9, fit_accelerometer,
                                          geometry_condition_number, rms_norm_error_mg)
from handfuse_app.calibration.offline import poses_from_recording
from handfuse_app.calibration.poses import PLANNED_POSES, describe_up
from handfuse_app.calibration.simulate import (nine_pose_ups, random_sensor_errors,
                                               simulate_session)
from handfuse_app.calibration.static import find_static_segments
from profiles.calibration import ImuCalibration

PLANNED_UPS = np.array([p.up_body for p in PLANNED_POSES])


def _raw(ups, *, offset_g, scale):
    """Noise-free raw readings for true up vectors: v = S^-1 f + O."""
    return np.asarray(ups) @ np.linalg.inv(scale).T + offset_g


def _truth(seed):
    return random_sensor_errors(np.random.default_rng(seed))


def test_noise_free_nine_poses_recover_the_model_exactly():
    truth = _truth(1)
    v = _raw(PLANNED_UPS, offset_g=truth.offset_g, scale=truth.scale)
    fit = fit_accelerometer(v)
    assert fit.converged and fit.positive_definite
    np.testing.assert_allclose(fit.offset_g, truth.offset_g, atol=1e-9)
    np.testing.assert_allclose(fit.scale, truth.scale, atol=1e-9)
    assert fit.residual_after_mg < 1e-6
    assert fit.residual_before_mg > 10.0


def test_fit_from_a_poor_start_still_converges():
    # Twelve random poses: the closed-form start exists, but check LM from O=0, S=I works too
    # by giving it data the ellipsoid start cannot use (exactly nine coplanar-free poses).
    rng = np.random.default_rng(5)
    ups = rng.normal(size=(12, 3))
    ups /= np.linalg.norm(ups, axis=1, keepdims=True)
    truth = _truth(2)
    fit = fit_accelerometer(_raw(ups, offset_g=truth.offset_g, scale=truth.scale))
    np.testing.assert_allclose(fit.scale, truth.scale, atol=1e-8)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_simulated_session_meets_the_accuracy_targets(seed):
    truth = _truth(seed)
    imu = simulate_session(errors=truth, ups=nine_pose_ups(extra=0), seed=seed, hold_s=4.0)
    found = poses_from_recording(imu)
    assert len(found.captures) == 9 and found.duplicates == 0
    outcome = assess(found.captures)
    assert outcome.ok, outcome.problems
    assert np.max(np.abs(outcome.fit.offset_g - truth.offset_g)) < 0.001  # 1 mg
    assert np.max(np.abs(outcome.fit.scale - truth.scale)) < 0.001
    assert np.max(np.abs(outcome.gyro_bias_dps - truth.gyro_bias_dps)) < 0.05


def test_recovered_calibration_brings_an_unseen_static_recording_to_1g():
    truth = _truth(7)
    imu = simulate_session(errors=truth, ups=nine_pose_ups(extra=0), seed=7, hold_s=4.0)
    calibration = assess(poses_from_recording(imu).captures).calibration
    # A different session: twelve random orientations, never seen by the fit.
    rng = np.random.default_rng(70)
    ups = list(rng.normal(size=(12, 3)))
    check = simulate_session(errors=truth, ups=ups, seed=71, hold_s=3.0)
    segments = find_static_segments(check)
    assert len(segments) == 12
    raw_means = np.array([s.acc_mean_g for s in segments])
    cal_means = np.array([calibration.apply_acc(check.acc_g[s.start:s.stop]).mean(axis=0)
                          for s in segments])
    assert rms_norm_error_mg(cal_means) < 2.0
    assert rms_norm_error_mg(raw_means) > 10.0  # the check can fail: uncalibrated it does


def test_six_axis_poses_do_not_determine_the_cross_axis_terms():
    axis_ups = PLANNED_UPS[:6]
    assert geometry_condition_number(axis_ups, model=FROSIO9) == float("inf")
    assert geometry_condition_number(axis_ups, model=AXIS6) == pytest.approx(1.0)
    assert geometry_condition_number(PLANNED_UPS) < 4.0


def test_axis6_fit_recovers_diagonal_model_on_the_six_axis_poses():
    offset_g = np.array([0.02, -0.03, 0.01])
    scale = np.diag([1.02, 0.98, 1.01])
    fit = fit_accelerometer(_raw(PLANNED_UPS[:6], offset_g=offset_g, scale=scale), model=AXIS6)
    np.testing.assert_allclose(fit.offset_g, offset_g, atol=1e-9)
    np.testing.assert_allclose(fit.scale, scale, atol=1e-9)
    with pytest.raises(ValueError, match="at least 9"):
        fit_accelerometer(PLANNED_UPS[:6], model=FROSIO9)


def _captures(v_g):
    return [PoseCapture(acc_mean_g=v, gyro_mean_dps=np.zeros(3), samples=600) for v in v_g]


def test_a_pose_that_moved_is_reported_not_accepted():
    rng = np.random.default_rng(3)
    ups = np.vstack([PLANNED_UPS, rng.normal(size=(3, 3))])
    ups /= np.linalg.norm(ups, axis=1, keepdims=True)
    truth = _truth(3)
    v = _raw(ups, offset_g=truth.offset_g, scale=truth.scale)
    assert assess(_captures(v)).ok
    v[4] *= 1.06  # 60 mg off: someone pressed on the sensor
    outcome = assess(_captures(v))
    assert not outcome.ok
    assert any("residual" in p and "redo" in p for p in outcome.problems)


def _cross_axis_readings(*, poses):
    """Noise-free readings of a sensor with 1 % cross-axis terms, which axis6 cannot fit."""
    ups = np.vstack([PLANNED_UPS, np.random.default_rng(5).normal(size=(poses - 9, 3))])
    ups /= np.linalg.norm(ups, axis=1, keepdims=True)
    scale = np.array([[1.02, 0.01, -0.01], [0.01, 0.98, 0.01], [-0.01, 0.01, 1.01]])
    return _raw(ups, offset_g=np.array([0.02, -0.01, 0.03]), scale=scale)


def test_axis6_missing_cross_axis_terms_is_not_blamed_on_a_moved_pose():
    v = _cross_axis_readings(poses=12)
    assert assess(_captures(v), model=FROSIO9).ok
    (problem,) = assess(_captures(v), model=AXIS6).problems
    assert "a pose probably moved" not in problem
    assert problem.startswith("residual ") and problem.endswith(
        " mg with --model axis6, which has no cross-axis terms; the full model (frosio9) "
        "fits these poses to 0.00 mg: leave --model out")
    # on nine poses the full model fits exactly whatever they are: it cannot clear a pose
    (problem,) = assess(_captures(_cross_axis_readings(poses=9)), model=AXIS6).problems
    assert "no cross-axis terms: the sensor's cross-axis error, or a pose that moved" in problem
    assert "leave --model out" in problem


def test_axis6_with_a_moved_pose_the_full_model_cannot_fit_still_says_so():
    v = _cross_axis_readings(poses=12)
    v[4] *= 1.06
    assert not assess(_captures(v), model=FROSIO9).ok
    problems = assess(_captures(v), model=AXIS6).problems
    assert any("a pose probably moved" in p for p in problems)
    assert not any("cross-axis" in p for p in problems)


def test_poses_too_alike_are_reported():
    rng = np.random.default_rng(4)
    ups = np.array([0.0, 0.0, 1.0]) + 0.15 * rng.normal(size=(9, 3))  # all nearly face up
    ups /= np.linalg.norm(ups, axis=1, keepdims=True)
    outcome = assess(_captures(_raw(ups, offset_g=np.zeros(3), scale=np.eye(3))))
    assert any("too alike" in p for p in outcome.problems)


def test_gyro_bias_is_the_sample_weighted_static_mean():
    caps = [PoseCapture(acc_mean_g=u, gyro_mean_dps=np.full(3, float(k)), samples=100 * (k + 1))
            for k, u in enumerate(PLANNED_UPS)]
    expected = sum(k * 100 * (k + 1) for k in range(9)) / sum(100 * (k + 1) for k in range(9))
    np.testing.assert_allclose(assess(caps).gyro_bias_dps, np.full(3, expected))


def test_identity_calibration_keeps_readings_and_applies_offset_then_scale():
    cal = ImuCalibration(np.array([0.1, 0.0, 0.0]), np.diag([2.0, 1.0, 1.0]), np.ones(3))
    np.testing.assert_allclose(cal.apply_acc([[1.1, 0.0, 0.0]]), [[2.0, 0.0, 0.0]])
    np.testing.assert_allclose(cal.apply_gyro([[1.0, 2.0, 3.0]]), [[0.0, 1.0, 2.0]])
    assert ImuCalibration.identity().is_identity


def test_describe_up_in_plain_words():
    assert describe_up([0, 0, 1]) == "face up"
    assert describe_up([0, -1, 0.02]) == "bottom end up"
    assert describe_up([0.7, 0, 0.72]).startswith("face up, tilted 44 deg toward right edge")


def test_the_instructions_name_the_ends_as_the_report_does():
    # the prompts said "connector end" where the report said "top end up": one end, two names
    texts = {p.up_body: p.instruction for p in PLANNED_POSES}
    assert not any("connector end" in text for text in texts.values())
    assert describe_up([0, 1, 0]) == "top end up" and "the top end " in texts[(0.0, 1.0, 0.0)]
    assert describe_up([0, -1, 0]) == "bottom end up"
    assert "on its top end, bottom end up" in texts[(0.0, -1.0, 0.0)]
    tilted = texts[(0.0, -np.sqrt(0.5), np.sqrt(0.5))]
    assert "bottom end raised, top end down" in tilted
    assert describe_up([0, -0.7, 0.72]).startswith("face up, tilted 44 deg toward bottom end")


def test_static_poses_cut_back_to_back_are_two_segments():
    # As in imucal's annotated session: the moves between poses were cut out.
    rng = np.random.default_rng(8)
    n = 600
    acc = np.vstack([np.tile([0.0, 0.0, 1.0], (n, 1)), np.tile([1.0, 0.0, 0.0], (n, 1))])
    acc = acc + rng.normal(0.0, 0.003, acc.shape)
    from handfuse_app.samples import ImuStream

    imu = ImuStream(np.arange(2 * n) / 200.0, acc, rng.normal(0.0, 0.1, acc.shape))
    segments = find_static_segments(imu)
    assert [(s.start, s.stop) for s in segments] == [(50, 550), (650, 1150)]
    np.testing.assert_allclose(segments[1].acc_mean_g, [1.0, 0.0, 0.0], atol=0.001)


def test_predicted_noise_error_matches_the_actual_error_and_flags_shaky_captures():
    actual, predicted = [], []
    for seed in range(20, 26):
        truth = _truth(seed)
        imu = simulate_session(errors=truth, ups=nine_pose_ups(extra=0), seed=seed, hold_s=4.0)
        outcome = assess(poses_from_recording(imu).captures)
        actual.append(np.abs(outcome.fit.offset_g - truth.offset_g).max() * 1000)
        predicted.append(outcome.offset_sigma_mg)
    # The largest of three offset errors is ~1-2 sigma of the largest element's sigma.
    assert 0.3 < np.mean(actual) / np.mean(predicted) < 3.0
    # 40 mg of shake, 50 samples a pose: the fit could be off by a few mg; refused.
    shaky = [PoseCapture(acc_mean_g=u, gyro_mean_dps=np.zeros(3), samples=50,
                         acc_std_g=np.full(3, 0.04)) for u in PLANNED_UPS]
    outcome = assess(shaky)
    assert outcome.offset_sigma_mg > 1.0
    assert any("too noisy" in p and "--capture-s" in p for p in outcome.problems)


from hypothesis import given, settings, strategies as st  # noqa: E402


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_noise_free_fit_recovers_any_plausible_sensor_from_the_planned_poses(seed):
    rng = np.random.default_rng(seed)
    truth = random_sensor_errors(rng, max_offset_g=0.1, max_scale_error=0.08,
                                 max_cross_axis=0.03)
    # Planned poses as a person places them: a few degrees off.
    ups = PLANNED_UPS + rng.normal(0.0, 0.05, PLANNED_UPS.shape)
    ups /= np.linalg.norm(ups, axis=1, keepdims=True)
    fit = fit_accelerometer(_raw(ups, offset_g=truth.offset_g, scale=truth.scale))
    np.testing.assert_allclose(fit.offset_g, truth.offset_g, atol=1e-8)
    np.testing.assert_allclose(fit.scale, truth.scale, atol=1e-8)
