"""Pen-down / pen-up segmentation: the pen stage's rules on known answers, simulated words,
live causality, and real air-drawn UTD-MHAD trials."""

from dataclasses import replace

import numpy as np
import pytest

from handfuse_app import metrics
from handfuse_app.errors import ConfigError
from handfuse_app.inputs import fuse
from handfuse_app.samples import Trajectory
from handfuse_app.simulator import simulate_session
from handfuse_app.utd_mhad import load_utd
from pipelines.engine import build_settings
from pipelines.signals import Signals
from pipelines.stages import pen as pen_stage
from tests.conftest import shared_data

RATE_HZ = 200.0


def _signals(t_s, pos_m, *, mode="offline"):
    return Signals(None, None, mode=mode, trajectory=Trajectory(t_s, pos_m),
                   plane_normal=np.array([0.0, 0.0, 1.0]), plane_point_m=np.zeros(3))


def _lifted_writing(seed=0):
    """A hover, the approach, then strokes on z = 0 that slow to a stop at both ends, joined
    by lifts with a smooth 20-mm bump, all under slow height drift and smooth noise;
    returns t, pos, true pen-down."""
    rng = np.random.default_rng(seed)
    parts_t, parts_pos, parts_pen = [], [], []
    x, t0 = 0.0, 0.0

    def add(dur, down, pos_of_s):
        nonlocal t0
        tau = np.arange(0.0, dur, 1.0 / RATE_HZ)
        parts_t.append(t0 + tau)
        parts_pos.append(pos_of_s(tau / dur))
        parts_pen.append(np.full(tau.size, down))
        t0 += dur

    def min_jerk(s):
        return 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5

    def flat(s):
        return np.zeros_like(s)

    add(1.0, False, lambda s: np.column_stack([flat(s), flat(s), flat(s) + 0.02]))
    add(0.6, False, lambda s: np.column_stack([flat(s), flat(s), 0.02 * (1 - min_jerk(s))]))
    for k in range(8):
        # the stroke's loops fade in and out: the hand stops where the pen touches and leaves
        add(1.5, True, lambda s, x=x: np.column_stack(
            [x + 0.06 * min_jerk(s), 0.01 * np.sin(6 * np.pi * s) * np.sin(np.pi * s) ** 2,
             flat(s)]))
        x += 0.06
        if k < 7:
            add(0.7, False, lambda s, x=x: np.column_stack(
                [x + 0.02 * min_jerk(s), flat(s), 0.02 * 64 * s ** 3 * (1 - s) ** 3]))
            x += 0.02
    t = np.concatenate(parts_t)
    pos = np.concatenate(parts_pos)
    # fused noise is smooth (the smoother leaves no sample-to-sample jitter)
    noise = np.convolve(rng.standard_normal(t.size), np.ones(40) / 40.0, mode="same")
    pos[:, 2] += 0.004 * np.sin(2 * np.pi * t / 9.0) + 0.003 * noise
    return t, pos, np.concatenate(parts_pen)


def test_bad_settings_name_the_key():
    for raw, key in (({"down_m": 0.02, "up_m": 0.01}, "up_m"), ({"split_share": 1.0}, "split_share"),
                     ({"stop_window_s": -1.0}, "stop_window_s"),
                     ({"detrend_window_s": -0.5}, "detrend_window_s")):
        with pytest.raises(ConfigError, match=f"pen.{key}"):
            build_settings(pen_stage.Pen.Settings, raw, "pen")


def test_fast_speed_is_the_95th_percentile_of_the_known_speeds():
    speeds = np.concatenate([np.linspace(0.0, 1.0, 101), [np.inf, np.nan]])  # inf: unknown
    assert pen_stage.fast_speed_mps(speeds) == pytest.approx(0.95)
    assert pen_stage.fast_speed_mps(np.array([np.inf, np.nan])) == 0.0


def test_clean_runs_closes_short_gaps_and_drops_short_strokes():
    t = np.arange(100) / 100.0
    pen = np.zeros(100, bool)
    pen[10:40] = True   # a stroke ...
    pen[43:70] = True   # ... with a 30-ms gap: closed
    pen[80:83] = True   # a 20-ms blip: dropped
    out = pen_stage.clean_runs(pen, t, min_gap_s=0.05, min_stroke_s=0.05)
    expected = np.zeros(100, bool)
    expected[10:70] = True
    assert np.array_equal(out, expected)


def test_pen_up_edges_move_to_the_slowest_moment_nearby():
    t = np.arange(200) / 100.0
    speed = np.minimum(np.abs(t - 0.5), np.abs(t - 1.5))  # slowest at 0.5 s and 1.5 s
    pen = np.ones(200, bool)
    pen[70:130] = False  # up from 0.7 s to 1.3 s
    out = pen_stage.widen_to_stops(pen, t, speed, max_s=0.4)
    assert np.flatnonzero(~out)[[0, -1]].tolist() == [50, 150]
    # a stop farther than max_s is out of reach: the speed still falls at the end of the
    # reach, and the edges stay (the hand stops farther on, mostly at a corner of the shape)
    out = pen_stage.widen_to_stops(pen, t, speed, max_s=0.1)
    assert np.flatnonzero(~out)[[0, -1]].tolist() == [70, 129]
    # a dip within reach too shallow for a stop is still the slowest moment there
    dipped = speed - 0.08 * np.exp(-((t - 0.66) / 0.01) ** 2)
    out = pen_stage.widen_to_stops(pen, t, dipped, max_s=0.1, dip_share=0.3)
    assert np.flatnonzero(~out)[0] == 66


