"""Accuracy suite: fused error next to the baselines (Kinect alone held, Kinect by cubic
interpolation, the thesis preset), per case and as medians, all measured in this run."""

from __future__ import annotations

import numpy as np

# ten seeds per case: medians over five moved by up to a third between seed sets
SEEDS = tuple(range(10))
# the 1-s outages, three per session, over ninety: the error inside a few outages swings
# with how each one falls in the writing; the live median over seeds 0-29, 30-59 and
# 60-89 came out at 0.51, 0.77 and 0.65 x hold with one version of the code
OUTAGE_SEEDS = tuple(range(90))


def _rmse_cm(est, truth, mask):
    err = np.linalg.norm(est - truth, axis=1)[mask]
    err = err[np.isfinite(err)]
    return float(np.sqrt(np.mean(err ** 2)) * 100) if err.size else float("nan")


def _track_rmse_cm(traj, truth, mask, shift_s: float = 0.0):
    """_rmse_cm of a trajectory (read shift_s on) against the truth on mask."""
    return _rmse_cm(_on(truth.t_s + shift_s, traj.t_s, traj.pos_m), truth.pos_m, mask)


def _on(t_to, t_from, values):
    return np.column_stack([np.interp(t_to, t_from, values[:, i]) for i in range(3)])


def _wizard_calibration(rec):
    """What the nine-pose wizard gives for the board a simulated session was recorded
    with: Frosio's fit to a simulated nine-pose session of the same accelerometer errors.
    Its gyro bias is left unset (it drifts from day to day): fusion takes it from the
    recording's still start, as it does without a profile."""
    from handfuse_app.calibration import simulate as nine_pose
    from handfuse_app.calibration.fit import fit_accelerometer
    from handfuse_app.calibration.offline import poses_from_recording
    from profiles.calibration import ImuCalibration

    acc, gyro = rec.meta["calibration"]["accelerometer"], rec.meta["calibration"]["gyroscope"]
    board = nine_pose.SensorErrors(
        offset_g=np.asarray(acc["offset_g"]), scale=np.asarray(acc["scale"]),
        gyro_bias_dps=np.asarray(gyro["bias_dps"]), acc_noise_g=acc["noise_g"],
        gyro_noise_dps=gyro["noise_dps"])
    imu = nine_pose.simulate_session(errors=board, ups=nine_pose.nine_pose_ups(extra=0),
                                     seed=rec.meta["seed"], hold_s=4.0)
    poses = poses_from_recording(imu).captures
    fit = fit_accelerometer(np.array([p.acc_mean_g for p in poses]))
    return ImuCalibration(fit.offset_g, fit.scale, np.zeros(3))


