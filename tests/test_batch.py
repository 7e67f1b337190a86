"""`export --batch`: many sessions in worker processes, failures reported, speed-up measured."""

from __future__ import annotations

import json
import re
import shutil
import xml.etree.ElementTree as ET

import pytest

from conftest import run_cli, shared_data
from handfuse_app.batch import collect_inputs
from pipelines.engine import PRESET_DIR


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    """Two simulated sessions and one broken one."""
    root = tmp_path_factory.mktemp("batch")
    for seed in (1, 2):
        done = run_cli("simulate", "--out", root / f"sim{seed}", "--seed", str(seed),
                       "--shape", "triangle")
        assert done.returncode == 0, done.stderr
    broken = root / "broken"
    broken.mkdir()
    (broken / "imu.csv").write_text("t,ax,ay,az,gx,gy,gz\n0,0,0,1,0,0,0\n0,0,0,1,0,0,0\n")
    return root


def test_batch_reports_a_bad_session_and_exports_the_rest(sessions, tmp_path):
    import cv2

    out = tmp_path / "pages"
    done = run_cli("export", "--batch", sessions / "sim1", sessions / "sim2",
                   sessions / "broken", "--out-dir", out, "--jobs", "2", "--dpi", "50")
    assert done.returncode == 2
    errors = [ln for ln in done.stderr.splitlines() if not ln.startswith("warning: ")]
    assert len(errors) == 1 and "broken" in errors[0] and "imu.csv" in errors[0]
    assert "Traceback" not in done.stderr
    for name in ("sim1", "sim2"):
        image = cv2.imread(str(out / f"{name}.png"))
        assert image is not None and image.shape[:2] in ((550, 425), (425, 550))  # letter, 50 dpi
        ET.parse(out / f"{name}.svg")
    assert sorted(p.name for p in out.iterdir()) == ["sim1.png", "sim1.svg", "sim2.png",
                                                     "sim2.svg"]
    summary = done.stdout.strip().splitlines()[-1]
    assert "3 inputs, 2 exported, 1 failed" in summary
    speed = re.search(r"speed-up (\d+\.\d+)x", summary)
    assert speed and float(speed.group(1)) > 0


def test_a_missing_profile_is_one_line_before_any_work(sessions, tmp_path):
    """Every session would fail the same way: one line, exit 2, no output directory
    (was one identical line per session and an empty directory)."""
    out = tmp_path / "pages"
    done = run_cli("export", "--batch", sessions / "sim1", sessions / "sim2", "--out-dir",
                   out, "--profile", "nobody", "--profiles-dir", tmp_path / "profiles")
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "no profile named 'nobody'" in done.stderr
    assert not out.exists() and done.stdout == ""


def test_batch_of_one_says_one_input(sessions, tmp_path):
    done = run_cli("export", "--batch", sessions / "sim1", "--out-dir", tmp_path / "o",
                   "--formats", "svg")
    assert done.returncode == 0, done.stderr
    assert "batch: 1 input, 1 exported, 0 failed, pipeline default (offline), into " \
        in done.stdout


def test_batch_names_the_pipeline_it_exported_with(sessions, tmp_path):
    # the sessions' lines and the batch's said nothing of it: mine.yaml used, or not?
    mine = tmp_path / "mine.yaml"
    mine.write_text((PRESET_DIR / "live.yaml").read_text())
    done = run_cli("export", "--batch", sessions / "sim1", "--out-dir", tmp_path / "o",
                   "--formats", "csv", "--pipeline", mine)
    assert done.returncode == 0, done.stderr
    assert "batch: 1 input, 1 exported, 0 failed, pipeline live (mine.yaml, live), into " \
        in done.stdout
    assert (tmp_path / "o" / "sim1.csv").read_text().startswith(
        "# handfuse export, pipeline live from mine.yaml, mode live\n")


