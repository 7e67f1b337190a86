"""Profile files: validation on load, atomic writes, choosing a calibration, the CLI."""

import json
import os

import numpy as np
import pytest
import yaml

from handfuse_app.cli import main
from handfuse_app.errors import ConfigError, UsageError
from profiles import store
from profiles.calibration import ImuCalibration
from profiles.schema import SCHEMA_VERSION, CalibrationRecord, parse_profile


def _record(date, offset=0.01, bias=0.5):
    scale = np.array([[1.02, 0.004, 0.0], [0.004, 0.99, -0.002], [0.0, -0.002, 1.01]])
    cal = ImuCalibration(np.array([offset, -0.02, 0.03]), scale, np.array([bias, -1.0, 2.0]))
    return CalibrationRecord(date=date, calibration=cal, model="frosio9", poses=9,
                             residual_mg=0.05, residual_before_mg=40.0, source="test")


def _valid_doc():
    return {"schema_version": 1, "name": "alice", "devices": {"MN1": [{
        "date": "2026-12-01T10:00:00Z", "model": "frosio9", "poses": 9,
        "accelerometer": {"offset_g": [0.01, 0.0, 0.0],
                          "scale": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]},
        "gyroscope": {"bias_dps": [0.1, 0.2, 0.3]}}]}}


def test_add_and_resolve_round_trip_exactly(tmp_path):
    first, second = _record("2026-12-01T10:00:00Z", 0.01), _record("2026-12-02T10:00:00Z", 0.02)
    store.add_calibration("alice", serial="MN1", record=first, directory=tmp_path)
    path = store.add_calibration("alice", serial="MN1", record=second, directory=tmp_path)
    assert path == tmp_path / "alice.yaml"
    newest = store.resolve_calibration("alice", str(tmp_path), "MN1")
    np.testing.assert_array_equal(newest.offset_g, second.calibration.offset_g)  # float repr
    np.testing.assert_array_equal(newest.scale, second.calibration.scale)
    older = store.resolve_calibration("alice#1", str(tmp_path))
    assert older.offset_g[0] == 0.01  # older calibrations are kept and can be named
    by_date = store.resolve_calibration("alice@MN1#2026-12-01", str(tmp_path))
    assert by_date.offset_g[0] == 0.01
    assert not list(tmp_path.glob(".*.tmp"))  # the temporary file was renamed away


def test_no_name_is_identity_and_unknown_name_says_where_it_looked(tmp_path):
    assert store.resolve_calibration(None, str(tmp_path)).is_identity
    with pytest.raises(ConfigError, match=f"'bob' in {tmp_path}"):
        store.resolve_calibration("bob", str(tmp_path))


def test_bundled_default_is_the_identity_for_any_board(tmp_path):
    assert store.resolve_calibration("default", str(tmp_path), "ANY123").is_identity
    with pytest.raises(ConfigError, match="bundled"):
        store.delete_profile("default", tmp_path)


def test_no_calibration_is_added_under_a_bundled_profiles_name(tmp_path):
    # it was: default.yaml of one board hid the identity, and every other board then found
    # "no calibration for device ..." in 'default'
    with pytest.raises(UsageError, match="'default' is the profile bundled with handfuse"):
        store.add_calibration("default", serial="MN1", record=_record("2026-12-01T00:00:00Z"),
                              directory=tmp_path)
    assert not list(tmp_path.iterdir())
    assert store.resolve_calibration("default", str(tmp_path), "MN2").is_identity


def test_environment_variable_and_flag_choose_the_directory(tmp_path, monkeypatch):
    monkeypatch.setenv(store.ENV_VAR, str(tmp_path / "env"))
    assert store.profiles_directory(None) == tmp_path / "env"
    assert store.profiles_directory(str(tmp_path / "flag")) == tmp_path / "flag"
    monkeypatch.delenv(store.ENV_VAR)
    assert store.profiles_directory(None).name == "profiles"  # platformdirs' config dir


