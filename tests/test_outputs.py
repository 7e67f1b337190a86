"""Output paths are checked before any work: one line, exit 2, and no recording is lost."""

import pytest

from conftest import run_cli, shared_data


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    folder = tmp_path_factory.mktemp("out") / "words"
    result = run_cli("simulate", "--shape", "words", "--out", folder)
    assert result.returncode == 0, result.stderr
    return folder


def _one_line_exit_2(result, fragment):
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1 and fragment in lines[0] and "Traceback" not in result.stderr


@pytest.mark.parametrize("command", [
    ["fuse", "{s}", "--out", "{s}/imu.csv", "--force"],
    ["export", "{s}", "--png", "{s}/kinect.csv", "--force"],
    ["fuse", "{s}", "--out", "{s}/meta.json", "--force"],
    ["fuse", "--imu", "{s}/imu.csv", "--out", "{s}/imu.csv", "--force"],
])
def test_an_input_is_never_overwritten_even_with_force(session, command):
    before = {p.name: p.read_bytes() for p in session.iterdir()}
    result = run_cli(*[part.format(s=session) for part in command])
    _one_line_exit_2(result, "is one of the inputs")
    assert {p.name: p.read_bytes() for p in session.iterdir()} == before


def test_an_xdf_recording_is_not_overwritten_by_its_own_export(tmp_path, session):
    xdf = tmp_path / "s.xdf"
    recorded = run_cli("record", "--imu", "sim://writing?shape=rectangle", "--out", xdf,
                       "--duration", "1", "--quiet")
    assert recorded.returncode == 0, recorded.stderr
    before = xdf.read_bytes()
    _one_line_exit_2(run_cli("export", xdf, "--csv", xdf, "--force"), "is one of the inputs")
    assert xdf.read_bytes() == before


@pytest.mark.parametrize("out, fragment", [("{t}/nowhere/x.csv", "does not exist"),
                                           ("{t}", "is a directory"),
                                           ("{t}/a_file/x.csv", "a_file is a file, not a "
                                                                "directory")])
def test_fuse_output_that_cannot_be_written(session, tmp_path, out, fragment):
    (tmp_path / "a_file").write_text("keep")
    for force in ([], ["--force"]):
        result = run_cli("fuse", session, "--out", out.format(t=tmp_path), *force)
        _one_line_exit_2(result, fragment)


def test_a_pipeline_without_a_kalman_stage_is_refused(session, tmp_path):
    pipeline = tmp_path / "nokalman.yaml"
    pipeline.write_text("schema: 1\nstages:\n  - lowpass: {}\n  - madgwick: {}\n  - gravity: {}\n")
    result = run_cli("fuse", session, "--pipeline", pipeline, "--out", tmp_path / "x.csv")
    _one_line_exit_2(result, "no 'kalman' stage")


def test_batch_of_a_skeleton_file_exports_its_trial(tmp_path):
    skeleton = shared_data("utd-mhad", "a9_s1_t1_skeleton.mat")
    result = run_cli("export", "--batch", skeleton, "--out-dir", tmp_path / "pages",
                     "--formats", "png")
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "pages" / "a9_s1_t1.png").exists()
    assert "1 stroke " in result.stdout or "1 stroke -" in result.stdout


def test_batch_with_no_session_is_an_error(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("no sessions here\n")
    result = run_cli("export", "--batch", empty / "notes.txt", "--out-dir", tmp_path / "pages")
    _one_line_exit_2(result, "not a session")


def test_cut_off_session_and_imu_only_input_are_warned_about(tmp_path):
    xdf = tmp_path / "s.xdf"
    assert run_cli("record", "--imu", "sim://writing?shape=rectangle", "--out", xdf,
                   "--duration", "2", "--quiet").returncode == 0
    half = tmp_path / "half.xdf"
    half.write_bytes(xdf.read_bytes()[: xdf.stat().st_size // 2])
    result = run_cli("fuse", half, "--out", tmp_path / "t.csv")
    assert result.returncode == 0, result.stderr
    assert "cut off" in result.stderr and "repair" in result.stderr
    assert "no Kinect track" in result.stderr
