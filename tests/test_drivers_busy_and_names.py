"""Devices that are busy, named wrongly or ambiguously, and the names a replay gives its
device: each as a user met it, on real channels (a pty, loopback TCP, LSL on localhost).

- a serial port another record holds is refused, not shared (the second's STOP stopped
  the board under the first);
- /dev/null is no serial port (it failed as the port's fault, in pyserial's words);
- a TCP port no socket can have is a bad URL, and a refused connection says what to check;
- an LSL URL two streams match is refused, naming the URL that selects each;
- a replayed session names its board as the board named itself (profiles made from a
  replay were filed under 'unknown').
"""

import os
import uuid

import numpy as np
import pytest

from conftest import run_cli
from drivers import kinect_lsl
from drivers.base import DriverUrl
from drivers.motionnet import protocol as p
from drivers.motionnet.pty_board import PtyBoard
from drivers.motionnet.serial_driver import MotionNetSerialDriver
from drivers.registry import open_driver
from handfuse_app.cli import main
from handfuse_app.errors import DeviceNotFoundError, DriverError, UsageError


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


# -- kinect+tcp:// ports ----------------------------------------------------------------
@pytest.mark.parametrize("port", ["99999", "65536", "0", "-1", "abc", "5555x"])
def test_a_tcp_port_no_socket_can_have_is_a_bad_url_before_anything_opens(port):
    url = f"kinect+tcp://127.0.0.1:{port}"
    with pytest.raises(UsageError) as info:
        open_driver(url)
    assert str(info.value) == (f"device URL '{url}': the port must be a number from 1 to "
                               f"65535, got '{port}'")


def test_record_with_a_port_above_65535_exits_2_before_the_imu_opens(board, tmp_path):
    url = "kinect+tcp://127.0.0.1:99999"
    result = run_cli("record", "--imu", f"motionnet+serial://{board.port}", "--kinect", url,
                     "--out", tmp_path / "s.xdf", "--duration", "1", "--no-live")
    assert result.returncode == 2, result.stderr
    assert result.stderr.splitlines() == [
        f"handfuse-capture record: device URL '{url}': the port must be a number from 1 to "
        "65535, got '99999'"]
    board.poll_commands()
    assert board.commands == [] and not (tmp_path / "s.xdf").exists()


def _free_port() -> int:
    import socket
    with socket.socket() as s:  # bound, never listening: a connection to it is refused
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_refused_tcp_connection_says_what_to_check(tmp_path):
    port = _free_port()
    url = f"kinect+tcp://127.0.0.1:{port}"
    result = run_cli("record", "--imu", "sim://writing", "--kinect", url,
                     "--out", tmp_path / "s.xdf", "--duration", "1", "--no-live")
    assert result.returncode == 1, result.stderr
    assert result.stderr.splitlines() == [
        f"handfuse-capture record: --kinect {url}: cannot connect to the Kinect bridge at "
        f"127.0.0.1:{port}: nothing is listening there (connection refused); check that the "
        "Kinect bridge, or 'handfuse-capture simulate --serve', is running on 127.0.0.1 and "
        f"serving port {port}"]
    assert not (tmp_path / "s.xdf").exists()


# -- an LSL URL two streams match ---------------------------------------------------------
def _outlet(name, source_id):
    pylsl = pytest.importorskip("pylsl")
    info = pylsl.StreamInfo(name, "Mocap", 4, 30, "float32", source_id)
    chans = info.desc().append_child("channels")
    for label in ("WristRight_X", "WristRight_Y", "WristRight_Z", "WristRight_Conf"):
        chans.append_child("channel").append_child_value("label", label)
    return pylsl.StreamOutlet(info)


@pytest.fixture
def two_namesakes():
    """Two LSL Mocap streams of one name, as two `simulate --serve` publish."""
    name = f"k-{uuid.uuid4().hex[:8]}"
    ids = (f"{name}-pid1", f"{name}-pid2")
    outlets = [_outlet(name, sid) for sid in ids]
    yield name, ids
    del outlets


def test_an_lsl_url_two_streams_match_is_refused_naming_each_streams_url(two_namesakes):
    import socket
    name, ids = two_namesakes
    url = f"kinect+lsl://?type=Mocap&name={name}"
    with pytest.raises(UsageError) as info:
        open_driver(url).open()
    host = socket.gethostname()
    text = str(info.value)
    assert info.value.exit_code == 2
    assert text.startswith(f"{url}: 2 LSL streams match (source_id '")
    for sid in ids:  # either order: that in which they answered
        assert f"source_id '{sid}' on {host}" in text
        assert f"{url}&source_id={sid}" in text
    assert "; select one: " in text and " or " in text


