"""The record loop: drivers -> session file, with markers, a status line and a live view.

One thread polls the IMU driver (blocking briefly, it sets the pace) and then each Kinect
driver (non-blocking), appends their batches to the ``SessionWriter``, turns driver
events (reconnects, lost streams) into markers, and lets the writer flush / fsync on its
schedule. Ctrl-C / SIGTERM / SIGHUP end the loop; the file is then closed with footers.
"""

from __future__ import annotations

import os
import select
import signal
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Optional, TextIO

import numpy as np

from drivers.base import Driver, host_clock_s
from drivers.motionnet.decoder import concat_imu
from handfuse_app.samples import INFERRED, ImuStream, KinectStream
from handfuse_app.errors import HandfuseError, one_line
from handfuse_app.session_xdf import (IMU_CHANNELS, MOCAP_CHANNELS, SessionWriteError,
                                      SessionWriter)

# The loop reads its devices at most this often. Reading whenever a byte arrives (a
# 200 Hz board) costs several times more per second in per-read overhead, and the OS
# buffers hold far more than this; samples carry their own time stamps.
_POLL_PERIOD_S = 0.1
# A device silent this long reads as lost in the status line (and the position, which
# the IMU drives, as old): the drivers reconnect on their own, so the recording goes on.
_STALE_AFTER_S = 1.0
# Kinect frames stamped this little before the recording began came from a buffer
_EARLY_FRAMES_S = 60.0
# A stretch this long between IMU samples is a gap in the summary, not data: a hundred of a
# 200-Hz board's sample periods, and below the second after which the status line calls a
# device lost, so a drop too short to show there is not counted as samples either.
_IMU_GAP_S = 0.5
# The live fuser gets what arrived this often.
_LIVE_PUSH_PERIOD_S = 0.2
# The live page is redrawn once a second, or less often once drawing it (from the whole
# session so far) costs more than this share of the time between redraws: an hour's page
# must not take the recorder's CPU.
_PAGE_PERIOD_S = 1.0
_PAGE_MAX_CPU_SHARE = 0.05


@dataclass
class RecordSummary:
    path: str
    elapsed_s: float  # from the start marker to the stop marker (host time)
    imu_samples: int
    kinect_samples: list
    markers: int
    stop_reason: str
    stats: dict = field(default_factory=dict)
    imu_span_s: float = 0.0  # first to last IMU sample stored (a device lost early: short)
    stored_span_s: float = 0.0  # first to last sample of any device: what the file holds
    #: the longest the loop went without reading its devices (one poll), and the part of
    #: it the live fusion took: a late stop is explained by it
    longest_poll_s: float = 0.0
    longest_poll_live_s: float = 0.0
    #: the stretches within imu_span_s without IMU samples (a device lost and back), in
    #: the order they came
    imu_gaps_s: tuple = ()
    #: how long before the stop each device last sent (None: never sent), IMU first: a
    #: device lost and not back by the stop
    silent_at_end_s: tuple = ()

    @property
    def imu_covered_s(self) -> float:
        """The seconds of imu_span_s that samples cover: the gaps are not data."""
        return max(0.0, self.imu_span_s - sum(self.imu_gaps_s))

    def late_stop(self, asked_s: Optional[float]) -> Optional[str]:
        """Why the duration was reached well past asked_s ("0.75 s in: ..."), or None: the
        loop checks the clock between polls, so one poll held up delays the stop by as
        much (the live fusion's first batch loads its compiled kernels)."""
        if asked_s is None or self.stop_reason != "duration reached" or \
                self.elapsed_s - asked_s <= 2 * _POLL_PERIOD_S:
            return None
        what = ("the live fusion" if self.longest_poll_live_s > self.longest_poll_s / 2
                else "reading the devices and writing the file")
        return (f"{self.elapsed_s:.2f} s in: {what} held the loop up for "
                f"{self.longest_poll_s:.2f} s")


