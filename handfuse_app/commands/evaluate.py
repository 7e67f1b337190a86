"""`handfuse-capture evaluate`: accuracy of a trajectory against simulator ground truth."""

from __future__ import annotations

import json
from pathlib import Path

from handfuse_app.errors import UsageError

HELP = "compare a trajectory with ground truth: RMSE and bounding-box error vs Kinect-only"

_LABELS = {"fused": "fused", "kinect_hold": "kinect hold", "kinect_cubic": "kinect cubic"}
_ROWS = (("all", "RMSE all"), ("pen_down", "RMSE pen down"), ("outage", "RMSE in outages"))


def add_arguments(parser) -> None:
    parser.add_argument("trajectory", type="path", metavar="TRAJECTORY",
                        help="a trajectory CSV: fuse --out, export --csv or --page-csv")
    parser.add_argument("truth", type="path", metavar="TRUTH",
                        help="truth.csv, or a simulated session directory (its kinect.csv is "
                             "then used for the baselines)")
    parser.add_argument("--kinect", type="path",
                        metavar="CSV", help="kinect.csv for the Kinect-only baselines")
    parser.add_argument("--json", action="store_true", help="machine-readable output")


def _cm(value) -> str:
    return "-" if value is None else f"{value * 100:.2f}"


def _ratio(value) -> str:
    return "-" if value is None else f"{value:.2f}"


def format_table(result: dict) -> str:
    """The readable report: lengths in cm, ratios fused / baseline."""
    from handfuse_app.report import count

    methods = result["methods"]
    names = [n for n in ("fused", "kinect_hold", "kinect_cubic") if n in methods]
    bases = [n for n in names if n != "fused"]
    boxes = [f"{_cm(methods[n]['extent_m'][0])} x {_cm(methods[n]['extent_m'][1])}"
             for n in names]
    # columns as wide as the widest cell: a drifting track's box (509.04 x 1970.85 cm)
    # ran into the next column
    cells = [_cm(v) for n in names for v in (*methods[n]["rmse_m"].values(),
                                              *methods[n]["bbox_error_m"])]
    cells += [_ratio(v) for b in bases for v in result["ratios"][b].values()]
    width = max(14, 1 + max(len(c) for c in cells + boxes))
    head = f"{'':22}" + "".join(f"{_LABELS[n]:>{width}}" for n in names) + \
        "".join(f"{'fused/' + _LABELS[n].split()[1]:>{width}}" for n in bases)
    kinect = (f"{result['n_outage']} in {count(len(result['outages_s']), 'Kinect outage')}"
              if bases
              else "no Kinect given (--kinect): no baselines, no outages")
    lines = [f"{result['n_samples']} samples, {result['t_start_s']:.2f}-{result['t_end_s']:.2f} s, "
             f"{result['n_pen_down']} pen down, {kinect}", head]
    for key, label in _ROWS:
        lines.append(f"{label + ' (cm)':22}"
                     + "".join(f"{_cm(methods[n]['rmse_m'][key]):>{width}}" for n in names)
                     + "".join(f"{_ratio(result['ratios'][b][key]):>{width}}" for b in bases))
    for axis in range(2):
        lines.append(f"{'box axis ' + str(axis + 1) + ' error (cm)':22}"
                     + "".join(f"{_cm(methods[n]['bbox_error_m'][axis]):>{width}}"
                               for n in names))
    true = result["extent_true_m"]
    lines.append(f"{'box (cm)':22}" + "".join(f"{box:>{width}}" for box in boxes)
                 + f"   true {_cm(true[0])} x {_cm(true[1])}")
    if result["pen_f1"] is not None:
        lines.append(f"pen-down F1: {result['pen_f1']:.3f}")
    return "\n".join(lines)


# a session's own fused track lies within a few centimetres of its truth for most of the
# time (the thesis preset's too: simulated words 1-2 cm on pen-down samples); another
# session's simulated wrist was 5-18 cm away (median)
_OTHER_TRACK_M = 0.04


