"""The driver interface: open / read / close, used as a context manager.

A driver turns a device or file into batches of timestamped samples on the host clock
(``host_clock_s``, the same monotonic clock LSL uses). It never filters or fuses.
Hardware libraries are imported lazily inside ``open`` so that a missing optional
package is a clear ``MissingDependencyError`` and not an import failure at start-up.
"""

from __future__ import annotations

import abc
import time
from dataclasses import dataclass, field
from typing import ClassVar, Optional, Union
from urllib.parse import parse_qs, urlsplit, unquote

from handfuse_app.errors import UsageError
from handfuse_app.samples import ImuStream, KinectStream

Batch = Union[ImuStream, KinectStream]


def host_clock_s() -> float:
    """Seconds on the host's monotonic clock (CLOCK_MONOTONIC, as pylsl.local_clock)."""
    return time.monotonic()


@dataclass(frozen=True)
class DriverUrl:
    """A parsed driver URL such as ``motionnet+serial:///dev/rfcomm0?baud=115200``."""

    text: str
    scheme: str
    netloc: str
    path: str
    query: dict
    #: the query parameters a driver has asked for (``param``): the others are typos
    asked: set = field(default_factory=set, compare=False, repr=False)

    @classmethod
    def parse(cls, text: str) -> "DriverUrl":
        parts = urlsplit(text)
        if not parts.scheme:
            # a bare device path: the URL it stands for ('/dev/ttyS0' was answered with
            # rfcomm0's)
            example = f"motionnet+serial://{text}" if text.startswith("/dev/") else \
                "motionnet+serial:///dev/rfcomm0"
            raise UsageError(f"device URL '{text}' has no scheme (e.g. {example}, "
                             "sim://writing)")
        given = parse_qs(parts.query, keep_blank_values=True)
        twice = next((k for k, v in given.items() if len(v) > 1), None)
        if twice is not None:  # '?baud=115200&baud=9600' took the last without a word
            values = ", ".join(given[twice])
            raise UsageError(f"device URL '{text}': parameter '{twice}' is given "
                             f"{len(given[twice])} times ({values}); give it once")
        query = {k: v[0] for k, v in given.items()}
        return cls(text, parts.scheme.lower(), unquote(parts.netloc), unquote(parts.path), query)

    def param(self, name: str, default, kind=str):
        """A query parameter converted with ``kind``; a bad value is a UsageError."""
        self.asked.add(name)
        if name not in self.query:
            return default
        try:
            return kind(self.query[name])
        except (TypeError, ValueError) as exc:
            raise UsageError(f"device URL '{self.text}': parameter '{name}' has a bad value "
                             f"'{self.query[name]}'") from exc

    def check_no_unknown_params(self) -> None:
        """A UsageError naming a query parameter no driver asked for (``shaep=words``
        would otherwise record the default shape without a word)."""
        unknown = sorted(set(self.query) - self.asked)
        if unknown:
            known = ", ".join(sorted(self.asked)) or "none"
            raise UsageError(f"device URL '{self.text}': unknown parameter '{unknown[0]}' "
                             f"(known: {known})")


@dataclass(frozen=True)
class Event:
    """Something a recording should mark: a reconnect, a gap, a lost stream..."""

    t_s: float
    text: str


@dataclass
class DriverStats:
    """Counters a driver keeps for the status line and the session header."""

    samples: int = 0
    crc_failures: int = 0
    seq_gaps: int = 0
    dropped_frames: int = 0
    bad_lines: int = 0
    reconnects: int = 0
    extra: dict = field(default_factory=dict)


class Driver(abc.ABC):
    """Base class of every driver. Subclasses set ``kind`` to ``"imu"`` or ``"kinect"``."""

    kind: ClassVar[str] = "imu"
    #: URL schemes this class serves (the registry reads this).
    schemes: ClassVar[tuple[str, ...]] = ()

    def __init__(self, url: DriverUrl):
        self.url = url
        self.stats = DriverStats()
        self._events: list[Event] = []

    @abc.abstractmethod
    def open(self) -> None:
        """Connect to the device and start streaming."""

    @abc.abstractmethod
    def read(self, *, timeout_s: float = 0.1) -> Optional[Batch]:
        """New samples since the last call, or None when none arrived within timeout_s.

        Raises ``EOFError`` when a finite source (replay, simulated run) is exhausted.
        """

    @abc.abstractmethod
    def close(self) -> None:
        """Stop streaming and release the device; safe to call twice."""

    @property
    def connected(self) -> Optional[bool]:
        """Whether the link to the device is up (False: lost and being re-established);
        None where the driver cannot tell. The recorder's status line says which."""
        return None

    def pose_asked(self, number: int) -> None:
        """The calibration wizard now asks for its pose ``number`` (1-based): at the start,
        after each capture, again after a refusal, and again for a pose being redone. A real
        board ignores it (its person reads the prompt); a simulated one plays that person."""

    def silence_hint(self) -> str:
        """What to check when the device sent no sample at all, as one clause ("check that
        the board is switched on ..."); "" where the driver has nothing to suggest."""
        return ""

    @property
    def info(self) -> dict:
        """Device description for the session header (serial, rate_hz, units...).

        ``serial`` names an IMU board: profiles file its calibrations under it, and the
        recorder makes it the stream's source_id; ``source_id`` is a stream's own name for
        its sender (LSL's). A driver playing a recording gives the recorded device's."""
        return {"url": self.url.text, "kind": self.kind}

    def mark(self, text: str, t_s: Optional[float] = None) -> None:
        self._events.append(Event(host_clock_s() if t_s is None else t_s, text))

    def drain_events(self) -> list[Event]:
        events, self._events = self._events, []
        return events

    def __enter__(self) -> "Driver":
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()
