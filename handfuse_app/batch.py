"""Exporting fused sessions to pages: one result to its files, or many sessions in parallel.

`export` uses ``export_result`` for a single recording and ``run_batch`` for ``--batch``:
each session is loaded, fused and written in a worker process, a failing session is
reported and the others go on, and the speed-up printed is measured (the start-up plus
the sessions' summed CPU time, against the batch's wall time), never assumed.
"""

from __future__ import annotations

import glob
import os
import time
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Optional

from handfuse_app.errors import EXIT_BAD_INPUT, EXIT_FAILURE, HandfuseError, UsageError, one_line

FORMATS = ("png", "svg", "inkml", "csv", "page_csv")
SUFFIXES = {"png": ".png", "svg": ".svg", "inkml": ".inkml", "csv": ".csv",
            "page_csv": ".page.csv"}
PLANES = ("fit", "x", "y", "z")


@dataclass(frozen=True)
class ExportOptions:
    """Everything but the input and output paths; picklable for worker processes."""

    spec: object  # render.PageSpec
    plane: Optional[str] = None  # None: the pipeline's plane; "fit" or an axis: override
    all_points: bool = False
    pipeline: str = "default"
    mode: Optional[str] = None
    profile: Optional[str] = None
    profiles_dir: Optional[str] = None


@dataclass(frozen=True)
class ExportReport:
    written: tuple  # ((format, path), ...)
    warnings: tuple
    n_strokes: int
    layout: object  # render.Layout of the page outputs, or None with only a CSV
    page_pen_share: Optional[float] = None  # pen-down share of the page's own pen strokes


def choose_plane(signals, plane: Optional[str]):
    """(normal, point) for strokes.extract, or None for the pipeline's own plane."""
    if plane is None:
        return None
    from handfuse_app import strokes

    if plane == "fit":
        from pipelines import planes
        from pipelines.stages.plane import Plane

        # the plane stage's own fit, on the whole track, whatever the pipeline chose
        normal, point, _ = planes.fit_plane(signals.trajectory.pos_m,
                                            inlier_m=Plane.Settings().inlier_m)
        return normal, point
    if plane not in PLANES:
        raise UsageError(f"--plane: must be one of {', '.join(PLANES)}, got {plane!r}")
    return strokes.override_plane(signals, plane)


# A page this far off the writing's own plane shows it edge-on (cos 60 deg: half its size)
_EDGE_ON_DEG = 60.0


def _fixed_plane_axis(pipeline) -> Optional[str]:
    """The Kinect axis a pipeline's plane stage draws on ('y' for the thesis preset's xz
    plane), or None where it fits the writing's own plane (or has no plane stage)."""
    for stage in getattr(pipeline, "stages", ()):
        if stage.stage_name == "plane" and stage.settings.normal in ("x", "y", "z"):
            return stage.settings.normal
    return None


def _edge_on_warning(signals, plane, given: Optional[str], pipeline=None) -> Optional[str]:
    """A warning where the page's plane, --plane x/y/z or a pipeline's fixed axis (the
    thesis preset's xz plane), is far from the plane the writing lies in (the plane stage's
    fit, else a fit to the track): the page then shows the strokes edge-on, squashed into a
    line (the thesis preset drew every UTD-MHAD trial, written in the air facing the
    camera, as a zig-zag seen from above, and its --plane z, face-on, was warned of)."""
    import numpy as np

    from pipelines import planes
    from pipelines.stages.plane import Plane

    fixed = _fixed_plane_axis(pipeline)
    axis = given if given in ("x", "y", "z") else (fixed if given is None else None)
    if axis is None or signals.trajectory is None:
        return None
    if fixed is None:
        writing = signals.plane_normal
    else:  # the pipeline drew on an axis: the plane the default's stage fits to the track
        known = np.all(np.isfinite(signals.trajectory.pos_m), axis=1)
        if np.count_nonzero(known) < 3:
            return None
        # its middle half, as the default preset fits it: a plane through the whole track,
        # approach and retreat too, put two UTD-MHAD trials 59-60 degrees off xz (no
        # warning), whose pages were as edge-on as the 29 others
        fit = Plane(replace(Plane.Settings(), normal="fit", fit_middle_share=0.5))
        writing = fit.run(signals).plane_normal
    if writing is None:
        return None
    angle_deg = float(np.degrees(np.arccos(min(1.0, abs(float(
        np.dot(planes.AXIS_NORMALS[axis], writing)))))))
    if angle_deg < _EDGE_ON_DEG:
        return None
    if given is not None:
        where = f"--plane {given}: the writing lies {angle_deg:.0f} degrees off that plane"
    else:
        where = (f"the {pipeline.name} pipeline draws on the plane normal to the Kinect's "
                 f"{axis} axis: the writing lies {angle_deg:.0f} degrees off it")
    fix = ("without --plane the page is drawn on the writing's own" if fixed is None
           else "--plane fit draws it on the writing's own")
    return f"{where}, so the page shows it edge-on; {fix}"


