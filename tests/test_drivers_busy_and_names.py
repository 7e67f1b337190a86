"""Devices that are busy, named wrongly or ambiguously, and the names a replay gives its
device: each as a user met it, on real channels (a pty, loopback TCP, LSL on localhost).

- a serial port another record holds is refused, not shared (the second's STOP stopped
  the board under the first);
- /dev/null is no serial port (it failed as the port's fault, in pyserial's words).
"""

import pytest

from conftest import run_cli
from drivers.base import DriverUrl
from drivers.motionnet import protocol as p
from drivers.motionnet.pty_board import PtyBoard
from drivers.motionnet.serial_driver import MotionNetSerialDriver
from handfuse_app.errors import DeviceNotFoundError, DriverError


# -- a serial port in use --------------------------------------------------------------
@pytest.fixture
def board(tmp_path):
    b = PtyBoard(link=str(tmp_path / "rfcomm0"), info_frame=p.encode_info(serial="MN000042"))
    yield b
    b.close()


def _serial(port: str) -> MotionNetSerialDriver:
    # open_timeout_s=0: the board is not polled here, so no INFO answer is waited for
    return MotionNetSerialDriver(DriverUrl.parse(f"motionnet+serial://{port}?open_timeout_s=0"))


def test_a_port_another_driver_holds_is_refused_and_its_board_keeps_streaming(board):
    first = _serial(board.port)
    first.open()
    try:
        second = _serial(board.port)
        with pytest.raises(DriverError) as info:
            second.open()
        board.poll_commands()
        # the second sent nothing: no START of its own, and no STOP on closing
        second.close()
        board.poll_commands()
        assert board.commands == ["INFO", "START"] and board.streaming
    finally:
        first.close()
    assert info.value.exit_code == 1 and not isinstance(info.value, DeviceNotFoundError)
    assert str(info.value) == (
        f"cannot open serial port {board.port}: it is in use by another program (another "
        "'handfuse-capture record' or 'calibrate'?); stop that one, or name another port")


def test_record_on_a_port_in_use_is_one_line_and_writes_nothing(board, tmp_path):
    holder = _serial(board.port)
    holder.open()
    url = f"motionnet+serial://{board.port}"
    try:
        result = run_cli("record", "--imu", url, "--out", tmp_path / "s.xdf",
                         "--duration", "1", "--no-live")
    finally:
        holder.close()
    assert result.returncode == 1, result.stderr
    assert result.stderr.splitlines() == [
        f"handfuse-capture record: --imu {url}: cannot open serial port {board.port}: it is "
        "in use by another program (another 'handfuse-capture record' or 'calibrate'?); "
        "stop that one, or name another port"]
    assert not (tmp_path / "s.xdf").exists()


def test_a_port_is_free_again_once_its_holder_closed_it(board):
    first = _serial(board.port)
    first.open()
    first.close()
    again = _serial(board.port)
    again.open()  # the lock went with the first's close
    try:
        assert again.connected
    finally:
        again.close()


def test_dev_null_is_no_serial_port_exit_2(tmp_path):
    d = _serial("/dev/null")
    with pytest.raises(DeviceNotFoundError) as info:
        d.open()
    assert info.value.exit_code == 2
    result = run_cli("record", "--imu", "motionnet+serial:///dev/null",
                     "--out", tmp_path / "s.xdf", "--duration", "1", "--no-live")
    assert result.returncode == 2, result.stderr
    assert result.stderr.splitlines() == [
        "handfuse-capture record: --imu motionnet+serial:///dev/null: /dev/null: is a "
        "character device that is not a terminal, not a serial port ('handfuse-capture "
        "devices' lists the ones here)"]
    assert not (tmp_path / "s.xdf").exists()