@pytest.mark.parametrize("shape, seed, late_s", [("star", 7, 1.0), ("rectangle", 1, 0.75)])
def test_the_first_stroke_is_not_cut_to_the_next_corner(shape, seed, late_s):
    """The first pen-down edge came 0.8 s (star seed 7) and 0.5 s (rectangle seed 1) late by
    height, where the hand was at full speed; no stop within the 1-s reach, the edge was
    moved to its end, where the hand was slowing into the first corner, and the page began
    1.8 and 1.5 s late (a whole side missing)."""
    rec = simulate_session(shape=shape, seed=seed)
    traj = fuse(rec).trajectory
    first_true_s = rec.truth.t_s[np.argmax(rec.truth.pen_down)]
    assert traj.t_s[np.argmax(traj.pen)] - first_true_s < late_s


def test_widening_stops_at_the_first_real_stop_not_at_a_wiggle_or_a_slower_corner():
    t = np.arange(300) / 100.0
    # pen up from 2.0 s; going back: a shallow wiggle at 1.8 s, the stop at 1.5 s (0.1 m/s),
    # and a corner of the shape at 1.0 s that is slower still
    speed = np.interp(t, [0.0, 1.0, 1.25, 1.5, 1.7, 1.8, 1.9, 2.0, 3.0],
                      [1.0, 0.05, 1.0, 0.1, 1.0, 0.9, 1.0, 0.8, 0.8])
    pen = np.ones(300, bool)
    pen[200:] = False
    out = pen_stage.widen_to_stops(pen, t, speed, max_s=1.2, dip_share=0.5)
    assert np.flatnonzero(~out)[0] == 150


def test_a_slow_phase_is_one_stop_at_its_slowest():
    t = np.arange(300) / 100.0
    # going back from the pen-up at 2.0 s: a dip at 1.7 s, a shallow bump, slower at 1.4 s
    speed = np.interp(t, [0.0, 1.0, 1.4, 1.6, 1.7, 2.0, 3.0],
                      [2.0, 2.0, 0.27, 0.38, 0.31, 1.0, 1.0])
    pen = np.ones(300, bool)
    pen[200:] = False
    out = pen_stage.widen_to_stops(pen, t, speed, max_s=1.0, max_share=0.5, phase_factor=1.5)
    assert np.flatnonzero(~out)[0] == 140
    out = pen_stage.widen_to_stops(pen, t, speed, max_s=1.0, max_share=0.5, phase_factor=1.0)
    assert np.flatnonzero(~out)[0] == 170


def test_widening_leaves_part_of_a_short_stroke():
    t = np.arange(300) / 100.0
    speed = np.abs(t - 1.5) + 0.1  # slowest in the middle of the short stroke
    pen = np.zeros(300, bool)
    pen[140:160] = True
    out = pen_stage.widen_to_stops(pen, t, speed, max_s=0.5, max_share=0.4)
    assert 4 <= out.sum() < 20
    assert out[148:152].all()
    # without the limit the stroke is swallowed
    assert not pen_stage.widen_to_stops(pen, t, speed, max_s=0.5, max_share=1.0).any()


def test_an_edge_where_the_hand_has_stopped_stays():
    """Air words seed 22: the last word's pen-up edge by height came where the hand had
    stopped (2 cm/s), and widening moved it back 0.5 s to a slow point inside the word."""
    t = np.arange(300) / 100.0
    # going back from the pen-up at 2.0 s: the hand stopped there, a slow point at 1.5 s
    speed = np.interp(t, [0.0, 1.5, 1.75, 2.0, 3.0], [0.2, 0.05, 0.17, 0.02, 0.3])
    pen = np.ones(300, bool)
    pen[200:] = False
    assert np.flatnonzero(~pen_stage.widen_to_stops(pen, t, speed, max_s=1.0))[0] == 150
    out = pen_stage.widen_to_stops(pen, t, speed, max_s=1.0, stay=speed < 0.03)
    assert np.flatnonzero(~out)[0] == 200


def test_a_stroke_running_into_the_final_rest_is_no_stroke_kept_whole():
    """Words seed 1 drawn up to 10 s: the hand landed for the third word at 9.6-9.8 s and
    the page ends with it at rest, pen up; the landing between the lift and the rest was
    a 12-mm stroke, the share limit keeping it from the stop the hand lands at."""
    t = np.arange(300) / 100.0
    # a lift until 2.0 s, the hand slowing down to land and stop at 2.5 s, resting after 2.2
    speed = np.interp(t, [0.0, 1.5, 2.0, 2.5, 2.6, 3.0], [0.2, 0.3, 0.1, 0.005, 0.01, 0.02])
    pen = np.ones(300, bool)
    pen[:200] = False
    pen[220:] = False
    kept = pen_stage.widen_to_stops(pen, t, speed, max_s=1.0, max_share=0.4)
    assert kept[210:220].all()
    assert not pen_stage.widen_to_stops(pen, t, speed, max_s=1.0, max_share=0.4,
                                        last_rest=220).any()
    # the same stroke followed by a lift, not the rest, keeps its part
    assert pen_stage.widen_to_stops(pen, t, speed, max_s=1.0, max_share=0.4,
                                    last_rest=250).any()


