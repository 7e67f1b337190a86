"""motionnet+serial:// on a real pseudo-terminal: pyserial opens it like any port.

Faults: garbage, flipped bytes, truncated and dropped frames, t_us wrap, the port
vanishing and coming back under the same name.
"""

import random
import threading
import time

import numpy as np
import pytest

from drivers.base import DriverUrl
from drivers.motionnet import protocol as p
from drivers.motionnet.pty_board import PtyBoard
from drivers.motionnet.serial_driver import MotionNetSerialDriver
from conftest import run_cli
from handfuse_app.errors import DeviceNotFoundError, DriverError


def _frame(i, t_us=None):
    return p.encode_sample(seq=i & 0xFFFF, t_us=(i * 5000 if t_us is None else t_us) & 0xFFFFFFFF,
                           acc=(8192, -4096, i % 1000), gyr=(655, 0, -655), mag=(1, 2, 3))


@pytest.fixture
def board(tmp_path):
    b = PtyBoard(link=str(tmp_path / "rfcomm0"), info_frame=p.encode_info(serial="MN000042"))
    yield b
    b.close()


class _Feeder:
    """Answers the host's commands and sends ``data`` once START arrived."""

    def __init__(self, board, data):
        self.board, self.data = board, data
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        deadline = time.monotonic() + 10
        while not self.board.streaming and time.monotonic() < deadline:
            self.board.poll_commands()
            time.sleep(0.002)
        for k in range(0, len(self.data), 2048):
            self.board.write_all(self.data[k:k + 2048])


def _open(board, query=""):
    d = MotionNetSerialDriver(DriverUrl.parse(f"motionnet+serial://{board.port}{query}"))
    d.open()
    return d


def _collect(driver, n, *, timeout_s=10.0, feeder=None):
    """Read until ``n`` samples, the feeder is done and the port quiet, or the deadline
    (a bound on failure, not a timing test)."""
    out = []
    deadline = time.monotonic() + timeout_s
    quiet = 0
    while sum(len(b) for b in out) < n and time.monotonic() < deadline:
        b = driver.read(timeout_s=0.05)
        if b is not None:
            out.append(b)
            quiet = 0
        elif feeder is not None and not feeder.thread.is_alive():
            quiet += 1
            if quiet >= 6:
                break
    if not out:
        return None, np.zeros(0, int)
    seq = np.concatenate([b.seq for b in out])
    return out, seq


def test_clean_stream_is_decoded_with_info_scales(board):
    feeder = _Feeder(board, b"".join(_frame(i) for i in range(400)))
    d = _open(board)
    batches, seq = _collect(d, 400)
    d.close()
    feeder.thread.join(5)
    board.poll_commands()
    assert board.commands[:2] == ["INFO", "START"] and board.commands[-1] == "STOP"
    assert seq.tolist() == list(range(400))
    acc = np.concatenate([b.acc_g for b in batches])
    gyr = np.concatenate([b.gyro_dps for b in batches])
    np.testing.assert_allclose(acc[0], [1.0, -0.5, 0.0])
    np.testing.assert_allclose(gyr[0], [10.0, 0.0, -10.0])
    t = np.concatenate([b.t_s for b in batches])
    assert np.all(np.diff(t) > 0)
    assert d.info["serial"] == "MN000042" and d.info["rate_hz"] == "200"
    assert d.stats.crc_failures == 0 and d.stats.dropped_frames == 0


def test_garbage_truncation_and_drops_are_survived_and_counted(board):
    rng = random.Random(3)
    data = b""
    skipped = {50, 51, 52, 300}  # never sent: 2 gaps, 4 frames dropped
    truncated = {100, 200}  # cut short: 2 more gaps of 1
    for i in range(500):
        if i in skipped:
            continue
        frame = _frame(i)
        data += bytes(rng.randrange(256) for _ in range(rng.randrange(0, 12)))
        data += frame[:20] if i in truncated else frame
    feeder = _Feeder(board, data)
    d = _open(board)
    _, seq = _collect(d, 500 - 6, feeder=feeder)
    d.close()
    assert seq.tolist() == [i for i in range(500) if i not in skipped | truncated]
    assert d.stats.dropped_frames == 6
    assert d.stats.seq_gaps == 4


