"""The contract every driver keeps (DESIGN.md section 8), run against each of them.

Live transports are real local channels (a pty, a loopback TCP bridge, an LSL outlet on
localhost); HID uses the stand-in at the hidapi boundary; sim and replay play data.
"""

import contextlib
import json
import socket
import sys
import threading
import time
import uuid

import numpy as np
import pytest

from drivers.base import Driver, DriverStats, DriverUrl, host_clock_s
from drivers.motionnet import hid_driver, protocol as p
from drivers.motionnet.pty_board import PtyBoard
from drivers import registry
from handfuse_app.errors import MissingDependencyError, UsageError
from handfuse_app.samples import ImuStream, KinectStream


def _frame(i):
    return p.encode_sample(seq=i & 0xFFFF, t_us=i * 5000, acc=(0, 0, 8192), gyr=(1, 2, 3))


@contextlib.contextmanager
def _plain(url):
    yield url


@contextlib.contextmanager
def _serial(tmp_path):
    board = PtyBoard()
    stop = threading.Event()

    def run():
        i = 0
        while not stop.is_set():
            board.poll_commands()
            if board.streaming:
                board.write(b"".join(_frame(i + k) for k in range(4)))
                i += 4
            time.sleep(0.02)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    try:
        yield f"motionnet+serial://{board.slave_path}"
    finally:
        stop.set()
        t.join(5)
        board.close()


class _StreamingDongle:
    def __init__(self, vid, pid, serial):
        self.product, self.serial_number = "stand-in", "S"
        self.i = 0
        self.queue = []

    def read(self, timeout_ms):
        if not self.queue:
            time.sleep(min(timeout_ms, 20) / 1000)
            self.queue = hid_driver.pack_reports(b"".join(_frame(self.i + k) for k in range(4)))
            self.i += 4
        return self.queue.pop(0)

    def write(self, report):
        pass

    def close(self):
        pass


@contextlib.contextmanager
def _hid(monkeypatch):
    monkeypatch.setattr(hid_driver.MotionNetHidDriver, "transport_factory", _StreamingDongle)
    yield "motionnet+hid://1209:a55a?open_timeout_s=0"


@contextlib.contextmanager
def _tcp():
    server = socket.create_server(("127.0.0.1", 0))
    stop = threading.Event()

    def run():
        server.settimeout(10)
        try:
            conn, _ = server.accept()
        except OSError:
            return
        i = 0
        with conn:
            while not stop.is_set():
                state = 0 if i % 7 == 3 else 2
                conn.sendall((json.dumps({"t": i / 30, "joints": {
                    "WristRight": [0.1, 0.2, 1.5, state]}}) + "\n").encode())
                i += 1
                time.sleep(1 / 30)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    try:
        yield f"kinect+tcp://127.0.0.1:{server.getsockname()[1]}"
    finally:
        stop.set()
        t.join(5)
        server.close()


@contextlib.contextmanager
def _lsl():
    import pylsl
    name = f"contract-{uuid.uuid4().hex[:8]}"
    info = pylsl.StreamInfo(name, "Mocap", 4, 30, "float32", name)
    chans = info.desc().append_child("channels")
    for label in ("WristRight_X", "WristRight_Y", "WristRight_Z", "WristRight_Conf"):
        chans.append_child("channel").append_child_value("label", label)
    outlet = pylsl.StreamOutlet(info)
    stop = threading.Event()

    def run():
        i = 0
        while not stop.is_set():
            outlet.push_sample([0.1, 0.2, 1.5, 0.0 if i % 7 == 3 else 1.0])
            i += 1
            time.sleep(1 / 30)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    try:
        yield f"kinect+lsl://?type=Mocap&name={name}"
    finally:
        stop.set()
        t.join(5)
        del outlet


@contextlib.contextmanager
def _replay_xdf(tmp_path, stream):
    from handfuse_app.session_xdf import IMU_CHANNELS, MOCAP_CHANNELS, SessionWriter
    path = tmp_path / "s.xdf"
    if not path.exists():
        w = SessionWriter(str(path))
        a = w.add_stream(name="imu", type="IMU", channels=IMU_CHANNELS, rate_hz=200)
        b = w.add_stream(name="k", type="Mocap", channels=MOCAP_CHANNELS, rate_hz=30)
        t = np.arange(400) / 200
        w.append(a, t, np.column_stack([np.zeros((400, 9)), np.arange(400)]))
        tk = np.arange(60) / 30
        w.append(b, tk, np.column_stack([np.ones((60, 3)), np.where(np.arange(60) % 5, 2, 0)]))
        w.close()
    yield f"replay://{path}?speed=4&stream={stream}"


