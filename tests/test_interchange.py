"""Interchange CSV contract: round trips, and every bad file is one clear line, exit 2."""

import numpy as np
import pytest

from conftest import run_cli
from handfuse_app.errors import DataError
from handfuse_app.interchange import (read_imu_csv, read_kinect_csv, read_trajectory_csv,
                                      write_imu_csv, write_kinect_csv, write_trajectory_csv)
from handfuse_app.samples import ImuStream, KinectStream, Trajectory

IMU_HEADER = "t,ax,ay,az,gx,gy,gz"


def _imu_rows(n=50, rate_hz=200.0, acc=(0.0, 0.0, 1.0)):
    return "\n".join(f"{i / rate_hz:.6f},{acc[0]},{acc[1]},{acc[2]},0.1,0.2,0.3"
                     for i in range(n))


def _kinect_rows(n=8):
    return "\n".join(f"{i / 30:.6f},0.1,{0.01 * i},1.0,2" for i in range(n))


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_round_trip_with_optional_columns(tmp_path):
    n = 20
    rng = np.random.default_rng(0)
    imu = ImuStream(np.arange(n) / 200.0, rng.normal(0, 0.1, (n, 3)) + [0, 0, 1],
                    rng.normal(0, 5, (n, 3)), mag=rng.normal(0, 1, (n, 3)), seq=np.arange(n))
    write_imu_csv(tmp_path / "imu.csv", imu, comments=("made by a test",))
    back = read_imu_csv(tmp_path / "imu.csv")
    assert np.allclose(back.acc_g, imu.acc_g, atol=1e-6) and np.array_equal(back.seq, imu.seq)
    assert np.allclose(back.mag, imu.mag, atol=1e-4)
    state = np.array([2, 2, 0, 1, 2], dtype=np.int8)
    pos = rng.normal(0, 0.1, (5, 3)) + [0, 0, 1.5]
    pos[2] = np.nan
    kinect = KinectStream(np.arange(5) / 30.0, pos, state)
    write_kinect_csv(tmp_path / "kinect.csv", kinect)
    assert ",,," in (tmp_path / "kinect.csv").read_text()  # NotTracked rows leave xyz empty
    kback = read_kinect_csv(tmp_path / "kinect.csv")
    assert np.array_equal(kback.state, state) and np.isnan(kback.pos_m[2]).all()
    traj = Trajectory(np.arange(4) / 200.0, rng.normal(0, 1, (4, 3)),
                      quat=np.tile([1.0, 0, 0, 0], (4, 1)), pen=np.array([1, 0, 1, 1], bool))
    write_trajectory_csv(tmp_path / "t.csv", traj)
    assert (tmp_path / "t.csv").read_text().splitlines()[0] == "t,x,y,z,qw,qx,qy,qz,pen"
    tback = read_trajectory_csv(tmp_path / "t.csv")
    assert np.array_equal(tback.pen, traj.pen) and np.allclose(tback.pos_m, traj.pos_m, atol=1e-6)