def _simulated_case(shape: str, outages: int, seed: int, drift_m: float = 0.01,
                    static_start_s: float = 2.0, outage_len_s: float = 1.0,
                    true_acc: bool = False, lost_end_s: float = 0.0,
                    gap_s: float = 0.0, calibrated: bool = False) -> dict:
    from handfuse_app import metrics
    from handfuse_app.inputs import fuse
    from handfuse_app.simulation.sensors import systematic_error_m
    from handfuse_app.simulator import simulate_session
    from pipelines.live_page import result_page
    from pipelines.signals import Signals

    duration_s, gap = (30.0 if outages else None), ()
    if gap_s:  # writing goes on for as long again after the gap
        duration_s, gap = 2 * _GAP_START_S + gap_s, [(_GAP_START_S, _GAP_START_S + gap_s)]
    rec = simulate_session(shape=shape, seed=seed, n_random_outages=outages,
                           duration_s=duration_s, kinect_drift_m=drift_m,
                           static_start_s=static_start_s, outage_len_s=outage_len_s,
                           outages_s=gap)
    truth = rec.truth
    mask = truth.pen_down.copy()
    if outages or gap_s:
        mask = metrics.in_intervals(truth.t_s, metrics.outage_intervals(rec.kinect))
    if lost_end_s > 0:  # the Kinect lost for good: no frame after the outage anchors it
        rec = _without_kinect_after(rec, truth.t_s[-1] - lost_end_s)
        mask = truth.t_s > truth.t_s[-1] - lost_end_s
    row = {"hold": _rmse_cm(metrics.kinect_hold(rec.kinect, truth.t_s), truth.pos_m, mask),
           "cubic": _rmse_cm(metrics.kinect_cubic(rec.kinect, truth.t_s), truth.pos_m, mask)}
    if not lost_end_s:  # in a loss the Kinect's own error no longer bounds anything
        # what an estimate exact but for the Kinect's systematic error would show: the IMU
        # cannot see an error this slow; the paper's flatness shows its part along the
        # plane's normal (the flatten stage), not its part within the plane
        floor = systematic_error_m(rec.meta["kinect_drift_sines"], truth.t_s)
        row["floor"] = _rmse_cm(floor, np.zeros_like(floor), mask)
        normal = truth.plane_normal
        in_plane = floor - np.outer(floor @ normal, normal)
        row["in plane"] = _rmse_cm(in_plane, np.zeros_like(floor), mask)
    for label, pipeline, mode in (("thesis", "thesis", "offline"), ("offline", "default", "offline"),
                                  ("live", "live", "live")):
        result = fuse(rec, pipeline_name=pipeline, mode=mode)
        traj = result.trajectory
        row[label] = _track_rmse_cm(traj, truth, mask)
        # what the IMU-only limits are for: the same without the limit
        limit = None
        if label == "live" and outage_len_s > 1.0:
            limit = "live_imu_only_max_s"
        elif label == "offline" and lost_end_s:
            limit = "end_imu_only_max_s"
        elif label == "offline" and gap_s:
            limit = "gap_imu_only_max_s"
        if limit:
            never = _never_held(pipeline, limit).run(
                Signals(rec.imu, rec.kinect, mode=mode)).trajectory
            row["unheld"] = _track_rmse_cm(never, truth, mask)
        if true_acc and label == "live":  # how far the live track lags the wrist
            row["+20ms"] = _track_rmse_cm(traj, truth, mask, _LIVE_LAG_PROBE_S)
        if true_acc and label == "live":  # what better IMU processing could reach live
            perfect = _live_with_true_acceleration(rec)
            row["true acc"] = _track_rmse_cm(perfect, truth, mask)
        if calibrated and label in ("offline", "live"):  # a user who ran the wizard
            with_profile = fuse(rec, pipeline_name=pipeline, mode=mode,
                                calibration=_wizard_calibration(rec))
            row["off cal" if label == "offline" else "live cal"] = _track_rmse_cm(
                with_profile.trajectory, truth, mask)
        if shape == "words" and not (outages or lost_end_s or gap_s) and label != "thesis":
            if label == "live":  # what a live page shows (the causal rows: pen_f1_rows)
                row["pen_f1_live_rows"] = _pen_f1(traj, truth)
                traj = result_page(result.signals, result.pipeline).trajectory
            row[f"pen_f1_{label}"] = _pen_f1(traj, truth)
    return row


# one long Kinect gap starts this far into the session (the writing is under way)
_GAP_START_S = 8.0


def _long_gaps(lengths_s=(10.0, 12.0, 20.0)) -> None:
    """Offline inside one long Kinect gap: the smoother on the IMU alone (unheld) against
    the track bridged past gap_imu_only_max_s, both against holding the last frame."""
    print("\nSimulated words with one long Kinect gap, samples inside the gap (median RMSE cm "
          f"over seeds {SEEDS[0]}-{SEEDS[-1]}; ratios against 'hold'; offline bridges gaps "
          "longer than gap_imu_only_max_s, 'unheld' does not)")
    for gap_s in lengths_s:
        rows = [_simulated_case("words", 0, s, gap_s=gap_s) for s in SEEDS]
        med = {k: float(np.median([r[k] for r in rows])) for k in ("hold", "offline", "unheld")}
        print(f"  {gap_s:4.0f}-s gap: hold {med['hold']:5.2f}, offline {med['offline']:5.2f} "
              f"({med['offline'] / med['hold']:.2f} x), unheld {med['unheld']:5.2f} "
              f"({med['unheld'] / med['hold']:.2f} x)")


