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

import errno
import os
import struct
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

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
            raise UsageError(f"{self.path}: cannot create the session file "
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
        return np.concatenate(self.t_parts) if self.t_parts else np.zeros(0)

    def values(self) -> np.ndarray | list:
        if self.header.get("channel_format") == "string":
            return [v for part in self.v_parts for v in part]
        n = int(self.header.get("channel_count", 1))
        return np.concatenate(self.v_parts, dtype=float) if self.v_parts else np.zeros((0, n))

    def release(self) -> None:
        """Drop the decoded chunks once joined (a long session holds them twice otherwise)."""
        self.t_parts.clear()
        self.v_parts.clear()


@dataclass
class ParsedFile:
    header: dict
    streams: dict  # stream_id -> ParsedStream
    complete_bytes: int  # length of the prefix made of complete chunks
    size_bytes: int
    salvaged_samples: int = 0  # complete samples recovered from a cut-off Samples chunk
    damaged: bool = False

    @property
    def truncated(self) -> bool:
        return self.complete_bytes < self.size_bytes


class _Cut(Exception):
    """The data ended inside a chunk."""


def _read_varlen(buf: memoryview, pos: int) -> tuple[int, int]:
    if pos >= len(buf):
        raise _Cut
    width = buf[pos]
    if width not in (1, 4, 8):
        raise ValueError(f"bad length width {width} at byte {pos}")
    if pos + 1 + width > len(buf):
        raise _Cut
    return int.from_bytes(buf[pos + 1:pos + 1 + width], "little"), pos + 1 + width


def _decode_samples(stream: ParsedStream, body: memoryview, *, partial: bool) -> int:
    """Samples of one chunk body (after the stream id); with ``partial`` keep what is whole."""
    fmt = stream.header.get("channel_format", "double64")
    nch = int(stream.header.get("channel_count", 1))
    srate = float(stream.header.get("nominal_srate", 0) or 0)
    try:
        n, pos = _read_varlen(body, 0)
    except _Cut:
        return 0
    if fmt in _FORMATS:
        got = _decode_stamped_records(stream, body[pos:], n, nch, fmt, partial=partial)
        if got is not None:
            return got
    t = np.empty(n)
    vals: list = []
    last = stream.t_parts[-1][-1] if stream.t_parts and len(stream.t_parts[-1]) else 0.0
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
            else:
                stamp = last + step
                pos += 1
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
            raise
    if got:
        stream.t_parts.append(t[:got])
        stream.v_parts.append(vals if fmt == "string" else np.vstack(vals))
    return got


def _decode_stamped_records(stream: ParsedStream, body: memoryview, n: int, nch: int,
                            fmt: str, *, partial: bool) -> Optional[int]:
    """Fast path for numeric chunks whose samples all carry a timestamp (as ours do):
    fixed-size records read in one go. None when the layout is anything else."""
    rec = np.dtype([("tb", "u1"), ("t", "<f8"), ("v", _FORMATS[fmt], (nch,))])
    if len(body) > n * rec.itemsize or (len(body) < n * rec.itemsize and not partial):
        return None  # not this layout (some stamps omitted, or other content)
    whole = len(body) // rec.itemsize
    arr = np.frombuffer(body, dtype=rec, count=whole)
    if not np.all(arr["tb"] == 8):
        return None
    if whole:
        # copies in the file's own sample type (not views: those would keep the whole file
        # buffer alive); widened to float64 once, when the parts are joined
        stream.t_parts.append(arr["t"].astype(float))
        stream.v_parts.append(arr["v"].reshape(whole, nch).copy())
    return whole


def parse_file(path: str) -> ParsedFile:
    """Read every complete chunk; keep whole samples of a cut-off last chunk."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as exc:
        raise DataError(f"{path}: cannot read the session ({os.strerror(exc.errno)})") from exc
    if data[:4] != MAGIC:
        raise DataError(f"{path}: not an XDF file (no 'XDF:' magic)")
    buf = memoryview(data)
    streams: dict[int, ParsedStream] = {}
    header: dict = {}
    pos = 4
    complete = 4
    salvaged = 0
    damaged = False
    while pos < len(buf):
        try:
            length, body_start = _read_varlen(buf, pos)
        except _Cut:
            break
        except ValueError:
            damaged = True
            found = data.find(BOUNDARY_UUID, pos + 1)
            if found < 0:
                break
            pos = found + len(BOUNDARY_UUID)
            complete = pos
            continue
        end = body_start + length
        if length < 2 or body_start + 2 > len(buf):
            break
        tag = struct.unpack_from("<H", buf, body_start)[0]
        content = buf[body_start + 2:min(end, len(buf))]
        cut = end > len(buf)
        try:
            if tag == TAG_SAMPLES and len(content) >= 4:
                sid = struct.unpack_from("<I", content)[0]
                if sid in streams:
                    got = _decode_samples(streams[sid], content[4:], partial=cut)
                    if cut:
                        salvaged += got
            elif cut:
                pass
            elif tag == TAG_FILE_HEADER:
                header = _xml_to_dict(ET.fromstring(bytes(content)))
            elif tag in (TAG_STREAM_HEADER, TAG_STREAM_FOOTER):
                sid = struct.unpack_from("<I", content)[0]
                parsed = _xml_to_dict(ET.fromstring(bytes(content[4:])))
                if tag == TAG_STREAM_HEADER:
                    streams[sid] = ParsedStream(sid, parsed if isinstance(parsed, dict) else {})
                elif sid in streams:
                    streams[sid].footer = parsed if isinstance(parsed, dict) else {}
            elif tag == TAG_CLOCK_OFFSET:
                sid, t_c, value = struct.unpack_from("<Idd", content)
                if sid in streams:
                    streams[sid].clock_offsets.append((t_c, value))
        except (ET.ParseError, struct.error, ValueError, KeyError, _Cut):
            damaged = True
        if cut:
            break
        pos = end
        complete = end
    return ParsedFile(header, streams, complete, len(data), salvaged, damaged)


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
    """A session file as a Recording; tolerant of a cut-off end (a killed recorder).

    ``meta`` carries: ``streams`` (headers and footers by type), ``markers`` [(t_s, text)],
    ``kinect_streams`` (every Mocap stream, the first is ``kinect``), ``truncated``,
    ``salvaged_samples``, ``profile`` and ``devices`` when the recorder stored them.
    """
    from handfuse_app.samples import NOT_TRACKED, ImuStream, KinectStream, Recording

    path = str(path)
    parsed = parse_file(path)
    imu = None
    kinects = []
    markers: list = []
    meta: dict = {"path": path, "file_header": parsed.header, "truncated": parsed.truncated,
                  "salvaged_samples": parsed.salvaged_samples, "damaged": parsed.damaged,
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
    acc = v[:, [col("ax"), col("ay"), col("az")]]
    gyr = v[:, [col("gx"), col("gy"), col("gz")]]
    mag = v[:, [col("mx"), col("my"), col("mz")]] if "mx" in labels else None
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


def repair(path, *, out: Optional[str] = None,
           require_samples: bool = False) -> RepairReport:
    """Write a complete copy of a cut-off session: complete chunks as they are, whole
    samples of a cut-off last chunk re-packed, then boundary and stream footers.

    The original is never modified; ``out`` defaults to ``<name>.repaired.xdf`` and is
    never overwritten. ``require_samples``: raise DataError, writing nothing, when no
    stream holds a single sample (a copy would only pretend to be a session).
    """
    path = str(path)
    parsed = parse_file(path)
    if require_samples and not any(p.size for s in parsed.streams.values() for p in s.t_parts):
        what = "no stream header" if not parsed.streams else "no samples in any stream"
        raise DataError(f"{path}: nothing to salvage ({what} in its {parsed.size_bytes} "
                        "bytes); no repaired copy written")
    out = out or (path[:-4] if path.endswith(".xdf") else path) + ".repaired.xdf"
    with open(path, "rb") as f:
        prefix = f.read(parsed.complete_bytes)
    tail = b""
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
        raise UsageError(f"{out}: already exists; refusing to overwrite it") from exc
    except OSError as exc:
        raise UsageError(f"{out}: cannot create ({os.strerror(exc.errno)})") from exc
    with os.fdopen(fd, "wb") as f:
        f.write(prefix + tail)
        f.flush()
        os.fsync(f.fileno())
    return RepairReport(path, out, parsed.complete_bytes,
                        parsed.size_bytes - parsed.complete_bytes, parsed.salvaged_samples,
                        len(footers), counts)


def _salvaged_chunk(path: str, parsed: ParsedFile) -> bytes:
    """Re-encode the whole samples of the cut-off chunk (if any) as a complete chunk."""
    if not parsed.salvaged_samples:
        return b""
    with open(path, "rb") as f:
        f.seek(parsed.complete_bytes)
        rest = memoryview(f.read())
    _, body_start = _read_varlen(rest, 0)
    sid = struct.unpack_from("<I", rest, body_start + 2)[0]
    s = parsed.streams[sid]
    t = s.t_parts[-1]
    v = s.v_parts[-1]
    tmp = _Stream(sid, "", s.type, int(s.header.get("channel_count", 1)),
                  s.header.get("channel_format", "double64"), 0.0, [t], [v])
    if tmp.fmt != "string":
        tmp.pending_v = [np.asarray(v, dtype=_FORMATS[tmp.fmt])]
    return _samples_chunk(tmp)