@pytest.mark.parametrize("name, text, fragment", [
    ("empty", "", "empty file"),
    ("comments only", "# nothing here\n", "empty file"),
    ("header only", IMU_HEADER + "\n", "no data rows"),
    ("missing column", "t,ax,ay,az,gx,gy\n0,0,0,1,0,0\n", "missing column(s) gz"),
    # a spreadsheet's export: one line naming every column missing, not why
    ("semicolons", "t;ax;ay;az;gx;gy;gz\n0;0;0;1;0;0;0\n",
     "missing column(s) t, ax, ay, az, gx, gy, gz (header is: t;ax;ay;az;gx;gy;gz; expected "
     "t,ax,ay,az,gx,gy,gz); the header is separated by ';', not ','"),
    ("upper case", "T,AX,AY,AZ,GX,GY,GZ\n0,0,0,1,0,0,0\n",
     "expected t,ax,ay,az,gx,gy,gz); column names are lower case"),
    ("both", "T;AX;AY;AZ;GX;GY;GZ\n0;0;0;1;0;0;0\n",
     "; the header is separated by ';', not ','; column names are lower case"),
    # the session's kinect.csv given as --imu: the columns it lacks, and not why
    ("a kinect file", "t,x,y,z,state\n0,0.1,0.2,1.0,2\n",
     "expected t,ax,ay,az,gx,gy,gz); the header is a Kinect file's (t,x,y,z,state)"),
    # fuse's own output given as --imu: "missing column(s) ax, ..." and nothing more
    ("a trajectory", "t,x,y,z,qw,qx,qy,qz,pen\n0,0.1,0.2,1.0,1,0,0,0,1\n",
     "expected t,ax,ay,az,gx,gy,gz); the file is a fused trajectory (what fuse writes), "
     "not a recording"),
    ("duplicate time", IMU_HEADER + "\n0,0,0,1,0,0,0\n0,0,0,1,0,0,0\n",
     "row 3, column 't': duplicate timestamp 0"),
    ("decreasing time", IMU_HEADER + "\n0.01,0,0,1,0,0,0\n0.005,0,0,1,0,0,0\n",
     "row 3, column 't': decreasing timestamp 0.005"),
    ("nan row", IMU_HEADER + "\n0,0,0,1,0,0,0\n0.005,nan,0,1,0,0,0\n",
     "row 3, column 'ax': value is nan"),
    ("text cell", IMU_HEADER + "\n0,0,0,1,0,0,0\n0.005,zero,0,1,0,0,0\n",
     "row 3, column 'ax': 'zero' is not a number"),
    ("short row", IMU_HEADER + "\n0,0,0,1,0,0,0\n0.005,0,0,1,0\n", "row 3 has 5 fields"),
    ("m/s^2", IMU_HEADER + "\n" + _imu_rows(acc=(0.0, 0.0, 9.81)), "look like m/s^2"),
    # one impossible reading ran to "failed: too little motion seen by both sensors"
    ("huge acceleration", IMU_HEADER + "\n0,0,0,1,0,0,0\n0.005,1e30,0,1,0,0,0\n",
     "columns ax,ay,az reach 1e30 at t = 0.005 s, not plausible in g"),
    ("milliseconds", IMU_HEADER + "\n" + _imu_rows(rate_hz=0.2),
     "column 't': IMU samples are 5 apart (median); t must be in seconds (milliseconds?"),
])
def test_bad_imu_file_is_one_line_and_exit_2(tmp_path, name, text, fragment):
    path = _write(tmp_path, "imu.csv", text)
    with pytest.raises(DataError, match=None) as info:
        read_imu_csv(path)
    assert str(path) in str(info.value) and fragment in str(info.value), str(info.value)
    out = tmp_path / "out.csv"
    result = run_cli("fuse", "--imu", path, "--out", out)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0] and "Traceback" not in result.stderr
    assert not out.exists()



@pytest.mark.parametrize("header", ["t,ax,ay,az,gx,gy", "hello world", "time;acc"])
def test_a_missing_column_gets_no_hint_that_would_not_find_it(tmp_path, header):
    path = _write(tmp_path, "imu.csv", header + "\n0,0,0,1,0,0\n")
    with pytest.raises(DataError) as info:
        read_imu_csv(path)
    assert str(info.value).endswith(f"(header is: {header}; expected t,ax,ay,az,gx,gy,gz)")


@pytest.mark.parametrize("text, fragment", [
    ("t,x,y,z,state\n0,,,,0\n0.033,,,,0\n", "no tracked sample"),
    # the row is the file's line, as for the other columns (it was one line on)
    ("t,x,y,z,state\n0,0.1,0.2,1.0,3\n", "row 2, column 'state': 3 is not 0 (NotTracked)"),
    ("t,x,y,z,state\n0,0.1,0.2,1.0,2\n33,0.1,0.2,1.0,2\n67,0.1,0.2,1.0,2\n",
     "Kinect samples are 33.5 apart (median); t must be in seconds"),
    ("t,x,y,z,state\n0,,,,2\n", "row 2: state is tracked but x,y,z are empty"),
    ("t,x,y,z,state\n0,100,200,1000,2\n0.033,100,200,1000,2\n", "metres"),
    ("t,x,y,z,state\n0,0.1,0.2,1.0,2\n0.033,1e30,0.2,1.0,2\n",
     "row 3: x,y,z 1e30 m from the camera, not plausible in metres"),
    ("t,x,y,state\n0,0,0,2\n", "missing column(s) z"),
    ("T,X,Y,Z,STATE\n0,0.1,0.2,1.0,2\n", "expected t,x,y,z,state); column names are lower case"),
])
def test_bad_kinect_file_is_one_line_and_exit_2(tmp_path, text, fragment):
    imu = _write(tmp_path, "imu.csv", IMU_HEADER + "\n" + _imu_rows())
    kinect = _write(tmp_path, "kinect.csv", text)
    result = run_cli("fuse", "--imu", imu, "--kinect", kinect, "--out", tmp_path / "o.csv")
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0] and str(kinect) in lines[0]


