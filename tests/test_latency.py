"""Latency stage: the Kinect delay chosen by the filter's innovations."""

from dataclasses import replace

import numpy as np
import pytest

from handfuse_app.errors import ConfigError
from handfuse_app.inputs import fuse
from pipelines.engine import parse_pipeline
from pipelines.stages.latency import Latency


def _words(latency_s, seed=2):
    from handfuse_app.simulator import simulate_session

    return simulate_session(shape="words", seed=seed, kinect_latency_s=latency_s)


def _before_latency_stage(recording, mode="offline"):
    """Signals as the latency stage receives them in the default pipeline."""
    from pipelines.engine import load_pipeline
    from pipelines.signals import Signals

    signals = Signals(imu=recording.imu, kinect=recording.kinect, mode=mode)
    for step in load_pipeline("default").stages:
        if step.stage_name == "latency":
            return signals
        signals = step.run(signals)
    raise AssertionError("the default pipeline has no latency stage")


@pytest.mark.parametrize("latency_s", [0.03, 0.09])
def test_latency_found_even_where_the_axes_stage_gave_up(latency_s):
    signals = _before_latency_stage(_words(latency_s))
    signals = replace(signals, latency_s=np.zeros(len(signals.imu)))  # as if none was found
    out = Latency(Latency.Settings()).run(signals)
    found = out.diagnostics["latency_s"]
    assert abs(found - latency_s) < 0.015
    assert np.all(out.latency_s == found)
    lags, scores = out.diagnostics["latency_scan"]
    assert scores[np.argmin(np.abs(lags - latency_s))] < 0.8 * np.nanmax(scores)


def test_a_still_wrist_leaves_the_latency_alone():
    rec = _words(0.05)
    k = rec.kinect
    still = replace(k, pos_m=np.tile(np.nanmedian(k.pos_m, axis=0), (len(k), 1)))
    signals = _before_latency_stage(replace(rec, kinect=still))
    marked = replace(signals, latency_s=np.full(len(signals.imu), 0.123))
    out = Latency(Latency.Settings()).run(marked)
    assert "latency_s" not in out.diagnostics and np.all(out.latency_s == 0.123)


def test_live_mode_passes_through():
    signals = _before_latency_stage(_words(0.05), mode="live")
    assert Latency(Latency.Settings()).run(signals) is signals


def test_default_pipeline_reports_the_latency_it_applied():
    result = fuse(_words(0.07), pipeline_name="default")
    assert abs(result.signals.diagnostics["latency_s"] - 0.07) < 0.015


@pytest.mark.parametrize("settings, key", [({"lag_min_s": 0.2, "lag_max_s": 0.1}, "lag_max_s"),
                                           ({"lag_step_s": 0}, "lag_step_s"),
                                           ({"min_contrast": -1}, "min_contrast")])
def test_settings_are_validated(settings, key):
    with pytest.raises(ConfigError, match=key):
        parse_pipeline({"schema": 1, "stages": [{"latency": settings}]}, "p.yaml")


def test_a_typical_latency_is_assumed_where_the_motion_shows_none():
    """A slowly drawn rectangle pins no latency down (the acceleration fit and the scan
    both give up): the prior is applied and said to be assumed; where the motion shows
    the latency, it is the measured one."""
    from handfuse_app.report import summary_line
    from handfuse_app.simulator import simulate_session

    # without the simulated Kinect's slow error, which no latency can remove
    rectangle = simulate_session(shape="rectangle", seed=1, kinect_latency_s=0.05,
                                 kinect_drift_m=0.0)
    signals = _before_latency_stage(rectangle)
    assert not signals.diagnostics["alignment"].latency_found
    out = Latency(Latency.Settings()).run(signals)
    assert out.diagnostics["latency_assumed"] and np.all(out.latency_s == 0.05)
    assert "latency 50 ms (assumed" in summary_line(fuse(rectangle))
    none = Latency(Latency.Settings(prior_s=0.0)).run(signals)
    assert "latency_assumed" not in none.diagnostics and np.all(none.latency_s == 0.0)
    # the corners come out where they were drawn: pen-down error falls with the prior
    truth = rectangle.truth

    def pen_down_rmse_m(pipeline):
        traj = fuse(rectangle, pipeline_name=pipeline).trajectory
        est = np.column_stack([np.interp(truth.t_s, traj.t_s, traj.pos_m[:, i])
                               for i in range(3)])
        err = np.linalg.norm(est - truth.pos_m, axis=1)[truth.pen_down]
        return float(np.sqrt(np.mean(err ** 2)))

    assert "latency_assumed" not in fuse(_words(0.05)).signals.diagnostics
    import tempfile
    from pathlib import Path

    from pipelines.engine import PRESET_DIR

    with tempfile.TemporaryDirectory() as tmp:
        text = (PRESET_DIR / "default.yaml").read_text().replace("latency: {}",
                                                                 "latency: {prior_s: 0.0}")
        no_prior = Path(tmp) / "no_prior.yaml"
        no_prior.write_text(text)
        assert pen_down_rmse_m("default") < 0.5 * pen_down_rmse_m(str(no_prior))