def test_batch_one_job_has_no_speed_up_and_formats(sessions, tmp_path):
    out = tmp_path / "o"
    done = run_cli("export", "--batch", str(sessions / "sim*"), "--out-dir", out, "--jobs",
                   "1", "--formats", "csv,inkml")
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.iterdir()) == ["sim1.csv", "sim1.inkml", "sim2.csv",
                                                     "sim2.inkml"]
    assert "speed-up" not in done.stdout and "in one process" in done.stdout


def test_batch_never_overwrites_without_force(sessions, tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "sim1.svg").write_text("mine")
    done = run_cli("export", "--batch", sessions / "sim1", "--out-dir", out, "--formats", "svg")
    assert done.returncode == 2 and "sim1.svg" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert (out / "sim1.svg").read_text() == "mine"
    done = run_cli("export", "--batch", sessions / "sim1", "--out-dir", out, "--formats", "svg",
                   "--force")
    assert done.returncode == 0, done.stderr
    assert (out / "sim1.svg").read_text().startswith("<?xml")


@pytest.mark.parametrize("flags, named", [
    (("--png", "x.png"), "--png"),
    ((), "--out-dir"),
    (("--out-dir", "{d}/o", "--jobs", "0"), "--jobs"),
    (("--out-dir", "{d}/o", "--formats", "gif"), "--formats"),
    (("--out-dir", "{d}/o", "--formats", ""), "--formats: give at least one"),
    (("--out-dir", "{d}/o", "--formats", "png,svg,PNG"), "--formats: png is given twice"),
    (("--out-dir", "{d}/o", "--pipeline", "nosuch"), "nosuch"),
])
def test_batch_bad_flags(sessions, tmp_path, flags, named):
    done = run_cli("export", "--batch", sessions / "sim1",
                   *[f.format(d=tmp_path) for f in flags])
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and named in lines[0]
    assert not (tmp_path / "o").exists()


def test_batch_names_a_pipeline_that_makes_no_trajectory_once(sessions, tmp_path):
    # it was one "no 'kalman' stage" line per session, each after its fusion was tried
    mine = tmp_path / "mine.yaml"
    mine.write_text("schema: 1\nstages:\n  - lowpass: {}\n")
    done = run_cli("export", "--batch", sessions / "sim1", sessions / "sim2", "--out-dir",
                   tmp_path / "o", "--pipeline", mine)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"handfuse-capture export: {mine}: stages: no 'kalman' stage, so the pipeline would "
        "produce no trajectory"]
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("pattern", ["", "  "])
def test_batch_refuses_a_blank_pattern(sessions, tmp_path, pattern):
    # run where sessions are: '' was the current directory, and they were exported
    done = run_cli("export", "--batch", sessions / "sim1", pattern, "--out-dir", tmp_path / "o",
                   cwd=sessions)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "--batch" in lines[0] and "blank" in lines[0], done.stderr
    assert not (tmp_path / "o").exists()


def test_batch_nothing_matches(tmp_path):
    done = run_cli("export", "--batch", str(tmp_path / "none*"), "--out-dir", tmp_path / "o")
    assert done.returncode == 2 and "none*" in done.stderr
    assert not (tmp_path / "o").exists()


def test_batch_utd_glob(tmp_path):
    inertial = shared_data("utd-mhad", "a10_s1_t1_inertial.mat")
    src = tmp_path / "utd"
    src.mkdir()
    for trial in ("a10_s1_t1", "a11_s2_t2"):
        for part in ("inertial", "skeleton"):
            shutil.copy(inertial.parent / f"{trial}_{part}.mat", src)
    out = tmp_path / "o"
    # a glob over every .mat: the skeleton files ride along with their inertial partner
    done = run_cli("export", "--batch", str(src / "*.mat"), "--out-dir", out, "--fit",
                   "--formats", "svg", "--jobs", "2")
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.iterdir()) == ["a10_s1_t1.svg", "a11_s2_t2.svg"]
    for svg in out.iterdir():
        assert ET.parse(svg).getroot().findall(".//{http://www.w3.org/2000/svg}path")


