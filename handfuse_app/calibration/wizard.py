"""The interactive nine-pose capture: instructions, stillness, capture, refusals, redo / quit.

The wizard reads the driver continuously and steps through three states:
waiting for the sensor to be still, capturing (progress bar; a move aborts), and waiting
for it to be moved to the next pose. All timing is on the samples' own clock, so the
simulated sensor may run faster than real time. Typed commands (a line each):
``r`` redoes the last pose, ``q`` quits without saving anything.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from handfuse_app.calibration.assess import PoseCapture
from handfuse_app.calibration.console import Console
from handfuse_app.calibration.poses import (MIN_POSE_SEPARATION_DEG, PLANNED_POSES, angle_deg,
                                            closest_pose, describe_up, unit)
from handfuse_app.calibration.static import Stillness, is_still
from handfuse_app.errors import DriverError

WAIT_STILL, CAPTURE, WAIT_MOVE = "wait-still", "capture", "wait-move"
_ANY_POSE = ("Any orientation unlike those taken so far (for example halfway between two "
             "of them).")
# a pose this far from the one asked for is another one (the 45-degree tilts are 45 off)
_OTHER_POSE_DEG = 30.0


@dataclass(frozen=True)
class WizardSettings:
    poses: int = 9
    capture_s: float = 3.0  # 600 samples at 200 Hz: 3 mg noise averages to ~0.12 mg
    stillness: Stillness = field(default_factory=Stillness)
    min_separation_deg: float = MIN_POSE_SEPARATION_DEG


class _Samples:
    """The recent samples (a little more than one capture plus one stillness window)."""

    def __init__(self, keep_s: float):
        self.keep_s = keep_s
        self.t_s = np.empty(0)
        self.acc_g = np.empty((0, 3))
        self.gyro_dps = np.empty((0, 3))

    def add(self, batch) -> None:
        self.t_s = np.concatenate([self.t_s, batch.t_s])
        self.acc_g = np.vstack([self.acc_g, batch.acc_g])
        self.gyro_dps = np.vstack([self.gyro_dps, batch.gyro_dps])
        keep = self.t_s >= self.t_s[-1] - self.keep_s
        self.t_s, self.acc_g, self.gyro_dps = self.t_s[keep], self.acc_g[keep], self.gyro_dps[keep]

    @property
    def now_s(self) -> float:
        return float(self.t_s[-1])

    def since(self, t_s: float) -> np.ndarray:
        return self.t_s >= t_s


class Wizard:
    def __init__(self, driver, *, console: Console, settings: WizardSettings = WizardSettings()):
        self.driver = driver
        self.console = console
        self.settings = settings
        self.taken: list[PoseCapture] = []
        self.refusals = 0

    def _instruction(self) -> str:
        k = len(self.taken)
        text = PLANNED_POSES[k].instruction if k < len(PLANNED_POSES) else _ANY_POSE
        return f"Pose {k + 1} of {self.settings.poses}: {text}"

    def _ask(self) -> None:
        """Prompt for the next pose, and tell the driver which pose that is: as with a real
        board, where the person holding it reads the prompt."""
        self.console.say(self._instruction())
        self.driver.pose_asked(len(self.taken) + 1)

    def _asked_up(self):
        """The up the next pose's instruction asks for (None past the planned poses)."""
        k = len(self.taken)
        return unit(PLANNED_POSES[k].up_body) if k < len(PLANNED_POSES) else None

    def _still_window(self, samples: _Samples) -> tuple[bool, np.ndarray | None, float]:
        """(still, mean acc over the window, window start time) for the trailing window."""
        window_s = self.settings.stillness.window_s
        if samples.now_s - samples.t_s[0] < 0.98 * window_s:
            return False, None, samples.now_s
        start = samples.now_s - window_s
        pick = samples.since(start)
        still = is_still(samples.acc_g[pick], samples.gyro_dps[pick],
                         stillness=self.settings.stillness)
        return still, samples.acc_g[pick].mean(axis=0), start

    def _command(self, line: str) -> bool:
        """Handle a typed line; True to quit."""
        word = line.strip().lower()
        if word in ("q", "quit"):
            return True
        if word in ("r", "redo"):
            if self.taken:
                self.taken.pop()
                self.console.say(f"Pose {len(self.taken) + 1} discarded; take it again.")
            else:
                self.console.say("No pose taken yet, nothing to redo.")
            self._ask()
            self._state = WAIT_STILL
        elif word:
            self.console.say("Type r + Enter to redo the last pose, q + Enter to quit.")
        return False

    def run(self) -> list[PoseCapture] | None:
        """The captured poses, or None when the user quit."""
        settings = self.settings
        samples = _Samples(settings.capture_s + settings.stillness.window_s + 1.0)
        self.console.say("Calibration: place the sensor as asked and let go; each pose is "
                         "captured once the sensor is still.")
        self.console.say("Type r + Enter to redo the last pose, q + Enter to quit "
                         "(nothing is saved).")
        self._ask()
        self._state, capture_start_s, last_up = WAIT_STILL, 0.0, None
        while len(self.taken) < settings.poses:
            line = self.console.poll_line()
            if line is not None and self._command(line):
                self.console.say("Quit: nothing saved.")
                return None
            try:
                batch = self.driver.read(timeout_s=0.1)
            except EOFError as exc:
                # a replay at speed=0 arrives in one batch, of which the wizard keeps only
                # the last seconds: --from reads a recording whole
                url = self.driver.url
                hint = (f"; a recording calibrates with --from {url.netloc + url.path}"
                        if url.scheme == "replay" else "")
                raise DriverError(f"{url.text}: the device stopped after "
                                  f"{len(self.taken)} of {settings.poses} poses{hint}") from exc
            if batch is None or len(batch) == 0:
                continue
            samples.add(batch)
            still, up, window_start_s = self._still_window(samples)
            if self._state == WAIT_STILL and still:
                near = closest_pose(up, [c.acc_mean_g for c in self.taken])
                if near is not None and near[1] < settings.min_separation_deg:
                    self.refusals += 1
                    self.console.say(
                        f"Refused: this pose ({describe_up(up)}) is only {near[1]:.0f} deg from "
                        f"pose {near[0] + 1}, already taken; poses closer than "
                        f"{settings.min_separation_deg:.0f} deg add nothing to the fit. "
                        "Move the sensor on.")
                    self._ask()
                    self._state, last_up = WAIT_MOVE, up
                else:
                    self._state, capture_start_s = CAPTURE, window_start_s
            elif self._state == CAPTURE:
                if not still:
                    self.console.say("The sensor moved during the capture: hold it still.")
                    self._state = WAIT_STILL
                    continue
                done_s = samples.now_s - capture_start_s
                self.console.progress(min(1.0, done_s / settings.capture_s), "capturing")
                if done_s >= settings.capture_s:
                    pick = samples.since(capture_start_s)
                    capture = PoseCapture(
                        acc_mean_g=samples.acc_g[pick].mean(axis=0),
                        acc_std_g=samples.acc_g[pick].std(axis=0),
                        gyro_mean_dps=samples.gyro_dps[pick].mean(axis=0),
                        samples=int(pick.sum()), t_start_s=capture_start_s,
                        t_stop_s=samples.now_s)
                    asked = self._asked_up()
                    self.taken.append(capture)
                    # the fit takes any distinct poses, so another one is kept; but the
                    # user who put it face down for 'face up' should hear of it
                    other = (f" (asked for {describe_up(asked)}: kept, as any distinct pose "
                             "serves the fit)" if asked is not None and
                             angle_deg(capture.up, asked) > _OTHER_POSE_DEG else "")
                    self.console.say(f"Pose {len(self.taken)} captured: saw "
                                     f"{describe_up(capture.up)} ({capture.samples} "
                                     f"samples){other}.")
                    self._state, last_up = WAIT_MOVE, capture.up
                    if len(self.taken) < settings.poses:
                        self._ask()
            elif self._state == WAIT_MOVE:
                if not still or angle_deg(up, last_up) >= settings.min_separation_deg:
                    self._state = WAIT_STILL
        return list(self.taken)