def test_live_latency_is_reported_as_the_kinects_own():
    """The live fit compares the IMU after the live low-pass, which delays it (20 Hz,
    2nd order: 11 ms); the summary reports the Kinect's own latency, the fit plus that
    delay, and says what the filter works with."""
    import re

    from handfuse_app.report import summary_line
    from handfuse_app.simulator import simulate_session
    from pipelines.engine import load_pipeline
    from pipelines.stages.lowpass import causal_delay_s

    assert abs(causal_delay_s(cutoff_hz=10.0, rate_hz=200.0, order=2)
               - np.sqrt(2) / (2 * np.pi * 10.0)) < 0.001  # the analogue filter's
    assert causal_delay_s(cutoff_hz=0.0, rate_hz=200.0, order=2) == 0.0
    low = next(s.settings for s in load_pipeline("live").stages if s.stage_name == "lowpass")
    delay_s = causal_delay_s(cutoff_hz=low.acc_cutoff_hz, rate_hz=200.0, order=low.order)
    assert delay_s > 0.005
    rec = simulate_session(shape="words", seed=3, kinect_latency_s=0.05)
    result = fuse(rec, pipeline_name="live", mode="live")
    applied_s = float(result.signals.latency_s[-1])  # what the filter works with
    line = summary_line(result)
    shown = re.search(r"Kinect latency (\d+) ms \((\d+) ms behind the IMU as the live filter "
                      r"low-passes it\)", line)
    assert shown, line
    reported_ms, fitted_ms = map(int, shown.groups())
    assert fitted_ms == round(applied_s * 1000)
    assert abs(reported_ms - (applied_s + delay_s) * 1000) <= 1
    assert abs(reported_ms - 50) < abs(fitted_ms - 50)  # closer to the simulated 50 ms
    # offline nothing is delayed: the plain number
    assert re.search(r"Kinect latency \d+ ms, alignment", summary_line(fuse(rec)))


def test_the_live_summary_gives_the_latency_the_filter_applied():
    """It gave the last fit's (0 ms where that fit found none, as if measured), not the one
    the filter had fixed, or that none was ever fixed (a slowly drawn rectangle)."""
    from handfuse_app.report import summary_line
    from handfuse_app.simulator import simulate_session

    never = fuse(simulate_session(shape="rectangle", seed=5), pipeline_name="live",
                 mode="live")
    assert not never.signals.latency_s.any()
    line = summary_line(never)
    assert "Kinect latency none applied (the live fits did not agree on one)" in line
    fixed = fuse(simulate_session(shape="rectangle", seed=2, n_random_outages=2),
                 pipeline_name="live", mode="live")
    applied_ms = round(float(fixed.signals.latency_s[-1]) * 1000)
    assert applied_ms > 0
    assert f"({applied_ms} ms behind the IMU as the live filter low-passes it)" in \
        summary_line(fixed)


@pytest.mark.parametrize("latency_s", [0.23, 0.05])
def test_a_latency_at_the_end_of_the_range_tried_is_not_reported_as_measured(latency_s):
    """Two UTD-MHAD trials read 'Kinect latency -50 ms' as if measured: the lowest lag the
    alignment tries. A Kinect 230 ms late is past the highest it tries (190 ms)."""
    from handfuse_app.report import summary_line

    line = summary_line(fuse(_words(latency_s), pipeline_name="default"))
    if latency_s > 0.2:
        assert "Kinect latency 190 ms (the highest the fit tries: not pinned down)" in line, line
    else:
        assert "not pinned down" not in line and "Kinect latency 5" in line, line
