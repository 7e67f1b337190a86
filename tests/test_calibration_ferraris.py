"""`calibrate --from` on imucal's Ferraris layout (n_samples, m/s^2, sibling _list.json)."""

import json
import shutil

import numpy as np
import pytest

from handfuse_app.calibration.simulate import (RATE_HZ, nine_pose_ups, random_sensor_errors,
                                               simulate_session)
from handfuse_app.calibration.source import G_MS2, STATIC_POSES
from handfuse_app.calibration.static import find_static_segments
from handfuse_app.cli import main
from profiles import store
from conftest import shared_data

HEADER = "n_samples,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z"


def _calibrate(path, profiles, *extra):
    return main(["calibrate", "--from", str(path), "--profile", "f", "--profiles-dir",
                 str(profiles), "--yes", *extra])


def _ferraris_reference(csv_path, list_path):
    """imucal's Ferraris accelerometer terms, per axis, from the labelled ranges' plain means
    (an independent method): offset = (up + down) / 2, scale = 2 g / (up - down); plus the
    gyro bias as the mean over the static poses."""
    table = np.genfromtxt(csv_path, delimiter=",", names=True)
    acc = np.column_stack([table[c] for c in ("acc_x", "acc_y", "acc_z")]) / G_MS2
    gyr = np.column_stack([table[c] for c in ("gyr_x", "gyr_y", "gyr_z")])
    sections = json.loads(list_path.read_text())
    mean = {k: acc[v["start"]:v["end"]].mean(axis=0) for k, v in sections.items()}
    up = np.array([mean[f"{axis}_p"][i] for i, axis in enumerate("xyz")])
    down = np.array([mean[f"{axis}_a"][i] for i, axis in enumerate("xyz")])
    static = np.concatenate([gyr[sections[k]["start"]:sections[k]["end"]]
                             for k in STATIC_POSES])
    return (up + down) / 2, 2.0 / (up - down), static.mean(axis=0)


@pytest.mark.parametrize("with_list", [True, False])
def test_imucal_ferraris_session_matches_the_ferraris_closed_form(tmp_path, capsys, with_list):
    csv_path = shared_data("imucal", "example_ferraris_session.csv")
    list_path = shared_data("imucal", "example_ferraris_session_list.json")
    source = csv_path
    if not with_list:  # the same recording alone: poses found as static segments
        source = tmp_path / csv_path.name
        shutil.copy(csv_path, source)
    code = _calibrate(source, tmp_path / "p")
    out = capsys.readouterr().out
    assert code == 0, out
    assert "m/s^2 (dividing by 9.80665)" in out
    if with_list:
        assert "poses labelled in example_ferraris_session_list.json" in out
        assert "6 static segments; 6 distinct poses" in out
    else:
        assert "no example_ferraris_session_list.json beside it" in out
        assert "6 distinct poses" in out
    assert "6 poses cannot determine the full" in out and "six-parameter" in out
    cal = store.resolve_calibration("f", str(tmp_path / "p"))
    offset_g, scale, gyro_bias = _ferraris_reference(csv_path, list_path)
    # Same tolerances and reasons as the annotated-session test in test_calibration_cli.py:
    # our segments are trimmed (or, without the list, found) rather than the whole labelled
    # ranges, and our |S (v - O)| = 1 g fit includes the few-% off-axis components.
    np.testing.assert_allclose(cal.offset_g, offset_g, atol=0.001)  # 1 mg
    np.testing.assert_allclose(np.diag(cal.scale), scale, atol=0.001)
    assert np.count_nonzero(cal.scale - np.diag(np.diag(cal.scale))) == 0
    np.testing.assert_allclose(cal.gyro_bias_dps, gyro_bias, atol=0.01)
    # The readings are far from calibrated, so matching is not trivial.
    assert np.max(np.abs(offset_g)) > 0.01 and np.max(np.abs(scale - 1.0)) > 0.01


def _write_session(tmp_path, imu, sections=None):
    path = tmp_path / "session.csv"
    rows = np.column_stack([np.arange(len(imu)), imu.gyro_dps, imu.acc_g * G_MS2])
    np.savetxt(path, rows, delimiter=",", header=HEADER, comments="",
               fmt=["%d"] + ["%.6f"] * 6)
    if sections is not None:
        (tmp_path / "session_list.json").write_text(json.dumps(sections))
    return path


def test_only_the_labelled_static_ranges_are_poses(tmp_path, capsys):
    truth = random_sensor_errors(np.random.default_rng(21))
    imu = simulate_session(errors=truth, ups=nine_pose_ups(extra=0), seed=21, hold_s=4.0)
    segments = find_static_segments(imu)
    assert len(segments) == 9
    # Six poses labelled, a seventh static one called a rotation, two left unlabelled.
    names = list(STATIC_POSES) + ["x_rot"]
    sections = {name: {"start": s.start, "end": s.stop} for name, s in zip(names, segments)}
    path = _write_session(tmp_path, imu, sections)
    code = _calibrate(path, tmp_path / "p", "--rate-hz", str(RATE_HZ))
    out = capsys.readouterr().out
    assert code == 0, out
    assert "6 static segments; 6 distinct poses" in out and "six-parameter" in out

    (tmp_path / "session_list.json").unlink()  # without labels all nine are found
    code = _calibrate(path, tmp_path / "p", "--rate-hz", str(RATE_HZ))
    out = capsys.readouterr().out
    assert code == 0 and "9 distinct poses" in out and "Frosio 9-parameter" in out
    cal = store.resolve_calibration("f", str(tmp_path / "p"))
    assert np.max(np.abs(cal.offset_g - truth.offset_g)) < 0.001  # m/s^2 -> g is right


