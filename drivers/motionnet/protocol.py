"""MotionNet wire protocol v1: frame codec and an incremental, resynchronising parser.

Frame (little-endian): ``A5 5A | type u8 | len u8 | payload[len] | crc u16``; the CRC is
CRC-16/CCITT-FALSE over type, len and payload. ``binascii.crc_hqx`` with init 0xFFFF is
exactly that CRC (poly 0x1021, no reflection, no final xor) and runs in C, which is what
lets the parser reach a few hundred thousand frames per second in pure Python.

This module is pure: no I/O, no clocks. Counting seq gaps and unwrapping t_us happen in
``drivers.motionnet.decoder``.
"""

from __future__ import annotations

import struct
from binascii import crc_hqx
from typing import NamedTuple, Union

SYNC = b"\xa5\x5a"
TYPE_SAMPLE = 0x01
TYPE_INFO = 0x02
TYPE_STATUS = 0x03

_SAMPLE = struct.Struct("<HI9h")
_INFO = struct.Struct("<4H8s")
_STATUS = struct.Struct("<HB")
_CRC = struct.Struct("<H")
#: payload length of every known frame type; a candidate whose length byte disagrees
#: is not a frame at all (resync), one whose CRC disagrees is a CRC failure.
PAYLOAD_LEN = {TYPE_SAMPLE: _SAMPLE.size, TYPE_INFO: _INFO.size, TYPE_STATUS: _STATUS.size}
HEADER_LEN = 4  # sync (2) + type + len
OVERHEAD = HEADER_LEN + 2  # + crc

# Typical board (DESIGN.md section 6), used until an INFO frame says otherwise.
TYPICAL_RATE_HZ = 200
TYPICAL_ACC_LSB_PER_G = 8192
TYPICAL_GYR_LSB_PER_DPS_X10 = 655
TYPICAL_MAG_NT_PER_LSB = 150


