"""Session files in XDF, written crash-safe; a tolerant reader; ``repair``.

Writing: the file is created with O_EXCL (an existing file is never overwritten), then
only appended to. Samples are buffered per stream and written as one Samples chunk per
stream at least every ``flush_interval_s``; every ``sync_interval_s`` (<= 1 s) the file is
fsync'd after a Boundary chunk, so a killed recorder loses at most the last second and a
reader can resynchronise on the boundary. A clean close writes a StreamFooter per stream.

Timestamps are seconds on the recording host's monotonic clock (drivers map device
clocks onto it). The XDF ClockOffset chunks therefore hold 0.0 (nothing left to add);
the device->host mappings the drivers used are kept in each stream's footer under
``<clock_mapping>`` (host_s, offset_s pairs).

XDF layout (facts of the format): magic ``XDF:``, then chunks
``[NumLengthBytes u8][Length][Tag u16][Content]``, Length counting tag + content.
Tags: 1 FileHeader, 2 StreamHeader, 3 Samples, 4 ClockOffset, 5 Boundary, 6 StreamFooter.
"""

from __future__ import annotations

import bisect
import errno
import functools
import os
import struct
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from handfuse_app import session_checks
from handfuse_app.errors import DataError, HandfuseError, UsageError

MAGIC = b"XDF:"
TAG_FILE_HEADER, TAG_STREAM_HEADER, TAG_SAMPLES = 1, 2, 3
TAG_CLOCK_OFFSET, TAG_BOUNDARY, TAG_STREAM_FOOTER = 4, 5, 6
BOUNDARY_UUID = bytes([0x43, 0xA5, 0x46, 0xDC, 0xCB, 0xF5, 0x41, 0x0F,
                       0xB3, 0x0E, 0xD5, 0x46, 0x73, 0x83, 0xCB, 0xE4])

IMU_CHANNELS = (("ax", "g"), ("ay", "g"), ("az", "g"), ("gx", "deg/s"), ("gy", "deg/s"),
                ("gz", "deg/s"), ("mx", "nT"), ("my", "nT"), ("mz", "nT"), ("seq", "count"))
MOCAP_CHANNELS = (("x", "m"), ("y", "m"), ("z", "m"), ("state", "0 NotTracked 1 Inferred 2 Tracked"))
_FORMATS = {"double64": "<f8", "float32": "<f4", "int32": "<i4", "int16": "<i2",
            "int8": "i1", "int64": "<i8"}


class SessionWriteError(HandfuseError):
    """Writing the session file failed (disk full, device gone); the data so far is kept."""


# -- encoding helpers ------------------------------------------------------------------
def _varlen(n: int) -> bytes:
    if n < 256:
        return b"\x01" + bytes((n,))
    if n < 1 << 32:
        return b"\x04" + struct.pack("<I", n)
    return b"\x08" + struct.pack("<Q", n)


def _chunk(tag: int, content: bytes) -> bytes:
    return _varlen(len(content) + 2) + struct.pack("<H", tag) + content


def _xml(root: str, values: dict) -> bytes:
    element = ET.Element(root)
    _fill(element, values)
    return b'<?xml version="1.0"?>' + ET.tostring(element, encoding="utf-8")


def _fill(element: ET.Element, value) -> None:
    """dict -> child elements, list -> repeated children, anything else -> text."""
    if isinstance(value, dict):
        for key, sub in value.items():
            if isinstance(sub, list):
                for item in sub:
                    _fill(ET.SubElement(element, key), item)
            else:
                _fill(ET.SubElement(element, key), sub)
    elif value is not None:
        element.text = str(value)


def _xml_to_dict(element: ET.Element):
    children = list(element)
    if not children:
        return element.text or ""
    out: dict = {}
    for child in children:
        out.setdefault(child.tag, []).append(_xml_to_dict(child))
    return {k: v[0] if len(v) == 1 else v for k, v in out.items()}


@dataclass
class _Stream:
    stream_id: int
    name: str
    type: str
    channel_count: int
    fmt: str  # XDF channel_format
    rate_hz: float
    pending_t: list = field(default_factory=list)
    pending_v: list = field(default_factory=list)
    first_t: Optional[float] = None
    last_t: Optional[float] = None
    count: int = 0
    clock_offsets: list = field(default_factory=list)
    footer_extra: dict = field(default_factory=dict)


