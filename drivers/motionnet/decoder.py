"""From MotionNet frames to ``ImuStream`` batches on the host clock.

Shared by the serial, HID and simulated drivers so they behave identically: scales from
the INFO frame (typical board until one arrives), ``seq`` gap counting, ``t_us`` unwrapping
and the device->host clock mapping.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from drivers.clock import EnvelopeClock
from drivers.motionnet import protocol as p
from handfuse_app.samples import ImuStream

_WRAP_US = 1 << 32
_SEQ_MOD = 1 << 16


class MotionNetDecoder:
    """Feed ``(bytes, host_rx_s)``; take ImuStream batches; read counters and device info."""

    def __init__(self, *, source: str = "motionnet"):
        self.source = source
        self.parser = p.FrameParser()
        self.clock = EnvelopeClock()
        self.info: Optional[p.InfoFrame] = None
        self.status: Optional[p.StatusFrame] = None
        self.seq_gaps = 0
        self.dropped_frames = 0
        self.duplicates = 0
        self.restarts = 0  # device clock or seq went backwards: the board restarted
        self.samples = 0
        self._last_seq: Optional[int] = None
        self._last_t_us: Optional[int] = None
        self._t_unwrapped_us = 0
        self._last_host_s = -np.inf
        self._seq_high = 0  # seq unwrapped past 65535

    def new_epoch(self) -> None:
        """After a reconnect: a partial frame is garbage and the device may have restarted
        (its status, the battery, is unknown until it sends one)."""
        self.parser.reset()
        self.clock.reset()
        self.status = None
        self._last_seq = None
        self._last_t_us = None

    @property
    def crc_failures(self) -> int:
        return self.parser.crc_failures

    def _scales(self) -> tuple[float, float, float]:
        info = self.info
        if info is None:
            return (p.TYPICAL_ACC_LSB_PER_G, p.TYPICAL_GYR_LSB_PER_DPS_X10 / 10.0,
                    p.TYPICAL_MAG_NT_PER_LSB)
        return (info.acc_lsb_per_g or p.TYPICAL_ACC_LSB_PER_G,
                (info.gyr_lsb_per_dps_x10 or p.TYPICAL_GYR_LSB_PER_DPS_X10) / 10.0,
                info.mag_nt_per_lsb or p.TYPICAL_MAG_NT_PER_LSB)

    def feed(self, data: bytes, host_rx_s: float) -> Optional[ImuStream]:
        frames = self.parser.feed(data)
        return self.decode(frames, host_rx_s)

    def decode(self, frames: list, host_rx_s: float) -> Optional[ImuStream]:
        """Samples among ``frames`` (all received at ``host_rx_s``) as one batch."""
        raw = []
        seqs = []
        t_dev_us = []
        for frame in frames:
            if type(frame) is p.SampleFrame:
                seq_unwrapped = self._track_seq(frame.seq)
                if seq_unwrapped is None:
                    continue
                raw.append(frame.acc + frame.gyr + frame.mag)
                seqs.append(seq_unwrapped)
                t_dev_us.append(self._unwrap_t(frame.t_us))
            elif type(frame) is p.InfoFrame:
                self.info = frame
            else:
                self.status = frame
        if not raw:
            return None
        values = np.asarray(raw, dtype=float)
        acc_scale, gyr_scale, mag_scale = self._scales()
        t_dev_s = np.asarray(t_dev_us, dtype=float) * 1e-6
        t_host = self.clock.map(t_dev_s, np.full(t_dev_s.shape, host_rx_s))
        t_host = _strictly_increasing(t_host, after_s=self._last_host_s)
        self._last_host_s = float(t_host[-1])
        self.samples += values.shape[0]
        return ImuStream(t_host, values[:, 0:3] / acc_scale, values[:, 3:6] / gyr_scale,
                         values[:, 6:9] * mag_scale, np.asarray(seqs, dtype=np.int64),
                         self.source)

    def _track_seq(self, seq: int) -> Optional[int]:
        last = self._last_seq
        self._last_seq = seq
        if last is None:
            return self._seq_high + seq
        missing = (seq - last - 1) % _SEQ_MOD
        if missing == _SEQ_MOD - 1:
            self.duplicates += 1  # same seq twice: a retransmission
            self._last_seq = last
            return None
        if missing >= _SEQ_MOD // 2:
            self.restarts += 1  # seq went backwards: the board restarted
            self._seq_high += _SEQ_MOD
            return self._seq_high + seq
        if missing:
            self.seq_gaps += 1
            self.dropped_frames += missing
        if seq < last:
            self._seq_high += _SEQ_MOD
        return self._seq_high + seq

    def _unwrap_t(self, t_us: int) -> int:
        last = self._last_t_us
        self._last_t_us = t_us
        if last is None:
            # first sample of an epoch: continue the unwrapped count (the mapping restarts)
            self._t_unwrapped_us = t_us if self.samples == 0 else self._t_unwrapped_us + 1
            return self._t_unwrapped_us
        delta = (t_us - last) % _WRAP_US
        if delta >= _WRAP_US // 2:
            # backwards: the device clock restarted; remap from here
            self.clock.reset()
            delta = 0
        self._t_unwrapped_us += delta
        return self._t_unwrapped_us


def _strictly_increasing(t_s: np.ndarray, *, after_s: float) -> np.ndarray:
    """Nudge times forward by 1 us where a refit or a restart would repeat or reverse them."""
    out = np.array(t_s, dtype=float)
    prev = after_s
    for i in range(out.shape[0]):
        if out[i] <= prev:
            out[i] = prev + 1e-6
        prev = out[i]
    return out


def concat_imu(batches: list) -> ImuStream:
    """One batch from several consecutive ones."""
    if len(batches) == 1:
        return batches[0]
    def cat(name):
        parts = [getattr(b, name) for b in batches]
        return None if any(x is None for x in parts) else np.concatenate(parts)

    return ImuStream(cat("t_s"), cat("acc_g"), cat("gyro_dps"), cat("mag"), cat("seq"),
                     batches[0].source)