@contextlib.contextmanager
def _replay_csv(tmp_path):
    from handfuse_app.interchange import write_imu_csv
    t = np.arange(300) / 200
    write_imu_csv(tmp_path / "imu.csv", ImuStream(t, np.tile([0, 0, 1.0], (300, 1)),
                                                  np.zeros((300, 3))))
    yield f"replay://{tmp_path}/imu.csv?speed=0"


@contextlib.contextmanager
def _replay_utd(tmp_path, stream):
    from scipy.io import savemat
    n = 150
    savemat(tmp_path / "a1_s1_t1_inertial.mat",
            {"d_iner": np.column_stack([np.tile([0, 0, 1.0], (n, 1)), np.zeros((n, 3))])})
    skel = np.zeros((20, 3, 40))
    skel[:, 2, :] = 2.0
    savemat(tmp_path / "a1_s1_t1_skeleton.mat", {"d_skel": skel})
    yield f"replay://{tmp_path}/a1_s1_t1_inertial.mat?speed=0&stream={stream}"


CASES = {
    "sim-imu": lambda tp, mp: _plain("sim://writing?shape=rectangle"),
    "sim-kinect": lambda tp, mp: _plain("sim://writing?shape=rectangle&stream=kinect"),
    "sim-nine-pose": lambda tp, mp: _plain("sim://nine-pose?speed=20"),
    "replay-xdf-imu": lambda tp, mp: _replay_xdf(tp, "imu"),
    "replay-xdf-kinect": lambda tp, mp: _replay_xdf(tp, "kinect"),
    "replay-csv": lambda tp, mp: _replay_csv(tp),
    "replay-utd-imu": lambda tp, mp: _replay_utd(tp, "imu"),
    "replay-utd-kinect": lambda tp, mp: _replay_utd(tp, "kinect"),
    "motionnet-serial": lambda tp, mp: _serial(tp),
    "motionnet-hid": lambda tp, mp: _hid(mp),
    "kinect-tcp": lambda tp, mp: _tcp(),
    "kinect-lsl": lambda tp, mp: _lsl(),
}


def _check_batch(batch, kind):
    n = len(batch)
    assert n > 0
    assert batch.t_s.shape == (n,) and batch.t_s.dtype.kind == "f"
    assert np.all(np.diff(batch.t_s) > 0)
    if kind == "imu":
        assert isinstance(batch, ImuStream)
        assert batch.acc_g.shape == (n, 3) and batch.gyro_dps.shape == (n, 3)
        assert np.all(np.isfinite(batch.acc_g)) and np.all(np.abs(batch.acc_g) < 20)
    else:
        assert isinstance(batch, KinectStream)
        assert batch.pos_m.shape == (n, 3)
        assert set(np.unique(batch.state)) <= {0, 1, 2}
        untracked = batch.state == 0
        assert np.all(np.isnan(batch.pos_m[untracked]))
        assert np.all(np.isfinite(batch.pos_m[~untracked]))


@pytest.mark.parametrize("case", sorted(CASES))
def test_driver_contract(case, tmp_path, monkeypatch):
    with CASES[case](tmp_path, monkeypatch) as url:
        driver = registry.open_driver(url)
        assert isinstance(driver, Driver)
        assert DriverUrl.parse(url).scheme in type(driver).schemes
        assert driver.kind in ("imu", "kinect")
        opened_s = host_clock_s()
        got = []
        last_t = -np.inf
        want = 60 if driver.kind == "imu" else 20
        with driver as d:
            deadline = time.monotonic() + 15
            while sum(len(b) for b in got) < want and time.monotonic() < deadline:
                try:
                    batch = d.read(timeout_s=0.05)
                except EOFError:
                    break
                if batch is None:
                    continue
                _check_batch(batch, d.kind)
                assert batch.t_s[0] > last_t  # increasing across batches too
                last_t = batch.t_s[-1]
                got.append(batch)
            info = d.info
            assert info["url"] == url and info["kind"] == d.kind
            assert all(isinstance(k, str) for k in info)
            assert isinstance(d.stats, DriverStats) and d.stats.samples > 0
            assert isinstance(d.drain_events(), list) and d.drain_events() == []
        driver.close()  # twice is fine
        assert sum(len(b) for b in got) >= want
        t = np.concatenate([b.t_s for b in got])
        assert t[0] > opened_s - 30 and t[-1] < host_clock_s() + 30  # on the host clock