def _jumping_joint(lengths_s=(0.5, 1.0, 3.0), jump_m=(0.12, 0.0, 0.06)) -> None:
    """Offline while the Kinect joint jumped 13 cm away and back: the frames between
    left out (kalman: jump_m) against kept, both against holding the last frame."""
    from dataclasses import replace

    from handfuse_app import metrics
    from handfuse_app.inputs import fuse
    from handfuse_app.simulator import simulate_session
    from pipelines.signals import Signals

    kept = _preset_with("default", "jump_m", 0.0)
    print("\nSimulated words with the Kinect joint jumped 13 cm away and back, samples while "
          f"it was away (median RMSE cm over seeds {SEEDS[0]}-{SEEDS[-1]}; ratios against "
          "'hold'; 'kept': the jumped frames not left out)")
    for length_s in lengths_s:
        rows = []
        for seed in SEEDS:
            rec = simulate_session(shape="words", seed=seed)
            k, truth = rec.kinect, rec.truth
            away = (k.t_s > _GAP_START_S) & (k.t_s < _GAP_START_S + length_s)
            rec = replace(rec, kinect=replace(k, pos_m=k.pos_m + np.outer(away, jump_m)))
            mask = (truth.t_s > _GAP_START_S) & (truth.t_s < _GAP_START_S + length_s)
            row = [_rmse_cm(metrics.kinect_hold(rec.kinect, truth.t_s), truth.pos_m, mask)]
            for traj in (fuse(rec).trajectory,
                         kept.run(Signals(rec.imu, rec.kinect, mode="offline")).trajectory):
                row.append(_track_rmse_cm(traj, truth, mask))
            rows.append(row)
        hold, offline, kept_cm = np.median(np.array(rows), axis=0)
        print(f"  away {length_s:3.1f} s: hold {hold:5.2f}, offline {offline:5.2f} "
              f"({offline / hold:.2f} x), kept {kept_cm:5.2f} ({kept_cm / hold:.2f} x)")


def _without_kinect_after(rec, t_s: float):
    """The recording with its Kinect frames stamped after t_s lost (not tracked)."""
    from dataclasses import replace

    from handfuse_app.samples import NOT_TRACKED

    k = rec.kinect
    lost = k.t_s > t_s
    return replace(rec, kinect=replace(k, pos_m=np.where(lost[:, None], np.nan, k.pos_m),
                                       state=np.where(lost, NOT_TRACKED, k.state).astype(k.state.dtype)))


# the live track this much on, scored against the wrist now: lower when the track lags
_LIVE_LAG_PROBE_S = 0.02


def _live_with_true_acceleration(rec):
    """The live pipeline run with the IMU's Kinect-frame acceleration replaced by the
    truth's (the second derivative of the true track) and the latency by the true one,
    from the first sample on: a perfect IMU, perfectly aligned. Returns the trajectory."""
    from dataclasses import replace

    from scipy.signal import savgol_filter

    from pipelines.engine import load_pipeline
    from pipelines.signals import Signals

    truth = rec.truth
    dt_s = float(np.median(np.diff(truth.t_s)))
    acc_true = savgol_filter(truth.pos_m, 9, 3, deriv=2, delta=dt_s, axis=0)
    s = Signals(rec.imu, rec.kinect, mode="live")
    for step in load_pipeline("live").stages:
        s = step.run(s)
        if step.stage_name == "axes":
            acc = _on(s.imu.t_s, truth.t_s, acc_true)
            acc[np.all(acc == 0.0, axis=1)] = 1e-9  # exact zeros would read as not aligned
            # aligned from the first sample, perfectly: nothing before it to replay on the
            # IMU, and no weak fit to hold the track for
            s = replace(s, acc_kinect_mps2=acc,
                        latency_s=np.full(len(s.imu), rec.meta["kinect_latency_s"]),
                        diagnostics=s.with_diagnostics(live_aligned_from=None,
                                                       live_fit_score=np.ones(len(s.imu))))
    return s.trajectory