def test_collect_inputs_names_and_skips(tmp_path):
    for parent in ("a", "b"):
        session = tmp_path / parent / "session"
        session.mkdir(parents=True)
        (session / "imu.csv").write_text("t,ax,ay,az,gx,gy,gz\n")
    (tmp_path / "t1_inertial.mat").write_bytes(b"")
    (tmp_path / "t1_skeleton.mat").write_bytes(b"")
    (tmp_path / "lonely_skeleton.mat").write_bytes(b"")
    (tmp_path / "notes.txt").write_text("")
    inputs, bad = collect_inputs(
        [str(tmp_path / "a" / "session"), str(tmp_path / "b" / "session"),
         str(tmp_path / "*.mat"), str(tmp_path / "notes.txt")],
        formats=("png",), out_dir=tmp_path / "o")
    # two sessions of one name are told apart by their folders ('session-2' did not say
    # which, and swapped with the order of the arguments)
    assert [i.name for i in inputs] == ["a-session", "b-session", "t1"]
    assert [i.kind for i in inputs] == ["session", "session", "utd"]
    assert inputs[1].outputs == {"png": str(tmp_path / "o" / "b-session.png")}
    assert sorted(b.name for b in bad) == [str(tmp_path / "lonely_skeleton.mat"),
                                           str(tmp_path / "notes.txt")]


def test_a_glob_skips_what_is_no_session_and_names_it(sessions, tmp_path):
    """"$U/*" over a UTD-MHAD folder counted its Skeleton_joint_order.txt as a failed
    session (exit 2, "1 failed"); a glob's match that is no session is now skipped, said
    on one line, and left out of the exit status. Named on its own, it is still refused."""
    folder = tmp_path / "study"
    shutil.copytree(sessions / "sim1", folder / "sim1")
    (folder / "Skeleton_joint_order.txt").write_text("1 head\n")
    (folder / "empty").mkdir()
    out = tmp_path / "pages"
    summary = tmp_path / "table.csv"
    done = run_cli("export", "--batch", f"{folder}/*", "--out-dir", out, "--formats", "csv",
                   "--summary", summary)
    assert done.returncode == 0, done.stderr
    notes = [ln for ln in done.stderr.splitlines() if ln.startswith("skipped ")]
    assert len(notes) == 2 and any("Skeleton_joint_order.txt: not a session" in ln
                                   for ln in notes), done.stderr
    assert "handfuse-capture export:" not in done.stderr
    assert "3 inputs, 1 exported, 0 failed, 2 skipped (no session)" in done.stdout
    assert (out / "sim1.csv").is_file()
    rows = summary.read_text().splitlines()
    assert sum(",skipped," in row for row in rows) == 2 and sum(",ok," in row for row in rows) == 1
    named = run_cli("export", "--batch", folder / "sim1", folder / "Skeleton_joint_order.txt",
                    "--out-dir", tmp_path / "named", "--formats", "csv")
    assert named.returncode == 2 and "1 failed" in named.stdout


def test_a_directory_stands_for_the_sessions_at_any_depth(tmp_path):
    """recs/p1/s1.xdf and recs/p2/s1.xdf were skipped without a word ('4 inputs, 4
    exported'), and one level deeper the folder 'holds no sessions'."""
    for parent in ("p1", "p2/day1"):
        folder = tmp_path / "recs" / parent
        folder.mkdir(parents=True)
        (folder / "s1.xdf").write_bytes(b"")
    session = tmp_path / "recs" / "p1" / "dir-session"
    session.mkdir()
    (session / "imu.csv").write_text("t,ax,ay,az,gx,gy,gz\n")
    (session / "inner.xdf").write_bytes(b"")  # a session directory is not looked into
    inputs, bad = collect_inputs([str(tmp_path / "recs")], formats=("png",),
                                 out_dir=tmp_path / "o")
    assert [i.name for i in inputs] == ["dir-session", "p1-s1", "day1-s1"] and not bad