class SessionWriter:
    """Append-only XDF writer. ``clock`` is injectable so tests can drive flush timing."""

    def __init__(self, path: str, *, flush_interval_s: float = 0.25,
                 sync_interval_s: float = 1.0, clock: Callable[[], float] = time.monotonic,
                 file_info: Optional[dict] = None):
        if sync_interval_s > 1.0 or flush_interval_s > sync_interval_s:
            raise ValueError("need flush_interval_s <= sync_interval_s <= 1 s")
        self.path = str(path)
        self.flush_interval_s = flush_interval_s
        self.sync_interval_s = sync_interval_s
        self._clock = clock
        self._streams: dict[int, _Stream] = {}
        self._fd: Optional[int] = None
        self.bytes_written = 0
        self.failed: Optional[SessionWriteError] = None
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND,
                               0o644)
        except FileExistsError as exc:
            raise UsageError(f"{self.path}: already exists; refusing to overwrite it "
                             "(choose another --out)") from exc
        except OSError as exc:
            # named by record's flag, as every other output is by its own
            raise UsageError(f"--out {self.path}: cannot create the session file "
                             f"({os.strerror(exc.errno)})") from exc
        now = self._clock()
        self._last_flush = now
        self._last_sync = now
        header = {"version": "1.0", "datetime": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                  "recorder": "handfuse", **(file_info or {})}
        self._write(MAGIC + _chunk(TAG_FILE_HEADER, _xml("info", header)))

    # -- streams ---------------------------------------------------------------------
    def add_stream(self, *, name: str, type: str, channels, rate_hz: float,
                   fmt: str = "double64", desc: Optional[dict] = None,
                   source_id: str = "") -> int:
        """Declare a stream; ``channels`` is a list of (label, unit). Returns its id."""
        stream_id = len(self._streams) + 1
        channel_count = len(channels) if channels else 1
        info = {"name": name, "type": type, "channel_count": channel_count,
                "nominal_srate": repr(float(rate_hz)), "channel_format": fmt,
                "source_id": source_id or name, "created_at": repr(self._clock()),
                "desc": {"channels": {"channel": [{"label": label, "unit": unit}
                                                  for label, unit in channels]},
                         **(desc or {})}}
        self._streams[stream_id] = _Stream(stream_id, name, type, channel_count, fmt,
                                           float(rate_hz))
        self._write(_chunk(TAG_STREAM_HEADER,
                           struct.pack("<I", stream_id) + _xml("info", info)))
        self._write(_chunk(TAG_CLOCK_OFFSET, struct.pack("<Idd", stream_id, self._clock(), 0.0)))
        return stream_id

    def append(self, stream_id: int, t_s, values) -> None:
        """Numeric samples: t_s (n,), values (n, channel_count); strings: values (n,) str."""
        s = self._streams[stream_id]
        t = np.asarray(t_s, dtype=float).reshape(-1)
        if t.size == 0:
            return
        if s.fmt == "string":
            vals = [str(v) for v in values]
        else:
            vals = np.asarray(values, dtype=_FORMATS[s.fmt]).reshape(t.size, s.channel_count)
        s.pending_t.append(t)
        s.pending_v.append(vals)
        if s.first_t is None:
            s.first_t = float(t[0])
        s.last_t = float(t[-1])
        s.count += t.size

    def add_clock_mapping(self, stream_id: int, offsets) -> None:
        """Device->host offsets (host_s, offset_s) the driver used, for the footer."""
        self._streams[stream_id].clock_offsets = [(float(h), float(o)) for h, o in offsets]

    def set_footer_info(self, stream_id: int, info: dict) -> None:
        """Extra footer elements for one stream (driver counters, ...)."""
        self._streams[stream_id].footer_extra = dict(info)

    # -- persistence -----------------------------------------------------------------
    def poll(self) -> None:
        """Call often: writes pending samples and fsyncs on schedule."""
        now = self._clock()
        if now - self._last_flush >= self.flush_interval_s:
            self.flush()
        if now - self._last_sync >= self.sync_interval_s:
            self.sync()

    def flush(self) -> None:
        self._last_flush = self._clock()
        parts = []
        for s in self._streams.values():
            if s.pending_t:
                parts.append(_samples_chunk(s))
                s.pending_t, s.pending_v = [], []
        if parts:
            self._write(b"".join(parts))

    def sync(self) -> None:
        self.flush()
        self._last_sync = self._clock()
        self._write(_chunk(TAG_BOUNDARY, BOUNDARY_UUID))
        self._fsync()

    def close(self, *, footer: Optional[dict] = None) -> None:
        """Write what is pending and the stream footers; the file is then complete."""
        if self._fd is None:
            return
        try:
            self.flush()
            for s in self._streams.values():
                self._write(_chunk(TAG_CLOCK_OFFSET,
                                   struct.pack("<Idd", s.stream_id, self._clock(), 0.0)))
            self._write(_chunk(TAG_BOUNDARY, BOUNDARY_UUID))
            for s in self._streams.values():
                self._write(_footer_chunk(s, footer))
            self._fsync()
        finally:
            fd, self._fd = self._fd, None
            os.close(fd)

    def abandon(self) -> None:
        """Close without footers (after a write error): what is on disk stays."""
        if self._fd is not None:
            fd, self._fd = self._fd, None
            os.close(fd)

    def _fsync(self) -> None:
        try:
            os.fsync(self._fd)
        except OSError as exc:
            if exc.errno not in (errno.EINVAL, errno.EROFS):  # e.g. pipes: nothing to sync
                self._fail(exc)

    def _write(self, data: bytes) -> None:
        if self.failed is not None:
            raise self.failed
        view = memoryview(data)
        while view:
            try:
                n = os.write(self._fd, view)
            except OSError as exc:
                self._fail(exc)
            self.bytes_written += n
            view = view[n:]

    def _fail(self, exc: OSError) -> None:
        reason = os.strerror(exc.errno) if exc.errno else str(exc)
        if exc.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT):
            reason += "; the disk is full"
        self.failed = SessionWriteError(
            f"{self.path}: writing failed after {self.bytes_written} bytes ({reason}); "
            f"the data recorded so far is kept (run 'handfuse-capture repair {self.path}')")
        raise self.failed from exc

    def __enter__(self) -> "SessionWriter":
        return self

    def __exit__(self, *exc) -> None:
        if self.failed is None:
            self.close()
        else:
            self.abandon()


def _samples_chunk(s: _Stream) -> bytes:
    t = np.concatenate(s.pending_t)
    n = t.size
    head = struct.pack("<I", s.stream_id) + _varlen(n)
    if s.fmt == "string":
        body = bytearray()
        for ti, text in zip(t, (v for chunk in s.pending_v for v in chunk)):
            raw = text.encode("utf-8")
            body += b"\x08" + struct.pack("<d", ti) + _varlen(len(raw)) + raw
        return _chunk(TAG_SAMPLES, head + bytes(body))
    values = np.concatenate(s.pending_v)
    rec = np.empty(n, dtype=[("tb", "u1"), ("t", "<f8"),
                             ("v", _FORMATS[s.fmt], (s.channel_count,))])
    rec["tb"] = 8
    rec["t"] = t
    rec["v"] = values
    return _chunk(TAG_SAMPLES, head + rec.tobytes())


def _footer_chunk(s: _Stream, extra: Optional[dict]) -> bytes:
    info = {"first_timestamp": repr(s.first_t if s.first_t is not None else 0.0),
            "last_timestamp": repr(s.last_t if s.last_t is not None else 0.0),
            "sample_count": s.count,
            "clock_offsets": {"offset": [{"time": repr(s.last_t or 0.0), "value": "0.0"}]},
            "clock_mapping": {"offset": [{"host_s": f"{h:.6f}", "offset_s": f"{o:.9f}"}
                                         for h, o in s.clock_offsets]},
            **s.footer_extra, **(extra or {})}
    return _chunk(TAG_STREAM_FOOTER, struct.pack("<I", s.stream_id) + _xml("info", info))


# -- tolerant reading ------------------------------------------------------------------
@dataclass
class ParsedStream:
    stream_id: int
    header: dict
    footer: Optional[dict] = None
    t_parts: list = field(default_factory=list)
    v_parts: list = field(default_factory=list)
    clock_offsets: list = field(default_factory=list)
    parts: list = field(default_factory=list)  # _Part: where each t_parts entry came from
    header_end: int = 0  # the byte its header chunk ends at: no sample of it comes before

    @property
    def type(self) -> str:
        return str(self.header.get("type", ""))

    @property
    def labels(self) -> list[str]:
        chans = ((self.header.get("desc") or {}) or {})
        if not isinstance(chans, dict):
            return []
        chans = (chans.get("channels") or {})
        chans = chans.get("channel", []) if isinstance(chans, dict) else []
        if isinstance(chans, dict):
            chans = [chans]
        return [str(c.get("label", "")) if isinstance(c, dict) else "" for c in chans]

    def time_stamps(self) -> np.ndarray:
        if len(self.t_parts) == 1:
            return self.t_parts[0]
        return np.concatenate(self.t_parts) if self.t_parts else np.zeros(0)

    def values(self) -> np.ndarray | list:
        if self.header.get("channel_format") == "string":
            return [v for part in self.v_parts for v in part]
        n = int(self.header.get("channel_count", 1))
        if len(self.v_parts) == 1 and self.v_parts[0].dtype == float:
            return self.v_parts[0]  # already joined by the reader
        return np.concatenate(self.v_parts, dtype=float) if self.v_parts else np.zeros((0, n))

    def release(self) -> None:
        """Drop the decoded chunks once joined (a long session holds them twice otherwise)."""
        self.t_parts.clear()
        self.v_parts.clear()
        self.parts.clear()