class _Rate:
    """Samples per second over the last few seconds of host time."""

    def __init__(self, window_s: float = 2.0):
        self.window_s = window_s
        self._hist: deque = deque()

    def add(self, now_s: float, n: int) -> None:
        self._hist.append((now_s, n))
        while self._hist and now_s - self._hist[0][0] > self.window_s:
            self._hist.popleft()

    def rate_hz(self, now_s: float, start_s: float) -> Optional[float]:
        """What arrived within the window before now_s: a device that went quiet reads 0,
        not the rate it had when it last sent something. None in the first 0.2 s, too soon
        to tell (the first status line read "Kinect 0.0 Hz").

        Counted between the window's first and last reads, the first read's samples left
        out (they arrived before it): a window holding 19 or 20 reads of a 200-Hz board
        read 10 times a second swung 190-200 Hz. Silence past a read's usual gap counts."""
        span = min(self.window_s, now_s - start_s)
        if span <= 0.2:
            return None
        recent = [(t, n) for t, n in self._hist if now_s - t <= self.window_s]
        if len(recent) < 2 or recent[-1][0] - recent[0][0] <= 0.2:
            return sum(n for _, n in recent) / span
        first_s, last_s = recent[0][0], recent[-1][0]
        quiet_s = max(0.0, now_s - last_s - 2 * _POLL_PERIOD_S)
        return sum(n for _, n in recent[1:]) / (last_s - first_s + quiet_s)


class StatusLine:
    """One status line: rewritten in place on a terminal, else printed every few seconds."""

    def __init__(self, out: Optional[TextIO] = None, *, interval_s: float = 0.5,
                 plain_interval_s: float = 5.0):
        self.out = out if out is not None else sys.stderr
        self.tty = hasattr(self.out, "isatty") and self.out.isatty()
        self.interval_s = interval_s if self.tty else plain_interval_s
        self._last_s = -1e9
        self.last_text = ""
        self.lost = False  # the terminal went away (an SSH session dropped)

    def due(self, now_s: float) -> bool:
        return now_s - self._last_s >= self.interval_s

    def show(self, now_s: float, text: str, *, force: bool = False) -> None:
        self.last_text = text
        if not force and not self.due(now_s):
            return
        self._last_s = now_s
        self.emit("\r\x1b[2K" + text if self.tty else text + "\n")

    def message(self, text: str) -> None:
        self.emit(("\r\x1b[2K" if self.tty else "") + text + "\n")

    def emit(self, text: str) -> None:
        """Write and flush; once the terminal is gone (EIO, a closed pipe) the recording
        goes on without a status line rather than ending on the error."""
        if self.lost:
            return
        try:
            self.out.write(text)
            self.out.flush()
        except (OSError, ValueError):
            self.lost = True


