"""A session recorded with --profile is fused with the calibration stored in it."""

import numpy as np
import pytest

from handfuse_app.cli import main
from handfuse_app.errors import DataError
from handfuse_app.inputs import recorded_calibration
from profiles import store
from profiles.calibration import ImuCalibration
from profiles.schema import CalibrationRecord

# the simulated writing board's serial (drivers/sim.py)
_SIM_SERIAL = "SIM00001"


def _calibration(offset_g) -> ImuCalibration:
    return ImuCalibration(np.array(offset_g), np.diag([1.01, 0.99, 1.02]),
                          np.array([0.5, -0.3, 0.2]))


@pytest.fixture()
def recorded(tmp_path, monkeypatch):
    """A 2-s simulated session recorded with profile 'alice' (offset 20 mg on x)."""
    monkeypatch.setenv("HANDFUSE_PROFILES", str(tmp_path / "profiles"))
    (tmp_path / "profiles").mkdir()
    store.add_calibration("alice", serial=_SIM_SERIAL, directory=tmp_path / "profiles",
                          record=CalibrationRecord("2026-12-01T00:00:00Z",
                                                   _calibration([0.02, 0.0, 0.0])))
    session = tmp_path / "s.xdf"
    assert main(["record", "--imu", "sim://writing?shape=words", "--kinect",
                 "sim://writing?shape=words&stream=kinect", "--out", str(session),
                 "--duration", "2", "--no-live", "--quiet", "--profile", "alice"]) == 0
    return session


def test_fuse_applies_the_calibration_the_session_was_recorded_with(recorded, tmp_path,
                                                                     capsys):
    capsys.readouterr()
    assert main(["fuse", str(recorded), "--out", str(tmp_path / "stored.csv")]) == 0
    said = capsys.readouterr().out
    assert "calibration: stored with the recording (profile 'alice')" in said
    assert main(["fuse", str(recorded), "--out", str(tmp_path / "named.csv"),
                 "--profile", "alice"]) == 0
    assert "as stored with the recording" in capsys.readouterr().out
    assert main(["fuse", str(recorded), "--out", str(tmp_path / "none.csv"),
                 "--profile", "default"]) == 0
    assert "in place of the one stored with the recording ('alice')" in \
        capsys.readouterr().out
    stored = (tmp_path / "stored.csv").read_text()
    assert stored == (tmp_path / "named.csv").read_text()
    assert stored != (tmp_path / "none.csv").read_text()


def test_a_later_calibration_into_the_profile_does_not_change_the_session(recorded, tmp_path):
    store.add_calibration("alice", serial=_SIM_SERIAL, directory=tmp_path / "profiles",
                          record=CalibrationRecord("2026-12-02T00:00:00Z",
                                                   _calibration([-0.03, 0.01, 0.0])))
    from handfuse_app.session_xdf import read_session

    calibration, name = recorded_calibration(read_session(recorded).meta)
    assert name == "alice"
    np.testing.assert_allclose(calibration.offset_g, [0.02, 0.0, 0.0])
    np.testing.assert_allclose(calibration.scale, np.diag([1.01, 0.99, 1.02]))


@pytest.mark.parametrize("damage, named", [
    ({"accelerometer": {"offset_g": "0 0", "scale": "1 0 0 0 1 0 0 0 1"}}, "damaged"),
    ({"accelerometer": {"offset_g": "0 0 nan", "scale": "1 0 0 0 1 0 0 0 1"}}, "damaged"),
    ({"accelerometer": {"offset_g": "0 0 0", "scale": "1 0 0 0 -1 0 0 0 1"}},
     "scale matrix is not positive definite"),
    ({"gyroscope": {}}, "damaged"),
])
def test_a_damaged_stored_calibration_is_named_with_the_way_round_it(damage, named):
    desc = {"name": "alice", "serial": _SIM_SERIAL,
            "accelerometer": {"offset_g": "0 0 0", "scale": "1 0 0 0 1 0 0 0 1"},
            "gyroscope": {"bias_dps": "0 0 0"}}
    desc.update(damage)
    with pytest.raises(DataError) as caught:
        recorded_calibration({"path": "s.xdf", "profile": desc})
    message = str(caught.value)
    assert message.startswith("s.xdf: the calibration stored with it ('alice')")
    assert named in message and "--profile default" in message


def test_a_session_recorded_without_a_profile_has_none():
    assert recorded_calibration({"path": "s.xdf"}) is None


def test_a_stored_profile_name_without_its_calibration_applies_nothing():
    assert recorded_calibration({"path": "s.xdf", "profile": {"name": "alice"}}) is None


def test_a_batch_says_which_sessions_it_fused_with_a_calibration(recorded, tmp_path, capsys):
    """A study's recordings carry their calibrations and its simulated sessions none: the
    batch fused them differently and said only 'ok s: 1 stroke', where export names it."""
    simulated = tmp_path / "sim"
    assert main(["simulate", "--out", str(simulated), "--duration-s", "3"]) == 0
    capsys.readouterr()
    assert main(["export", "--batch", str(recorded), str(simulated), "--out-dir",
                 str(tmp_path / "pages"), "--formats", "svg", "--jobs", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    said = ("s: calibration: stored with the recording (profile 'alice'); --profile default "
            "fuses without it")
    assert [ln for ln in lines if "calibration" in ln] == [said]  # the simulated: none
    assert lines[lines.index(said) - 1].startswith("ok s: ")  # under its session's line
