"""The flatten stage: the pen-down layer's slow height wander out of the track, offline only,
desk writing only."""

from dataclasses import replace

import numpy as np
import pytest
import yaml

from handfuse_app.errors import ConfigError
from handfuse_app.inputs import fuse
from handfuse_app.samples import Trajectory
from handfuse_app.simulator import simulate_session
from pipelines.engine import PRESET_DIR, build_settings, parse_pipeline
from pipelines.signals import Signals
from pipelines.stages.flatten import Flatten

RATE_HZ = 200.0
NORMAL = np.array([0.0, 0.6, 0.8])  # a desk as a tilted camera sees it


def _writing(*, stroke_speed_mps=0.1, seconds=20.0):
    """Strokes of 0.8 s joined by 0.2-s lifts 15 mm high, in a plane with NORMAL, going to
    and fro across 20 cm, the whole track carried 1 cm along the normal by a slow sine
    (period 6 s); returns (t, pos, pen, the true positions)."""
    t = np.arange(0.0, seconds, 1.0 / RATE_HZ)
    phase = t % 1.0
    pen = phase < 0.8
    lift_m = np.where(pen, 0.0, 0.015 * np.sin(np.pi * (phase - 0.8) / 0.2))
    e1 = np.cross(NORMAL, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(NORMAL, e1)
    period_s = 2 * 0.2 / stroke_speed_mps
    along = 0.2 * (1.0 - np.abs(2.0 * (t / period_s % 1.0) - 1.0))
    across = 0.01 * np.sin(2 * np.pi * 3 * t)
    truth = np.outer(along, e2) + np.outer(across, e1) + np.outer(lift_m, NORMAL)
    wander_m = 0.01 * np.sin(2 * np.pi * t / 6.0)
    return t, truth + np.outer(wander_m, NORMAL), pen, truth


def _signals(t, pos, pen, *, mode="offline", guessed=None):
    diagnostics = {} if guessed is None else {"position_guessed": guessed}
    return Signals(None, None, mode=mode, trajectory=Trajectory(t, pos, pen=pen),
                   plane_normal=NORMAL, plane_point_m=np.zeros(3), diagnostics=diagnostics)


def _flatten(**raw):
    return Flatten(build_settings(Flatten.Settings, raw, "flatten"))


def test_the_slow_wander_of_the_writing_layer_goes_and_the_lifts_stay():
    t, pos, pen, truth = _writing()
    out = _flatten().run(_signals(t, pos, pen)).trajectory.pos_m
    before = np.abs((pos - truth) @ NORMAL)[pen]
    after = np.abs((out - truth) @ NORMAL)[pen]
    assert np.sqrt(np.mean(after ** 2)) < 0.25 * np.sqrt(np.mean(before ** 2))  # 0.17 written
    # only along the normal: the writing within the plane is left exactly as it was
    moved = out - pos
    assert np.allclose(moved - np.outer(moved @ NORMAL, NORMAL), 0.0, atol=1e-12)
    # a lift keeps its 15 mm over the paper
    height = (out - truth) @ NORMAL + truth @ NORMAL
    tops = np.isclose(t % 1.0, 0.9, atol=0.5 / RATE_HZ)
    assert np.all(np.abs(height[tops] - 0.015) < 0.003)  # the wander left: 2.3 mm at most


def test_a_plane_found_a_little_tilted_moves_no_stroke():
    # no wander: the plane stage's normal 3 degrees off is the paper seen from a tilt, and
    # pushing the strokes onto it would move them by up to a centimetre at their ends
    t, _, pen, truth = _writing()
    across = np.cross(NORMAL, [1.0, 0.0, 0.0])
    along = np.cross(NORMAL, across / np.linalg.norm(across))  # the strokes' direction
    tilted = np.cos(np.radians(3)) * NORMAL + np.sin(np.radians(3)) * along
    signals = replace(_signals(t, truth, pen), plane_normal=tilted)
    out = _flatten().run(signals).trajectory.pos_m
    assert np.max(np.linalg.norm(out - truth, axis=1)[pen]) < 0.001


def test_air_drawing_live_output_and_a_zero_window_are_left_as_they_are():
    t, pos, pen, _ = _writing(stroke_speed_mps=2.0)  # an arm drawing in the air
    assert np.array_equal(_flatten().run(_signals(t, pos, pen)).trajectory.pos_m, pos)
    t, pos, pen, _ = _writing()
    for signals, stage in ((_signals(t, pos, pen, mode="live"), _flatten()),
                           (_signals(t, pos, pen), _flatten(window_s=0.0))):
        assert np.array_equal(stage.run(signals).trajectory.pos_m, pos)
    # the air rule switched off flattens the fast hand too
    t, pos, pen, _ = _writing(stroke_speed_mps=2.0)
    out = _flatten(air_speed_mps=0.0).run(_signals(t, pos, pen)).trajectory.pos_m
    assert not np.array_equal(out, pos)


def test_held_positions_do_not_count_as_the_paper():
    t, pos, pen, _ = _writing()
    wild = pos.copy()
    guessed = (t > 8.0) & (t < 9.5)
    wild[guessed] += 0.2 * NORMAL  # a held track 20 cm off, still marked pen-down
    a = _flatten().run(_signals(t, pos, pen, guessed=guessed)).trajectory.pos_m
    b = _flatten().run(_signals(t, wild, pen, guessed=guessed)).trajectory.pos_m
    assert np.allclose(a[~guessed], b[~guessed])


def test_flatten_needs_the_pen_stage_and_comes_after_it():
    base = {"schema": 1, "stages": [{"lowpass": {}}, {"madgwick": {}}, {"gravity": {}},
                                    {"axes": {}}, {"sync": {}}, {"kalman": {}},
                                    {"plane": {}}]}
    with pytest.raises(ConfigError, match="stage 'flatten' needs stage 'pen'"):
        parse_pipeline(dict(base, stages=base["stages"] + [{"flatten": {}}]),
                       "p.yaml").check_order()
    with pytest.raises(ConfigError, match="stage 'pen' must come before 'flatten'"):
        parse_pipeline(dict(base, stages=base["stages"] + [{"flatten": {}}, {"pen": {}}]),
                       "p.yaml").check_order()
    with pytest.raises(ConfigError, match="flatten.window_s"):
        build_settings(Flatten.Settings, {"window_s": -1.0}, "flatten")


def test_the_default_pipeline_brings_simulated_words_closer_to_the_truth(tmp_path):
    document = yaml.safe_load((PRESET_DIR / "default.yaml").read_text())
    for step in document["stages"]:
        if "flatten" in step:
            step["flatten"] = {"window_s": 0.0}
    unflattened = tmp_path / "unflattened.yaml"
    unflattened.write_text(yaml.safe_dump(document))
    rec = simulate_session(shape="words", seed=7)
    truth = rec.truth
    rmse = {}
    pens = {}
    for name in ("default", str(unflattened)):
        traj = fuse(rec, pipeline_name=name).trajectory
        est = np.column_stack([np.interp(truth.t_s, traj.t_s, traj.pos_m[:, i])
                               for i in range(3)])
        err_m = np.linalg.norm(est - truth.pos_m, axis=1)[truth.pen_down]
        rmse[name] = np.sqrt(np.mean(err_m ** 2))
        pens[name] = traj.pen
    assert rmse["default"] < 0.9 * rmse[str(unflattened)]  # 0.80 when written
    # the pen state is the pen stage's, left as it was
    assert np.array_equal(pens["default"], pens[str(unflattened)])