def test_streams_on_different_clocks_are_refused(tmp_path):
    imu = _write(tmp_path, "imu.csv", IMU_HEADER + "\n" + _imu_rows())
    kinect = _write(tmp_path, "kinect.csv", "t,x,y,z,state\n" + "\n".join(
        f"{1000 + i / 30:.4f},0.1,0.2,1.0,2" for i in range(5)))
    result = run_cli("fuse", "--imu", imu, "--kinect", kinect, "--out", tmp_path / "o.csv")
    assert result.returncode == 2 and "same clock" in result.stderr


def test_a_session_directory_on_two_clocks_is_refused(tmp_path):
    # as the same files given as --imu/--kinect: it fused to "pen down 0%", exit 0
    session = tmp_path / "s"
    session.mkdir()
    _write(session, "imu.csv", IMU_HEADER + "\n" + _imu_rows())
    kinect = _write(session, "kinect.csv", "t,x,y,z,state\n" + "\n".join(
        f"{1000 + i / 30:.4f},0.1,0.2,1.0,2" for i in range(5)))
    out = tmp_path / "o.csv"
    result = run_cli("fuse", session, "--out", out)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and str(kinect) in lines[0] and "same clock" in lines[0]
    assert not out.exists()


def test_good_pair_fuses_from_the_command_line(tmp_path):
    imu = _write(tmp_path, "imu.csv", "# a comment line before the header\n" + IMU_HEADER +
                 "\n" + _imu_rows(n=400))
    kinect = _write(tmp_path, "kinect.csv", "t,x,y,z,state\n" + _kinect_rows(n=60))
    out = tmp_path / "trajectory.csv"
    result = run_cli("fuse", "--imu", imu, "--kinect", kinect, "--out", out)
    assert result.returncode == 0, result.stderr
    traj = read_trajectory_csv(out)
    assert len(traj) == 400 and traj.quat is not None
    assert np.all(np.isfinite(traj.pos_m))
    again = run_cli("fuse", "--imu", imu, "--kinect", kinect, "--out", out)
    assert again.returncode == 2 and "exists" in again.stderr  # never overwritten silently


def test_imu_only_fuse_writes_orientation(tmp_path):
    imu = _write(tmp_path, "imu.csv", IMU_HEADER + "\n" + _imu_rows(n=300))
    out = tmp_path / "trajectory.csv"
    result = run_cli("fuse", "--imu", imu, "--out", out)
    assert result.returncode == 0, result.stderr
    header = [ln for ln in out.read_text().splitlines() if not ln.startswith("#")][0]
    assert header.startswith("t,x,y,z,qw,qx,qy,qz")


@pytest.mark.parametrize("args, fragment", [
    (["fuse", "--out", "x.csv"], "no input"),
    (["fuse", "--pipeline", "nosuch", "--imu", "a.csv", "--out", "x.csv"], "a.csv"),
    (["fuse", "--mode", "sideways", "--imu", "a.csv", "--out", "x.csv"], "--mode"),
    (["fuse", "--kinect", "k.csv", "--out", "x.csv"], "--kinect needs --imu"),
    (["fuse", "--utd", "missing_inertial.mat", "missing_skeleton.mat", "--out", "x.csv"],
     "no such file"),
])
def test_bad_flags_exit_2(tmp_path, args, fragment):
    result = run_cli(*args, cwd=tmp_path)
    assert result.returncode == 2
    assert fragment in result.stderr and "Traceback" not in result.stderr


