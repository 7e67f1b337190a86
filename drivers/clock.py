"""Mapping a remote clock (device t_us, a bridge's t) onto the host clock.

Every sample is received some time after it was taken: ``host_rx = remote + offset +
latency`` with latency >= 0 and, over Bluetooth, large and bursty (frames are held back and
delivered in clumps). The mean of ``host_rx - remote`` follows that jitter; its *lower
envelope* does not: within each window of ``bin_s`` some sample travels with near-minimal
latency. We keep the minimum of ``host_rx - remote`` per bin and fit a straight line
(offset + drift) through the last ``history_bins`` minima, so the mapping moves only with
real clock drift. When the estimate drops (an early burst made the first guess too late)
the applied offset slews down at ``slew`` seconds per second instead of jumping, so the
mapped times never run backwards and their spacing stays >= (1 - slew) of the device's.
"""

from __future__ import annotations

from collections import deque

import numpy as np


class EnvelopeClock:
    """Causal remote->host clock mapping; feed it arrays, read mapped host times back."""

    def __init__(self, *, bin_s: float = 1.0, history_bins: int = 60, slew: float = 0.5):
        self.bin_s = bin_s
        self.slew = slew
        self._applied: float | None = None
        self._last_remote = 0.0
        self._bins: deque = deque(maxlen=history_bins)  # (remote_s, min offset_s)
        self._bin_start: float | None = None
        self._bin_min = (0.0, np.inf)
        self._fit: tuple[float, float, float] | None = None  # (remote_ref_s, offset_s, drift)
        self.offsets: list[tuple[float, float]] = []  # (host_s, offset_s) per closed bin

    def reset(self) -> None:
        """Start over (the remote restarted, e.g. after a reconnect)."""
        self.__init__(bin_s=self.bin_s, history_bins=self._bins.maxlen, slew=self.slew)

    def offset_at(self, remote_s: float) -> float:
        """Current estimate of ``host - remote`` at a remote time."""
        low = self._bin_min[1]
        if self._fit is None:
            return low
        ref, offset, drift = self._fit
        return offset + drift * (remote_s - ref)

    @property
    def drift_ppm(self) -> float:
        return 0.0 if self._fit is None else self._fit[2] * 1e6

    def map(self, remote_s: np.ndarray, host_rx_s: np.ndarray) -> np.ndarray:
        """Host times for samples taken at ``remote_s`` and received at ``host_rx_s``.

        A batch is learnt from before it is mapped: every sample in it has arrived, so the
        batch's least latency already bounds the offset of its earlier samples (a burst then
        keeps the device's spacing instead of being squeezed against its arrival time).
        """
        remote_s = np.asarray(remote_s, dtype=float)
        host_rx_s = np.asarray(host_rx_s, dtype=float)
        observed = host_rx_s - remote_s
        for r, o, rx in zip(remote_s, observed, host_rx_s):
            if self._bin_start is None:
                self._bin_start = r
            elif r - self._bin_start >= self.bin_s:
                self._close_bin(rx)
                self._bin_start = r
            if o < self._bin_min[1]:
                self._bin_min = (r, o)
        out = np.empty_like(remote_s)
        for i, r in enumerate(remote_s):
            target = min(self.offset_at(r), self._bin_min[1])
            applied = self._applied
            if applied is None or target >= applied:
                applied = target
            else:
                applied = max(target, applied - self.slew * max(0.0, r - self._last_remote))
            self._applied = applied
            self._last_remote = r
            out[i] = r + applied
        return out

    def _close_bin(self, host_s: float) -> None:
        self._bins.append(self._bin_min)
        self.offsets.append((host_s, self._bin_min[1]))
        self._bin_min = (0.0, np.inf)
        if len(self._bins) < 3:
            r, o = self._bins[-1]
            self._fit = (r, min(o for _, o in self._bins), 0.0)
            return
        pts = np.array(self._bins)
        ref = pts[-1, 0]
        x = pts[:, 0] - ref
        y = pts[:, 1]
        drift, offset = np.polyfit(x, y, 1)
        # a lower envelope: lift nothing above the minima; shift the line onto the lowest
        offset += float(np.min(y - (offset + drift * x)))
        # crystals drift by tens of ppm; a steeper line is latency leaking into the fit
        drift = float(np.clip(drift, -1e-3, 1e-3))
        self._fit = (ref, float(offset), drift)