def export_result(result, outputs: dict, options: ExportOptions) -> ExportReport:
    """Write ``outputs`` ({format: path}) for a FusionResult."""
    from handfuse_app import render, strokes
    from handfuse_app.outputs import write_trajectory_output

    signals = result.signals
    if signals.causal:  # a page is drawn from the whole track, as record --live-page does
        from pipelines.live_page import result_page

        signals = result_page(signals, result.pipeline)
    plane = choose_plane(signals, options.plane)
    page = strokes.extract(signals, plane=plane, all_points=options.all_points)
    written, warnings, layout = [], [], None
    edge_on = _edge_on_warning(signals, plane, options.plane, result.pipeline)
    if edge_on:
        warnings.append(edge_on)
    writers = {"png": render.write_png, "svg": render.write_svg}
    for fmt in FORMATS:
        if fmt not in outputs:
            continue
        path = Path(outputs[fmt])
        if fmt == "csv":
            write_trajectory_output(path, result, command="export")
        elif fmt == "page_csv":  # the track the page is drawn from (live: smoothed)
            write_trajectory_output(path, result, command="export",
                                    trajectory=signals.trajectory, what="page track")
        elif fmt == "inkml":
            layout = render.write_inkml(path, page.points_m, options.spec,
                                        t_s_per_stroke=page.t_s)
        else:
            layout = writers[fmt](path, page.points_m, options.spec, t_s_per_stroke=page.t_s)
        if layout is not None:
            warnings.extend(w for w in layout.warnings if w not in warnings)
        written.append((fmt, str(path)))
    n_strokes = layout.n_strokes if layout is not None else len(page)
    from handfuse_app.report import pen_share

    return ExportReport(tuple(written), tuple(warnings), n_strokes, layout,
                        pen_share(signals.trajectory))


# ------------------------------------------------------------------------------ batch

@dataclass(frozen=True)
class BatchInput:
    name: str
    source: str  # session directory, .xdf or UTD-MHAD *_inertial.mat
    kind: str  # "session" or "utd"
    outputs: dict = field(default_factory=dict)


@dataclass(frozen=True)
class JobResult:
    name: str
    ok: bool
    message: str
    exit_code: int = 0
    wall_s: float = 0.0
    cpu_s: float = 0.0
    warnings: tuple = ()
    calibration: str = ""  # which calibration was applied, as export says it; "" for none
    values: dict = field(default_factory=dict)  # report.summary_values, and the line itself
    skipped: bool = False  # a glob's match that is no session: noted, not a failure


def _is_session_dir(path: Path) -> bool:
    return (path / "imu.csv").exists() or (path / "kinect.csv").exists()


def _classify(path: Path) -> Optional[tuple[str, str]]:
    """(name, kind) of one session input, or None if it is none."""
    lower = path.name.lower()
    if path.is_dir():
        return (path.name, "session") if _is_session_dir(path) else None
    if lower.endswith("_inertial.mat"):
        return path.name[: -len("_inertial.mat")], "utd"
    if lower.endswith((".xdf", ".xdfz")):
        return path.stem, "session"
    return None


def _sessions_below(folder: Path) -> list[Path]:
    """The sessions in a folder and the folders below it (a folder per participant:
    recs/p1/s1.xdf was skipped without a word); a session directory is not looked into."""
    found = []
    for path in sorted(folder.iterdir()):
        if _classify(path):
            found.append(path)
        elif path.is_dir() and not path.is_symlink():  # a link could loop back up
            found.extend(_sessions_below(path))
    return found