@pytest.mark.parametrize("variant", ["plain", "bom_crlf_comments", "blank_lines"])
def test_imu_file_layouts_read_the_same(tmp_path, variant):
    # the C fast path and the careful row-by-row parser must agree on every layout
    rows = _imu_rows(n=50)
    text = IMU_HEADER + "\n" + rows
    if variant == "bom_crlf_comments":
        text = "\ufeff# made elsewhere\n\n# second comment\n" + text.replace("\n", "\r\n")
    elif variant == "blank_lines":
        text = text.replace("\n", "\n\n", 5)
    (tmp_path / "imu.csv").write_bytes(text.encode("utf-8"))
    plain = tmp_path / "plain.csv"
    plain.write_text(IMU_HEADER + "\n" + rows)
    got, want = read_imu_csv(tmp_path / "imu.csv"), read_imu_csv(plain)
    assert np.array_equal(got.t_s, want.t_s) and np.array_equal(got.acc_g, want.acc_g)
    assert np.array_equal(got.gyro_dps, want.gyro_dps) and len(got) == 50


def test_a_gyroscope_in_rad_s_is_warned_about(tmp_path):
    from handfuse_app.simulator import simulate_session

    rec = simulate_session(shape="words", seed=0, n_words=1)
    imu = rec.imu
    for name, gyro in (("deg", imu.gyro_dps), ("rad", np.radians(imu.gyro_dps))):
        write_imu_csv(tmp_path / f"{name}.csv", ImuStream(imu.t_s, imu.acc_g, gyro))
        write_kinect_csv(tmp_path / "kinect.csv", rec.kinect)
        result = run_cli("fuse", "--imu", tmp_path / f"{name}.csv", "--kinect",
                         tmp_path / "kinect.csv", "--out", tmp_path / f"{name}_out.csv")
        assert result.returncode == 0, result.stderr
        assert ("looks like rad/s" in result.stderr) == (name == "rad"), result.stderr


def test_an_error_below_a_blank_line_names_its_own_line(tmp_path):
    """Rows were counted from the header without the blank lines the readers skip: a bad
    cell on line 6 below a blank line 4 was 'row 5'."""
    imu = tmp_path / "imu.csv"
    rows = [f"{i * 0.005:.3f},0,0,1,0,0,0" for i in range(5)]
    rows[3] = "0.015,abc,0,1,0,0,0"
    imu.write_text("t,ax,ay,az,gx,gy,gz\n" + "\n".join(rows[:2]) + "\n\n" + "\n".join(rows[2:])
                   + "\n")
    with pytest.raises(DataError, match=r"imu.csv: row 6, column 'ax': 'abc' is not a number"):
        read_imu_csv(imu)
    kinect = tmp_path / "kinect.csv"
    kinect.write_text("t,x,y,z,state\n0.0,0,0,1,2\n\n0.033,0,0,1,2\n0.033,0,0,1,2\n")
    with pytest.raises(DataError, match=r"kinect.csv: row 5, column 't': duplicate timestamp"):
        read_kinect_csv(kinect)
    kinect.write_text("t,x,y,z,state\n0.0,0,0,1,2\n\n\n0.033,0,0,1,7\n")
    with pytest.raises(DataError, match=r"kinect.csv: row 5, column 'state': 7 is not 0"):
        read_kinect_csv(kinect)


def _columns_comment(path):
    """The comment line right above a trajectory CSV's header, and the header."""
    lines = path.read_text().splitlines()
    at = next(i for i, ln in enumerate(lines) if not ln.startswith("#"))
    return lines[at - 1], lines[at].split(",")


