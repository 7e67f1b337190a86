"""``kinect+lsl://?type=Mocap[&name=...][&source_id=...][&hostname=...][&joint=WristRight]``:
a Kinect joint over LSL.

The Kinect LSL apps publish ``<Joint>_X/_Y/_Z`` (metres) and ``<Joint>_Conf`` (tracking
state / 2) channels; they are picked by label, never by position. LSL timestamps are on
the sender's clock: the inlet's time correction (refreshed every few seconds) moves them
onto this host's clock (pylsl.local_clock, the same monotonic clock as host_clock_s).
A stream that goes silent for ``lost_after_s`` (0.5 s) is reported NotTracked; the inlet
recovers it (also when the sender restarts) and samples flow again.
A URL that more than one stream matches is refused, naming the URLs that select each:
taking whichever answered first would record another camera (or another simulation) than
the user meant, without a word.
"""

from __future__ import annotations

import itertools
from typing import Optional
from urllib.parse import quote

import numpy as np

from drivers.base import Batch, Driver, DriverUrl, host_clock_s
from drivers.kinect_common import LostWatch, kinect_batch
from drivers.lsl_library import import_pylsl
from handfuse_app.errors import DriverError, MissingDependencyError, UsageError

#: the URL parameters that select a stream by the properties LSL resolves on
_SELECTING_PARAMS = ("name", "source_id", "hostname")
#: liblsl's resolve returns as soon as ``minimum`` streams answered: after the first, this
#: long more is given to a second one (streams on one host answer within a millisecond;
#: half a second covers a LAN, and a stream whose first answer was lost answers the next
#: query LSL sends)
_SECOND_STREAM_WAIT_S = 0.5
#: the longest one resolve call waits (a local stream answers within milliseconds, one on
#: a LAN within LSL's first query wave)
_RESOLVE_SLICE_S = 1.0


class KinectLslDriver(Driver):
    kind = "kinect"
    schemes = ("kinect+lsl",)

    def __init__(self, url: DriverUrl):
        super().__init__(url)
        self.stream_type = url.param("type", "Mocap", str)
        self.stream_name = url.param("name", "", str)
        self.source_id = url.param("source_id", "", str)
        self.hostname = url.param("hostname", "", str)
        self.joint = url.param("joint", "WristRight", str)
        self.resolve_timeout_s = url.param("timeout_s", 5.0, float)
        self.watch = LostWatch(self, lost_after_s=url.param("lost_after_s", 0.5, float),
                               what="LSL stream")
        self._inlet = None
        self._cols: Optional[list] = None
        self._correction_s = 0.0
        self._next_correction_s = 0.0
        self.clock_offsets: list = []  # (host_s, time correction s)
        self._stream_info: dict = {}

    def _predicate(self) -> str:
        """The LSL query: the type, and each selecting property the URL gives."""
        props = [("type", self.stream_type)] + [
            (k, v) for k, v in (("name", self.stream_name), ("source_id", self.source_id),
                                ("hostname", self.hostname)) if v]
        return " and ".join(f"{k}='{v}'" for k, v in props)

    def _resolve(self, pylsl):
        pred = self._predicate()
        found = []
        deadline_s = host_clock_s() + self.resolve_timeout_s
        while not found:
            # in slices: Python's signal handlers wait for liblsl to return, and a Ctrl-C
            # or SIGTERM during a 5-s resolve that found nothing was acted on 4.7 s late
            left_s = deadline_s - host_clock_s()
            if left_s <= 0:
                break
            found = pylsl.resolve_bypred(pred, 1, min(_RESOLVE_SLICE_S, left_s))
        if not found:
            raise DriverError(f"{self.url.text}: no LSL stream with {pred} found within "
                              f"{self.resolve_timeout_s:g} s")
        more = pylsl.resolve_bypred(pred, 2, min(_SECOND_STREAM_WAIT_S,
                                                 self.resolve_timeout_s))
        return only_match(self.url, _unique_streams(found + more))

    def open(self) -> None:
        try:
            pylsl = import_pylsl()
        except ImportError as exc:
            raise MissingDependencyError("pylsl", "kinect+lsl://") from exc
        except RuntimeError as exc:  # liblsl missing
            raise DriverError(f"kinect+lsl:// cannot load liblsl: {exc}") from exc
        self._pylsl = pylsl
        info = self._resolve(pylsl)
        inlet = pylsl.StreamInlet(info, max_buflen=30, recover=True)
        try:
            full = inlet.info(timeout=self.resolve_timeout_s)
        except Exception as exc:  # noqa: BLE001 - pylsl raises its own TimeoutError
            inlet.close_stream()
            raise DriverError(f"{self.url.text}: the LSL stream did not describe itself: "
                              f"{exc}") from exc
        labels = _channel_labels(full)
        self._cols = _joint_columns(labels, self.joint, self.url.text)
        self._stream_info = {"name": full.name(), "lsl_type": full.type(),
                             "source_id": full.source_id(), "hostname": full.hostname(),
                             "nominal_srate": f"{full.nominal_srate():g}"}
        self._inlet = inlet
        inlet.open_stream(timeout=self.resolve_timeout_s)
        self._refresh_correction(timeout_s=2.0)
        self.watch.got_data(host_clock_s(), -np.inf)  # silence from now counts as lost

    def _refresh_correction(self, *, timeout_s: float) -> None:
        now = host_clock_s()
        if now < self._next_correction_s:
            return
        self._next_correction_s = now + 5.0
        try:
            self._correction_s = float(self._inlet.time_correction(timeout=timeout_s))
            self.clock_offsets.append((now, self._correction_s))
        except Exception:  # noqa: BLE001 - keep the last correction while the link is down
            pass

    def read(self, *, timeout_s: float = 0.1) -> Optional[Batch]:
        if self._inlet is None:
            raise DriverError(f"{self.url.text}: read before open")
        try:
            rows, stamps = self._inlet.pull_chunk(timeout=timeout_s, max_samples=1024)
        except self._pylsl.LostError:
            rows, stamps = [], []
        if not stamps:
            return self.watch.check(source=self.url.text, joint=self.joint)
        self._refresh_correction(timeout_s=0.05)
        data = np.asarray(rows, dtype=float)
        t = np.asarray(stamps, dtype=float) + self._correction_s
        keep = t > self.watch.last_t_s
        keep[1:] &= np.diff(t) > 0
        if not np.any(keep):
            return None
        data, t = data[keep], t[keep]
        cx, cy, cz, cconf = self._cols
        pos = data[:, [cx, cy, cz]]
        state = np.rint(data[:, cconf] * 2) if cconf is not None else np.full(t.size, 2.0)
        self.watch.got_data(host_clock_s(), float(t[-1]))
        self.stats.samples += t.size
        return kinect_batch(t, pos, state, source=self.url.text, joint=self.joint)

    def close(self) -> None:
        inlet, self._inlet = self._inlet, None
        if inlet is not None:
            try:
                inlet.close_stream()
            except Exception:  # noqa: BLE001
                pass
            del inlet

    @property
    def info(self) -> dict:
        return {"url": self.url.text, "kind": "kinect", "device": "Kinect (LSL)",
                "joint": self.joint, "rate_hz": self._stream_info.get("nominal_srate", "30"),
                "time_correction_s": f"{self._correction_s:.9f}",
                **self._stream_info}


