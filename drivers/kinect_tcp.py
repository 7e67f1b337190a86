"""``kinect+tcp://HOST:PORT[?joint=WristRight][&max_line=65536]``: a Kinect bridge's NDJSON.

One JSON object per line: ``{"t": s, "body": 0, "joints": {"WristRight": [x, y, z, state]}}``
with t on the bridge's clock (DESIGN.md section 7). A line that is not such an object is
counted (``stats.bad_lines``) and skipped, never fatal; a line longer than ``max_line``
bytes is rejected without being buffered. Bridge time is mapped onto the host clock with
the same lower-envelope fit as the IMU's device clock. A closed connection is reported
NotTracked and reconnected with back-off; a frame without the joint is NotTracked.
URL parameters: ``joint``, ``body`` (only this body id; default any), ``max_line``,
``lost_after_s`` (0.5), ``connect_timeout_s`` (2).
"""

from __future__ import annotations

import json
import math
import select
import socket
from typing import Optional

import numpy as np

from drivers.backoff import Backoff
from drivers.base import Batch, Driver, DriverUrl, host_clock_s
from drivers.clock import EnvelopeClock
from drivers.kinect_common import LostWatch, kinect_batch
from handfuse_app.errors import DriverError, UsageError
from handfuse_app.samples import NOT_TRACKED


_MAX_TCP_PORT = 65535  # port 0 is "any free port" to a server, no port to connect to


def _host_and_port(url: DriverUrl) -> tuple[str, int]:
    """HOST and PORT of ``kinect+tcp://HOST:PORT``; a UsageError, before any device
    opens, for a missing part or a port no socket can have (99999 was tried as a
    connection, and read as the device's failure: 'Connection refused', exit 1)."""
    host, colon, port = url.netloc.rpartition(":")
    if not host or not colon or not port:
        raise UsageError(f"device URL '{url.text}' needs HOST:PORT "
                         "(e.g. kinect+tcp://127.0.0.1:5555)")
    number = int(port) if port.isascii() and port.isdigit() else None
    if number is None or not 1 <= number <= _MAX_TCP_PORT:
        raise UsageError(f"device URL '{url.text}': the port must be a number from 1 to "
                         f"{_MAX_TCP_PORT}, got '{port}'")
    return host.strip("[]"), number


def _connect_failure(exc: OSError, host: str, port: int) -> str:
    """Why a connection to the bridge failed, and what to check."""
    if isinstance(exc, ConnectionRefusedError):
        return (f"nothing is listening there (connection refused); check that the Kinect "
                f"bridge, or 'handfuse-capture simulate --serve', is running on {host} "
                f"and serving port {port}")
    if isinstance(exc, socket.gaierror):
        return f"unknown host '{host}' ({exc.strerror or exc}); check its name"
    if isinstance(exc, TimeoutError):  # socket.timeout is TimeoutError since Python 3.10
        return (f"no answer (timed out); check that {host} is up and reachable and that no "
                f"firewall blocks port {port}")
    return f"{exc.strerror or exc}; check that the bridge is running on {host}:{port}"


