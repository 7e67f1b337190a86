"""``motionnet+hid://VID:PID[?serial=...]``: a MotionNet USB dongle over HID (hidapi).

Input reports are 64 bytes: report id 0x01, a count n, then n bytes of the ordinary frame
stream (frames may straddle reports, so the payloads are simply concatenated into the
same parser the serial driver uses). Commands go out as report id 0x02 followed by the
ASCII line, zero-padded to the 64-byte report.

The hidapi boundary is one small class, ``HidapiTransport`` (open / read / write /
close); everything else (report unpacking, decoding, reconnecting) is testable with a
stand-in that has those four methods.
"""

from __future__ import annotations

from typing import Optional

from drivers.base import DriverUrl
from drivers.motionnet.link import LinkLost, MotionNetLink
from handfuse_app.errors import (DeviceNotFoundError, DriverError, MissingDependencyError,
                                 UsageError)

REPORT_LEN = 64
INPUT_REPORT_ID = 0x01
COMMAND_REPORT_ID = 0x02
MAX_PAYLOAD = REPORT_LEN - 2
_MAX_REPORTS_PER_READ = 256  # drain a backlog, but return even if the device never pauses
_SHOWN_DEVICES = 6  # the connected VID:PIDs an absent device's error names (one line)


def unpack_report(report: bytes) -> Optional[bytes]:
    """The frame-stream bytes of one input report, or None for a report that is not ours."""
    if len(report) < 2 or report[0] != INPUT_REPORT_ID:
        return None
    n = report[1]
    if n > MAX_PAYLOAD or 2 + n > len(report):
        return None
    return bytes(report[2:2 + n])


def pack_reports(stream: bytes) -> list[bytes]:
    """Input reports carrying ``stream`` (what a dongle sends; used by tests and the sim)."""
    out = []
    for k in range(0, len(stream), MAX_PAYLOAD):
        piece = stream[k:k + MAX_PAYLOAD]
        out.append((bytes((INPUT_REPORT_ID, len(piece))) + piece).ljust(REPORT_LEN, b"\0"))
    return out


def pack_command(line: bytes) -> bytes:
    if len(line) > REPORT_LEN - 1:
        raise ValueError(f"command {line!r} does not fit one report")
    return (bytes((COMMAND_REPORT_ID,)) + line).ljust(REPORT_LEN, b"\0")


def parse_vid_pid(text: str, where: str) -> tuple[int, int]:
    try:
        vid, pid = text.split(":")
        return int(vid, 16), int(pid, 16)
    except ValueError as exc:
        raise UsageError(f"device URL '{where}' needs VID:PID in hex "
                         "(e.g. motionnet+hid://1209:a55a)") from exc


class HidapiTransport:
    """The thin hidapi boundary: open / read / write / close, with OSError on failure."""

    def __init__(self, vid: int, pid: int, serial: Optional[str]):
        try:
            import hid
        except ImportError as exc:
            raise MissingDependencyError("hidapi", "motionnet+hid://") from exc
        self._dev = hid.device()
        try:
            self._dev.open(vid, pid, serial)
        except OSError as exc:
            # hidapi says only "open failed", for an absent device and a busy one alike
            absent = _absence(hid, vid, pid, serial)
            if absent is not None:
                raise DeviceNotFoundError(absent) from exc
            raise
        # hidapi's read with timeout 0 would block forever otherwise
        self._dev.set_nonblocking(1)
        self.product = self._dev.get_product_string() or ""
        self.serial_number = self._dev.get_serial_number_string() or ""

    def read(self, timeout_ms: int) -> bytes:
        return bytes(self._dev.read(REPORT_LEN, timeout_ms))

    def write(self, report: bytes) -> None:
        if self._dev.write(list(report)) < 0:
            raise OSError("HID write failed")

    def close(self) -> None:
        self._dev.close()


def _vid_pid_text(vid: int, pid: int) -> str:
    return f"{vid:04x}:{pid:04x}"


def _absence(hid, vid: int, pid: int, serial: Optional[str]) -> Optional[str]:
    """Why no device VID:PID (with that serial) could be opened, when hidapi's list of the
    connected ones says it is not there, naming what is; None when it is there (or the
    list cannot be had), so the failure to open it is the device's."""
    try:
        connected = [(d["vendor_id"], d["product_id"], d.get("serial_number") or "")
                     for d in hid.enumerate()]
    except Exception:  # noqa: BLE001 - without the list, the open failure is all there is
        return None
    wanted = _vid_pid_text(vid, pid)
    serials = sorted({s for v, p, s in connected if (v, p) == (vid, pid)})
    if serials and serial is not None and serial not in serials:
        return (f"no HID device {wanted} with serial '{serial}' is connected (the ones "
                f"connected have serial {', '.join(repr(s) for s in serials)})")
    if serials:
        return None
    others = sorted({_vid_pid_text(v, p) for v, p, _ in connected})
    if not others:
        return f"no HID device {wanted} is connected (hidapi lists no HID device at all)"
    shown = ", ".join(others[:_SHOWN_DEVICES]) + (", ..." if len(others) > _SHOWN_DEVICES else "")
    return (f"no HID device {wanted} is connected (connected: {shown}; 'handfuse-capture "
            "devices' lists them with their URLs)")


class MotionNetHidDriver(MotionNetLink):
    schemes = ("motionnet+hid",)
    #: how a transport is made; tests replace it with a stand-in
    transport_factory = HidapiTransport

    def __init__(self, url: DriverUrl):
        super().__init__(url)
        self.vid, self.pid = parse_vid_pid(url.netloc, url.text)
        self.serial_filter = url.param("serial", None, str)
        self._dev = None
        self.bad_reports = 0

    def describe(self) -> str:
        return f"HID device {_vid_pid_text(self.vid, self.pid)}"

    def transport_info(self) -> dict:
        out = {"transport": "hid", "vid": f"{self.vid:04x}", "pid": f"{self.pid:04x}"}
        if self._dev is not None:
            out.update(product=getattr(self._dev, "product", ""),
                       usb_serial=getattr(self._dev, "serial_number", ""))
        return out

    def _silent_link_hint(self) -> str:
        return "check that the board is switched on and paired with the dongle"

    def _garbled_link_hint(self) -> str:
        return f"check that {self.describe()} is a MotionNet dongle"

    def _connect(self) -> None:
        try:
            self._dev = self.transport_factory(self.vid, self.pid, self.serial_filter)
        except MissingDependencyError:
            raise
        except (OSError, IOError, ValueError) as exc:
            raise DriverError(f"cannot open {self.describe()}: {exc}") from exc

    def _read_bytes(self, timeout_s: float) -> bytes:
        out = bytearray()
        timeout_ms = max(0, int(timeout_s * 1000))
        try:
            for _ in range(_MAX_REPORTS_PER_READ):
                report = self._dev.read(timeout_ms)
                if not report:
                    break
                payload = unpack_report(report)
                if payload is None:
                    self.bad_reports += 1
                    self.stats.extra["bad_reports"] = self.bad_reports
                else:
                    out += payload
                timeout_ms = 0  # drain what is queued, then return
        except (OSError, IOError, ValueError) as exc:
            raise LinkLost(str(exc)) from exc
        return bytes(out)

    def _send(self, line: bytes) -> None:
        try:
            self._dev.write(pack_command(line))
        except (OSError, IOError, ValueError) as exc:
            raise LinkLost(str(exc)) from exc

    def _disconnect(self) -> None:
        dev, self._dev = self._dev, None
        if dev is not None:
            try:
                dev.close()
            except Exception:  # noqa: BLE001
                pass
