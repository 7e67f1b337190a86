"""What the Kinect drivers share: batch building and lost-stream bookkeeping."""

from __future__ import annotations

from typing import Optional

import numpy as np

from drivers.base import Driver, host_clock_s
from handfuse_app.samples import NOT_TRACKED, KinectStream


def kinect_batch(t_s, pos_m, state, *, source: str, joint: str) -> KinectStream:
    """A KinectStream with positions blanked (NaN) where the joint is NotTracked."""
    t = np.asarray(t_s, dtype=float)
    st = np.clip(np.nan_to_num(np.asarray(state, dtype=float)), 0, 2).astype(np.int8)
    pos = np.asarray(pos_m, dtype=float).reshape(-1, 3).copy()
    pos[st == NOT_TRACKED] = np.nan
    return KinectStream(t, pos, st, source, joint)


class LostWatch:
    """Declares a stream lost after ``lost_after_s`` of silence, and resumed on new data.

    While lost the driver reports one NotTracked sample (the zero-order hold downstream
    then treats the whole outage as untracked) and marks the event for the session.
    """

    def __init__(self, driver: Driver, *, lost_after_s: float, what: str):
        self.driver = driver
        self.lost_after_s = lost_after_s
        self.what = what
        self.last_data_s: Optional[float] = None
        self.last_t_s = -np.inf
        self.lost = False
        self.outages = 0

    def got_data(self, now_s: float, last_t_s: float) -> None:
        if self.lost:
            self.lost = False
            self.driver.mark(f"{self.what} resumed after "
                             f"{now_s - (self.last_data_s or now_s):.2f} s", now_s)
        self.last_data_s = now_s
        self.last_t_s = max(self.last_t_s, last_t_s)

    def check(self, *, source: str, joint: str, reason: str = "no data") -> Optional[KinectStream]:
        """A NotTracked sample when the stream has just been declared lost, else None."""
        now = host_clock_s()
        if self.lost or self.last_data_s is None or now - self.last_data_s < self.lost_after_s:
            return None
        return self.declare_lost(now, source=source, joint=joint, reason=reason)

    def declare_lost(self, now_s: float, *, source: str, joint: str, reason: str):
        if self.lost:
            return None
        self.lost = True
        self.outages += 1
        self.driver.mark(f"{self.what} lost ({reason}); NotTracked until it resumes", now_s)
        t = max(now_s, self.last_t_s + 1e-6)
        self.last_t_s = t
        return kinect_batch([t], [[np.nan] * 3], [NOT_TRACKED], source=source, joint=joint)