def test_device_choice(tmp_path):
    store.add_calibration("alice", serial="MN1", record=_record("2026-12-01T00:00:00Z"),
                          directory=tmp_path)
    store.add_calibration("alice", serial="MN2", record=_record("2026-12-02T00:00:00Z", 0.04),
                          directory=tmp_path)
    assert store.resolve_calibration("alice", str(tmp_path), "MN2").offset_g[0] == 0.04
    with pytest.raises(ConfigError, match="several devices"):
        store.resolve_calibration("alice", str(tmp_path))
    with pytest.raises(ConfigError, match="no calibration for device 'MN9'") as info:
        store.resolve_calibration("alice", str(tmp_path), "MN9")
    # the way on: a simulated nine-pose board (SIM9P000) is not the writing one (SIM00001)
    assert str(info.value).endswith("(has: MN1, MN2); calibrate this board, or name "
                                    "another's as alice@MN1")
    with pytest.raises(ConfigError, match="no calibration #5 for device 'MN1', which has 1"):
        store.resolve_calibration("alice@MN1#5", str(tmp_path))


@pytest.mark.parametrize("which", ["-1", "0", "3", "x", "2027"])
def test_a_calibration_number_that_names_none_says_what_n_means(tmp_path, capsys, which):
    # '#-1' said "has no calibration dated '-1...'": neither what #N is nor how many there are
    for date in ("2026-12-01T00:00:00Z", "2026-12-02T00:00:00Z"):
        store.add_calibration("alice", serial="MN1", record=_record(date), directory=tmp_path)
    assert main(["profile", "show", f"alice#{which}", "--profiles-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err == (f"handfuse-capture profile: profile 'alice' ({tmp_path / 'alice.yaml'}): "
                   f"no calibration #{which} for device 'MN1', which has 2: #N is the N-th, "
                   "#1 the oldest to #2 the newest, or the start of one's date "
                   "(#2026-12-02)\n")
    with pytest.raises(ConfigError, match=r"which has 1: #N is the N-th \(#1 here\), or the "
                                          r"start of its date \(#2026-01-01\)"):
        store.resolve_calibration(f"default#{which}", str(tmp_path))


@pytest.mark.parametrize("mutate, key, message", [
    (lambda d: d.update(colour="red"), "colour", "unknown key"),
    (lambda d: d["devices"]["MN1"][0]["accelerometer"].update(offset_g=[0.0, 0.0]),
     "devices.MN1[0].accelerometer.offset_g", "shape"),
    (lambda d: d["devices"]["MN1"][0]["accelerometer"].update(offset_g=[0.0, float("nan"), 0]),
     "devices.MN1[0].accelerometer.offset_g", "not finite"),
    (lambda d: d["devices"]["MN1"][0]["accelerometer"].update(offset_g=[0.9, 0.0, 0.0]),
     "offset_g", "plausible"),
    (lambda d: d["devices"]["MN1"][0]["accelerometer"].update(
        scale=[[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]), "scale",
     "not positive definite"),
    (lambda d: d["devices"]["MN1"][0]["accelerometer"].update(
        scale=[[1.9, 0.0, 0.0], [0.0, 0.6, 0.0], [0.0, 0.0, 1.0]]), "scale",
     "badly conditioned"),
    (lambda d: d["devices"]["MN1"][0]["accelerometer"].update(
        scale=[[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), "scale", "not symmetric"),
    (lambda d: d["devices"]["MN1"][0]["gyroscope"].update(drift=1), "gyroscope.drift",
     "unknown key"),
    (lambda d: d["devices"]["MN1"][0].pop("gyroscope"), "gyroscope", "missing"),
    (lambda d: d.update(schema_version=SCHEMA_VERSION + 1), "schema_version", "newer"),
    # hand edits that were accepted and shown as if measured
    (lambda d: d["devices"]["MN1"][0].update(poses=-3), "devices.MN1[0].poses",
     "expected at least 0"),
    (lambda d: d["devices"]["MN1"][0].update(residual_mg=-5.0), "residual_mg",
     "expected at least 0"),
])
def test_bad_profiles_are_errors_naming_file_and_key(mutate, key, message):
    doc = _valid_doc()
    parse_profile(doc, source="alice.yaml")  # the unmutated document is fine
    mutate(doc)
    with pytest.raises(ConfigError) as info:
        parse_profile(doc, source="alice.yaml")
    text = str(info.value)
    assert text.startswith("alice.yaml: ") and key in text and message in text


@pytest.mark.parametrize("data, kind", [(["MN1"], "a list"), ("alice", "text"), (3, "a number")])
def test_a_profile_that_is_not_a_mapping_says_so_at_the_top_level(data, kind):
    with pytest.raises(ConfigError) as info:
        parse_profile(data, source="list.yaml")
    assert str(info.value) == f"list.yaml: expected a mapping at the top level, got {kind}"


def test_dates_are_read_as_the_moments_they_are(tmp_path):
    # a day was "expected a string, got datetime.date(2026, 12, 20)"; a time with its zone
    # was read as that clock time in UTC: two hours off here, and so the newer of the two
    doc = _valid_doc()
    first = doc["devices"]["MN1"][0]
    doc["devices"]["MN1"] = [dict(first, date="DATE1"), dict(first, date="DATE2")]
    text = yaml.safe_dump(doc, sort_keys=False)
    for name, date1, date2 in (("alice", "2026-12-20T13:00:00+02:00", "2026-12-20T12:00:00Z"),
                               ("bob", "2026-12-20", "2026-12-21")):
        (tmp_path / f"{name}.yaml").write_text(
            text.replace("name: alice", f"name: {name}").replace("DATE1", date1)
            .replace("DATE2", date2))
    alice, _ = store.load_profile("alice", tmp_path)
    assert [r.date for r in alice.devices["MN1"]] == ["2026-12-20T11:00:00Z",
                                                       "2026-12-20T12:00:00Z"]
    bob, _ = store.load_profile("bob", tmp_path)
    assert [r.date for r in bob.devices["MN1"]] == ["2026-12-20", "2026-12-21"]
    # quoted, YAML leaves the time as text: its offset counts all the same (as text
    # '...13:00:00+02:00' came after '...12:00:00Z', and was taken for the newer)
    (tmp_path / "carol.yaml").write_text(
        text.replace("name: alice", "name: carol").replace("DATE1", "'2026-12-20T13:00:00+02:00'")
        .replace("DATE2", "'2026-12-20T12:00:00Z'"))
    carol, _ = store.load_profile("carol", tmp_path)
    assert [r.date for r in carol.devices["MN1"]] == ["2026-12-20T11:00:00Z",
                                                       "2026-12-20T12:00:00Z"]


def test_damaged_file_is_a_clear_error(tmp_path):
    (tmp_path / "alice.yaml").write_text("schema_version: 1\ndevices: {MN1: [\n")
    with pytest.raises(ConfigError, match=r"alice.yaml: profile is not valid YAML"):
        store.resolve_calibration("alice", str(tmp_path))


def test_a_failed_write_leaves_the_old_profile_intact(tmp_path, monkeypatch):
    store.add_calibration("alice", serial="MN1", record=_record("2026-12-01T00:00:00Z"),
                          directory=tmp_path)
    before = (tmp_path / "alice.yaml").read_bytes()

    def crash(*_args, **_kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError):
        store.add_calibration("alice", serial="MN1", record=_record("2026-12-03T00:00:00Z"),
                              directory=tmp_path)
    assert (tmp_path / "alice.yaml").read_bytes() == before
    assert not list(tmp_path.glob(".*.tmp"))


def test_bad_profile_name_is_a_usage_error(tmp_path):
    with pytest.raises(UsageError, match="profile name"):
        store.resolve_calibration("../etc/passwd", str(tmp_path))


def test_profile_cli_list_show_json_delete(tmp_path, capsys):
    store.add_calibration("alice", serial="MN1", record=_record("2026-12-01T00:00:00Z", 0.01),
                          directory=tmp_path)
    store.add_calibration("alice", serial="MN1", record=_record("2026-12-02T00:00:00Z", 0.02),
                          directory=tmp_path)
    assert main(["profile", "list", "--profiles-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "alice: 1 device, 2 calibrations" in out and "default (bundled)" in out

    # as show and devices take --json ("unrecognized arguments")
    assert main(["profile", "list", "--json", "--profiles-dir", str(tmp_path)]) == 0
    listed = {p["name"]: p for p in json.loads(capsys.readouterr().out)["profiles"]}
    assert (listed["alice"]["calibrations"], listed["alice"]["devices"]) == (2, 1)
    assert listed["default"]["bundled"] is True
    assert main(["profile", "show", "alice", "--json", "--profiles-dir", str(tmp_path)]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["accelerometer"]["offset_g"] == [0.02, -0.02, 0.03]  # the newest is used
    assert np.array(shown["accelerometer"]["scale"]).shape == (3, 3)
    assert shown["gyroscope"]["bias_dps"] == [0.5, -1.0, 2.0]
    assert [r["number"] for r in shown["devices"]["MN1"]] == [1, 2]

    assert main(["profile", "show", "alice", "--profiles-dir", str(tmp_path)]) == 0
    assert "#2 2026-12-02T00:00:00Z" in capsys.readouterr().out

    # no terminal to ask at: refused, the profile kept (every calibration went, unasked)
    assert main(["profile", "delete", "alice", "--profiles-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "would delete 2 calibrations" in err and "give --yes to confirm" in err
    assert (tmp_path / "alice.yaml").exists()
    assert main(["profile", "delete", "alice", "--yes", "--profiles-dir", str(tmp_path)]) == 0
    assert not (tmp_path / "alice.yaml").exists()
    assert main(["profile", "show", "alice", "--profiles-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no profile named 'alice'" in err and len(err.strip().splitlines()) == 1


def test_written_yaml_is_the_documented_schema(tmp_path):
    path = store.add_calibration("alice", serial="MN1", record=_record("2026-12-01T00:00:00Z"),
                                 directory=tmp_path)
    doc = yaml.safe_load(path.read_text())
    assert doc["schema_version"] == SCHEMA_VERSION and doc["name"] == "alice"
    rec = doc["devices"]["MN1"][0]
    assert set(rec["accelerometer"]) == {"offset_g", "scale"}
    assert rec["gyroscope"] == {"bias_dps": [0.5, -1.0, 2.0]}
    assert rec["poses"] == 9 and rec["residual_mg"] == 0.05


def test_list_of_no_profiles_yet_still_shows_the_bundled_one(tmp_path, capsys):
    # "(none yet)" above a listed profile read as a contradiction: none is of the user's
    assert main(["profile", "list", "--profiles-dir", str(tmp_path / "new")]) == 0
    out = capsys.readouterr().out
    assert "(none of your own yet; calibrate makes one)" in out and "default (bundled)" in out


def test_list_marks_a_damaged_profile_and_shows_the_rest(tmp_path, capsys):
    store.add_calibration("alice", serial="MN1", record=_record("2026-12-01T00:00:00Z"),
                          directory=tmp_path)
    (tmp_path / "zed.yaml").write_text("schema_version: 99\ndevices: {}\n")
    assert main(["profile", "list", "--profiles-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "alice: 1 device" in out
    assert "zed: DAMAGED" in out and "zed.yaml: schema_version: is 99, newer" in out


def test_a_directory_named_like_a_profile_is_damaged_for_show_and_delete_as_for_list(
        tmp_path, capsys):
    (tmp_path / "dir.yaml").mkdir()
    flags = ["--profiles-dir", str(tmp_path)]
    assert main(["profile", "list", *flags]) == 0
    assert "dir: DAMAGED" in capsys.readouterr().out
    assert main(["profile", "show", "dir", *flags]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'dir.yaml'}: cannot read profile" in err and "no profile" not in err
    assert main(["profile", "delete", "dir", *flags]) == 2
    assert "is a directory, not a profile; not deleted" in capsys.readouterr().err
    assert (tmp_path / "dir.yaml").is_dir()


def test_recording_serial_reads_the_imu_board_of_a_session():
    meta = {"devices": {"Kinect": {"kind": "kinect", "serial": "K1"},
                        "IMU": {"kind": "imu", "serial": "MN7"}}}
    assert store.recording_serial(meta) == "MN7"
    assert store.recording_serial({"serial": "MN8"}) == "MN8"
    assert store.recording_serial({}) is None


def test_show_says_an_uncalibrated_gyro_bias_is_not_calibrated(tmp_path, capsys):
    """A calibration whose gyro units were unknown stores a zero bias (the file format has no
    other way to say it); show printed it as 'bias_dps [+0.0000, +0.0000, +0.0000]'."""
    store.add_calibration("alice", serial="MN1", record=_record("2026-12-01T00:00:00Z", bias=0.0),
                          directory=tmp_path)  # bias [0, -1, 2]: a calibrated one
    uncalibrated = _record("2026-12-02T00:00:00Z")
    cal = uncalibrated.calibration
    uncalibrated = CalibrationRecord(date=uncalibrated.date, calibration=ImuCalibration(
        cal.offset_g, cal.scale, np.zeros(3)), poses=9, source="imucal.csv")
    path = store.add_calibration("alice", serial="MN1", record=uncalibrated, directory=tmp_path)
    assert yaml.safe_load(path.read_text())["devices"]["MN1"][1]["gyroscope"] == \
        {"bias_dps": [0.0, 0.0, 0.0]}  # the stored format is unchanged

    assert main(["profile", "show", "alice", "--profiles-dir", str(tmp_path)]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if "bias_dps" in line]
    assert lines[0].endswith("bias_dps [+0.0000, -1.0000, +2.0000]")
    assert lines[1].endswith("bias_dps not calibrated")

    assert main(["profile", "show", "alice", "--json", "--profiles-dir", str(tmp_path)]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["gyro_bias_calibrated"] is False  # the newest, used
    assert [r["gyro_bias_calibrated"] for r in shown["devices"]["MN1"]] == [True, False]


@pytest.mark.parametrize("selector", ["alice#1", "alice@MN1"])
def test_delete_of_one_calibration_says_it_deletes_profiles(tmp_path, capsys, selector):
    # was "profile name 'alice#1': use letters, digits, ..." and NAME had no help
    store.add_calibration("alice", serial="MN1", record=_record("2026-12-01T00:00:00Z"),
                          directory=tmp_path)
    assert main(["profile", "delete", selector, "--profiles-dir", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == (
        f"handfuse-capture profile: '{selector}' names one calibration; profile delete "
        "takes a profile NAME and deletes all its calibrations")
    assert (tmp_path / "alice.yaml").is_file()
    with pytest.raises(SystemExit):
        main(["profile", "delete", "--help"])
    assert "every calibration in it" in capsys.readouterr().out


def test_fuse_says_which_calibration_it_applied(tmp_path, capsys):
    # a simulated session names no board: the profile's only one was applied in silence
    for date in ("2026-12-01T00:00:00Z", "2026-12-02T00:00:00Z"):
        store.add_calibration("alice", serial="MN1", record=_record(date),
                              directory=tmp_path / "p")
    assert main(["simulate", "--shape", "rectangle", "--out", str(tmp_path / "s")]) == 0
    capsys.readouterr()
    assert main(["fuse", str(tmp_path / "s"), "--profile", "alice", "--profiles-dir",
                 str(tmp_path / "p"), "--out", str(tmp_path / "t.csv")]) == 0
    out = capsys.readouterr().out
    assert ("calibration: profile 'alice', board MN1, calibration 2 of 2 "
            "(2026-12-02T00:00:00Z); the recording names no board: the profile's only one"
            ) in out
    assert main(["fuse", str(tmp_path / "s"), "--profile", "alice@MN1#1", "--profiles-dir",
                 str(tmp_path / "p"), "--out", str(tmp_path / "u.csv")]) == 0
    out = capsys.readouterr().out
    assert "board MN1, calibration 1 of 2 (2026-12-01T00:00:00Z)\n" in out  # named: no note
    assert main(["fuse", str(tmp_path / "s"), "--out", str(tmp_path / "v.csv")]) == 0
    assert "calibration:" not in capsys.readouterr().out


@pytest.mark.parametrize("selector, message", [
    # 'carol@' applied the recording's own board's, 'a.yaml' was saved as a.yaml.yaml
    ("carol@", "--profile carol@: no board after '@' (NAME@SERIAL names one; NAME alone, "
               "the recording's)"),
    ("carol#", "--profile carol#: no number after '#' (NAME#N names the N-th calibration, "
               "as 'profile show' numbers them)"),
    ("a.yaml", "profile name 'a.yaml': a profile is named without its file's .yaml (name it "
               "'a')"),
])
def test_a_selector_with_nothing_after_its_mark_or_a_file_suffix_is_refused(selector, message):
    with pytest.raises(UsageError) as info:
        store.parse_selector(selector)
    assert str(info.value) == message
    assert store.parse_selector("carol@MN1#2") == ("carol", "MN1", "2")


class _TerminalAtEnd:
    """A terminal on which the user presses Ctrl-D at the question (input() reads no line)."""

    def isatty(self):
        return True

    def readline(self):
        return ""


def test_ctrl_d_at_the_delete_question_keeps_the_profile(tmp_path, capsys, monkeypatch):
    """Ctrl-D at 'delete profile ...? [y/N]' was a traceback (EOFError)."""
    store.add_calibration("alice", serial="MN1", record=_record("2026-12-01T00:00:00Z"),
                          directory=tmp_path)
    monkeypatch.setattr("sys.stdin", _TerminalAtEnd())
    assert main(["profile", "delete", "alice", "--profiles-dir", str(tmp_path)]) == 1
    captured = capsys.readouterr()
    assert "profile 'alice' kept" in captured.out and captured.err == ""
    assert (tmp_path / "alice.yaml").exists()


def test_a_calibration_added_to_a_linked_profile_goes_into_the_linked_file(tmp_path):
    """A profile kept in another folder behind a symbolic link: calibrate replaced the link
    with a file of its own, the kept file left without the new calibration."""
    kept = tmp_path / "synced" / "alice.yaml"
    kept.parent.mkdir()
    store.add_calibration("alice", serial="MN1", record=_record("2026-12-01T00:00:00Z"),
                          directory=kept.parent)
    profiles = tmp_path / "profiles"
    profiles.mkdir()
    (profiles / "alice.yaml").symlink_to(kept)
    store.add_calibration("alice", serial="MN2", record=_record("2026-12-02T00:00:00Z"),
                          directory=profiles)
    assert (profiles / "alice.yaml").is_symlink()
    assert set(store.read_profile_file(kept).devices) == {"MN1", "MN2"}
    assert sorted(p.name for p in profiles.iterdir()) == ["alice.yaml"]  # no temporary left


def test_a_profile_keeps_its_file_mode_when_a_calibration_is_added(tmp_path):
    """A 0644 profile (shared in a lab) came back 0600, the temporary file's mode."""
    path = store.add_calibration("alice", serial="MN1", record=_record("2026-12-01T10:00:00Z",
                                                                       0.01), directory=tmp_path)
    path.chmod(0o644)
    store.add_calibration("alice", serial="MN1", record=_record("2026-12-02T10:00:00Z", 0.02),
                          directory=tmp_path)
    assert path.stat().st_mode & 0o777 == 0o644


def test_two_calibrations_saved_to_one_profile_at_once_are_both_kept(tmp_path, monkeypatch):
    """Each save read the old file and wrote it back with its own calibration added: saved
    at the same moment, the second write dropped the first's."""
    import multiprocessing
    import time

    read = store.read_profile_file

    def slow_read(*args, **kwargs):  # widens the window between reading and writing
        profile = read(*args, **kwargs)
        time.sleep(0.3)
        return profile

    monkeypatch.setattr(store, "read_profile_file", slow_read)
    store.add_calibration("alice", serial="MN1", record=_record("2026-12-01T10:00:00Z", 0.01),
                          directory=tmp_path)
    context = multiprocessing.get_context("fork")
    savers = [context.Process(target=store.add_calibration, args=("alice",),
                              kwargs={"serial": "MN1", "directory": tmp_path,
                                      "record": _record(f"2026-12-0{day}T10:00:00Z", 0.01)})
              for day in (2, 3, 4)]
    for saver in savers:
        saver.start()
    for saver in savers:
        saver.join(timeout=30)
        assert saver.exitcode == 0
    profile, _ = store.load_profile("alice", tmp_path)
    assert [r.date[:10] for r in profile.devices["MN1"]] == [
        "2026-12-01", "2026-12-02", "2026-12-03", "2026-12-04"]
