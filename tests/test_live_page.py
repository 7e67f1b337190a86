"""A live page is drawn from the whole causal run so far: the filter's own inputs smoothed
offline, the offline plane and pen rules, and nothing from after its own time."""

import io

import numpy as np
import pytest

from handfuse_app import metrics, strokes
from handfuse_app.inputs import fuse
from handfuse_app.simulator import simulate_session
from pipelines.live import LiveFuser
from pipelines.live_page import result_page


@pytest.fixture(scope="module")
def words():
    rec = simulate_session(shape="words", seed=1, n_random_outages=2)
    return rec, fuse(rec, pipeline_name="live", mode="live")


def _on_truth(traj, truth, values):
    return np.column_stack([np.interp(truth.t_s, traj.t_s, v) for v in np.atleast_2d(values.T)])


def _pen_f1(traj, truth):
    pen = _on_truth(traj, truth, traj.pen.astype(float))[:, 0] > 0.5
    return metrics.pen_f1(pen, truth.pen_down)


def _pen_down_rmse_m(traj, truth):
    err = np.linalg.norm(_on_truth(traj, truth, traj.pos_m) - truth.pos_m, axis=1)
    return float(np.sqrt(np.nanmean(err[truth.pen_down] ** 2)))


def _wiggle_m(pos_m):
    """Mean size of the second difference: the sawtooth of per-frame corrections."""
    return float(np.nanmean(np.linalg.norm(np.diff(pos_m, n=2, axis=0), axis=1)))


def test_page_is_closer_to_the_truth_than_the_causal_rows(words):
    rec, result = words
    page = result_page(result.signals, result.pipeline).trajectory
    rows = result.trajectory
    assert _pen_f1(page, rec.truth) >= 0.9 and _pen_f1(page, rec.truth) > _pen_f1(rows, rec.truth)
    # two outages bend the causal track; the smoothed page bridges them from both sides
    assert _pen_down_rmse_m(page, rec.truth) < 0.85 * _pen_down_rmse_m(rows, rec.truth)
    assert _wiggle_m(page.pos_m) < 0.2 * _wiggle_m(rows.pos_m)
    # unknown before the first Kinect frame; the page places it where it was taken (the
    # latency known now), the rows where it arrived
    known = np.all(np.isfinite(rows.pos_m), axis=1)
    on_page = np.all(np.isfinite(page.pos_m), axis=1)
    first_taken_s = rec.kinect.t_s[0] - result.signals.latency_s[-1]
    assert not known[0] and on_page[known].all()
    assert not on_page[page.t_s < first_taken_s - 0.01].any()
    assert result.trajectory.pen is not page.pen  # the causal rows keep their own pen state


def test_no_ink_on_the_live_page_before_the_hand_starts_writing():
    """The page's track settles at its start while the hand still waits above the paper
    (seed 3 drew a 0.5-s tick there); the waiting hand is pen up."""
    rec = simulate_session(shape="words", seed=3)
    result = fuse(rec, pipeline_name="live", mode="live")
    page = result_page(result.signals, result.pipeline).trajectory
    first_down_s = rec.truth.t_s[np.argmax(rec.truth.pen_down)]
    assert not page.pen[page.t_s < first_down_s - 0.1].any()
    assert page.pen[page.t_s > first_down_s + 0.1].any()


def test_a_recording_stopped_before_the_hand_moved_draws_no_ink():
    """Stopped in the still start (2.2 s): the page's track is the Kinect's alone there (no
    IMU alignment yet), whose jitter read as writing: 75-97 % of it was ink (seeds 0-3).
    The IMU says the hand was still."""
    for seed in range(4):
        rec = simulate_session(shape="words", seed=seed, duration_s=2.2)
        result = fuse(rec, pipeline_name="live", mode="live")
        page = result_page(result.signals, result.pipeline).trajectory
        assert not rec.truth.pen_down.any() and not page.pen.any()


