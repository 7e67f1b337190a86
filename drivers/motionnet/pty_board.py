"""A MotionNet board behind a pseudo-terminal: the device side of a serial port.

Used by ``simulate --serve`` and by the tests. pyserial opens the slave end like any
port; this object holds the master end, answers ``START`` / ``STOP`` / ``INFO`` and
writes whatever frames it is given while streaming. ``link`` (optional) is a symlink
kept pointing at the current slave, so that ``reopen()`` can make the port vanish and
come back under the same name, as ``/dev/rfcomm0`` does when Bluetooth drops.
"""

from __future__ import annotations

import errno
import os
import threading
import tty
from typing import Optional

from drivers.motionnet import protocol as p


class PtyBoard:
    def __init__(self, *, link: Optional[str] = None, info_frame: Optional[bytes] = None,
                 stream_without_start: bool = False):
        self.link = link
        self.info_frame = info_frame if info_frame is not None else p.encode_info(serial="SIM00001")
        self.stream_without_start = stream_without_start
        self.streaming = stream_without_start
        self.commands: list[str] = []
        self.bytes_dropped = 0  # nobody reading and the pty buffer full
        self._cmd_buf = b""
        # the port may vanish (another thread) while the board reads or writes: without
        # the lock a read could reach the closed master (EBADF) or a number reused since
        self._fd_lock = threading.RLock()
        self.master_fd: Optional[int] = None
        self.slave_fd: Optional[int] = None
        self.slave_path = ""
        self._open_pty()

    @property
    def port(self) -> str:
        """What a driver should open: the link if there is one, else the slave path."""
        return self.link or self.slave_path

    def _open_pty(self) -> None:
        with self._fd_lock:
            self._open_pty_locked()

    def _open_pty_locked(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line editing: bytes pass through untouched
        os.set_blocking(master, False)
        self.master_fd, self.slave_fd = master, slave
        self.slave_path = os.ttyname(slave)
        if self.link:
            tmp = f"{self.link}.tmp{os.getpid()}"
            os.symlink(self.slave_path, tmp)
            os.replace(tmp, self.link)

    def _close_pty(self) -> None:
        with self._fd_lock:
            for fd in (self.master_fd, self.slave_fd):
                if fd is not None:
                    try:
                        os.close(fd)
                    except OSError:
                        pass
            self.master_fd = self.slave_fd = None

    def vanish(self) -> None:
        """The port disappears: the reader gets an I/O error."""
        self._close_pty()
        if self.link:
            try:
                os.unlink(self.link)
            except FileNotFoundError:
                pass
        self.streaming = self.stream_without_start

    def reappear(self) -> None:
        self._open_pty()

    def reopen(self) -> None:
        self.vanish()
        self.reappear()

    def poll_commands(self) -> list[str]:
        """Read and act on host commands; returns the ones seen now."""
        with self._fd_lock:
            return self._poll_commands_locked()

    def _poll_commands_locked(self) -> list[str]:
        if self.master_fd is None:
            return []
        seen = []
        while True:
            try:
                chunk = os.read(self.master_fd, 4096)
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno == errno.EIO:
                    break  # no reader attached right now
                raise
            if not chunk:
                break
            self._cmd_buf += chunk
        *lines, self._cmd_buf = self._cmd_buf.split(b"\n")
        self._cmd_buf = self._cmd_buf[-64:]
        for raw in lines:
            cmd = raw.strip().decode("ascii", "replace").upper()
            seen.append(cmd)
            if cmd == "START":
                self.write(self.info_frame, force=True)
                self.streaming = True
            elif cmd == "STOP":
                self.streaming = False
            elif cmd == "INFO":
                self.write(self.info_frame, force=True)
        self.commands.extend(seen)
        return seen

    def write(self, data: bytes, *, force: bool = False) -> int:
        """Send bytes if streaming (or ``force``); drop what the pty cannot take."""
        with self._fd_lock:
            if self.master_fd is None or not (self.streaming or force):
                return 0
            try:
                n = os.write(self.master_fd, data)
            except BlockingIOError:
                n = 0
            except OSError as exc:
                if exc.errno != errno.EIO:
                    raise
                n = 0
        self.bytes_dropped += len(data) - n
        return n

    def write_all(self, data: bytes, *, timeout_s: float = 5.0) -> int:
        """Send every byte (waiting while the reader catches up); returns bytes sent."""
        import time
        deadline = time.monotonic() + timeout_s
        view = memoryview(data)
        sent = 0
        while view and time.monotonic() < deadline:
            try:
                with self._fd_lock:
                    if self.master_fd is None:
                        break
                    n = os.write(self.master_fd, view)
            except BlockingIOError:
                time.sleep(0.001)
                continue
            sent += n
            view = view[n:]
        return sent

    def close(self) -> None:
        self.vanish()

    def __enter__(self) -> "PtyBoard":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
