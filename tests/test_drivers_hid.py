"""motionnet+hid://: report handling against a stand-in at the hidapi boundary.

No virtual HID device can be created here; ``FakeDongle`` has exactly the four methods of
``HidapiTransport`` and behaves like the dongle: INFO / START / STOP commands in report
0x02, the frame stream split across 64-byte input reports 0x01.
"""

import numpy as np
import pytest

from drivers.motionnet import protocol as p
from drivers.motionnet import hid_driver as h
from drivers.registry import open_driver
from handfuse_app.errors import DriverError


class FakeDongle:
    instances = []
    present = True

    def __init__(self, vid, pid, serial):
        if not FakeDongle.present:
            raise OSError("open failed")
        self.vid, self.pid = vid, pid
        self.commands = []
        self.queue = []
        self.product, self.serial_number = "MotionNet dongle", "D1"
        self.unplugged = False
        FakeDongle.instances.append(self)

    def read(self, timeout_ms):
        if self.unplugged:
            raise OSError("read error")
        return self.queue.pop(0) if self.queue else b""

    def write(self, report):
        assert len(report) == 64 and report[0] == 0x02
        line = report[1:].rstrip(b"\0")
        self.commands.append(line.decode().strip())
        if line in (b"INFO\n", b"START\n"):
            self.queue += h.pack_reports(p.encode_info(serial="HID00007"))

    def close(self):
        pass

    def send(self, stream):
        self.queue += h.pack_reports(stream)


@pytest.fixture
def driver(monkeypatch):
    FakeDongle.instances = []
    FakeDongle.present = True
    monkeypatch.setattr(h.MotionNetHidDriver, "transport_factory", FakeDongle)
    d = open_driver("motionnet+hid://1209:A55A")
    d.open()
    yield d
    d.close()


def _frames(seqs):
    return b"".join(p.encode_sample(seq=i, t_us=i * 5000, acc=(0, 0, 8192), gyr=(0, 0, 0))
                    for i in seqs)


def _read_all(d, n=10):
    out = [d.read(timeout_s=0) for _ in range(n)]
    return [b for b in out if b is not None]


def test_report_helpers_known_bytes():
    reports = h.pack_reports(bytes(range(70)))
    assert [r[:2] for r in reports] == [b"\x01\x3e", b"\x01\x08"]
    assert all(len(r) == 64 for r in reports)
    assert h.unpack_report(reports[1]) == bytes(range(62, 70))
    assert h.unpack_report(b"\x03\x02ab") is None  # another report id
    assert h.unpack_report(b"\x01\x50" + bytes(62)) is None  # count too large
    assert h.pack_command(b"START\n")[:7] == b"\x02START\n"
    assert h.parse_vid_pid("1209:a55a", "u") == (0x1209, 0xA55A)


def test_frames_straddling_reports_decode(driver):
    dongle = FakeDongle.instances[-1]
    assert (dongle.vid, dongle.pid) == (0x1209, 0xA55A)
    assert dongle.commands == ["INFO", "START"]
    dongle.send(_frames(range(100)))  # 30-byte frames across 62-byte payloads
    dongle.queue.insert(3, b"\x05garbage-report".ljust(64, b"\0"))
    batches = _read_all(driver)
    seq = np.concatenate([b.seq for b in batches])
    assert seq.tolist() == list(range(100))
    np.testing.assert_allclose(np.concatenate([b.acc_g for b in batches])[:, 2], 1.0)
    assert driver.info["serial"] == "HID00007" and driver.info["transport"] == "hid"
    assert driver.stats.extra["bad_reports"] == 1


