"""``sim://nine-pose``: a simulated MotionNet that goes through the calibration poses itself.

It plays the person holding the board: it follows its own script of poses, but when the
wizard asks for a pose again that was captured before (a redo), it puts the board back in
that pose and goes on from there, as a person reading the prompt would.

Query parameters: ``seed`` (int, the sensor's errors and the noise), ``speed`` (time
factor, 1 = real time), ``repeat`` (1-based pose number the simulated user takes twice in a
row, so a wizard must refuse it), ``hold`` / ``move`` (seconds per pose and per move),
``extra`` (further well-spread poses after the nine, to make up for redone ones), ``serial``.
The errors follow the Frosio model (offsets up to 50 mg, scale errors up to 3 %, cross-axis
up to 1 %, 3 mg noise, gyro bias up to 3 deg/s), quantised like the board (8192 LSB/g,
65.5 LSB per deg/s, 200 Hz). Timestamps start at the host clock when opened and advance at
the simulated rate; batches are released at ``speed`` times real time.
"""

from __future__ import annotations

import time
from typing import Optional

import numpy as np

from drivers.base import Driver, DriverUrl, host_clock_s
from handfuse_app.calibration.simulate import (ACC_LSB_PER_G, EXTRA_UPS, GYRO_LSB_PER_DPS,
                                               RATE_HZ, nine_pose_ups, place_poses, pose_track,
                                               random_sensor_errors, sensor_readings)
from handfuse_app.errors import UsageError
from handfuse_app.samples import ImuStream

_MAX_BATCH = 200  # samples per read at most (one simulated second)


class NinePoseDriver(Driver):
    kind = "imu"
    schemes = ("sim",)

    def __init__(self, url: DriverUrl):
        super().__init__(url)
        self.seed = url.param("seed", 0, int)
        self.speed = url.param("speed", 1.0, float)
        self.repeat = url.param("repeat", None, int)
        self.hold_s = url.param("hold", 6.0, float)
        self.move_s = url.param("move", 2.0, float)
        self.extra = url.param("extra", len(EXTRA_UPS), int)
        self.serial = url.param("serial", f"SIM9P{self.seed:03d}", str)
        if not self.speed > 0:
            raise UsageError(f"device URL '{url.text}': speed must be > 0")
        if self.repeat is not None and not 1 <= self.repeat <= 9:
            raise UsageError(f"device URL '{url.text}': repeat must be a pose number 1..9")
        if not (self.hold_s > 0 and self.move_s > 0 and 0 <= self.extra <= len(EXTRA_UPS)):
            raise UsageError(f"device URL '{url.text}': hold and move must be > 0, extra "
                             f"0..{len(EXTRA_UPS)}")
        #: What a calibration should recover (the simulated board's errors).
        self.truth = random_sensor_errors(np.random.default_rng(self.seed))
        self._session: Optional[ImuStream] = None
        self._next = 0
        self._opened_s = 0.0
        self._asked = 0  # the pose number the wizard asked for last
        self._captured_in: dict[int, int] = {}  # pose number -> script entry it was taken in

    @property
    def info(self) -> dict:
        return dict(super().info, serial=self.serial, rate_hz=RATE_HZ,
                    acc_lsb_per_g=ACC_LSB_PER_G, gyro_lsb_per_dps=GYRO_LSB_PER_DPS,
                    simulated=True)

    def open(self) -> None:
        self._opened_s = host_clock_s()
        self._ups = nine_pose_ups(repeat=self.repeat, extra=self.extra)
        self._rng = np.random.default_rng(self.seed + 1)
        self._waypoints = place_poses(self._ups, rng=self._rng)
        track = pose_track(self._waypoints, self._ups, hold_s=self.hold_s, move_s=self.move_s,
                           rate_hz=RATE_HZ)
        self._session = sensor_readings(track, errors=self.truth, rng=self._rng,
                                        t0_s=self._opened_s)
        self._rotations = track.rotations
        self._hold_start = track.hold_start  # sample index where each script entry's hold begins
        self._hold_entry = np.arange(len(self._ups))
        self._next = 0
        self._asked, self._captured_in = 0, {}

    def pose_asked(self, number: int) -> None:
        if self._session is None:
            return
        if 0 < self._asked < number:  # pose _asked was just captured, in the pose held now
            held = np.searchsorted(self._hold_start, self._next - 1, side="right") - 1
            self._captured_in[self._asked] = int(self._hold_entry[max(held, 0)])
        elif number < self._asked and number in self._captured_in:  # a redo
            self._return_to(self._captured_in[number])
        self._asked = number

    def _return_to(self, entry: int) -> None:
        """From the samples not yet read on: move back to script entry ``entry``, hold it
        and go on with the script after it (a board still in that pose just stays)."""
        from scipy.spatial.transform import Rotation

        now = self._next
        track = pose_track(self._waypoints[entry:], self._ups[entry:], hold_s=self.hold_s,
                           move_s=self.move_s, rate_hz=RATE_HZ, start=self._rotations[now - 1])
        rest = sensor_readings(track, errors=self.truth, rng=self._rng,
                               t0_s=self._opened_s + now / RATE_HZ, seq0=now)
        done = self._session.slice(slice(0, now))
        self._session = ImuStream(
            np.concatenate([done.t_s, rest.t_s]), np.vstack([done.acc_g, rest.acc_g]),
            np.vstack([done.gyro_dps, rest.gyro_dps]), seq=np.concatenate([done.seq, rest.seq]),
            source=done.source)
        self._rotations = Rotation.concatenate([self._rotations[:now], track.rotations])
        begun = self._hold_start < now
        self._hold_start = np.concatenate([self._hold_start[begun], now + track.hold_start])
        self._hold_entry = np.concatenate([self._hold_entry[begun],
                                           np.arange(entry, len(self._ups))])

    def _due(self) -> int:
        """Index one past the last sample whose simulated time has come."""
        elapsed_s = (host_clock_s() - self._opened_s) * self.speed
        return min(len(self._session), int(elapsed_s * RATE_HZ) + 1)

    def read(self, *, timeout_s: float = 0.1) -> Optional[ImuStream]:
        if self._session is None:
            raise RuntimeError("NinePoseDriver.read before open")
        if self._next >= len(self._session):
            raise EOFError("simulated calibration session finished")
        due = self._due()
        if due <= self._next:
            wait_s = (self._next + 1 - due) / RATE_HZ / self.speed
            time.sleep(min(timeout_s, wait_s))
            due = self._due()
            if due <= self._next:
                return None
        stop = min(due, self._next + _MAX_BATCH)
        batch = self._session.slice(slice(self._next, stop))
        self._next = stop
        self.stats.samples += len(batch)
        return batch

    def close(self) -> None:
        self._session = None
