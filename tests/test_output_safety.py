"""Outputs never replace what a user has, and failing to write one is one clear line."""

import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "handfuse_app"]
WORDS = "sim://writing?shape=words&seed=3"


def _record(*args, timeout=60):
    return subprocess.run(CLI + ["record", *args, "--quiet"], cwd=REPO, capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def _one_line_exit_2(r, *needles):
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert all(n in r.stderr for n in needles), r.stderr


def test_live_page_never_replaces_the_recording_or_another_file(tmp_path):
    session = tmp_path / "s.xdf"
    r = _record("--imu", WORDS, "--out", str(session), "--duration", "1",
                "--live-page", str(session))
    _one_line_exit_2(r, "--live-page", "is the recording")
    assert not session.exists()
    victim = tmp_path / "old.xdf.png"
    victim.write_bytes(b"XDF:not a picture")
    r = _record("--imu", WORDS, "--out", str(session), "--duration", "1",
                "--live-page", str(victim))
    _one_line_exit_2(r, "not a PNG image")
    assert victim.read_bytes() == b"XDF:not a picture" and not session.exists()
    r = _record("--imu", WORDS, "--out", str(session), "--duration", "1",
                "--live-page", str(tmp_path / "page.svg"))
    _one_line_exit_2(r, "--live-page", f"name it {tmp_path / 'page.png'}")
    r = _record("--imu", WORDS, "--out", str(session), "--duration", "1",
                "--live-page", str(tmp_path / "nodir" / "page.png"))
    _one_line_exit_2(r, "--live-page", "does not exist")


def test_out_must_be_named_xdf(tmp_path):
    r = _record("--imu", WORDS, "--out", str(tmp_path / "s.csv"), "--duration", "1")
    _one_line_exit_2(r, "--out", "s.xdf")
    assert not (tmp_path / "s.csv").exists()


def test_live_page_replaces_an_earlier_page_and_says_when_there_is_nothing_to_draw(tmp_path):
    page = tmp_path / "live.png"
    earlier = b"\x89PNG\r\n\x1a\n" + b"\0" * 100  # an earlier run's page, or one exported
    page.write_bytes(earlier)
    # without --force it stays (it was replaced without a word)
    r = _record("--imu", WORDS, "--out", str(tmp_path / "a.xdf"), "--duration", "1",
                "--live-page", str(page))
    _one_line_exit_2(r, "--live-page", "file exists (use --force to overwrite)")
    assert page.read_bytes() == earlier and not (tmp_path / "a.xdf").exists()
    # 6 s: the simulated writing starts 2.6 s in; with 4 s the page once had no stroke yet
    # on a machine busy with two test runs
    r = _record("--imu", WORDS, "--kinect", WORDS + "&stream=kinect",
                "--out", str(tmp_path / "a.xdf"), "--duration", "6", "--live-page", str(page),
                "--force")
    assert r.returncode == 0, r.stderr
    assert page.stat().st_size > 1000  # drawn anew
    r = _record("--imu", WORDS, "--out", str(tmp_path / "b.xdf"), "--duration", "2",
                "--live-page", str(tmp_path / "none.png"))
    assert r.returncode == 0
    assert r.stderr.strip().splitlines() == [
        f"warning: --live-page {tmp_path / 'none.png'}: no page was drawn (no Kinect position "
        "reached the live fusion)"]


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs /proc (Linux)")
def test_a_live_page_that_cannot_be_created_is_refused_before_recording(tmp_path):
    """No file can be made in /proc, though root passes its permission bits: the recording
    went on, the page failing a second in, and ended saying no Kinect position had come."""
    session = tmp_path / "s.xdf"
    r = _record("--imu", WORDS, "--kinect", WORDS + "&stream=kinect", "--out", str(session),
                "--duration", "1", "--live-page", "/proc/handfuse-page.png")
    _one_line_exit_2(r, "--live-page /proc/handfuse-page.png: cannot write there")
    assert not session.exists() and "Traceback" not in r.stderr
    # the check leaves nothing behind where it can create a file
    r = _record("--imu", WORDS, "--out", str(session), "--duration", "0.5",
                "--live-page", str(tmp_path / "page.png"))
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["s.xdf"]


def test_a_live_page_whose_writing_fails_mid_way_says_so_at_the_end(tmp_path, monkeypatch,
                                                                     capsys):
    """The page could not be written (a disk gone read-only during the recording): the last
    word blamed the Kinect ('no Kinect position reached the live fusion')."""
    import errno

    from handfuse_app import cli, outputs

    def read_only(path, write):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(outputs, "replace_safely", read_only)
    page = tmp_path / "live.png"
    # 6 s: the simulated writing starts 2.6 s in (see above)
    assert cli.main(["record", "--imu", WORDS, "--kinect", WORDS + "&stream=kinect",
                     "--out", str(tmp_path / "a.xdf"), "--duration", "6", "--live-page",
                     str(page), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1] == (
        f"warning: --live-page {page}: no page was drawn (writing it failed: "
        f"{os.strerror(errno.EROFS)})"), err
    assert "no Kinect position" not in err and not page.exists()


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full (Linux)")
def test_a_full_disk_and_a_file_as_profile_directory_are_one_line_each(tmp_path):
    session = tmp_path / "w"
    assert subprocess.run(CLI + ["simulate", "--shape", "words", "--words", "1", "--out",
                                 str(session)], cwd=REPO, capture_output=True).returncode == 0
    r = subprocess.run(CLI + ["fuse", str(session), "--out", "/dev/full", "--force"], cwd=REPO,
                       capture_output=True, text=True)
    assert r.returncode == 1 and r.stderr.strip().splitlines() == [
        "handfuse-capture fuse: /dev/full: writing the CSV file failed (No space left on "
        "device)"]
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)  # written into, not renamed over
    a_file = tmp_path / "profiles.txt"
    a_file.write_text("not a directory")
    r = subprocess.run(CLI + ["profile", "list", "--profiles-dir", str(a_file)], cwd=REPO,
                       capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "is not a directory" in r.stderr
    assert a_file.read_text() == "not a directory"


def test_a_symlinked_output_writes_its_target_and_keeps_the_link(tmp_path):
    session = tmp_path / "w"
    assert subprocess.run(CLI + ["simulate", "--shape", "words", "--words", "1", "--out",
                                 str(session)], cwd=REPO, capture_output=True).returncode == 0
    link, target = tmp_path / "link.csv", tmp_path / "elsewhere.csv"
    link.symlink_to(target)
    for _ in range(2):  # first the link dangles, then it points at the file it made
        r = subprocess.run(CLI + ["fuse", str(session), "--out", str(link), "--force"],
                           cwd=REPO, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        assert link.is_symlink() and target.read_text().startswith("# handfuse fuse")


def test_csv_outputs_never_replace_a_recording_even_with_force(tmp_path):
    session = tmp_path / "w"
    assert subprocess.run(CLI + ["simulate", "--shape", "words", "--words", "1", "--out",
                                 str(session)], cwd=REPO, capture_output=True).returncode == 0
    other = tmp_path / "other.xdf"
    other.write_bytes(b"XDF:" + b"\0" * 100)  # another recording
    imu_before = (session / "imu.csv").read_bytes()
    named_imu = tmp_path / "imu"
    shutil.copytree(session, named_imu)
    for args in (["fuse", str(session), "--out", str(other)],
                 ["export", str(session), "--csv", str(other)],
                 # (from a readable session: a bad input is named first, nothing written)
                 ["export", str(named_imu), "--csv", str(session / "imu.csv")],
                 # a session directory named imu: its CSV output would be its own imu.csv
                 ["export", "--batch", str(named_imu), "--out-dir", str(named_imu),
                  "--formats", "csv"]):
        r = subprocess.run(CLI + args + ["--force"], cwd=REPO, capture_output=True, text=True)
        _one_line_exit_2(r, "recording is never overwritten")
    assert other.read_bytes() == b"XDF:" + b"\0" * 100
    assert (session / "imu.csv").read_bytes() == imu_before
    assert (named_imu / "imu.csv").read_bytes() == imu_before
    r = subprocess.run(CLI + ["fuse", str(session), "--out", str(tmp_path / "t.png")], cwd=REPO,
                       capture_output=True, text=True)
    _one_line_exit_2(r, "--out", f"name it {tmp_path / 't.csv'}")


def test_recordings_in_other_formats_and_write_protected_files_are_never_replaced(tmp_path):
    """--force replaced a UTD-MHAD .mat behind a link named a.png, an imu.csv saved with
    ';' (a European spreadsheet's), imucal's calibration sessions (acc_x, gyr_x, ...),
    and a chmod 444 file (the rename ignores the file's own protection)."""
    session = tmp_path / "w"
    assert subprocess.run(CLI + ["simulate", "--shape", "words", "--words", "1", "--out",
                                 str(session)], cwd=REPO, capture_output=True).returncode == 0
    imu_text = (session / "imu.csv").read_text()
    mat = tmp_path / "a9_inertial.mat"
    mat.write_bytes(b"MATLAB 5.0 MAT-file, Platform: PCWIN64" + b"\0" * 200)
    (tmp_path / "a.png").symlink_to(mat)
    victims = {tmp_path / "semi.csv": imu_text.replace(",", ";"),
               tmp_path / "tabs.csv": (session / "kinect.csv").read_text().replace(",", "\t"),
               tmp_path / "imucal.csv": "part,samples,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n"
                                        "x_a,1,-2052.0,-28.0,-73.0,1.0,0.0,-5.0\n"}
    for path, text in victims.items():
        path.write_text(text)
    protected = tmp_path / "kept.csv"
    assert subprocess.run(CLI + ["fuse", str(session), "--out", str(protected)], cwd=REPO,
                          capture_output=True).returncode == 0
    protected.chmod(0o444)
    kept = protected.read_bytes()
    runs = [(["export", str(session), "--png", str(tmp_path / "a.png")], "a MATLAB file"),
            (["fuse", str(session), "--out", str(protected)], "is write-protected")]
    runs += [(["fuse", str(session), "--out", str(path)], "holds a recording")
             for path in victims]
    for args, needle in runs:
        r = subprocess.run(CLI + args + ["--force"], cwd=REPO, capture_output=True, text=True)
        _one_line_exit_2(r, needle, "not even with --force")
    assert mat.read_bytes().startswith(b"MATLAB 5.0") and protected.read_bytes() == kept
    assert all(path.read_text() == text for path, text in victims.items())


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc (a "
                    "directory no file can be made in, even by root)")
def test_an_output_that_cannot_be_made_is_refused_before_any_is_written(tmp_path):
    """export --png r0.png --svg /proc/x.svg failed on the SVG with the PNG written and not
    named: the retry then failed on 'r0.png: file exists'."""
    session = tmp_path / "w"
    assert subprocess.run(CLI + ["simulate", "--shape", "words", "--words", "1", "--out",
                                 str(session)], cwd=REPO, capture_output=True).returncode == 0
    page = tmp_path / "w.png"
    r = subprocess.run(CLI + ["export", str(session), "--png", str(page), "--svg",
                              "/proc/x.svg"], cwd=REPO, capture_output=True, text=True)
    _one_line_exit_2(r, "--svg /proc/x.svg: cannot write there")
    assert not page.exists() and not list(tmp_path.glob(".*"))
    for args in (["fuse", str(session), "--out", "/proc/t.csv"],
                 ["plot", str(session), "--out", "/proc/x.png"]):
        r = subprocess.run(CLI + args, cwd=REPO, capture_output=True, text=True)
        _one_line_exit_2(r, "/proc/", "cannot write there")


def test_a_recording_csv_by_any_name_or_link_is_never_replaced(tmp_path):
    """Only imu.csv / kinect.csv / truth.csv beside an imu.csv were known: --force made a
    lab's b_imu.csv (another trial's recording) a trajectory, and so through a link."""
    session, other = tmp_path / "w", tmp_path / "other"
    for path in (session, other):
        assert subprocess.run(CLI + ["simulate", "--shape", "words", "--words", "1", "--out",
                                     str(path)], cwd=REPO, capture_output=True).returncode == 0
    victims = {}
    for name in ("imu", "kinect", "truth"):
        victims[tmp_path / f"b_{name}.csv"] = (other / f"{name}.csv").read_bytes()
        (tmp_path / f"b_{name}.csv").write_bytes(victims[tmp_path / f"b_{name}.csv"])
    link = tmp_path / "link.csv"
    link.symlink_to(other / "imu.csv")
    for out in [*victims, link]:
        for args in (["fuse", str(session), "--out", str(out)],
                     ["export", str(session), "--csv", str(out)]):
            r = subprocess.run(CLI + args + ["--force"], cwd=REPO, capture_output=True,
                               text=True)
            _one_line_exit_2(r, "holds a recording", "not even with --force")
    assert all(path.read_bytes() == data for path, data in victims.items())
    assert (other / "imu.csv").read_bytes() == (tmp_path / "b_imu.csv").read_bytes()
    # a trajectory fuse wrote is replaced with --force, as before
    out = tmp_path / "t.csv"
    for _ in range(2):
        r = subprocess.run(CLI + ["fuse", str(session), "--out", str(out), "--force"],
                           cwd=REPO, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("url, message", [
    ("sim://writing?shape=bogus", "parameter 'shape' must be one of rectangle, triangle, star, "
                                  "words, got 'bogus'"),
    ("sim://writing?outages=-1", "parameter 'outages' must be >= 0, got -1"),  # was recorded
    ("sim://writing?duration_s=8&outages=3", "parameter 'outages' does not fit 3 outages of "
                                             "1 s, 1 s apart, from 1 s into the writing to 1 s "
                                             "before the end (3.0-7.0 s here)"),
    ("sim://writing?duration_s=5&outages=1", "parameter 'outages' has no room for a 1-s "
                                             "outage: outages are placed from 1 s into the "
                                             "writing to 1 s before the end, and the writing "
                                             "here (2.0-5.0 s) is too short for that"),
])
def test_a_bad_device_query_names_the_url_and_parameter(tmp_path, url, message):
    r = _record("--imu", url, "--out", str(tmp_path / "s.xdf"), "--duration", "1")
    _one_line_exit_2(r, f"handfuse-capture record: device URL '{url}': {message}")
    assert not (tmp_path / "s.xdf").exists()


@pytest.mark.parametrize("command", [["simulate", "--out"], ["fuse", "{session}", "--out"]])
def test_a_file_name_too_long_is_one_line(tmp_path, command):
    from handfuse_app.simulator import simulate_session, write_session_dir

    session = write_session_dir(tmp_path / "s", simulate_session(shape="rectangle", seed=0))
    long_name = str(tmp_path / ("a" * 300 + ".csv"))  # beyond NAME_MAX (255): stat fails
    argv = [part.format(session=session) for part in command] + [long_name]
    r = subprocess.run(CLI + argv, cwd=REPO, capture_output=True, text=True, timeout=60,
                       stdin=subprocess.DEVNULL)
    _one_line_exit_2(r, "a" * 300, "file name too long")


@pytest.mark.parametrize("where", ["out", "session"])
def test_a_symlink_loop_is_one_line(tmp_path, where):
    # Python 3.11's Path.resolve raises RuntimeError('Symlink loop ...') for these.
    from handfuse_app.simulator import simulate_session, write_session_dir

    session = write_session_dir(tmp_path / "s", simulate_session(shape="rectangle", seed=0))
    os.symlink(tmp_path / "loop2", tmp_path / "loop1")
    os.symlink(tmp_path / "loop1", tmp_path / "loop2")
    looped = str(tmp_path / "loop1" / ("x.csv" if where == "out" else "s"))
    argv = (["fuse", str(session), "--out", looped] if where == "out"
            else ["fuse", looped, "--out", str(tmp_path / "x.csv")])
    r = subprocess.run(CLI + argv, cwd=REPO, capture_output=True, text=True, timeout=60,
                       stdin=subprocess.DEVNULL)
    _one_line_exit_2(r, looped, "too many levels of symbolic links")


@pytest.mark.parametrize("command, flag, name, right", [
    ("export", "--svg", "page.png", "the file would hold SVG; name it {dir}/page.svg"),
    ("export", "--csv", "page.png", "the file would hold CSV; name it {dir}/page.csv"),
    ("fuse", "--out", "fig.png", "the file would hold CSV; name it {dir}/fig.csv"),
])
def test_a_misnamed_output_that_exists_is_named_as_misnamed_first(tmp_path, capsys, command,
                                                                  flag, name, right):
    # "export S --svg page.png" with page.png there said "file exists (use --force to
    # overwrite)"; with --force it then said the name was wrong: say that at once
    from handfuse_app.cli import main
    from handfuse_app.simulator import simulate_session, write_session_dir

    session = write_session_dir(tmp_path / "s", simulate_session(shape="words", seed=0,
                                                                 n_words=1))
    earlier = tmp_path / name
    earlier.write_bytes(b"an earlier output")
    for force in ([], ["--force"]):
        assert main([command, str(session), flag, str(earlier), *force]) == 2
        assert capsys.readouterr().err == (f"handfuse-capture {command}: {flag} {earlier}: "
                                           + right.format(dir=tmp_path) + "\n")
    assert earlier.read_bytes() == b"an earlier output"