def crc16_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (check value of b"123456789" is 0x29B1)."""
    return crc_hqx(data, 0xFFFF)


class SampleFrame(NamedTuple):
    """Raw sample: seq (u16), t_us (u32 device clock, wraps), int16 triples in LSB."""

    seq: int
    t_us: int
    acc: tuple
    gyr: tuple
    mag: tuple


class InfoFrame(NamedTuple):
    rate_hz: int
    acc_lsb_per_g: int
    gyr_lsb_per_dps_x10: int
    mag_nt_per_lsb: int
    serial: str


class StatusFrame(NamedTuple):
    battery_mv: int
    flags: int

    @property
    def low_battery(self) -> bool:
        return bool(self.flags & 0x01)


Frame = Union[SampleFrame, InfoFrame, StatusFrame]


def encode_frame(frame_type: int, payload: bytes) -> bytes:
    """A complete frame for a raw payload."""
    if not 0 <= len(payload) <= 255:
        raise ValueError(f"payload of {len(payload)} bytes does not fit a u8 length")
    body = bytes((frame_type, len(payload))) + payload
    return SYNC + body + _CRC.pack(crc_hqx(body, 0xFFFF))


def encode_sample(*, seq: int, t_us: int, acc: tuple, gyr: tuple, mag: tuple = (0, 0, 0)) -> bytes:
    return encode_frame(TYPE_SAMPLE, _SAMPLE.pack(seq & 0xFFFF, t_us & 0xFFFFFFFF,
                                                  *acc, *gyr, *mag))


def encode_info(*, rate_hz: int = TYPICAL_RATE_HZ, acc_lsb_per_g: int = TYPICAL_ACC_LSB_PER_G,
                gyr_lsb_per_dps_x10: int = TYPICAL_GYR_LSB_PER_DPS_X10,
                mag_nt_per_lsb: int = TYPICAL_MAG_NT_PER_LSB, serial: str = "") -> bytes:
    raw_serial = serial.encode("ascii")[:8].ljust(8, b"\0")
    return encode_frame(TYPE_INFO, _INFO.pack(rate_hz, acc_lsb_per_g, gyr_lsb_per_dps_x10,
                                              mag_nt_per_lsb, raw_serial))


def encode_status(*, battery_mv: int, flags: int = 0) -> bytes:
    return encode_frame(TYPE_STATUS, _STATUS.pack(battery_mv, flags))


def encode(frame: Frame) -> bytes:
    """Encode any decoded frame back to bytes (round trip of ``FrameParser``)."""
    if isinstance(frame, SampleFrame):
        return encode_sample(seq=frame.seq, t_us=frame.t_us, acc=frame.acc, gyr=frame.gyr,
                             mag=frame.mag)
    if isinstance(frame, InfoFrame):
        return encode_info(rate_hz=frame.rate_hz, acc_lsb_per_g=frame.acc_lsb_per_g,
                           gyr_lsb_per_dps_x10=frame.gyr_lsb_per_dps_x10,
                           mag_nt_per_lsb=frame.mag_nt_per_lsb, serial=frame.serial)
    return encode_status(battery_mv=frame.battery_mv, flags=frame.flags)


def _decode_payload(frame_type: int, payload: bytes) -> Frame:
    if frame_type == TYPE_SAMPLE:
        v = _SAMPLE.unpack(payload)
        return SampleFrame(v[0], v[1], v[2:5], v[5:8], v[8:11])
    if frame_type == TYPE_INFO:
        v = _INFO.unpack(payload)
        serial = v[4].split(b"\0", 1)[0].decode("ascii", "replace")
        return InfoFrame(v[0], v[1], v[2], v[3], serial)
    v = _STATUS.unpack(payload)
    return StatusFrame(v[0], v[1])


class FrameParser:
    """Incremental parser: ``feed(bytes) -> [frames]``; never raises on any input.

    Counters: ``frames`` accepted, ``crc_failures`` (a well-formed header of a known type
    whose CRC does not match), ``garbage_bytes`` skipped while resynchronising.
    A rejected candidate is skipped one byte at a time, so a real frame starting inside
    a corrupted one is still found.
    """

    #: bytes kept at most while waiting for the rest of a frame (largest possible frame).
    MAX_FRAME = OVERHEAD + 255

    def __init__(self) -> None:
        self._buf = bytearray()
        self.frames = 0
        self.crc_failures = 0
        self.garbage_bytes = 0

    @property
    def pending_bytes(self) -> int:
        return len(self._buf)

    def feed(self, data: bytes) -> list:
        buf = self._buf
        buf += data
        out: list = []
        append = out.append
        find = buf.find
        pos = 0
        end = len(buf)
        while True:
            start = find(SYNC, pos)
            if start < 0:
                # keep a trailing A5: it may be the first half of the next sync
                keep = end - 1 if end and buf[end - 1] == 0xA5 else end
                self.garbage_bytes += keep - pos
                pos = keep
                break
            self.garbage_bytes += start - pos
            if start + HEADER_LEN > end:
                pos = start
                break
            frame_type = buf[start + 2]
            length = buf[start + 3]
            if PAYLOAD_LEN.get(frame_type) != length:
                pos = start + 1  # not a frame header: resync
                self.garbage_bytes += 1
                continue
            stop = start + HEADER_LEN + length + 2
            if stop > end:
                pos = start
                break
            body = bytes(buf[start + 2:stop - 2])
            if crc_hqx(body, 0xFFFF) != (buf[stop - 2] | (buf[stop - 1] << 8)):
                self.crc_failures += 1
                self.garbage_bytes += 1
                pos = start + 1
                continue
            payload = body[2:]
            if frame_type == TYPE_SAMPLE:
                v = _SAMPLE.unpack(payload)
                append(SampleFrame(v[0], v[1], v[2:5], v[5:8], v[8:11]))
            else:
                append(_decode_payload(frame_type, payload))
            pos = stop
        del buf[:pos]
        self.frames += len(out)
        return out

    def reset(self) -> None:
        """Forget a partial frame (after a reconnect the stream restarts)."""
        self.garbage_bytes += len(self._buf)
        self._buf.clear()
