"""`handfuse-capture simulate` and `evaluate` as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from handfuse_app.cli import main
from handfuse_app.interchange import write_trajectory_csv
from handfuse_app.samples import Trajectory
from handfuse_app.simulator import load_session_dir


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "session"
    assert main(["simulate", "--shape", "rectangle", "--seed", "4", "--outages", "1",
                 "--out", str(out)]) == 0
    return out


def _traj_with_offset(session, tmp_path, offset_m):
    truth = load_session_dir(session).truth
    path = tmp_path / "trajectory.csv"
    write_trajectory_csv(path, Trajectory(truth.t_s, truth.pos_m + offset_m, pen=truth.pen_down))
    return path


def test_simulate_writes_the_session_and_says_so(session, capsys):
    rec = load_session_dir(session)
    assert rec.meta["shape"] == "rectangle" and rec.meta["seed"] == 4
    assert len(rec.meta["outages_s"]) == 1
    assert (rec.kinect.state == 0).sum() >= 28
    out2 = session.parent / "again"
    assert main(["simulate", "--shape", "star", "--no-imu-errors", "--latency-ms", "80",
                 "--duration-s", "20", "--out", str(out2)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("wrote ") and "star" in lines[1] and "ideal IMU" in lines[1]
    meta = json.loads((out2 / "meta.json").read_text())
    assert meta["kinect_latency_s"] == pytest.approx(0.08) and meta["duration_s"] == 20.0


@pytest.mark.parametrize("argv, needle", [
    (["simulate", "--shape", "circle", "--out", "x"], "--shape"),
    (["simulate", "--seed", "abc", "--out", "x"], "--seed"),
    (["simulate", "--duration-s", "-3", "--out", "x"], "--duration-s"),
    (["simulate", "--outages", "-1", "--out", "x"], "--outages"),
    (["simulate", "--latency-ms", "1e9", "--out", "x"], "--latency-ms"),
    (["simulate", "--outages", "30", "--outage-s", "1", "--out", "x"], "--outages"),
    (["simulate"], "--out"),
    (["evaluate", "nope.csv"], "TRUTH"),
])
def test_bad_flags_exit_2_with_one_line(argv, needle, tmp_path):
    done = subprocess.run([sys.executable, "-m", "handfuse_app", *argv], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    err = done.stderr.strip()
    assert done.returncode == 2
    assert len(err.splitlines()) == 1 and needle in err
    assert not (tmp_path / "x").exists()


def test_simulate_refuses_to_overwrite(session, capsys):
    assert main(["simulate", "--out", str(session)]) == 2
    assert "refusing to overwrite" in capsys.readouterr().err


def test_simulate_serve_is_clear_when_unavailable(capsys, monkeypatch):
    from handfuse_app.commands import simulate

    monkeypatch.setattr(simulate, "_serve_module", lambda: None)
    assert main(["simulate", "--serve"]) == 2
    assert "not available" in capsys.readouterr().err


def test_simulate_serve_dispatches_to_the_serve_module(capsys, monkeypatch):
    from handfuse_app.commands import simulate

    calls = []

    class FakeServe:
        @staticmethod
        def add_serve_arguments(parser):
            parser.add_argument("--serve-for", type=float)

        @staticmethod
        def run_serve(args):
            calls.append((args.shape, args.seed, args.serve_for))
            return 0

    monkeypatch.setattr(simulate, "_serve_module", lambda: FakeServe)
    assert main(["simulate", "--serve", "--shape", "star", "--seed", "3",
                 "--serve-for", "0.5"]) == 0
    assert calls == [("star", 3, 0.5)]


@pytest.mark.parametrize("argv, message", [
    # each wrote the session and served nothing, without a word
    (["--serve-for", "2"], "--serve-for: only used with --serve"),
    (["--no-lsl"], "--no-lsl: only used with --serve"),
    (["--tcp-port", "0"], "--tcp-port: only used with --serve"),
])
def test_serving_flags_without_serve_are_refused(capsys, tmp_path, argv, message):
    out = tmp_path / "s"
    assert main(["simulate", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err
    assert not out.exists()


def test_out_with_serve_is_refused(capsys, tmp_path, monkeypatch):
    from handfuse_app.commands import simulate

    class FakeServe:  # served (until Ctrl-C), and --out was not written
        add_serve_arguments = staticmethod(lambda parser: None)
        run_serve = staticmethod(lambda args: 0)

    monkeypatch.setattr(simulate, "_serve_module", lambda: FakeServe)
    assert main(["simulate", "--serve", "--out", str(tmp_path / "s")]) == 2
    assert "--out: not used with --serve" in capsys.readouterr().err


def test_the_table_names_the_pipeline_the_trajectory_was_fused_by(session, tmp_path, capsys):
    """Re-processing a recording with two pipelines gave two tables alike, neither saying
    which was which; a trajectory that notes nothing is scored as before."""
    from pipelines.engine import PRESET_DIR

    mine = tmp_path / "mine.yaml"
    mine.write_text((PRESET_DIR / "default.yaml").read_text())
    fused = tmp_path / "mine.csv"
    assert main(["fuse", str(session), "--pipeline", str(mine), "--out", str(fused)]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(fused), str(session)]) == 0
    assert capsys.readouterr().out.splitlines()[0] == \
        f"{fused}: handfuse fuse, pipeline default from mine.yaml, mode offline"
    assert main(["evaluate", str(_traj_with_offset(session, tmp_path, 0.0)), str(session)]) == 0
    assert capsys.readouterr().out.startswith(f"{load_session_dir(session).truth.t_s.size} ")


def test_evaluate_json_names_what_it_scored_against_what(session, tmp_path, capsys):
    """--json gave the numbers alone: a study's results from two pipelines, collected
    with it, were told apart only by the file names a script kept beside them."""
    fused = tmp_path / "fused.csv"
    assert main(["fuse", str(session), "--pipeline", "thesis", "--out", str(fused)]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(fused), str(session), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert (result["trajectory"], result["fused_by"], result["truth"], result["kinect"]) == (
        str(fused), "handfuse fuse, pipeline thesis, mode offline",
        str(session / "truth.csv"), str(session / "kinect.csv"))
    plain = _traj_with_offset(session, tmp_path, 0.0)  # notes nothing
    assert main(["evaluate", str(plain), str(session / "truth.csv"), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["fused_by"] is None and result["kinect"] is None


def test_evaluate_a_session_dir_prints_the_table(session, tmp_path, capsys):
    traj = _traj_with_offset(session, tmp_path, np.array([0.0, 0.0, 0.02]))
    assert main(["evaluate", str(traj), str(session)]) == 0
    out = capsys.readouterr().out
    assert "RMSE all (cm)" in out and "kinect hold" in out and "fused/hold" in out
    row = next(line for line in out.splitlines() if line.startswith("RMSE all"))
    assert row.split()[3] == "2.00"  # the fused column: a 2 cm offset everywhere
    assert "pen-down F1: 1.000" in out


def test_the_table_keeps_its_columns_for_a_drifting_track(session, tmp_path, capsys):
    truth = load_session_dir(session).truth
    drift_m = np.c_[np.linspace(0.0, 20.0, len(truth.t_s)), np.zeros((len(truth.t_s), 2))]
    traj = tmp_path / "drifting.csv"  # metres off by the end, as IMU-only dead reckoning
    write_trajectory_csv(traj, Trajectory(truth.t_s, truth.pos_m + drift_m, pen=truth.pen_down))
    assert main(["evaluate", str(traj), str(session)]) == 0
    rows = capsys.readouterr().out.splitlines()
    head = next(line for line in rows if line.strip().startswith("fused"))
    box = next(line for line in rows if line.startswith("box (cm)"))
    assert len(box.split()[2]) >= 7  # the fused box is over 1000 cm wide: 1xxx.xx
    # every box ends under its column's heading, with a space between the boxes
    for label in ("fused", "kinect hold", "kinect cubic"):
        end = head.index(label) + len(label)
        assert box[end - 1] != " " and box[end] == " ", (label, head, box)


def test_evaluate_json_and_explicit_kinect(session, tmp_path, capsys):
    traj = _traj_with_offset(session, tmp_path, np.array([0.01, 0.0, 0.0]))
    assert main(["evaluate", str(traj), str(session / "truth.csv"), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["methods"]["fused"]["rmse_m"]["all"] == pytest.approx(0.01, abs=1e-6)
    assert set(result["methods"]) == {"fused"}  # no kinect.csv given, no baselines
    assert main(["evaluate", str(traj), str(session / "truth.csv"), "--json",
                 "--kinect", str(session / "kinect.csv")]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result["methods"]) == {"fused", "kinect_hold", "kinect_cubic"}
    assert result["n_outage"] > 150  # the 1-s outage at 200 Hz
    hold = result["methods"]["kinect_hold"]["rmse_m"]
    assert hold["outage"] > hold["all"] > 0.005  # holding is worst while the Kinect is out
    assert result["ratios"]["kinect_hold"]["all"] == pytest.approx(0.01 / hold["all"], rel=1e-3)


def test_evaluate_bad_inputs_exit_2(session, tmp_path, capsys):
    traj = _traj_with_offset(session, tmp_path, np.zeros(3))
    assert main(["evaluate", str(traj), str(tmp_path)]) == 2
    assert "no truth.csv" in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y\n0,1,2\n")
    assert main(["evaluate", str(bad), str(session)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.csv" in err and "missing column" in err


def test_evaluating_against_another_session_refuses_or_warns(tmp_path):
    for name, shape in (("a", "words"), ("b", "rectangle")):
        assert main(["simulate", "--shape", shape, "--out", str(tmp_path / name)]) == 0
    traj = tmp_path / "a.csv"
    assert main(["fuse", str(tmp_path / "a"), "--out", str(traj)]) == 0
    same = subprocess.run([sys.executable, "-m", "handfuse_app", "evaluate", str(traj),
                           str(tmp_path / "a")], capture_output=True, text=True, timeout=120)
    other = subprocess.run([sys.executable, "-m", "handfuse_app", "evaluate", str(traj),
                            str(tmp_path / "b")], capture_output=True, text=True, timeout=120)
    assert same.returncode == 0 and "warning" not in same.stderr
    # the truth it was fused with is noted in it: another is refused (it was scored)
    assert other.returncode == 2 and other.stdout == "" and other.stderr.count("\n") == 1
    assert "was fused from another session" in other.stderr
    # a trajectory that notes no truth (an older one) is still only warned about
    bare = tmp_path / "bare.csv"
    bare.write_text("".join(line for line in open(traj) if "source truth" not in line))
    other = subprocess.run([sys.executable, "-m", "handfuse_app", "evaluate", str(bare),
                            str(tmp_path / "b")], capture_output=True, text=True, timeout=120)
    assert other.returncode == 0 and "not the same session?" in other.stderr
    # the truth and trajectory of one session, the Kinect baselines of the other (the
    # same length of session: only where the wrist was tells them apart)
    kinect = subprocess.run([sys.executable, "-m", "handfuse_app", "evaluate", str(traj),
                             str(tmp_path / "a"), "--kinect", str(tmp_path / "b" / "kinect.csv")],
                            capture_output=True, text=True, timeout=120)
    assert kinect.returncode == 2 and kinect.stdout == "" and kinect.stderr.count("\n") == 1
    assert f"--kinect {tmp_path / 'b' / 'kinect.csv'}: is " in kinect.stderr
    assert kinect.stderr.strip().endswith("not the same session"), kinect.stderr



def test_another_sessions_kinect_is_refused_and_its_own_is_not(session, tmp_path, capsys):
    """Another session's Kinect only got a warning, then its baselines were scored: a
    table of meaningless ratios, exit 0. Its own Kinect, copied elsewhere, or lagging
    a second (3-8 cm from the truth) beside its truth, is scored."""
    traj = _traj_with_offset(session, tmp_path, np.array([0.01, 0.0, 0.0]))
    other = _simulated(tmp_path, "seed5", "--seed", "5", "--outages", "1")
    capsys.readouterr()
    assert main(["evaluate", str(traj), str(session), "--kinect",
                 str(other / "kinect.csv")]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1, captured.err
    assert captured.err.startswith(f"handfuse-capture evaluate: --kinect {other}/kinect.csv: "
                                   f"is "), captured.err
    assert f"cm from TRUTH {session}/truth.csv" in captured.err
    assert captured.err.strip().endswith("not the same session")
    copy = tmp_path / "copy.csv"
    copy.write_bytes((session / "kinect.csv").read_bytes())
    lagging = _simulated(tmp_path, "lag", "--seed", "5", "--latency-ms", "1000")
    lagging_traj = _traj_with_offset(lagging, tmp_path / "lag", np.zeros(3))
    for argv in ([str(traj), str(session), "--kinect", str(copy)],
                 [str(lagging_traj), str(lagging)],
                 [str(lagging_traj), str(lagging / "truth.csv"), "--kinect",
                  str(lagging / "kinect.csv")]):
        assert main(["evaluate", *argv]) == 0, argv
        captured = capsys.readouterr()
        assert "kinect hold" in captured.out and captured.err == "", (argv, captured.err)

def test_a_track_noting_no_truth_far_from_a_session_of_the_same_length_is_warned_about(
        tmp_path):
    # fused from interchange files it notes no truth, and two rectangles of one length
    # share their time span: the wrist, 6 cm away, tells them apart (it was scored in
    # silence: 7.4 cm pen-down RMSE "fused", against 1.1 cm for its own session)
    for seed in ("0", "1"):
        assert main(["simulate", "--seed", seed, "--out", str(tmp_path / seed)]) == 0
    traj = tmp_path / "one.csv"
    assert main(["fuse", "--imu", str(tmp_path / "1" / "imu.csv"), "--kinect",
                 str(tmp_path / "1" / "kinect.csv"), "--out", str(traj)]) == 0
    assert "source truth" not in traj.read_text()
    runs = {seed: subprocess.run([sys.executable, "-m", "handfuse_app", "evaluate", str(traj),
                                  str(tmp_path / seed)], capture_output=True, text=True,
                                 timeout=120) for seed in ("0", "1")}
    assert runs["0"].returncode == 0 and "cm from" in runs["0"].stderr
    assert "not the same session?" in runs["0"].stderr
    assert runs["1"].returncode == 0 and "warning" not in runs["1"].stderr
    # of another length and far away: both reasons on the one line (a UTD-MHAD track 187 cm
    # from a simulated truth was told only of the spans)
    assert main(["simulate", "--seed", "0", "--duration-s", "8", "--out",
                 str(tmp_path / "short")]) == 0
    short = subprocess.run([sys.executable, "-m", "handfuse_app", "evaluate", str(traj),
                            str(tmp_path / "short")], capture_output=True, text=True, timeout=120)
    warning = [line for line in short.stderr.splitlines() if line.startswith("warning")]
    assert len(warning) == 1 and " spans " in warning[0] and " cm from " in warning[0], warning


def _simulated(tmp_path, name, *flags):
    out = tmp_path / name
    assert main(["simulate", "--shape", "rectangle", "--out", str(out), *flags]) == 0
    return out


def test_a_trajectory_fused_from_another_session_is_refused(session, tmp_path, capsys):
    """Evaluated against another simulated session (another seed, another length), a
    fused trajectory gave a table of meaningless numbers, exit 0, at most a warning."""
    fused = tmp_path / "fused.csv"
    assert main(["fuse", str(session), "--out", str(fused)]) == 0
    others = {"seed 5": _simulated(tmp_path, "seed5", "--seed", "5", "--outages", "1"),
              "20 s": _simulated(tmp_path, "long", "--seed", "4", "--duration-s", "20")}
    for what, other in others.items():
        capsys.readouterr()
        assert main(["evaluate", str(fused), str(other)]) == 2, what
        captured = capsys.readouterr()
        assert captured.out == "" and captured.err.count("\n") == 1, what
        assert captured.err.startswith(f"handfuse-capture evaluate: TRAJECTORY {fused}: was "
                                       f"fused from another session: TRUTH {other}/truth.csv "
                                       "is "), captured.err


def test_a_part_of_the_session_is_not_refused(session, tmp_path, capsys):
    """Its own session's truth in another form: a part of the trajectory, a part of the
    truth, the truth written with fewer digits, the same truth with other Kinect outages."""
    fused = tmp_path / "fused.csv"
    assert main(["fuse", str(session), "--out", str(fused)]) == 0
    lines = fused.read_text().splitlines(keepends=True)
    head = [line for line in lines if line.startswith(("#", "t,"))]
    rows = lines[len(head):]
    part = tmp_path / "part.csv"  # 3 s to 8 s of it
    part.write_text("".join(head + [r for r in rows if 3.0 <= float(r.split(",")[0]) <= 8.0]))
    truth_lines = (session / "truth.csv").read_text().splitlines(keepends=True)
    truth_head = [line for line in truth_lines if line.startswith(("#", "t,"))]
    truth_rows = truth_lines[len(truth_head):]
    cut, rounded = tmp_path / "cut", tmp_path / "rounded"
    cut.mkdir()
    rounded.mkdir()
    (cut / "truth.csv").write_text("".join(truth_head + truth_rows[len(truth_rows) // 3:]))
    (rounded / "truth.csv").write_text("".join(truth_head + [
        ",".join(f"{float(v):.3f}" if i < 4 else v for i, v in enumerate(r.split(",")))
        for r in truth_rows]))
    same_truth = _simulated(tmp_path, "outages", "--seed", "4", "--outages", "3")
    for traj, truth in ((part, session), (fused, cut), (fused, rounded), (fused, same_truth)):
        capsys.readouterr()
        assert main(["evaluate", str(traj), str(truth)]) == 0, (traj, truth)
        captured = capsys.readouterr()
        assert "RMSE all (cm)" in captured.out and "pen-down F1" in captured.out
        # the truth it notes is this one: no "not the same session?" for a part of it
        assert captured.err == "", (traj, truth, captured.err)


def test_a_trajectory_that_barely_overlaps_the_truth_is_refused(session, tmp_path, capsys):
    truth = load_session_dir(session).truth
    span_s = truth.t_s[-1] - truth.t_s[0]
    later = tmp_path / "later.csv"  # the same length, 70 % of it after the truth's end
    write_trajectory_csv(later, Trajectory(truth.t_s + 0.7 * span_s, truth.pos_m,
                                           pen=truth.pen_down))
    assert main(["evaluate", str(later), str(session)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "under half of the shorter: not the same session" in err, err


def test_a_failing_evaluation_is_one_line_without_the_span_warning(session, tmp_path, capsys):
    """Scored against a session whose times it does not overlap: the error alone."""
    truth = load_session_dir(session).truth
    later = tmp_path / "later.csv"
    half = len(truth.t_s) // 2  # and half as long: the spans differ too
    write_trajectory_csv(later, Trajectory(truth.t_s[:half] + 1000.0, truth.pos_m[:half],
                                           pen=truth.pen_down[:half]))
    capsys.readouterr()
    assert main(["evaluate", str(later), str(session)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "warning" not in err, err


def test_swapped_arguments_are_named(session, tmp_path, capsys):
    fused = tmp_path / "fused.csv"
    assert main(["fuse", str(session), "--out", str(fused)]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(session / "truth.csv"), str(fused)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "is a simulated session's ground truth" in err


def test_a_recording_given_as_the_trajectory_is_named(session, tmp_path, capsys):
    # kinect.csv as the trajectory was scored as if fused (its error in the 'fused' column)
    copied = tmp_path / "wrist.csv"
    copied.write_bytes((session / "kinect.csv").read_bytes())
    for given, kind in ((session / "kinect.csv", "a session's kinect.csv"),
                        (copied, "Kinect samples"), (session / "imu.csv", "a session's imu.csv")):
        capsys.readouterr()
        assert main(["evaluate", str(given), str(session)]) == 2
        err = capsys.readouterr().err
        assert err.strip().endswith(f"holds a recording ({kind}), not a trajectory (fuse "
                                    "--out or export --csv writes one)"), err
        assert len(err.strip().splitlines()) == 1


def test_a_truth_file_with_a_byte_order_mark_reads_as_without(session, tmp_path, capsys):
    # "truth.csv: missing column(s) t, x, y, z, pen" (imu.csv and kinect.csv took the mark),
    # and given as the trajectory it was scored, not named as swapped
    traj = _traj_with_offset(session, tmp_path, np.array([0.0, 0.0, 0.02]))
    marked = tmp_path / "marked"
    marked.mkdir()
    for name in ("truth.csv", "kinect.csv"):
        (marked / name).write_bytes(b"\xef\xbb\xbf" + (session / name).read_bytes())
    capsys.readouterr()
    assert main(["evaluate", str(traj), str(marked)]) == 0, capsys.readouterr().err
    assert "pen-down F1: 1.000" in capsys.readouterr().out
    assert main(["evaluate", str(marked / "truth.csv"), str(session)]) == 2
    assert "is a simulated session's ground truth" in capsys.readouterr().err


def test_help_names_every_writer_of_a_trajectory_it_scores(capsys):
    # the help said "trajectory.csv from fuse", though the README scores export's --csv
    # and --page-csv as well (evaluate words.csv words in Try it)
    import pytest

    from handfuse_app.cli import main

    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "TRAJECTORY a trajectory CSV: fuse --out, export --csv or --page-csv" in help_text