class KinectTcpDriver(Driver):
    kind = "kinect"
    schemes = ("kinect+tcp",)

    def __init__(self, url: DriverUrl):
        super().__init__(url)
        self.host, self.port = _host_and_port(url)
        self.joint = url.param("joint", "WristRight", str)
        self.body = url.param("body", None, int)
        self.max_line = url.param("max_line", 65536, int)
        self.connect_timeout_s = url.param("connect_timeout_s", 2.0, float)
        self.watch = LostWatch(self, lost_after_s=url.param("lost_after_s", 0.5, float),
                               what="TCP bridge")
        self.clock = EnvelopeClock()
        self._sock: Optional[socket.socket] = None
        self._buf = bytearray()
        self._skipping = False  # inside an oversized line: drop bytes up to its newline
        self._backoff = Backoff()
        self._last_bridge_t = -math.inf
        self._closed = False

    # -- transport -------------------------------------------------------------------
    def _connect(self) -> None:
        try:
            sock = socket.create_connection((self.host, self.port),
                                            timeout=self.connect_timeout_s)
        except OSError as exc:
            raise DriverError(f"cannot connect to the Kinect bridge at {self.host}:{self.port}: "
                              f"{_connect_failure(exc, self.host, self.port)}") from exc
        sock.setblocking(False)
        self._sock = sock
        self._buf.clear()
        self._skipping = False

    @property
    def connected(self) -> bool:
        """False while the bridge is lost and being reconnected (the recorder's status)."""
        return self._sock is not None

    def open(self) -> None:
        self._connect()
        self._closed = False
        self.watch.got_data(host_clock_s(), -math.inf)

    def _drop_connection(self, reason: str) -> Optional[Batch]:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        self._backoff.lost()
        self.clock.reset()  # a restarted bridge may restart its clock
        self._last_bridge_t = -math.inf
        return self.watch.declare_lost(host_clock_s(), source=self.url.text, joint=self.joint,
                                       reason=reason)

    def _try_reconnect(self, timeout_s: float) -> None:
        if not self._backoff.attempt(self._connect, timeout_s=timeout_s):
            return
        self.stats.reconnects += 1
        self.mark(f"reconnected to the TCP bridge {self.host}:{self.port}")

    # -- Driver API ------------------------------------------------------------------
    def read(self, *, timeout_s: float = 0.1) -> Optional[Batch]:
        if self._closed:
            raise DriverError(f"{self.url.text}: read after close")
        if self._sock is None:
            self._try_reconnect(timeout_s)
            return None
        try:
            ready, _, _ = select.select([self._sock], [], [], timeout_s)
            data = self._sock.recv(1 << 16) if ready else None
        except (BlockingIOError, InterruptedError):
            data = None
        except OSError as exc:
            return self._drop_connection(f"connection error: {exc.strerror or exc}")
        if data is None:
            return self.watch.check(source=self.url.text, joint=self.joint)
        if data == b"":
            return self._drop_connection("the bridge closed the connection")
        rx_s = host_clock_s()
        rows = self._lines(data)
        if not rows:
            return self.watch.check(source=self.url.text, joint=self.joint)
        arr = np.asarray(rows, dtype=float)
        t_host = self.clock.map(arr[:, 0], np.full(arr.shape[0], rx_s))
        keep = t_host > self.watch.last_t_s
        keep[1:] &= np.diff(t_host) > 0
        arr, t_host = arr[keep], t_host[keep]
        if not t_host.size:
            return None
        self.watch.got_data(rx_s, float(t_host[-1]))
        self.stats.samples += t_host.size
        return kinect_batch(t_host, arr[:, 1:4], arr[:, 4], source=self.url.text,
                            joint=self.joint)

    def _lines(self, data: bytes) -> list:
        buf = self._buf
        rows = []
        start = 0
        while True:
            nl = data.find(b"\n", start)
            if nl < 0:
                rest = data[start:]
                if self._skipping:
                    return rows
                if len(buf) + len(rest) > self.max_line:
                    self._reject_oversized()
                    buf.clear()
                else:
                    buf += rest
                return rows
            piece = data[start:nl]
            start = nl + 1
            if self._skipping:
                self._skipping = False
                continue
            if len(buf) + len(piece) > self.max_line:
                self._reject_oversized(complete=True)
                buf.clear()
                continue
            line = bytes(buf) + piece
            buf.clear()
            row = self._parse(line)
            if row is not None:
                rows.append(row)

    def _reject_oversized(self, *, complete: bool = False) -> None:
        self.stats.bad_lines += 1
        self.stats.extra["oversized_lines"] = self.stats.extra.get("oversized_lines", 0) + 1
        self._skipping = not complete

    def _parse(self, line: bytes) -> Optional[tuple]:
        """(t, x, y, z, state) of one NDJSON line, or None (counted) when it is bad."""
        if not line.strip():
            return None
        try:
            obj = json.loads(line)
            t = float(obj["t"])
            if not math.isfinite(t):
                raise ValueError("t is not finite")
            if self.body is not None and int(obj.get("body", -1)) != self.body:
                return None
            joint = obj["joints"].get(self.joint) if isinstance(obj["joints"], dict) else None
            if joint is None:
                x = y = z = math.nan
                state = NOT_TRACKED
            else:
                x, y, z, state = (float(v) for v in joint[:4]) if len(joint) >= 4 else \
                    (*(float(v) for v in joint[:3]), 2.0)
                if state not in (0.0, 1.0, 2.0):
                    raise ValueError("state is not 0, 1 or 2")
                if state != NOT_TRACKED and not all(map(math.isfinite, (x, y, z))):
                    raise ValueError("position is not finite")
        except (ValueError, KeyError, TypeError, AttributeError, IndexError):
            self.stats.bad_lines += 1
            return None
        if t <= self._last_bridge_t:
            self.stats.bad_lines += 1  # out of order or repeated
            return None
        self._last_bridge_t = t
        return (t, x, y, z, state)

    def close(self) -> None:
        self._closed = True
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    @property
    def info(self) -> dict:
        return {"url": self.url.text, "kind": "kinect", "device": "Kinect (TCP NDJSON bridge)",
                "joint": self.joint, "rate_hz": "30", "bridge": f"{self.host}:{self.port}",
                "clock_drift_ppm": f"{self.clock.drift_ppm:.2f}"}

    @property
    def clock_offsets(self) -> list:
        return list(self.clock.offsets)
