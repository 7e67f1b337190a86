"""The terminal side of the calibration: messages, a progress bar, questions, and typed
commands read without blocking (so the wizard keeps reading the sensor meanwhile).

Input is read from the file descriptor directly with our own line buffer: mixing ``select``
with Python's buffered ``readline`` would hide a second line already read into the buffer.
Streams without a descriptor (``io.StringIO`` in tests) are read with ``readline``.
"""

from __future__ import annotations

import os
import select
import sys

_BAR_WIDTH = 30


class Console:
    def __init__(self, *, stdin=None, stdout=None):
        self.stdin = sys.stdin if stdin is None else stdin
        self.stdout = sys.stdout if stdout is None else stdout
        try:
            self._fd = self.stdin.fileno()
        except (AttributeError, OSError, ValueError):
            self._fd = None
        self._pending = b""
        self._eof = False
        self._bar_open = False
        self._bar_filled = -1
        self.last_answer: str | None = None  # what ask() read last ('' for none)

    @property
    def interactive(self) -> bool:
        return self._fd is not None and os.isatty(self._fd)

    def _to_terminal(self) -> bool:
        isatty = getattr(self.stdout, "isatty", None)
        return bool(isatty and isatty())

    def say(self, text: str = "") -> None:
        self._close_bar()
        self.stdout.write(text + "\n")
        self.stdout.flush()

    def progress(self, fraction: float, label: str = "") -> None:
        """A bar redrawn in place (carriage return); finished by the next ``say``. Into a
        log (no terminal) only the full bar is written: redraws would pile up on one line."""
        filled = int(round(max(0.0, min(1.0, fraction)) * _BAR_WIDTH))
        if self._bar_open and filled == self._bar_filled:
            return  # redraw only when the bar grows
        if filled < _BAR_WIDTH and not self._to_terminal():
            return
        self._bar_filled = filled
        bar = "#" * filled + "." * (_BAR_WIDTH - filled)
        self.stdout.write(f"\r  [{bar}] {100 * filled / _BAR_WIDTH:3.0f}% {label}")
        self.stdout.flush()
        self._bar_open = True

    def _close_bar(self) -> None:
        if self._bar_open:
            self.stdout.write("\n")
            self._bar_open = False

    def _take_line(self) -> str | None:
        if b"\n" in self._pending:
            line, self._pending = self._pending.split(b"\n", 1)
            return line.decode("utf-8", "replace").strip()
        if self._eof and self._pending:
            line, self._pending = self._pending, b""
            return line.decode("utf-8", "replace").strip()
        return None

    def _fill(self, timeout_s: float | None) -> None:
        """Read what the descriptor has (waiting at most timeout_s; None waits)."""
        if self._eof:
            return
        ready, _, _ = select.select([self._fd], [], [], timeout_s)
        if ready:
            chunk = os.read(self._fd, 4096)
            if chunk:
                self._pending += chunk
            elif os.isatty(self._fd):
                # Ctrl-D at a terminal ends the line typed so far, not the input: taken as
                # the end, one pressed during the poses answered the save question unasked
                self._pending += b"\n"
            else:
                self._eof = True

    def poll_line(self) -> str | None:
        """A line the user has typed, if any, without waiting."""
        if self._fd is None:
            return None
        line = self._take_line()
        if line is None:
            self._fill(0.0)
            line = self._take_line()
        return line

    def ask(self, prompt: str) -> str:
        """Ask and wait for a line; '' at end of input."""
        self._close_bar()
        self.stdout.write(prompt)
        self.stdout.flush()
        if self._fd is None:
            line = self.stdin.readline().strip()
        else:
            line = self._take_line()
            while line is None and not self._eof:
                self._fill(None)
                line = self._take_line()
        if not self.interactive:  # nobody's terminal echoed the answer
            self.stdout.write(f"{line or ''}\n")
        self.last_answer = line or ""
        return self.last_answer

    def confirm(self, prompt: str, *, assume_yes: bool = False) -> bool:
        if assume_yes:
            self.say(f"{prompt} [y/N] y (--yes)")
            return True
        return self.ask(f"{prompt} [y/N] ").lower() in ("y", "yes")