def test_a_straight_sweep_between_stops_lifts_the_pen_below_the_up_threshold():
    """A 15-cm move from stop to stop whose height peaks between the thresholds is a lift;
    a word's back-and-forth movement as far and as high stays ink."""
    t = np.arange(100) / 100.0
    height = 0.011 * np.sin(np.pi * t)  # peaks between down_m 0.01 and up_m 0.0125
    speed = np.sin(np.pi * t) + 1e-3
    straight = np.column_stack([0.15 * t, np.zeros_like(t), np.zeros_like(t)])
    kw = dict(down_m=0.01, rest_speed_mps=0.03, sweep_m=0.1)
    lifted = pen_stage.swept_lifts(height, straight, speed, **kw)
    assert lifted.any() and (lifted == (height > 0.01)).all()
    turning = straight + np.column_stack([np.zeros_like(t), 0.03 * np.sin(2 * np.pi * 8 * t),
                                          np.zeros_like(t)])
    assert not pen_stage.swept_lifts(height, turning, speed, **kw).any()
    assert not pen_stage.swept_lifts(height, straight, speed, **{**kw, "sweep_m": 0.2}).any()


def test_still_hand_before_writing_is_pen_up_even_on_the_plane():
    t, pos, truth = _lifted_writing()
    hover = int(1.6 * RATE_HZ)  # hover and approach, here estimated right on the plane
    pos[:hover, 2] = 0.001
    pen = pen_stage.Pen(pen_stage.Pen.Settings()).run(_signals(t, pos)).trajectory.pen
    assert not pen[:hover].any()
    first = pen_stage._runs(truth)[0]
    # with no approach left in the estimate the stroke shows from where its slow start
    # has sped up past the resting speed (0.35 s in), not from the 0.05-s step where the
    # flattened hover meets it: a blip is no movement
    assert pen[first[0] + 80:first[1] - 40].all()
    off = pen_stage.Pen(pen_stage.Pen.Settings(rest_speed_mps=0.0, rest_share=0.0))
    assert off.run(_signals(t, pos)).trajectory.pen[:hover].all()


def test_two_cluster_split_falls_between_writing_and_resting_heights():
    rng = np.random.default_rng(1)
    heights = np.concatenate([rng.normal(0.0, 0.02, 3000), rng.normal(0.3, 0.03, 1000)])
    split = pen_stage.two_cluster_split(heights)
    assert 0.05 < split < 0.25
    assert np.isnan(pen_stage.two_cluster_split(np.full(10, 0.1)))


def test_offline_rules_beat_plain_hysteresis_on_lifts_with_drift():
    t, pos, truth = _lifted_writing()
    cfg = pen_stage.Pen.Settings()
    pen = pen_stage.Pen(cfg).run(_signals(t, pos)).trajectory.pen
    plain = pen_stage.hysteresis(pos[:, 2], down_m=cfg.down_m, up_m=cfg.up_m)
    f1, f1_plain = metrics.pen_f1(pen, truth), metrics.pen_f1(plain, truth)
    assert f1 > 0.95
    assert f1 > f1_plain + 0.03
    # every stroke comes out whole, on its own
    assert len(pen_stage._runs(pen)) == len(pen_stage._runs(truth)) == 8


def test_a_hand_resting_far_from_the_desk_does_not_hide_the_lifts():
    t, pos, truth = _lifted_writing()
    # then the hand goes 25 cm up off the page in 1 s and rests there for 5 s
    s = np.minimum(np.arange(1, int(6 * RATE_HZ)) / RATE_HZ, 1.0)
    away = pos[-1] + np.outer(0.25 * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5), [0.0, 0.0, 1.0])
    t = np.concatenate([t, t[-1] + np.arange(1, s.size + 1) / RATE_HZ])
    pos = np.concatenate([pos, away])
    truth = np.concatenate([truth, np.zeros(s.size, bool)])
    pen = pen_stage.Pen(pen_stage.Pen.Settings()).run(_signals(t, pos)).trajectory.pen
    assert metrics.pen_f1(pen, truth) > 0.93
    assert len(pen_stage._runs(pen)) == 8


def test_live_pen_depends_only_on_past_heights():
    t, pos, _ = _lifted_writing()
    cut = t.size // 2
    later = pos.copy()
    later[cut:, 2] += 0.05 * np.sin(np.arange(t.size - cut) / 7.0)
    a = pen_stage.Pen(pen_stage.Pen.Settings()).run(_signals(t, pos, mode="live"))
    b = pen_stage.Pen(pen_stage.Pen.Settings()).run(_signals(t, later, mode="live"))
    assert np.array_equal(a.trajectory.pen[:cut], b.trajectory.pen[:cut])
    assert not np.array_equal(a.trajectory.pen[cut:], b.trajectory.pen[cut:])


def test_simulated_words_pen_down_f1():
    scores = []
    for seed in range(5):
        rec = simulate_session(shape="words", seed=seed)
        traj = fuse(rec).trajectory
        pen = np.interp(rec.truth.t_s, traj.t_s, traj.pen.astype(float)) > 0.5
        scores.append(metrics.pen_f1(pen, rec.truth.pen_down))
    assert np.median(scores) >= 0.9


def _utd(trial):
    inertial = shared_data("utd-mhad", f"{trial}_inertial.mat")
    return load_utd(inertial, str(inertial).replace("_inertial", "_skeleton"))


@pytest.mark.parametrize("trial", ["a9_s1_t1", "a10_s2_t1", "a11_s2_t3"])
def test_air_drawn_shape_is_one_stroke_without_the_arm_raise(trial):
    traj = fuse(_utd(trial)).trajectory
    pen = traj.pen
    starts = np.flatnonzero(np.diff(np.concatenate([[0], pen.astype(int)])) == 1)
    assert starts.size == 1
    # the arm rests by the side at both ends: those samples (and the raise) are pen-up
    low = traj.pos_m[:, 1] < np.percentile(traj.pos_m[:, 1], 10)
    assert not np.any(pen & low)
    assert pen.mean() > 0.3


