"""Flag limits and half-written output, as a new user meets them: exit 2 and one stderr line
naming the flag or file; an interrupted simulate leaves no session that looks whole."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import REPO, run_cli
from handfuse_app import session_xdf as sx
from handfuse_app.cli import main
from handfuse_app.simulator import simulate_session, write_session_dir
from handfuse_app.simulation import files


def _fails(capsys, *argv: str) -> str:
    """Run the CLI in-process; it must exit 2 (returned, or raised by argparse) with
    exactly one stderr line, returned."""
    try:
        code = main(list(argv))
    except SystemExit as exit_info:
        code = exit_info.code
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    return err.strip()


@pytest.mark.parametrize("flag, value, message", [
    ("--duration-s", "1e9", "--duration-s: must be at most 21600 s (6 h), got 1e9"),
    ("--duration-s", "21600.5", "--duration-s: must be at most 21600 s (6 h), got 21600.5"),
    ("--laps", "1000000", "--laps: must be at most 1000, got 1000000"),
    ("--words", "2001", "--words: must be at most 2000, got 2001"),
    ("--outages", "100000", "--outages: must be at most 1000, got 100000"),
    ("--outage-s", "1e7", "--outage-s: must be at most 21600 s (6 h), got 1e7"),
    ("--static-s", "1e6", "--static-s: must be at most 600 s (10 min), got 1e6"),
])
def test_simulate_refuses_huge_values(capsys, tmp_path, flag, value, message):
    out = tmp_path / "s"
    assert _fails(capsys, "simulate", "--out", str(out), f"{flag}={value}") == \
        f"handfuse-capture simulate: {message}"
    assert not out.exists()


@pytest.mark.parametrize("flag", ["--duration-s", "--latency-ms", "--outage-s", "--static-s",
                                  "--heading-deg"])
@pytest.mark.parametrize("value", ["inf", "-inf", "nan"])
def test_simulate_float_flags_must_be_finite(capsys, tmp_path, flag, value):
    out = tmp_path / "s"
    assert _fails(capsys, "simulate", "--out", str(out), f"{flag}={value}") == \
        f"handfuse-capture simulate: {flag}: must be a finite number, got {value}"
    assert not out.exists()


@pytest.mark.parametrize("argv, message", [
    (["--shape", "words", "--laps", "3"],
     "--laps: not used with --shape words (choose how many with --words N)"),
    (["--words", "3"], "--words: only used with --shape words (a rectangle is traced --laps "
                       "times)"),
    (["--shape", "star", "--words", "3"], "--words: only used with --shape words (a star is "
                                          "traced --laps times)"),
])
def test_simulate_refuses_a_flag_its_shape_does_not_use(capsys, tmp_path, argv, message):
    out = tmp_path / "s"
    assert _fails(capsys, "simulate", "--out", str(out), *argv) == \
        f"handfuse-capture simulate: {message}"
    assert not out.exists()


@pytest.mark.parametrize("argv, message", [
    (["--outage-s", "2"], "--outage-s: only used with --outages N (no outages are simulated "
                          "without it)"),
    (["--outages", "0", "--outage-s", "2"], "--outage-s: only used with --outages N (no "
                                            "outages are simulated without it)"),
    (["--laps", "3", "--duration-s", "5"], "--laps: not used with --duration-s (the shape "
                                           "repeats to fill the duration); give one or the other"),
    (["--shape", "words", "--words", "2", "--duration-s", "30"],
     "--words: not used with --duration-s (the shape repeats to fill the duration); give one "
     "or the other"),
    (["--heading-deg", "1e20"], "--heading-deg: must be between -360 and 360, got 1e20"),
    (["--heading-deg", "-360.5"], "--heading-deg: must be between -360 and 360, got -360.5"),
])
def test_simulate_refuses_a_flag_that_would_do_nothing_or_a_heading_past_a_turn(
        capsys, tmp_path, argv, message):
    """--outage-s without outages, --laps / --words beside a duration (the shape repeats to
    fill it) and a heading of 1e20 were taken and ignored or printed as given."""
    out = tmp_path / "s"
    assert _fails(capsys, "simulate", "--out", str(out), *argv) == \
        f"handfuse-capture simulate: {message}"
    assert not out.exists()


def test_simulate_help_says_which_flags_combine():
    help_text = " ".join(run_cli("simulate", "--help", cwd=REPO).stdout.split())
    assert "-360 to 360" in help_text
    assert "length of each outage, with --outages" in help_text
    assert "not with --duration-s" in help_text


def test_simulate_accepts_the_largest_small_values(tmp_path):
    """The bounds are inclusive and a finite heading still works (a fast 1-lap session)."""
    out = tmp_path / "s"
    assert main(["simulate", "--out", str(out), "--heading-deg", "-360", "--outages", "1",
                 "--outage-s", "1.5"]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(files.SESSION_FILES)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize("argv, prog, extra", [
    (["profile", "list", "--yes"], "handfuse-capture profile list", "--yes"),
    (["profile", "show", "alice", "--bogus"], "handfuse-capture profile show", "--bogus"),
    (["profile", "list", "alice"], "handfuse-capture profile list", "alice"),
    (["simulate", "--bogus"], "handfuse-capture simulate", "--bogus"),
    # no abbreviations: --out was taken for --out-dir, refused as "only used with --batch"
    (["export", "s.xdf", "--out", "t.csv"], "handfuse-capture export", "--out t.csv"),
    (["profile", "list", "--profiles", "d"], "handfuse-capture profile list", "--profiles d"),
    (["--bogus"], "handfuse-capture", "--bogus"),
])
def test_an_unknown_argument_is_named_by_the_command_that_refuses_it(capsys, argv, prog, extra):
    """profile list --json (before list took it) said 'handfuse-capture: error:
    unrecognized arguments: --json', naming no command, where a missing argument names
    'handfuse-capture profile show'."""
    assert _fails(capsys, *argv) == f"{prog}: error: unrecognized arguments: {extra}"


@pytest.mark.parametrize("argv, prog, message", [
    (["fuse", "r0", "w2", "--out", "x.csv"], "fuse", "give one SESSION, not 2: r0 w2"),
    (["export", "--png", "x.png", "r0", "w2", "w3"], "export",
     "give one SESSION, not 3: r0 w2 w3"),
    (["plot", "r0", "w2", "--out", "x.png"], "plot", "give one SESSION, not 2: r0 w2"),
    (["repair", "a.xdf", "b.xdf"], "repair", "give one SESSION.xdf, not 2: a.xdf b.xdf"),
    (["profile", "show", "alice", "bob"], "profile show", "give one NAME, not 2: alice bob"),
    # an unknown option's value is no second session
    (["fuse", "r0", "--bogus", "3", "--out", "x.csv"], "fuse",
     "unrecognized arguments: --bogus 3"),
])
def test_a_second_session_is_named_as_one_too_many(capsys, argv, prog, message):
    """fuse r0 w2 said 'unrecognized arguments: w2', not that one SESSION is taken."""
    assert _fails(capsys, *argv) == f"handfuse-capture {prog}: error: {message}"


@pytest.mark.parametrize("argv, prog, flag", [
    (["export", "s.xdf", "--png", "a.png", "--png", "b.png"], "export", "--png"),
    (["export", "s.xdf", "--png=a.png", "--png", "b.png"], "export", "--png"),
    (["simulate", "--seed", "1", "--seed", "2"], "simulate", "--seed"),
    (["profile", "list", "--profiles-dir", "a", "--profiles-dir", "b"], "profile list",
     "--profiles-dir"),
])
def test_a_one_value_option_given_twice_is_refused(capsys, argv, prog, flag):
    """argparse keeps the last value: --png a.png --png b.png wrote b.png alone."""
    assert _fails(capsys, *argv).startswith(f"handfuse-capture {prog}: error: {flag} given "
                                            "twice (")


def test_a_value_given_twice_is_quoted_as_typed(capsys):
    # "--dpi given twice (100.0 and 100.0)": the parsed values, not what the user typed
    assert "--dpi given twice (100 and 1e2)" in _fails(
        capsys, "export", "s.xdf", "--png", "a.png", "--dpi", "100", "--dpi=1e2")


@pytest.mark.parametrize("command, flag, name", [("fuse", "--out", "t.csv"),
                                                 ("export", "--png", "p.png"),
                                                 ("plot", "--out", "p.png")])
def test_a_bad_input_is_named_before_an_output_that_exists(capsys, tmp_path, command, flag,
                                                           name):
    # with the output there the user heard only "file exists (use --force to overwrite)"
    # and learnt that the input was bad once --force was added
    (tmp_path / name).write_text("an earlier output")
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    assert main([command, str(empty), flag, str(tmp_path / name)]) == 2
    assert "a single CSV is not a session" in capsys.readouterr().err
    # ... and so is a mistyped pipeline file or a profile that is not there
    session = write_session_dir(tmp_path / "s", simulate_session(shape="words", seed=0,
                                                                 n_words=1))
    typo = tmp_path / "typo.yaml"
    typo.write_text("schema: 1\nstages:\n  - madgwick: {beta_rad_per_sec: 1}\n"
                    "  - kalman: {}\n")
    assert main([command, str(session), flag, str(tmp_path / name), "--pipeline",
                 str(typo)]) == 2
    assert "madgwick.beta_rad_per_sec: unknown parameter" in capsys.readouterr().err
    assert main([command, str(session), flag, str(tmp_path / name), "--profile", "nosuch",
                 "--profiles-dir", str(tmp_path / "profiles")]) == 2
    assert "no profile named 'nosuch'" in capsys.readouterr().err
    assert (tmp_path / name).read_text() == "an earlier output"


@pytest.mark.parametrize("argv, name", [
    (["fuse", "s", "--out", ""], "--out"),  # was "--out .: is a directory"
    (["fuse", "", "--out", "t.csv"], "SESSION"),  # read the current directory
    (["export", "s", "--png", ""], "--png"),  # was "no output: give at least one of ..."
    (["export", "--batch", "s", "--out-dir", " "], "--out-dir"),
    (["record", "--imu", "sim://writing", "--out", ""], "--out"),
    (["evaluate", "t.csv", ""], "TRUTH"),
    (["calibrate", "--from", "", "--profile", "me"], "--from"),  # "device URL 'None' ..."
    (["fuse", "s", "--out", "t.csv", "--pipeline", ""], "--pipeline"),  # ".: cannot read"
    (["repair", ""], "SESSION.xdf"),  # "repair: : cannot read the session"
    (["profile", "list", "--profiles-dir", ""], "--profiles-dir"),
])
def test_an_empty_path_is_refused_by_name(capsys, argv, name):
    assert _fails(capsys, *argv).endswith(
        f"error: argument {name}: empty path (give a file or directory name)")


def test_a_mistyped_required_option_is_named(capsys):
    # '--outt x.csv' was refused as "the following arguments are required: --out" alone
    assert _fails(capsys, "fuse", "s", "--outt", "x.csv") == (
        "handfuse-capture fuse: error: unrecognized arguments: --outt (the following "
        "arguments are required: --out)")
    assert _fails(capsys, "fuse", "s") == (  # nothing mistyped: the plain message
        "handfuse-capture fuse: error: the following arguments are required: --out")


def test_two_inputs_at_once_are_named(capsys):
    # "give one input: SESSION or --imu/--kinect were all given"
    assert main(["fuse", "s", "--imu", "imu.csv", "--out", "t.csv"]) == 2
    assert capsys.readouterr().err == ("handfuse-capture fuse: give one input, not 2: SESSION "
                                       "and --imu/--kinect were given\n")


def test_an_option_of_many_values_given_twice_says_to_give_them_once(capsys):
    # export --batch takes many inputs: "it takes one value" told the user the wrong thing
    assert _fails(capsys, "export", "--batch", "a", "b", "--batch", "c", "--out-dir", "d") == (
        "handfuse-capture export: error: --batch given twice (a b and c): give all its "
        "values after one --batch")


@pytest.mark.parametrize("argv, message", [
    (["--duration", "1", "--duration-s", "2"],
     "--duration and --duration-s are one option, given twice (1 and 2)"),
    (["--duration-s", "1", "--duration-s=2"], "--duration-s given twice (1 and 2)"),
])
def test_record_takes_duration_in_one_spelling_once(capsys, tmp_path, argv, message):
    out = tmp_path / "r.xdf"
    assert _fails(capsys, "record", "--imu", "sim://writing", "--out", str(out), *argv) == (
        f"handfuse-capture record: error: {message}: it takes one value")
    assert not out.exists()


def test_record_takes_duration_s_as_simulate_spells_it(capsys, tmp_path):
    """simulate takes --duration-s, record only --duration: the one refused the other's."""
    out = tmp_path / "r.xdf"
    assert main(["record", "--imu", "sim://writing", "--out", str(out), "--duration-s", "0.3",
                 "--quiet", "--no-live"]) == 0
    assert capsys.readouterr().out.endswith("markers (duration reached)\n")
    assert 0.2 < np.ptp(sx.read_session(out).imu.t_s) < 0.6
    with pytest.raises(SystemExit):
        main(["record", "--help"])
    assert "--duration S, --duration-s S" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    # each ended in a Python traceback (OverflowError, FileNotFoundError) or served on
    (["--tcp-port", "70000"], "--tcp-port: must be between 0 and 65535, got 70000"),
    (["--tcp-port", "-5"], "--tcp-port: must be between 0 and 65535, got -5"),
    (["--serve-for", "nan"], "--serve-for: must be a positive number of seconds, got nan"),
    (["--serve-for", "-1"], "--serve-for: must be a positive number of seconds, got -1"),
    (["--burst-ms", "-5"], "--burst-ms: must be more than 0 and at most 1000 ms, got -5"),
    (["--burst-ms", "nan"], "--burst-ms: must be more than 0 and at most 1000 ms, got nan"),
])
def test_simulate_serve_flags_are_bounded(capsys, argv, message):
    assert _fails(capsys, "simulate", "--serve", "--no-lsl", *argv) == \
        f"handfuse-capture simulate: {message}"