def test_clashing_names_take_folders_until_they_differ(tmp_path):
    from handfuse_app.batch import _unique_names

    found = [("s1", str(tmp_path / "lab" / "p1" / "day" / "s1"), "session"),
             ("s1", str(tmp_path / "lab" / "p2" / "day" / "s1"), "session"),
             ("s1", str(tmp_path / "lab" / "p2" / "s1.xdf"), "xdf"),
             ("s2", str(tmp_path / "lab" / "p1" / "s2"), "session")]
    names = _unique_names(found)
    assert names == ["p1-day-s1", "p2-day-s1", "p2-s1", "s2"]
    assert _unique_names(found[::-1]) == names[::-1]  # whatever the order of the arguments
    assert _unique_names([found[0], found[0]]) == ["s1", "s1-2"]  # the same file twice


def test_two_sessions_of_one_name_in_one_folder_end_in_their_file_names(tmp_path):
    """A simulated p1/s1/ beside a recorded p1/s1.xdf: no folder tells them apart, and
    both took every folder up to the root ('tmp-...-p1-s1' and 'tmp-...-p1-s1-2', which
    did not say which was which)."""
    for participant in ("p1", "p2"):
        (tmp_path / "study" / participant).mkdir(parents=True)
        (tmp_path / "study" / participant / "s1.xdf").write_bytes(b"")
    (tmp_path / "study" / "p1" / "s1").mkdir()
    (tmp_path / "study" / "p1" / "s1" / "imu.csv").write_text("t,ax,ay,az,gx,gy,gz\n")
    inputs, bad = collect_inputs([str(tmp_path / "study")], formats=("png",),
                                 out_dir=tmp_path / "o")
    assert not bad
    assert {i.name: i.source for i in inputs} == {
        "p1-s1": str(tmp_path / "study" / "p1" / "s1"),
        "p1-s1.xdf": str(tmp_path / "study" / "p1" / "s1.xdf"),
        "p2-s1": str(tmp_path / "study" / "p2" / "s1.xdf")}


@pytest.mark.parametrize("jobs", ["100000", "1025", "-1"])
def test_batch_refuses_absurd_jobs(sessions, tmp_path, jobs):
    done = run_cli("export", "--batch", sessions / "sim1", "--out-dir", tmp_path / "o",
                   "--jobs", jobs)
    assert done.returncode == 2
    assert done.stderr == f"handfuse-capture export: --jobs: must be between 1 and 1024, got {jobs}\n"
    assert not (tmp_path / "o").exists()


def test_batch_jobs_are_capped_at_the_sessions_silently_and_per_core_with_a_note(
        capsys, monkeypatch):
    import os

    from handfuse_app.commands import export

    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    assert export._worker_count(None, 31) == 2  # default: all cores
    assert export._worker_count(1024, 3) == 3  # no more workers than sessions
    assert capsys.readouterr().err == ""
    assert export._worker_count(1000, 50) == 8  # 4 per core, said in one line
    assert capsys.readouterr().err == ("note: --jobs 1000: using 8 worker processes (at most "
                                       "4 per core; this machine has 2)\n")


def test_batch_warns_of_a_session_without_a_kinect_track_as_export_does(sessions, tmp_path):
    # the page is IMU dead reckoning alone: export said so, the batch said nothing
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(sessions / "sim1" / "imu.csv", alone / "imu.csv")
    done = run_cli("export", "--batch", alone, "--out-dir", tmp_path / "o", "--formats", "svg")
    assert done.returncode == 0, done.stderr
    warnings = [ln for ln in done.stderr.splitlines() if "no Kinect track" in ln]
    assert warnings == ["warning: alone: no Kinect track: positions are IMU dead reckoning and "
                        "drift within seconds (orientation is reliable)"], done.stderr


def test_batch_writes_live_page_tracks(sessions, tmp_path):
    """--formats page_csv (or page-csv) writes <name>.page.csv, the track each page is
    drawn from: in live mode not the causal rows of <name>.csv."""
    out = tmp_path / "o"
    done = run_cli("export", "--batch", sessions / "sim1", "--out-dir", out, "--mode", "live",
                   "--formats", "csv,page-csv")
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.iterdir()) == ["sim1.csv", "sim1.page.csv"]
    rows, page = ((out / name).read_text().splitlines() for name in ("sim1.csv", "sim1.page.csv"))
    assert "page track" in page[0] and len(rows) == len(page) and rows[2:] != page[2:]


