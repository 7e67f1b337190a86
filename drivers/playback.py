"""Playing a recorded or simulated Recording back through the live driver path.

Shared by ``replay://`` and ``sim://``: one stream of the recording (``stream=imu`` or
``stream=kinect``), paced in host time at ``speed`` (0 = as fast as possible), with the
recording's times moved onto the host clock. Two drivers playing the same source (the
IMU and the Kinect of one session) share their start epoch, so the streams stay aligned.
"""

from __future__ import annotations

import time
from typing import Optional

import numpy as np

from drivers.base import Batch, Driver, DriverUrl, host_clock_s
from handfuse_app.errors import DataError, DriverError, UsageError

_STREAM_NAMES = {"imu": "IMU", "kinect": "Kinect"}

#: source key -> [host time at which recording time ``t0`` plays, drivers open on it]
_EPOCHS: dict = {}


class RecordingPlayer(Driver):
    """Base of replay / sim: subclasses implement ``_load() -> Recording`` and ``_source_key``."""

    def __init__(self, url: DriverUrl):
        super().__init__(url)
        self.stream = url.param("stream", "imu", str).lower()
        if self.stream not in ("imu", "kinect"):
            raise UsageError(f"device URL '{url.text}': stream must be imu or kinect, "
                             f"got '{self.stream}'")
        self.speed = url.param("speed", 1.0, float)
        if not self.speed >= 0:
            raise UsageError(f"device URL '{url.text}': speed must be >= 0, got {self.speed}")
        self.loop = url.param("loop", 0, int) != 0
        self._data = None
        self._next = 0
        self._t0 = 0.0
        self._epoch_s = 0.0  # host time at which recording time t0 plays (pacing; per loop)
        self._stamp_epoch_s = 0.0  # host time stamped on t0 (fixed: loops add their shift)
        self._open = False
        self._loops = 0

    @property
    def kind(self) -> str:  # type: ignore[override]
        return self.stream

    def _load(self):
        raise NotImplementedError

    def _source_text(self) -> str:
        """What the source is called in messages (replay: its file)."""
        return "the source"

    def _source_key(self) -> tuple:
        query = tuple(sorted((k, v) for k, v in self.url.query.items() if k != "stream"))
        return (type(self).__name__, self.url.netloc, self.url.path, query)

    def open(self) -> None:
        rec = self._load()
        data = rec.imu if self.stream == "imu" else rec.kinect
        if data is None or len(data) == 0:  # the file's fault, not the device's: exit 2
            other = "kinect" if self.stream == "imu" else "imu"
            has_other = getattr(rec, other) is not None and len(getattr(rec, other)) > 0
            raise DataError(f"{self.url.text}: {self._source_text()} has no "
                            f"{_STREAM_NAMES[self.stream]} samples"
                            + (f" (only {_STREAM_NAMES[other]} samples)" if has_other else ""))
        self.recording = rec
        self._data = data
        starts = [s.t_s[0] for s in (rec.imu, rec.kinect) if s is not None and len(s)]
        self._t0 = float(min(starts))
        self._duration_s = float(max(s.t_s[-1] for s in (rec.imu, rec.kinect)
                                     if s is not None and len(s)) - self._t0)
        key = self._source_key()
        # the other stream of a source that is playing now shares its epoch
        shared = _EPOCHS.get(key)
        if shared is None or shared[1] == 0:
            shared = _EPOCHS[key] = [host_clock_s(), 0]
        shared[1] += 1
        self._key = key
        self._epoch_s = self._stamp_epoch_s = shared[0]
        self._next = 0
        self._open = True

    def _due_index(self, now_s: float) -> int:
        data = self._data
        if self.speed == 0:
            return len(data)
        t_play = self._t0 + (now_s - self._epoch_s) * self.speed
        return int(np.searchsorted(data.t_s, t_play, side="right"))

    def _host_times(self, t_s: np.ndarray) -> np.ndarray:
        """Recording time -> host time; spacing kept as recorded (speed only paces)."""
        shift = self._loops * (self._duration_s + 1.0 / 30.0)
        # not the pacing epoch: it has moved on by the loops already (stamps 2 loops ahead
        # per loop, and by duration / 1e-9 s per loop at speed 0)
        return self._stamp_epoch_s + (t_s - self._t0) + shift

    def read(self, *, timeout_s: float = 0.1) -> Optional[Batch]:
        if not self._open:
            raise DriverError(f"{self.url.text}: read before open")
        data = self._data
        if self._next >= len(data):
            if not self.loop:
                raise EOFError(self.url.text)
            self._loops += 1
            self._epoch_s += self._duration_s / max(self.speed, 1e-9) + 1.0 / 30.0
            self._next = 0
        deadline = host_clock_s() + timeout_s
        while True:
            stop = self._due_index(host_clock_s())
            if stop > self._next or host_clock_s() >= deadline:
                break
            t_next = data.t_s[self._next]
            wait = (t_next - self._t0) / self.speed + self._epoch_s - host_clock_s()
            time.sleep(max(0.0, min(wait, deadline - host_clock_s())) + 1e-4)
        if stop <= self._next:
            return None
        index = slice(self._next, stop)
        self._next = stop
        return self._emit(data.slice(index))

    def _emit(self, batch):
        from dataclasses import replace
        out = replace(batch, t_s=self._host_times(batch.t_s), source=self.url.text)
        self.stats.samples += len(out)
        return out

    def close(self) -> None:
        if self._open:
            _EPOCHS[self._key][1] -= 1
        self._open = False

    @property
    def info(self) -> dict:
        out = {"url": self.url.text, "kind": self.stream, "speed": str(self.speed)}
        if self._data is not None:
            out["rate_hz"] = f"{self._data.rate_hz:.3f}"
            out["source_samples"] = str(len(self._data))
        return out