def test_unplug_and_replug_reconnects(driver):
    dongle = FakeDongle.instances[-1]
    dongle.send(_frames(range(10)))
    _read_all(driver)
    dongle.unplugged = True
    FakeDongle.present = False
    assert driver.read(timeout_s=0) is None
    assert driver.read(timeout_s=0.01) is None  # still absent: back-off
    FakeDongle.present = True
    for _ in range(200):
        driver.read(timeout_s=0.01)
        if driver.stats.reconnects:
            break
    new = FakeDongle.instances[-1]
    assert new is not dongle and new.commands == ["INFO", "START"]
    new.send(_frames(range(10, 20)))
    seq = np.concatenate([b.seq for b in _read_all(driver)])
    assert len(seq) == 10
    events = [e.text for e in driver.drain_events()]
    assert events[0].startswith("disconnected") and events[1].startswith("reconnected")


def test_absent_dongle_is_a_driver_error(monkeypatch):
    FakeDongle.present = False
    monkeypatch.setattr(h.MotionNetHidDriver, "transport_factory", FakeDongle)
    with pytest.raises(DriverError, match="1209:a55a"):
        open_driver("motionnet+hid://1209:a55a").open()


class _FakeHidModule:
    """The hidapi module as far as HidapiTransport uses it: ``device()`` whose open fails
    as hidapi's does ("open failed") for anything not in ``connected``, and
    ``enumerate()`` listing ``connected``."""

    def __init__(self, connected, *, held=False):
        self.connected = connected  # [(vid, pid, serial)]
        self.held = held  # every open fails, as when another program holds the device

    def enumerate(self, vid=0, pid=0):
        return [{"vendor_id": v, "product_id": p, "serial_number": s, "product_string": ""}
                for v, p, s in self.connected if vid in (0, v) and pid in (0, p)]

    def device(self):
        module = self

        class _Device:
            def open(self, vid, pid, serial=None):
                if module.held or not any((v, p) == (vid, pid) and serial in (None, s)
                                          for v, p, s in module.connected):
                    raise OSError("open failed")

        return _Device()


@pytest.mark.parametrize("connected, url, said", [
    ([], "motionnet+hid://1234:5678",
     "no HID device 1234:5678 is connected (hidapi lists no HID device at all)"),
    ([(0x046D, 0xC52B, "A"), (0x046D, 0xC52B, "B"), (0x8087, 0x0A2B, "")],
     "motionnet+hid://1234:5678",
     "no HID device 1234:5678 is connected (connected: 046d:c52b, 8087:0a2b; "
     "'handfuse-capture devices' lists them with their URLs)"),
    ([(0x1234, 0x5678, "D1")], "motionnet+hid://1234:5678?serial=D2",
     "no HID device 1234:5678 with serial 'D2' is connected (the ones connected have "
     "serial 'D1')")])
def test_an_absent_hid_device_is_a_bad_url_exit_2(monkeypatch, capsys, tmp_path, connected,
                                                  url, said):
    # was "cannot open HID device 1234:5678: open failed", exit 1, as if it had failed
    import sys

    from handfuse_app import cli
    from handfuse_app.errors import DeviceNotFoundError

    monkeypatch.setitem(sys.modules, "hid", _FakeHidModule(connected))
    with pytest.raises(DeviceNotFoundError) as info:
        open_driver(url).open()
    assert str(info.value) == said and info.value.exit_code == 2
    out = tmp_path / "s.xdf"
    assert cli.main(["record", "--imu", url, "--out", str(out), "--duration", "1",
                     "--no-live", "--quiet"]) == 2
    assert capsys.readouterr().err.splitlines() == [f"handfuse-capture record: --imu {url}: "
                                                    f"{said}"]
    assert not out.exists()


def test_a_connected_hid_device_that_will_not_open_stays_a_driver_error(monkeypatch):
    # listed but not opened (another program holds it, no permission): the device's
    # failure, exit 1, not a bad URL
    import sys

    monkeypatch.setitem(sys.modules, "hid", _FakeHidModule([(0x1234, 0x5678, "D1")],
                                                           held=True))
    with pytest.raises(DriverError, match="cannot open HID device 1234:5678: open failed") \
            as info:
        open_driver("motionnet+hid://1234:5678").open()
    assert info.value.exit_code == 1