class _LiveView:
    """The causal fused position (pipelines.live) and the optional live page PNG."""

    def __init__(self, *, calibration, live_page: Optional[str], status: StatusLine,
                 enabled: bool = True):
        self.fuser = None
        self.live_page = live_page
        self.status = status
        self._last_page_s = -1e9
        self._page_period_s = _PAGE_PERIOD_S
        self.pages_written = 0
        # why drawing the page stopped (None: it has not), for the recording's last word
        self.page_failure: Optional[str] = None
        self._imu: list = []
        self._kinect: list = []
        self._last_push_s = -1e9
        if not enabled:
            return
        try:
            from pipelines.live import LiveFuser
        except ImportError:
            if live_page:
                status.message("live view unavailable (pipelines.live not installed); "
                               "recording without it")
            return
        try:
            self.fuser = (LiveFuser(pipeline="live", calibration=calibration)
                          if calibration is not None else LiveFuser(pipeline="live"))
        except Exception as exc:  # noqa: BLE001 - the live view must never stop a recording
            status.message(f"live view disabled: {exc}")

    def push(self, batch) -> None:
        """Queue a batch; the fuser gets them five times a second (fewer, larger calls;
        the live page is drawn once a second)."""
        if self.fuser is None:
            return
        (self._imu if isinstance(batch, ImuStream) else self._kinect).append(batch)

    def flush(self, now_s: float) -> None:
        if self.fuser is None or now_s - self._last_push_s < _LIVE_PUSH_PERIOD_S:
            return
        self._last_push_s = now_s
        imu, self._imu = self._imu, []
        kinect, self._kinect = self._kinect, []
        try:
            for k in kinect:  # the Kinect first: the fuser commits up to what it has seen
                self.fuser.push_kinect(k)
            if imu:
                self.fuser.push_imu(concat_imu(imu))
        except Exception as exc:  # noqa: BLE001
            self.status.message(f"live view disabled: {exc}")
            self.fuser = None

    def position(self):
        if self.fuser is None:
            return None
        try:
            return self.fuser.latest()
        except Exception:  # noqa: BLE001
            return None

    def maybe_render(self, now_s: float, *, force: bool = False) -> None:
        if (self.fuser is None or not self.live_page or self.page_failure is not None
                or (now_s - self._last_page_s < self._page_period_s and not force)):
            return
        self._last_page_s = now_s
        started_s = time.thread_time()
        try:
            from handfuse_app import strokes
            from handfuse_app.render import PageSpec, write_png
            from pipelines.live_page import drawable

            page = self.fuser.page()
            if not drawable(page):
                return  # (hardly) any Kinect position has reached the fuser yet
            drawn = strokes.extract(page)
            if len(drawn):
                write_png(self.live_page, drawn.points_m, PageSpec(fit=True),
                          t_s_per_stroke=drawn.t_s)
                self.pages_written += 1
            cost_s = time.thread_time() - started_s
            self._page_period_s = max(_PAGE_PERIOD_S, cost_s / _PAGE_MAX_CPU_SHARE)
        except Exception as exc:  # noqa: BLE001
            self.page_failure = _page_failure(exc)
            self.status.message(f"--live-page disabled: {exc}")


def _page_failure(exc: Exception) -> str:
    """Why the live page stopped being drawn, in words for the recording's last lines: a
    file that could not be written (write_png's error carries the OSError), or another
    failure as it was said."""
    cause = exc if isinstance(exc, OSError) else exc.__cause__
    if isinstance(cause, OSError):
        return f"writing it failed: {cause.strerror or cause}"
    return f"drawing it failed: {exc}"