def collect_inputs(patterns, *, formats, out_dir) -> tuple[list[BatchInput], list[JobResult]]:
    """Expand directories and globs into sessions; what is not a session becomes a failure,
    or where a glob matched it, a skipped input (exit status 0: "$U/*" over a UTD-MHAD
    folder failed the batch on its Skeleton_joint_order.txt).

    A directory that is not itself a session stands for the sessions in it and below it.
    A UTD-MHAD `_skeleton.mat` stands for its trial (exported once, from the pair).
    """
    found: list[tuple[str, str, str]] = []
    bad: list[JobResult] = []
    seen: set[str] = set()
    for pattern in patterns:
        matches = [Path(p) for p in sorted(glob.glob(pattern))] if glob.has_magic(pattern) \
            else [Path(pattern)]
        if not matches or not matches[0].exists():
            bad.append(JobResult(pattern, False, "no such file or directory", EXIT_BAD_INPUT))
            continue
        globbed = glob.has_magic(pattern)

        def refuse(path: Path, message: str) -> JobResult:
            if globbed:
                return JobResult(str(path), False, message, 0, skipped=True)
            return JobResult(str(path), False, message, EXIT_BAD_INPUT)

        expanded = []
        for path in matches:
            if path.is_dir() and not _is_session_dir(path):
                inside = _sessions_below(path)
                if not inside:
                    bad.append(refuse(path, "directory holds no sessions "
                                      "(imu.csv/kinect.csv, .xdf or *_inertial.mat)"))
                expanded.extend(inside)
            else:
                expanded.append(path)
        for path in expanded:
            if path.name.lower().endswith("_skeleton.mat"):
                partner = path.with_name(path.name[: -len("_skeleton.mat")] + "_inertial.mat")
                if not partner.exists():
                    bad.append(JobResult(str(path), False, "a UTD-MHAD skeleton without its "
                                         f"{partner.name}", EXIT_BAD_INPUT))
                    continue
                path = partner  # either file of a pair stands for the trial
            key = str(path.resolve())
            if key in seen:
                continue
            seen.add(key)
            kind = _classify(path)
            if kind is None:
                bad.append(refuse(path, "not a session (a directory with imu.csv/kinect.csv, "
                                  "an .xdf file or a UTD-MHAD *_inertial.mat)"))
                continue
            found.append((kind[0], str(path), kind[1]))
    inputs = []
    for (_, source, kind), unique in zip(found, _unique_names(found)):
        outputs = {fmt: str(Path(out_dir) / f"{unique}{SUFFIXES[fmt]}") for fmt in formats}
        inputs.append(BatchInput(unique, source, kind, outputs))
    return inputs, bad


def _unique_names(found) -> list[str]:
    """One output name per session: its own name, or where two sessions share one
    (subject1/session1, subject2/session1) the folders above it until they differ
    (subject1-session1), so a name says which recording it came from whatever the order
    of the arguments. Two of one name in one folder (p1/s1.xdf beside a simulated p1/s1/)
    end in their file names instead (p1-s1.xdf, p1-s1): no folder tells them apart, and
    they took every folder up to the root ('tmp-study-p1-s1', 'tmp-study-p1-s1-2').
    Numbered only if even the file names agree."""
    stems = [name for name, _, _ in found]
    paths = [Path(source).resolve() for _, source, _ in found]
    folders = [path.parent.parts[1:] for path in paths]
    names = list(stems)
    depth = [0] * len(found)
    while True:
        counts = Counter(names)
        # the folders above tell a name's sessions apart only where they differ
        apart = {n for n in counts if counts[n] > 1
                 and len({f for f, m in zip(folders, names) if m == n}) > 1}
        grown = False
        for i, name in enumerate(names):
            if name in apart and depth[i] < len(folders[i]):
                depth[i] += 1
                names[i] = f"{folders[i][-depth[i]]}-{name}"
                grown = True
        if not grown:
            break
    counts = Counter(names)
    names = [name[: len(name) - len(stem)] + path.name if counts[name] > 1 else name
             for name, stem, path in zip(names, stems, paths)]
    taken, unique = set(), []
    for name in names:
        label, n = name, 2
        while label in taken:  # the same file twice
            label, n = f"{name}-{n}", n + 1
        taken.add(label)
        unique.append(label)
    return unique