def _warn_if_other_session(traj_path, trajectory, truth_path, truth) -> None:
    """A trajectory scored against another session's truth gives numbers, not an error:
    say so when the two spans differ in length, or when the track lies mostly far from the
    truth. For a trajectory that notes no truth: one that does was checked against it (and
    a part of its session is scored without a word)."""
    import sys

    import numpy as np

    t_traj_s, t_truth_s = trajectory.t_s, truth.t_s
    span_traj_s, span_truth_s = t_traj_s[-1] - t_traj_s[0], t_truth_s[-1] - t_truth_s[0]
    # both reasons, where both hold: a UTD-MHAD track scored against a simulated truth
    # 187 cm away was told only of the spans
    reasons = []
    if abs(span_traj_s - span_truth_s) > 0.05 * max(span_traj_s, span_truth_s):
        reasons.append(f"spans {span_traj_s:.1f} s, {truth_path} {span_truth_s:.1f} s")
    median_m = _median_distance_m(t_traj_s, trajectory.pos_m,
                                  np.all(np.isfinite(trajectory.pos_m), axis=1), truth)
    if median_m is not None and median_m > _OTHER_TRACK_M:
        reasons.append(f"is {median_m * 100:.0f} cm from {truth_path} (median; a session's "
                       "own fused track is within a few)")
    if reasons:
        without = "" if len(reasons) > 1 or median_m is None or median_m <= _OTHER_TRACK_M \
            else " (or a track without the Kinect)"
        sys.stderr.write(f"warning: {traj_path} {' and '.join(reasons)}: not the same "
                         f"session?{without}\n")


def _median_distance_m(t_s, pos_m, usable, truth):
    """Median distance of the usable rows inside the truth's span from the truth at their
    times; None when there are none."""
    import numpy as np

    from handfuse_app.source_truth import distances_m

    distance_m = distances_m(t_s[usable], pos_m[usable], truth)
    return float(np.median(distance_m)) if distance_m.size else None


# a part of a session (either file cut) shares all of the shorter span; less than half
# of it shared is two recordings that only brush in time
_MIN_SHARED_SPAN = 0.5


def _refuse_other_session(traj_path, t_traj_s, truth_path, truth) -> bool:
    """Refuse what is clearly another session's truth: the two spans barely overlap, or
    the truth the trajectory was fused with (noted in it) is not this one. True when that
    note shows it is this one."""
    from handfuse_app.source_truth import OTHER_SESSION_M, offset_m, read_points

    t_truth_s = truth.t_s
    shared_s = min(t_traj_s[-1], t_truth_s[-1]) - max(t_traj_s[0], t_truth_s[0])
    shorter_s = min(t_traj_s[-1] - t_traj_s[0], t_truth_s[-1] - t_truth_s[0])
    if shared_s < _MIN_SHARED_SPAN * shorter_s:
        raise UsageError(f"TRAJECTORY {traj_path} ({t_traj_s[0]:.2f}-{t_traj_s[-1]:.2f} s) "
                         f"and TRUTH {truth_path} ({t_truth_s[0]:.2f}-{t_truth_s[-1]:.2f} s) "
                         f"share {shared_s:.2f} s, under half of the shorter: not the same "
                         "session")
    points = read_points(traj_path)
    found = offset_m(points, truth) if points is not None else None
    if found is not None and found[0] > OTHER_SESSION_M:
        raise UsageError(f"TRAJECTORY {traj_path}: was fused from another session: TRUTH "
                         f"{truth_path} is {found[0] * 100:.1f} cm from the truth it "
                         f"notes (median of {found[1]} points at the same times)")
    return found is not None


# the median distance of a Kinect's tracked frames from a truth at their times, measured
# on 44 simulated sessions (4 shapes x 3 planes x 3 seeds, and 8 with other lags, outage
# lengths and durations; 1-3 outages each): a session's own Kinect 1.0-2.2 cm at 0-200 ms
# of lag (the default 50: 1.1-1.5), 2.4-3.6 cm at 500 ms; another session's (1892 pairs)
# 24 cm in the median, 36 pairs under 5 cm, all of one shape (the same seed on a desk and
# tilted, or two seeds in one plane; 2.3 cm at the least): near twins no distance tells
# from the session's own
_OTHER_KINECT_M = 0.05