class Recorder:
    """Record one IMU and any number of Kinect drivers (already open) into ``writer``."""

    def __init__(self, *, imu: Driver, kinects: list, writer: SessionWriter,
                 duration_s: Optional[float] = None, status: Optional[StatusLine] = None,
                 calibration=None, profile_desc: Optional[dict] = None,
                 live_page: Optional[str] = None, notes: tuple = (),
                 notes_stream: Optional[TextIO] = None, live: bool = True):
        self.imu = imu
        self.kinects = list(kinects)
        self.writer = writer
        self.duration_s = duration_s
        self.status = status or StatusLine()
        self.notes = notes
        self.notes_stream = notes_stream
        self._stop_reason: Optional[str] = None
        imu_info = imu.info
        imu_desc = {"device": imu_info, "recorder": {"clock": "host monotonic (s)"}}
        if profile_desc is not None:
            imu_desc["handfuse_profile"] = profile_desc
        self.imu_id = writer.add_stream(
            name=str(imu_info.get("device", "IMU")), type="IMU", channels=IMU_CHANNELS,
            rate_hz=float(imu_info.get("rate_hz", 200) or 200), desc=imu_desc,
            source_id=str(imu_info.get("serial") or imu_info.get("url")))
        self.kinect_ids = []
        for i, k in enumerate(self.kinects):
            info = k.info
            self.kinect_ids.append(writer.add_stream(
                name=str(info.get("name", kinect_name(i))), type="Mocap",
                channels=MOCAP_CHANNELS, rate_hz=float(info.get("rate_hz", 30) or 30),
                desc={"device": info, "joint": str(info.get("joint", "WristRight"))},
                # the camera's own id where it names one (LSL, a replay), as the IMU's serial
                source_id=str(info.get("source_id") or info.get("url"))))
        self.marker_id = writer.add_stream(name="handfuse markers", type="Markers",
                                           channels=[("marker", "")], rate_hz=0,
                                           fmt="string")
        self.live = _LiveView(calibration=calibration, live_page=live_page, status=self.status,
                              enabled=live)
        self.imu_rate = _Rate()
        self.kinect_rates = [_Rate() for _ in self.kinects]
        self.imu_samples = 0
        self._imu_span_s = None  # (first, last) IMU sample time
        self._imu_gaps_s: list = []  # see RecordSummary.imu_gaps_s
        self._stored_span_s = None  # (first, last) sample time of any device
        self._longest_poll = (0.0, 0.0)  # (seconds, of which the live view's)
        self.kinect_samples = [0] * len(self.kinects)
        # host time of each device's last batch (None: none yet), for the status line
        self._imu_last_data_s: Optional[float] = None
        self._imu_garbage_at_data = 0  # the driver's unframed bytes at that batch
        self._kinect_last_data_s: list = [None] * len(self.kinects)
        self.kinect_tracked = [0] * len(self.kinects)
        self.markers = 0
        self.marker_log: list[str] = []
        self._ended: set = set()  # Kinect drivers whose finite source is exhausted

    # -- helpers ---------------------------------------------------------------------
    def mark(self, text: str, t_s: Optional[float] = None) -> None:
        self.writer.append(self.marker_id, [host_clock_s() if t_s is None else t_s], [text])
        self.markers += 1
        self.marker_log.append(text)

    def stop(self, reason: str) -> None:
        self._stop_reason = reason

    def _write_imu(self, batch: ImuStream) -> None:
        n = len(batch)
        mag = batch.mag if batch.mag is not None else np.full((n, 3), np.nan)
        seq = batch.seq if batch.seq is not None else np.full(n, -1)
        self.writer.append(self.imu_id, batch.t_s,
                           np.column_stack([batch.acc_g, batch.gyro_dps, mag, seq]))
        self.imu_samples += n
        if n:
            before = [] if self._imu_span_s is None else [self._imu_span_s[1]]
            steps_s = np.diff(np.concatenate([before, batch.t_s]))
            self._imu_gaps_s += steps_s[steps_s > _IMU_GAP_S].tolist()
        self._imu_span_s = _extend_span(self._imu_span_s, batch.t_s)
        self._stored_span_s = _extend_span(self._stored_span_s, batch.t_s)

    def _write_kinect(self, i: int, batch: KinectStream) -> None:
        self.writer.append(self.kinect_ids[i], batch.t_s,
                           np.column_stack([batch.pos_m, batch.state]))
        self.kinect_samples[i] += len(batch)
        self.kinect_tracked[i] += int(np.count_nonzero(batch.state >= INFERRED))
        self._stored_span_s = _extend_span(self._stored_span_s, batch.t_s)

    def _drain_events(self, driver: Driver, label: str) -> None:
        for event in driver.drain_events():
            self.mark(f"{label}: {event.text}", event.t_s)
            if "reconnect" in event.text or "lost" in event.text or "resumed" in event.text:
                self.status.message(f"{label}: {event.text}")

    def _read_notes(self) -> None:
        stream = self.notes_stream
        if stream is None:
            return
        try:
            ready, _, _ = select.select([stream], [], [], 0)
        except (OSError, ValueError):
            self.notes_stream = None
            return
        if ready:
            line = stream.readline()
            if not line:
                self.notes_stream = None  # EOF: no more notes
            elif line.strip():
                self.mark(f"note: {line.strip()}")

    def status_text(self, now_s: float, start_s: float) -> str:
        elapsed = now_s - start_s
        s = self.imu.stats
        imu_silent_s = now_s - (self._imu_last_data_s or start_s)
        imu_connected = getattr(self.imu, "connected", None)
        # bytes kept coming that made no frame (a serial line at another rate): not silence
        unframed = int(s.extra.get("garbage_bytes", 0)) > self._imu_garbage_at_data
        imu_receiving = _receiving(self.imu_rate, imu_silent_s, now_s, start_s, width=5,
                                   connected=imu_connected, unframed=unframed)
        parts = [f"{int(elapsed // 60):02d}:{elapsed % 60:04.1f}",
                 f"IMU {imu_receiving} dropped {s.dropped_frames} crc {s.crc_failures}"]
        for i, k in enumerate(self.kinects):
            samples = self.kinect_samples[i]
            silent_s = now_s - (self._kinect_last_data_s[i] or start_s)
            connected = getattr(k, "connected", None)
            # no frame yet: "tracked 0%" read as a wrist the camera does not see; a link
            # that dropped: the share it had read as the camera's view now
            known = samples and (i in self._ended or not _link_down(silent_s, connected))
            tracked = f"{100 * self.kinect_tracked[i] / samples:3.0f}%" if known else " --"
            receiving = ("source ended" if i in self._ended else _receiving(
                self.kinect_rates[i], silent_s, now_s, start_s, width=4, connected=connected))
            parts.append(f"{kinect_name(i)} {receiving} tracked {tracked}")
        battery = s.extra.get("battery_mv")
        # the board's last reading, not its battery now, while its link is down
        fresh = battery and not _link_down(imu_silent_s, imu_connected)
        parts.append(f"battery {battery / 1000:.2f} V" if fresh else "battery --")
        pos = self.live.position()
        if pos is not None and np.all(np.isfinite(pos[1])):
            _, p = pos
            xyz = "(" + ", ".join(f"{v:+.3f}" for v in np.asarray(p)[:3]) + ") m"
            # the IMU drives the live position: without it the last one stands still
            parts.append(f"pos {xyz}" if imu_silent_s < _STALE_AFTER_S
                         else f"last pos {xyz}, {imu_silent_s:.1f} s ago")
        return " | ".join(parts)

    # -- the loop --------------------------------------------------------------------
    def run(self) -> RecordSummary:
        start_s = host_clock_s()
        self.mark("start", start_s)
        for note in self.notes:
            self.mark(f"note: {note}", start_s)
        previous = install_stop_signals(lambda reason, _: self.stop(reason))
        try:
            return self._record(start_s)
        finally:
            # only once the footers are written: a second hang-up while closing (a shell
            # passes its own on) only says stop again
            restore_stop_signals(previous)

    def _record(self, start_s: float) -> RecordSummary:
        failure: Optional[HandfuseError] = None
        try:
            while self._stop_reason is None:
                now = host_clock_s()
                if self.duration_s is not None and now - start_s >= self.duration_s:
                    self.stop("duration reached")
                    break
                self._poll_once(now, start_s)
                rest_s = _POLL_PERIOD_S - (host_clock_s() - now)
                if rest_s > 0 and self._stop_reason is None:
                    time.sleep(rest_s)
        except KeyboardInterrupt:
            self.stop("interrupted (Ctrl-C)")
        except SessionWriteError:
            raise  # the file cannot take a footer; what is on disk stays for 'repair'
        except HandfuseError as exc:
            # a device failed for good: close the session properly, then report it
            failure = exc
            self.stop(f"error: {one_line(exc)}")
        end_s = host_clock_s()
        if failure is None:
            self._last_read(end_s)
        self.mark(f"stop: {self._stop_reason}", end_s)
        try:
            self.live.flush(end_s + 1.0)
            self.live.maybe_render(end_s, force=True)
        except KeyboardInterrupt:
            # a second Ctrl-C while the last page was drawn (a second or so, from the whole
            # session) left the file without its footers: it now gives up only the page
            if self.live.live_page:
                self.live.page_failure = "a second Ctrl-C stopped its last redraw"
            self.status.message("interrupted again: closing the session file without the "
                                "live view's last update")
        self.status.show(end_s, self.status_text(end_s, start_s), force=True)
        if self.status.tty:
            self.status.emit("\n")
        self._finish()
        if failure is not None:
            raise failure
        # when each last sent (read times: host clock, whatever a driver stamps); a finite
        # source that ended (a replay) was not lost
        imu_ended = self._stop_reason == "the IMU source ended"
        last = [end_s if imu_ended else self._imu_last_data_s,
                *(end_s if i in self._ended else t
                  for i, t in enumerate(self._kinect_last_data_s))]
        silent = tuple(None if t is None else max(0.0, end_s - t) for t in last)
        return RecordSummary(self.writer.path, end_s - start_s, self.imu_samples,
                             list(self.kinect_samples), self.markers, self._stop_reason,
                             self._stats(), _span_length_s(self._imu_span_s),
                             _span_length_s(self._stored_span_s), *self._longest_poll,
                             tuple(self._imu_gaps_s), silent)

    def _last_read(self, end_s: float) -> None:
        """What the devices delivered after the loop's last read but before the stop (up to
        a poll period of samples, which closing the drivers would drop): read once more
        without waiting, and keep the samples stamped up to the stop."""
        drivers = [(self.imu, self._write_imu, True)] + [
            (k, lambda batch, i=i: self._write_kinect(i, batch), i == 0)
            for i, k in enumerate(self.kinects) if i not in self._ended]
        for driver, write, fused in drivers:
            try:
                batch = driver.read(timeout_s=0.0)
            except (EOFError, HandfuseError):
                continue  # the source ended or failed: the loop has what it sent
            if batch is not None and len(batch):
                batch = batch.slice(batch.t_s <= end_s)
                if len(batch):
                    write(batch)
                    if fused:  # the final live page has them too
                        self.live.push(batch)

    def _poll_once(self, now: float, start_s: float) -> None:
        try:
            batch = self.imu.read(timeout_s=0.02)
        except EOFError:
            self.stop("the IMU source ended")
            return
        t_read = host_clock_s()
        if batch is not None and len(batch):
            self._write_imu(batch)
            self.imu_rate.add(t_read, len(batch))
            self._imu_last_data_s = t_read
            self._imu_garbage_at_data = int(self.imu.stats.extra.get("garbage_bytes", 0))
            self.live.push(batch)
        self._drain_events(self.imu, "imu")
        for i, k in enumerate(self.kinects):
            if i in self._ended:
                continue
            try:
                kb = k.read(timeout_s=0.0)
            except EOFError:
                self._ended.add(i)
                self.mark(f"{kinect_name(i).lower()}: the source ended")
                continue
            if kb is not None and len(kb):
                # an LSL inlet hands over the frames its outlet sent before it was opened
                # (0.6 s of them: 'recorded 3.6 s' for --duration 3): not this recording's.
                # Only those stamped on the host clock just before: a driver on a clock of
                # its own (stamps from 0) is not cut
                early = (kb.t_s < start_s) & (kb.t_s > start_s - _EARLY_FRAMES_S)
                kb = kb.slice(~early)
            if kb is not None and len(kb):
                self._write_kinect(i, kb)
                self.kinect_rates[i].add(t_read, len(kb))
                self._kinect_last_data_s[i] = t_read
                if i == 0:  # the fuser follows one Kinect: the first
                    self.live.push(kb)
            self._drain_events(k, kinect_name(i).lower())
        self._read_notes()
        self.writer.poll()
        live_from_s = host_clock_s()
        self.live.flush(t_read)
        self.live.maybe_render(t_read)
        done_s = host_clock_s()
        if done_s - now > self._longest_poll[0]:
            self._longest_poll = (done_s - now, done_s - live_from_s)
        if self.status.due(t_read):
            self.status.show(t_read, self.status_text(t_read, start_s))

    def _stats(self) -> dict:
        out = {"imu": _stats_dict(self.imu)}
        for i, k in enumerate(self.kinects):
            out[f"kinect{i + 1}"] = _stats_dict(k)
        return out

    def _finish(self) -> None:
        w = self.writer
        w.set_footer_info(self.imu_id, {"driver_stats": _stats_dict(self.imu)})
        w.add_clock_mapping(self.imu_id, getattr(self.imu, "clock_offsets", []))
        for sid, k in zip(self.kinect_ids, self.kinects):
            w.set_footer_info(sid, {"driver_stats": _stats_dict(k)})
            w.add_clock_mapping(sid, getattr(k, "clock_offsets", []))
        w.close()