def test_unknown_scheme_lists_the_known_ones():
    with pytest.raises(UsageError, match="motionnet\\+serial"):
        registry.open_driver("nosuch://x")


def test_missing_optional_package_names_it(tmp_path, monkeypatch):
    (tmp_path / "hf_fake_driver.py").write_text("import hf_not_installed_pkg\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(registry.BUILTIN, "fake", "hf_fake_driver:X")
    with pytest.raises(MissingDependencyError, match="hf_not_installed_pkg"):
        registry.open_driver("fake://x")
    sys.modules.pop("hf_fake_driver", None)


def test_third_party_drivers_come_from_the_entry_point_group(monkeypatch):
    class EntryPoint:
        name = "acme"

        def load(self):
            return ThirdParty

    class ThirdParty(Driver):
        schemes = ("acme",)

        def open(self):
            pass

        def read(self, *, timeout_s=0.1):
            return None

        def close(self):
            pass

    monkeypatch.setattr(registry, "_entry_point_drivers", lambda: {"acme": EntryPoint()})
    assert "acme" in registry.known_schemes()
    assert isinstance(registry.open_driver("acme://dev"), ThirdParty)


def test_sim_nine_pose_is_dispatched_to_its_driver():
    from drivers.sim_ninepose import NinePoseDriver
    assert registry.class_for_url(DriverUrl.parse("sim://nine-pose")) is NinePoseDriver
    with pytest.raises(UsageError, match="nine-pose"):
        registry.open_driver("sim://nonsense")


@pytest.mark.parametrize("url, unknown, a_known_one", [
    ("sim://writing?shaep=words", "shaep", "shape"),
    ("sim://nine-pose?sped=10", "sped", "speed"),
    ("sim://writing?shape=star&stream=kinect&seed=3&laps=1&loops=1", "loops", "loop"),
])
def test_a_misspelt_url_parameter_is_named_not_ignored(url, unknown, a_known_one):
    with pytest.raises(UsageError) as info:
        registry.open_driver(url)
    message = str(info.value)
    assert f"unknown parameter '{unknown}'" in message
    assert a_known_one in message.split("(known: ")[1].rstrip(")").split(", ")


def test_a_bare_device_path_is_answered_with_its_own_url():
    with pytest.raises(UsageError) as info:
        DriverUrl.parse("/dev/ttyS0")
    assert "(e.g. motionnet+serial:///dev/ttyS0, sim://writing)" in str(info.value)


def test_a_url_parameter_given_twice_is_refused():
    # '?baud=115200&baud=9600' took the last without a word
    with pytest.raises(UsageError) as info:
        DriverUrl.parse("motionnet+serial:///dev/rfcomm0?baud=115200&baud=9600")
    assert str(info.value) == ("device URL 'motionnet+serial:///dev/rfcomm0?baud=115200&"
                               "baud=9600': parameter 'baud' is given 2 times (115200, 9600); "
                               "give it once")


def test_every_documented_sim_parameter_is_known():
    url = ("sim://writing?shape=words&seed=3&stream=kinect&speed=2&loop=1&plane=air"
           "&duration_s=20&outages=1")
    assert registry.open_driver(url).url.query["plane"] == "air"
    assert registry.open_driver("sim://writing?shape=star&laps=2").url.query["laps"] == "2"
    # words=N as simulate's --words N: the session writes that many
    words = registry.open_driver("sim://writing?shape=words&seed=3&words=2")
    assert words._load().meta["n_words"] == 2


@pytest.mark.parametrize("query, message", [
    ("outages=-1", "parameter 'outages' must be >= 0, got -1"),
    ("outages=1001", "parameter 'outages' must be at most 1000, got 1001"),
    ("laps=0", "parameter 'laps' must be >= 1, got 0"),
    ("laps=1001", "parameter 'laps' must be at most 1000, got 1001"),
    ("seed=-1", "parameter 'seed' must be >= 0, got -1"),
    ("duration_s=inf", "parameter 'duration_s' must be a finite number, got inf"),
    ("duration_s=1e9", "parameter 'duration_s' must be at most 21600 s (6 h), got 1e9"),
    ("duration_s=1.5", "parameter 'duration_s' must be longer than the 2 s static start, "
                       "got 1.5"),
    ("shape=circle", "parameter 'shape' must be one of rectangle, triangle, star, words, got "
                     "'circle'"),
    ("plane=wall", "parameter 'plane' must be one of desk, air, tilted, got 'wall'"),
    ("shape=words&laps=2", "parameter 'laps' not used with shape=words (choose how many "
                           "with words=N)"),
    ("shape=words&words=0", "parameter 'words' must be >= 1, got 0"),
    ("words=2", "parameter 'words' only used with shape=words (a rectangle is traced laps "
                "times)"),
    ("laps=2&duration_s=30", "parameter 'laps' not used with duration_s (the shape repeats to "
                             "fill the duration); give one or the other"),
])
def test_sim_parameters_are_checked_as_the_simulate_flags_are(query, message):
    """outages=-1 recorded (exit 0) where simulate --outages -1 exits 2, and laps=0 was
    refused in simulate_session's own keywords: each names the URL and its parameter."""
    url = f"sim://writing?{query}"
    with pytest.raises(UsageError) as info:
        registry.open_driver(url)
    assert str(info.value) == f"device URL '{url}': {message}"


def test_sim_parameters_share_the_simulate_commands_limits(monkeypatch):
    from handfuse_app.commands import simulate

    monkeypatch.setattr(simulate, "MAX_LAPS", 3)
    registry.open_driver("sim://writing?laps=3")
    with pytest.raises(UsageError, match="parameter 'laps' must be at most 3, got 4"):
        registry.open_driver("sim://writing?laps=4")


def test_outages_that_do_not_fit_the_session_name_the_url_parameter():
    url = "sim://writing?duration_s=5&outages=1"
    driver = registry.open_driver(url)
    with pytest.raises(UsageError) as info:
        driver.open()
    assert str(info.value) == (f"device URL '{url}': parameter 'outages' has no room for a "
                               "1-s outage: outages are placed from 1 s into the writing to "
                               "1 s before the end, and the writing here (2.0-5.0 s) is too "
                               "short for that")


def test_a_looped_simulation_plays_back_and_forth_without_a_jump():
    # looped from its end to its start, the wrist jumped 10 cm in one frame (words seed 3
    # of 5 s; 20 cm for the whole 16-s session), and a page drew it as a straight line
    url = "sim://writing?shape=words&seed=3&duration_s=5&speed=0&loop=1"
    got = {}
    for stream in ("imu", "kinect"):
        with registry.open_driver(url + f"&stream={stream}") as d:
            batches = [b for b in (d.read(timeout_s=0.05) for _ in range(6)) if b is not None]
        got[stream] = batches
    t_imu = np.concatenate([b.t_s for b in got["imu"]])
    assert t_imu[-1] - t_imu[0] > 15  # three passes and more: forward, back, forward
    assert 0 < np.diff(t_imu).min() and np.diff(t_imu).max() < 0.1
    pos = np.concatenate([b.pos_m[b.state > 0] for b in got["kinect"]])
    assert np.linalg.norm(np.diff(pos, axis=0), axis=1).max() < 0.05  # 3 cm: an outlier


@pytest.mark.parametrize("speed", ["0", "10"])
def test_a_looped_replay_is_stamped_without_gaps_between_passes(tmp_path, speed):
    with _replay_csv(tmp_path) as url:  # 300 samples, 1.5 s
        driver = registry.open_driver(url.replace("speed=0", f"speed={speed}&loop=1"))
    got = []
    with driver as d:
        deadline = time.monotonic() + 15
        while sum(len(b) for b in got) < 3 * 300 and time.monotonic() < deadline:
            batch = d.read(timeout_s=0.05)
            if batch is not None:
                got.append(batch.t_s)
    t = np.concatenate(got)
    assert len(t) >= 900
    # passes follow each other one Kinect frame (1/30 s) apart, as recorded
    assert 0 < np.diff(t).min() and np.diff(t).max() < 1 / 30 + 1e-6
