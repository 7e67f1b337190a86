"""`simulate --serve` beside another one: its pty link and its LSL outlet are its own.

A second server on the link of a running one took the link over and deleted it on exit,
stranding the first; two servers published one LSL stream name and source_id, so no URL
could pick either. Servers run as users run them (a fresh interpreter each).
"""

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import uuid

import pytest

from conftest import REPO, run_cli
from handfuse_app import serve
from handfuse_app.cli import main
from handfuse_app.errors import UsageError


@contextlib.contextmanager
def _server(*flags: str):
    """A `simulate --serve` process; yields (process, the device URLs it printed)."""
    expected = 3 - ("--no-lsl" in flags) - ("--no-tcp" in flags)
    with subprocess.Popen([sys.executable, "-m", "handfuse_app", "simulate", "--serve",
                           "--serve-for", "60", *flags],
                          cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                          text=True) as proc:
        try:
            urls = []
            for line in proc.stdout:
                if "://" in line:
                    urls.append(line.strip())
                if len(urls) == expected:
                    break
            assert len(urls) == expected, "the server did not get ready"
            yield proc, urls
        finally:
            # SIGTERM stops a server as Ctrl-C does (closing its pty and link); leaving
            # the with-block waits for it (--serve-for bounds the wait)
            proc.terminate()


def _args(link) -> argparse.Namespace:
    return argparse.Namespace(tcp_port=0, serve_for=1.0, burst_ms=20.0, pty_link=str(link))


# -- the pty link ----------------------------------------------------------------------
def test_a_second_server_on_the_link_of_a_running_one_is_refused(tmp_path):
    link = tmp_path / "pty1"
    with _server("--no-lsl", "--no-tcp", "--pty-link", str(link)) as (first, urls):
        assert urls == [f"motionnet+serial://{link}"]
        target = os.readlink(link)
        result = run_cli("simulate", "--serve", "--no-lsl", "--no-tcp", "--serve-for", "1",
                         "--pty-link", link, timeout=60)
        assert result.returncode == 2, result.stderr
        assert result.stderr.splitlines() == [
            f"handfuse-capture simulate: --pty-link {link}: in use by a running server "
            f"(another 'simulate --serve'; it points at {target}, which is open); stop that "
            "one or choose another --pty-link"]
        assert os.readlink(link) == target and first.poll() is None  # still serving
    assert not os.path.lexists(link)  # the first server removed its own link on exit


def test_a_dangling_link_is_replaced_as_before(tmp_path):
    link = tmp_path / "pty1"
    master, slave = os.openpty()
    gone = os.ttyname(slave)
    os.close(slave)
    os.close(master)  # the pty is gone: what a killed server leaves behind
    os.symlink(gone, link)
    result = run_cli("simulate", "--serve", "--no-lsl", "--no-tcp", "--serve-for", "0.3",
                     "--pty-link", link, timeout=60)
    assert result.returncode == 0, result.stderr
    assert f"motionnet+serial://{link}" in result.stdout
    assert not os.path.lexists(link)  # served, and removed on exit


def test_a_link_to_a_pty_that_is_open_is_in_use(tmp_path):
    link = tmp_path / "pty1"
    master, slave = os.openpty()
    try:
        os.symlink(os.ttyname(slave), link)  # made after the pty, as a server makes it
        with pytest.raises(UsageError, match="in use by a running server"):
            serve.check_serve_args(_args(link))
    finally:
        os.close(slave)
        os.close(master)
    serve.check_serve_args(_args(link))  # closed: the link dangles, and may be replaced


def test_a_link_to_a_pty_number_reused_since_is_stale(tmp_path):
    # a killed server's link; its pty's number since given to another pty (a terminal's)
    link = tmp_path / "pty1"
    master, slave = os.openpty()
    try:
        os.symlink(os.ttyname(slave), link)
        made_s = os.stat(os.ttyname(slave)).st_ctime - 3600  # the link is an hour older
        os.utime(link, (made_s, made_s), follow_symlinks=False)
        serve.check_serve_args(_args(link))  # no error: that pty is not the link's
    finally:
        os.close(slave)
        os.close(master)