@pytest.mark.parametrize("n", [1, 2, 5, 40])
def test_short_and_partly_unknown_tracks_get_a_pen_state_per_row(n):
    t = np.arange(n) / RATE_HZ
    pos = np.column_stack([np.linspace(0, 0.01, n), np.zeros(n), np.full(n, 0.001)])
    pos[n // 2:n // 2 + 2] = np.nan
    for mode in ("offline", "live"):
        pen = pen_stage.Pen(pen_stage.Pen.Settings()).run(_signals(t, pos, mode=mode))
        assert pen.trajectory.pen.dtype == bool and pen.trajectory.pen.shape == (n,)


def _air_circle_with_rest_in_its_plane(tilt_deg=35.0):
    """A still hand, the arm's raise, two fast loops of a 25-cm circle on a plane tilted
    tilt_deg from the camera's x-y plane, the drop and the still hand again; the resting
    hand lies in that tilted plane (below and behind the circle), 30 cm behind it along the
    camera's axis. Returns t, pos, the tilted plane's normal."""
    a = np.deg2rad(tilt_deg)
    normal = np.array([0.0, np.sin(a), np.cos(a)])
    u, w = np.array([1.0, 0.0, 0.0]), np.array([0.0, np.cos(a), -np.sin(a)])
    centre = np.array([0.1, 0.2, 2.5])
    rest = centre - 0.55 * w
    top = centre + 0.25 * w

    def tau(dur):
        return np.arange(0.0, dur, 1.0 / RATE_HZ) / dur

    def glide(p, q, dur):
        s = tau(dur)
        s = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5
        return p + np.outer(s, q - p)

    loops = 2 * np.pi * 2 * tau(2.0)
    circle = centre + 0.25 * (np.outer(np.sin(loops), u) + np.outer(np.cos(loops), w))
    pos = np.concatenate([np.repeat(rest[None], int(RATE_HZ), axis=0), glide(rest, top, 0.5),
                          circle, glide(top, rest, 0.5),
                          np.repeat(rest[None], int(RATE_HZ), axis=0)])
    return np.arange(len(pos)) / RATE_HZ, pos, normal


def test_air_plane_faces_the_camera_when_the_resting_hand_lies_in_the_fit():
    from pipelines.stages.plane import Plane

    t, pos, tilted = _air_circle_with_rest_in_its_plane()
    signals = Signals(None, None, mode="offline", trajectory=Trajectory(t, pos))
    fitted = Plane(Plane.Settings(fit_middle_share=0.5, air_speed_mps=0.0)).run(signals)
    assert abs(fitted.plane_normal @ tilted) > 0.99  # the fit alone: the tilted plane
    chosen = Plane(Plane.Settings(fit_middle_share=0.5)).run(signals)
    assert abs(chosen.plane_normal[2]) > 0.999  # the camera's plane: the hand rests off it
    # the same motion at handwriting speed is no air drawing: the fit is kept
    slow = Signals(None, None, mode="offline", trajectory=Trajectory(t * 10.0, pos))
    kept = Plane(Plane.Settings(fit_middle_share=0.5)).run(slow)
    assert abs(kept.plane_normal @ tilted) > 0.99


def test_rest_contrast_measures_the_resting_hand_in_layer_spreads():
    from pipelines import planes

    heights = np.concatenate([np.tile([-0.01, 0.0, 0.01], 100), np.full(50, 0.3)])
    writing = np.arange(heights.size) < 300
    assert planes.rest_contrast(heights, ~writing, writing) == pytest.approx(
        0.3 / (1.4826 * 0.01))
    assert planes.rest_contrast(heights, np.zeros(heights.size, bool), writing) == 0.0


def test_an_axis_plane_lies_on_the_low_layer():
    from pipelines.stages.plane import Plane

    rng = np.random.default_rng(2)
    t = np.arange(2000) / RATE_HZ
    pos = np.column_stack([rng.uniform(-0.1, 0.1, t.size), np.zeros(t.size),
                           rng.uniform(0.9, 1.1, t.size)])
    pos[800:, 1] = 0.03  # most of the time the hand hovers 3 cm above the desk
    signals = Signals(None, None, mode="offline", trajectory=Trajectory(t, pos))
    out = Plane(Plane.Settings(normal="y")).run(signals)
    heights = (pos - out.plane_point_m) @ out.plane_normal
    assert np.allclose(heights[:800], 0.0) and np.allclose(heights[800:], 0.03)


def _page_descents(trial):
    """Pen-down page track of a UTD trial: (longest descent going right, longest going left)
    as shares of the pen-down height, the pen-down height (m), fused trajectory."""
    from pipelines import planes

    signals = fuse(_utd(trial)).signals
    traj = signals.trajectory
    page = planes.project(traj.pos_m, signals.plane_normal, signals.plane_point_m)
    height = np.ptp(page[traj.pen, 1])
    step = np.diff(page, axis=0)
    down = traj.pen[1:] & traj.pen[:-1] & (step[:, 1] < 0)
    longest = []
    for side in (1, -1):
        best = 0.0
        for start, stop in pen_stage._runs(down & (np.sign(step[:, 0]) == side)):
            best = max(best, -step[start:stop, 1].sum())
        longest.append(best / height)
    return longest[0], longest[1], height, traj


@pytest.mark.parametrize("trial", ["a8_s1_t1", "a8_s1_t2", "a8_s1_t3", "a8_s2_t1", "a8_s2_t2",
                                   "a8_s2_t3", "a8_s2_t4"])
def test_air_drawn_x_has_both_crossing_strokes(trial):
    # both diagonals of the X run down most of its height (subject 1's strokes tilted the
    # fitted plane until the arm's raise lay within it and most of the X was cut)
    right, left, height, traj = _page_descents(trial)
    assert height > 0.3
    assert right > 0.45 and left > 0.45
    low = traj.pos_m[:, 1] < np.percentile(traj.pos_m[:, 1], 10)
    assert not np.any(traj.pen & low)  # the arm hanging by the side is pen-up


def test_live_plane_waits_for_a_track_that_pins_a_plane_down():
    # a first stroke along x is a line: any plane through it fits, so the level desk the
    # hand started on stays in force until the track spreads in two directions
    from pipelines import planes
    from pipelines.signals import LIVE
    from pipelines.stages.plane import Plane

    t = np.arange(0, 8, 0.005)
    pos = np.zeros((t.size, 3))
    pos[:, 0] = 0.05 * np.sin(2 * np.pi * 0.5 * t)  # 3 s of a line along x ...
    late = t > 3.0
    pos[late, 2] = 0.04 * np.cos(2 * np.pi * 0.7 * t[late])  # ... then writing on the desk
    pos += np.random.default_rng(0).normal(0, 0.001, pos.shape)
    plane = Plane(Plane.Settings())
    s = plane.run(Signals(None, None, mode=LIVE, trajectory=Trajectory(t, pos)))
    normals = s.diagnostics["plane_normals"]
    assert np.allclose(normals[t < 3.0], planes.AXIS_NORMALS["y"])
    assert abs(normals[-1] @ planes.AXIS_NORMALS["y"]) > 0.99  # then the fitted desk


def _pitched_camera_up(pitch_deg=30.0):
    """Up in the frame of a Kinect pitched down by pitch_deg (as the IMU alignment finds it)."""
    a = np.radians(pitch_deg)
    return np.array([0.0, np.cos(a), np.sin(a)])


def test_live_plane_levels_by_the_imu_where_the_camera_is_pitched():
    # the camera looks down at the desk: the level desk the live plane assumes until the
    # track pins one down is the IMU's up (the alignment's), not the camera's y axis
    from pipelines.signals import LIVE
    from pipelines.stages.plane import Plane

    up = _pitched_camera_up()
    t = np.arange(0, 3, 0.005)
    pos = np.outer(0.05 * np.sin(2 * np.pi * 0.5 * t), [1.0, 0.0, 0.0])  # a line: no plane
    ups = np.zeros((t.size, 3))
    ups[t > 1.5] = up  # aligned from 1.5 s on
    s = Plane(Plane.Settings()).run(Signals(None, None, mode=LIVE, trajectory=Trajectory(t, pos),
                                            diagnostics={"live_up_kinect": ups}))
    normals = s.diagnostics["plane_normals"]
    assert np.allclose(normals[t < 1.0], [0.0, 1.0, 0.0])  # before the alignment: the camera's
    assert np.allclose(normals[t > 2.0], up)


def test_a_level_prior_keeps_a_line_of_words_from_tilting_its_plane():
    # words along u on a desk seen by a pitched camera: 1.4 cm of letters across the line,
    # and the Kinect's slow error lifting the far side by as much: PCA alone tilts the
    # plane about the line (by 42 degrees here); drawn towards the IMU's level, far less
    from pipelines import planes

    up = _pitched_camera_up()
    u = np.array([1.0, 0.0, 0.0])
    v = np.cross(up, u)
    rng = np.random.default_rng(1)
    along = rng.uniform(-0.1, 0.1, 4000)
    across = 0.007 * rng.standard_normal(4000)
    height = 0.8 * across + 0.003 * rng.standard_normal(4000)  # bent with the letters
    points = np.outer(along, u) + np.outer(across, v) + np.outer(height, up)
    plain = planes.fit_plane(points, inlier_m=0.03)[0]
    levelled = planes.fit_plane(points, inlier_m=0.03, level=up, level_m=0.02)[0]
    assert np.degrees(np.arccos(abs(plain @ up))) > 30.0
    assert np.degrees(np.arccos(abs(levelled @ up))) < 8.0  # 5.3 when written
    # a board sloping 20 degrees, written on across both of its directions, keeps its slope
    slope = np.cos(np.radians(20)) * up + np.sin(np.radians(20)) * v
    v_board = np.cross(slope, u)
    board = np.outer(rng.uniform(-0.1, 0.1, 4000), u) + \
        np.outer(rng.uniform(-0.1, 0.1, 4000), v_board) + \
        np.outer(0.002 * rng.standard_normal(4000), slope)
    fitted = planes.fit_plane(board, inlier_m=0.03, level=up, level_m=0.02)[0]
    assert np.degrees(np.arccos(abs(fitted @ slope))) < 3.0


def _line_with_an_approach(tilt_deg=20.0):
    """A still hand 2 cm above the desk, its approach, then 2 s of back-and-forth strokes
    along one direction on the level desk (y up): nearly a line, which the approach tilts
    any plane fitted through it by about tilt_deg. Returns t, pos (Kinect frame)."""
    t = np.arange(0, 4.0, 0.005)
    pos = np.zeros((t.size, 3))
    writing = t >= 2.0
    pos[~writing, 1] = 0.02 * np.clip((1.8 - t[~writing]) / 0.3, 0.0, 1.0)
    pos[writing, 0] = 0.04 * np.sin(2 * np.pi * 1.0 * (t[writing] - 2.0))
    # the Kinect's slow error bends the line up out of the desk as it goes
    pos[writing, 1] = np.tan(np.radians(tilt_deg)) * pos[writing, 0]
    pos += np.random.default_rng(0).normal(0, 0.0005, pos.shape)
    return t, pos


def test_offline_plane_of_a_track_too_short_to_pin_one_is_level():
    from pipelines import planes
    from pipelines.alignment import Alignment
    from pipelines.stages.plane import Plane

    t, desk = _line_with_an_approach()
    # the camera pitched 30 degrees: up in its frame is not its y axis
    pitch = np.radians(30.0)
    rotation = np.array([[1.0, 0.0, 0.0], [0.0, np.sin(pitch), np.cos(pitch)],
                         [0.0, -np.cos(pitch), np.sin(pitch)]]) @ \
        np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    up = rotation[:, 2]
    # the desk's axes (x along the line, y up) as that camera sees them
    pos = desk @ np.column_stack([[1.0, 0.0, 0.0], up, np.cross([1.0, 0.0, 0.0], up)]).T
    assert planes.flatness(pos)[1] < 0.02  # spread too little across: no plane pinned down
    fit = Alignment(rotation=rotation, latency_s=0.05, score=0.9, samples=100)
    base = Signals(None, None, mode="offline", trajectory=Trajectory(t, pos),
                   diagnostics={"alignment": fit})
    level = Plane(Plane.Settings()).run(base)
    assert level.plane_normal @ up > 0.999  # up, the pen-up side included
    fitted = Plane(Plane.Settings(level_unpinned=False)).run(base)
    assert abs(fitted.plane_normal @ up) < 0.99  # the fit alone is tilted
    # no alignment (a failed one leaves its reason): a level camera's up, for the desk
    # seen by a level camera
    failed = Plane(Plane.Settings()).run(replace(base, trajectory=Trajectory(t, desk),
                                                 diagnostics={"alignment": "failed"}))
    assert np.allclose(failed.plane_normal, planes.AXIS_NORMALS["y"])


def test_offline_plane_of_a_track_that_pins_one_is_fitted():
    from pipelines.alignment import Alignment
    from pipelines.stages.plane import Plane

    t = np.arange(0, 6.0, 0.005)
    tilt = np.radians(20.0)  # a sloping board, pinned down by writing spread over it
    u, v = 0.05 * np.sin(2 * np.pi * 0.5 * t), 0.04 * np.cos(2 * np.pi * 0.7 * t)
    pos = np.column_stack([u, v * np.sin(tilt), -v * np.cos(tilt)])
    board = np.array([0.0, np.cos(tilt), np.sin(tilt)])
    fit = Alignment(rotation=np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]),
                    latency_s=0.05, score=0.9, samples=100)
    out = Plane(Plane.Settings()).run(Signals(None, None, mode="offline",
                                              trajectory=Trajectory(t, pos),
                                              diagnostics={"alignment": fit}))
    assert abs(out.plane_normal @ board) > 0.999