def kinect_name(i: int) -> str:
    """The i-th Kinect (from 0) as the status line, the markers and the summary name it:
    'Kinect', 'Kinect2', ..."""
    return "Kinect" if i == 0 else f"Kinect{i + 1}"


def _link_down(silent_s: float, connected: Optional[bool]) -> bool:
    """A device's link is lost (its driver says so), or it has been silent long enough to
    read as lost (a driver that cannot tell)."""
    return connected is False or silent_s >= _STALE_AFTER_S


def _receiving(rate: _Rate, silent_s: float, now_s: float, start_s: float, *,
               width: int, connected: Optional[bool] = None, unframed: bool = False) -> str:
    """'200.0 Hz', or how long a device has been silent, and whether its driver is
    reconnecting or still connected to a source that sends nothing (connected: the
    driver's own word; None for a driver that cannot tell), or only bytes that made no
    frame (unframed)."""
    if silent_s >= _STALE_AFTER_S:
        why = {False: " (reconnecting)", True: " (connected, nothing sent)"}.get(connected, "")
        if unframed and connected is not False:
            why = " (bytes come, but no frame: check the baud rate)"
        return f"no data for {silent_s:.1f} s{why}"
    hz = rate.rate_hz(now_s, start_s)
    return f"{'--' if hz is None else format(hz, '.1f'):>{width}} Hz"