def test_a_short_recording_draws_its_first_strokes_not_the_waiting_hand():
    # 3 s: two seconds of waiting, then the first strokes (page pen-down F1 median over
    # seeds 0-5: 0.33 before, 0.86 now)
    scores = []
    for seed in range(6):
        rec = simulate_session(shape="words", seed=seed, duration_s=3.0)
        result = fuse(rec, pipeline_name="live", mode="live")
        page = result_page(result.signals, result.pipeline).trajectory
        pen = np.interp(rec.truth.t_s, page.t_s, page.pen.astype(float)) > 0.5
        scores.append(metrics.pen_f1(pen, rec.truth.pen_down))
    assert np.median(scores) > 0.7


def test_the_imu_tells_a_still_hand_from_a_moving_one_whatever_its_offset():
    from pipelines.live_page import imu_still

    t = np.arange(0, 4, 0.005)
    rng = np.random.default_rng(0)
    acc = rng.normal(0, 0.04, (t.size, 3)) + [0.3, -0.2, 0.4]  # noise on a board's offset
    moving = (t > 1.0) & (t < 3.0)
    acc[moving, 0] += 1.0 * np.sin(2 * np.pi * 2.0 * t[moving])  # writing
    still = imu_still(t, acc)
    assert still[t < 0.8].all() and still[t > 3.2].all()
    assert not still[(t > 1.2) & (t < 2.8)].any()


def test_the_page_plane_leaves_out_the_approach_and_retreat():
    """The page's plane is fitted to the middle of the session as offline: with the hand's
    approach and retreat in it, the plane of simulated words seed 9 tilted until its
    normal pointed into the desk, the pen lifts read as dips and the page was one stroke
    (pen-down F1 0.82)."""
    rec = simulate_session(shape="words", seed=9)
    result = fuse(rec, pipeline_name="live", mode="live")
    page = result_page(result.signals, result.pipeline)
    assert page.plane_normal @ rec.truth.plane_normal > 0.99  # up, away from the desk
    assert _pen_f1(page.trajectory, rec.truth) > 0.95
    assert len(strokes.extract(page)) >= 5


def test_a_page_drawn_while_the_kinect_is_lost_stops_where_the_imu_alone_would_drift():
    """Mid-outage the smoothed track's end is the IMU alone: drawn, it ran off as a pen
    stroke (60 cm off by 3 s into a 4-s outage). Past the live filter's IMU-only limit
    (1 s after the last frame) the page draws nothing; once the frames are back, the
    smoother bridges the outage from both sides."""
    rec = simulate_session(shape="words", seed=2, outages_s=[(8.0, 12.0)])

    def page_upto(t_end_s):
        part = type(rec)(rec.imu.slice(rec.imu.t_s <= t_end_s),
                         rec.kinect.slice(rec.kinect.t_s <= t_end_s), name="part")
        result = fuse(part, pipeline_name="live", mode="live")
        return result_page(result.signals, result.pipeline).trajectory

    during = page_upto(11.5)
    late = during.t_s > 9.1  # the last frame the filter had is from about 8.0 s
    assert np.all(np.isnan(during.pos_m[late])) and not during.pen[late].any()
    assert np.all(np.isfinite(during.pos_m[(during.t_s > 3.0) & (during.t_s < 8.0)]))
    after = page_upto(16.0)
    assert np.all(np.isfinite(after.pos_m[(after.t_s > 8.0) & (after.t_s < 12.0)]))


def test_streamed_page_uses_only_the_past(words):
    """The page the recorder draws mid-session is the page of the run up to then."""
    rec, _ = words
    half_s = 10.0
    fuser = LiveFuser("live")
    fuser.push_kinect(rec.kinect.slice(rec.kinect.t_s <= half_s))
    fuser.push_imu(rec.imu.slice(rec.imu.t_s <= half_s))
    mid = fuser.page()
    first_half = type(rec)(rec.imu.slice(rec.imu.t_s <= half_s),
                           rec.kinect.slice(rec.kinect.t_s <= half_s), name="first half")
    batch = fuse(first_half, pipeline_name="live", mode="live")
    expected = result_page(batch.signals, batch.pipeline).trajectory
    assert len(mid.trajectory) == len(expected)
    # the newest rows no frame has reached yet are the causal rows in both
    known = np.isfinite(expected.pos_m[:, 0])
    assert np.array_equal(known, np.isfinite(mid.trajectory.pos_m[:, 0]))
    assert np.max(np.abs(mid.trajectory.pos_m[known] - expected.pos_m[known])) < 1e-4
    assert len(strokes.extract(mid)) == 2  # the words written by then (the third starts at 9.9 s)


