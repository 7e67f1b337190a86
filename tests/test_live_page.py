"""A live page is drawn from the whole causal track so far: smooth ink, the offline
plane and pen rules, and nothing from after its own time."""

import io

import numpy as np
import pytest

from handfuse_app import metrics, strokes
from handfuse_app.inputs import fuse
from handfuse_app.simulator import simulate_session
from pipelines.live import LiveFuser
from pipelines.live_page import pipeline_page, smoothed_positions


@pytest.fixture(scope="module")
def words():
    rec = simulate_session(shape="words", seed=3)
    return rec, fuse(rec, pipeline_name="live", mode="live")


def _pen_on_truth(traj, truth):
    return np.interp(truth.t_s, traj.t_s, traj.pen.astype(float)) > 0.5


def _wiggle_m(pos_m, mask):
    """Mean size of the second difference: the sawtooth of per-frame corrections."""
    d2 = np.linalg.norm(np.diff(pos_m, n=2, axis=0), axis=1)
    return float(np.nanmean(d2[mask[1:-1]]))


def test_page_finds_the_strokes_the_causal_pen_state_misses(words):
    rec, result = words
    page = pipeline_page(result.trajectory, result.pipeline)
    f1_causal = metrics.pen_f1(_pen_on_truth(result.trajectory, rec.truth), rec.truth.pen_down)
    f1_page = metrics.pen_f1(_pen_on_truth(page.trajectory, rec.truth), rec.truth.pen_down)
    assert f1_page >= 0.85 and f1_page > f1_causal + 0.05
    # the causal rows themselves are left as they were
    assert result.trajectory.pen is not None and page.trajectory.pen is not result.trajectory.pen


def test_page_ink_is_smooth_and_unknown_rows_stay_unknown(words):
    _, result = words
    raw = result.trajectory.pos_m
    smooth = smoothed_positions(result.trajectory)
    known = np.all(np.isfinite(raw), axis=1)
    assert not known[0] and np.array_equal(known, np.all(np.isfinite(smooth), axis=1))
    assert _wiggle_m(smooth, known) < 0.2 * _wiggle_m(raw, known)
    # smoothing, not moving: the ink stays on the track (a few mm at most)
    assert np.percentile(np.linalg.norm(smooth[known] - raw[known], axis=1), 95) < 0.006


def test_streamed_page_uses_only_the_past(words):
    """The page the recorder draws mid-session is the page of the track up to then."""
    rec, result = words
    fuser = LiveFuser("live")
    half = int(np.searchsorted(rec.imu.t_s, 10.0))
    fuser.push_kinect(rec.kinect.slice(rec.kinect.t_s <= rec.imu.t_s[half - 1]))
    fuser.push_imu(rec.imu.slice(slice(0, half)))
    mid = fuser.page()
    assert len(mid.trajectory) == half
    cut = result.trajectory
    expected = pipeline_page(type(cut)(cut.t_s[:half], cut.pos_m[:half], cut.quat[:half]),
                             result.pipeline)
    known = np.isfinite(expected.trajectory.pos_m[:, 0])
    assert np.max(np.abs(mid.trajectory.pos_m[known] - expected.trajectory.pos_m[known])) < 1e-4
    assert len(strokes.extract(mid)) >= 3


def test_export_in_live_mode_draws_the_page_view(words, tmp_path):
    from handfuse_app.batch import ExportOptions, export_result
    from handfuse_app.render import PageSpec

    _, result = words
    report = export_result(result, {"svg": str(tmp_path / "p.svg")},
                           ExportOptions(spec=PageSpec()))
    page = strokes.extract(pipeline_page(result.trajectory, result.pipeline))
    causal = strokes.extract(result.signals)
    assert report.n_strokes == len(page) != len(causal)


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
    assert len(drawn) == 2 and (tmp_path / "live.png").stat().st_size > 1000