def test_simulate_serve_pty_link_in_a_missing_directory_is_one_line(capsys, tmp_path):
    link = tmp_path / "nodir" / "p"
    assert _fails(capsys, "simulate", "--serve", "--no-lsl", "--no-tcp", "--serve-for", "1",
                  "--pty-link", str(link)) == \
        f"handfuse-capture simulate: --pty-link {link}: no directory {link.parent} to put it in"


def test_simulate_serve_with_an_empty_lsl_name_is_one_line(capsys):
    # simulate --serve --lsl-name '' ended in pylsl's RuntimeError traceback ("could not
    # create stream description object."), exit 1
    assert _fails(capsys, "simulate", "--serve", "--no-tcp", "--serve-for", "1",
                  "--lsl-name", "") == \
        "handfuse-capture simulate: --lsl-name: an LSL stream needs a name (or give --no-lsl)"


def test_devices_lsl_wait_is_bounded(capsys):
    for value in ("-1", "61", "nan", "inf"):
        assert _fails(capsys, "devices", "--no-lsl", f"--lsl-wait={value}") == \
            f"handfuse-capture devices: --lsl-wait: must be between 0 and 60 s, got {value}"


def test_devices_lsl_wait_minus_one_exits_at_once():
    """The reported hang, as a user runs it: a fresh interpreter, not the in-process main."""
    started = time.monotonic()
    result = run_cli("devices", "--lsl-wait", "-1", timeout=60)
    assert result.returncode == 2
    assert result.stderr == ("handfuse-capture devices: --lsl-wait: must be between 0 and "
                             "60 s, got -1\n")
    assert time.monotonic() - started < 30