@dataclass
class ParsedFile:
    header: dict
    streams: dict  # stream_id -> ParsedStream
    complete_bytes: int  # length of the prefix made of complete chunks
    size_bytes: int
    salvaged_samples: int = 0  # complete samples recovered from a cut-off Samples chunk
    salvaged: Optional[tuple] = None  # (stream id, t, values) of those samples
    damage: list = field(default_factory=list)  # session_checks.Damage, in file order
    # streams whose chunks were skipped for want of their header (it was damaged)
    lost_stream_ids: set = field(default_factory=set)
    magic_damaged: bool = False  # the first 4 bytes were not 'XDF:' (read all the same)
    file_header_damaged: bool = False  # the chunk after the magic could not be read

    @property
    def truncated(self) -> bool:
        return self.complete_bytes < self.size_bytes

    @property
    def damaged(self) -> bool:
        return bool(self.damage)

    @property
    def unclosed(self) -> bool:
        """Whole chunks to the end, but a stream without its footer: the recorder was
        stopped between two chunks (kill -9, a power cut) before it could close the file."""
        return (bool(self.streams) and not self.truncated
                and any(s.footer is None for s in self.streams.values()))

    @property
    def intact(self) -> bool:
        """Closed properly and read whole: every stream has its footer, and no byte was cut
        off or skipped (a repaired copy would hold the same)."""
        return (bool(self.streams) and not self.truncated and not self.damaged
                and all(s.footer is not None for s in self.streams.values()))


class _Cut(Exception):
    """The data ended inside a chunk."""


class _Bad(Exception):
    """A chunk's content contradicts its header (sample count against length, ...)."""


def _read_varlen(buf: memoryview, pos: int) -> tuple[int, int]:
    if pos >= len(buf):
        raise _Cut
    width = buf[pos]
    if width not in (1, 4, 8):
        raise ValueError(f"bad length width {width} at byte {pos}")
    if pos + 1 + width > len(buf):
        raise _Cut
    return int.from_bytes(buf[pos + 1:pos + 1 + width], "little"), pos + 1 + width


def _rate_hz(stream: ParsedStream) -> float:
    try:
        return max(float(stream.header.get("nominal_srate", 0) or 0), 0.0)
    except ValueError:
        return 0.0


@dataclass(frozen=True)
class _Part:
    """Where one Samples chunk's samples (one entry of t_parts / v_parts) came from."""

    span: tuple  # the chunk's bytes (start, end)
    records_at: int  # file offset of its first record
    record_bytes: int  # fixed record size (0: a variable layout)
    stamped: Optional[np.ndarray]  # which records carry a stamp byte; None: all of them
    cut: bool = False  # the chunk the file ends in


def _decode_samples(stream: ParsedStream, body: memoryview, *, partial: bool):
    """(t, values, stamped, record_bytes, records_at) of one chunk body (after the stream
    id); with ``partial`` (a chunk the file ends in) its whole samples. Raises _Bad when
    the sample count and the chunk length disagree."""
    fmt = stream.header.get("channel_format", "double64")
    nch = int(stream.header.get("channel_count", 1))
    try:
        n, pos = _read_varlen(body, 0)
    except _Cut:
        if partial:
            return np.zeros(0), [], None, 0, 0
        raise _Bad
    except ValueError as exc:
        raise _Bad from exc
    if n > len(body) and not partial:  # every sample takes at least one byte
        raise _Bad
    if fmt in _FORMATS:
        got = _decode_stamped_records(body, pos, n, nch, fmt, partial=partial)
        if got is not None:
            return (*got, pos)
    t, values = _decode_sample_by_sample(stream, body, pos, min(n, len(body)), nch, fmt,
                                         partial=partial)
    return t, values, None, 0, pos


def _decode_sample_by_sample(stream, body, pos, n, nch, fmt, *, partial):
    """Any layout XDF allows (stamps omitted, strings), one sample at a time."""
    t = np.empty(n)
    vals: list = []
    last = stream.t_parts[-1][-1] if stream.t_parts and len(stream.t_parts[-1]) else 0.0
    srate = _rate_hz(stream)
    step = 1.0 / srate if srate > 0 else 0.0
    itemsize = np.dtype(_FORMATS.get(fmt, "<f8")).itemsize if fmt != "string" else 0
    got = 0
    try:
        for k in range(n):
            if pos >= len(body):
                raise _Cut
            if body[pos] == 8:
                if pos + 9 > len(body):
                    raise _Cut
                stamp = struct.unpack_from("<d", body, pos + 1)[0]
                pos += 9
            elif body[pos] == 0:
                stamp = last + step
                pos += 1
            else:  # a stamp byte is 0 (omitted) or 8
                raise _Bad
            if fmt == "string":
                row = []
                for _ in range(nch):
                    length, pos = _read_varlen(body, pos)
                    if pos + length > len(body):
                        raise _Cut
                    row.append(bytes(body[pos:pos + length]).decode("utf-8", "replace"))
                    pos += length
                vals.append(row if nch > 1 else row[0])
            else:
                end = pos + nch * itemsize
                if end > len(body):
                    raise _Cut
                vals.append(np.frombuffer(body[pos:end], dtype=_FORMATS[fmt]).astype(float))
                pos = end
            t[k] = stamp
            last = stamp
            got = k + 1
    except _Cut:
        if not partial:
            raise _Bad
    except ValueError as exc:  # a length width that is none
        raise _Bad from exc
    if not partial and pos != len(body):
        raise _Bad  # bytes left over: the count and the length disagree
    values = vals if fmt == "string" else (np.vstack(vals) if vals else np.zeros((0, nch)))
    return t[:got], values


@functools.lru_cache(maxsize=64)
def _record_dtype(fmt: str, nch: int) -> np.dtype:
    return np.dtype([("tb", "u1"), ("t", "<f8"), ("v", _FORMATS[fmt], (nch,))])