def _never_held(preset: str, setting: str):
    """The preset with its kalman IMU-only limit setting off (= inf)."""
    return _preset_with(preset, setting, float("inf"))


def _preset_with(preset: str, setting: str, value):
    """The preset with one kalman setting changed."""
    from handfuse_app.yamlfile import load_yaml
    from pipelines.engine import PRESET_DIR, parse_pipeline

    document = load_yaml(PRESET_DIR / f"{preset}.yaml", what="pipeline")
    for step in document["stages"]:
        if "kalman" in step:
            step["kalman"] = dict(step["kalman"], **{setting: value})
    return parse_pipeline(document, f"{preset} preset, {setting} = {value}")


def _pen_f1(traj, truth) -> float:
    from handfuse_app import metrics

    pen = np.interp(truth.t_s, traj.t_s, traj.pen.astype(float)) > 0.5
    return metrics.pen_f1(pen, truth.pen_down)


def _utd_case(inertial) -> dict:
    """Kinect frames removed for 0.4 s at three places; error on the removed frames."""
    from dataclasses import replace

    from handfuse_app import metrics
    from handfuse_app.inputs import fuse
    from handfuse_app.utd_mhad import load_utd

    rec = load_utd(inertial, str(inertial).replace("_inertial", "_skeleton"))
    k = rec.kinect
    span = k.t_s[-1] - k.t_s[0]
    removed = np.zeros(len(k), bool)
    for frac in (0.3, 0.5, 0.7):
        t0 = k.t_s[0] + frac * span
        removed |= (k.t_s >= t0) & (k.t_s < t0 + 0.4)
    state = k.state.copy()
    state[removed] = 0
    pos = k.pos_m.copy()
    pos[removed] = np.nan
    cut = replace(rec, kinect=replace(k, state=state, pos_m=pos))
    truth_t, truth = k.t_s[removed], k.pos_m[removed]
    all_rows = np.ones(truth_t.size, bool)
    row = {"hold": _rmse_cm(metrics.kinect_hold(cut.kinect, truth_t), truth, all_rows),
           "cubic": _rmse_cm(metrics.kinect_cubic(cut.kinect, truth_t), truth, all_rows)}
    for label, pipeline, mode in (("thesis", "thesis", "offline"), ("offline", "default", "offline"),
                                  ("live", "live", "live")):
        result = fuse(cut, pipeline_name=pipeline, mode=mode)
        traj = result.trajectory
        lag = _latency_applied_s(result.signals)
        # the Kinect frame at t shows the wrist at t - latency: compare like with like
        row[label] = _rmse_cm(_on(truth_t - lag, traj.t_s, traj.pos_m), truth, all_rows)
    return row


def _latency_applied_s(signals) -> float:
    """The Kinect latency the pipeline applied (the latency stage's, else the axes')."""
    if "latency_s" in signals.diagnostics:
        return float(signals.diagnostics["latency_s"])
    fit = signals.diagnostics.get("alignment")
    return float(getattr(fit, "latency_s", 0.0) or 0.0)


def _table(title: str, rows: dict, baseline: str) -> None:
    from bench.tables import print_table

    columns = ["hold", "cubic", "thesis", "offline", "live"]
    columns += [c for c in ("unheld", "+20ms", "true acc", "off cal", "live cal")
                if all(c in r for r in rows.values())]
    if any(r.get("floor", 0) > 0 for r in rows.values()):
        columns += ["floor", "in plane"]
    print_table(f"{title} (RMSE cm; ratios against '{baseline}')", rows, columns, baseline)
    for key, what in (("pen_f1_offline", "offline"), ("pen_f1_live", "live page"),
                      ("pen_f1_live_rows", "live, causal rows")):
        f1 = [r[key] for r in rows.values() if key in r]
        if f1:
            print(f"pen-down F1 ({what}), median over cases: {np.median(f1):.2f}")