# --- an interrupted simulate ------------------------------------------------------------

def _leftovers(parent):
    return sorted(p.name for p in parent.iterdir())


def test_interrupted_write_leaves_nothing(capsys, tmp_path, monkeypatch):
    def interrupted(*_args, **_kw):  # as Ctrl-C (or SIGTERM, mapped to it) between files
        raise KeyboardInterrupt

    monkeypatch.setattr(files, "write_truth_csv", interrupted)
    assert main(["simulate", "--out", str(tmp_path / "s")]) == 130
    assert capsys.readouterr().err == "interrupted\n"
    assert _leftovers(tmp_path) == []  # no session, no hidden partial directory


def test_a_failed_write_into_an_empty_directory_keeps_it_empty(capsys, tmp_path, monkeypatch):
    out = tmp_path / "s"
    out.mkdir()
    monkeypatch.setattr(files, "write_truth_csv",
                        lambda *a, **k: (_ for _ in ()).throw(OSError(28, "No space left")))
    assert main(["simulate", "--out", str(out)]) == 1
    assert capsys.readouterr().err == (f"handfuse-capture simulate: --out {out}: writing the "
                                       "session failed (No space left); nothing was written "
                                       "there\n")
    assert _leftovers(tmp_path) == ["s"] and _leftovers(out) == []