def _still_session(tmp_path, list_text, rows=400):
    path = tmp_path / "still.csv"
    lines = [HEADER] + [f"{i},0.1,0.2,0.3,0.01,0.02,9.81" for i in range(rows)]
    path.write_text("\n".join(lines) + "\n")
    if list_text is not None:
        (tmp_path / "still_list.json").write_text(list_text)
    return path


def _one_error_line(capsys):
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    return err


@pytest.mark.parametrize("list_text, expected", [
    ("{not json", "not valid JSON"),
    ("[1, 2]", "expected an object of sections"),
    ('{"x_p": {"start": 0, "end": 10}, "w_p": {"start": 20, "end": 30}}',
     "unknown section 'w_p'"),
    ('{"x_p": {"start": "0", "end": 10}}', "section 'x_p' needs whole-number"),
    ('{"x_p": {"start": 0}}', "section 'x_p' needs whole-number"),
    ('{"x_p": {"start": 10, "end": 10}}', "section 'x_p' is empty"),
    ('{"x_p": {"start": 300, "end": 401}}', "reaches beyond still.csv, whose samples are 0-399"),
    ('{"x_p": {"start": -5, "end": 10}}', "reaches beyond still.csv"),
    ('{"x_p": {"start": 0, "end": 100}, "x_a": {"start": 99, "end": 200}}',
     "sections 'x_p' (0-100) and 'x_a' (99-200) overlap"),
    ('{"x_p": {"start": 0, "end": 100}, "z_rot": {"start": 50, "end": 60}}', "overlap"),
    ('{"x_rot": {"start": 0, "end": 100}}', "no static pose section"),
    ('{"x_p": {"start": 0, "end": 10}, "x_p": {"start": 20, "end": 30}}',
     "section(s) x_p given more than once"),
])
def test_a_bad_section_list_is_one_line_naming_it(tmp_path, capsys, list_text, expected):
    path = _still_session(tmp_path, list_text)
    assert _calibrate(path, tmp_path / "p") == 2
    err = _one_error_line(capsys)
    assert "still_list.json" in err and expected in err
    assert not (tmp_path / "p" / "f.yaml").exists()


def test_a_section_over_a_gap_in_the_index_is_refused(tmp_path, capsys):
    path = tmp_path / "still.csv"
    index = list(range(100)) + list(range(200, 300))
    path.write_text("\n".join([HEADER] + [f"{i},0,0,0,0,0,9.81" for i in index]) + "\n")
    (tmp_path / "still_list.json").write_text('{"x_p": {"start": 120, "end": 180}}')
    assert _calibrate(path, tmp_path / "p") == 2
    assert "section 'x_p' holds no rows of still.csv" in _one_error_line(capsys)


def test_an_unknown_layout_names_the_accepted_ones(tmp_path, capsys):
    path = tmp_path / "odd.csv"
    path.write_text("index,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n0,0,0,1,0,0,0\n")
    assert _calibrate(path, tmp_path / "p") == 2
    err = _one_error_line(capsys)
    assert "odd.csv" in err and "not a layout calibrate reads" in err
    for layout in ("imu.csv (t,ax", "annotated session (part,samples", "Ferraris session (n_"):
        assert layout in err


@pytest.mark.parametrize("name", ["text.txt", "imu.dat"])
def test_a_file_of_no_known_kind_names_every_accepted_input(tmp_path, capsys, name):
    # it named only sessions (.xdf or a directory), not the CSV tables calibrate reads
    path = tmp_path / name
    path.write_text("hello\n")
    assert _calibrate(path, tmp_path / "p") == 2
    err = _one_error_line(capsys)
    assert err.startswith(f"handfuse-capture calibrate: {path}: not a recording calibrate "
                          "reads; expected a session .xdf, a directory with imu.csv, or a "
                          ".csv in one of these layouts: handfuse imu.csv (t,ax"), err
    for layout in ("annotated session (part,samples", "Ferraris session (n_samples"):
        assert layout in err


def test_counts_flags_are_refused_for_the_m_s2_layout(tmp_path, capsys):
    path = _still_session(tmp_path, None)
    assert _calibrate(path, tmp_path / "p", "--acc-lsb-per-g", "2048") == 2
    err = _one_error_line(capsys)
    assert "--acc-lsb-per-g" in err and "still.csv" in err and "m/s^2" in err


def test_the_layout_in_raw_counts_is_refused(tmp_path, capsys):
    path = tmp_path / "counts.csv"
    path.write_text("\n".join([HEADER] + [f"{i},0,0,0,3,5,2048" for i in range(300)]) + "\n")
    assert _calibrate(path, tmp_path / "p") == 2
    err = _one_error_line(capsys)
    assert "counts.csv" in err and "median |a| is 2.05e3 (expected about 9.8)" in err