def _load(item: BatchInput):
    if item.kind == "utd":
        from handfuse_app.utd_mhad import load_utd

        skeleton = item.source[: -len("_inertial.mat")] + "_skeleton.mat"
        return load_utd(item.source, skeleton)
    from handfuse_app.inputs import load_recording_path

    return load_recording_path(item.source)


def export_one(item: BatchInput, options: ExportOptions) -> JobResult:
    """Load, fuse and write one session; never raises (the batch goes on)."""
    from handfuse_app.report import count, summary_line, summary_values

    from types import SimpleNamespace

    from handfuse_app.inputs import calibration_from_args, fuse, input_warnings, stage_warnings

    wall0, cpu0 = time.perf_counter(), time.process_time()
    # export's 'calibration: ...' line: a batch of recordings that carry one and sessions
    # that do not fused them differently without a word
    said = []
    try:
        recording = _load(item)
        calibration = calibration_from_args(
            SimpleNamespace(profile=options.profile, profiles_dir=options.profiles_dir),
            recording, say=said.append)
        result = fuse(recording, pipeline_name=options.pipeline, mode=options.mode,
                      calibration=calibration)
        report = export_result(result, item.outputs, options)
        names = ", ".join(Path(p).name for _, p in report.written)
        message = f"{count(report.n_strokes, 'stroke')} -> {names}"
        ok, code = True, 0
        values = {**summary_values(result, report.page_pen_share), "strokes": report.n_strokes,
                  "summary": summary_line(result, report.page_pen_share)}
        # what export says of its input too: a page drawn from IMU dead reckoning alone
        # (no Kinect track) or from a gyroscope in rad/s was exported without a word
        warnings = [*input_warnings(recording, live=result.signals.causal),
                    *stage_warnings(result), *report.warnings]
    except HandfuseError as exc:
        ok, message, code, warnings, values = False, one_line(exc), exc.exit_code, (), {}
    except Exception as exc:  # noqa: BLE001 - one broken session must not stop the batch
        ok, message, code, warnings, values = False, f"{type(exc).__name__}: {one_line(exc)}", \
            EXIT_FAILURE, (), {}
    return JobResult(item.name, ok, message, code, time.perf_counter() - wall0,
                     time.process_time() - cpu0, tuple(warnings), "".join(said) if ok else "",
                     values)


def _preload(options: ExportOptions, *, warm_up: bool) -> None:
    """Import what every job needs once, before the workers fork.

    With ``warm_up`` a short simulated session is fused and laid out too, so that the numba
    kernels are loaded here and inherited, not loaded again by every worker (which would
    also make the summed session CPU time overstate what one process needs).
    """
    import cv2  # noqa: F401
    import scipy.io  # noqa: F401

    from handfuse_app import inputs, render, strokes, utd_mhad  # noqa: F401
    from pipelines.engine import load_pipeline

    load_pipeline(options.pipeline)
    if not warm_up:
        return
    try:
        from handfuse_app.simulator import simulate_session

        warm = simulate_session(shape="triangle", seed=0, duration_s=3.0, static_start_s=1.0)
        result = inputs.fuse(warm, pipeline_name=options.pipeline, mode=options.mode)
        render.layout(strokes.extract(result.signals).points_m, options.spec)
    except Exception:  # noqa: BLE001 - only a warm-up: the real sessions report real errors
        pass


@dataclass(frozen=True)
class BatchSummary:
    results: tuple
    wall_s: float  # the whole batch, imports included
    jobs: int
    preload_s: float = 0.0  # start-up before the first session (one process pays it too)

    @property
    def failed(self) -> list:
        return [r for r in self.results if not r.ok]

    @property
    def exit_code(self) -> int:
        codes = {r.exit_code for r in self.failed}
        if EXIT_BAD_INPUT in codes:
            return EXIT_BAD_INPUT
        return EXIT_FAILURE if codes else 0

    @property
    def summed_wall_s(self) -> float:
        return sum(r.wall_s for r in self.results)

    @property
    def summed_cpu_s(self) -> float:
        return sum(r.cpu_s for r in self.results)

    @property
    def one_process_s(self) -> float:
        """What one process would have needed: the start-up plus the sessions' CPU time.

        The sessions are compute-bound, so their CPU time is what they cost. Their summed
        wall time would overstate it: a worker waiting for a core (for its sibling or for
        anything else on the machine) still counts wall time.
        """
        return self.preload_s + self.summed_cpu_s

    def speed_up(self) -> float:
        """one_process_s over the batch's wall time (both measured in this run)."""
        return self.one_process_s / self.wall_s if self.wall_s > 0 else float("nan")