def _channel_labels(info) -> list[str]:
    labels = []
    ch = info.desc().child("channels").child("channel")
    while not ch.empty():
        labels.append(ch.child_value("label"))
        ch = ch.next_sibling()
    return labels


def _joint_columns(labels: list[str], joint: str, where: str) -> list:
    """Indices of <joint>_X/_Y/_Z and <joint>_Conf (None if absent), matched by label."""
    lower = [lab.lower() for lab in labels]
    cols = []
    for axis in ("x", "y", "z"):
        name = f"{joint}_{axis}".lower()
        if name not in lower:
            raise DriverError(f"{where}: the LSL stream has no channel '{joint}_{axis.upper()}' "
                              f"(labels: {', '.join(labels[:12]) or 'none'}"
                              f"{', ...' if len(labels) > 12 else ''})")
        cols.append(lower.index(name))
    conf = f"{joint}_conf".lower()
    cols.append(lower.index(conf) if conf in lower else None)
    return cols


def _unique_streams(infos: list) -> list:
    """One StreamInfo per stream (its uid), as two resolves may both return it."""
    by_uid = {}
    for info in infos:
        by_uid.setdefault(info.uid(), info)
    return list(by_uid.values())


def _described(info) -> dict:
    return {"name": info.name(), "source_id": info.source_id(), "hostname": info.hostname()}


def only_match(url: DriverUrl, infos: list):
    """The one stream of ``infos`` (StreamInfos matching ``url``); a UsageError naming the
    URL that selects each when there are more."""
    if len(infos) == 1:
        return infos[0]
    streams = [_described(info) for info in infos]
    listed = ", ".join(f"source_id '{s['source_id']}' on {s['hostname']}" for s in streams)
    urls = selecting_urls(streams, query=url.query)
    if urls is None:
        pick = "they cannot be told apart (same name, source_id and host): stop all but one"
    else:
        pick = "select one: " + " or ".join(urls)
    raise UsageError(f"{url.text}: {len(streams)} LSL streams match ({listed}); {pick}")


def selecting_urls(streams: list[dict], *, query: dict) -> Optional[list[str]]:
    """A ``kinect+lsl://`` URL for each stream (dicts with ``name``, ``source_id``,
    ``hostname``) that selects it alone: ``query`` plus the fewest of those properties
    that tell the streams apart; None where none do."""
    keys = _telling_keys(streams, given=set(query))
    if keys is None:
        return None
    return [lsl_url({**query, **{k: s[k] for k in keys}}) for s in streams]


def listing_urls(streams: list[dict]) -> list[str]:
    """The URL the ``devices`` listing prints for each Mocap stream: its type and name,
    and what tells it from the other streams of that name (as two ``simulate --serve``
    publish the same name; their source_ids differ)."""
    urls = []
    for stream in streams:
        query = {"type": "Mocap", "name": stream["name"]}
        namesakes = [s for s in streams if s["name"] == stream["name"]]
        own = selecting_urls(namesakes, query=query) if len(namesakes) > 1 else None
        urls.append(own[namesakes.index(stream)] if own else lsl_url(query))
    return urls


def _telling_keys(streams: list[dict], *, given: set) -> Optional[tuple]:
    """The fewest selecting properties, beyond those given, whose values differ between
    every two streams (an empty value selects nothing: the driver ignores it)."""
    free = [k for k in _SELECTING_PARAMS if k not in given]
    for size in range(len(free) + 1):
        for keys in itertools.combinations(free, size):
            values = [tuple(s[k] for k in keys) for s in streams]
            if len(set(values)) == len(streams) and all(all(v) for v in values):
                return keys
    return None


def lsl_url(query: dict) -> str:
    """A kinect+lsl:// URL of these query parameters, each value quoted."""
    return "kinect+lsl://?" + "&".join(f"{k}={quote(str(v), safe='')}"
                                       for k, v in query.items())
