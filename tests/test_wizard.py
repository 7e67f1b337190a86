"""The interactive wizard against sim://nine-pose: in process on a virtual clock, and end to
end through a pseudo-terminal, typing as a user would."""

import io
import os
import pty
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import drivers.sim_ninepose as sim
from drivers.base import DriverUrl
from handfuse_app.calibration.assess import assess
from handfuse_app.calibration.console import Console
from handfuse_app.calibration.poses import PLANNED_POSES, angle_deg
from handfuse_app.calibration.wizard import Wizard, WizardSettings
from handfuse_app.errors import DriverError, UsageError
from profiles import store

REPO = Path(__file__).resolve().parents[1]


class _VirtualClock:
    """Host clock that only moves when the driver sleeps: same batches on every machine."""

    def __init__(self):
        self.now_s = 1000.0

    def __call__(self):
        return self.now_s

    def sleep(self, seconds):
        self.now_s += max(seconds, 0.05)  # batches of tens of samples, as a busy host sees


@pytest.fixture
def clock(monkeypatch):
    virtual = _VirtualClock()
    monkeypatch.setattr(sim, "host_clock_s", virtual)
    monkeypatch.setattr(sim, "time", virtual)
    return virtual


def _driver(query):
    return sim.NinePoseDriver(DriverUrl.parse(f"sim://nine-pose?{query}"))


def _console():
    out = io.StringIO()
    return Console(stdin=io.StringIO(""), stdout=out), out


def test_wizard_takes_nine_poses_refuses_the_repeat_and_recovers_the_truth(clock):
    driver = _driver("seed=3&repeat=4&speed=5")
    console, out = _console()
    with driver:
        wizard = Wizard(driver, console=console)
        captures = wizard.run()
    text = out.getvalue()
    assert len(captures) == 9 and wizard.refusals == 1
    assert "Refused: this pose" in text and "from pose 4, already taken" in text
    outcome = assess(captures)
    truth = driver.truth
    assert outcome.ok, outcome.problems
    assert np.max(np.abs(outcome.fit.offset_g - truth.offset_g)) < 0.001
    assert np.max(np.abs(outcome.fit.scale - truth.scale)) < 0.001
    assert np.max(np.abs(outcome.gyro_bias_dps - truth.gyro_bias_dps)) < 0.05


def test_wizard_reports_a_device_that_stops_early(clock):
    driver = _driver("seed=1&extra=0&repeat=2&speed=5")  # ten poses offered, one refused
    console, _ = _console()
    with driver, pytest.raises(DriverError, match="stopped after 9 of 10 poses"):
        Wizard(driver, console=console, settings=WizardSettings(poses=10)).run()


def test_driver_stream_is_the_board_format(clock):
    driver = _driver("seed=2&speed=50")
    with driver:
        batch = driver.read(timeout_s=0.5)
        assert driver.info["serial"] == "SIM9P002" and driver.info["rate_hz"] == 200.0
    assert batch is not None and len(batch) > 0
    assert batch.t_s[0] == pytest.approx(1000.0)  # on the host clock at open
    np.testing.assert_allclose(np.diff(batch.t_s), 1 / 200.0)
    counts = batch.acc_g * 8192
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)  # int16 quantised
    assert abs(np.linalg.norm(batch.acc_g[0]) - 1.0) < 0.1


def test_driver_rejects_bad_parameters():
    with pytest.raises(UsageError, match="repeat"):
        _driver("repeat=12")
    with pytest.raises(UsageError, match="speed"):
        _driver("speed=0")


# --- end to end through a pseudo-terminal --------------------------------------------------

class _Terminal:
    """`handfuse-capture calibrate` on a pty: read its screen, type lines."""

    def __init__(self, args, *, env):
        self.master, slave = pty.openpty()
        self.process = subprocess.Popen([sys.executable, "-m", "handfuse_app", *args],
                                        stdin=slave, stdout=slave, stderr=slave, cwd=REPO,
                                        env=env, close_fds=True)
        os.close(slave)
        self.screen = ""

    def _read(self, timeout_s):
        ready, _, _ = select.select([self.master], [], [], timeout_s)
        if not ready:
            return False
        try:
            chunk = os.read(self.master, 4096)
        except OSError:  # the child closed the terminal
            return None
        if not chunk:
            return None
        self.screen += chunk.decode("utf-8", "replace")
        return True

    def expect(self, text, *, limit_s=60.0):
        """Read until ``text`` appears (limit_s only guards against a hang)."""
        deadline = time.monotonic() + limit_s
        while text not in self.screen:
            if self._read(max(0.0, deadline - time.monotonic())) is None or \
                    time.monotonic() > deadline:
                raise AssertionError(f"never saw {text!r}; screen:\n{self.screen[-3000:]}")
        return self.screen

    def type(self, line):
        os.write(self.master, (line + "\n").encode())

    def finish(self, *, limit_s=60.0):
        deadline = time.monotonic() + limit_s
        while self._read(0.2) is not None and time.monotonic() < deadline:
            pass
        code = self.process.wait(timeout=max(1.0, deadline - time.monotonic()))
        os.close(self.master)
        return code


def _env(tmp_path):
    env = dict(os.environ)
    env.pop("HANDFUSE_PROFILES", None)
    env["XDG_CONFIG_HOME"] = str(tmp_path / "config")  # never the real user's profiles
    return env


def _calibrate(tmp_path, url, profile):
    return _Terminal(["calibrate", "--device", url, "--profile", profile,
                      "--profiles-dir", str(tmp_path)], env=_env(tmp_path))