def run_batch(inputs: list[BatchInput], options: ExportOptions, *, jobs: int,
              on_result=None) -> BatchSummary:
    """Export every input; ``on_result(JobResult)`` is called as each one finishes."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    workers = max(1, min(jobs, len(inputs)))
    wall0 = time.perf_counter()
    _preload(options, warm_up=workers > 1)
    preload_s = time.perf_counter() - wall0
    results = []
    if workers == 1:
        for item in inputs:
            results.append(export_one(item, options))
            if on_result:
                on_result(results[-1])
    else:
        # fork: the workers inherit the imports above instead of paying for them again
        context = multiprocessing.get_context("fork" if os.name == "posix" else "spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
            futures = [pool.submit(export_one, item, options) for item in inputs]
            for future in as_completed(futures):
                results.append(future.result())
                if on_result:
                    on_result(results[-1])
    order = {item.name: i for i, item in enumerate(inputs)}
    results.sort(key=lambda r: order.get(r.name, len(order)))
    return BatchSummary(tuple(results), time.perf_counter() - wall0, workers, preload_s)


# One row per input; lengths and times carry their units, shares are 0-1; a blank cell is
# what the summary line does not give (no alignment, no Kinect, a failed session)
SUMMARY_COLUMNS = ("name", "source", "status", "exit_code", "error", "strokes", "outputs",
                   "truth", "pipeline", "pipeline_file", "mode", "calibration",
                   "kinect_latency_ms", "latency_assumed", "alignment_fit",
                   "kinect_tracked_share", "pen_down_share", "warnings", "wall_s", "cpu_s",
                   "summary")


def summary_rows(inputs: list[BatchInput], results, bad, *, pipeline, mode: str) -> list[dict]:
    """The rows of export --batch --summary: the inputs that were no session first (as
    they are reported), then the sessions in the order of their outputs; each names the
    batch's pipeline, failed or not, so two runs' tables can be joined. The truth is a
    simulated session's directory, as `evaluate` takes it (its truth.csv alone gives no
    Kinect baselines)."""
    from handfuse_app.report import pipeline_file

    items = {item.name: item for item in inputs}
    run = {"pipeline": pipeline.name, "pipeline_file": pipeline_file(pipeline), "mode": mode}
    rows = []
    for result in (*bad, *results):
        item = items.get(result.name)
        source = item.source if item is not None else result.name
        truth = Path(source) / "truth.csv"
        row = {"name": result.name if item is not None else "", "source": source,
               "status": "ok" if result.ok else "skipped" if result.skipped else "failed",
               "exit_code": result.exit_code,
               "error": "" if result.ok else result.message,
               "outputs": ";".join(item.outputs.values()) if item and result.ok else "",
               "truth": source if truth.is_file() else "",
               "calibration": result.calibration.removeprefix("calibration: "),
               "warnings": " | ".join(result.warnings),
               "wall_s": f"{result.wall_s:.2f}" if item else "",
               "cpu_s": f"{result.cpu_s:.2f}" if item else "", **run, **result.values}
        rows.append({key: _cell(row.get(key)) for key in SUMMARY_COLUMNS})
    return rows


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):  # before int: True is an int
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def write_summary_csv(path, rows: list[dict]) -> None:
    """The table, plain CSV (no comment lines: pandas.read_csv reads it as it is)."""
    import csv

    from handfuse_app.outputs import replace_safely, write_error

    def write(target) -> None:
        with open(target, "w", newline="", encoding="utf-8") as f:
            writer = csv.DictWriter(f, fieldnames=SUMMARY_COLUMNS)
            writer.writeheader()
            writer.writerows(rows)

    try:
        replace_safely(path, write)
    except OSError as exc:
        raise write_error(path, "summary CSV", exc) from exc
