"""What the MotionNet drivers share: the byte link's life cycle over a decoder.

A subclass provides the transport (``_connect``, ``_read_bytes``, ``_send``,
``_disconnect``, ``describe``); this class does INFO/START on connect, STOP on close,
decoding, counters, and the vanish -> back-off -> reconnect cycle with its markers.
"""

from __future__ import annotations

from typing import Optional

from drivers.backoff import Backoff
from drivers.base import Batch, Driver, DriverUrl, host_clock_s
from drivers.motionnet.decoder import MotionNetDecoder, concat_imu
from handfuse_app.errors import DeviceNotFoundError, DriverError


# bytes without a single frame while open() waits for INFO that make a port no MotionNet
# board's: a board answers INFO with 22 bytes; a handful of stray bytes is line noise
_NOT_MOTIONNET_BYTES = 512


# A board silent this long on a link that stayed up is asked to START again (then after
# twice as long, up to the maximum): one that restarted (a brown-out, a reset; a USB
# serial port stays) waits for START, and the recording got nothing more from it
_RESTART_AFTER_S = 2.0
_RESTART_MAX_S = 30.0


class LinkLost(Exception):
    """The transport went away (raised by ``_read_bytes`` / ``_send``)."""


class MotionNetLink(Driver):
    kind = "imu"

    def __init__(self, url: DriverUrl):
        super().__init__(url)
        self.reconnect = url.param("reconnect", 1, int) != 0
        self.open_timeout_s = url.param("open_timeout_s", 2.0, float)
        self.decoder = MotionNetDecoder(source=url.text)
        self._connected = False
        self._closed = False
        self._backoff = Backoff()
        self._lost_at_s: Optional[float] = None
        self._pending: list = []  # batches read while open() waited for INFO
        self._samples_seen = 0  # the decoder's sample count at the last check
        self._restart_wait_s = _RESTART_AFTER_S
        self._restart_at_s = 0.0  # host time to send START again if still silent

    # -- the transport (subclasses) ---------------------------------------------------
    def describe(self) -> str:
        raise NotImplementedError

    def _connect(self) -> None:
        """Open the transport; raise DriverError when it cannot be opened."""
        raise NotImplementedError

    def _read_bytes(self, timeout_s: float) -> bytes:
        raise NotImplementedError

    def _send(self, line: bytes) -> None:
        raise NotImplementedError

    def _disconnect(self) -> None:
        raise NotImplementedError

    # -- life cycle ------------------------------------------------------------------
    def _start(self) -> None:
        self._connect()
        try:
            self._send(b"INFO\n")
            self._send(b"START\n")
        except LinkLost as exc:
            self._disconnect()
            raise DriverError(f"cannot start MotionNet on {self.describe()}: {exc}") from exc
        self._connected = True
        self._restart_wait_s = _RESTART_AFTER_S
        self._restart_at_s = host_clock_s() + self._restart_wait_s

    @property
    def connected(self) -> bool:
        """False while the link is lost and being re-established (the recorder's status)."""
        return self._connected

    def open(self) -> None:
        self._start()
        self._closed = False
        # the board answers INFO before it streams: wait briefly for its scales and serial
        deadline = host_clock_s() + self.open_timeout_s
        while self.decoder.info is None and host_clock_s() < deadline:
            batch = self.read(timeout_s=0.05)
            if batch is not None:
                self._pending.append(batch)
        parser = self.decoder.parser
        if parser.frames == 0 and parser.garbage_bytes >= _NOT_MOTIONNET_BYTES:
            # a port that talks but never in frames (a GPS, a modem, a line at another
            # rate): the recording would hold nothing however long it ran
            self.close()
            raise DeviceNotFoundError(
                f"{self.describe()}: {parser.garbage_bytes} bytes came in "
                f"{self.open_timeout_s:g} s but no MotionNet frame: it is not a MotionNet "
                f"board, or {self._garbled_link_hint()}")

    def _lost(self, exc: Exception) -> None:
        now = host_clock_s()
        try:
            self._disconnect()
        except Exception:  # noqa: BLE001 - the link is gone already
            pass
        self._connected = False
        if not self.reconnect:
            raise DriverError(f"{self.describe()} lost: {exc}") from exc
        self._lost_at_s = now
        self.mark(f"disconnected: {self.describe()} lost ({exc})", now)
        self._backoff.lost()

    def _try_reconnect(self, timeout_s: float) -> None:
        if not self._backoff.attempt(self._start, timeout_s=timeout_s):
            return
        now = host_clock_s()
        gap_s = now - (self._lost_at_s or now)
        self.stats.reconnects += 1
        self.decoder.new_epoch()
        # the battery is read anew: the reading from before the gap is not the board's now
        for key in ("battery_mv", "low_battery"):
            self.stats.extra.pop(key, None)
        self.mark(f"reconnected: {self.describe()} after {gap_s:.3f} s gap", now)
        self._lost_at_s = None

    def read(self, *, timeout_s: float = 0.1) -> Optional[Batch]:
        if self._pending:
            batches, self._pending = self._pending, []
            return concat_imu(batches)
        if self._closed:
            raise DriverError(f"{self.describe()} is closed")
        if not self._connected:
            self._try_reconnect(timeout_s)
            if not self._connected:
                return None
        try:
            data = self._read_bytes(timeout_s)
        except LinkLost as exc:
            self._lost(exc)
            return None
        batch = None
        if data:
            batch = self.decoder.feed(data, host_clock_s())
            self._sync_stats()
        self._restart_if_silent()
        return batch

    def _restart_if_silent(self) -> None:
        """START again to a board that has sent no sample for a while on a link that
        stayed up (a streaming board is never sent it)."""
        now = host_clock_s()
        if self.decoder.samples != self._samples_seen:
            self._samples_seen = self.decoder.samples
            self._restart_wait_s = _RESTART_AFTER_S
            self._restart_at_s = now + self._restart_wait_s
            return
        if now < self._restart_at_s:
            return
        try:
            self._send(b"START\n")
        except LinkLost as exc:
            self._lost(exc)
            return
        self.mark(f"no sample for {self._restart_wait_s:g} s on {self.describe()}: START "
                  "sent again (a board that restarted waits for it)", now)
        self._restart_wait_s = min(2 * self._restart_wait_s, _RESTART_MAX_S)
        self._restart_at_s = now + self._restart_wait_s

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
        if not self._connected:
            return
        self._connected = False
        try:
            self._send(b"STOP\n")
        except Exception:  # noqa: BLE001 - closing a vanished link is not an error
            pass
        self._disconnect()

    def transport_info(self) -> dict:
        return {}

    def _silent_link_hint(self) -> str:
        """What to check on this transport when nothing came over it (subclasses)."""
        return "check that the board is switched on and connected"

    def _garbled_link_hint(self) -> str:
        """What to check on this transport when bytes came but no frame (subclasses)."""
        return "check that the device is a MotionNet board"

    def silence_hint(self) -> str:
        """What the link's state says about a board that sent no sample: nothing came at
        all, bytes came that were no frames (a serial line at another rate), or the board
        answered INFO and never streamed."""
        d = self.decoder
        if d.info is not None:
            return (f"the board (serial {d.info.serial or '?'}) answered but streamed no "
                    "samples: switch it off and on again")
        if d.parser.garbage_bytes:
            return (f"{d.parser.garbage_bytes} bytes came but no MotionNet frame: "
                    f"{self._garbled_link_hint()}")
        return self._silent_link_hint()

    @property
    def info(self) -> dict:
        d = self.decoder
        out = {"url": self.url.text, "kind": "imu", "device": "MotionNet", "protocol": "1",
               **{k: str(v) for k, v in self.transport_info().items()}}
        if d.info is not None:
            out.update(serial=d.info.serial, rate_hz=str(d.info.rate_hz),
                       acc_lsb_per_g=str(d.info.acc_lsb_per_g),
                       gyr_lsb_per_dps_x10=str(d.info.gyr_lsb_per_dps_x10),
                       mag_nt_per_lsb=str(d.info.mag_nt_per_lsb))
        else:
            out["scales"] = "typical (no INFO frame received)"
        out["clock_drift_ppm"] = f"{d.clock.drift_ppm:.2f}"
        return out

    @property
    def clock_offsets(self) -> list:
        return list(self.decoder.clock.offsets)
