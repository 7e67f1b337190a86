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