def test_flipped_bytes_never_give_a_corrupted_sample(board):
    rng = random.Random(11)
    data = bytearray(b"".join(_frame(i) for i in range(3000)))
    for k in range(len(data)):
        if rng.random() < 0.01:
            data[k] ^= rng.randrange(1, 256)
    feeder = _Feeder(board, bytes(data))
    d = _open(board)
    batches, seq = _collect(d, 3000, feeder=feeder)
    d.close()
    acc = np.concatenate([b.acc_g for b in batches])
    expected = np.column_stack([np.full(seq.size, 1.0), np.full(seq.size, -0.5),
                                (seq % 1000) / 8192.0])
    np.testing.assert_array_equal(acc, expected)
    assert 2000 < seq.size < 3000
    assert d.stats.crc_failures > 300
    assert d.stats.dropped_frames == 3000 - seq.size - (2999 - seq[-1])


def test_device_clock_wrap_keeps_host_time_increasing(board):
    start = 2**32 - 100 * 5000
    data = b"".join(_frame(i, t_us=start + i * 5000) for i in range(300))
    _Feeder(board, data)
    d = _open(board)
    batches, seq = _collect(d, 300)
    d.close()
    t = np.concatenate([b.t_s for b in batches])
    assert seq.size == 300
    assert np.all(np.diff(t) > 0)
    # device spacing is 5 ms across the wrap; the mapping keeps it (slew bound 0.5)
    assert np.diff(t).min() >= 0.0025 - 1e-9


def _stream(board, stop, battery_mv=(None,)):
    """Answer the host and stream frames until ``stop``; every 20th frame is followed by a
    status frame of ``battery_mv[0]`` unless that is None."""
    i = 0
    while not stop.is_set():
        board.poll_commands()
        if board.streaming:
            board.write(_frame(i))
            if battery_mv[0] is not None and i % 20 == 0:
                board.write(p.encode_status(battery_mv=battery_mv[0]))
            i += 1
        time.sleep(0.002)


def test_port_vanishing_reconnects_and_marks_the_gap(board):
    stop = threading.Event()
    th = threading.Thread(target=_stream, args=(board, stop), daemon=True)
    th.start()
    d = _open(board)
    try:
        _, seq1 = _collect(d, 50)
        assert d.connected
        board.vanish()
        deadline = time.monotonic() + 5
        while not any("disconnected" in e.text for e in d._events) and time.monotonic() < deadline:
            d.read(timeout_s=0.05)
        assert not d.connected  # the recorder's status reads "reconnecting"
        board.reappear()
        _, seq2 = _collect(d, 50)
    finally:
        stop.set()
        th.join(5)
        d.close()
    events = [e.text for e in d.drain_events()]
    assert seq1.size >= 50 and seq2.size >= 50
    assert any(e.startswith("disconnected") for e in events)
    assert any(e.startswith("reconnected") and "gap" in e for e in events)
    assert d.stats.reconnects == 1
    assert board.commands.count("START") == 2  # the board was restarted after reconnecting


def test_a_reconnected_board_has_its_battery_read_anew(board):
    """The reading from before the gap stood as the board's battery after a reconnect
    (the board may have been swapped or restarted) until its next status frame."""
    battery_mv = [3900]
    stop = threading.Event()

    def read_until(predicate):
        deadline = time.monotonic() + 10
        while not predicate() and time.monotonic() < deadline:
            d.read(timeout_s=0.05)
        return predicate()

    th = threading.Thread(target=_stream, args=(board, stop, battery_mv), daemon=True)
    th.start()
    d = _open(board)
    try:
        assert read_until(lambda: d.stats.extra.get("battery_mv") == 3900)
        battery_mv[0] = None  # no status frame from here on
        board.vanish()
        assert read_until(lambda: not d.connected)
        board.reappear()
        assert read_until(lambda: d.stats.reconnects == 1)
        _collect(d, 50)
        assert "battery_mv" not in d.stats.extra and "low_battery" not in d.stats.extra
        battery_mv[0] = 3700
        assert read_until(lambda: d.stats.extra.get("battery_mv") == 3700)
    finally:
        stop.set()
        th.join(5)
        d.close()


