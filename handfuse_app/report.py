"""Short human-readable summaries of a fusion run."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def summary_line(result, page_pen_share=None) -> str:
    """One line on a fusion run. page_pen_share: the pen-down share of the page drawn from
    a live run (its own strokes, pipelines.live_page), told apart from the causal rows'."""
    s = result.signals
    parts = [pipeline_text(result)]
    fit = s.diagnostics.get("alignment")
    if isinstance(fit, str):
        parts.append(fit)
    elif fit is not None:
        parts.append(f"{_latency_text(s, fit)}, alignment fit {fit.score:.2f}")
    elif "alignment_blocks" in s.diagnostics:  # live: no block found a usable fit
        parts.append("no IMU-to-Kinect alignment: the IMU was not used for position")
    learnt = s.diagnostics.get("gyro_bias_learnt_dps")
    if s.gyro_bias_unknown_from is not None and s.quat is not None:
        # worth knowing: a second of stillness before writing gives a better live track
        why = s.diagnostics.get("gyro_bias_unknown") or "no still start"
        parts.append(f"{why}: gyro bias learnt while moving "
                     f"({np.linalg.norm(learnt):.1f} deg/s)" if learnt is not None else
                     f"{why}: gyro bias not corrected (madgwick: gyro_bias_gain_rad_per_s2 0)")
    if s.kinect is not None:
        parts.append(f"Kinect tracked {tracked_share(s.kinect):.0%}" +
                     _frame_gaps_text(s.kinect.t_s) +
                     _uncovered_ends_text(s))
    jumped = s.diagnostics.get("kinect_jumped_frames")
    if jumped:
        parts.append(f"{count(jumped, 'Kinect frame')} left out where the joint jumped away "
                     "and back")
    traj = s.trajectory
    if traj is not None and traj.pen is not None:
        if s.causal and page_pen_share is not None:
            parts.append(f"pen down {page_pen_share:.0%} on the page "
                         f"({np.mean(traj.pen):.0%} in the causal rows)")
        elif s.causal:  # fuse writes the causal rows: their share is not the page's
            parts.append(f"pen down {np.mean(traj.pen):.0%} in the causal rows (export "
                         "--mode live gives the page's)")
        else:
            parts.append(f"pen down {np.mean(traj.pen):.0%}")
    return "; ".join(parts)


def summary_values(result, page_pen_share=None) -> dict:
    """summary_line's numbers, for a table of sessions (export --batch --summary): None
    where the line has none (no alignment, no Kinect, no pen state, live with no latency
    applied). The latency is the Kinect's as the line gives it, live too."""
    s = result.signals
    fit = s.diagnostics.get("alignment")
    latency_ms = assumed = score = None
    if fit is not None and not isinstance(fit, str):
        score = float(fit.score)
        if s.causal and s.latency_s is not None and s.latency_s.size:
            applied_s, shift_s = _live_latency_s(s)
            latency_ms = (applied_s + shift_s) * 1000 if applied_s else None
        else:
            latency_ms = float(s.diagnostics.get("latency_s", fit.latency_s)) * 1000
        assumed = bool(s.diagnostics.get("latency_assumed"))
    tracked = None if s.kinect is None else tracked_share(s.kinect)
    pen = page_pen_share if s.causal and page_pen_share is not None else \
        pen_share(s.trajectory)
    return {"pipeline": result.pipeline.name, "pipeline_file": pipeline_file(result.pipeline),
            "mode": s.mode, "kinect_latency_ms": latency_ms, "latency_assumed": assumed,
            "alignment_fit": score, "kinect_tracked_share": tracked, "pen_down_share": pen}


def tracked_share(kinect) -> float:
    """The share of a Kinect stream's frames that tracked the joint (0 for no frame)."""
    return float(np.mean(kinect.tracked)) if len(kinect) else 0.0


def pipeline_file(pipeline) -> str | None:
    """The file name of a user's pipeline (None for a preset): a copy of default.yaml also
    calls itself 'default'."""
    from pipelines.engine import PRESET_DIR

    preset = Path(pipeline.source).resolve().parent == PRESET_DIR
    return None if preset else Path(pipeline.source).name


def pipeline_text(result) -> str:
    """'pipeline default (offline)'; a user's file is named as well, 'pipeline default
    (mine.yaml, offline)'."""
    return pipeline_label(result.pipeline, result.signals.mode)


def pipeline_label(pipeline, mode: str) -> str:
    """pipeline_text before a run: of the pipeline and the mode it will run in."""
    name = pipeline_file(pipeline)
    where = "" if name is None else f"{name}, "
    return f"pipeline {pipeline.name} ({where}{mode})"


# frames further apart than this are a gap (a bridge that dropped out), which the share of
# tracked frames does not show: a 5.4-s drop read "Kinect tracked 100%"
_FRAME_GAP_S = 0.5


