"""Kinect drivers on real local channels: an LSL outlet on localhost, a loopback TCP bridge."""

import json
import socket
import threading
import time
import uuid

import numpy as np
import pytest

from drivers.registry import open_driver
from handfuse_app.errors import DriverError


def _collect(driver, until, *, timeout_s=10.0):
    """Read batches until ``until(batches)`` holds or the deadline (a failure bound)."""
    out = []
    deadline = time.monotonic() + timeout_s
    while not until(out) and time.monotonic() < deadline:
        b = driver.read(timeout_s=0.05)
        if b is not None:
            out.append(b)
    return out


def _n(batches):
    return sum(len(b) for b in batches)


# -- TCP NDJSON -------------------------------------------------------------------------
class Bridge:
    """A loopback NDJSON server that sends what the test gives it to each connection."""

    def __init__(self):
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.conn = None

    def accept(self):
        self.server.settimeout(10)
        self.conn, _ = self.server.accept()

    def send(self, data: bytes):
        self.conn.sendall(data)

    def hang_up(self):
        self.conn.close()
        self.conn = None

    def close(self):
        if self.conn:
            self.conn.close()
        self.server.close()


def _line(t, pos=(0.1, 0.2, 1.5), state=2, joint="WristRight"):
    return (json.dumps({"t": t, "body": 0, "joints": {joint: [*pos, state],
                                                      "HandRight": [9, 9, 9, 2]}}) + "\n").encode()


@pytest.fixture
def bridge():
    b = Bridge()
    yield b
    b.close()


def _tcp_driver(bridge, query=""):
    d = open_driver(f"kinect+tcp://127.0.0.1:{bridge.port}{query}")
    t = threading.Thread(target=bridge.accept)
    t.start()
    d.open()
    t.join(10)
    return d


def test_tcp_bad_lines_are_counted_and_skipped(bridge):
    d = _tcp_driver(bridge, "?max_line=1024")
    bad = [b"not json\n", b'{"joints": {}}\n', b'{"t": "x", "joints": {}}\n',
           b'{"t": 5.5, "joints": {"WristRight": [1, 2, 3, 7]}}\n', b"[1, 2]\n",
           b'{"t": 5.6, "joints": {"WristRight": [1, "a", 3, 2]}}\n']
    oversized = b'{"t": 5.7, "pad": "' + b"x" * 5000 + b'"}\n'
    data = (_line(5.0) + bad[0] + _line(5.1, state=1) + b"".join(bad[1:]) + oversized
            + _line(5.2, joint="Head") + _line(5.3) + _line(5.25) + b"\n")
    for k in range(0, len(data), 700):  # the oversized line arrives in pieces
        bridge.send(data[k:k + 700])
    batches = _collect(d, lambda b: _n(b) >= 4)
    d.close()
    k = np.concatenate([b.state for b in batches])
    pos = np.concatenate([b.pos_m for b in batches])
    assert k.tolist() == [2, 1, 0, 2]  # 5.2 has no WristRight: NotTracked
    np.testing.assert_allclose(pos[0], [0.1, 0.2, 1.5])
    assert np.isnan(pos[2]).all()
    assert d.stats.bad_lines == len(bad) + 1 + 1  # + oversized + out-of-order 5.25
    assert d.stats.extra["oversized_lines"] == 1
    t = np.concatenate([b.t_s for b in batches])
    assert np.all(np.diff(t) > 0)
    # one burst: the bridge's spacing is kept, the newest line lands at its arrival
    np.testing.assert_allclose(np.diff(t), [0.1, 0.1, 0.1], atol=1e-6)


def test_tcp_bridge_hang_up_is_not_tracked_then_reconnects(bridge):
    d = _tcp_driver(bridge)
    bridge.send(b"".join(_line(1.0 + i / 30) for i in range(10)))
    first = _collect(d, lambda b: _n(b) >= 10)
    assert d.connected  # the recorder's status: "connected, nothing sent" when quiet
    bridge.hang_up()
    lost = _collect(d, lambda b: any(0 in x.state for x in b))
    assert not d.connected  # "reconnecting"
    accept = threading.Thread(target=bridge.accept)
    accept.start()
    deadline = time.monotonic() + 10
    while d.stats.reconnects == 0 and time.monotonic() < deadline:
        d.read(timeout_s=0.05)
    accept.join(10)
    assert d.connected
    again = []
    for i in range(10):  # live lines, each read before the next is sent
        bridge.send(_line(50.0 + i / 30))
        again += _collect(d, lambda b: _n(b) >= 1)
    d.close()
    assert _n(first) == 10
    assert lost[-1].state.tolist() == [0]
    assert _n(again) == 10 and set(np.concatenate([b.state for b in again])) == {2}
    events = [e.text for e in d.drain_events()]
    assert any("lost" in e for e in events) and any("reconnected" in e for e in events)
    assert any("resumed" in e for e in events)


def test_tcp_no_bridge_is_a_driver_error():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(DriverError, match=f"127.0.0.1:{port}"):
        open_driver(f"kinect+tcp://127.0.0.1:{port}").open()


# -- LSL --------------------------------------------------------------------------------
def _outlet(name, labels, source_id=None):
    import pylsl
    info = pylsl.StreamInfo(name, "Mocap", len(labels), 30, "float32", source_id or name)
    chans = info.desc().append_child("channels")
    for label in labels:
        chans.append_child("channel").append_child_value("label", label)
    return pylsl.StreamOutlet(info)