@pytest.mark.parametrize("which", [0, 1])
def test_the_source_id_in_the_url_selects_one_of_them(two_namesakes, which):
    name, ids = two_namesakes
    d = open_driver(f"kinect+lsl://?type=Mocap&name={name}&source_id={ids[which]}")
    d.open()
    try:
        assert d.info["source_id"] == ids[which]
    finally:
        d.close()


def test_record_with_an_ambiguous_lsl_url_exits_2_in_one_line(two_namesakes, tmp_path):
    name, _ = two_namesakes
    url = f"kinect+lsl://?type=Mocap&name={name}"
    result = run_cli("record", "--imu", "sim://writing", "--kinect", url,
                     "--out", tmp_path / "s.xdf", "--duration", "1", "--no-live")
    assert result.returncode == 2, result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"handfuse-capture record: {url}: 2 LSL "
                                                   "streams match")
    assert not (tmp_path / "s.xdf").exists()


def _stream(name, source_id, hostname):
    return {"name": name, "source_id": source_id, "hostname": hostname}


def test_selecting_urls_take_the_fewest_properties_that_tell_the_streams_apart():
    # stand-ins for resolved streams: two hosts cannot be had in a test
    query = {"type": "Mocap", "name": "kinect"}
    by_id = [_stream("kinect", "cam-1", "lab"), _stream("kinect", "cam-2", "lab")]
    assert kinect_lsl.selecting_urls(by_id, query=query) == [
        "kinect+lsl://?type=Mocap&name=kinect&source_id=cam-1",
        "kinect+lsl://?type=Mocap&name=kinect&source_id=cam-2"]
    by_host = [_stream("kinect", "cam", "lab-a"), _stream("kinect", "cam", "lab-b")]
    assert kinect_lsl.selecting_urls(by_host, query=query) == [
        "kinect+lsl://?type=Mocap&name=kinect&hostname=lab-a",
        "kinect+lsl://?type=Mocap&name=kinect&hostname=lab-b"]
    # no name given: the names tell them apart; an empty source_id selects nothing
    by_name = [_stream("left cam", "", "lab"), _stream("right", "", "lab")]
    assert kinect_lsl.selecting_urls(by_name, query={"type": "Mocap", "joint": "HandRight"}) \
        == ["kinect+lsl://?type=Mocap&joint=HandRight&name=left%20cam",
            "kinect+lsl://?type=Mocap&joint=HandRight&name=right"]
    twins = [_stream("kinect", "cam", "lab"), _stream("kinect", "cam", "lab")]
    assert kinect_lsl.selecting_urls(twins, query=query) is None


def test_the_devices_listing_urls_tell_namesakes_apart_and_leave_others_short():
    streams = [_stream("handfuse-sim-kinect", "handfuse-sim-kinect-pid7", "vm"),
               _stream("handfuse-sim-kinect", "handfuse-sim-kinect-pid9", "vm"),
               _stream("KinectV2", "KinectV2", "lab")]
    assert kinect_lsl.listing_urls(streams) == [
        "kinect+lsl://?type=Mocap&name=handfuse-sim-kinect&source_id=handfuse-sim-kinect-pid7",
        "kinect+lsl://?type=Mocap&name=handfuse-sim-kinect&source_id=handfuse-sim-kinect-pid9",
        "kinect+lsl://?type=Mocap&name=KinectV2"]


# -- the board a replay names -------------------------------------------------------------
def _session(path, *, imu_rows=None, serial="MN000042", kinect_source_id="cam-7"):
    """A session as record writes one: the board's serial in the IMU stream's device
    description and as its source_id; the Kinect's own source_id. ``imu_rows``: (t_s,
    values in IMU_CHANNELS order); a board at rest by default."""
    from handfuse_app.session_xdf import IMU_CHANNELS, MOCAP_CHANNELS, SessionWriter
    if imu_rows is None:
        t = np.arange(400) / 200
        imu_rows = t, np.column_stack([np.tile([0, 0, 1.0], (400, 1)), np.zeros((400, 6)),
                                       np.arange(400)])
    w = SessionWriter(str(path))
    device = {"url": "motionnet+serial:///dev/rfcomm0", "kind": "imu", "device": "MotionNet",
              "serial": serial}
    a = w.add_stream(name="MotionNet", type="IMU", channels=IMU_CHANNELS, rate_hz=200,
                     desc={"device": device}, source_id=serial)
    b = w.add_stream(name="Kinect", type="Mocap", channels=MOCAP_CHANNELS, rate_hz=30,
                     source_id=kinect_source_id)
    w.append(a, *imu_rows)
    tk = np.arange(60) / 30
    w.append(b, tk, np.column_stack([np.ones((60, 3)), np.full(60, 2)]))
    w.close()
    return path