@pytest.mark.parametrize("mode", ["offline", "live"])
def test_short_simulated_words_are_segmented_on_a_level_desk(mode):
    # 5.7 s: a still start and a few strokes of the first word. The fitted plane was
    # 12-83 degrees off the desk (seeds 0-5: F1 median 0.63 offline, 0.64 on the page)
    from pipelines.live_page import result_page

    scores = []
    for seed in range(6):
        rec = simulate_session(shape="words", seed=seed, duration_s=5.7)
        result = fuse(rec, pipeline_name="default" if mode == "offline" else "live", mode=mode)
        traj = result.trajectory if mode == "offline" else \
            result_page(result.signals, result.pipeline).trajectory
        pen = np.interp(rec.truth.t_s, traj.t_s, traj.pen.astype(float)) > 0.5
        scores.append(metrics.pen_f1(pen, rec.truth.pen_down))
    assert np.median(scores) > 0.9


def test_a_short_track_on_a_wall_keeps_its_fitted_plane():
    """The same few strokes on a wall facing the camera, the hand waiting 2 cm in front
    of it: level is not the plane there (the hand waited in front of the writing, not above
    it)."""
    from pipelines.alignment import Alignment
    from pipelines.stages.plane import Plane

    t, desk = _line_with_an_approach(tilt_deg=0.0)
    wall = desk[:, [0, 2, 1]]  # the desk's up is the wall's normal, Kinect z
    wall[:, 1] += 0.02 * np.sin(2 * np.pi * 1.5 * t) * (t >= 2.0)  # the letters' height
    fit = Alignment(rotation=np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]),
                    latency_s=0.05, score=0.9, samples=100)
    out = Plane(Plane.Settings()).run(Signals(None, None, mode="offline",
                                              trajectory=Trajectory(t, wall),
                                              diagnostics={"alignment": fit}))
    assert abs(out.plane_normal[2]) > 0.99