def test_the_board_survives_its_port_vanishing_under_its_own_thread():
    """A test's board thread died now and then (EBADF: the master closed between its check
    and its read), so the port-vanishing recording never got its samples back."""
    board = PtyBoard()
    board.streaming = True
    frame = p.encode_sample(seq=0, t_us=0, acc=(0, 0, 8192), gyr=(0, 0, 0))
    stop, errors = threading.Event(), []

    def serve():
        try:
            while not stop.is_set():
                board.poll_commands()
                board.write(frame, force=True)
        except OSError as exc:
            errors.append(exc)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        for _ in range(300):  # it failed within the first few before
            board.vanish()
            board.reappear()
    finally:
        stop.set()
        thread.join(10)
        board.close()
    assert not errors and not thread.is_alive()


def test_reconnect_disabled_makes_a_lost_port_an_error(board):
    d = _open(board, "?reconnect=0&open_timeout_s=0")
    board.vanish()
    with pytest.raises(DriverError, match="lost"):
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            d.read(timeout_s=0.05)
    d.close()


def test_missing_port_is_a_bad_url_exit_2(tmp_path):
    # the URL names no device at all: the user's input is wrong, not the device
    d = MotionNetSerialDriver(DriverUrl.parse(f"motionnet+serial://{tmp_path}/nope"))
    with pytest.raises(DeviceNotFoundError, match="nope: no such serial port") as info:
        d.open()
    assert isinstance(info.value, DriverError) and info.value.exit_code == 2
    result = run_cli("record", "--imu", f"motionnet+serial://{tmp_path}/nope",
                     "--out", tmp_path / "s.xdf", "--duration", "1")
    assert result.returncode == 2 and "no such serial port" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not (tmp_path / "s.xdf").exists()


@pytest.mark.parametrize("baud", ["0", "-5"])
def test_a_baud_rate_below_one_is_a_bad_url_exit_2(board, tmp_path, baud):
    # 0 recorded "0 IMU samples", exit 0 (on POSIX it hangs the line up); -5 failed as the
    # port's fault, exit 1
    url = f"motionnet+serial://{board.link}?baud={baud}"
    result = run_cli("record", "--imu", url, "--out", tmp_path / "s.xdf", "--duration", "1")
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip().splitlines() == [
        f"handfuse-capture record: device URL '{url}': baud must be > 0, got {baud}"]
    assert not (tmp_path / "s.xdf").exists()


def test_port_that_cannot_be_opened_is_a_driver_error(board, monkeypatch):
    # a port that is there but will not open (another program holds it) is the device's
    # failure, exit 1; a plain file stood in for one here until it became a bad URL
    import serial

    def busy(*_, **__):
        raise serial.SerialException("[Errno 16] Device or resource busy")

    monkeypatch.setattr(serial, "Serial", busy)
    d = MotionNetSerialDriver(DriverUrl.parse(f"motionnet+serial://{board.link}"))
    with pytest.raises(DriverError, match="cannot open serial port .*busy") as info:
        d.open()
    assert info.value.exit_code == 1


@pytest.mark.parametrize("kind", ["regular file", "directory"])
def test_a_file_or_directory_named_as_the_port_is_a_bad_url_exit_2(tmp_path, kind):
    # a regular file read "Could not configure port: (25, 'Inappropriate ioctl for
    # device')", exit 1, as if the port had failed
    path = tmp_path / "port"
    if kind == "directory":
        path.mkdir()
    else:
        path.write_bytes(b"not a port")
    d = MotionNetSerialDriver(DriverUrl.parse(f"motionnet+serial://{path}"))
    with pytest.raises(DeviceNotFoundError) as info:
        d.open()
    assert info.value.exit_code == 2
    result = run_cli("record", "--imu", f"motionnet+serial://{path}",
                     "--out", tmp_path / "s.xdf", "--duration", "1", "--no-live")
    assert result.returncode == 2, result.stderr
    assert result.stderr.splitlines() == [
        f"handfuse-capture record: --imu motionnet+serial://{path}: {path}: is a {kind}, "
        "not a serial port ('handfuse-capture devices' lists the ones here)"]
    assert not (tmp_path / "s.xdf").exists()
    if kind == "regular file":
        assert path.read_bytes() == b"not a port"  # opened by pyserial, left as it was