def test_burst_ms_zero_says_the_bound_is_exclusive(capsys):
    assert main(["simulate", "--serve", "--no-lsl", "--no-tcp", "--burst-ms", "0"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "handfuse-capture simulate: --burst-ms: must be more than 0 and at most 1000 ms, got 0"]


# -- the LSL outlet ----------------------------------------------------------------------
def test_two_servers_publish_source_ids_their_printed_urls_select(tmp_path):
    pytest.importorskip("pylsl")
    from drivers.registry import open_driver

    name = f"hf-sim-{uuid.uuid4().hex[:8]}"
    common = ("--no-tcp", "--lsl-name", name)
    with _server(*common, "--seed", "2", "--shape", "words", "--pty-link",
                 str(tmp_path / "a")) as (first, (_, first_url)), \
            _server(*common, "--seed", "9", "--shape", "star", "--pty-link",
                    str(tmp_path / "b")) as (second, (_, second_url)):
        assert first_url == (f"kinect+lsl://?type=Mocap&name={name}"
                             f"&source_id={name}-words-seed2")
        assert second_url == (f"kinect+lsl://?type=Mocap&name={name}"
                              f"&source_id={name}-star-seed9")
        for url, session in ((first_url, "words-seed2"), (second_url, "star-seed9")):
            with open_driver(url) as kinect:
                assert kinect.info["source_id"] == f"{name}-{session}"
        with pytest.raises(UsageError, match="2 LSL streams match"):
            open_driver(f"kinect+lsl://?type=Mocap&name={name}").open()


# -- the served session's seam ---------------------------------------------------------
def _tracked_steps_m(path) -> "np.ndarray":
    """How far the recorded Kinect wrist moved from one tracked frame to the next."""
    import numpy as np
    import pyxdf

    streams, _ = pyxdf.load_xdf(str(path), dejitter_timestamps=False)
    mocap = [s for s in streams if s["info"]["type"][0] == "Mocap"][0]["time_series"]
    tracked = mocap[mocap[:, 3] > 0, :3]
    return np.linalg.norm(np.diff(tracked, axis=0), axis=1)


def test_a_recording_across_the_served_sessions_end_has_no_jump(tmp_path):
    # served in a loop, the session jumped from its end back to its start: the wrist 10 cm
    # in one frame (words seed 3 of 16 s: 20 cm), drawn on the page as a straight line
    link = tmp_path / "pty"
    with _server("--shape", "words", "--seed", "3", "--duration-s", "5", "--no-lsl",
                 "--tcp-port", "0", "--pty-link", str(link)) as (_, urls):
        out = tmp_path / "s.xdf"
        result = run_cli("record", "--imu", urls[0], "--kinect", urls[1], "--out", out,
                         "--duration", "8", "--no-live", "--quiet")
    assert result.returncode == 0, result.stderr
    steps_m = _tracked_steps_m(out)
    assert len(steps_m) > 150  # the 5-s session's end (or start) was played within it
    assert steps_m.max() < 0.05  # 3 cm at most within the session itself (an outlier)


def test_a_session_played_backwards_turns_the_gyroscope_and_keeps_its_bias():
    import numpy as np

    from drivers.sim import back_and_forth, fold_schedule, simulated_recording
    from handfuse_app.serve import _periodic

    rec = simulated_recording(shape="words", seed=3, duration_s=5.0)
    imu = rec.imu
    fold_s = float(imu.t_s[-1] - imu.t_s[0])
    played = back_and_forth(rec).imu
    # served over and over: one sample period everywhere, at the folds and the repeats too
    t_s, _ = _periodic(played.t_s - imu.t_s[0], 0, 3 * len(played), 2 * fold_s)
    assert np.allclose(np.diff(t_s), 1 / 200.0)
    plan = fold_schedule(imu.t_s - imu.t_s[0], fold_s)
    index, backwards = plan.index, plan.backwards
    assert np.all(np.abs(np.diff(index)) == 1)  # every step to a neighbouring sample
    bias_dps = np.array(rec.meta["calibration"]["gyroscope"]["bias_dps"])
    assert np.allclose(played.acc_g, imu.acc_g[index])
    rate_dps = imu.gyro_dps[index] - bias_dps
    assert np.allclose(played.gyro_dps[~backwards], rate_dps[~backwards] + bias_dps)
    assert np.allclose(played.gyro_dps[backwards], -rate_dps[backwards] + bias_dps)