@pytest.mark.parametrize("plane, duration_s", [("desk", 4.0), ("air", 5.0)])
def test_short_sessions_on_a_desk_and_on_a_wall_get_their_plane(plane, duration_s):
    """A few strokes do not pin a plane down. The Kinect's jitter on the still hand had
    read as movement, so no resting hand was found to tell a desk (the hand waits above the
    writing) from a wall (in front of it): 4-s desk sessions fell back on a tilted fit
    (seeds 0-5: F1 median 0.58 offline), 5-s wall sessions were taken for desks or a
    tilted fit (0.20). Now a movement lasts at least pen_stage.MIN_MOVEMENT_S, and a wall
    (the level direction the upright writing spreads least along) is a candidate too."""
    scores = []
    for seed in range(6):
        rec = simulate_session(shape="words", seed=seed, duration_s=duration_s, plane=plane)
        traj = fuse(rec).trajectory
        pen = np.interp(rec.truth.t_s, traj.t_s, traj.pen.astype(float)) > 0.5
        scores.append(metrics.pen_f1(pen, rec.truth.pen_down))
    assert np.median(scores) > 0.9


def test_live_pen_on_simulated_words():
    rec = simulate_session(shape="words", seed=2)
    traj = fuse(rec, pipeline_name="live", mode="live").trajectory
    pen = np.interp(rec.truth.t_s, traj.t_s, traj.pen.astype(float)) > 0.5
    # causal: no look-ahead rules, but a plane the early track does not pin down is not
    # taken (seed 2: 0.72 before, 0.86 now; 0.64 -> 0.79 median over five seeds)
    assert metrics.pen_f1(pen, rec.truth.pen_down) > 0.8


