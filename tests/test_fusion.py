"""End-to-end fusion: live mode is causal, UTD-MHAD trials fuse, IMU-only works."""

import re

import numpy as np
import pytest

from conftest import shared_data
from handfuse_app.inputs import fuse
from handfuse_app.samples import KinectStream, Recording
from handfuse_app.utd_mhad import load_utd


def _simulated(seed=1, **kw):
    from handfuse_app.simulator import simulate_session

    return simulate_session(shape="words", seed=seed, n_words=2, **kw)


def _cut(recording: Recording, t_cut_s: float, *, perturb: bool) -> Recording:
    """The same recording, with everything after t_cut_s replaced by different data."""
    imu, kinect = recording.imu, recording.kinect
    rng = np.random.default_rng(7)
    acc = imu.acc_g.copy()
    later = imu.t_s > t_cut_s
    if perturb:
        acc[later] += rng.normal(0, 0.3, (later.sum(), 3))
    pos = kinect.pos_m.copy()
    klater = kinect.t_s > t_cut_s
    if perturb:
        pos[klater] += 0.2
    from dataclasses import replace

    return replace(recording, imu=replace(imu, acc_g=acc), kinect=replace(kinect, pos_m=pos))


@pytest.mark.parametrize("pipeline", ["live", "default"])
def test_live_output_does_not_depend_on_later_input(pipeline):
    rec = _simulated()
    t_cut = rec.imu.t_s[len(rec.imu) // 2]
    a = fuse(_cut(rec, t_cut, perturb=False), pipeline_name=pipeline, mode="live").signals
    b = fuse(_cut(rec, t_cut, perturb=True), pipeline_name=pipeline, mode="live").signals
    upto = a.trajectory.t_s <= t_cut
    assert upto.sum() > 100
    assert np.array_equal(a.trajectory.pos_m[upto], b.trajectory.pos_m[upto], equal_nan=True)
    assert np.array_equal(a.trajectory.pen[upto], b.trajectory.pen[upto])
    assert np.array_equal(a.trajectory.quat[upto], b.trajectory.quat[upto])
    # and the perturbation does change what comes after (the test can fail)
    assert not np.allclose(a.trajectory.pos_m[~upto], b.trajectory.pos_m[~upto])


def test_offline_mode_is_not_causal():
    rec = _simulated()
    t_cut = rec.imu.t_s[len(rec.imu) // 2]
    a = fuse(_cut(rec, t_cut, perturb=False), mode="offline").trajectory
    b = fuse(_cut(rec, t_cut, perturb=True), mode="offline").trajectory
    upto = a.t_s <= t_cut
    assert not np.array_equal(a.pos_m[upto], b.pos_m[upto])  # the smoother looks ahead


def test_imu_only_gives_orientation_and_dead_reckoning():
    rec = _simulated()
    result = fuse(Recording(rec.imu, None), pipeline_name="default")
    traj = result.trajectory
    assert traj.quat is not None and traj.quat.shape == (len(rec.imu), 4)
    assert np.allclose(np.linalg.norm(traj.quat, axis=1), 1.0)
    assert np.all(np.isfinite(traj.pos_m))


def test_fused_track_follows_the_truth_better_than_holding_the_kinect():
    from handfuse_app import metrics

    rec = _simulated(seed=2)
    traj = fuse(rec).trajectory
    truth = rec.truth
    fused = np.column_stack([np.interp(truth.t_s, traj.t_s, traj.pos_m[:, i]) for i in range(3)])
    hold = metrics.kinect_hold(rec.kinect, truth.t_s)
    err_fused = np.sqrt(np.mean(np.sum((fused - truth.pos_m) ** 2, axis=1)))
    err_hold = np.sqrt(np.nanmean(np.sum((hold - truth.pos_m) ** 2, axis=1)))
    assert err_fused < 0.85 * err_hold


@pytest.mark.parametrize("lost", ["start", "end"])
def test_offline_track_holds_where_no_kinect_frame_anchors_an_end(lost):
    """A recording that starts or ends in a 5-s Kinect loss: the smoother follows the IMU
    alone for a second (kalman: end_imu_only_max_s), then holds, rather than dead-reckoning
    to the end (words seed 4: 47 cm RMS over the lost tail against 9 cm holding); the
    summary line names the end without the Kinect."""
    from dataclasses import replace

    from handfuse_app import metrics
    from handfuse_app.simulator import simulate_session

    rec = simulate_session(shape="words", seed=4)
    k, truth = rec.kinect, rec.truth
    end_s = truth.t_s[-1]
    span = (end_s - 5.0, np.inf) if lost == "end" else (-np.inf, 5.0)
    gone = (k.t_s >= span[0]) & (k.t_s <= span[1])
    state = np.where(gone, 0, k.state).astype(k.state.dtype)
    cut = replace(rec, kinect=replace(k, pos_m=np.where(gone[:, None], np.nan, k.pos_m),
                                      state=state))
    result = fuse(cut)
    traj = result.trajectory
    inside = (truth.t_s >= span[0]) & (truth.t_s <= span[1])

    def rmse_m(pos_m, t_s):
        est = np.column_stack([np.interp(truth.t_s, t_s, pos_m[:, i]) for i in range(3)])
        return float(np.sqrt(np.mean(np.sum((est - truth.pos_m) ** 2, axis=1)[inside])))

    hold_m = rmse_m(metrics.kinect_hold(cut.kinect, truth.t_s), truth.t_s)
    assert rmse_m(traj.pos_m, traj.t_s) < 1.2 * hold_m
    # held from a second beyond the nearest frame on (that frame shows the wrist up to
    # 0.2 s, the largest latency fitted, before its stamp)
    t_frame_s = cut.kinect.t_s[np.isfinite(cut.kinect.pos_m[:, 0])][[0, -1]]
    held = traj.t_s > t_frame_s[1] + 1.0 if lost == "end" else traj.t_s < t_frame_s[0] - 1.2
    assert held.sum() > 100 and np.ptp(traj.pos_m[held], axis=0).max() < 1e-12
    # and the summary says so (it said "Kinect tracked 100 %" and nothing more)
    from handfuse_app.report import summary_line

    assert re.search(rf"no Kinect frame in the {'last' if lost == 'end' else 'first'} 5\.\d s "
                     "of the IMU recording", summary_line(result))


def test_offline_long_kinect_gap_is_bridged_not_dead_reckoned(tmp_path):
    """A 20-s Kinect gap: the smoother follows the IMU a second into it from either side
    and a straight line, pen up, joins the two (kalman: gap_imu_only_max_s, 11 s); the live
    page leaves it out. On the IMU alone the middle of the gap drifts tens of centimetres
    off (words seed 2: 36 cm RMS, bridged 9 cm, holding the last frame 8 cm)."""
    from pathlib import Path

    from handfuse_app import metrics
    from handfuse_app.simulator import simulate_session
    from pipelines.live_page import result_page

    rec = simulate_session(shape="words", seed=2, duration_s=36.0, outages_s=[(8.0, 28.0)])
    truth = rec.truth
    inside = (truth.t_s > 8.0) & (truth.t_s < 28.0)

    def rmse_m(t_s, pos_m):
        est = np.column_stack([np.interp(truth.t_s, t_s, pos_m[:, i]) for i in range(3)])
        return float(np.sqrt(np.mean(np.sum((est - truth.pos_m) ** 2, axis=1)[inside])))

    hold_m = rmse_m(truth.t_s, metrics.kinect_hold(rec.kinect, truth.t_s))
    traj = fuse(rec).trajectory
    assert rmse_m(traj.t_s, traj.pos_m) < 1.5 * hold_m
    middle = (traj.t_s > 10.0) & (traj.t_s < 26.0)
    steps = np.diff(traj.pos_m[middle], axis=0)
    assert np.allclose(steps, steps.mean(axis=0), atol=1e-9)  # one straight line
    # ... that no page draws: offline it is pen-up (the plane is fitted to the writing
    # around it), the live page leaves it out
    assert not traj.pen[middle].any()
    assert traj.pen[traj.t_s < 8.0].mean() > 0.3 and traj.pen[traj.t_s > 28.0].mean() > 0.3
    live = fuse(rec, pipeline_name="live", mode="live")
    page = result_page(live.signals, live.pipeline).trajectory
    assert np.isnan(page.pos_m[middle]).all() and not page.pen[middle].any()
    default_yaml = Path(__file__).resolve().parents[1] / "pipelines" / "default.yaml"
    unbridged = tmp_path / "unbridged.yaml"
    unbridged.write_text(default_yaml.read_text().replace(
        "kalman: {model: bias,", "kalman: {gap_imu_only_max_s: .inf, model: bias,"))
    drifting = fuse(rec, pipeline_name=str(unbridged)).trajectory
    assert rmse_m(drifting.t_s, drifting.pos_m) > 2 * hold_m


@pytest.mark.parametrize("pipeline,mode", [("default", "offline"), ("live", "live")])
def test_no_stroke_is_drawn_across_a_stall_of_the_imu(pipeline, mode):
    """1.5 s without IMU samples (a Bluetooth stall) in the middle of a word: the pen lifts
    across it (pen.IMU_GAP_S); a page drew a swoop the hand never made."""
    from dataclasses import replace

    from handfuse_app import strokes
    from handfuse_app.simulator import simulate_session
    from pipelines.live_page import result_page

    rec = simulate_session(shape="words", seed=2)
    stalled = (rec.imu.t_s > 9.0) & (rec.imu.t_s < 10.5)
    result = fuse(replace(rec, imu=rec.imu.slice(~stalled)), pipeline_name=pipeline, mode=mode)
    signals = result_page(result.signals, result.pipeline) if mode == "live" else \
        result.signals
    page = strokes.extract(signals)
    assert any(t[-1] < 9.0 for t in page.t_s) and any(t[0] > 10.5 for t in page.t_s)
    assert not any(t[0] < 9.0 and t[-1] > 10.5 for t in page.t_s)


@pytest.mark.parametrize("mode", ["offline", "live"])
def test_sync_says_how_long_before_its_sample_each_frame_was_taken(mode):
    from pipelines.engine import load_pipeline
    from pipelines.signals import Signals

    rec = _simulated(seed=2)
    s = Signals(rec.imu, rec.kinect, mode=mode)
    for stage in load_pipeline("default" if mode == "offline" else "live").stages:
        s = stage.run(s)
        if stage.stage_name == "sync":
            break
    # (frames from before the first IMU sample land on it, taken up to a frame earlier)
    measured = np.flatnonzero(np.isfinite(s.kinect_var_m2[1:, 0])) + 1
    lead = s.kinect_lead_s
    period_s = 1.0 / rec.imu.rate_hz
    assert np.all(lead[measured] >= 0) and np.all(lead[measured] < 1.5 * period_s)
    assert np.mean(lead[measured]) > 0.25 * period_s  # frames fall between samples
    assert not np.any(lead[np.isinf(s.kinect_var_m2[:, 0])])
    # each measured sample's time less its lead is a (latency-corrected) frame time
    latency = s.latency_s[measured]
    frame_t = rec.kinect.t_s[np.isfinite(rec.kinect.pos_m[:, 0])]
    taken = s.imu.t_s[measured] - lead[measured] + latency
    assert np.max(np.min(np.abs(taken[:, None] - frame_t[None, :]), axis=1)) < 1e-9


UTD_TRIALS = ["a8_s1_t1", "a9_s1_t1", "a10_s2_t3", "a11_s2_t4"]


@pytest.mark.parametrize("trial", UTD_TRIALS)
def test_utd_trial_fuses_and_estimates_alignment(trial):
    inertial = shared_data("utd-mhad", f"{trial}_inertial.mat")
    rec = load_utd(inertial, str(inertial).replace("_inertial", "_skeleton"))
    assert rec.imu.rate_hz == pytest.approx(50.0)
    result = fuse(rec)
    fit = result.signals.diagnostics["alignment"]
    assert fit.score > 0.6
    assert -0.05 <= fit.latency_s <= 0.2
    traj = result.trajectory
    assert len(traj) == len(rec.imu) and np.all(np.isfinite(traj.pos_m))
    # the fused track stays with the Kinect track, once the Kinect's delay is allowed for
    kin = np.column_stack([np.interp(traj.t_s + fit.latency_s, rec.kinect.t_s,
                                     rec.kinect.pos_m[:, i]) for i in range(3)])
    assert np.median(np.linalg.norm(traj.pos_m - kin, axis=1)) < 0.03
    # these drawings are in the air in front of the camera, not on a desk
    assert abs(result.signals.plane_normal[1]) < 0.7


@pytest.mark.parametrize("subject", [1, 2])
def test_utd_circles_turn_in_opposite_directions(subject):
    """a9 is drawn clockwise, a10 counter-clockwise (as the writer sees it): the signed
    area of the whole fused track on the writing plane has opposite signs, on every trial."""
    from handfuse_app.strokes import extract

    def signed_area(trial):
        inertial = shared_data("utd-mhad", f"{trial}_inertial.mat")
        rec = load_utd(inertial, str(inertial).replace("_inertial", "_skeleton"))
        pts = extract(fuse(rec).signals, all_points=True).points_m[0]
        x, y = pts[:, 0], pts[:, 1]
        return 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)

    clockwise = [signed_area(f"a9_s{subject}_t{i}") for i in (1, 2, 3, 4)]
    counter = [signed_area(f"a10_s{subject}_t{i}") for i in (1, 2, 3, 4)]
    assert all(a < -0.05 for a in clockwise), clockwise
    assert all(a > 0.05 for a in counter), counter


def test_utd_fast_circle_is_not_taken_for_a_jumping_joint():
    """a10_s1_t1 moves at up to 3 m/s: read at the IMU samples its frames land on rather
    than at their own times, the track and the frames disagreed by over 5 cm between
    neighbours, and the jump rule left 8 frames of the circle out."""
    inertial = shared_data("utd-mhad", "a10_s1_t1_inertial.mat")
    rec = load_utd(inertial, str(inertial).replace("_inertial", "_skeleton"))
    signals = fuse(rec).signals
    assert signals.diagnostics["kinect_jumped_frames"] == 0


def test_utd_timing_assumption_is_checked_by_the_alignment():
    # The IMU at 50 Hz and the frames spread evenly over the same span: the fitted
    # Kinect latency then stays small on every trial.
    lat = []
    for trial in ("a9_s1_t1", "a9_s2_t1", "a11_s1_t1"):
        inertial = shared_data("utd-mhad", f"{trial}_inertial.mat")
        rec = load_utd(inertial, str(inertial).replace("_inertial", "_skeleton"))
        lat.append(fuse(rec).signals.diagnostics["alignment"].latency_s)
    assert max(abs(x) for x in lat) < 0.15, lat


def test_an_offline_run_that_never_aligned_says_so_in_the_live_words():
    # it read "failed: too little motion seen by both sensors; ..." in a line of exit 0
    from handfuse_app.report import summary_line
    from handfuse_app.simulator import simulate_session

    still = fuse(simulate_session(shape="words", seed=0, duration_s=2.5))
    line = summary_line(still)
    assert "no IMU-to-Kinect alignment (the IMU explains 28% of the Kinect's motion, 30% is " \
        "needed: too little motion, or not one wrist and one session): the IMU was not used " \
        "for position" in line and "failed" not in line, line


def test_an_alignment_refused_for_its_score_says_so():
    """A 10-min recording whose fit scored 0.08 read 'too little motion seen by both
    sensors'; here the IMU of one session and the Kinect of another."""
    from dataclasses import replace

    from handfuse_app.report import summary_line
    from handfuse_app.simulator import simulate_session

    words, star = simulate_session(shape="words", seed=0), simulate_session(shape="star", seed=9)
    line = summary_line(fuse(replace(words, kinect=star.kinect)))
    assert "no IMU-to-Kinect alignment (the IMU explains 19% of the Kinect's motion, 30% is " \
        "needed: too little motion, or not one wrist and one session)" in line, line
    from pipelines.stages.axes import Axes

    ratio = Axes(replace(Axes.Settings(), min_energy_ratio=0.7, max_energy_ratio=1.6))
    fit = type("Fit", (), {"score": 0.9, "energy_ratio": 0.05})()
    assert ratio.unusable_reason(fit) == ("the IMU saw 0.05 times as much motion as the "
                                          "Kinect, 0.7-1.6 is needed")
    assert ratio.unusable_reason(None) == "too little motion seen by both sensors"


def test_a_live_run_that_never_aligned_says_the_imu_was_not_used():
    # a still hand: nothing to fit the IMU-to-Kinect rotation from (the summary said
    # "Kinect tracked 100%; pen down 93%" and nothing of the IMU)
    from handfuse_app.report import summary_line
    from handfuse_app.simulator import simulate_session

    rec = simulate_session(shape="words", seed=0, duration_s=2.5)
    result = fuse(rec, pipeline_name="live", mode="live")
    assert result.signals.diagnostics.get("alignment") is None
    assert "no IMU-to-Kinect alignment: the IMU was not used for position" in \
        summary_line(result)
    moving = fuse(simulate_session(shape="words", seed=0), pipeline_name="live", mode="live")
    assert "alignment fit" in summary_line(moving) and "no IMU-to" not in summary_line(moving)


def test_the_summary_names_a_kinect_that_dropped_out(tmp_path):
    # a bridge down for 5.4 s sent no frames at all: "Kinect tracked 100%" said nothing of it
    from dataclasses import replace

    from handfuse_app.report import summary_line
    from handfuse_app.simulator import simulate_session

    rec = simulate_session(shape="words", seed=0)
    assert "no frames in" not in summary_line(fuse(rec))
    k = rec.kinect
    kept = (k.t_s < 6.0) | (k.t_s > 11.4)
    dropped = replace(rec, kinect=replace(k, t_s=k.t_s[kept], pos_m=k.pos_m[kept],
                                          state=k.state[kept]))
    assert "Kinect tracked 100% (no frames in 1 gap of 5.4 s)" in summary_line(fuse(dropped))


def test_a_live_fuse_says_its_pen_share_is_the_causal_rows():
    # 'pen down 91%' for a page whose share is 54%: export said '(91% in the causal rows)'
    from handfuse_app.report import summary_line
    from handfuse_app.simulator import simulate_session

    result = fuse(simulate_session(shape="words", seed=1, duration_s=6.0), pipeline_name="live")
    line = summary_line(result)
    assert re.search(r"; pen down \d+% in the causal rows \(export --mode live gives the "
                     r"page's\)$", line), line


def test_a_stream_covering_less_than_half_of_the_other_is_warned_of():
    """An imu.csv of 0.4 s beside a 12-s kinect.csv (a file cut short, or the wrong pair)
    was fused over its 0.4 s without a word; a session's own pair is not warned of."""
    from dataclasses import replace

    from handfuse_app.inputs import input_warnings
    from handfuse_app.simulator import simulate_session

    rec = simulate_session(shape="words", seed=1)
    assert not [w for w in input_warnings(rec) if "only where both run" in w]
    short = replace(rec, imu=rec.imu.slice(slice(0, 80)))
    said = [w for w in input_warnings(short) if "only where both run" in w]
    assert len(said) == 1 and said[0].startswith(f"{rec.imu.source} spans 0.00-0.40 s"), said
    short_kinect = replace(rec, kinect=rec.kinect.slice(slice(0, 60)))
    assert [w for w in input_warnings(short_kinect) if "only where both run" in w]
