"""``motionnet+serial://PORT?baud=115200``: a MotionNet board on a serial port (pyserial).

Bluetooth SPP (``/dev/rfcomm0``) or USB serial. The port is opened exclusively (pyserial's
``exclusive``, an advisory lock): a second ``record`` on it is refused rather than
sharing the board's bytes with the first and stopping the board under it. The port may
vanish (Bluetooth drops, a cable is pulled): ``read`` then returns None while it reopens
the port with back-off, and marks the outage as an event so the session shows the gap.
URL parameters: ``baud`` (115200), ``reconnect`` (1; 0 makes a lost port a DriverError),
``open_timeout_s`` (2: how long ``open`` waits for the first INFO frame; 0 skips waiting).
"""

from __future__ import annotations

import errno
import os
import stat
from typing import Optional

from drivers.base import DriverUrl
from drivers.motionnet.link import LinkLost, MotionNetLink
from handfuse_app.errors import DeviceNotFoundError, DriverError, MissingDependencyError, UsageError


class MotionNetSerialDriver(MotionNetLink):
    schemes = ("motionnet+serial",)

    def __init__(self, url: DriverUrl):
        super().__init__(url)
        self.port = url.path or url.netloc
        if not self.port:
            raise UsageError(f"device URL '{url.text}' names no serial port "
                             "(e.g. motionnet+serial:///dev/rfcomm0)")
        self.baud = url.param("baud", 115200, int)
        if self.baud <= 0:  # -5 was "cannot open serial port", exit 1; 0 hangs a port up
            raise UsageError(f"device URL '{url.text}': baud must be > 0, got {self.baud}")
        self._serial = None
        self._serial_mod = None

    def describe(self) -> str:
        return f"serial port {self.port}"

    def transport_info(self) -> dict:
        return {"transport": "serial", "port": self.port, "baud": self.baud}

    def _silent_link_hint(self) -> str:
        return (f"check that the board is switched on, paired or plugged in as {self.port}, "
                f"and sending at {self.baud} baud (?baud= sets the rate)")

    def _garbled_link_hint(self) -> str:
        # bytes at the wrong rate decode as noise: the likeliest cause by far
        return (f"check the baud rate ({self.baud} here, ?baud= sets it; the board's is "
                "115200 unless it was changed)")

    def _connect(self) -> None:
        if self._serial_mod is None:
            try:
                import serial
            except ImportError as exc:
                raise MissingDependencyError("pyserial", "motionnet+serial://") from exc
            self._serial_mod = serial
        serial = self._serial_mod
        try:
            # exclusive: a second reader would split the board's bytes with this one, and
            # its STOP on closing would stop the board under this recording
            port = serial.Serial(self.port, baudrate=self.baud, timeout=0, write_timeout=0.5,
                                 exclusive=True)
            port.reset_input_buffer()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise self._open_error(exc) from exc
        self._serial = port

    def _open_error(self, exc: Exception) -> DriverError:
        """The one-line error for a port pyserial could not open: a path that is no port
        at all is the URL's fault (exit 2), a busy or failing port the device's (exit 1)."""
        if getattr(exc, "errno", None) in _BUSY_ERRNOS:
            return DriverError(f"cannot open serial port {self.port}: it is in use by another "
                               "program (another 'handfuse-capture record' or 'calibrate'?); "
                               "stop that one, or name another port")
        if getattr(exc, "errno", None) == errno.EACCES:
            # pyserial's text repeated the port twice around "[Errno 13] Permission denied"
            # and said nothing of the usual cause: a user outside the port's group
            group = _owning_group(self.port)
            return DriverError(f"cannot open serial port {self.port}: permission denied "
                               f"(is your user in the group '{group}' that owns it? sudo "
                               f"usermod -aG {group} $USER adds it; log in again after)")
        not_a_port = _not_a_port(self.port)
        if not_a_port is not None:
            return DeviceNotFoundError(f"{self.port}: {not_a_port} ('handfuse-capture "
                                       "devices' lists the ones here)")
        return DriverError(f"cannot open serial port {self.port}: "
                           f"{getattr(exc, 'strerror', None) or exc}")

    def _read_bytes(self, timeout_s: float) -> bytes:
        serial = self._serial_mod
        port = self._serial
        try:
            if port.timeout != timeout_s:  # pyserial reconfigures the port on every set
                port.timeout = timeout_s
            data = port.read(max(1, port.in_waiting))
            if data:
                more = port.in_waiting
                if more:
                    data += port.read(more)
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(str(exc)) from exc
        return data

    def _send(self, line: bytes) -> None:
        try:
            self._serial.write(line)
            self._serial.flush()
        except (self._serial_mod.SerialException, OSError) as exc:
            raise LinkLost(str(exc)) from exc

    def _disconnect(self) -> None:
        port, self._serial = self._serial, None
        if port is not None:
            try:
                port.close()
            except Exception:  # noqa: BLE001 - the port is gone already
                pass


# the port is held by another program: the lock pyserial's ``exclusive`` takes is held
# (EWOULDBLOCK), or a driver that allows one opener at a time refused the open (EBUSY)
_BUSY_ERRNOS = {errno.EAGAIN, errno.EWOULDBLOCK, errno.EBUSY}

# what a path is when it cannot be a serial port; pyserial opened a regular file and then
# failed on its settings ("Inappropriate ioctl for device"), as the port's fault (exit 1)
_NOT_A_PORT = {stat.S_IFREG: "is a regular file", stat.S_IFDIR: "is a directory",
               stat.S_IFIFO: "is a named pipe", stat.S_IFSOCK: "is a socket",
               stat.S_IFCHR: "is a character device that is not a terminal"}


def _owning_group(port: str) -> str:
    """The name of the group that owns the port ('dialout' on most Linux systems)."""
    try:
        import grp
        return grp.getgrgid(os.stat(port).st_gid).gr_name
    except (ImportError, KeyError, OSError):
        return "dialout"


def _not_a_port(port: str) -> Optional[str]:
    """Why the path a URL names is no serial port at all ("no such serial port", "is a
    regular file, not a serial port"), or None: a device node that failed to open (busy,
    no permission), or a name that is no path (COM3 on Windows)."""
    try:
        mode = os.stat(port).st_mode
    except FileNotFoundError:
        if not (port.startswith("/") or os.name == "posix"):
            return None  # COM3 is a name, not a path, where it is a port
        # motionnet+serial://ttyUSB0 (two slashes) names ttyUSB0 in the working directory:
        # pyserial's "could not open port ttyUSB0: [Errno 2] ..." said nothing of /dev
        under_dev = os.path.join("/dev", port)
        if not port.startswith("/") and os.path.exists(under_dev):
            return f"no such serial port; motionnet+serial://{under_dev} names {under_dev}"
        return "no such serial port"
    except OSError:
        return None
    kind = stat.S_IFMT(mode)
    if kind == stat.S_IFCHR and _is_terminal(port) is not False:
        return None  # a terminal (a serial port) that failed, or one that cannot be asked
    what = _NOT_A_PORT.get(kind)
    return None if what is None else f"{what}, not a serial port"


def _is_terminal(path: str) -> Optional[bool]:
    """Whether the character device at ``path`` is a terminal (every serial port is one;
    /dev/null is not), or None when it cannot be opened to ask. Called only after pyserial
    has opened it and failed, so opening it once more changes nothing."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError:
        return None
    try:
        return os.isatty(fd)
    finally:
        os.close(fd)