def test_an_unknown_speed_is_no_motion_for_the_resting_ends():
    """Live rows before the first Kinect frame have no position (speed inf): the hand
    waiting after them is still resting, pen up."""
    from pipelines.stages.pen import resting_ends

    speed = np.array([np.inf, np.inf, 0.01, 0.01, 0.5, 0.5, 0.01, np.inf])
    assert resting_ends(speed, 0.03).tolist() == [True] * 4 + [False] * 2 + [True] * 2


def test_a_blip_is_no_movement_for_the_resting_ends():
    """A speed spike shorter than a movement (a Kinect glitch; the smoother settling where
    a live page's track begins) does not end the resting hand; a real movement does."""
    from pipelines.stages.pen import resting_ends

    speed = np.full(100, 0.01)
    speed[2:5] = 0.2  # blip
    speed[40:70] = 0.3  # writing
    assert resting_ends(speed, 0.03).tolist()[:40] == [True, True] + [False] * 38
    rest = resting_ends(speed, 0.03, min_moving_samples=10)
    assert rest[:40].all() and not rest[40:70].any() and rest[70:].all()


@pytest.mark.parametrize("shape, seed", [("triangle", 6), ("words", 12), ("star", 27)])
def test_the_pen_up_side_is_read_off_the_writing_layer_nearby(shape, seed):
    """The Kinect's slow error can put a whole side of the shape centimetres below the
    fitted plane (triangle seed 6: 2.5 cm); counted against the plane, those points made
    the desk's underside the pen-up side, the page came out mirrored and a side went
    missing. Against the writing nearby, the lifts and the hand waiting above the paper
    tell the side."""
    rec = simulate_session(shape=shape, seed=seed)
    result = fuse(rec)
    assert result.signals.plane_normal @ rec.truth.plane_normal > 0.99
    traj = result.trajectory
    pen = np.interp(rec.truth.t_s, traj.t_s, traj.pen.astype(float)) > 0.5
    assert metrics.pen_f1(pen, rec.truth.pen_down) > 0.9


def test_a_sagging_stretch_is_no_evidence_of_the_pen_up_side():
    """Writing whose last quarter (outside the middle half the default pipeline fits the
    plane to) the Kinect puts 3 cm low, with short bumps up (pen lifts): the bumps decide
    the pen-up side, not the long low stretch."""
    from pipelines.stages.plane import Plane

    t = np.arange(0, 12, 1 / RATE_HZ)
    height = -0.03 * np.clip((t - 9.0) / 0.5, 0.0, 1.0)  # 3 cm low from 9.5 s on
    for start in (2.0, 4.0, 6.0):  # three 0.5-s pen lifts of 2 cm
        lift = (t > start) & (t < start + 0.5)
        height[lift] += 0.02 * np.sin(np.pi * (t[lift] - start) / 0.5)
    pos = np.column_stack([0.2 * t / t[-1], height, 1.0 + 0.04 * np.sin(2 * np.pi * t / 3)])
    signals = Signals(None, None, mode="offline", trajectory=Trajectory(t, pos))
    out = Plane(Plane.Settings(normal="fit", fit_middle_share=0.5)).run(signals)
    assert out.plane_normal[1] > 0.99  # up, where the lifts go


def test_live_refits_keep_the_pen_up_side():
    """Refitted from the past every few seconds, the live plane of simulated words seed 12
    turned over at 9.5 s (the Kinect's slow error bends the track) and the causal rows read
    the lifts as dips; a refit of about the plane in force keeps its side."""
    rec = simulate_session(shape="words", seed=12)
    live = fuse(rec, pipeline_name="live", mode="live")
    normals = live.signals.diagnostics["plane_normals"]
    assert np.all(normals @ rec.truth.plane_normal > 0.9)


def test_a_start_between_the_thresholds_is_pen_up():
    """No ink until the pen is known to be down: a start inside the hysteresis band was
    pen-down, and the arm raised before an air-drawn X was drawn as a stroke."""
    heights_m = np.array([0.009, 0.009, 0.005, 0.009, 0.012, 0.009])
    pen = pen_stage.hysteresis(heights_m, down_m=0.008, up_m=0.010)
    assert pen.tolist() == [False, False, True, True, False, False]