def test_export_in_live_mode_draws_the_page_view(words, tmp_path):
    from handfuse_app.batch import ExportOptions, export_result
    from handfuse_app.render import PageSpec

    _, result = words
    report = export_result(result, {"svg": str(tmp_path / "p.svg")},
                           ExportOptions(spec=PageSpec()))
    page = strokes.extract(result_page(result.signals, result.pipeline))
    causal = strokes.extract(result.signals)
    assert report.n_strokes == len(page) != len(causal)


def test_live_export_summary_gives_the_pages_pen_share(tmp_path):
    """The summary's pen-down share is the page's own (what was drawn), the causal rows'
    told apart from it."""
    import re

    from conftest import run_cli

    session = tmp_path / "words"
    assert run_cli("simulate", "--shape", "words", "--seed", "3", "--out", session).returncode == 0
    done = run_cli("export", session, "--mode", "live", "--png", tmp_path / "p.png")
    assert done.returncode == 0, done.stderr
    shares = re.search(r"pen down (\d+)% on the page \((\d+)% in the causal rows\)", done.stdout)
    assert shares, done.stdout
    page_share, rows_share = map(int, shares.groups())
    assert page_share != rows_share  # seed 3: 59 % against 71 %


def test_live_page_is_redrawn_less_often_once_drawing_it_is_costly(words, tmp_path,
                                                                    monkeypatch):
    from handfuse_app import recorder
    from handfuse_app.recorder import StatusLine, _LiveView

    rec, _ = words
    view = _LiveView(calibration=None, live_page=str(tmp_path / "live.png"),
                     status=StatusLine(io.StringIO()))
    view.fuser.push_kinect(rec.kinect)
    view.fuser.push_imu(rec.imu)
    drawn = []
    page = view.fuser.page
    view.fuser.page = lambda: drawn.append(1) or page()
    # each drawing costs 0.2 s of the thread's CPU time: 4 s apart keeps it at 5 %
    cpu = iter(np.arange(0.0, 10.0, 0.1))
    monkeypatch.setattr(recorder.time, "thread_time", lambda: next(cpu) * 2)
    for now_s in (0.0, 1.0, 3.9, 4.1):
        view.maybe_render(now_s)
    assert len(drawn) == 2 and view.pages_written == 2
    assert (tmp_path / "live.png").stat().st_size > 1000


def test_live_plot_summary_gives_the_pages_pen_share(tmp_path):
    """plot --mode live draws the page in its plane panel; its summary says so as export's."""
    import re

    from conftest import run_cli

    session = tmp_path / "words"
    assert run_cli("simulate", "--shape", "words", "--seed", "3", "--out", session).returncode == 0
    done = run_cli("plot", session, "--mode", "live", "--out", tmp_path / "p.png")
    assert done.returncode == 0, done.stderr
    assert re.search(r"pen down \d+% on the page \(\d+% in the causal rows\)", done.stdout)


def test_a_short_page_whose_hand_never_seems_to_rest_stays_on_the_desk():
    """Simulated words seed 8, 5 s with a 0.5-s outage: on the live page the Kinect-only
    start jitters so that no resting hand is found, and without one the wall candidate of
    the plane stage won on noise (F1 0.32); a wall is only weighed with half a second of
    rest seen, and the page stays on the desk."""
    rec = simulate_session(shape="words", seed=8, duration_s=5.0, n_random_outages=1,
                           outage_len_s=0.5)
    result = fuse(rec, pipeline_name="live", mode="live")
    page = result_page(result.signals, result.pipeline)
    assert page.plane_normal @ rec.truth.plane_normal > 0.99
    pen = np.interp(rec.truth.t_s, page.trajectory.t_s, page.trajectory.pen.astype(float)) > 0.5
    assert metrics.pen_f1(pen, rec.truth.pen_down) > 0.8