def test_an_empty_directory_is_replaced_keeping_its_permissions(tmp_path):
    out = tmp_path / "s"
    out.mkdir()
    os.chmod(out, 0o750)
    assert main(["simulate", "--out", str(out)]) == 0
    assert out.stat().st_mode & 0o777 == 0o750
    assert sorted(p.name for p in out.iterdir()) == sorted(files.SESSION_FILES)
    assert _leftovers(tmp_path) == ["s"]


def test_a_file_put_in_the_empty_directory_meanwhile_is_kept(capsys, tmp_path, monkeypatch):
    out = tmp_path / "s"
    out.mkdir()
    real = files.write_truth_csv

    def user_saves_a_file(path, truth):
        (out / "notes.txt").write_text("mine")
        real(path, truth)

    monkeypatch.setattr(files, "write_truth_csv", user_saves_a_file)
    err = _fails(capsys, "simulate", "--out", str(out))
    assert err.startswith(f"handfuse-capture simulate: --out {out}: cannot put the session "
                          "in place")
    assert _leftovers(out) == ["notes.txt"] and (out / "notes.txt").read_text() == "mine"
    assert _leftovers(tmp_path) == ["s"]


def test_sigterm_while_writing_leaves_no_session(tmp_path):
    """`timeout` stops simulate with SIGTERM while imu.csv is being written."""
    out = tmp_path / "s"
    proc = subprocess.Popen([sys.executable, "-m", "handfuse_app", "simulate", "--out",
                             str(out), "--duration-s", "3600"], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        partial = []
        while not partial and time.monotonic() < deadline and proc.poll() is None:
            partial = [p for p in tmp_path.glob(".s.*.partial") if (p / "imu.csv").exists()]
            time.sleep(0.02)
        assert partial, "simulate never started writing"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130 and err == "interrupted\n"
    assert _leftovers(tmp_path) == []


# --- repair of a file with nothing in it --------------------------------------------------

def test_repair_of_a_session_directory_says_what_repair_mends(capsys, tmp_path):
    # "cannot read the session (Is a directory)"
    assert main(["repair", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip().endswith(
        "is a directory; repair mends a session file (.xdf), and a directory's CSV files "
        "are read as they are")


def test_repair_of_a_file_with_no_stream_header(capsys, tmp_path):
    path = tmp_path / "t2.xdf"
    path.write_bytes(b"XDF:" + bytes(6))
    assert _fails(capsys, "repair", str(path)) == (
        f"handfuse-capture repair: {path}: nothing to salvage (no stream header in its "
        "10 bytes); no repaired copy written")
    assert _leftovers(tmp_path) == ["t2.xdf"]


def test_repair_of_streams_without_samples(capsys, tmp_path):
    path = tmp_path / "empty.xdf"
    writer = sx.SessionWriter(str(path))
    writer.add_stream(name="MotionNet", type="IMU", channels=sx.IMU_CHANNELS, rate_hz=200)
    writer.flush()
    writer.abandon()  # cut off before the first sample
    err = _fails(capsys, "repair", str(path))
    assert err.endswith("nothing to salvage (no samples in any stream in its "
                        f"{path.stat().st_size} bytes); no repaired copy written")
    assert _leftovers(tmp_path) == ["empty.xdf"]


def test_repair_of_an_intact_session_says_so_and_writes_nothing(capsys, tmp_path):
    path = tmp_path / "whole.xdf"
    writer = sx.SessionWriter(str(path))
    imu = writer.add_stream(name="MotionNet", type="IMU", channels=sx.IMU_CHANNELS, rate_hz=200)
    writer.append(imu, [1.0, 1.005], np.zeros((2, len(sx.IMU_CHANNELS))))
    writer.close()
    before = path.read_bytes()
    assert main(["repair", str(path), "--out", str(tmp_path / "copy.xdf")]) == 0
    captured = capsys.readouterr()
    assert captured.out == (f"{path}: intact (every stream closed with its footer, no damaged "
                            "or cut-off bytes): nothing to repair, nothing written\n")
    assert captured.err == ""
    assert _leftovers(tmp_path) == ["whole.xdf"] and path.read_bytes() == before


def test_repair_says_the_whole_samples_of_a_cut_off_chunk_are_kept(capsys, tmp_path):
    # it said "dropped 4163 cut-off bytes, salvaged 46 samples" of a copy that kept them
    path = tmp_path / "cut.xdf"
    writer = sx.SessionWriter(str(path))
    imu = writer.add_stream(name="MotionNet", type="IMU", channels=sx.IMU_CHANNELS, rate_hz=200)
    for start_s in (1.0, 1.25):
        writer.append(imu, start_s + np.arange(50) * 0.005,
                      np.zeros((50, len(sx.IMU_CHANNELS))))
        writer.flush()
    path.write_bytes(path.read_bytes()[:-300])  # the recorder stopped inside the last chunk
    assert main(["repair", str(path)]) == 0
    out = capsys.readouterr().out
    assert re.search(r"re-packed the \d+ whole samples of \d+ cut-off bytes \(the rest "
                     r"dropped\), closed 1 stream with a footer \(MotionNet: 96 samples\)\n$",
                     out), out


def _cut_after_one_sample(path):
    """A session file whose recorder stopped abruptly after one IMU sample."""
    writer = sx.SessionWriter(str(path))
    imu = writer.add_stream(name="MotionNet", type="IMU", channels=sx.IMU_CHANNELS, rate_hz=200)
    writer.append(imu, [1.0], np.zeros((1, len(sx.IMU_CHANNELS))))
    writer.flush()
    writer.abandon()
    return path


def test_repair_still_writes_a_copy_when_one_sample_survives(capsys, tmp_path):
    path = _cut_after_one_sample(tmp_path / "one.xdf")
    assert main(["repair", str(path)]) == 0
    out = capsys.readouterr().out
    assert "(MotionNet: 1 sample)" in out and "whole samples" not in out
    assert (tmp_path / "one.repaired.xdf").stat().st_size > path.stat().st_size


def test_repair_names_its_copy_as_xdf(capsys, tmp_path):
    path = _cut_after_one_sample(tmp_path / "cut.xdf")
    out = tmp_path / "cut.csv"
    assert _fails(capsys, "repair", str(path), "--out", str(out)) == (
        f"handfuse-capture repair: --out {out}: the file would hold XDF; name it "
        f"{tmp_path / 'cut.xdf'}")
    assert _leftovers(tmp_path) == ["cut.xdf"]


# --- a session file of 10 bytes, given to every command that reads one --------------------

@pytest.mark.parametrize("command", ["fuse", "export", "plot", "repair", "evaluate",
                                     "evaluate-truth", "record", "calibrate", "batch"])
def test_a_ten_byte_session_is_one_error_line_for_every_command(capsys, tmp_path, command):
    tiny = tmp_path / "tiny.xdf"
    tiny.write_bytes(b"XDF:\x01\x05\x01\x00<?")  # `head -c 10` of a real session
    (tmp_path / "traj.csv").write_text("t,x,y,z\n0,0,0,0\n1,0,0,0\n")
    (tmp_path / "truth.csv").write_text("t,x,y,z,pen\n0,0,0,0,1\n1,0,0,0,1\n")
    argv = {"fuse": ["fuse", str(tiny), "--out", str(tmp_path / "t.csv")],
            "export": ["export", str(tiny), "--png", str(tmp_path / "p.png")],
            "plot": ["plot", str(tiny), "--out", str(tmp_path / "f.png")],
            "repair": ["repair", str(tiny)],
            "evaluate": ["evaluate", str(tiny), str(tmp_path / "truth.csv")],
            "evaluate-truth": ["evaluate", str(tmp_path / "traj.csv"), str(tiny)],
            "record": ["record", "--imu", f"replay://{tiny}?speed=0", "--out",
                       str(tmp_path / "r.xdf"), "--duration", "1"],
            "calibrate": ["calibrate", "--from", str(tiny), "--profile", "p",
                          "--profiles-dir", str(tmp_path / "profiles")],
            "batch": ["export", "--batch", str(tiny), "--out-dir", str(tmp_path / "pages")],
            }[command]
    if command == "batch":  # one line per failed session, then the batch's summary
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err and err.count(str(tiny)) == 1
        return
    err = _fails(capsys, *argv)
    assert str(tiny) in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.xdf", "traj.csv", "truth.csv"]


# --- more of a new user's bad inputs ------------------------------------------------------

def test_a_failed_trajectory_write_keeps_the_old_file_and_is_one_line(capsys, tmp_path,
                                                                       monkeypatch):
    from handfuse_app import interchange

    session, out = tmp_path / "s", tmp_path / "t.csv"
    assert main(["simulate", "--out", str(session), "--duration-s", "5"]) == 0
    out.write_text("the user's earlier trajectory\n")
    real = interchange.write_trajectory_csv

    def disk_fills_up(path, *args, **kwargs):
        real(path, *args, **kwargs)  # half written, then the disk is full
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(interchange, "write_trajectory_csv", disk_fills_up)
    capsys.readouterr()
    # a full disk is the machine failing, not bad input: exit 1, still one line
    assert main(["fuse", str(session), "--out", str(out), "--force"]) == 1
    assert capsys.readouterr().err.strip().splitlines() == [
        f"handfuse-capture fuse: {out}: writing the CSV file failed (No space left on device)"]
    assert out.read_text() == "the user's earlier trajectory\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s", "t.csv"]  # no temporary


@pytest.mark.parametrize("argv", [["profile", "list"], ["profile", "show", "x"]])
def test_profiles_dir_that_is_a_file_is_named(capsys, tmp_path, argv):
    a_file = tmp_path / "notes.txt"
    a_file.write_text("")
    assert _fails(capsys, *argv, "--profiles-dir", str(a_file)) == (
        f"handfuse-capture profile: --profiles-dir {a_file}: is not a directory")


def test_calibrate_refuses_a_profiles_dir_below_a_file_before_the_wizard(capsys, tmp_path):
    # It ran the nine poses, then mkdir failed: a NotADirectoryError traceback.
    a_file = tmp_path / "notes.txt"
    a_file.write_text("")
    assert _fails(capsys, "calibrate", "--device", "sim://nine-pose?speed=1000", "--yes",
                  "--profile", "a", "--profiles-dir", str(a_file / "profiles")) == (
        f"handfuse-capture calibrate: --profiles-dir {a_file / 'profiles'}: {a_file} is not "
        "a directory")
    assert "Pose 1" not in capsys.readouterr().out


def test_a_profile_directory_that_cannot_be_made_is_one_line(tmp_path, monkeypatch):
    from pathlib import Path

    from handfuse_app.errors import UsageError
    from profiles import store
    from profiles.schema import Profile

    def refused(self, *args, **kwargs):  # as mkdir in /proc, or without permission
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "mkdir", refused)
    with pytest.raises(UsageError, match=r"a.yaml: cannot write the profile file \(Permission"):
        store.write_profile(Profile(name="a"), tmp_path / "profiles")


@pytest.mark.parametrize("command", ["fuse", "record"])
def test_an_empty_profile_name_is_refused_not_taken_for_none(capsys, tmp_path, command):
    session, out = tmp_path / "s", tmp_path / "out"
    assert main(["simulate", "--out", str(session), "--duration-s", "3"]) == 0
    argv = {"fuse": ["fuse", str(session), "--out", f"{out}.csv"],
            "record": ["record", "--imu", "sim://writing", "--out", f"{out}.xdf",
                       "--duration", "0.5", "--quiet"]}[command]
    capsys.readouterr()
    assert _fails(capsys, *argv, "--profile", "", "--profiles-dir", str(tmp_path)) == (
        f"handfuse-capture {command}: profile name '': use letters, digits, '_', '.', '-' "
        "(at most 64, not starting with '.' or '-')")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s"]


_AVERAGED = ("(a pose is averaged over at least the 1-s window that finds the sensor still; "
             "fewer samples leave too much noise in the fit)")


@pytest.mark.parametrize("flag, value, message", [
    ("--poses", "1000000", "--poses: between 9 and 100, got 1000000"),
    ("--poses", "8", "--poses: between 9 and 100, got 8"),
    ("--capture-s", "inf", f"--capture-s: must be between 1 and 600 s, got inf {_AVERAGED}"),
    ("--capture-s", "nan", f"--capture-s: must be between 1 and 600 s, got nan {_AVERAGED}"),
    # 0.01 s saved a calibration: a capture shorter than the stillness window cannot be had
    ("--capture-s", "0.01", f"--capture-s: must be between 1 and 600 s, got 0.01 {_AVERAGED}"),
    ("--capture-s", "0.99", f"--capture-s: must be between 1 and 600 s, got 0.99 {_AVERAGED}"),
])
def test_calibrate_wizard_flags_are_bounded(capsys, tmp_path, flag, value, message):
    assert _fails(capsys, "calibrate", "--device", "sim://nine-pose", "--profile", "p",
                  "--profiles-dir", str(tmp_path), flag, value) == \
        f"handfuse-capture calibrate: {message}"


def test_calibrate_rate_is_bounded(capsys, tmp_path):
    # 1e9 Hz was taken ("assuming 1e+09 Hz"), then the data blamed: "found 0 distinct poses"
    assert _fails(capsys, "calibrate", "--from", str(tmp_path / "session.csv"), "--profile",
                  "p", "--profiles-dir", str(tmp_path), "--yes", "--rate-hz", "1e9") == \
        ("handfuse-capture calibrate: --rate-hz: must be at most 10000 Hz (a wrist IMU samples "
         "at 50-1000 Hz), got 1e9")
    assert _fails(capsys, "calibrate", "--from", str(tmp_path / "session.csv"), "--profile",
                  "p", "--profiles-dir", str(tmp_path), "--yes", "--rate-hz", "-5") == \
        "handfuse-capture calibrate: --rate-hz: must be a positive number, got -5"


@pytest.mark.parametrize("source, flag, value, other", [
    ("--device", "--rate-hz", "100", "--from"),
    ("--device", "--acc-lsb-per-g", "2048", "--from"),
    ("--device", "--gyro-lsb-per-dps", "16.4", "--from"),
    ("--from", "--poses", "12", "--device"),
    ("--from", "--capture-s", "5", "--device"),
])
def test_calibrate_flags_of_the_other_source_are_refused(capsys, tmp_path, source, flag, value,
                                                         other):
    given = "sim://nine-pose?speed=50" if source == "--device" else str(tmp_path / "imu.csv")
    assert _fails(capsys, "calibrate", source, given, "--profile", "p", "--profiles-dir",
                  str(tmp_path), "--yes", flag, value) == \
        f"handfuse-capture calibrate: {flag}: only used with {other}"
    assert list(tmp_path.iterdir()) == []  # nothing saved


def test_an_empty_session_file_and_a_file_as_simulate_out_say_what_they_are(capsys, tmp_path):
    empty = tmp_path / "empty.xdf"
    empty.write_bytes(b"")
    assert "the file is empty (0 bytes)" in _fails(capsys, "fuse", str(empty), "--out",
                                                   str(tmp_path / "t.csv"))
    a_file = tmp_path / "s.xdf"
    a_file.write_bytes(b"keep")
    assert "is a file; a session is written into a new or empty directory" in _fails(
        capsys, "simulate", "--out", str(a_file))
    assert a_file.read_bytes() == b"keep"


@pytest.mark.parametrize("note", ["", "  "])
def test_record_refuses_an_empty_note(capsys, tmp_path, note):
    # record --note "" recorded a marker 'note: ' (a blank line typed on stdin is skipped)
    out = tmp_path / "s.xdf"
    assert _fails(capsys, "record", "--imu", "sim://writing", "--out", str(out),
                  "--duration", "1", "--quiet", "--no-live", "--note", "start", "--note",
                  note) == "handfuse-capture record: --note: empty; give the note's text"
    assert not out.exists()
