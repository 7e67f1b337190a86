"""`handfuse-capture plot`: the thesis-style comparison figure of a fused recording."""

from __future__ import annotations

HELP = "plot x, y, z over time for IMU-only, Kinect and fused, plus the writing plane"


def add_arguments(parser) -> None:
    from handfuse_app.inputs import add_input_arguments

    add_input_arguments(parser)
    parser.add_argument("--out", type="path", required=True, metavar="fig.png",
                        help="the figure (.png, .svg or .pdf; not overwritten unless --force)")
    parser.add_argument("--title", default=None,
                        help="figure title (default: the recording's name and pipeline)")
    parser.add_argument("--force", action="store_true", help="overwrite --out if it exists")


def occlusion_intervals(kinect) -> list[tuple[float, float]]:
    """(t0_s, t1_s) spans without a usable Kinect frame, as the accuracy report counts them."""
    from handfuse_app.metrics import outage_intervals

    if kinect is None or len(kinect) == 0:
        return []
    return [(float(a), float(b)) for a, b in outage_intervals(kinect)]


def _kinect_shift_s(signals) -> float:
    """How long before its stamps a Kinect frame was taken, as the pipeline found in the
    end (live: the latency fixed last; the live filter placed earlier frames with none)."""
    latency = signals.latency_s
    if signals.kinect is None or latency is None or not latency.size:
        return 0.0
    return float(latency[-1])


def write_comparison(path, result, *, title: str | None = None) -> dict:
    """The comparison figure for a FusionResult (shared with `demo`); returns plot_comparison's
    facts plus the number of occlusions and strokes."""
    import numpy as np

    from handfuse_app import deadreckon, strokes
    from handfuse_app.plotting import plot_comparison
    from handfuse_app.render import clean_strokes
    from handfuse_app.report import pipeline_text

    signals, recording = result.signals, result.recording
    traj = result.trajectory
    kinect = signals.kinect
    # without a Kinect the fused track is the IMU's dead reckoning: one curve, not two
    imu_only = deadreckon.from_signals(signals) if kinect is not None else None
    acc = signals.acc_kinect_mps2
    flat = kinect is not None and (acc is None or not np.any(np.nan_to_num(acc)))
    if flat:  # no alignment: the 'IMU-only' curve was a flat line the summary said was not drawn
        imu_only = None
    if imu_only is not None and len(imu_only) != len(traj):
        # the trajectory is not on the IMU clock (e.g. a Kinect-rate output): resample
        imu_t = signals.imu.t_s
        imu_only = np.column_stack([np.interp(traj.t_s, imu_t, imu_only[:, i], left=np.nan,
                                              right=np.nan) for i in range(3)])
    occlusions = occlusion_intervals(kinect)
    page_pen_share = None
    if signals.causal:  # the plane panel shows the page, as export draws it
        from pipelines.live_page import result_page

        from handfuse_app.report import pen_share

        page_signals = result_page(signals, result.pipeline)
        page = strokes.extract(page_signals)
        page_pen_share = pen_share(page_signals.trajectory)
    else:
        page = strokes.extract(signals)
    truth = recording.truth
    # time since the session's start: a recording's stamps are its host clock's (thousands)
    t0 = float(traj.t_s[0]) if len(traj) else 0.0
    # the Kinect where its frames were taken, as fusion placed them: at their stamps the
    # fused track led them by the latency (120 ms on a UTD-MHAD X) and read as misaligned
    shift_s = _kinect_shift_s(signals)
    kinect_label = "Kinect"
    if shift_s:
        side = "before" if shift_s > 0 else "after"
        kinect_label = f"Kinect (taken {abs(shift_s) * 1000:.0f} ms {side} its stamps)"
    facts = plot_comparison(
        path, t_s=traj.t_s - t0, fused_m=traj.pos_m, imu_only_m=imu_only,
        kinect_t_s=None if kinect is None else kinect.t_s - shift_s - t0,
        kinect_m=None if kinect is None else kinect.pos_m, kinect_label=kinect_label,
        occlusions_s=[(a - shift_s - t0, b - shift_s - t0) for a, b in occlusions],
        plane_strokes_m=page.points_m,
        truth_t_s=None if truth is None else truth.t_s - t0,
        truth_m=None if truth is None else truth.pos_m,
        title=title if title is not None else f"{recording.name}: {pipeline_text(result)}")
    # live, the IMU-only curve starts where the alignment began (None: from the start)
    drawn = np.flatnonzero(np.all(np.isfinite(imu_only), axis=1)) if imu_only is not None \
        else np.zeros(0, int)
    imu_from_s = float(traj.t_s[drawn[0]] - t0) if signals.causal and drawn.size else None
    return dict(facts, occlusions=None if kinect is None else len(occlusions),
                strokes=len(clean_strokes(page.points_m)), imu_flat=flat,
                imu_from_s=imu_from_s, page_pen_share=page_pen_share)


def figure_text(facts: dict, *, live: bool) -> str:
    """What the figure shows that a reader should know: '3 strokes, 2 Kinect outages;
    IMU-only curve from 1.0 s (where the live alignment began)'."""
    from handfuse_app.report import count

    strokes = count(facts["strokes"], "stroke")
    if facts["occlusions"] is None:
        return strokes + (", no Kinect: live mode gives no positions" if live else
                          ", no Kinect: the fused track is the IMU's dead reckoning")
    text = f"{strokes}, {count(facts['occlusions'], 'Kinect outage')}"
    if facts["imu_flat"]:
        return text + "; no IMU-only curve (no IMU acceleration in the Kinect frame: the " \
                      "pipeline found no IMU-to-Kinect alignment)"
    notes = []
    if facts["imu_from_s"] is not None and facts["imu_from_s"] > 0.05:
        notes.append(f"from {facts['imu_from_s']:.1f} s (where the live alignment began)")
    if facts["imu_clipped"]:
        notes.append("clipped to the axes as it drifts off")
    return text + ("; IMU-only curve " + ", ".join(notes) if notes else "")


def run(args) -> int:
    from pathlib import Path

    from handfuse_app.errors import UsageError
    from handfuse_app.inputs import fuse_from_args
    from handfuse_app.outputs import check_output, input_files
    from handfuse_app.report import summary_line

    out = Path(args.out)
    if out.suffix.lower() not in (".png", ".svg", ".pdf"):
        raise UsageError(f"--out {out}: unknown figure format (use .png, .svg or .pdf)")
    result = fuse_from_args(args, check_outputs=lambda: check_output(
        "--out", out, force=args.force, inputs=input_files(args)))
    facts = write_comparison(out, result, title=args.title)
    shown = figure_text(facts, live=result.signals.causal)
    print(f"wrote {out} ({shown}); {summary_line(result, facts['page_pen_share'])}")
    return 0