def test_batch_summary_is_a_table_of_the_sessions(sessions, tmp_path):
    """--summary: one row per input, to read without scripting over the terminal's lines
    (the batch printed only 'ok sim1: 1 stroke'; export's summary line, the calibration
    and a simulated session's truth were nowhere in it)."""
    import csv

    out = tmp_path / "pages"
    done = run_cli("export", "--batch", sessions, "--out-dir", out, "--formats", "csv",
                   "--summary", out / "summary.csv")  # into the --out-dir it makes
    assert done.returncode == 2, done.stderr  # the broken session
    assert done.stdout.rstrip().endswith(f"; the sessions' table in {out / 'summary.csv'}")
    with open(out / "summary.csv", newline="") as f:
        rows = {row["name"]: row for row in csv.DictReader(f)}
    assert sorted(rows) == ["broken", "sim1", "sim2"]
    assert {n: (r["status"], r["exit_code"]) for n, r in rows.items()} == {
        "broken": ("failed", "2"), "sim1": ("ok", "0"), "sim2": ("ok", "0")}
    assert "imu.csv" in rows["broken"]["error"] and rows["broken"]["summary"] == ""
    sim1 = rows["sim1"]
    assert sim1["source"] == str(sessions / "sim1") and sim1["error"] == ""
    assert sim1["truth"] == str(sessions / "sim1")  # evaluate's TRUTH, with its kinect.csv
    assert sim1["outputs"] == str(out / "sim1.csv") and sim1["strokes"] == "1"
    # every row names the batch's pipeline, the failed one too
    assert {(r["pipeline"], r["pipeline_file"], r["mode"]) for r in rows.values()} == {
        ("default", "", "offline")}
    # the numbers are those of the line export prints for the session
    single = run_cli("export", sessions / "sim1", "--svg", tmp_path / "sim1.svg")
    line = single.stdout.strip().splitlines()[-1]
    assert sim1["summary"] == line
    latency = re.search(r"Kinect latency (\d+) ms", line).group(1)
    assert abs(float(sim1["kinect_latency_ms"]) - int(latency)) <= 0.51  # the line rounds
    assert sim1["latency_assumed"] == ("true" if "assumed" in line else "false")
    assert f"alignment fit {float(sim1['alignment_fit']):.2f}" in line
    assert f"Kinect tracked {float(sim1['kinect_tracked_share']):.0%}" in line
    assert f"pen down {float(sim1['pen_down_share']):.0%}" in line
    # what evaluate needs is in the row
    scored = run_cli("evaluate", "--json", sim1["outputs"], sim1["truth"])
    assert scored.returncode == 0, scored.stderr
    assert "kinect_hold" in json.loads(scored.stdout)["ratios"]


@pytest.mark.parametrize("summary, named", [
    ("{d}/o/sim1.csv", "--summary {d}/o/sim1.csv: is an output of session sim1"),
    ("{d}/summary.txt", "--summary {d}/summary.txt: the file would hold CSV"),
    ("{d}/nodir/summary.csv", "--summary {d}/nodir/summary.csv: directory"),
    ("{s}/sim1/truth.csv", "--summary {s}/sim1/truth.csv: is one of the inputs"),
])
def test_batch_summary_is_checked_before_any_work(sessions, tmp_path, summary, named):
    done = run_cli("export", "--batch", sessions / "sim1", "--out-dir", tmp_path / "o",
                   "--formats", "csv", "--summary", summary.format(d=tmp_path, s=sessions))
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and named.format(d=tmp_path, s=sessions) in lines[0], done.stderr
    assert not (tmp_path / "o").exists() and done.stdout == ""


def test_summary_without_batch_is_one_line(sessions, tmp_path):
    done = run_cli("export", sessions / "sim1", "--svg", tmp_path / "p.svg", "--summary",
                   tmp_path / "s.csv")
    assert done.returncode == 2
    assert done.stderr == "handfuse-capture export: --summary: only used with --batch\n"
