"""`calibrate --from`: simulated sessions with known errors, and imucal's real session."""

import io
import json
import re
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from handfuse_app.calibration.fit import rms_norm_error_mg
from handfuse_app.calibration.simulate import (nine_pose_ups, random_sensor_errors,
                                               simulate_session)
from handfuse_app.calibration.static import find_static_segments
from handfuse_app.cli import main
from handfuse_app.interchange import write_imu_csv
from profiles import store

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
IMUCAL = DATA / "imucal"
needs_imucal = pytest.mark.skipif(not (IMUCAL / "annotated_session.csv").is_file(),
                                  reason=f"real imucal data not found at {IMUCAL}")
# imucal's session: a BMI160-class board, +-16 g (2048 counts/g), +-2000 deg/s (16.4 per deg/s).
IMUCAL_GYRO_LSB_PER_DPS = 16.4


def _typing(monkeypatch, text):
    monkeypatch.setattr(sys, "stdin", io.StringIO(text))


def _session_csv(tmp_path, seed, **kwargs):
    truth = random_sensor_errors(np.random.default_rng(seed))
    imu = simulate_session(errors=truth, ups=nine_pose_ups(extra=0, **kwargs), seed=seed,
                           hold_s=4.0)
    path = tmp_path / f"imu_{seed}.csv"
    write_imu_csv(path, imu)
    return truth, path


