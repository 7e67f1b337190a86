"""`handfuse-capture devices`: serial ports, HID devices and LSL streams visible now."""

from __future__ import annotations

from handfuse_app.errors import UsageError, number_text

HELP = "list serial ports, HID devices and LSL streams visible now, with their device URLs"
MAX_LSL_WAIT_S = 60.0  # pylsl waits forever for a negative time
# always there: a newcomer without hardware finds the devices to try record with
_SIMULATED = """Simulated devices (always available, no hardware):
  sim://writing?shape=words&seed=3                 a writing session's IMU (MotionNet frames)
  sim://writing?shape=words&seed=3&stream=kinect   the same session's Kinect wrist joint
      parameters: shape (rectangle, triangle, star, words), seed, plane (desk, air,
      tilted), duration_s, outages, laps, words (as simulate's flags); speed (playback
      rate), loop
  sim://nine-pose                                  a board going through the calibration poses"""


def add_arguments(parser) -> None:
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    parser.add_argument("--lsl-wait", type=float, default=1.0, metavar="S",
                        help="how long to listen for LSL streams (default 1 s)")
    parser.add_argument("--no-lsl", action="store_true", help="skip the LSL search")


def serial_ports() -> list[dict]:
    from serial.tools import list_ports
    out = []
    for port in sorted(list_ports.comports(), key=lambda p: p.device):
        text = " ".join(str(x) for x in (port.device, port.description, port.hwid) if x)
        if "rfcomm" in port.device or "bluetooth" in text.lower():
            link = "Bluetooth"
        elif port.vid is not None:
            link = "USB"
        else:
            link = "serial"
        desc = port.description if port.description and port.description != "n/a" else ""
        out.append({"device": port.device, "link": link, "description": desc,
                    "manufacturer": port.manufacturer or "", "serial_number": port.serial_number or "",
                    "vid_pid": f"{port.vid:04x}:{port.pid:04x}" if port.vid is not None else "",
                    "url": f"motionnet+serial://{port.device}?baud=115200"})
    return out


def hid_devices() -> list[dict]:
    import hid
    out = []
    seen = set()
    for d in hid.enumerate():
        key = (d["vendor_id"], d["product_id"], d.get("serial_number"))
        if key in seen:  # one line per device, not per interface
            continue
        seen.add(key)
        out.append({"vid_pid": f"{d['vendor_id']:04x}:{d['product_id']:04x}",
                    "product": d.get("product_string") or "",
                    "manufacturer": d.get("manufacturer_string") or "",
                    "serial_number": d.get("serial_number") or "",
                    "url": f"motionnet+hid://{d['vendor_id']:04x}:{d['product_id']:04x}"})
    return out


def lsl_streams(wait_s: float) -> list[dict]:
    from drivers.kinect_lsl import listing_urls
    from drivers.lsl_library import import_pylsl

    pylsl = import_pylsl()
    out = []
    for info in pylsl.resolve_streams(wait_time=wait_s):
        out.append({"name": info.name(), "type": info.type(),
                    "channels": info.channel_count(), "rate_hz": info.nominal_srate(),
                    "source_id": info.source_id(), "hostname": info.hostname()})
    # two streams of one name (two served simulations, two cameras) listed one URL
    mocap = [e for e in out if e["type"] == "Mocap"]
    for entry, url in zip(mocap, listing_urls(mocap)):
        entry["url"] = url
    return sorted(out, key=lambda e: (e["type"], e["name"]))


def _probe(what: str, fn, problems: list):
    try:
        return fn()
    except ImportError as exc:
        problems.append(f"{what}: needs the Python package '{exc.name}'")
    except Exception as exc:  # noqa: BLE001 - one missing subsystem must not hide the rest
        problems.append(f"{what}: {exc}")
    return []


def run(args) -> int:
    import json

    if not 0 <= args.lsl_wait <= MAX_LSL_WAIT_S:  # also refuses nan
        raise UsageError(f"--lsl-wait: must be between 0 and {MAX_LSL_WAIT_S:g} s, "
                         f"got {number_text(args.lsl_wait)}")

    problems: list[str] = []
    found = {"serial": _probe("serial ports", serial_ports, problems),
             "hid": _probe("HID devices", hid_devices, problems),
             "lsl": [] if args.no_lsl else _probe("LSL streams",
                                                   lambda: lsl_streams(args.lsl_wait), problems)}
    if args.json:
        print(json.dumps({**found, "problems": problems}, indent=2))
        return 0
    print(f"Serial ports ({len(found['serial'])}):")
    for p in found["serial"]:
        extra = ", ".join(x for x in (p["link"], p["description"], p["manufacturer"],
                                      p["vid_pid"]) if x)
        print(f"  {p['device']:<16} {extra}\n      {p['url']}")
    print(f"HID devices ({len(found['hid'])}):")
    for d in found["hid"]:
        extra = ", ".join(x for x in (d["product"], d["manufacturer"], d["serial_number"]) if x)
        print(f"  {d['vid_pid']:<16} {extra}\n      {d['url']}")
    if not args.no_lsl:
        print(f"LSL streams ({len(found['lsl'])}):")
        for s in found["lsl"]:
            print(f"  {s['name']:<24} type {s['type']}, {s['channels']} channels, "
                  f"{s['rate_hz']:g} Hz, on {s['hostname']}")
            if "url" in s:
                print(f"      {s['url']}")
    for problem in problems:
        print(f"(not listed: {problem})")
    print(_SIMULATED)
    return 0
