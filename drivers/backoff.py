"""Reconnect pacing for drivers whose transport can vanish (a serial port, a TCP bridge)."""

from __future__ import annotations

import time
from typing import Callable

from drivers.base import host_clock_s
from handfuse_app.errors import DriverError


class Backoff:
    """Exponential back-off: ``due()`` says when to try again, ``failed()`` doubles the wait."""

    def __init__(self, *, initial_s: float = 0.05, max_s: float = 2.0):
        self.initial_s = initial_s
        self.max_s = max_s
        self.wait_s = initial_s
        self.next_try_s = 0.0
        self.attempts = 0

    def due(self, now_s: float | None = None) -> bool:
        return (host_clock_s() if now_s is None else now_s) >= self.next_try_s

    def seconds_until_due(self) -> float:
        return max(0.0, self.next_try_s - host_clock_s())

    def failed(self) -> None:
        self.attempts += 1
        self.next_try_s = host_clock_s() + self.wait_s
        self.wait_s = min(self.wait_s * 2.0, self.max_s)

    def succeeded(self) -> None:
        self.wait_s = self.initial_s
        self.next_try_s = 0.0
        self.attempts = 0

    def lost(self) -> None:
        """The transport just went away: first retry after the initial wait."""
        self.succeeded()
        self.failed()

    def attempt(self, connect: Callable[[], None], *, timeout_s: float) -> bool:
        """Wait (at most ``timeout_s``) until a retry is due, then call ``connect``.

        True when it connected; a DriverError from ``connect`` lengthens the wait."""
        wait_s = self.seconds_until_due()
        if wait_s > timeout_s:
            time.sleep(timeout_s)
            return False
        time.sleep(wait_s)
        try:
            connect()
        except DriverError:
            self.failed()
            return False
        self.succeeded()
        return True
