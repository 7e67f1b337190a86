"""``motionnet+serial://PORT?baud=115200``: a MotionNet board on a serial port (pyserial).

Bluetooth SPP (``/dev/rfcomm0``) or USB serial. The port may vanish (Bluetooth drops, a
cable is pulled): ``read`` then returns None while it reopens the port with back-off,
and marks the outage as an event so the session shows the gap.
URL parameters: ``baud`` (115200), ``reconnect`` (1; 0 makes a lost port a DriverError),
``open_timeout_s`` (2: how long ``open`` waits for the first INFO frame; 0 skips waiting).
"""

from __future__ import annotations

from typing import Optional

from drivers.backoff import Backoff
from drivers.base import Batch, Driver, DriverUrl, host_clock_s
from drivers.motionnet.decoder import MotionNetDecoder, concat_imu
from handfuse_app.errors import DriverError, MissingDependencyError, UsageError


class MotionNetSerialDriver(Driver):
    kind = "imu"
    schemes = ("motionnet+serial",)

    def __init__(self, url: DriverUrl):
        super().__init__(url)
        self.port = url.path or url.netloc
        if not self.port:
            raise UsageError(f"device URL '{url.text}' names no serial port "
                             "(e.g. motionnet+serial:///dev/rfcomm0)")
        self.baud = url.param("baud", 115200, int)
        self.reconnect = url.param("reconnect", 1, int) != 0
        self.open_timeout_s = url.param("open_timeout_s", 2.0, float)
        self.decoder = MotionNetDecoder(source=url.text)
        self._serial = None
        self._serial_mod = None
        self._backoff = Backoff()
        self._lost_at_s: Optional[float] = None
        self._closed = False
        self._pending: list = []  # batches read while open() waited for INFO

    # -- transport -------------------------------------------------------------------
    def _connect(self) -> None:
        serial = self._serial_mod
        try:
            port = serial.Serial(self.port, baudrate=self.baud, timeout=0, write_timeout=0.5)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DriverError(f"cannot open serial port {self.port}: {exc}") from exc
        try:
            port.reset_input_buffer()
            port.write(b"INFO\nSTART\n")
        except (serial.SerialException, OSError) as exc:
            port.close()
            raise DriverError(f"cannot start MotionNet on {self.port}: {exc}") from exc
        self._serial = port

    def open(self) -> None:
        try:
            import serial
        except ImportError as exc:
            raise MissingDependencyError("pyserial", "motionnet+serial://") from exc
        self._serial_mod = serial
        self._connect()
        self._closed = False
        # the board answers INFO before it streams: wait briefly for its scales and serial
        deadline = host_clock_s() + self.open_timeout_s
        pending = []
        while self.decoder.info is None and host_clock_s() < deadline:
            batch = self.read(timeout_s=0.05)
            if batch is not None:
                pending.append(batch)
        self._pending = pending

    def _lost(self, exc: Exception) -> None:
        now = host_clock_s()
        try:
            self._serial.close()
        except Exception:  # noqa: BLE001 - the port is gone already
            pass
        self._serial = None
        if not self.reconnect:
            raise DriverError(f"serial port {self.port} lost: {exc}") from exc
        self._lost_at_s = now
        self.mark(f"disconnected: serial port {self.port} lost ({exc})", now)
        self._backoff.lost()

    def _try_reconnect(self, timeout_s: float) -> None:
        if not self._backoff.attempt(self._connect, timeout_s=timeout_s):
            return
        now = host_clock_s()
        gap_s = now - (self._lost_at_s or now)
        self.stats.reconnects += 1
        self.decoder.new_epoch()
        self.mark(f"reconnected: serial port {self.port} after {gap_s:.3f} s gap", now)
        self._lost_at_s = None

    # -- Driver API ------------------------------------------------------------------
    def read(self, *, timeout_s: float = 0.1) -> Optional[Batch]:
        if self._pending:
            batches, self._pending = self._pending, []
            return concat_imu(batches)
        if self._closed:
            raise DriverError(f"serial port {self.port} is closed")
        if self._serial is None:
            self._try_reconnect(timeout_s)
            if self._serial is None:
                return None
        serial = self._serial_mod
        port = self._serial
        try:
            port.timeout = timeout_s
            data = port.read(max(1, port.in_waiting))
            if data:
                more = port.in_waiting
                if more:
                    data += port.read(more)
        except (serial.SerialException, OSError) as exc:
            self._lost(exc)
            return None
        if not data:
            return None
        batch = self.decoder.feed(data, host_clock_s())
        self._sync_stats()
        return batch

    def _sync_stats(self) -> None:
        d = self.decoder
        s = self.stats
        s.samples = d.samples
        s.crc_failures = d.crc_failures
        s.seq_gaps = d.seq_gaps
        s.dropped_frames = d.dropped_frames
        s.extra.update(garbage_bytes=d.parser.garbage_bytes, duplicates=d.duplicates,
                       restarts=d.restarts)
        if d.status is not None:
            s.extra.update(battery_mv=d.status.battery_mv, low_battery=d.status.low_battery)

    def close(self) -> None:
        self._closed = True
        port, self._serial = self._serial, None
        if port is None:
            return
        try:
            port.write(b"STOP\n")
            port.flush()
        except Exception:  # noqa: BLE001 - closing a vanished port is not an error
            pass
        port.close()

    @property
    def info(self) -> dict:
        return motionnet_info(self, transport="serial", port=self.port, baud=self.baud)

    @property
    def clock_offsets(self) -> list:
        return list(self.decoder.clock.offsets)


def motionnet_info(driver: Driver, **transport) -> dict:
    """Session-header description shared by the MotionNet drivers."""
    d = driver.decoder
    out = {"url": driver.url.text, "kind": "imu", "device": "MotionNet", "protocol": "1",
           **{k: str(v) for k, v in transport.items()}}
    if d.info is not None:
        out.update(serial=d.info.serial, rate_hz=str(d.info.rate_hz),
                   acc_lsb_per_g=str(d.info.acc_lsb_per_g),
                   gyr_lsb_per_dps_x10=str(d.info.gyr_lsb_per_dps_x10),
                   mag_nt_per_lsb=str(d.info.mag_nt_per_lsb))
    else:
        out["scales"] = "typical (no INFO frame received)"
    out["clock_drift_ppm"] = f"{d.clock.drift_ppm:.2f}"
    return out

