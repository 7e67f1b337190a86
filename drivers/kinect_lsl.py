"""``kinect+lsl://?type=Mocap[&name=...][&joint=WristRight]``: a Kinect joint over LSL.

The Kinect LSL apps publish ``<Joint>_X/_Y/_Z`` (metres) and ``<Joint>_Conf`` (tracking
state / 2) channels; they are picked by label, never by position. LSL timestamps are on
the sender's clock: the inlet's time correction (refreshed every few seconds) moves them
onto this host's clock (pylsl.local_clock, the same monotonic clock as host_clock_s).
A stream that goes silent for ``lost_after_s`` (0.5 s) is reported NotTracked; the inlet
recovers it (also when the sender restarts) and samples flow again.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from drivers.base import Batch, Driver, DriverUrl, host_clock_s
from drivers.kinect_common import LostWatch, kinect_batch
from drivers.lsl_library import import_pylsl
from handfuse_app.errors import DriverError, MissingDependencyError


class KinectLslDriver(Driver):
    kind = "kinect"
    schemes = ("kinect+lsl",)

    def __init__(self, url: DriverUrl):
        super().__init__(url)
        self.stream_type = url.param("type", "Mocap", str)
        self.stream_name = url.param("name", "", str)
        self.source_id = url.param("source_id", "", str)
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

    def _resolve(self, pylsl):
        props = [("type", self.stream_type)]
        if self.stream_name:
            props.append(("name", self.stream_name))
        if self.source_id:
            props.append(("source_id", self.source_id))
        pred = " and ".join(f"{k}='{v}'" for k, v in props)
        found = pylsl.resolve_bypred(pred, 1, self.resolve_timeout_s)
        if not found:
            raise DriverError(f"{self.url.text}: no LSL stream with {pred} found within "
                              f"{self.resolve_timeout_s:g} s")
        return found[0]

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