def _frame_gaps_text(t_s: np.ndarray) -> str:
    """' (no frames in 1 gap of 5.4 s)' (gaps_text), or ''."""
    gaps_s = np.diff(t_s)
    gaps_s = gaps_s[gaps_s > _FRAME_GAP_S]
    return f" (no frames in {gaps_text(gaps_s)})" if gaps_s.size else ""


def gaps_text(gaps_s) -> str:
    """'1 gap of 5.3 s', '2 gaps: 5.3 s, 1.2 s', '7 gaps, the longest 5.3 s, 2.1 s, 1.0 s'
    (the longest first) for a non-empty list of gaps in seconds."""
    longest = ", ".join(f"{seconds_text(g)} s" for g in sorted(gaps_s, reverse=True)[:3])
    if len(gaps_s) == 1:
        return f"1 gap of {longest}"
    return f"{len(gaps_s)} gaps{':' if len(gaps_s) <= 3 else ', the longest'} {longest}"


def seconds_text(seconds: float) -> str:
    """A length of recording: hundredths below a second (a short one is not '0.0 s')."""
    return f"{seconds:.2f}" if seconds < 1 else f"{seconds:.1f}"


# the devices of a recording start and stop within about this much of each other
_ENDS_TOLERANCE_S = 1.0


def _uncovered_ends_text(s) -> str:
    """', no Kinect frame in the first 4.0 s and the last 3.9 s of the IMU recording' (the
    Kinect joined late or left early: the track there is the IMU's, then held), or ''."""
    if s.imu is None or len(s.imu) < 2 or s.kinect is None:
        return ""
    seen = s.kinect.t_s[s.kinect.tracked & np.all(np.isfinite(s.kinect.pos_m), axis=1)]
    if seen.size == 0:
        return ""
    ends = []
    for what, gap_s in (("first", seen[0] - s.imu.t_s[0]), ("last", s.imu.t_s[-1] - seen[-1])):
        if gap_s > _ENDS_TOLERANCE_S:
            ends.append(f"the {what} {gap_s:.1f} s")
    return f", no Kinect frame in {' and '.join(ends)} of the IMU recording" if ends else ""


def _latency_text(s, fit) -> str:
    """'Kinect latency 46 ms' and how it was found (assumed; or, live, what the filter works
    with)."""
    if s.causal and s.latency_s is not None and s.latency_s.size:
        return _live_latency_text(s)
    latency_s = s.diagnostics.get("latency_s", fit.latency_s)  # the latency stage's, if any
    note = " (assumed: the motion does not show it)" \
        if s.diagnostics.get("latency_assumed") else ""
    if "latency_s" not in s.diagnostics and not fit.latency_found:
        # no latency stage to assume one: what the fit left (0 ms) read as measured
        note = " (the motion does not show it: none applied)"
    elif latency_s == fit.latency_s and fit.latency_found and _edge_note(fit):
        note = f" ({_edge_note(fit)})"
    return f"Kinect latency {latency_s * 1000:.0f} ms{note}"


def _edge_note(fit) -> str:
    """A latency at the end of the range the alignment fit tries read as measured (-50 ms
    on two UTD-MHAD trials: the Kinect ahead of the IMU)."""
    if not getattr(fit, "latency_edge", 0):
        return ""
    end = "lowest" if fit.latency_edge < 0 else "highest"
    return f"the {end} the fit tries: not pinned down"


def _live_latency_text(s) -> str:
    """Live: the latency the filter applied (fixed once two fits agreed on one; the last
    fit's own, shown before, could differ or be none), and as the Kinect's own delay: the
    fits compare the low-passed streams, so theirs is the Kinect's less the IMU's filter
    delay (plus the Kinect's)."""
    applied_s, shift_s = _live_latency_s(s)
    if not applied_s:  # it read "0 ms", as if measured
        return "Kinect latency none applied (the live fits did not agree on one)"
    fit = s.diagnostics.get("alignment")
    note = _edge_note(fit) if fit is not None and applied_s == fit.latency_s else ""
    if abs(shift_s) < 0.0005:
        return f"Kinect latency {applied_s * 1000:.0f} ms" + (f" ({note})" if note else "")
    side = "behind" if applied_s >= 0 else "ahead of"
    return (f"Kinect latency {(applied_s + shift_s) * 1000:.0f} ms ({abs(applied_s) * 1000:.0f} "
            f"ms {side} the IMU as the live filter low-passes it" +
            (f"; {note})" if note else ")"))


def _live_latency_s(s) -> tuple[float, float]:
    """(the latency the live filter applied, what to add for the Kinect's own delay: the
    IMU's low-pass delay less the Kinect's)."""
    delays = s.diagnostics.get("filter_delay_s")
    return float(s.latency_s[-1]), delays["imu"] - delays["kinect"] if delays else 0.0


def pen_share(trajectory):
    """The share of a trajectory's samples with the pen down; None without a pen state."""
    pen = None if trajectory is None else trajectory.pen
    return float(np.mean(pen)) if pen is not None and len(pen) else None


def count(n: int, noun: str) -> str:
    """'1 stroke', '3 strokes'."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"