LABELS = ["HandRight_X", "HandRight_Y", "HandRight_Z", "HandRight_Conf",
          "WristRight_Conf", "WristRight_Z", "WristRight_Y", "WristRight_X"]


def _push(outlet, rows):
    import pylsl
    now = pylsl.local_clock()
    for i, row in enumerate(rows):
        outlet.push_sample(row, now - (len(rows) - i) / 30)


def _wait_consumer(outlet):
    deadline = time.monotonic() + 10
    while not outlet.have_consumers() and time.monotonic() < deadline:
        time.sleep(0.01)


def test_lsl_picks_the_wrist_by_label_and_maps_confidence():
    name = f"k-{uuid.uuid4().hex[:8]}"
    outlet = _outlet(name, LABELS)
    d = open_driver(f"kinect+lsl://?type=Mocap&name={name}")
    d.open()
    _wait_consumer(outlet)
    _push(outlet, [[9, 9, 9, 1, conf, 1.5, 0.2, 0.1] for conf in (1.0, 0.5, 0.0, 1.0)])
    batches = _collect(d, lambda b: _n(b) >= 4)
    d.close()
    state = np.concatenate([b.state for b in batches])
    pos = np.concatenate([b.pos_m for b in batches])
    assert state.tolist() == [2, 1, 0, 2]
    np.testing.assert_allclose(pos[0], [0.1, 0.2, 1.5], rtol=1e-6)
    assert np.isnan(pos[2]).all()
    t = np.concatenate([b.t_s for b in batches])
    np.testing.assert_allclose(np.diff(t), 1 / 30, atol=1e-4)  # sender's stamps, corrected
    assert d.info["name"] == name and "time_correction_s" in d.info
    del outlet


def test_lsl_stream_stopping_and_restarting_is_picked_up_again():
    name = f"k-{uuid.uuid4().hex[:8]}"
    outlet = _outlet(name, LABELS, source_id=name)
    d = open_driver(f"kinect+lsl://?type=Mocap&name={name}&lost_after_s=0.3")
    d.open()
    _wait_consumer(outlet)
    _push(outlet, [[0, 0, 0, 0, 1.0, 1.5, 0.2, 0.1]] * 5)
    first = _collect(d, lambda b: _n(b) >= 5)
    del outlet  # the sender goes away
    lost = _collect(d, lambda b: any(0 in x.state for x in b))
    outlet = _outlet(name, LABELS, source_id=name)  # ... and comes back
    _wait_consumer(outlet)
    _push(outlet, [[0, 0, 0, 0, 1.0, 1.6, 0.2, 0.1]] * 5)
    again = _collect(d, lambda b: any(np.any(x.state == 2) for x in b), timeout_s=15)
    d.close()
    del outlet
    assert _n(first) == 5
    assert lost[-1].state.tolist() == [0]
    assert again and again[-1].pos_m[-1, 2] == pytest.approx(1.6)
    events = [e.text for e in d.drain_events()]
    assert any("lost" in e for e in events) and any("resumed" in e for e in events)


def test_lsl_missing_wrist_channels_and_missing_stream_are_errors():
    name = f"k-{uuid.uuid4().hex[:8]}"
    outlet = _outlet(name, ["Head_X", "Head_Y", "Head_Z"])
    with pytest.raises(DriverError, match="WristRight_X"):
        open_driver(f"kinect+lsl://?type=Mocap&name={name}").open()
    del outlet
    with pytest.raises(DriverError, match="no LSL stream"):
        open_driver(f"kinect+lsl://?type=Mocap&name=absent-{name}&timeout_s=0.3").open()


class _Stopped(Exception):
    pass


def test_a_signal_during_a_resolve_that_finds_nothing_is_acted_on_soon():
    # 'record --kinect kinect+lsl://?name=nothere' with Ctrl-C or SIGTERM 3 s in ended
    # 7.7 s in: Python's handler waited for liblsl's 5-s resolve to return
    import os
    import signal

    def stop(*_):
        raise _Stopped

    previous = signal.signal(signal.SIGUSR1, stop)
    timer = threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGUSR1))
    started_s = time.monotonic()
    try:
        timer.start()
        with pytest.raises(_Stopped):
            open_driver(f"kinect+lsl://?name=absent-{uuid.uuid4().hex[:8]}&timeout_s=6").open()
    finally:
        timer.cancel()
        signal.signal(signal.SIGUSR1, previous)
    assert time.monotonic() - started_s < 3.0  # a slice of the resolve, not all 6 s of it


_OUTLET_SCRIPT = ("from drivers.lsl_library import import_pylsl\n"
                  "pylsl = import_pylsl()\n"
                  "pylsl.StreamOutlet(pylsl.StreamInfo('q', 'Mocap', 4, 30, 'float32', 'q'))\n")


@pytest.mark.parametrize("own_config", [False, True])
def test_liblsl_info_lines_are_off_unless_the_user_configures_lsl(tmp_path, own_config):
    """liblsl's INFO lines ("Loaded default config", its build) stay off stderr; a
    configuration of the user's own (LSLAPICFG) is not overridden."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    env.pop("LSLAPICFG", None)
    if own_config:
        config = tmp_path / "lsl_api.cfg"
        config.write_text("[log]\nlevel = 0\n")
        env["LSLAPICFG"] = str(config)
    done = subprocess.run([sys.executable, "-c", _OUTLET_SCRIPT], env=env, cwd=tmp_path,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert ("INFO|" in done.stderr) == own_config, done.stderr
