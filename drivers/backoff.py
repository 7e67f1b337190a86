"""Reconnect pacing for drivers whose transport can vanish (a serial port, a TCP bridge)."""

from __future__ import annotations

from drivers.base import host_clock_s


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