def _refuse_other_kinect(kinect_path, kinect, truth_path, truth) -> None:
    """Baselines from another session's Kinect were scored without complaint: refuse
    a Kinect whose tracked frames lie mostly far from the truth at their times. The
    kinect.csv beside the truth.csv is the session's own: not measured (a simulated lag
    of a second puts it 3-8 cm from its truth)."""
    if kinect_path.resolve().parent == Path(truth_path).resolve().parent:
        return
    # none: scoring found no overlap and said so, or has nothing to compare
    median_m = _median_distance_m(kinect.t_s, kinect.pos_m, kinect.tracked, truth)
    if median_m is not None and median_m > _OTHER_KINECT_M:
        raise UsageError(f"--kinect {kinect_path}: is {median_m * 100:.0f} cm from TRUTH "
                         f"{truth_path} (median of its tracked frames; a session's own is "
                         f"within {_OTHER_KINECT_M * 100:.0f} cm): not the same session")


# the first comment line of what simulate and fuse/export write
_TRUTH_MARK = "# ground truth written by handfuse simulate"
_FUSED_MARK = "# handfuse "


def _first_line(path: Path) -> str:
    try:
        with open(path, encoding="utf-8-sig", errors="replace") as f:  # as the readers
            return f.readline()
    except OSError:
        return ""  # the reader names what is wrong with it


def _refuse_swapped(trajectory_path: Path, truth_path: Path) -> None:
    """A truth file given as the trajectory (or a fused one as the truth) would be scored
    without complaint: the arguments were swapped."""
    if _first_line(trajectory_path).startswith(_TRUTH_MARK):
        raise UsageError(f"TRAJECTORY {trajectory_path}: is a simulated session's ground "
                         "truth (the arguments are TRAJECTORY TRUTH)")
    if _first_line(truth_path).startswith(_FUSED_MARK):
        raise UsageError(f"TRUTH {truth_path}: is a fused trajectory (the arguments are "
                         "TRAJECTORY TRUTH)")
    from handfuse_app.outputs import recording_kind

    # a kinect.csv as the trajectory was scored as if fused: its error in the 'fused' column
    kind = recording_kind(trajectory_path)
    if kind is not None:
        raise UsageError(f"TRAJECTORY {trajectory_path}: holds a recording ({kind}), not a "
                         "trajectory (fuse --out or export --csv writes one)")


def run(args) -> int:
    from handfuse_app.interchange import read_kinect_csv, read_trajectory_csv
    from handfuse_app.metrics import evaluate
    from handfuse_app.simulator import read_truth_csv

    truth_path = Path(args.truth)
    kinect_path = Path(args.kinect) if args.kinect else None
    if truth_path.suffix.lower() in (".xdf", ".xdfz", ".mat"):
        raise UsageError(f"TRUTH {truth_path}: a recording holds no ground truth; give a "
                         "simulated session's directory or its truth.csv")
    if truth_path.is_dir():
        if not (truth_path / "truth.csv").exists():
            raise UsageError(f"TRUTH {truth_path}: the directory has no truth.csv")
        if kinect_path is None and (truth_path / "kinect.csv").exists():
            kinect_path = truth_path / "kinect.csv"
        truth_path = truth_path / "truth.csv"
    _refuse_swapped(Path(args.trajectory), truth_path)
    trajectory = read_trajectory_csv(args.trajectory)
    truth = read_truth_csv(truth_path)
    kinect = read_kinect_csv(kinect_path) if kinect_path is not None else None
    result = evaluate(trajectory=trajectory, truth=truth, kinect=kinect)
    # after the scoring: if it fails, its error is the one line a user gets
    noted = _refuse_other_session(args.trajectory, trajectory.t_s, truth_path, truth)
    if kinect is not None:  # before any warning: a refusal is the one line
        _refuse_other_kinect(kinect_path, kinect, truth_path, truth)
    if not noted:
        _warn_if_other_session(args.trajectory, trajectory, truth_path, truth)
    made = _first_line(Path(args.trajectory))
    fused_by = made[len("# "):].strip() if made.startswith(_FUSED_MARK) else None
    if args.json:
        # what was scored against what, as the table's first line says: a study's results
        # from two pipelines, collected with --json, were alike but for their numbers
        print(json.dumps({"trajectory": str(args.trajectory), "fused_by": fused_by,
                          "truth": str(truth_path),
                          "kinect": None if kinect_path is None else str(kinect_path),
                          **result}, indent=1))
    else:
        if fused_by is not None:  # two pipelines' tables look alike
            print(f"{args.trajectory}: {fused_by}")
        print(format_table(result))
    return 0