def test_a_hand_drawing_a_straight_line_steadily_is_not_still():
    """It accelerates as little as a still hand: the live page of a simulated triangle,
    its sides drawn at a steady speed, showed 1 % of the drawing."""
    from pipelines.live_page import imu_still

    t = np.arange(0, 4, 0.005)
    acc = np.random.default_rng(1).normal(0, 0.04, (t.size, 3))
    pos = np.zeros((t.size, 3))
    steady = (t > 1.0) & (t < 3.0)
    pos[:, 0] = 0.15 * np.clip(t - 1.0, 0.0, 2.0)  # 15 cm/s from 1 s to 3 s
    assert imu_still(t, acc)[steady].all()  # the IMU alone cannot tell
    still = imu_still(t, acc, pos)
    assert not still[steady].any()
    assert still[t < 0.7].all() and still[t > 3.3].all()
    pos[~steady] = np.nan  # where the track is not known, the IMU's word stands
    assert imu_still(t, acc, pos)[~steady].all()


@pytest.mark.parametrize("shape, seed", [("triangle", 1), ("rectangle", 9), ("star", 9)])
def test_live_pages_of_straight_sided_shapes_show_the_drawing(shape, seed):
    rec = simulate_session(shape=shape, seed=seed)
    result = fuse(rec, pipeline_name="live", mode="live")
    page = result_page(result.signals, result.pipeline)
    assert _pen_f1(page.trajectory, rec.truth) > 0.9


def test_the_page_places_every_frame_with_the_latency_known_now():
    """The live filter placed the frames before its latency was fixed with none; the page
    places them all with the latency known at its time."""
    rec = simulate_session(shape="words", seed=2)
    result = fuse(rec, pipeline_name="live", mode="live")
    s = result.signals
    latency_s = float(s.latency_s[-1])
    assert latency_s > 0.03 and s.latency_s[0] == 0.0  # fixed a few seconds in
    stages = {stage.stage_name: stage for stage in result.pipeline.stages}
    from pipelines.live_page import FilterInputs, placed_now

    pos, var, lead = s.diagnostics["live_measurements"]
    inputs = FilterInputs(s.imu.t_s, s.acc_kinect_mps2, pos, var, lead, kinect=s.kinect,
                          latency_s=latency_s)
    placed = placed_now(inputs, stages["sync"])
    rows = np.flatnonzero(np.isfinite(placed.var_m2[:, 0]))
    taken_s = s.imu.t_s[rows] - placed.lead_s[rows]
    stamps = rec.kinect.t_s[rec.kinect.tracked]
    # every row's frame was taken its stamp less the latency known now
    nearest = stamps[np.searchsorted(stamps, taken_s + latency_s - 1e-9)]
    assert np.allclose(taken_s, nearest - latency_s, atol=1e-9)
    # ... where the filter's own rows before the latency was fixed had none
    early = np.flatnonzero(np.isfinite(var[:, 0]) & (s.latency_s == 0.0))
    assert early.size > 30
    assert placed_now(FilterInputs(s.imu.t_s, s.acc_kinect_mps2, pos, var, lead), stages["sync"]
                      ).var_m2 is var  # without the frames: the filter's own


def test_live_pages_of_fast_air_drawing_follow_the_kinect():
    """UTD-MHAD a8_s1_t3, an X drawn in the air: the latency (about 125 ms) was fixed 2 s
    into the 3.5-s trial, the frames before were placed with none, and the page lost the
    X's second stroke (12-14 cm RMS off the Kinect)."""
    from bench.bench_accuracy import _latency_applied_s, _on
    from handfuse_app.utd_mhad import load_utd
    from tests.conftest import shared_data

    inertial = shared_data("utd-mhad", "a8_s1_t3_inertial.mat")
    rec = load_utd(inertial, str(inertial).replace("_inertial", "_skeleton"))
    result = fuse(rec, pipeline_name="live", mode="live")
    page = result_page(result.signals, result.pipeline).trajectory
    k = rec.kinect
    off_m = np.linalg.norm(_on(k.t_s - _latency_applied_s(result.signals), page.t_s,
                               page.pos_m) - k.pos_m, axis=1)
    assert np.sqrt(np.nanmean(off_m ** 2)) < 0.06