@pytest.mark.parametrize("seed", [11, 12])
def test_from_simulated_session_recovers_the_truth(tmp_path, capsys, seed):
    truth, path = _session_csv(tmp_path, seed)
    code = main(["calibrate", "--from", str(path), "--profile", "sim", "--serial", "SIM1",
                 "--profiles-dir", str(tmp_path / "p"), "--yes"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "9 distinct poses" in out and "Frosio 9-parameter" in out
    cal = store.resolve_calibration("sim", str(tmp_path / "p"), "SIM1")
    assert np.max(np.abs(cal.offset_g - truth.offset_g)) < 0.001
    assert np.max(np.abs(cal.scale - truth.scale)) < 0.001
    assert np.max(np.abs(cal.gyro_bias_dps - truth.gyro_bias_dps)) < 0.05

    # The saved profile brings an unseen static recording of the same board to 1 g.
    check = simulate_session(errors=truth, ups=list(np.random.default_rng(seed).normal(
        size=(10, 3))), seed=seed + 100, hold_s=3.0)
    segments = find_static_segments(check)
    means = np.array([cal.apply_acc(check.acc_g[s.start:s.stop]).mean(axis=0)
                      for s in segments])
    assert len(segments) == 10 and rms_norm_error_mg(means) < 2.0


def test_a_repeated_pose_in_a_recording_counts_once(tmp_path, capsys):
    _, path = _session_csv(tmp_path, 13, repeat=5)
    code = main(["calibrate", "--from", str(path), "--profile", "sim",
                 "--profiles-dir", str(tmp_path / "p"), "--yes"])
    out = capsys.readouterr().out
    assert code == 0 and "10 static segments, 1 dropped as repeats" in out


def test_pose_times_count_from_the_recording_start(tmp_path, capsys):
    # a session file's times are its host's LSL clock: the poses are listed from its start
    truth = random_sensor_errors(np.random.default_rng(15))
    imu = simulate_session(errors=truth, ups=nine_pose_ups(extra=0), seed=15, hold_s=4.0)
    path = tmp_path / "late.csv"
    write_imu_csv(path, replace(imu, t_s=imu.t_s + 47848.0))
    code = main(["calibrate", "--from", str(path), "--profile", "sim",
                 "--profiles-dir", str(tmp_path / "p"), "--yes"])
    out = capsys.readouterr().out
    assert code == 0, out
    starts = [float(m.group(1)) for m in re.finditer(r"^  pose \d+: ([0-9.]+)-", out, re.M)]
    assert len(starts) == 9 and 0.0 <= min(starts) < max(starts) < imu.t_s[-1] - imu.t_s[0]


@pytest.mark.parametrize("typed, ending", [
    ("n\n", "? [y/N] n\nNothing saved.\n"),  # asked and answered
    # a script got the question, "Nothing saved." and exit 1, but not how to save
    ("", "? [y/N] \nNothing saved: no terminal to ask at; add --yes to save without asking.\n"),
])
def test_not_saving_saves_nothing_and_says_how_to(tmp_path, capsys, monkeypatch, typed, ending):
    _, path = _session_csv(tmp_path, 14)
    _typing(monkeypatch, typed)
    code = main(["calibrate", "--from", str(path), "--profile", "sim",
                 "--profiles-dir", str(tmp_path / "p")])
    out = capsys.readouterr().out
    assert code == 1 and out.endswith(ending)
    assert not (tmp_path / "p").exists()


def test_the_wizard_without_a_terminal_or_yes_is_refused_before_the_poses(tmp_path, capsys,
                                                                         monkeypatch):
    # nine poses taken (minutes with a real board), then "Nothing saved: no terminal to ask at"
    _typing(monkeypatch, "")
    code = main(["calibrate", "--device", "sim://nine-pose?speed=1000", "--profile", "alice",
                 "--profiles-dir", str(tmp_path / "p")])
    captured = capsys.readouterr()
    assert code == 2 and "Pose 1" not in captured.out
    assert captured.err == ("handfuse-capture calibrate: --device: no terminal to ask at the "
                            "end whether to save the calibration; add --yes to save a good fit "
                            "without asking\n")
    assert not (tmp_path / "p").exists()


def test_from_a_recorded_session_files_it_under_the_boards_serial(tmp_path, capsys):
    session = tmp_path / "cal.xdf"
    assert main(["record", "--imu", "sim://nine-pose?seed=8&extra=0&speed=50",
                 "--out", str(session)]) == 0
    capsys.readouterr()
    code = main(["calibrate", "--from", str(session), "--profile", "rec", "--yes",
                 "--profiles-dir", str(tmp_path / "p")])
    assert code == 0, capsys.readouterr().out
    cal = store.resolve_calibration("rec", str(tmp_path / "p"), "SIM9P008")
    truth = random_sensor_errors(np.random.default_rng(8))
    assert np.max(np.abs(cal.offset_g - truth.offset_g)) < 0.001
    assert np.max(np.abs(cal.scale - truth.scale)) < 0.001


@pytest.mark.parametrize("serial, problem", [("MN#2", "has a '#'"), ("", "empty"),
                                             (" MN1", "blank at an end")])
def test_a_serial_no_selector_could_name_is_refused(tmp_path, capsys, serial, problem):
    # 'MN#2' was saved, and alice@MN#2 then read as board 'MN', calibration '2'.
    code = main(["calibrate", "--device", "sim://nine-pose?speed=1000", "--yes",
                 "--profile", "alice", "--profiles-dir", str(tmp_path), "--serial", serial])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and problem in err
    assert err.startswith(f"handfuse-capture calibrate: --serial {serial!r}: ")
    assert not list(tmp_path.iterdir())


def test_a_kinect_url_given_as_the_device_is_refused_in_one_line(tmp_path, capsys):
    # it showed 'Pose 1 of 9' and ended in "AttributeError: 'KinectStream' object has no
    # attribute 'acc_g'"
    code = main(["calibrate", "--device", "sim://writing?stream=kinect", "--yes",
                 "--profile", "eve", "--profiles-dir", str(tmp_path)])
    captured = capsys.readouterr()
    assert code == 2 and "Pose 1" not in captured.out
    assert captured.err == ("handfuse-capture calibrate: --device sim://writing?stream=kinect: "
                            "is a Kinect stream, not an IMU (the same simulation's IMU: "
                            "sim://writing)\n")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("source", ["--device", "--from"])
def test_the_bundled_profiles_name_is_refused_before_the_poses(tmp_path, capsys, source):
    given = "sim://nine-pose?speed=1000" if source == "--device" else \
        str(_session_csv(tmp_path, 16)[1])
    code = main(["calibrate", source, given, "--yes", "--profile", "default",
                 "--profiles-dir", str(tmp_path / "p")])
    out, err = _one_stderr_line(capsys)
    assert code == 2 and err == (
        "handfuse-capture calibrate: --profile default: 'default' is the profile bundled with "
        "handfuse: identity calibration (no offset, unit scale, no gyro bias), for any "
        "board; a calibration saved under its name would hide it from every other board: "
        "choose another name")
    assert "Pose 1" not in out and "pose 1:" not in out  # neither wizard nor fit ran
    assert not (tmp_path / "p").exists()
    assert main(["profile", "list", "--profiles-dir", str(tmp_path / "p")]) == 0
    assert "default (bundled)" in capsys.readouterr().out


def test_a_damaged_profile_is_named_before_the_poses(tmp_path, capsys):
    (tmp_path / "carol.yaml").write_text("schema_version: 1\ndevices: [\n")
    code = main(["calibrate", "--device", "sim://nine-pose?speed=1000", "--yes",
                 "--profile", "carol", "--profiles-dir", str(tmp_path)])
    out, err = capsys.readouterr()
    assert code == 2 and err.strip().splitlines() == [
        f"handfuse-capture calibrate: {tmp_path / 'carol.yaml'}: profile is not valid YAML "
        "at line 3: expected the node content, but found the end of the file"]
    assert "Pose 1" not in out  # the user was not asked for the nine poses first


def test_missing_file_is_a_one_line_error(tmp_path, capsys):
    code = main(["calibrate", "--from", str(tmp_path / "nope.csv"), "--profile", "x",
                 "--profiles-dir", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and "nope.csv" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("rows, rate_hz", [(50, "204.8"), (2000, "1e4")])
def test_raw_counts_shorter_than_one_stillness_window_find_no_pose(tmp_path, capsys, rows,
                                                                   rate_hz):
    # The gyro threshold of raw counts was a percentile of no windows: an IndexError.
    path = tmp_path / "annotated.csv"
    lines = ["part,samples,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z"]
    lines += [f"x_p,{i},2048,{i % 3},-5,{i % 2},0,1" for i in range(rows)]
    path.write_text("\n".join(lines) + "\n")
    code = main(["calibrate", "--from", str(path), "--rate-hz", rate_hz, "--profile", "x",
                 "--profiles-dir", str(tmp_path), "--yes"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "annotated.csv: found 0 distinct static poses" in err


@pytest.mark.parametrize("header, row", [
    ("t,ax,ay,az,gx,gy,gz", "0,0,0,1,0,0,0"),
    ("part,samples,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z", "x_p,0,2048,0,0,0,0,0")])
def test_a_recording_of_one_sample_is_one_line(tmp_path, capsys, header, row):
    # one sample has no sample rate: the stillness window was NaN samples long, a traceback
    path = tmp_path / "one.csv"
    path.write_text(f"{header}\n{row}\n")
    code = main(["calibrate", "--from", str(path), "--profile", "x", "--yes",
                 "--profiles-dir", str(tmp_path / "p")])
    _, err = _one_stderr_line(capsys)
    assert code == 2 and err == (f"handfuse-capture calibrate: {path}: only 1 IMU sample; "
                                 "each pose needs a few seconds of them, held still")


def _ferraris_comparable(cal_json, *, acc_lsb_per_g):
    """imucal's Ferraris model, acc_ms2 = R^-1 K^-1 (counts - b), as per-axis offset in g and
    per-axis scale on readings in g (v = counts / lsb): a_g = (lsb / grav) R^-1 K^-1 (v - b/lsb),
    with imucal's grav = 9.81 m/s^2."""
    k = np.array(cal_json["K_a"])
    r = np.array(cal_json["R_a"])
    matrix = acc_lsb_per_g / 9.81 * np.linalg.inv(r) @ np.linalg.inv(k)
    return np.array(cal_json["b_a"]) / acc_lsb_per_g, np.diag(matrix)


@needs_imucal
def test_imucal_session_offers_and_matches_the_six_parameter_fit(tmp_path, capsys,
                                                                 monkeypatch):
    _typing(monkeypatch, "y\ny\n")
    code = main(["calibrate", "--from", str(IMUCAL / "annotated_session.csv"),
                 "--profile", "imucal", "--profiles-dir", str(tmp_path),
                 "--gyro-lsb-per-dps", str(IMUCAL_GYRO_LSB_PER_DPS)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "raw counts" in out and "assuming 2048 counts per g" in out
    assert "6 poses cannot determine the full" in out and "six-parameter" in out
    cal = store.resolve_calibration("imucal", str(tmp_path))
    ferraris = json.loads((IMUCAL / "example_cal.json").read_text())
    offset_g, scale = _ferraris_comparable(ferraris, acc_lsb_per_g=2048.0)
    # Tolerances: both fit the same six poses, but imucal averages its hand-labelled regions
    # while we average automatically found static segments (0.25 s trimmed at each end), and
    # Ferraris takes each axis from the +/- pose difference, neglecting the 2-3 % off-axis
    # components of the readings that our |S (v - O)| = 1 g fit includes. Both effects are
    # second order in the misalignment: ~0.5 mg in offset, ~5e-4 in scale; we allow twice.
    np.testing.assert_allclose(cal.offset_g, offset_g, atol=0.001)  # 1 mg
    np.testing.assert_allclose(np.diag(cal.scale), scale, atol=0.001)
    assert np.count_nonzero(cal.scale - np.diag(np.diag(cal.scale))) == 0
    # Gyro bias: both are means over the static poses; 0.01 deg/s = 0.16 counts.
    bias_dps = np.array(ferraris["b_g"]) / IMUCAL_GYRO_LSB_PER_DPS
    np.testing.assert_allclose(cal.gyro_bias_dps, bias_dps, atol=0.01)
    # The uncalibrated readings are much further from imucal's answer than our fit is.
    assert np.max(np.abs(offset_g)) > 0.01 and np.max(np.abs(scale - 1.0)) > 0.01


@needs_imucal
def test_imucal_session_without_gyro_units_still_calibrates_the_accelerometer(tmp_path,
                                                                             capsys,
                                                                             monkeypatch):
    _typing(monkeypatch, "y\ny\n")
    code = main(["calibrate", "--from", str(IMUCAL / "annotated_session.csv"),
                 "--profile", "imucal", "--profiles-dir", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0 and "gyroscope in raw counts of unknown sensitivity" in out
    assert store.resolve_calibration("imucal", str(tmp_path)).gyro_bias_dps.tolist() == [0, 0, 0]


@needs_imucal
def test_imucal_session_refused_for_the_nine_parameter_model(tmp_path, capsys):
    code = main(["calibrate", "--from", str(IMUCAL / "annotated_session.csv"),
                 "--profile", "imucal", "--profiles-dir", str(tmp_path), "--model", "frosio9"])
    err = capsys.readouterr().err
    assert code == 2 and "found 6 distinct static poses" in err and "at least 9" in err


def _one_stderr_line(capsys):
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1 and "Traceback" not in captured.err, captured.err
    return captured.out, captured.err.strip()


@needs_imucal
def test_six_poses_without_accepting_the_smaller_fit_is_bad_input(tmp_path, capsys,
                                                                  monkeypatch):
    """No answer (a script, stdin at its end): the six-pose session supports no fit the
    user accepted; exit 2, one line saying what is missing and what to do."""
    _typing(monkeypatch, "")
    source = IMUCAL / "annotated_session.csv"
    code = main(["calibrate", "--from", str(source), "--profile", "imucal",
                 "--profiles-dir", str(tmp_path)])
    out, err = _one_stderr_line(capsys)
    assert code == 2
    assert err.startswith(f"handfuse-capture calibrate: {source}: 6 poses cannot determine")
    assert "nothing saved" in err and "nine or more" in err and "--model axis6" in err
    assert "pose 6:" in out and "six-parameter" in out  # what was found is still shown
    assert not list(tmp_path.iterdir())


def test_a_fit_too_poor_to_save_is_bad_input(tmp_path, capsys):
    truth = random_sensor_errors(np.random.default_rng(21))
    imu = simulate_session(errors=truth, ups=nine_pose_ups(extra=3), seed=21, hold_s=4.0)
    segments = find_static_segments(imu)
    moved = segments[3]  # one of 12 poses reads 3 % too much: no ellipsoid fits them all
    imu.acc_g[moved.start:moved.stop] *= 1.03
    path = tmp_path / "imu.csv"
    write_imu_csv(path, imu)
    code = main(["calibrate", "--from", str(path), "--profile", "sim", "--yes",
                 "--profiles-dir", str(tmp_path / "p")])
    out, err = _one_stderr_line(capsys)
    assert code == 2 and "This calibration is NOT saved:" in out
    assert err.startswith(f"handfuse-capture calibrate: {path}: calibration not saved: ")
    assert not (tmp_path / "p" / "sim.yaml").exists()


def test_axis6_on_a_sensor_with_cross_axis_errors_points_to_the_full_model(tmp_path, capsys):
    # it said a pose had probably moved, though the same poses fit the full model to 0.05 mg
    truth = random_sensor_errors(np.random.default_rng(22))
    imu = simulate_session(errors=truth, ups=nine_pose_ups(extra=5), seed=22, hold_s=4.0)
    path = tmp_path / "imu.csv"
    write_imu_csv(path, imu)
    code = main(["calibrate", "--from", str(path), "--profile", "sim", "--yes", "--model",
                 "axis6", "--profiles-dir", str(tmp_path / "p")])
    _, err = _one_stderr_line(capsys)
    assert code == 2 and "moved" not in err, err
    assert re.fullmatch(rf"handfuse-capture calibrate: {re.escape(str(path))}: calibration not "
                        r"saved: residual [0-9.]+ mg RMS is above 3 mg with --model axis6, "
                        r"which has no cross-axis terms; the full model \(frosio9\) fits "
                        r"these poses to 0\.0[0-9] mg: leave --model out", err), err
    assert main(["calibrate", "--from", str(path), "--profile", "sim", "--yes",
                 "--profiles-dir", str(tmp_path / "p")]) == 0


def test_the_wizard_with_axis6_names_the_missing_cross_axis_terms(tmp_path, capsys):
    code = main(["calibrate", "--device", "sim://nine-pose?speed=1000", "--yes", "--model",
                 "axis6", "--profile", "w", "--profiles-dir", str(tmp_path)])
    _, err = _one_stderr_line(capsys)
    assert code == 2 and "with --model axis6, which has no cross-axis terms: " in err, err
    assert "leave --model out for the full model (frosio9)" in err
    assert not list(tmp_path.iterdir())


def test_a_capture_too_short_to_average_saves_nothing(tmp_path, capsys):
    """--capture-s 0.01 saved a calibration (the 1-s stillness window was averaged instead)."""
    profiles = tmp_path / "profiles"
    assert main(["calibrate", "--device", "sim://nine-pose?speed=50", "--capture-s", "0.01",
                 "--yes", "--profile", "x", "--profiles-dir", str(profiles)]) == 2
    _, err = _one_stderr_line(capsys)
    assert err.startswith("handfuse-capture calibrate: --capture-s: must be between 1 and "
                          "600 s, got 0.01 (a pose is averaged over at least the 1-s window")
    assert not profiles.exists()


def test_the_shortest_capture_is_the_stillness_window():
    """--capture-s's minimum is the window the wizard finds a pose still over: that window
    is captured anyway, so a shorter capture could not be what was asked."""
    from handfuse_app.calibration.static import Stillness
    from handfuse_app.commands.calibrate import MIN_CAPTURE_S

    assert MIN_CAPTURE_S == Stillness().window_s


def test_a_session_whose_imu_stream_is_empty_says_so(tmp_path, capsys):
    # a recorder that heard nothing from its board writes the stream without samples:
    # "has no IMU stream" sent the user looking for a stream that is there
    from handfuse_app import session_xdf as sx

    path = tmp_path / "empty.xdf"
    writer = sx.SessionWriter(str(path))
    writer.add_stream(name="MotionNet", type="IMU", channels=sx.IMU_CHANNELS, rate_hz=200)
    writer.close()
    code = main(["calibrate", "--from", str(path), "--profile", "x", "--yes",
                 "--profiles-dir", str(tmp_path / "p")])
    _, err = _one_stderr_line(capsys)
    assert code == 2 and err == (f"handfuse-capture calibrate: {path}: its IMU stream holds "
                                 "no samples to calibrate from")


def test_a_replay_that_ends_before_the_poses_points_to_from(tmp_path, capsys):
    # 'the device stopped after 0 of 9 poses' of a replay at speed=0, which arrives in one
    # batch; calibrate --from reads the same recording whole
    session = tmp_path / "np.xdf"
    assert main(["record", "--imu", "sim://nine-pose?speed=1000", "--out", str(session),
                 "--quiet"]) == 0
    capsys.readouterr()
    code = main(["calibrate", "--device", f"replay://{session}?speed=0", "--yes",
                 "--profile", "zed", "--profiles-dir", str(tmp_path / "p")])
    err = capsys.readouterr().err
    assert code == 1 and err.rstrip().endswith(
        f"the device stopped after 0 of 9 poses; a recording calibrates with --from {session}")


@pytest.mark.parametrize("name, twin", [("Alice", "alice"), ("DEFAULT", "default")])
def test_a_name_differing_only_in_case_from_a_profile_is_refused(tmp_path, capsys, name, twin):
    # 'alice' and 'Alice' were two profiles (one file on macOS and Windows); 'DEFAULT' was
    # taken while 'default' was refused
    directory = tmp_path / "p"
    _, path = _session_csv(tmp_path, 13)
    assert main(["calibrate", "--from", str(path), "--profile", "alice", "--yes",
                 "--profiles-dir", str(directory)]) == 0
    capsys.readouterr()
    before = sorted(p.name for p in directory.iterdir())
    code = main(["calibrate", "--from", str(path), "--profile", name, "--yes",
                 "--profiles-dir", str(directory)])
    err = capsys.readouterr().err
    assert code == 2 and err == (f"handfuse-capture calibrate: --profile {name}: profile "
                                 f"'{twin}' exists, and names that differ only in case are one "
                                 f"file on macOS and Windows: use '{twin}' or another name\n")
    assert sorted(p.name for p in directory.iterdir()) == before


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc (no file "
                    "can be made there, even by root)")
def test_a_profile_directory_that_cannot_be_made_is_refused_before_the_poses(
        tmp_path, capsys, monkeypatch):
    """--profiles-dir /proc/x/profiles: the wizard took all nine poses, then
    '/proc/x/profiles/alice.yaml: cannot write the profile file', the fit lost."""
    import drivers.registry

    def poses_began(url):
        raise AssertionError(f"{url} opened: the poses began")

    monkeypatch.setattr(drivers.registry, "open_driver", poses_began)
    assert main(["calibrate", "--device", "sim://nine-pose", "--profile", "alice", "--yes",
                 "--profiles-dir", "/proc/x/profiles"]) == 2
    err = capsys.readouterr().err
    assert err == ("handfuse-capture calibrate: profile directory /proc/x/profiles: cannot be "
                   "made in /proc (No such file or directory)\n")


@pytest.mark.parametrize("lsb_per_g, reads", [("2048", "0.000487 g"), ("0.05", "20 g")])
def test_a_sensitivity_that_does_not_give_1_g_names_the_flag(tmp_path, capsys, lsb_per_g,
                                                             reads):
    """--acc-lsb-per-g 2048 on readings already in g: 'found 0 distinct static poses; the
    fit needs at least 6 (hold each orientation still for a few seconds)'."""
    _, path = _session_csv(tmp_path, 16)  # in g
    code = main(["calibrate", "--from", str(path), "--profile", "sim", "--yes",
                 "--acc-lsb-per-g", lsb_per_g, "--profiles-dir", str(tmp_path / "p")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.splitlines()) == 1, err
    assert err.startswith(f"handfuse-capture calibrate: --acc-lsb-per-g {lsb_per_g}: {path} "
                          f"then reads a median |a| of {reads}, not about 1 g"), err


def test_ctrl_c_during_the_poses_says_nothing_was_saved(tmp_path):
    """'interrupted' alone left a user looking for a half-written profile."""
    import signal
    import subprocess
    import time

    proc = subprocess.Popen(
        [sys.executable, "-m", "handfuse_app", "calibrate", "--device", "sim://nine-pose",
         "--yes", "--profile", "alice", "--profiles-dir", str(tmp_path / "profiles")],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    line = ""
    while "Pose 1" not in line and time.monotonic() < deadline:  # the wizard is under way
        line = proc.stdout.readline()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert err.splitlines()[-1] == "interrupted: nothing saved"
    assert not (tmp_path / "profiles" / "alice.yaml").exists()