def _nine_poses(seed: int):
    """The samples of a board going through the calibration poses (sim://nine-pose's)."""
    from handfuse_app.calibration.simulate import (nine_pose_ups, random_sensor_errors,
                                                   simulate_session)
    imu = simulate_session(errors=random_sensor_errors(np.random.default_rng(seed)),
                           ups=nine_pose_ups(extra=0), seed=seed + 1, hold_s=6.0,
                           move_s=2.0, t0_s=100.0)
    n = len(imu)
    return imu.t_s, np.column_stack([imu.acc_g, imu.gyro_dps, np.zeros((n, 3)), np.arange(n)])


def test_a_replay_names_the_recorded_board_and_streams_as_they_named_themselves(tmp_path):
    path = _session(tmp_path / "s.xdf")
    with open_driver(f"replay://{path}?speed=0") as imu:
        assert imu.info["serial"] == "MN000042" and imu.info["source_id"] == "MN000042"
    with open_driver(f"replay://{path}?speed=0&stream=kinect") as kinect:
        assert kinect.info["source_id"] == "cam-7" and "serial" not in kinect.info


def test_a_session_recorded_from_a_replay_keeps_the_boards_serial(tmp_path, capsys):
    from handfuse_app.session_xdf import read_session
    source = _session(tmp_path / "s.xdf")
    out = tmp_path / "again.xdf"
    assert main(["record", "--imu", f"replay://{source}?speed=0", "--out", str(out),
                 "--no-live", "--quiet"]) == 0
    capsys.readouterr()
    imu = [s for s in read_session(out).meta["streams"] if s["type"] == "IMU"]
    assert imu[0]["header"]["source_id"] == "MN000042"  # it was 'replay://...?speed=0'


def test_calibrating_from_a_replay_files_it_under_the_recorded_board(tmp_path, capsys):
    from profiles import store
    session = _session(tmp_path / "np.xdf", imu_rows=_nine_poses(8), serial="SIM9P008")
    # at 200x a 10-ms stall of a loaded machine was 2 s of the recording: the wizard's
    # first capture "moved" and every pose after it came one pose late (1 run in 9)
    code = main(["calibrate", "--device", f"replay://{session}?speed=50", "--profile",
                 "frank", "--yes", "--profiles-dir", str(tmp_path / "p")])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "for device 'SIM9P008'?" in out  # it was 'unknown'
    profile, _ = store.load_profile("frank", tmp_path / "p")
    assert list(profile.devices) == ["SIM9P008"]


def test_a_port_the_user_may_not_open_says_which_group_lets_them(board, tmp_path,
                                                                  monkeypatch):
    # pyserial's "could not open port P: [Errno 13] Permission denied: 'P'" was passed on
    # as it came, naming the port twice and not the usual cause (root, running the tests,
    # passes any permission bits: the refusal is pyserial's own exception)
    import grp

    import serial

    def refused(port, **_):
        raise serial.SerialException(13, f"could not open port {port}: [Errno 13] "
                                         f"Permission denied: '{port}'")

    monkeypatch.setattr(serial, "Serial", refused)
    group = grp.getgrgid(os.stat(board.port).st_gid).gr_name
    with pytest.raises(DriverError) as info:
        _serial(board.port).open()
    assert info.value.exit_code == 1
    assert str(info.value) == (
        f"cannot open serial port {board.port}: permission denied (is your user in the "
        f"group '{group}' that owns it? sudo usermod -aG {group} $USER adds it; log in "
        "again after)")


def test_a_port_named_without_its_directory_is_a_bad_url_that_names_the_right_one(tmp_path):
    # motionnet+serial://ttyS0 (two slashes) was pyserial's "could not open port ttyS0:
    # [Errno 2] No such file or directory: 'ttyS0'", exit 1, as if the port had failed
    name = next((n for n in ("ttyS0", "ttyS1", "tty", "null") if os.path.exists(f"/dev/{n}")))
    result = run_cli("record", "--imu", f"motionnet+serial://{name}", "--out",
                     tmp_path / "s.xdf", "--duration", "1", "--no-live", cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert result.stderr.splitlines() == [
        f"handfuse-capture record: --imu motionnet+serial://{name}: {name}: no such serial "
        f"port; motionnet+serial:///dev/{name} names /dev/{name} ('handfuse-capture "
        "devices' lists the ones here)"]
    assert not (tmp_path / "s.xdf").exists()
