"""`handfuse-capture devices`: what is visible now (a live LSL outlet, stand-in ports)."""

import json
import uuid
from types import SimpleNamespace

import pytest

from handfuse_app import cli
from handfuse_app.commands import devices


def _port(device, description, hwid, vid=None, pid=None):
    return SimpleNamespace(device=device, description=description, hwid=hwid, vid=vid, pid=pid,
                           manufacturer="FTDI" if vid else None, serial_number=None)


def test_devices_lists_serial_hid_and_lsl(monkeypatch, capsys):
    import pylsl
    from serial.tools import list_ports
    import hid

    monkeypatch.setattr(list_ports, "comports", lambda: [
        _port("/dev/ttyUSB0", "FT232R USB UART", "USB VID:PID=0403:6001", 0x0403, 0x6001),
        _port("/dev/rfcomm0", "n/a", "n/a")])
    monkeypatch.setattr(hid, "enumerate", lambda *a: [
        {"vendor_id": 0x1209, "product_id": 0xA55A, "product_string": "MotionNet dongle",
         "manufacturer_string": "Lab", "serial_number": "D1"}] * 2)
    name = f"dev-{uuid.uuid4().hex[:8]}"
    outlet = pylsl.StreamOutlet(pylsl.StreamInfo(name, "Mocap", 4, 30, "float32", name))
    assert cli.main(["devices", "--json", "--lsl-wait", "1.0"]) == 0
    found = json.loads(capsys.readouterr().out)
    del outlet
    links = {p["device"]: p["link"] for p in found["serial"]}
    assert links == {"/dev/ttyUSB0": "USB", "/dev/rfcomm0": "Bluetooth"}
    assert found["serial"][0]["url"] == "motionnet+serial:///dev/rfcomm0?baud=115200"
    assert [d["url"] for d in found["hid"]] == ["motionnet+hid://1209:a55a"]
    mine = [s for s in found["lsl"] if s["name"] == name]
    assert mine and mine[0]["url"] == f"kinect+lsl://?type=Mocap&name={name}"
    assert found["problems"] == []


def test_devices_text_output_and_a_failing_subsystem(monkeypatch, capsys):
    def broken():
        raise OSError("no udev")

    monkeypatch.setattr(devices, "serial_ports", broken)
    monkeypatch.setattr(devices, "hid_devices", lambda: [])
    assert cli.main(["devices", "--no-lsl"]) == 0
    out = capsys.readouterr().out
    assert "Serial ports (0):" in out and "HID devices (0):" in out
    assert "(not listed: serial ports: no udev)" in out


def test_devices_lists_the_simulated_devices_and_they_open():
    """A newcomer without hardware finds the simulated devices in the listing; each URL it
    shows opens as a device (the listing cannot go stale)."""
    import re

    from conftest import run_cli
    from drivers import registry

    done = run_cli("devices", "--no-lsl")
    assert done.returncode == 0, done.stderr
    urls = re.findall(r"^\s+(sim://\S+)", done.stdout, flags=re.MULTILINE)
    assert "sim://writing?shape=words&seed=3&stream=kinect" in urls and "sim://nine-pose" in urls
    for url in urls:
        driver = registry.open_driver(url)
        driver.open()
        driver.close()


def test_two_lsl_cameras_of_one_name_are_listed_with_urls_that_tell_them_apart(capsys):
    """Two served simulations (or two cameras) publishing one name were both listed as
    kinect+lsl://?type=Mocap&name=..., a URL record then refuses as matching two."""
    pylsl = pytest.importorskip("pylsl")
    name = f"dev-{uuid.uuid4().hex[:8]}"
    outlets = [pylsl.StreamOutlet(pylsl.StreamInfo(name, "Mocap", 4, 30, "float32", sid))
               for sid in (f"{name}-a", f"{name}-b")]
    assert cli.main(["devices", "--json", "--lsl-wait", "1.0"]) == 0
    found = json.loads(capsys.readouterr().out)
    del outlets
    urls = sorted(s["url"] for s in found["lsl"] if s["name"] == name)
    assert urls == [f"kinect+lsl://?type=Mocap&name={name}&source_id={name}-a",
                    f"kinect+lsl://?type=Mocap&name={name}&source_id={name}-b"]