def _decode_stamped_records(body: memoryview, pos: int, n: int, nch: int, fmt: str, *,
                            partial: bool):
    """Fast path for numeric chunks whose samples all carry a timestamp (as ours do):
    fixed-size records read in one go. None when the layout is anything else."""
    rec = _record_dtype(fmt, nch)
    size = len(body) - pos
    if size > n * rec.itemsize or (size < n * rec.itemsize and not partial):
        return None  # not this layout (some stamps omitted, or other content)
    whole = size // rec.itemsize
    arr = np.frombuffer(body[pos:], dtype=rec, count=whole)
    stamped = arr["tb"] == 8
    if stamped.all():
        stamped = None
    elif partial:
        return None  # a cut-off chunk of another layout (its length cannot tell)
    # else a chunk exactly n stamped records long: its unstamped records are damage
    # (omitted stamps would have made it shorter)
    # copies in the file's own sample type (not views: those would keep the whole file
    # buffer alive); widened to float64 once, when the parts are joined
    return arr["t"].astype(float), arr["v"].reshape(whole, nch).copy(), stamped, rec.itemsize


@dataclass(frozen=True)
class _Head:
    tag: int
    content: int  # offset of the content (after the tag)
    end: int  # offset after the chunk; may lie past the end of a cut-off file
    stream_id: Optional[int] = None  # for the chunks of one stream (headers, samples, ...)


_FIXED_LENGTH = {TAG_BOUNDARY: 2 + len(BOUNDARY_UUID), TAG_CLOCK_OFFSET: 2 + 4 + 16}
_STREAM_TAGS = (TAG_STREAM_HEADER, TAG_SAMPLES, TAG_CLOCK_OFFSET, TAG_STREAM_FOOTER)
# A StreamHeader's XML is at most tens of kB (LabRecorder's largest carry channel
# locations); a "header" longer than this found after damage is taken for random bytes.
_MAX_STREAM_HEADER_BYTES = 16 << 20


def _chunk_shape(buf: memoryview, pos: int) -> Optional[_Head]:
    """The chunk header at ``pos`` if its form is one XDF allows: a length width of 1, 4
    or 8, a known tag, a length its tag can have (and room for a stream id)."""
    try:
        length, body_start = _read_varlen(buf, pos)
    except (_Cut, ValueError):
        return None
    if length < 2 or body_start + 2 > len(buf):
        return None
    tag = buf[body_start] | buf[body_start + 1] << 8
    if tag in _FIXED_LENGTH and length != _FIXED_LENGTH[tag]:
        return None
    sid = None
    if tag in _STREAM_TAGS:
        if length < 6 or body_start + 6 > len(buf):
            return None
        sid = struct.unpack_from("<I", buf, body_start + 2)[0]
    elif tag not in (TAG_FILE_HEADER, TAG_BOUNDARY):
        return None
    return _Head(tag, body_start + 2, body_start + length, sid)


def _chunk_head(buf: memoryview, pos: int, streams: dict) -> Optional[_Head]:
    """The chunk header at ``pos`` if it is plausible: of a form XDF allows, and (for
    samples, offsets, footers) of a declared stream, or (a stream header) of a new one."""
    head = _chunk_shape(buf, pos)
    if head is None or head.stream_id is None:
        return head
    if (head.stream_id in streams) != (head.tag != TAG_STREAM_HEADER):
        return None  # a second header for a stream, or data of an undeclared one
    return head


def _info_xml(raw) -> Optional[dict]:
    """A header's or footer's XML as a dict; None unless it parses with the ``<info>``
    root XDF gives both (bytes mistaken for a chunk after damage almost never parse)."""
    try:
        root = ET.fromstring(bytes(raw))
    except (ET.ParseError, ValueError):
        return None
    if root.tag != "info":
        return None
    info = _xml_to_dict(root)
    return info if isinstance(info, dict) else {}


def _plausible_stream_header(content: memoryview) -> bool:
    """A stream header to resume at: XML with the ``<info>`` root that says how its
    samples are laid out (pyxdf, too, needs channel_count and channel_format)."""
    if len(content) > _MAX_STREAM_HEADER_BYTES:
        return False
    info = _info_xml(content[4:])
    if info is None or "channel_count" not in info or "channel_format" not in info:
        return False
    try:
        _check_stream_header(info)
    except (ValueError, TypeError):  # TypeError: an element where a number belongs
        return False
    return True


def _plausible_chunk_at(buf: memoryview, pos: int, streams: dict) -> bool:
    """A complete chunk at ``pos`` whose content fits its header: where reading can resume
    after damage. Each kind is checked by what random bytes cannot fake (the boundary's
    UUID, XML that parses, a sample count that matches the length, finite stamps), so a
    chunk right before more damage, or before a chunk of a stream whose header was lost,
    is still read."""
    head = _chunk_head(buf, pos, streams)
    if head is None or head.end > len(buf) or head.tag == TAG_FILE_HEADER:
        return False  # the file header is only ever the first chunk, never resumed at
    content = buf[head.content:head.end]
    if head.tag == TAG_BOUNDARY:
        return bytes(content) == BOUNDARY_UUID
    if head.tag == TAG_STREAM_HEADER:
        return _plausible_stream_header(content)
    if head.tag == TAG_STREAM_FOOTER:
        return _info_xml(content[4:]) is not None
    if head.tag == TAG_CLOCK_OFFSET:
        return bool(np.isfinite(struct.unpack_from("<dd", content, 4)).all())
    try:
        t, _, stamped, _, _ = _decode_samples(streams[head.stream_id], content[4:],
                                              partial=False)
    except (_Bad, ValueError):
        return False
    return stamped is None and bool(np.isfinite(t).all())


# A chunk's tag follows its length, which is 1, 4 or 8 bytes after a width byte.
_TAG_BACKS = (2, 5, 9)
# A stream header's XML follows its tag and stream id; found by its start, for the
# header of any stream (one whose id is not known yet, too).
_STREAM_HEADER_PATTERNS = [(start, tuple(back + 6 for back in _TAG_BACKS))
                           for start in (b"<?xml", b"<info")]


def _resync_patterns(streams: dict) -> list:
    """(bytes a chunk's content starts with, how far before them the chunk starts) for
    every chunk reading can resume at: a boundary, any stream header, and the samples,
    offsets and footers of the streams declared so far."""
    patterns = [(struct.pack("<H", TAG_BOUNDARY) + BOUNDARY_UUID, (2,))]
    patterns += _STREAM_HEADER_PATTERNS
    for sid in streams:
        for tag in (TAG_SAMPLES, TAG_CLOCK_OFFSET, TAG_STREAM_FOOTER):
            patterns.append((struct.pack("<HI", tag, sid), _TAG_BACKS))
    return patterns