def _pages(seeds=range(20)) -> None:
    """Per shape, offline and on the live page: whether the pen-up side (the writing
    plane's normal) is found (the wrong side mirrors the page and reads the strokes as pen
    lifts), and the pen strokes as a page shows them (pen-down F1, lifts drawn as lines,
    strokes broken)."""
    from handfuse_app import metrics
    from handfuse_app.inputs import fuse
    from handfuse_app.simulator import simulate_session
    from pipelines.live_page import result_page

    shapes = ("rectangle", "triangle", "star", "words")
    wrong = {"offline": [], "live page": [], "live rows": []}
    strokes = {(shape, view): [] for shape in shapes for view in ("offline", "live page")}
    for shape in shapes:
        for seed in seeds:
            rec = simulate_session(shape=shape, seed=seed)
            up = rec.truth.plane_normal
            offline = fuse(rec).signals
            if offline.plane_normal @ up < 0.95:
                wrong["offline"].append(f"{shape} {seed}")
            live = fuse(rec, pipeline_name="live", mode="live")
            # the causal rows' plane, refitted from past samples: wrong on over 5 % of rows
            if np.mean(live.signals.diagnostics["plane_normals"] @ up < 0) > 0.05:
                wrong["live rows"].append(f"{shape} {seed}")
            page = result_page(live.signals, live.pipeline)
            if page.plane_normal is None or page.plane_normal @ up < 0.95:
                wrong["live page"].append(f"{shape} {seed}")
            for view, traj in (("offline", offline.trajectory), ("live page", page.trajectory)):
                pen = np.interp(rec.truth.t_s, traj.t_s, traj.pen.astype(float)) > 0.5
                strokes[shape, view].append(
                    (metrics.pen_f1(pen, rec.truth.pen_down),
                     *metrics.stroke_errors(pen, rec.truth.pen_down, rec.truth.t_s)))
    total = len(shapes) * len(seeds)
    print(f"\nPen-up side of the writing plane found (the page not mirrored), simulated "
          f"{', '.join(shapes)}, seeds {seeds[0]}-{seeds[-1]}:")
    for label, cases in wrong.items():
        print(f"  {label:10s} {total - len(cases)} of {total}" +
              (f" (wrong: {', '.join(cases)})" if cases else ""))
    print(f"Pen strokes as the page shows them, seeds {seeds[0]}-{seeds[-1]} per shape: "
          "pen-down F1 median (lowest); pen lifts drawn as lines and strokes broken, summed")
    print(f"  {'shape':10s} {'offline':>13s} {'drawn':>6s} {'broken':>6s} "
          f"{'live page':>13s} {'drawn':>6s} {'broken':>6s}")
    for shape in shapes:
        cells = []
        for view in ("offline", "live page"):
            f1, drawn, broken = np.array(strokes[shape, view]).T
            cells.append(f"{np.median(f1):6.3f} ({f1.min():.2f}) {int(drawn.sum()):6d} "
                         f"{int(broken.sum()):6d}")
        print(f"  {shape:10s} {cells[0]} {cells[1]}")