@pytest.mark.parametrize("board_does, hint", [
    ("nothing", "check that the board is switched on, paired or plugged in as {port}, and "
                "sending at 115200 baud (?baud= sets the rate)"),
    ("noise", "2000 bytes came but no MotionNet frame: check the baud rate (115200 here, "
              "?baud= sets it; the board's is 115200 unless it was changed)"),
    ("info only", "the board (serial MN000042) answered but streamed no samples: switch it "
                  "off and on again")])
def test_a_board_that_sends_no_sample_is_told_apart_by_what_came(board, board_does, hint):
    # record's last word on a session without IMU samples says what to check: the
    # port's state tells a silent line from one at the wrong rate or a stuck board
    feeder = None
    if board_does == "noise":  # a line at another rate: its answers to INFO and START
        board.info_frame = b"\x00\xff" * 500
    if board_does != "nothing":
        feeder = _Feeder(board, b"")
    # noise that comes while open() waits is refused there (below): this is noise after it
    d = _open(board, "?open_timeout_s=0" if board_does == "noise" else "?open_timeout_s=0.5")
    try:
        _collect(d, 1, timeout_s=1.0, feeder=feeder)
        assert d.stats.samples == 0
        assert d.silence_hint() == hint.format(port=board.port)
    finally:
        d.close()


def test_a_port_that_talks_but_never_in_frames_is_refused_on_opening_exit_2(board, tmp_path):
    # a GPS, a modem, or a line at another baud rate on the port: record ran on for as
    # long as asked (until Ctrl-C without --duration), storing nothing, then exit 1
    board.info_frame = b"$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,,*47\r\n" * 20
    done = threading.Event()

    def answer_every_command():  # each START and INFO is answered with the text above
        while not done.wait(0.002):
            board.poll_commands()

    threading.Thread(target=answer_every_command, daemon=True).start()
    d = MotionNetSerialDriver(DriverUrl.parse(f"motionnet+serial://{board.port}"
                                              "?open_timeout_s=0.5"))
    try:
        with pytest.raises(DeviceNotFoundError) as info:
            d.open()
        assert info.value.exit_code == 2
        assert str(info.value).startswith(f"serial port {board.port}: ")
        assert "but no MotionNet frame: it is not a MotionNet board, or check the baud " \
               "rate" in str(info.value)
        out = tmp_path / "s.xdf"
        result = run_cli("record", "--imu", f"motionnet+serial://{board.port}", "--out", out,
                         "--duration", "3", "--no-live")
    finally:
        done.set()
    assert result.returncode == 2, result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and "no MotionNet frame: it is not a MotionNet board" in lines[0]
    assert not out.exists()


def test_a_board_whose_first_bytes_are_noise_still_opens(board):
    # a few stray bytes before the INFO answer (a line settling) are no reason to refuse
    board.info_frame = b"\x00\xff" * 100 + p.encode_info(serial="MN000042")
    feeder = _Feeder(board, b"".join(_frame(i) for i in range(50)))
    d = _open(board)
    try:
        assert d.info["serial"] == "MN000042"
        _, seq = _collect(d, 50, feeder=feeder)
        assert list(seq) == list(range(50))
    finally:
        d.close()


def test_a_board_that_restarted_on_a_port_that_stayed_is_started_again(board):
    # a board reset 4 s in on a USB serial port that stayed waited for START: the
    # recording got nothing more from it ('connected, nothing sent' to the end)
    stop = threading.Event()

    def stream():  # 200 Hz while streaming, as the board does after START
        i = 0
        while not stop.wait(0.02):
            board.poll_commands()
            if board.streaming:
                board.write(b"".join(_frame(i + k) for k in range(4)))
                i += 4

    threading.Thread(target=stream, daemon=True).start()
    d = _open(board)
    try:
        assert _collect(d, 40)[0] is not None
        board.streaming = False  # the reset: it sends nothing until told to START
        commands_before = len(board.commands)
        _, seq = _collect(d, 40, timeout_s=8.0)
        assert len(seq) >= 40  # streaming again
        assert board.commands[commands_before:] == ["START"]
        events = [e.text for e in d.drain_events()]
        assert events == [f"no sample for 2 s on serial port {board.port}: START sent again "
                          "(a board that restarted waits for it)"]
    finally:
        stop.set()
        d.close()