class _Resync:
    """Finds the first plausible chunk after damage. Remembers where each pattern occurs
    next: reading only moves forward, and a long session that lost one stream's header
    resumes after each of that stream's chunks (thousands of times) without searching
    the rest of the file again for a pattern found far ahead (or nowhere)."""

    def __init__(self, data: bytes, buf: memoryview):
        self.data, self.buf = data, buf
        self._next_at: dict = {}  # pattern -> its first occurrence not ruled out, or -1

    def _occurrence(self, pattern: bytes, start: int) -> int:
        """Where ``pattern`` next occurs at or after ``start`` (-1: nowhere)."""
        at = self._next_at.get(pattern)
        if at is None or 0 <= at < start:
            at = self._next_at[pattern] = self.data.find(pattern, start)
        return at

    def next_chunk(self, start: int, streams: dict, patterns=None) -> int:
        """Offset of the first plausible chunk at or after ``start``, or -1."""
        best = -1
        for pattern, backs in patterns or _resync_patterns(streams):
            found = self._occurrence(pattern, start)
            while found >= 0 and (best < 0 or found - max(backs) < best):
                good = [found - back for back in backs if found - back >= start
                        and _plausible_chunk_at(self.buf, found - back, streams)]
                if good:
                    best = min(good + ([best] if best >= 0 else []))
                    break
                # ruled out for good: streams are only ever added, and a chunk's checks
                # depend only on its own stream's header
                found = self._occurrence(pattern, found + 1)
        return best


def _take_chunk(head: _Head, pos: int, buf: memoryview, parsed: ParsedFile) -> bool:
    """Read one complete chunk into ``parsed``; False if its content is not plausible."""
    content = buf[head.content:head.end]
    streams = parsed.streams
    try:
        if head.tag == TAG_SAMPLES:
            stream = streams[struct.unpack_from("<I", content)[0]]
            t, values, stamped, record_bytes, at = _decode_samples(stream, content[4:],
                                                                   partial=False)
            _add_part(stream, t, values, _Part((pos, head.end), head.content + 4 + at,
                                               record_bytes, stamped))
        elif head.tag == TAG_FILE_HEADER:
            parsed.header = _xml_to_dict(ET.fromstring(bytes(content)))
        elif head.tag in (TAG_STREAM_HEADER, TAG_STREAM_FOOTER):
            sid = struct.unpack_from("<I", content)[0]
            info = _xml_to_dict(ET.fromstring(bytes(content[4:])))
            info = info if isinstance(info, dict) else {}
            if head.tag == TAG_STREAM_HEADER:
                _check_stream_header(info)
                streams[sid] = ParsedStream(sid, info, header_end=head.end)
            else:
                streams[sid].footer = info
        elif head.tag == TAG_CLOCK_OFFSET:
            sid, t_c, value = struct.unpack_from("<Idd", content)
            if not (np.isfinite(t_c) and np.isfinite(value)):
                return False
            streams[sid].clock_offsets.append((t_c, value))
        elif bytes(content) != BOUNDARY_UUID:
            return False
    except (ET.ParseError, struct.error, ValueError, KeyError, _Bad, _Cut):
        return False
    return True


def _add_part(stream: ParsedStream, t, values, part: _Part) -> None:
    if len(t):
        stream.t_parts.append(t)
        stream.v_parts.append(values)
        stream.parts.append(part)


def _check_stream_header(info: dict) -> None:
    """ValueError unless the header says how to read its samples."""
    fmt = info.get("channel_format", "double64")
    if fmt != "string" and fmt not in _FORMATS:
        raise ValueError(f"unknown channel_format {fmt!r}")
    if not 1 <= int(info.get("channel_count", 1)) <= 100_000:
        raise ValueError("implausible channel_count")


# Without its 'XDF:' magic a file is read as a damaged session only if a stream header
# (checked as after any damage) lies this near its start: the recorder declares its
# streams before their first samples, so a session whose first bytes were overwritten
# still holds one there, while a text file or an image holds none. The bound also keeps
# refusing a large file that is no session quick.
_MAGICLESS_HEADER_WITHIN_BYTES = 1 << 20
_GZIP_MAGIC = b"\x1f\x8b"
# What repair writes for a file header it could not read (XDF readers expect one first).
_REPAIRED_FILE_HEADER = {"version": "1.0", "repaired": "1", "original_file_header": "damaged"}