def _bounding_boxes() -> None:
    """The thesis' own measure: the pen-down bounding box of a US-letter rectangle."""
    from handfuse_app import metrics
    from handfuse_app.inputs import fuse
    from handfuse_app.simulator import simulate_session

    print("\nUS-letter rectangle (21.6 x 27.9 cm), bounding-box error per in-plane axis, cm "
          f"(median over seeds {SEEDS[0]}-{SEEDS[-1]}; the thesis reports about 2 cm per axis)")
    # the thesis' own set-up: the sensor's axes lined up with the camera's (its fixed
    # mapping needs that), a 30-s still start, the accelerometer calibrated (its stage 2)
    thesis_setup = {"heading_deg": 0.0, "static_start_s": 30.0}
    for drift_m, setup, label in (
            (0.01, {}, "Kinect with its slow systematic error (1 cm RMS)"),
            (0.0, {}, "the same Kinect without that error (what fusion alone can fix)"),
            (0.01, thesis_setup, "the thesis' set-up (axes lined up, a 30-s still start, "
             "the wizard's calibration), Kinect with its slow error")):
        errors = {"thesis": [], "default": [], "kinect_hold": []}
        for seed in SEEDS:
            rec = simulate_session(shape="rectangle", seed=seed, kinect_drift_m=drift_m,
                                   **setup)
            calibration = _wizard_calibration(rec) if setup else None
            for name in ("thesis", "default"):
                ev = metrics.evaluate(trajectory=fuse(rec, pipeline_name=name,
                                                      calibration=calibration).trajectory,
                                      truth=rec.truth, kinect=rec.kinect)
                errors[name].append(ev["methods"]["fused"]["bbox_error_m"])
            errors["kinect_hold"].append(ev["methods"]["kinect_hold"]["bbox_error_m"])
        print(f"  {label}:")
        for name, values in errors.items():
            med = np.median(np.array(values, dtype=float), axis=0) * 100
            print(f"    {name:12s} {med[0]:5.2f} x {med[1]:5.2f}")


def main() -> None:
    from pathlib import Path

    _bounding_boxes()
    _pages()
    _table("Simulated writing, pen-down samples ('+20ms': the live track 20 ms on, scored "
           "against the wrist now, lower when the track lags; 'true acc': live with a "
           "perfect IMU; 'cal': with the accelerometer calibrated by the nine-pose wizard "
           "on a simulated session of the same board)",
           {f"{shape} seed {s}": _simulated_case(shape, 0, s, true_acc=True, calibrated=True)
            for shape in ("rectangle", "words") for s in SEEDS}, "hold")
    _table("The same without the Kinect's slow systematic error (a floor no IMU removes)",
           {f"{shape} seed {s}": _simulated_case(shape, 0, s, drift_m=0.0)
            for shape in ("rectangle", "words") for s in SEEDS}, "hold")
    _table("Simulated writing with 1-s Kinect outages, samples inside outages ('cal': "
           "the accelerometer calibrated, as above)",
           {f"words seed {s}": _simulated_case("words", 3, s, true_acc=True, calibrated=True)
            for s in OUTAGE_SEEDS}, "hold")
    _table("Simulated writing with 4-s Kinect outages (two per session), samples inside "
           "outages (live follows the IMU alone for 1 s, then holds; 'unheld': without "
           "that limit)",
           {f"words seed {s}": _simulated_case("words", 2, s, outage_len_s=4.0)
            for s in SEEDS}, "hold")
    _table("Simulated words ending in a 5-s Kinect loss, samples in the loss (offline and "
           "live follow the IMU alone for 1 s past the last frame, then hold; 'unheld': "
           "offline without that limit)",
           {f"words seed {s}": _simulated_case("words", 0, s, lost_end_s=5.0)
            for s in SEEDS}, "hold")
    _long_gaps()
    _jumping_joint()
    _table("Simulated words without a still start (the gyro bias is learnt while writing), "
           "pen-down samples",
           {f"words seed {s}": _simulated_case("words", 0, s, static_start_s=0.0)
            for s in SEEDS}, "hold")
    data = Path(__file__).resolve().parents[2] / "shared" / "data" / "utd-mhad"
    trials = sorted(data.glob("a*_inertial.mat"))
    if not trials:
        print(f"\nUTD-MHAD: skipped ({data} is absent)")
        return
    _table("UTD-MHAD, Kinect removed 0.4 s at three places, error on removed frames",
           {p.name.replace("_inertial.mat", ""): _utd_case(p) for p in trials}, "cubic")