def test_every_lift_between_words_is_pen_up_where_the_drift_widened_the_layer():
    """Words seed 18: the fused writing layer wandered 1.6 cm (the Kinect's slow error)
    before it was detrended, the thresholds took that spread, and two lifts of 1.5-2 cm
    above the detrended layer were drawn as straight lines between the words."""
    rec = simulate_session(shape="words", seed=18)
    truth = rec.truth
    traj = fuse(rec).trajectory
    pen = np.interp(truth.t_s, traj.t_s, traj.pen.astype(float)) > 0.5
    lifts = metrics.inner_runs(~truth.pen_down)
    assert len(lifts) == 3
    drawn = [round(float(truth.t_s[a]), 2) for a, b in lifts if pen[a:b].mean() > 0.5]
    assert drawn == []


def test_a_lift_to_the_next_line_is_pen_up_though_it_rose_less_than_the_up_threshold():
    """Bench words seed 12: the 1.2-s lift between lines 2 and 3 (11.43-12.64 s, 16 cm in
    one straight move) peaks 12.2 mm above the detrended layer, against the 12.5-mm up
    threshold, and was drawn as a line across the page."""
    rec = simulate_session(shape="words", seed=12)
    truth = rec.truth
    traj = fuse(rec).trajectory
    pen = np.interp(truth.t_s, traj.t_s, traj.pen.astype(float)) > 0.5
    lift = (truth.t_s > 11.5) & (truth.t_s < 12.6)
    assert not truth.pen_down[lift].any() and pen[lift].mean() < 0.2
    assert metrics.stroke_errors(pen, truth.pen_down, truth.t_s) == (0, 0)


def test_the_end_of_a_word_where_the_hand_stops_stays_ink():
    """Air words seed 22, 3 words: the last word's pen-up edge came where the hand had
    stopped, and widening moved it 0.5 s back into the word (12.93-13.46 s missing)."""
    rec = simulate_session(shape="words", seed=22, plane="air", n_words=3)
    truth = rec.truth
    traj = fuse(rec).trajectory
    pen = np.interp(truth.t_s, traj.t_s, traj.pen.astype(float)) > 0.5
    end = (truth.t_s > 12.95) & (truth.t_s < 13.4)
    assert truth.pen_down[end].all() and pen[end].mean() > 0.9


def _words_sagging_between_rests(rate_hz=RATE_HZ):
    """A hand resting 2.5 cm off the page for 2 s, its approach, 12 s of writing along x
    (4-cm letters up and down y) whose height wanders as the Kinect's slow error does (up
    through the middle of the line, down at its ends, level over the whole), the lift-off
    and rest again. Returns t, pos; the page's normal is z, pen-up towards +z."""
    def smooth(s):
        return 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5

    start, hover = np.array([0.0, 0.0, 2.0]), np.array([0.0, 0.0, 0.025])
    s = np.arange(0.0, 12.0, 1.0 / rate_hz) / 12.0
    wander_m = 0.012 * np.sin(3 * np.pi * (s - 0.5))
    writing = start + np.column_stack([0.25 * s, 0.04 * np.sin(2 * np.pi * 12.0 * s),
                                       wander_m])
    approach = smooth(np.arange(0.0, 0.6, 1.0 / rate_hz) / 0.6)
    lift = smooth(np.arange(0.0, 0.5, 1.0 / rate_hz) / 0.5)
    pos = np.concatenate([np.repeat((start + hover)[None], int(2 * rate_hz), axis=0),
                          start + np.outer(1.0 - approach, hover), writing,
                          writing[-1] + np.outer(lift, hover),
                          np.repeat((writing[-1] + hover)[None], int(0.5 * rate_hz), axis=0)])
    return np.arange(len(pos)) / rate_hz, pos


def test_plane_is_fitted_to_all_the_writing_between_the_resting_hand():
    """The middle half of the session (the default pipeline's fit_middle_share) took a 2-s
    rest and the approach in, and left the first and last words out: the plane followed
    the wander of the middle words and tilted 9 degrees, which put the outer words of
    simulated air-written words 1.5-2.5 cm off it, read as pen up. The writing from the
    hand's first movement to its last pins the plane down level."""
    from pipelines.stages.plane import Plane

    t, pos = _words_sagging_between_rests()
    signals = Signals(None, None, mode="offline", trajectory=Trajectory(t, pos))
    out = Plane(Plane.Settings(fit_middle_share=0.5)).run(signals)
    assert out.plane_normal[2] > np.cos(np.deg2rad(2.0))  # level, pen-up side +z
    old = Plane(Plane.Settings(fit_middle_share=0.5, fit_moving=False)).run(signals)
    assert abs(old.plane_normal[2]) < np.cos(np.deg2rad(5.0))  # the middle half tilts


def test_the_last_air_written_word_is_on_the_page():
    """Simulated words seed 2 written on an upright plane facing the camera, 3 words: the
    plane fitted to the middle half of the session tilted 9.7 degrees and the last word
    (15.05-17.55 s) lay 1.5-2.5 cm off it, pen up but for 0.3 s (pen-down F1 0.89)."""
    rec = simulate_session(shape="words", seed=2, plane="air", n_words=3)
    result = fuse(rec)
    assert result.signals.plane_normal @ rec.truth.plane_normal > np.cos(np.deg2rad(4.0))
    traj, truth = result.trajectory, rec.truth
    pen = np.interp(truth.t_s, traj.t_s, traj.pen.astype(float)) > 0.5
    last = (truth.t_s > 15.1) & (truth.t_s < 17.5)
    assert truth.pen_down[last].all() and pen[last].mean() > 0.9
    assert metrics.pen_f1(pen, truth.pen_down) > 0.95