def parse_file(path: str) -> ParsedFile:
    """Read every complete chunk; keep whole samples of a cut-off last chunk; skip damaged
    bytes (implausible chunk headers, implausible samples) and resume at the next
    plausible chunk (a boundary, any stream's header, a declared stream's chunk), noting
    each skip in ``damage``. A damaged magic or file header costs only those bytes."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as exc:
        raise DataError(f"{path}: cannot read the session ({os.strerror(exc.errno)})") from exc
    if not data:
        raise DataError(f"{path}: the file is empty (0 bytes): no session in it")
    buf = memoryview(data)
    parsed = ParsedFile({}, {}, len(MAGIC), len(data))
    if data[:len(MAGIC)] != MAGIC:
        if data[:2] == _GZIP_MAGIC:  # .xdfz, as pyxdf reads: it was "not an XDF file"
            raise DataError(f"{path}: is gzip-compressed XDF; decompress it first: "
                            f"gunzip -c {path} > {_unzipped_name(path)}")
        if not _holds_a_stream_header(data):
            raise DataError(f"{path}: not an XDF file (no 'XDF:' magic)")
        _note_damage(parsed, buf, 0, len(MAGIC))  # overwritten; the chunks start after it
    resync = _Resync(data, buf)
    pos = len(MAGIC)
    while pos < len(buf):
        head = _chunk_head(buf, pos, parsed.streams)
        if head is not None and head.end <= len(buf) and _take_chunk(head, pos, buf, parsed):
            pos = parsed.complete_bytes = head.end
            continue
        resume = resync.next_chunk(pos + 1, parsed.streams)
        if resume < 0 and _whole_chunks(buf, pos, len(buf)) is not None:
            resume = len(buf)  # whole chunks not read end the file: damage, not a cut
        if resume < 0:  # nothing readable follows: the file was cut off here
            if head is not None and head.end > len(buf) and head.tag == TAG_SAMPLES:
                _add_cut_chunk(buf, pos, head, parsed.streams)
            break
        _note_damage(parsed, buf, pos, resume)
        pos = parsed.complete_bytes = resume
    parsed.lost_stream_ids -= parsed.streams.keys()  # declared after all: not lost
    _mend_file_start(parsed)  # before _check_samples adds damage inside chunks
    _check_samples(parsed)
    return parsed


def _unzipped_name(path) -> str:
    """Where the decompressed copy of a gzip session could go: a name that is free (the
    advice must not send a shell's '>' over the file itself or another recording)."""
    path = Path(path)
    name = path.name
    for suffix in (".xdfz", ".xdf.gz", ".gz", ".xdf"):
        if name.lower().endswith(suffix):
            name = name[:-len(suffix)]
            break
    for candidate in (path.with_name(name + ".xdf"), path.with_name(name + ".unzipped.xdf")):
        if not os.path.lexists(candidate):
            return str(candidate)
    return "NEW.xdf"


def _holds_a_stream_header(data: bytes) -> bool:
    """Whether a file without the 'XDF:' magic is a session whose first bytes were
    damaged: a plausible stream header near its start."""
    start = data[:_MAGICLESS_HEADER_WITHIN_BYTES]
    return _Resync(start, memoryview(start)).next_chunk(0, {}, _STREAM_HEADER_PATTERNS) >= 0


def _note_damage(parsed: ParsedFile, buf: memoryview, start: int, end: int) -> None:
    """Skipped bytes [start, end): one damaged place with the stretch just before it if
    they touch (a chunk found after damage that then did not read is the same damage),
    and the streams whose chunks they are if their header was never read."""
    last = parsed.damage[-1] if parsed.damage else None
    if last is not None and last.span[1] == start:
        last.skipped_bytes += end - start
        last.span = (last.span[0], end)
    else:
        parsed.damage.append(session_checks.Damage(start, end - start, (start, end), b""))
    parsed.lost_stream_ids |= _undeclared_stream_ids(buf, start, end, parsed.streams)


def _whole_chunks(buf: memoryview, start: int, end: int) -> Optional[list]:
    """The chunk headers that exactly fill [start, end) (of forms XDF allows), or None."""
    heads, pos = [], start
    while pos < end:
        head = _chunk_shape(buf, pos)
        if head is None or head.end > end:
            return None
        heads.append(head)
        pos = head.end
    return heads


def _undeclared_stream_ids(buf: memoryview, start: int, end: int, streams: dict) -> set:
    """Ids of undeclared streams whose samples, offsets or footers fill skipped bytes,
    only when whole chunks fill them exactly (so no id is read out of random bytes):
    streams whose header was damaged, named in the warning as wholly lost."""
    return {head.stream_id for head in _whole_chunks(buf, start, end) or ()
            if head.tag != TAG_STREAM_HEADER and head.stream_id is not None
            and head.stream_id not in streams}


def _mend_file_start(parsed: ParsedFile) -> None:
    """Whether bytes skipped at the start held the magic, or the file header (XDF's first
    chunk, at byte 4), and what repair writes in their place: the magic again, and a
    file header for one that could not be read."""
    first = parsed.damage[0] if parsed.damage else None
    if first is None or first.span[0] > len(MAGIC):
        return
    parsed.magic_damaged = first.span[0] == 0
    parsed.file_header_damaged = first.span[1] > len(MAGIC)
    first.replacement = ((MAGIC if parsed.magic_damaged else b"")
                         + (_chunk(TAG_FILE_HEADER, _xml("info", _REPAIRED_FILE_HEADER))
                            if parsed.file_header_damaged else b""))


def _add_cut_chunk(buf: memoryview, pos: int, head: _Head, streams: dict) -> None:
    """Whole samples of the Samples chunk the file ends in."""
    content = buf[head.content:]
    stream = streams[struct.unpack_from("<I", content)[0]]
    try:
        t, values, stamped, record_bytes, at = _decode_samples(stream, content[4:],
                                                               partial=True)
    except (_Bad, ValueError):
        return
    _add_part(stream, t, values,
              _Part((pos, len(buf)), head.content + 4 + at, record_bytes, stamped, cut=True))


# -- plausibility of the samples read (after the whole file: one check per stream) -------
def _check_samples(parsed: ParsedFile) -> None:
    """Drop implausible samples, stream by stream: a clean stream costs one vectorised
    check of all its samples; a stream that fails it is checked chunk by chunk, and its
    bad samples become damage. Also fills the salvage counts and the seconds lost."""
    bounds = {}  # stream id -> (chunk ends, good samples before each chunk end, stamps)
    for sid, s in parsed.streams.items():
        if not s.parts:
            continue
        numeric = s.header.get("channel_format") != "string"
        t = np.concatenate(s.t_parts) if len(s.t_parts) > 1 else s.t_parts[0]
        v = ((np.concatenate(s.v_parts) if len(s.v_parts) > 1 else s.v_parts[0])
             if numeric else None)
        stamped = (None if all(p.stamped is None for p in s.parts)
                   else np.concatenate([np.ones(len(x), bool) if p.stamped is None
                                        else p.stamped for x, p in zip(s.t_parts, s.parts)]))
        clean = session_checks.implausible_records(t, v, stamped, last_t_s=None,
                                                   rate_hz=_rate_hz(s),
                                                   required=_nan_is_damage(s)) is None
        if not clean:
            _drop_implausible(sid, s, parsed.damage)
            t = s.time_stamps()
        if s.parts[-1].cut:
            parsed.salvaged_samples = len(s.t_parts[-1])
            parsed.salvaged = (sid, s.t_parts[-1], s.v_parts[-1])
        bounds[sid] = ([p.span[1] for p in s.parts],
                       np.cumsum([len(x) for x in s.t_parts]), t)
        if clean and numeric:  # joined once here, not again by the caller
            s.t_parts, s.v_parts = [t], [v]
    rates = {sid: _rate_hz(s) for sid, s in parsed.streams.items()}
    headers = {sid: s.header_end for sid, s in parsed.streams.items()}
    for event in parsed.damage:
        if event.lost_s is None:
            event.lost_s = _gap_at(event.offset, bounds, rates, headers)


# an IMU reading always has these (the magnetometer may be NaN: absent)
_IMU_REQUIRED_CHANNELS = ("ax", "ay", "az", "gx", "gy", "gz", "seq")


def _nan_is_damage(s: ParsedStream) -> Optional[np.ndarray]:
    """Per channel: whether NaN there can only be damaged bytes (None: nowhere)."""
    if s.type != "IMU":
        return None
    return np.array([label.lower() in _IMU_REQUIRED_CHANNELS for label in s.labels], bool)


def _drop_implausible(sid: int, s: ParsedStream, damage: list) -> None:
    t_parts, v_parts = [], []
    last = None
    for t, values, part in zip(s.t_parts, s.v_parts, s.parts):
        numeric = not isinstance(values, list)
        drop = session_checks.implausible_records(t, values if numeric else None, part.stamped,
                                                  last_t_s=last, rate_hz=_rate_hz(s),
                                                  required=_nan_is_damage(s))
        if drop is not None:
            keep = ~drop
            size = part.record_bytes
            t = t[keep]
            values = values[keep] if numeric else [x for x, k in zip(values, keep) if k]
            rate_hz = _rate_hz(s)
            damage.append(session_checks.Damage(
                part.records_at + int(np.argmax(drop)) * size if size else part.span[0],
                int(drop.sum()) * size if size else part.span[1] - part.span[0],
                part.span, b"" if part.cut else _repacked(sid, s, t, values),
                lost_s=float(drop.sum()) / rate_hz if rate_hz > 0 else 0.0))
        if len(t):
            last = float(t[-1])
        t_parts.append(t)
        v_parts.append(values)
    s.t_parts, s.v_parts = t_parts, v_parts
    damage.sort(key=lambda d: d.offset)


def _gap_at(offset: int, bounds: dict, rates: dict, headers: dict) -> float:
    """Seconds of samples skipped bytes held: the widest gap they left in any stream
    (from the newest stamp before them to the next one, less one sample period; where
    they held a stream's first samples, from the session's first stamp to its first)."""
    starts = [t[0] for _, _, t in bounds.values() if t.size]
    lost = 0.0
    for sid, (ends, counts, t) in bounds.items():
        k = bisect.bisect_right(ends, offset)
        before = int(counts[k - 1]) if k else 0
        if rates[sid] > 0 and 0 < before < t.size:
            lost = max(lost, float(t[before] - t[before - 1]) - 1.0 / rates[sid])
        elif rates[sid] > 0 and before == 0 < t.size and offset >= headers[sid]:
            # its first chunk lost (0.34 s of IMU samples read 'about 0.000 s lost')
            lost = max(lost, float(t[0] - min(starts)))
    return max(lost, 0.0)


def _repacked(sid: int, stream: ParsedStream, t: np.ndarray, values) -> bytes:
    """A Samples chunk holding just these samples (what repair writes for a damaged one)."""
    if not len(t):
        return b""
    fmt = stream.header.get("channel_format", "double64")
    tmp = _Stream(sid, "", stream.type, int(stream.header.get("channel_count", 1)), fmt, 0.0,
                  [t], [values if fmt == "string" else np.asarray(values, dtype=_FORMATS[fmt])])
    return _samples_chunk(tmp)


def _apply_clock_offsets(t: np.ndarray, offsets: list) -> np.ndarray:
    """Files from other recorders carry real offsets; ours are all zero."""
    if not offsets or not t.size:
        return t
    times = np.array([o[0] for o in offsets])
    values = np.array([o[1] for o in offsets])
    if not np.any(values):
        return t
    if len(offsets) == 1 or np.ptp(times) == 0:
        return t + values.mean()
    slope, intercept = np.polyfit(times, values, 1)
    return t + intercept + slope * t


def _strictly_increasing(t: np.ndarray) -> np.ndarray:
    """Indices keeping a strictly increasing time series (drops repeats / reversals)."""
    keep = np.ones(t.shape[0], dtype=bool)
    if t.size:
        keep[1:] = t[1:] > np.maximum.accumulate(t)[:-1]
    return keep


def read_session(path) -> "Recording":
    """A session file as a Recording; tolerant of a cut-off end (a killed recorder) and
    of damaged bytes (skipped; see parse_file).

    ``meta`` carries: ``streams`` (headers and footers by type), ``markers`` [(t_s, text)],
    ``kinect_streams`` (every Mocap stream, the first is ``kinect``), ``truncated``,
    ``unclosed`` (not cut off, but a stream lacks its footer),
    ``salvaged_samples``, ``damaged`` and ``damage_warning`` (one line, None for a clean
    file), ``profile`` and ``devices`` when the recorder stored them.
    """
    from handfuse_app.samples import NOT_TRACKED, ImuStream, KinectStream, Recording

    path = str(path)
    parsed = parse_file(path)
    imu = None
    kinects = []
    markers: list = []
    meta: dict = {"path": path, "size_bytes": parsed.size_bytes,
                  "file_header": parsed.header, "truncated": parsed.truncated,
                  "unclosed": parsed.unclosed,
                  "salvaged_samples": parsed.salvaged_samples, "damaged": parsed.damaged,
                  "damage_warning": _damage_warning(path, parsed),
                  "streams": [], "devices": {}}
    for s in parsed.streams.values():
        t = _apply_clock_offsets(s.time_stamps(), s.clock_offsets)
        values = s.values()
        s.release()
        desc = s.header.get("desc") if isinstance(s.header.get("desc"), dict) else {}
        meta["streams"].append({"name": s.header.get("name"), "type": s.type,
                                "header": s.header, "footer": s.footer,
                                "sample_count": int(t.size)})
        if "device" in desc:
            meta["devices"][str(s.header.get("name"))] = desc["device"]
        if "handfuse_profile" in desc:
            meta["profile"] = desc["handfuse_profile"]
        if s.type == "Markers":
            markers += [(float(ti), str(v)) for ti, v in zip(t, values)]
            continue
        labels = [lab.lower() for lab in s.labels]
        if s.type == "IMU" and imu is None:
            imu = _imu_from(t, values, labels, path, s, ImuStream)
        elif s.type == "Mocap":
            k = _mocap_from(t, values, s.labels, path, s, KinectStream, NOT_TRACKED)
            if k is not None:
                kinects.append(k)
    markers.sort()
    meta["markers"] = markers
    meta["kinect_streams"] = kinects
    name = os.path.splitext(os.path.basename(path))[0]
    return Recording(imu=imu, kinect=kinects[0] if kinects else None, meta=meta, name=name)


def _damage_warning(path: str, parsed: ParsedFile) -> Optional[str]:
    """The line on the damage (None for none), led by what the bytes and seconds it counts
    do not tell: a damaged file header, and streams lost whole with their header."""
    if not parsed.damage:
        return None
    line = session_checks.damage_warning(path, parsed.damage)
    lost = _wholly_lost(parsed)
    if not lost:
        return line
    return f"{path}: {'; '.join(lost)}; {line.removeprefix(f'{path}: ')}"


def _wholly_lost(parsed: ParsedFile) -> list[str]:
    """What was lost as a whole: the file header, the streams whose header was damaged."""
    lost = []
    if parsed.file_header_damaged:
        lost.append("the file header was damaged"
                    + (" (its 'XDF:' magic too)" if parsed.magic_damaged else ""))
    elif parsed.magic_damaged:
        lost.append("the file's 'XDF:' magic was damaged")
    ids = ", ".join(map(str, sorted(parsed.lost_stream_ids)))
    if len(parsed.lost_stream_ids) == 1:
        lost.append(f"the header of stream {ids} was damaged, so none of its samples could "
                    "be read")
    elif parsed.lost_stream_ids:
        lost.append(f"the headers of streams {ids} were damaged, so none of their samples "
                    "could be read")
    return lost


def _column(labels: list[str], name: str, path: str, s: ParsedStream) -> int:
    if name not in labels:
        raise DataError(f"{path}: stream '{s.header.get('name')}' ({s.type}) has no "
                        f"channel '{name}' (channels: {', '.join(labels) or 'none'})")
    return labels.index(name)


def _imu_from(t, values, labels, path, s, ImuStream):
    if values.shape[0] == 0:
        return None
    col = lambda n: _column(labels, n, path, s)  # noqa: E731
    keep = _strictly_increasing(t)
    v = values if keep.all() else values[keep]
    t = t if keep.all() else t[keep]
    # np.take: the columns v[:, [...]] gives, in C order (as the other readers give them)
    # instead of transposed, ~3x as fast on an hour's records
    acc = np.take(v, [col("ax"), col("ay"), col("az")], axis=1)
    gyr = np.take(v, [col("gx"), col("gy"), col("gz")], axis=1)
    mag = np.take(v, [col("mx"), col("my"), col("mz")], axis=1) if "mx" in labels else None
    seq = v[:, col("seq")].astype(np.int64) if "seq" in labels else None
    return ImuStream(t, acc, gyr, mag, seq, source=str(s.header.get("name", "imu")))


def _mocap_from(t, values, labels, path, s, KinectStream, NOT_TRACKED):
    if values.shape[0] == 0:
        return None
    lower = [lab.lower() for lab in labels]
    keep = _strictly_increasing(t)
    v = values[keep]
    joint = "WristRight"
    if "x" in lower:
        pos = v[:, [lower.index("x"), lower.index("y"), lower.index("z")]]
        state = (v[:, lower.index("state")] if "state" in lower
                 else np.full(v.shape[0], 2.0))
    else:
        # an LSL Kinect app's stream: <Joint>_X/_Y/_Z/_Conf, picked by label
        want = [f"{joint}_{axis}".lower() for axis in ("x", "y", "z")]
        cols = [_column(lower, w, path, s) for w in want]
        pos = v[:, cols]
        conf = f"{joint}_conf".lower()
        state = (np.rint(v[:, lower.index(conf)] * 2) if conf in lower
                 else np.full(v.shape[0], 2.0))
    state = np.clip(np.nan_to_num(state), 0, 2).astype(np.int8)
    pos = np.where((state == NOT_TRACKED)[:, None], np.nan, pos)
    return KinectStream(t[keep], pos, state, source=str(s.header.get("name", "kinect")),
                        joint=joint)


# -- repair ----------------------------------------------------------------------------
@dataclass
class RepairReport:
    source: str
    out: str
    kept_bytes: int
    dropped_bytes: int
    salvaged_samples: int
    footers_added: int
    sample_counts: dict
    damaged_bytes: int = 0  # implausible bytes left out of the copy
    damaged_places: int = 0
    intact: bool = False  # nothing to repair: no copy written (out is None)


def repair(path, *, out: Optional[str] = None,
           require_samples: bool = False) -> RepairReport:
    """Write a complete copy of a cut-off or damaged session: complete chunks as they
    are, damaged stretches left out (the good samples of a damaged chunk re-packed),
    whole samples of a cut-off last chunk re-packed, then boundary and stream footers.

    The original is never modified; ``out`` defaults to ``<name>.repaired.xdf`` and is
    never overwritten. An intact file is left as it is: nothing is written and the report
    says ``intact``. ``require_samples``: raise DataError, writing nothing, when no
    stream holds a single sample (a copy would only pretend to be a session).
    """
    path = str(path)
    parsed = parse_file(path)
    if parsed.intact:  # a copy would only add a second file to tell apart from it
        return RepairReport(path, None, parsed.size_bytes, 0, 0, 0, {}, intact=True)
    if require_samples and not any(p.size for s in parsed.streams.values() for p in s.t_parts):
        what = "no stream header" if not parsed.streams else "no samples in any stream"
        raise DataError(f"{path}: nothing to salvage ({what} in its {parsed.size_bytes} "
                        "bytes); no repaired copy written")
    flag = "--out" if out else "--out (default)"  # the CLI flag that names the copy
    out = out or (path[:-4] if path.endswith(".xdf") else path) + ".repaired.xdf"
    with open(path, "rb") as f:
        prefix = _without_damage(f.read(parsed.complete_bytes), parsed.damage)
    # whole samples of a cut-off chunk: the parser appended them as the last part
    salvage = _salvaged_chunk(path, parsed)
    footers = []
    counts = {}
    for s in parsed.streams.values():
        if s.footer is not None and not parsed.truncated:
            continue
        t = s.time_stamps()
        counts[str(s.header.get("name"))] = int(t.size)
        info = {"first_timestamp": repr(float(t[0]) if t.size else 0.0),
                "last_timestamp": repr(float(t[-1]) if t.size else 0.0),
                "sample_count": int(t.size), "repaired": "1"}
        footers.append(_chunk(TAG_STREAM_FOOTER,
                              struct.pack("<I", s.stream_id) + _xml("info", info)))
    tail = salvage + _chunk(TAG_BOUNDARY, BOUNDARY_UUID) + b"".join(footers)
    try:
        fd = os.open(out, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError as exc:
        raise UsageError(f"{flag} {out}: already exists; refusing to overwrite it") from exc
    except OSError as exc:
        raise UsageError(f"{flag} {out}: cannot create ({os.strerror(exc.errno)})") from exc
    with os.fdopen(fd, "wb") as f:
        f.write(prefix + tail)
        f.flush()
        os.fsync(f.fileno())
    # a magic and file header written anew in place of damaged ones were not kept
    anew = (len(parsed.damage[0].replacement)
            if parsed.magic_damaged or parsed.file_header_damaged else 0)
    return RepairReport(path, out, len(prefix) - anew,
                        parsed.size_bytes - parsed.complete_bytes, parsed.salvaged_samples,
                        len(footers), counts,
                        damaged_bytes=sum(d.skipped_bytes for d in parsed.damage),
                        damaged_places=len(parsed.damage))


def _without_damage(prefix: bytes, damage: list) -> bytes:
    """The complete chunks with every damaged stretch replaced by its good samples."""
    pieces, at = [], 0
    for event in sorted(damage, key=lambda d: d.span[0]):
        start, end = event.span
        pieces += [prefix[at:start], event.replacement]
        at = end
    pieces.append(prefix[at:])
    return b"".join(pieces)


def _salvaged_chunk(path: str, parsed: ParsedFile) -> bytes:
    """Re-encode the whole samples of the cut-off chunk (if any) as a complete chunk."""
    if parsed.salvaged is None:
        return b""
    sid, t, values = parsed.salvaged
    return _repacked(sid, parsed.streams[sid], t, values)