def _extend_span(span: Optional[tuple], t_s: np.ndarray) -> Optional[tuple]:
    """(first, last) sample time, extended by a batch's times."""
    if not len(t_s):
        return span
    if span is None:
        return float(t_s[0]), float(t_s[-1])
    return min(span[0], float(t_s[0])), max(span[1], float(t_s[-1]))


def _span_length_s(span: Optional[tuple]) -> float:
    return span[1] - span[0] if span else 0.0


def _stats_dict(driver: Driver) -> dict:
    s = driver.stats
    out = {"samples": s.samples, "crc_failures": s.crc_failures, "seq_gaps": s.seq_gaps,
           "dropped_frames": s.dropped_frames, "bad_lines": s.bad_lines,
           "reconnects": s.reconnects}
    out.update({k: str(v) for k, v in s.extra.items()})
    return out


def install_stop_signals(on_stop: Callable[..., None]) -> dict:
    """Ctrl-C (SIGINT), SIGTERM, and SIGHUP (the terminal closed, an SSH session dropped),
    call on_stop with what happened and the signal's number: the recorder ends its loop,
    and the session is closed with its footers (a second Ctrl-C raises KeyboardInterrupt).
    A SIGHUP that is ignored (nohup) stays ignored: the recording is meant to outlive the
    terminal. Returns the handlers replaced."""
    reasons = {signal.SIGTERM: "terminated (SIGTERM)"}
    hangup = getattr(signal, "SIGHUP", None)  # not on Windows
    if hangup is not None and signal.getsignal(hangup) == signal.SIG_DFL:
        reasons[hangup] = "hung up (SIGHUP: the terminal closed)"
    previous = {}
    pressed = []

    def ctrl_c(number, _):
        # the first Ctrl-C ends the loop between two polls, as SIGTERM does: raised as
        # KeyboardInterrupt it could land inside the live fusion's update and leave its
        # arrays unequal (the final live page then failed: 'could not broadcast ...');
        # a second one interrupts at once (a poll that hangs)
        pressed.append(number)
        if len(pressed) > 1:
            raise KeyboardInterrupt
        on_stop("interrupted (Ctrl-C)", number)

    try:
        for signum, reason in reasons.items():
            previous[signum] = signal.signal(
                signum, lambda number, _, reason=reason: on_stop(reason, number))
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            previous[signal.SIGINT] = signal.signal(signal.SIGINT, ctrl_c)
    except ValueError:  # not the main thread
        pass
    return previous


def restore_stop_signals(previous: dict) -> None:
    for signum, handler in previous.items():
        signal.signal(signum, handler)


def stdin_for_notes() -> Optional[TextIO]:
    """stdin, when it can carry notes (a terminal or a pipe; not /dev/null)."""
    try:
        if sys.stdin is None or sys.stdin.closed:
            return None
        mode = os.fstat(sys.stdin.fileno()).st_mode
    except (OSError, ValueError):
        return None
    import stat
    return sys.stdin if (stat.S_ISFIFO(mode) or sys.stdin.isatty()) else None