def test_trajectory_csv_names_each_columns_unit(tmp_path):
    """The header's names are a contract without units (x, sx, height_m ...): a user
    reading the CSV into pandas or numpy had to guess metres or millimetres, and what
    height_m and the empty x,y,z of a live run's first rows were. A comment line above
    the header now says, for the columns the file holds."""
    imu = _write(tmp_path, "imu.csv", IMU_HEADER + "\n" + _imu_rows(n=400))
    # the Kinect's first frame 0.2 s after the IMU's first sample
    kinect = _write(tmp_path, "kinect.csv", "t,x,y,z,state\n" + "\n".join(
        f"{0.2 + i / 30:.6f},0.1,{0.01 * i},1.0,2" for i in range(50)))
    for mode, name in (("offline", "fused.csv"), ("live", "live.csv")):
        out = tmp_path / name
        assert run_cli("fuse", "--imu", imu, "--kinect", kinect, "--mode", mode,
                       "--out", out).returncode == 0
        comment, header = _columns_comment(out)
        assert comment.startswith("# columns: t s")
        assert "x,y,z m, Kinect camera space" in comment
        for group in ("qw,qx,qy,qz", "sx,sy,sz m", "pen 1 down"):
            assert group in comment
        assert {"pen", "height_m"} <= set(header)
        assert "height_m m off the writing surface" in comment
        # the live filter has no position before the first frame: its rows say so
        assert ("empty where not known yet" in comment) == (mode == "live")
        assert read_trajectory_csv(out).pos_m.shape == (400, 3)  # still a trajectory
    out = tmp_path / "imu_only.csv"
    assert run_cli("fuse", "--imu", imu, "--out", out).returncode == 0
    comment, _ = _columns_comment(out)
    assert "x,y,z m, IMU dead reckoning" in comment and "Kinect camera" not in comment


def test_a_single_file_given_as_the_session_is_told_what_to_give(tmp_path, capsys):
    # "export a9.csv --png a9.png" on fuse's own output said "a single CSV is not a
    # session; use --imu and/or --kinect", and --imu a9.csv then "missing column(s) ax, ..."
    from handfuse_app.cli import main

    loose = tmp_path / "loose"
    loose.mkdir()
    session = tmp_path / "s1"
    session.mkdir()
    files = {loose / "a9.csv": "t,x,y,z,qw,qx,qy,qz,pen\n0,0.1,0.2,1.0,1,0,0,0,1\n",
             loose / "imu.csv": IMU_HEADER + "\n0,0,0,1,0,0,0\n",
             loose / "kinect.csv.bak.csv": "t,x,y,z,state\n0,0.1,0.2,1.0,2\n",
             loose / "other.csv": "a,b\n1,2\n",
             session / "imu.csv": IMU_HEADER + "\n0,0,0,1,0,0,0\n",
             session / "kinect.csv": "t,x,y,z,state\n0,0.1,0.2,1.0,2\n",
             loose / "a9_s1_t1_inertial.mat": "not read"}
    for path, text in files.items():
        path.write_text(text)
    said = {
        loose / "a9.csv": "it is a fused trajectory (what fuse and export --csv write): give "
                          "the recording it was fused from",
        loose / "imu.csv": f"use --imu {loose / 'imu.csv'} (with --kinect for the Kinect's "
                           "file)",
        loose / "kinect.csv.bak.csv": f"use --imu imu.csv --kinect "
                                      f"{loose / 'kinect.csv.bak.csv'}",
        loose / "other.csv": "use --imu and/or --kinect",
        session / "kinect.csv": f"the session is the directory holding it: {session}",
    }
    for path, hint in said.items():
        assert main(["export", str(path), "--png", str(tmp_path / "p.png")]) == 2
        assert capsys.readouterr().err == (f"handfuse-capture export: {path}: a single CSV is "
                                           f"not a session; {hint}\n")
    mat = loose / "a9_s1_t1_inertial.mat"
    assert main(["fuse", str(mat), "--out", str(tmp_path / "t.csv")]) == 2
    assert capsys.readouterr().err == (f"handfuse-capture fuse: {mat}: a UTD-MHAD trial is "
                                       "given as --utd INERTIAL.mat SKELETON.mat\n")
    assert not (tmp_path / "p.png").exists() and not (tmp_path / "t.csv").exists()


def test_a_fifo_given_as_the_session_is_not_opened(tmp_path):
    # the hint for a single CSV read its header: "fuse fifo.csv --out t.csv" then waited
    # for a writer to the FIFO for ever
    import os

    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    result = run_cli("fuse", fifo, "--out", tmp_path / "t.csv", timeout=60)
    assert result.returncode == 2
    assert result.stderr == (f"handfuse-capture fuse: {fifo}: a single CSV is not a session; "
                             "use --imu and/or --kinect\n")
