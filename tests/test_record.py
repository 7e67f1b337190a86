"""`record` end to end: simulate --serve on a pty + LSL + TCP, faults, crash safety."""

import importlib.util
import io
import os
import re
import resource
import signal
import subprocess
import sys
import threading
import time
import types
import uuid

import numpy as np
import pytest
import pyxdf

from drivers.motionnet import protocol as p
from drivers.motionnet.pty_board import PtyBoard
from drivers.registry import open_driver
from handfuse_app.recorder import Recorder, StatusLine
from handfuse_app.session_xdf import SessionWriter, read_session, repair

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = [sys.executable, "-m", "handfuse_app"]


def _serve_command():
    """`handfuse-capture simulate --serve` once the simulate command wires it, else the module."""
    spec = importlib.util.find_spec("handfuse_app.commands.simulate")
    if spec and spec.origin and "run_serve" in open(spec.origin).read():
        return CLI + ["simulate", "--serve"]
    return [sys.executable, "-m", "handfuse_app.serve"]


def _run(args, **kw):
    return subprocess.run(CLI + args, cwd=REPO, capture_output=True, text=True, timeout=120,
                          stdin=subprocess.DEVNULL, **kw)


def _wait_for(predicate, timeout_s=30.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError("condition not reached before the deadline")


def _imu_count(path):
    try:
        rec = read_session(path)
    except Exception:  # noqa: BLE001 - the file may not have its first chunk yet
        return 0
    return 0 if rec.imu is None else len(rec.imu)


@pytest.fixture
def served():
    name = f"hf-e2e-{uuid.uuid4().hex[:8]}"
    proc = subprocess.Popen(_serve_command() + ["--tcp-port", "0", "--lsl-name", name,
                                                "--serve-for", "60"],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True)
    urls = []
    try:
        for line in proc.stdout:
            if "://" in line:
                urls.append(line.strip())
            if len(urls) == 3:
                break
        yield urls
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        proc.stdout.close()


def test_end_to_end_ten_seconds_from_simulate_serve(served, tmp_path):
    imu_url, lsl_url, tcp_url = served
    assert imu_url.startswith("motionnet+serial:///dev/pts/")
    out = tmp_path / "session.xdf"
    r = _run(["record", "--imu", imu_url, "--kinect", lsl_url, "--kinect", tcp_url,
              "--out", str(out), "--duration", "10", "--note", "e2e"])
    assert r.returncode == 0, r.stderr
    status = [line for line in r.stderr.splitlines() if "IMU" in line and "Hz" in line]
    assert status and "battery 4.10 V" in status[-1] and "tracked" in status[-1]
    if importlib.util.find_spec("pipelines.live"):
        assert "pos (" in status[-1]  # the live (causal) fused position
    streams, _ = pyxdf.load_xdf(str(out))
    by_name = {s["info"]["type"][0] + str(i): s for i, s in enumerate(streams)}
    markers = [s for s in streams if s["info"]["type"][0] == "Markers"][0]
    texts = [m[0] for m in markers["time_series"]]
    assert texts[0] == "start" and "note: e2e" in texts and texts[-1].startswith("stop")
    t_start, t_stop = markers["time_stamps"][0], markers["time_stamps"][-1]
    assert 10.0 <= t_stop - t_start < 10.5
    imu = [s for s in streams if s["info"]["type"][0] == "IMU"][0]
    kinects = [s for s in streams if s["info"]["type"][0] == "Mocap"]
    assert len(kinects) == 2 and by_name

    def inside(s):
        t = s["time_stamps"]
        return int(np.count_nonzero((t >= t_start) & (t <= t_stop)))

    # The rates come from the recorded timestamps (as stored: pyxdf's are dejittered,
    # a line fitted through them), as robustly as the host-clock mapping allows under
    # load: when the machine is busy the first batch arrives late, and the mapping
    # (drivers/clock.py) works the excess off by slewing, which squeezes the stamps of
    # the first second or so. The span of the whole stream (pyxdf's effective_srate) and
    # the count inside the markers feel that; the median spacing does not. It still
    # fails if the stamps were arrival times (bursts) or the rate were wrong.
    rec = read_session(out)
    assert abs(1.0 / np.median(np.diff(rec.imu.t_s)) - 200) < 1
    assert np.all(np.diff(rec.imu.seq) == 1)  # and not one sample lost
    # 200 Hz for 10 s: fewer would mean lost samples; the slewing can only squeeze up to
    # about a second's more into the window (what load does, not the recorder)
    assert 1960 <= inside(imu) <= 2400
    for k in kinects:
        assert abs(inside(k) - 300) <= 9  # 30 Hz for 10 s
    footer = imu["footer"]["info"]
    assert footer["driver_stats"][0]["crc_failures"] == ["0"]
    assert footer["driver_stats"][0]["dropped_frames"] == ["0"]
    assert imu["info"]["desc"][0]["device"][0]["serial"] == ["SIM00001"]
    assert len(rec.imu) == len(imu["time_stamps"])
    assert [len(k) for k in rec.meta["kinect_streams"]] == [len(k["time_stamps"]) for k in kinects]
    assert np.all(np.diff(rec.imu.t_s) > 0)
    # the simulated wrist is tracked and at a plausible distance from the sensor
    assert np.mean(rec.kinect.state == 2) > 0.9
    assert 0.3 < np.nanmedian(rec.kinect.pos_m[:, 2]) < 5.0


def _streaming_board(board, stop):
    i = 0
    while not stop.is_set():
        board.poll_commands()
        if board.streaming:
            board.write(p.encode_sample(seq=i & 0xFFFF, t_us=i * 5000, acc=(0, 0, 8192),
                                        gyr=(0, 0, 0)))
            if i % 200 == 0:
                board.write(p.encode_status(battery_mv=3900))
            i += 1
        time.sleep(0.005)


def test_recording_survives_port_vanishing_and_kinect_loss(tmp_path):
    """In process: the pty goes away and comes back; the Kinect bridge hangs up."""
    import socket
    board = PtyBoard(link=str(tmp_path / "rfcomm0"))
    server = socket.create_server(("127.0.0.1", 0))
    stop = threading.Event()
    threads = [threading.Thread(target=_streaming_board, args=(board, stop), daemon=True)]

    def bridge():
        server.settimeout(10)
        for round_ in range(2):
            conn, _ = server.accept()
            for i in range(25):
                if stop.is_set():
                    break
                conn.sendall(f'{{"t": {round_ * 100 + i / 30}, "joints": '
                             f'{{"WristRight": [0.1, 0.2, 1.5, 2]}}}}\n'.encode())
                time.sleep(1 / 30)
            conn.close()

    threads.append(threading.Thread(target=bridge, daemon=True))
    for t in threads:
        t.start()
    imu = open_driver(f"motionnet+serial://{board.port}")
    kin = open_driver(f"kinect+tcp://127.0.0.1:{server.getsockname()[1]}?lost_after_s=0.3")
    kin.open()
    imu.open()
    out = tmp_path / "s.xdf"
    writer = SessionWriter(str(out))
    status = io.StringIO()
    rec = Recorder(imu=imu, kinects=[kin], writer=writer, duration_s=None,
                   status=StatusLine(status, plain_interval_s=0.5))

    failed = []

    def faults():
        try:
            _wait_for(lambda: rec.imu_samples > 100)
            board.vanish()
            _wait_for(lambda: any(m.startswith("imu: disconnected") for m in rec.marker_log))
            # the status line says the IMU is gone (it showed the last position as current)
            _wait_for(lambda: "IMU no data for" in status.getvalue())
            board.reappear()
            # at least once each: the bridge's listening socket takes a third connection
            # after its second round, so the Kinect's count can pass 1 before the IMU's
            # reaches it (on a slow day the wait then never ended)
            _wait_for(lambda: imu.stats.reconnects >= 1 and kin.stats.reconnects >= 1)
            _wait_for(lambda: rec.imu_samples > 400)
            _wait_for(lambda: _status_after_loss(status.getvalue()))
        except AssertionError:  # the recorder has no duration: it must be stopped anyway
            failed.append((imu.stats.reconnects, kin.stats.reconnects, rec.imu_samples,
                           list(rec.marker_log)))
        rec.stop("test done")

    f = threading.Thread(target=faults, daemon=True)
    f.start()
    try:
        summary = rec.run()
    finally:
        stop.set()
        imu.close()
        kin.close()
        board.close()
        server.close()
    f.join(10)
    assert not failed, failed  # (IMU reconnects, Kinect reconnects, samples, markers)
    assert summary.stop_reason == "test done"
    session = read_session(out)
    texts = [m for _, m in session.meta["markers"]]
    assert any(m.startswith("imu: disconnected") for m in texts)
    assert any(m.startswith("imu: reconnected") and "gap" in m for m in texts)
    assert any(m.startswith("kinect: TCP bridge lost") for m in texts)
    assert any(m.startswith("kinect: reconnected") for m in texts)
    assert np.max(np.diff(session.imu.t_s)) > 0.02  # the gap is in the data too
    assert 0 in session.kinect.state.tolist() and 2 in session.kinect.state.tolist()
    assert "battery 3.90 V" in status.getvalue() and "dropped" in status.getvalue()
    assert "tracked" in status.getvalue()
    assert re.search(r"IMU no data for [\d.]+ s \(reconnecting\)", status.getvalue())


def _status_after_loss(text):
    """A status line after the IMU's loss that has it back at its rate."""
    after = text.split("IMU no data for")[-1].splitlines()[1:]
    return any(re.search(r"IMU +[\d.]+ Hz", line) for line in after)


class _QuietImu:
    """An IMU driver that delivers a batch when told to, and nothing otherwise."""

    kind = "imu"
    info = {"url": "quiet://", "kind": "imu"}

    def __init__(self):
        from drivers.base import DriverStats
        self.stats = DriverStats()
        self.next_batch = None
        self._t_s = 0.0

    def deliver(self, n=20):
        from handfuse_app.samples import ImuStream
        t = self._t_s + np.arange(n) / 200
        self._t_s = t[-1] + 1 / 200
        self.next_batch = ImuStream(t, np.tile([0.0, 0.0, 1.0], (n, 1)), np.zeros((n, 3)))

    def read(self, *, timeout_s=0.1):
        batch, self.next_batch = self.next_batch, None
        return batch

    def drain_events(self):
        return []


def test_the_status_line_says_a_silent_device_is_lost_and_its_position_old(tmp_path):
    """The port vanished: the status line went on showing the last position as if the
    wrist were still tracked. No threads: the status text is asked for at chosen times."""
    from drivers.base import host_clock_s

    imu = _QuietImu()
    rec = Recorder(imu=imu, kinects=[], writer=SessionWriter(str(tmp_path / "q.xdf")),
                   status=StatusLine(io.StringIO()), live=False)
    rec.live.position = lambda: (0.0, np.array([0.1, 0.2, 1.5]))  # what the fuser last had
    start = host_clock_s()
    try:
        imu.deliver()
        rec._poll_once(start, start)
        now = host_clock_s()
        text = rec.status_text(now, start)
        assert "no data" not in text and "pos (+0.100, +0.200, +1.500) m" in text
        text = rec.status_text(now + 3.0, start)  # 3 s later, nothing has come
        assert "IMU no data for 3.0 s dropped" in text  # a driver that cannot tell why
        assert "last pos (+0.100, +0.200, +1.500) m, 3.0 s ago" in text
        # a driver that knows: its link lost, or up with nothing coming through (a silent
        # but connected bridge read "reconnecting")
        imu.connected = False
        assert "IMU no data for 3.0 s (reconnecting)" in rec.status_text(now + 3.0, start)
        imu.connected = True
        assert "IMU no data for 3.0 s (connected, nothing sent)" in \
            rec.status_text(now + 3.0, start)
        imu.deliver()  # the device is back
        rec._poll_once(host_clock_s(), start)
        text = rec.status_text(host_clock_s(), start)
        assert "no data" not in text and " Hz" in text and "| pos (" in text
    finally:
        rec.writer.close()


class _QuietKinect(_QuietImu):
    kind = "kinect"
    info = {"url": "quiet-kinect://", "kind": "kinect"}

    def deliver(self, n=3):
        from handfuse_app.samples import KinectStream
        t = self._t_s + np.arange(n) / 30
        self._t_s = t[-1] + 1 / 30
        self.next_batch = KinectStream(t, np.tile([0.1, 0.2, 1.5], (n, 1)),
                                       np.full(n, 2, np.int8))


def test_the_status_line_shows_battery_and_tracked_unknown_while_a_link_is_down(tmp_path):
    """After a link dropped the status line went on showing the last battery reading and
    the tracked share as if they were the devices' now."""
    from drivers.base import host_clock_s

    imu, kinect = _QuietImu(), _QuietKinect()
    imu.stats.extra["battery_mv"] = 4000
    rec = Recorder(imu=imu, kinects=[kinect], writer=SessionWriter(str(tmp_path / "q.xdf")),
                   status=StatusLine(io.StringIO()), live=False)
    start = host_clock_s()
    try:
        imu.deliver()
        kinect.deliver()
        rec._poll_once(start, start)
        now = host_clock_s()
        text = rec.status_text(now, start)
        assert "tracked 100%" in text and "battery 4.00 V" in text, text
        text = rec.status_text(now + 3.0, start)  # both silent for 3 s
        assert "tracked  --" in text and "battery --" in text, text
        # a driver that says its link is down: at once, before a second of silence
        imu.connected = kinect.connected = False
        text = rec.status_text(now, start)
        assert "tracked  --" in text and "battery --" in text, text
        imu.connected = kinect.connected = True  # the links are back, and so are the data
        imu.deliver()
        kinect.deliver()
        rec._poll_once(host_clock_s(), start)
        text = rec.status_text(host_clock_s(), start)
        assert "tracked 100%" in text and "battery 4.00 V" in text, text
    finally:
        rec.writer.close()


def test_the_first_status_line_does_not_read_as_a_dead_device(tmp_path):
    """Before a device's first second it read "IMU 0.0 Hz ... Kinect 0.0 Hz tracked 0%"."""
    from drivers.base import host_clock_s

    kinect = _QuietImu()
    kinect.kind, kinect.info = "kinect", {"url": "quiet-kinect://", "kind": "kinect"}
    rec = Recorder(imu=_QuietImu(), kinects=[kinect],
                   writer=SessionWriter(str(tmp_path / "q.xdf")),
                   status=StatusLine(io.StringIO()), live=False)
    start = host_clock_s()
    try:
        text = rec.status_text(start + 0.1, start)
        assert "IMU    -- Hz" in text and "Kinect   -- Hz tracked  --" in text, text
        assert "0.0 Hz" not in text and "0%" not in text
        # a second on with nothing come, the rate is known: nothing
        assert "Kinect  0.0 Hz tracked  --" in rec.status_text(start + 0.9, start)
    finally:
        rec.writer.close()


def test_sigkill_loses_little_and_stays_readable(tmp_path):
    out = tmp_path / "killed.xdf"
    proc = subprocess.Popen(CLI + ["record", "--imu", "sim://writing", "--kinect",
                                   "sim://writing?stream=kinect", "--out", str(out), "--quiet"],
                            cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        seen = _wait_for(lambda: _imu_count(out) >= 400)
    finally:
        proc.kill()
        proc.wait()
    rec = read_session(out)
    assert len(rec.imu) >= seen
    assert rec.kinect is not None and len(rec.kinect) > 0
    report = repair(out)
    streams, _ = pyxdf.load_xdf(report.out)
    imu = [s for s in streams if s["info"]["type"][0] == "IMU"][0]
    assert len(imu["time_stamps"]) == len(rec.imu)
    assert imu["footer"]["info"]["sample_count"] == [str(len(rec.imu))]
    markers = [s for s in streams if s["info"]["type"][0] == "Markers"][0]
    assert markers["time_series"][0] == ["start"]
    r = _run(["repair", str(out), "--out", str(tmp_path / "again.xdf")])
    assert r.returncode == 0 and "wrote" in r.stdout


def test_ctrl_c_ends_cleanly_with_footers_and_notes(tmp_path):
    out = tmp_path / "stopped.xdf"
    proc = subprocess.Popen(CLI + ["record", "--imu", "sim://writing", "--out", str(out)],
                            cwd=REPO, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(lambda: _imu_count(out) >= 200)
        proc.stdin.write("pen lifted\n")
        proc.stdin.flush()
        _wait_for(lambda: any("pen lifted" in m for _, m in read_session(out).meta["markers"])
                  if _imu_count(out) else False)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        _reap(proc)
    assert proc.returncode == 130, stderr
    assert "recorded" in stdout
    streams, _ = pyxdf.load_xdf(str(out))
    assert all("footer" in s for s in streams)
    markers = [s for s in streams if s["info"]["type"][0] == "Markers"][0]
    texts = [m[0] for m in markers["time_series"]]
    assert "note: pen lifted" in texts and texts[-1] == "stop: interrupted (Ctrl-C)"
    assert not read_session(out).meta["truncated"]


def _reap(proc) -> None:
    """A test's subprocess that is still running is killed (a failed wait left it)."""
    if proc.poll() is None:
        proc.kill()
        proc.wait()


def _record_until(out, signum, *, ignore_hangup=False):
    """record sim://writing into out until it has 200 samples, then send it signum;
    returns (returncode, stdout, the session's markers)."""
    def ignoring():  # as nohup starts a command
        signal.signal(signal.SIGHUP, signal.SIG_IGN)

    proc = subprocess.Popen(CLI + ["record", "--imu", "sim://writing", "--out", str(out)],
                            cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=ignoring if ignore_hangup else None)
    try:
        _wait_for(lambda: _imu_count(out) >= 200)
        proc.send_signal(signum)
        if ignore_hangup:  # it goes on recording
            count = _imu_count(out)
            _wait_for(lambda: _imu_count(out) >= count + 200)
            proc.send_signal(signal.SIGINT)
        stdout, _ = proc.communicate(timeout=30)
    finally:
        _reap(proc)
    streams, _ = pyxdf.load_xdf(str(out))
    assert all("footer" in s for s in streams) and not read_session(out).meta["truncated"]
    markers = [s for s in streams if s["info"]["type"][0] == "Markers"][0]
    return proc.returncode, stdout, [m[0] for m in markers["time_series"]]


def test_a_hangup_closes_the_session_as_ctrl_c_does(tmp_path):
    """The terminal closed (an SSH session dropped): the session was left without its
    footers, for 'repair'."""
    code, stdout, markers = _record_until(tmp_path / "hup.xdf", signal.SIGHUP)
    assert code == 0 and "recorded" in stdout
    assert markers[-1] == "stop: hung up (SIGHUP: the terminal closed)"


def test_a_terminal_that_closes_under_a_recording_leaves_a_closed_session(tmp_path):
    """Recording in a terminal that then goes away: the hang-up arrives, and every later
    write to the terminal fails (EIO); the session is closed all the same, exit 0."""
    import pty
    import select

    out = tmp_path / "closed.xdf"
    pid, terminal = pty.fork()
    if pid == 0:  # the child: record in the terminal
        os.chdir(REPO)
        os.execv(CLI[0], CLI + ["record", "--imu", "sim://writing", "--out", str(out)])
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and _imu_count(out) < 200:
            # drain the status line (a full terminal would block the recording)
            if select.select([terminal], [], [], 0.2)[0]:
                os.read(terminal, 65536)
    finally:
        os.close(terminal)  # the terminal goes away
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
    streams, _ = pyxdf.load_xdf(str(out))
    assert all("footer" in s for s in streams)
    markers = [s for s in streams if s["info"]["type"][0] == "Markers"][0]
    assert markers["time_series"][-1][0] == "stop: hung up (SIGHUP: the terminal closed)"


def test_a_hangup_ignored_by_nohup_stays_ignored(tmp_path):
    code, _, markers = _record_until(tmp_path / "nohup.xdf", signal.SIGHUP, ignore_hangup=True)
    assert code == 130 and markers[-1] == "stop: interrupted (Ctrl-C)"


def test_a_status_line_on_a_terminal_that_went_away_is_dropped_quietly():
    from handfuse_app.recorder import StatusLine

    class Gone:
        def isatty(self):
            return True

        def write(self, text):
            raise OSError(5, "Input/output error")

        def flush(self):
            pass

    status = StatusLine(Gone())
    status.show(0.0, "IMU 200 Hz")  # the recording goes on: no error
    status.message("imu: disconnected")
    assert status.lost


def test_existing_file_and_bad_paths_are_clear_errors(tmp_path):
    existing = tmp_path / "keep.xdf"
    existing.write_bytes(b"keep me")
    r = _run(["record", "--imu", "sim://writing", "--out", str(existing), "--duration", "1"])
    assert r.returncode == 2 and "already exists" in r.stderr and str(existing) in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert existing.read_bytes() == b"keep me"
    # --force replaces a live page, never a recording: the refusal says so
    r = _run(["record", "--imu", "sim://writing", "--out", str(existing), "--duration", "1",
              "--force"])
    assert r.returncode == 2 and "not even with --force" in r.stderr
    assert existing.read_bytes() == b"keep me"
    r = _run(["record", "--imu", "sim://writing", "--out", str(tmp_path / "no" / "s.xdf")])
    assert r.returncode == 2 and "does not exist" in r.stderr
    r = _run(["record", "--imu", "sim://writing?stream=kinect", "--out", str(tmp_path / "k.xdf")])
    assert r.returncode == 2
    assert r.stderr.endswith("--imu sim://writing?stream=kinect: is a Kinect stream, not an IMU "
                             "(the same simulation's IMU: sim://writing)\n")
    r = _run(["record", "--imu", "sim://writing?shape=words&seed=3", "--kinect",
              "sim://writing?shape=words&seed=3", "--out", str(tmp_path / "k.xdf")])
    assert r.returncode == 2
    assert r.stderr.endswith("--kinect sim://writing?shape=words&seed=3: is an IMU, not a Kinect "
                             "stream (the same simulation's Kinect: "
                             "sim://writing?shape=words&seed=3&stream=kinect)\n")
    for duration in ("inf", "nan", "0", "-1"):  # inf ran until the source ended
        r = _run(["record", "--imu", "sim://writing", "--out", str(tmp_path / "d.xdf"),
                  "--duration-s", duration])
        # either spelling is named: '--duration-s -1' was refused as '--duration: ...'
        assert r.returncode == 2 and r.stderr.startswith(
            "handfuse-capture record: --duration (--duration-s): ")
        assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "d.xdf").exists()
        assert f"got {duration} (" in r.stderr  # as typed ('-1' was quoted as '-1.0')


@pytest.mark.parametrize("flag, url, hint", [
    # replay:// is both streams of a recording, as sim:// is of a simulation: the refusal
    # named neither the other stream's URL nor stream=kinect
    ("--kinect", "replay://s.xdf?speed=0",
     "is an IMU, not a Kinect stream (the same recording's Kinect: "
     "replay://s.xdf?speed=0&stream=kinect)"),
    ("--imu", "replay:///data/s.xdf?stream=kinect&speed=0",
     "is a Kinect stream, not an IMU (the same recording's IMU: replay:///data/s.xdf?speed=0)"),
])
def test_a_replayed_session_given_as_the_wrong_stream_names_the_right_url(tmp_path, capsys,
                                                                           flag, url, hint):
    from handfuse_app import cli

    out = tmp_path / "x.xdf"
    imu = "replay://s.xdf?speed=0" if flag == "--kinect" else url
    argv = ["record", "--imu", imu, "--out", str(out), "--no-live", "--quiet"]
    assert cli.main(argv + (["--kinect", url] if flag == "--kinect" else [])) == 2
    assert capsys.readouterr().err.splitlines() == [f"handfuse-capture record: {flag} {url}: "
                                                    f"{hint}"]
    assert not out.exists()
    with pytest.raises(SystemExit):
        cli.main(["record", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "sim://writing?stream=kinect, replay://s.xdf?stream=kinect" in help_text
    assert "stream=kinect is its Kinect" in help_text


def test_full_disk_is_a_clear_error_and_the_data_is_kept(tmp_path):
    out = tmp_path / "full.xdf"
    limit = 60_000  # bytes: the file-size limit stands in for a full disk

    def limit_file_size():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    r = subprocess.run(CLI + ["record", "--imu", "sim://writing", "--out", str(out),
                              "--duration", "60", "--quiet"],
                       cwd=REPO, capture_output=True, text=True, timeout=120,
                       stdin=subprocess.DEVNULL, preexec_fn=limit_file_size)
    assert r.returncode == 1
    assert len(r.stderr.strip().splitlines()) == 1
    assert re.search(r"full\.xdf: writing failed .*disk is full.*repair", r.stderr)
    assert os.path.getsize(out) <= limit
    rec = read_session(out)
    assert len(rec.imu) > 200
    streams, _ = pyxdf.load_xdf(repair(out).out)
    assert len([s for s in streams if s["info"]["type"][0] == "IMU"][0]["time_stamps"]) \
        == len(rec.imu)


def test_profile_is_stored_in_the_session_header(tmp_path, capsys):
    from handfuse_app import cli
    from profiles.calibration import ImuCalibration
    from profiles.schema import CalibrationRecord, utc_now_iso
    from profiles.store import add_calibration

    cal = ImuCalibration(np.array([0.01, 0.02, -0.03]), np.diag([1.01, 0.99, 1.0]),
                         np.array([0.5, -0.2, 0.1]))
    add_calibration("alice", serial="SIM00001", directory=tmp_path / "profiles",
                    record=CalibrationRecord(date=utc_now_iso(), calibration=cal))
    out = tmp_path / "p.xdf"
    assert cli.main(["record", "--imu", "sim://writing", "--out", str(out), "--duration", "0.5",
                     "--profile", "alice", "--profiles-dir", str(tmp_path / "profiles"),
                     "--quiet", "--no-live"]) == 0
    profile = read_session(out).meta["profile"]
    assert profile["name"] == "alice" and profile["serial"] == "SIM00001"
    assert profile["accelerometer"]["offset_g"] == "0.01 0.02 -0.03"
    assert profile["accelerometer"]["scale"].split()[0] == "1.01"
    assert profile["gyroscope"]["bias_dps"] == "0.5 -0.2 0.1"
    missing = tmp_path / "missing.xdf"
    assert cli.main(["record", "--imu", "sim://writing", "--out", str(missing),
                     "--profile", "bob", "--profiles-dir", str(tmp_path / "profiles")]) == 2
    assert "bob" in capsys.readouterr().err
    assert not missing.exists()  # nothing is created before the inputs are known good


def test_a_device_failing_for_good_still_closes_the_session(tmp_path):
    from handfuse_app import cli
    board = PtyBoard(link=str(tmp_path / "rfcomm0"))
    stop = threading.Event()
    t = threading.Thread(target=_streaming_board, args=(board, stop), daemon=True)
    t.start()
    out = tmp_path / "failed.xdf"
    result = {}

    def record():
        result["rc"] = cli.main(["record", "--imu",
                                 f"motionnet+serial://{board.port}?reconnect=0",
                                 "--out", str(out), "--quiet", "--no-live"])

    r = threading.Thread(target=record)
    try:
        r.start()
        _wait_for(lambda: _imu_count(out) >= 100)
        board.vanish()
        r.join(30)
    finally:
        stop.set()
        t.join(5)
        board.close()
    assert result["rc"] == 1
    streams, _ = pyxdf.load_xdf(str(out))
    assert all("footer" in s for s in streams)
    markers = [s for s in streams if s["info"]["type"][0] == "Markers"][0]
    assert markers["time_series"][-1][0].startswith("stop: error: serial port")


def test_a_device_gone_quiet_reads_zero_hz_and_the_summary_says_how_much_was_stored(tmp_path):
    from handfuse_app.recorder import _Rate

    rate = _Rate(window_s=2.0)
    for k in range(20):
        rate.add(1.0 + 0.1 * k, 20)  # 200 Hz until t = 2.9 s
    assert 190 < rate.rate_hz(2.95, 0.0) < 210
    steady = _Rate(window_s=2.0)
    for k in range(200):  # 200 Hz read ten times a second: steady whatever the moment
        steady.add(0.1 * k, 20)
        for now_s in 0.1 * k + np.array([0.0, 0.03, 0.07]):
            if now_s > 3.0:
                assert abs(steady.rate_hz(now_s, 0.0) - 200.0) < 1.0, now_s
    assert rate.rate_hz(6.0, 0.0) == 0.0  # nothing since: not the rate it last had
    assert rate.rate_hz(0.1, 0.0) is None  # too soon to tell
    out = tmp_path / "s.xdf"
    r = _run(["record", "--imu", "sim://writing", "--out", str(out), "--duration", "1",
              "--quiet", "--no-live"])
    assert r.returncode == 0, r.stderr
    span = read_session(out).imu.t_s
    assert f"({_seconds(span[-1] - span[0])} s of them)" in r.stdout


def _seconds(seconds: float) -> str:
    """A length as the summary line gives it: hundredths below a second."""
    return f"{seconds:.2f}" if seconds < 1 else f"{seconds:.1f}"


def test_the_summary_gives_the_seconds_the_file_holds(tmp_path):
    """--duration 0.01 said 'recorded 0.4 s' for 0.07 s of samples: the loop checks the
    clock between reads, and the first read waited for the live fusion's start."""
    out = tmp_path / "short.xdf"
    r = _run(["record", "--imu", "sim://writing?shape=rectangle", "--kinect",
              "sim://writing?shape=rectangle&stream=kinect", "--out", str(out),
              "--duration", "0.01", "--quiet"])
    assert r.returncode == 0, r.stderr
    session = read_session(out)
    times = np.concatenate([session.imu.t_s, session.kinect.t_s])
    assert r.stdout.startswith(f"recorded {_seconds(times.max() - times.min())} s to "), \
        r.stdout
    # was "Kinect samples 3" (and "Kinect samples none" without one)
    assert f"IMU samples ({_seconds(np.ptp(session.imu.t_s))} s of them), " \
           f"{len(session.kinect)} Kinect samples, " in r.stdout, r.stdout
    (t_start, _), (t_stop, _) = session.meta["markers"][0], session.meta["markers"][-1]
    if t_stop - t_start > 0.3:  # a stop well past the time asked says why
        assert re.search(r"\(duration reached [\d.]+ s in: the live fusion held the loop up "
                         r"for [\d.]+ s; --no-live records without it\)", r.stdout), r.stdout


def test_the_summary_gives_the_seconds_samples_cover_and_names_the_gaps(tmp_path):
    """A board dropped for 5.3 s and back read '3954 IMU samples (25.1 s of them)': the gap
    was counted as data. A stretch without samples is left out and named."""
    from handfuse_app.commands.record import _summary_line
    from handfuse_app.recorder import RecordSummary
    from handfuse_app.samples import ImuStream

    class DroppedImu(_QuietImu):
        """2 s at 200 Hz, a 0.3-s hiccup, 1 s, a 1.5-s drop, 1 s; then the source ends."""

        def __init__(self):
            super().__init__()
            t_s, self.batches = 0.0, []
            for n, then_silent_s in ((400, 0.3), (200, 1.5), (200, 0.0)):
                t = t_s + np.arange(n) / 200
                t_s = t[-1] + 1 / 200 + then_silent_s
                self.batches.append(ImuStream(t, np.tile([0.0, 0.0, 1.0], (n, 1)),
                                              np.zeros((n, 3))))

        def read(self, *, timeout_s=0.1):
            if not self.batches:
                raise EOFError
            return self.batches.pop(0)

    out = tmp_path / "gap.xdf"
    summary = Recorder(imu=DroppedImu(), kinects=[], writer=SessionWriter(str(out)),
                       status=StatusLine(io.StringIO()), live=False).run()
    assert summary.imu_samples == 800
    t = read_session(out).imu.t_s
    assert np.diff(t).max() == pytest.approx(1.505)  # the file holds the drop as it came
    np.testing.assert_allclose(summary.imu_gaps_s, [1.505])  # the hiccup is data
    assert summary.imu_covered_s == pytest.approx(1.995 + 0.305 + 0.995 + 0.995)
    line = _summary_line(summary, None, live=False)
    assert f"800 IMU samples ({_seconds(summary.imu_covered_s)} s of them; 1 gap of 1.5 s), " \
        "no Kinect, " in line, line
    assert _seconds(summary.imu_covered_s) == "4.3"
    many = RecordSummary("s.xdf", 40.0, 5000, [], 2, "duration reached", imu_span_s=40.0,
                         stored_span_s=40.0, imu_gaps_s=(1.0, 5.3, 2.1, 0.7))
    assert "5000 IMU samples (30.9 s of them; 4 gaps, the longest 5.3 s, 2.1 s, 1.0 s), " \
        in _summary_line(many, None, live=False)
    two = RecordSummary("s.xdf", 40.0, 5000, [], 2, "duration reached", imu_span_s=40.0,
                        stored_span_s=40.0, imu_gaps_s=(0.8, 5.3))
    assert "(33.9 s of them; 2 gaps: 5.3 s, 0.80 s), " in _summary_line(two, None, live=False)


def test_a_late_stop_is_put_down_to_what_held_the_loop_up():
    from handfuse_app.recorder import RecordSummary

    summary = RecordSummary("s.xdf", 0.75, 15, [], 2, "duration reached", stored_span_s=0.07,
                            longest_poll_s=0.7, longest_poll_live_s=0.68)
    assert summary.late_stop(0.01) == "0.75 s in: the live fusion held the loop up for 0.70 s"
    slow_disk = RecordSummary("s.xdf", 0.75, 15, [], 2, "duration reached",
                              longest_poll_s=0.7, longest_poll_live_s=0.01)
    assert slow_disk.late_stop(0.01).endswith("reading the devices and writing the file "
                                              "held the loop up for 0.70 s")
    assert summary.late_stop(0.6) is None  # within the loop's own period or so
    assert summary.late_stop(None) is None


def test_the_stored_samples_start_with_the_recording(tmp_path):
    """The devices open after the live fusion's imports (about a second): the samples
    they sent meanwhile were stored as a burst stamped before the start (1 s recorded,
    '1.9 s of them')."""
    import re

    out = tmp_path / "r.xdf"
    r = _run(["record", "--imu", "sim://writing?shape=words&seed=3", "--out", str(out),
              "--duration", "1", "--quiet"])
    assert r.returncode == 0, r.stderr
    span_s = float(re.search(r"IMU samples \(([\d.]+) s of them\)", r.stdout).group(1))
    assert span_s < 1.4, r.stdout


def test_a_device_that_cannot_be_opened_is_named_by_its_flag(tmp_path):
    """'cannot connect to the Kinect bridge at 127.0.0.1:1' named neither --kinect nor the
    URL; a device failure keeps its exit status (1), and no session is started."""
    out = tmp_path / "k.xdf"
    r = _run(["record", "--imu", "sim://writing", "--kinect", "kinect+tcp://127.0.0.1:1",
              "--out", str(out), "--duration", "1"])
    assert r.returncode == 1
    assert r.stderr.startswith("handfuse-capture record: --kinect kinect+tcp://127.0.0.1:1: "
                               "cannot connect")
    assert len(r.stderr.strip().splitlines()) == 1 and not out.exists()


@pytest.mark.parametrize("stopped_by", ["duration", "Ctrl-C"])
def test_a_port_where_no_board_answers_keeps_the_session_and_says_so(tmp_path, capsys,
                                                                     monkeypatch, stopped_by):
    """A serial port with no board behind it recorded '0 IMU samples (0.00 s of them)',
    exit 0. The session is closed and kept (it holds the notes), the last line says no
    sample came and what to check, and the exit status is a failure's (Ctrl-C: 130)."""
    from handfuse_app import cli
    from handfuse_app.recorder import Recorder

    if stopped_by == "Ctrl-C":
        polls = []
        poll_once = Recorder._poll_once

        def interrupted_on_the_third(self, now, start_s):
            polls.append(now)
            if len(polls) == 3:
                raise KeyboardInterrupt
            poll_once(self, now, start_s)

        monkeypatch.setattr(Recorder, "_poll_once", interrupted_on_the_third)
    board = PtyBoard(link=str(tmp_path / "rfcomm0"))  # never polled: nothing answers
    out = tmp_path / "u.xdf"
    url = f"motionnet+serial://{board.link}?open_timeout_s=0.2"
    try:
        rc = cli.main(["record", "--imu", url, "--out", str(out), "--duration", "0.5",
                       "--no-live", "--quiet", "--note", "left hand, desk"])
    finally:
        board.close()
    assert rc == (130 if stopped_by == "Ctrl-C" else 1)
    captured = capsys.readouterr()
    assert captured.out == ""  # no summary of samples that are not there
    [line] = captured.err.splitlines()
    match = re.fullmatch(
        rf"handfuse-capture record: --imu {re.escape(url)}: no IMU sample arrived from it in "
        r"([\d.]+) s: check that the board is switched on, paired or plugged in as "
        rf"{re.escape(board.link)}, and sending at 115200 baud \(\?baud= sets the rate\); "
        rf"{re.escape(str(out))} is kept \(it holds 3 markers\): record again to another "
        r"--out", line)
    assert match, line
    assert 0.2 <= float(match.group(1)) < 30  # the open's wait and the recording's
    session = read_session(out)
    assert session.imu is None or len(session.imu) == 0
    texts = [text for _, text in session.meta["markers"]]
    stop = "stop: interrupted (Ctrl-C)" if stopped_by == "Ctrl-C" else "stop: duration reached"
    assert sorted(texts) == sorted(["start", "note: left hand, desk", stop])


def test_the_warm_up_says_why_it_waits_only_to_a_terminal():
    # a fresh numba cache under load printed it into captured stderr, before the one line
    # of a device error
    from handfuse_app.first_run import note_wanted as _warm_up_note_wanted

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    assert _warm_up_note_wanted(Terminal(), quiet=False)
    assert not _warm_up_note_wanted(Terminal(), quiet=True)
    assert not _warm_up_note_wanted(io.StringIO(), quiet=False)  # a pipe, a log file


def test_samples_that_came_just_before_the_stop_are_kept(tmp_path):
    """The loop reads the devices every 0.1 s; what they delivered after its last read and
    before the stop was dropped with the drivers. The stop now reads them once more and
    keeps what is stamped up to the stop."""
    from drivers.base import host_clock_s

    class LastMomentImu(_QuietImu):
        """Delivers 20 samples once the stop has been asked for, stamped just before it,
        and 5 more stamped after it."""

        def read(self, *, timeout_s=0.1):
            if rec._stop_reason is None or self.delivered:
                return None
            from handfuse_app.samples import ImuStream
            self.delivered = True
            t = host_clock_s() - 0.1 + np.arange(25) / 200
            t[20:] += 1.0  # after the stop: not recorded
            return ImuStream(t, np.tile([0.0, 0.0, 1.0], (25, 1)), np.zeros((25, 3)))

    imu = LastMomentImu()
    imu.delivered = False
    out = tmp_path / "last.xdf"
    rec = Recorder(imu=imu, kinects=[], writer=SessionWriter(str(out)), duration_s=0.3,
                   status=StatusLine(io.StringIO()), live=False)
    summary = rec.run()
    assert summary.imu_samples == 20
    assert len(read_session(out).imu.t_s) == 20


def test_a_failing_warm_up_of_the_live_fusion_does_not_stop_the_recording(tmp_path,
                                                                          monkeypatch, capsys):
    import pipelines.live
    from handfuse_app import cli

    def broken(**_):
        raise RuntimeError("kernels could not be compiled")

    monkeypatch.setattr(pipelines.live, "warm_up", broken)
    out = tmp_path / "w.xdf"
    rc = cli.main(["record", "--imu", "sim://writing?shape=words&seed=3", "--out", str(out),
                   "--duration", "0.5", "--quiet"])
    assert rc == 0
    assert len(read_session(out).imu.t_s) > 50
    assert capsys.readouterr().out.startswith("recorded ")


def test_replaying_a_cut_off_session_says_so(tmp_path, capsys):
    """export of a cut-off .xdf warns and names repair; record replaying it played what
    could be read without a word."""
    from handfuse_app import cli

    whole = tmp_path / "whole.xdf"
    assert cli.main(["record", "--imu", "sim://writing?shape=words&seed=3", "--out",
                     str(whole), "--duration", "1", "--quiet", "--no-live"]) == 0
    cut = tmp_path / "cut.xdf"
    cut.write_bytes(whole.read_bytes()[: int(0.6 * whole.stat().st_size)])
    capsys.readouterr()
    assert cli.main(["record", "--imu", f"replay://{cut}?speed=0", "--out",
                     str(tmp_path / "again.xdf"), "--duration", "0.3", "--quiet",
                     "--no-live"]) == 0
    err = capsys.readouterr().err
    assert f"warning: --imu replay://{cut}?speed=0: " in err
    assert "the session file is cut off" in err and "repair" in err


def _replay_dir(tmp_path):
    """A directory with a good imu.csv and kinect.csv, and bad CSV files beside them."""
    from handfuse_app.interchange import write_imu_csv, write_kinect_csv
    from handfuse_app.samples import ImuStream, KinectStream

    t = np.arange(100) / 200
    write_imu_csv(tmp_path / "imu.csv", ImuStream(t, np.tile([0, 0, 1.0], (100, 1)),
                                                  np.zeros((100, 3))))
    tk = np.arange(10) / 30
    write_kinect_csv(tmp_path / "kinect.csv", KinectStream(tk, np.ones((10, 3)),
                                                           np.full(10, 2, np.int8)))
    (tmp_path / "empty.csv").write_text("")
    (tmp_path / "header.csv").write_text("# a comment\nt,ax,ay,az,gx,gy,gz\n")
    (tmp_path / "garbage.csv").write_text("hello world\nnot, a, table\n")
    (tmp_path / "notes.txt").write_text("t,ax,ay,az,gx,gy,gz\n")
    return tmp_path


@pytest.mark.parametrize("url, message", [
    ("{d}/empty.csv", "{d}/empty.csv: empty file (no header row)"),
    ("{d}/header.csv", "{d}/header.csv: no data rows after the header"),
    ("{d}/garbage.csv", "{d}/garbage.csv: missing column(s) t, ax, ay, az, gx, gy, gz (header "
                        "is: hello world; expected t,ax,ay,az,gx,gy,gz)"),
    ("{d}/missing.csv", "replay://{d}/missing.csv?speed=0: {d}/missing.csv does not exist"),
    ("{d}/notes.txt", "replay://{d}/notes.txt?speed=0: {d}/notes.txt is not a file replay plays (a "
                      "session .xdf, an interchange .csv, a UTD-MHAD *_inertial.mat, or a "
                      "directory with imu.csv / kinect.csv)"),
    ("{d}/k.xdf", "replay://{d}/k.xdf?speed=0: {d}/k.xdf has no IMU samples (only Kinect "
                  "samples)"),
])
def test_a_bad_replay_file_is_named_with_what_is_wrong(tmp_path, capsys, url, message):
    """replay://DIR/empty.csv read DIR instead, and blamed it: 'DIR: directory has neither
    imu.csv nor kinect.csv' (or, with those beside it, played them without a word)."""
    from handfuse_app import cli
    from handfuse_app.session_xdf import MOCAP_CHANNELS

    d = _replay_dir(tmp_path)
    writer = SessionWriter(str(d / "k.xdf"))  # a Kinect and no IMU
    kinect = writer.add_stream(name="k", type="Mocap", channels=MOCAP_CHANNELS, rate_hz=30)
    writer.append(kinect, [0.0, 1 / 30], [[0.1, 0.2, 1.5, 2], [0.1, 0.2, 1.5, 2]])
    writer.close()
    out = tmp_path / "out" / "r.xdf"
    out.parent.mkdir()
    capsys.readouterr()
    assert cli.main(["record", "--imu", "replay://" + url.format(d=d) + "?speed=0", "--out",
                     str(out), "--duration", "0.3", "--quiet", "--no-live"]) == 2
    err = capsys.readouterr().err
    assert err == f"handfuse-capture record: {message.format(d=d)}\n"
    assert not out.exists()


def test_a_replayed_csv_of_another_name_plays_itself(tmp_path, capsys):
    from handfuse_app import cli

    d = _replay_dir(tmp_path)
    lines = (d / "imu.csv").read_text().splitlines()
    (d / "first.csv").write_text("\n".join(lines[:61]) + "\n")  # the header, 60 samples
    out = tmp_path / "r.xdf"
    assert cli.main(["record", "--imu", f"replay://{d}/first.csv?speed=0", "--out", str(out),
                     "--duration", "0.3", "--quiet", "--no-live"]) == 0
    assert len(read_session(out).imu) == 60  # not the 100 of the imu.csv beside it


@pytest.mark.parametrize("signum, reason", [
    (signal.SIGTERM, "terminated (SIGTERM)"),
    (signal.SIGHUP, "hung up (SIGHUP: the terminal closed)"),
    (signal.SIGINT, "interrupted (Ctrl-C)")])
def test_a_stop_signal_during_the_warm_up_says_nothing_was_recorded(tmp_path, monkeypatch,
                                                                    capsys, signum, reason):
    # the warm-up can take half a minute on a fresh machine: a SIGTERM or SIGHUP then
    # ended the command with 143 or 129 and not a word
    import pipelines.live
    from handfuse_app import cli

    def stopped_while_warming_up(**_):
        os.kill(os.getpid(), signum)
        time.sleep(5)  # the handler raises before this ends
        raise AssertionError("the signal was not acted on")

    monkeypatch.setattr(pipelines.live, "warm_up", stopped_while_warming_up)
    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGHUP)}
    out = tmp_path / "w.xdf"
    rc = cli.main(["record", "--imu", "sim://writing?shape=words&seed=3", "--out", str(out),
                   "--duration", "0.5"])
    assert rc == 128 + signum  # as the signal alone would have ended it (Ctrl-C: 130)
    assert capsys.readouterr().err.strip() == (
        f"handfuse-capture record: {reason} before the recording began: nothing was "
        "recorded")
    assert not out.exists()
    assert {s: signal.getsignal(s) for s in before} == before  # handed back


@pytest.mark.parametrize("signum, reason", [
    (signal.SIGTERM, "terminated (SIGTERM)"), (signal.SIGINT, "interrupted (Ctrl-C)")])
def test_a_stop_signal_whose_raise_is_swallowed_during_the_warm_up_still_stops(
        tmp_path, monkeypatch, capsys, signum, reason):
    # a SIGTERM 2.1 s after 'record' started landed in numba's ctypes callback: Python
    # printed "Exception ignored on calling ctypes callback function" and the recording
    # then ran on for ten minutes, until killed
    import pipelines.live
    from handfuse_app import cli

    def swallowing_warm_up(**_):
        try:
            os.kill(os.getpid(), signum)
            time.sleep(5)  # the handler raises before this ends
        except BaseException as exc:  # noqa: BLE001 - as ctypes does with a callback's
            sys.unraisablehook(types.SimpleNamespace(  # exception: reported, then dropped
                exc_type=type(exc), exc_value=exc, exc_traceback=exc.__traceback__,
                err_msg="Exception ignored on calling ctypes callback function", object=None))

    monkeypatch.setattr(pipelines.live, "warm_up", swallowing_warm_up)
    out = tmp_path / "w.xdf"
    rc = cli.main(["record", "--imu", "sim://writing?shape=words&seed=3", "--out", str(out),
                   "--duration", "0.5"])
    assert rc == 128 + signum
    assert capsys.readouterr().err.strip() == (
        f"handfuse-capture record: {reason} before the recording began: nothing was "
        "recorded")
    assert not out.exists()


def test_a_first_run_at_a_terminal_says_why_it_waits(tmp_path, monkeypatch):
    """fuse, export, plot and demo compile the kernels on a machine's first run: at a
    terminal a note says so once the wait passes NOTE_AFTER_S; with the cache in place,
    or into a pipe, nothing is written."""
    import io
    import time

    from handfuse_app import first_run

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    monkeypatch.setattr(first_run, "NOTE_AFTER_S", 0.01)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(first_run, "kernels_cached", lambda: False)
    screen = Terminal()
    note = first_run.compile_note("handfuse-capture export", screen)
    time.sleep(0.3)
    assert "handfuse-capture export: the fusion's kernels are compiled on the first run" \
        in screen.getvalue()
    note.cancel()
    assert first_run.compile_note("x", io.StringIO()) is None  # a pipe, a log file
    monkeypatch.setattr(first_run, "kernels_cached", lambda: True)
    assert first_run.compile_note("x", Terminal()) is None


def test_the_kernel_cache_is_found_beside_the_kernels():
    """After any fusion in this test run the cache of pipelines/kernels.py exists."""
    from handfuse_app import first_run
    from pipelines.kernels import hysteresis  # noqa: F401 - compiled or loaded: cached

    hysteresis(np.zeros(3), 0.1, 0.2)
    assert first_run.kernels_cached()


@pytest.mark.parametrize("cached", [True, False])
def test_the_compile_note_is_for_a_machine_without_the_compiled_kernels(monkeypatch, capsys,
                                                                        cached):
    """A slow start on a busy machine read 'kernels are compiled on the first run' long
    after they were."""
    import time

    from handfuse_app import first_run
    from handfuse_app.commands import record as record_command
    import pipelines.live

    monkeypatch.setattr(first_run, "NOTE_AFTER_S", 0.05)
    monkeypatch.setattr(first_run, "note_wanted", lambda stream, quiet=False: True)
    monkeypatch.setattr(first_run, "kernels_cached", lambda: cached)
    monkeypatch.setattr(pipelines.live, "warm_up", lambda with_page: time.sleep(0.3))
    record_command._warm_up_live_fusion(with_page=False, quiet=False)
    said = capsys.readouterr().err
    assert ("compiled on the first run" in said) == (not cached)


def test_the_summary_names_dropped_frames_and_a_device_lost_at_the_end():
    """A server killed 10 s into a 25-s recording: 'recorded 6.7 s ...: 1294 IMU samples
    (6.5 s of them), 196 Kinect samples, 4 markers (duration reached)', not a word of the
    18.5 s without either device; nor of 635 frames dropped on a shared port."""
    from handfuse_app.commands.record import _summary_line
    from handfuse_app.recorder import RecordSummary

    summary = RecordSummary("s.xdf", 25.0, 1294, [196], 4, "duration reached",
                            stats={"imu": {"dropped_frames": 635}}, imu_span_s=6.5,
                            stored_span_s=6.7, silent_at_end_s=(18.5, 18.3))
    line = _summary_line(summary, 25.0, live=False)
    assert "1294 IMU samples (6.5 s of them; 635 frames dropped on the link), " in line, line
    assert line.endswith("(duration reached; the IMU sent nothing in its last 18.5 s: lost at "
                         "6.5 s and not back; Kinect sent nothing in its last 18.3 s: lost at "
                         "6.7 s and not back)"), line
    fine = RecordSummary("s.xdf", 25.0, 5000, [750], 4, "duration reached", imu_span_s=25.0,
                         stored_span_s=25.0, silent_at_end_s=(0.02, 0.03))
    assert _summary_line(fine, 25.0, live=False).endswith("4 markers (duration reached)")


def test_a_recording_whose_board_goes_silent_says_so_at_the_end(tmp_path):
    from drivers.base import host_clock_s
    from handfuse_app.samples import ImuStream

    class GoesSilent(_QuietImu):
        """Sends for 0.3 s, then nothing."""

        def __init__(self):
            super().__init__()
            self.started_s = None

        def read(self, *, timeout_s=0.1):
            now = host_clock_s()
            self.started_s = self.started_s or now
            if now - self.started_s > 0.3:
                return None
            return ImuStream(np.array([now]), np.array([[0.0, 0.0, 1.0]]), np.zeros((1, 3)))

    writer = SessionWriter(str(tmp_path / "s.xdf"))
    summary = Recorder(imu=GoesSilent(), kinects=[], writer=writer, duration_s=2.6,
                       status=StatusLine(io.StringIO()), live=False).run()
    # the silence is the run's time less the board's 0.3 s, however late the loop stopped
    # (on a loaded machine it stopped 0.15 s past the 2.6 s asked)
    assert summary.silent_at_end_s[0] == pytest.approx(summary.elapsed_s - 0.3, abs=0.15)


def test_the_status_line_tells_bytes_without_frames_from_silence():
    # a serial line at another rate: 'no data for 5.0 s (connected, nothing sent)' while
    # 36096 bytes came that made no frame
    from handfuse_app.recorder import _Rate, _receiving

    rate = _Rate()
    assert _receiving(rate, 5.0, 10.0, 0.0, width=5, connected=True) == \
        "no data for 5.0 s (connected, nothing sent)"
    assert _receiving(rate, 5.0, 10.0, 0.0, width=5, connected=True, unframed=True) == \
        "no data for 5.0 s (bytes come, but no frame: check the baud rate)"
    assert _receiving(rate, 5.0, 10.0, 0.0, width=5, connected=False, unframed=True) == \
        "no data for 5.0 s (reconnecting)"


def test_a_session_file_that_cannot_be_created_names_the_flag():
    # '/sys/x.xdf: cannot create the session file (Permission denied)' named no flag
    r = _run(["record", "--imu", "sim://writing", "--out", "/proc/x.xdf", "--duration", "1"])
    assert r.returncode == 2 and r.stderr.startswith(
        "handfuse-capture record: --out /proc/x.xdf: cannot create the session file ("), r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_ctrl_c_ends_the_loop_between_polls_and_a_second_interrupts_at_once():
    """Raised as KeyboardInterrupt inside the live fusion's update, a Ctrl-C left its
    arrays unequal and the final live page failed ('could not broadcast input array from
    shape (1016,3) into shape (976,3)')."""
    from handfuse_app.recorder import install_stop_signals, restore_stop_signals

    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        pytest.skip("SIGINT is not Python's default here")
    said = []
    previous = install_stop_signals(lambda reason, number: said.append((reason, number)))
    try:
        signal.raise_signal(signal.SIGINT)  # handled, not raised
        assert said == [("interrupted (Ctrl-C)", signal.SIGINT)]
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
    finally:
        restore_stop_signals(previous)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_second_ctrl_c_while_the_last_page_is_drawn_still_closes_the_file(tmp_path):
    # Ctrl-C twice 50 ms apart during 'record --live-page': the second landed in the last
    # redraw of the page; the file was left without footers ('interrupted', exit 130)
    imu = open_driver("sim://writing?shape=words&seed=3&speed=0")
    imu.open()
    out = tmp_path / "twice.xdf"
    status = io.StringIO()
    rec = Recorder(imu=imu, kinects=[], writer=SessionWriter(str(out)), duration_s=0.3,
                   status=StatusLine(status), live=False, live_page=str(tmp_path / "p.png"))

    def interrupted_again(now_s, *, force=False):
        if force:
            raise KeyboardInterrupt

    rec.live.maybe_render = interrupted_again
    summary = rec.run()
    imu.close()
    assert summary.imu_samples > 0
    assert not read_session(out).meta["truncated"]
    assert repair(out).intact
    assert rec.live.page_failure == "a second Ctrl-C stopped its last redraw"
    assert "interrupted again: closing the session file without the live view's last " \
           "update" in status.getvalue()


def test_kinect_frames_from_before_the_recording_are_not_stored(tmp_path):
    """An LSL inlet hands over the frames its outlet sent before it was opened: the
    Kinect began 0.64 s before the first IMU sample ('recorded 3.6 s' for --duration 3)."""
    from drivers.base import DriverStats, host_clock_s
    from handfuse_app.samples import KinectStream

    class BufferedKinect:
        kind = "kinect"
        info = {"url": "buffered://", "kind": "kinect"}

        def __init__(self):
            self.stats, self.sent = DriverStats(), False

        def read(self, *, timeout_s=0.0):
            if self.sent:
                return None
            self.sent = True
            now = host_clock_s()
            t = now + np.arange(-20, 3) / 30.0  # 20 frames from before the start
            return KinectStream(t, np.tile([0.1, 0.2, 1.5], (t.size, 1)),
                                np.full(t.size, 2, dtype=np.int8))

        def drain_events(self):
            return []

    out = tmp_path / "k.xdf"
    imu = _QuietImu()
    recorder = Recorder(imu=imu, kinects=[BufferedKinect()], writer=SessionWriter(str(out)),
                        duration_s=0.3, status=StatusLine(io.StringIO()), live=False)
    summary = recorder.run()
    rec = read_session(out)
    start_s = rec.meta["markers"][0][0]
    assert summary.kinect_samples == [len(rec.kinect)] and 0 < len(rec.kinect) <= 3
    assert rec.kinect.t_s[0] >= start_s


def test_an_imu_and_a_kinect_of_two_simulations_are_warned_of(tmp_path):
    # seed 3's IMU and seed 4's Kinect were recorded as one session without a word
    imu = "sim://writing?shape=words&seed=3"
    r = _run(["record", "--imu", imu, "--kinect", "sim://writing?shape=words&seed=4&stream=kinect",
              "--out", str(tmp_path / "a.xdf"), "--duration", "0.5", "--no-live", "--quiet"])
    assert r.returncode == 0, r.stderr
    assert r.stderr == ("warning: --kinect sim://writing?shape=words&seed=4&stream=kinect: not "
                        "the simulation --imu plays, so the wrist it tracks is another (the "
                        "same simulation's Kinect: sim://writing?shape=words&seed=3&stream="
                        "kinect)\n"), r.stderr
    same = _run(["record", "--imu", imu, "--kinect", "sim://writing?stream=kinect&seed=3&"
                 "shape=words", "--out", str(tmp_path / "b.xdf"), "--duration", "0.5",
                 "--no-live", "--quiet"])
    assert same.returncode == 0 and "warning" not in same.stderr, same.stderr