def test_pty_user_completes_the_wizard_and_saves(tmp_path):
    term = _calibrate(tmp_path, "sim://nine-pose?seed=5&repeat=3&speed=40", "alice")
    term.expect("Pose 1 of 9: Lay the sensor flat")
    term.expect("Refused: this pose")
    screen = term.expect("Save this calibration to profile 'alice' for device 'SIM9P005'?")
    assert "Pose 9 captured" in screen and "residual of |a| - 1 g" in screen
    assert "capturing" in screen  # the progress bar
    term.type("y")
    assert term.finish() == 0
    assert "Saved to" in term.screen
    cal = store.resolve_calibration("alice", str(tmp_path), "SIM9P005")
    truth = sim.random_sensor_errors(np.random.default_rng(5))
    assert np.max(np.abs(cal.offset_g - truth.offset_g)) < 0.001
    assert np.max(np.abs(cal.scale - truth.scale)) < 0.001
    assert np.max(np.abs(cal.gyro_bias_dps - truth.gyro_bias_dps)) < 0.05


def test_pty_user_redoes_a_pose_then_quits_and_nothing_is_saved(tmp_path):
    term = _calibrate(tmp_path, "sim://nine-pose?seed=6&speed=5", "bob")  # slow: time to type
    term.expect("Pose 2 captured")
    term.type("r")
    term.expect("discarded; take it again.")
    term.type("q")
    term.expect("Quit: nothing saved.")
    assert term.finish() == 1
    assert not (tmp_path / "bob.yaml").exists()


def test_progress_into_a_log_is_one_line_per_capture_not_a_pile_of_redraws():
    out = io.StringIO()  # not a terminal
    console = Console(stdin=io.StringIO(""), stdout=out)
    for k in range(31):
        console.progress(k / 30, "capturing")
    console.say("done")
    assert out.getvalue() == f"\r  [{'#' * 30}] 100% capturing\ndone\n"


def test_a_pose_other_than_the_one_asked_for_is_kept_and_said(clock, monkeypatch):
    """Asked 'face up', the user laid it face down: 'Pose 1 captured: saw face down' and
    nothing more, as if that were what was asked."""
    planned = sim.nine_pose_ups

    def swapped(**kwargs):
        ups = list(planned(**kwargs))
        ups[0], ups[1] = ups[1], ups[0]  # face down first, then face up
        return ups

    monkeypatch.setattr(sim, "nine_pose_ups", swapped)
    driver = _driver("seed=3&speed=5")
    console, out = _console()
    with driver:
        captures = Wizard(driver, console=console).run()
    assert len(captures) == 9
    text = out.getvalue()
    assert "Pose 1 captured: saw face down" in text and \
        "(asked for face up: kept, as any distinct pose serves the fit)." in text, text
    third = text.split("Pose 3 captured: saw ")[1].split("\n")[0]
    assert "asked for" not in third  # from the third on, what was asked


class _TypingConsole(Console):
    """A user who types each line once the (virtual) clock reaches its time."""

    def __init__(self, clock, typed):
        self.out = io.StringIO()
        super().__init__(stdin=io.StringIO(""), stdout=self.out)
        self.clock, self.typed = clock, list(typed)

    def poll_line(self):
        if self.typed and self.clock.now_s >= self.typed[0][0]:
            return self.typed.pop(0)[1]
        return None


def _sim_s(clock, seconds, speed):
    """The virtual host time at which the simulated board (opened at once) reaches ``seconds``."""
    return clock.now_s + seconds / speed


@pytest.mark.parametrize("typed_at_s, typed", [
    ((25.0,), ("r",)),  # pose 3 redone when the board has gone on to pose 4's place
    ((41.0, 41.5), ("r", "r")),  # poses 5 and 4 redone while pose 6 is being taken
])
def test_a_redo_takes_the_redone_pose_again_not_the_boards_next_one(clock, typed_at_s, typed):
    """Pose 3 redone once the board had moved on: the simulated board went on with its own
    script, so 'Pose 3 captured: saw left edge up ... (asked for right edge up: kept...)',
    every later pose one off, and the fit lost pose 3's orientation."""
    # poses held 6 s, 2 s between them: pose k held from 8 (k - 1) s, captured 4 s in
    driver = _driver("seed=3&speed=5")
    console = _TypingConsole(clock, zip([_sim_s(clock, t, 5) for t in typed_at_s], typed))
    with driver:
        captures = Wizard(driver, console=console).run()
    text = console.out.getvalue()
    assert text.count("discarded; take it again.") == len(typed), text
    assert "asked for" not in text, text
    assert len(captures) == 9
    for capture, pose in zip(captures, PLANNED_POSES):
        assert angle_deg(capture.up, pose.up_body) < 10.0, text
    assert assess(captures).ok


def test_ctrl_d_during_the_poses_leaves_the_save_question_to_the_user():
    """Ctrl-D pressed during the poses ended the console's input for good: r and q were no
    longer read, and after nine poses 'Save this calibration ...? [y/N] Nothing saved.'
    without waiting for an answer."""
    master, slave = pty.openpty()
    with os.fdopen(slave, "rb", buffering=0) as terminal:
        console = Console(stdin=terminal, stdout=io.StringIO())

        def typed(data):
            os.write(master, data)
            assert select.select([terminal], [], [], 10.0)[0]  # guards a hang only

        typed(b"\x04")  # Ctrl-D on an empty line: the terminal reads no bytes
        assert console.poll_line() == ""  # an empty line, which the wizard ignores
        typed(b"q\n")
        assert console.poll_line() == "q"
        typed(b"y\n")
        assert console.ask("Save? [y/N] ") == "y"
        typed(b"\x04")  # Ctrl-D at the question itself: no answer, so no
        assert console.ask("Save? [y/N] ") == ""
    os.close(master)
