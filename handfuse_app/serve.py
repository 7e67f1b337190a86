"""``simulate --serve``: simulated devices on real local transports, to try ``record``.

- MotionNet frames on a pseudo-terminal (the board answers START / STOP / INFO; frames go
  out in Bluetooth-like bursts, the device clock runs at its own offset and drift);
- the Kinect wrist on an LSL outlet of type Mocap (``WristRight_X/_Y/_Z/_Conf``);
- the same Kinect frames as NDJSON on a loopback TCP server.
The simulated session plays forward and back (no seam where the wrist jumps) until Ctrl-C,
SIGTERM or ``--serve-for`` seconds.
"""

from __future__ import annotations

import json
import math
import os
import select
import signal
import socket
import sys
import time

SIM_DEVICE_DRIFT_PPM = 40.0  # a plausible crystal error, so the clock mapping has work
LSL_CHANNELS = ("WristRight_X", "WristRight_Y", "WristRight_Z", "WristRight_Conf")


def add_serve_arguments(parser) -> None:
    """Flags of ``simulate --serve`` (the simulate command owns --shape / --seed)."""
    group = parser.add_argument_group("serving simulated devices (--serve)")
    # here, not among the session's options: the flags below go with it
    group.add_argument("--serve", action="store_true",
                       help="serve the session live, on the transports real devices use, to "
                            "try record without hardware: the MotionNet board on a "
                            "pseudo-terminal, the Kinect on LSL and on a loopback TCP bridge")
    group.add_argument("--pty-link", metavar="PATH",
                       help="also expose the MotionNet pseudo-terminal under this symlink")
    group.add_argument("--tcp-port", type=int, default=5555, metavar="N",
                       help="loopback port of the Kinect bridge (one JSON line per frame; "
                            "0: any free port; default 5555)")
    group.add_argument("--lsl-name", default="handfuse-sim-kinect", metavar="NAME",
                       help="name of the LSL Mocap outlet")
    group.add_argument("--no-lsl", action="store_true", help="do not publish on LSL")
    group.add_argument("--no-tcp", action="store_true", help="no TCP bridge")
    group.add_argument("--serve-for", type=float, metavar="S",
                       help="stop serving after S seconds (default: until Ctrl-C)")
    group.add_argument("--burst-ms", type=float, default=20.0, metavar="MS",
                       help="deliver IMU frames in bursts this far apart (Bluetooth-like)")


class _TcpBridge:
    """A loopback NDJSON server: every connected client gets every line."""

    def __init__(self, port: int):
        from handfuse_app.errors import UsageError
        try:
            self.server = socket.create_server(("127.0.0.1", port))
        except OSError as exc:
            raise UsageError(f"--tcp-port {port}: cannot listen on 127.0.0.1:{port} "
                             f"({exc.strerror or exc}); choose another or 0 for any") from exc
        self.server.setblocking(False)
        self.port = self.server.getsockname()[1]
        self.clients: list[socket.socket] = []

    def poll(self) -> None:
        while True:
            try:
                conn, _ = self.server.accept()
            except BlockingIOError:
                break
            conn.setblocking(False)
            self.clients.append(conn)
        if self.clients:
            readable, _, _ = select.select(self.clients, [], [], 0)
            for c in readable:  # clients send nothing; a read of b"" means they left
                try:
                    if not c.recv(4096):
                        self._drop(c)
                except OSError:
                    self._drop(c)

    def _drop(self, conn) -> None:
        if conn in self.clients:
            self.clients.remove(conn)
        conn.close()

    def send(self, data: bytes) -> None:
        for c in list(self.clients):
            try:
                c.sendall(data)
            except (BlockingIOError, OSError):
                self._drop(c)  # a client that cannot keep up is dropped, as a bridge would

    def close(self) -> None:
        for c in self.clients:
            c.close()
        self.server.close()


def lsl_source_id(name: str, session: str) -> str:
    """The source_id of the LSL outlet: the name and the simulated session it serves
    ('handfuse-sim-kinect-words-seed2'). Two servers of two sessions publish the same name
    (the default one); their source_ids tell them apart, and ``&source_id=`` selects one.
    Not the process: a recording follows a restarted sender only under the same
    source_id, and a server restarted on the same session is the same simulated Kinect."""
    return f"{name}-{session}"


def _lsl_outlet(name: str, source_id: str):
    from drivers.lsl_library import import_pylsl

    pylsl = import_pylsl()
    info = pylsl.StreamInfo(name, "Mocap", len(LSL_CHANNELS), 30.0, "float32", source_id)
    chans = info.desc().append_child("channels")
    for label in LSL_CHANNELS:
        ch = chans.append_child("channel")
        ch.append_child_value("label", label)
        ch.append_child_value("unit", "normalized" if label.endswith("Conf") else "meters")
    return pylsl.StreamOutlet(info, chunk_size=1, max_buffered=60)


_MAX_BURST_MS = 1000.0  # a second between bursts: far beyond any Bluetooth link's


def check_serve_args(args) -> None:
    """A UsageError for a --serve flag that would end in a traceback or serve nonsense
    (a port out of range, a link in a missing directory, nan seconds served forever)."""
    import math

    from handfuse_app.errors import UsageError, number_text

    if not 0 <= args.tcp_port <= 65535:
        raise UsageError(f"--tcp-port: must be between 0 and 65535, got {args.tcp_port}")
    if args.serve_for is not None and not (math.isfinite(args.serve_for) and args.serve_for > 0):
        raise UsageError(f"--serve-for: must be a positive number of seconds, got "
                         f"{number_text(args.serve_for)}")
    if not (math.isfinite(args.burst_ms) and 0 < args.burst_ms <= _MAX_BURST_MS):
        raise UsageError(f"--burst-ms: must be more than 0 and at most {_MAX_BURST_MS:g} ms, "
                         f"got {number_text(args.burst_ms)}")
    if args.pty_link:
        _check_pty_link(args.pty_link)


def _check_pty_link(link: str) -> None:
    """A UsageError for a --pty-link that is not ours to replace: another file, a link in a
    missing directory, or the link of a server that is running now (taken over, it was
    deleted when this server stopped, and the first one's board was gone for good)."""
    from handfuse_app.errors import UsageError

    if os.path.lexists(link) and not os.path.islink(link):
        raise UsageError(f"--pty-link {link}: exists and is not a symlink; refusing to "
                         "replace it")
    folder = os.path.dirname(os.path.abspath(link))
    if not os.path.isdir(folder):
        raise UsageError(f"--pty-link {link}: no directory {folder} to put it in")
    held = _held_pty(link)
    if held is not None:
        raise UsageError(f"--pty-link {link}: in use by a running server (another "
                         f"'simulate --serve'; it points at {held}, which is open); stop that "
                         "one or choose another --pty-link")


def _held_pty(link: str) -> "str | None":
    """The pty a symlink points at when a server holds it open, else None (not a link,
    dangling, or stale).

    A /dev/pts node exists only while a process holds the pty's master (Linux removes it
    when the master closes, even with the slave still open), so a server that stopped, or
    was killed, leaves a dangling link. Its number is reused by the next pty opened,
    though (a terminal's, say): a node made after the link (its ctime, set when the pty
    is allocated and not changed by reads, writes or settings, later than the link's
    mtime) is not the one the link was made for, and the link is stale. Asking which
    process holds the pty (/proc/*/fd) would need another user's processes' fds; locking
    the pty would lock out the recorder's own exclusive open of the port."""
    if not os.path.islink(link):
        return None
    target = os.path.realpath(link)
    if not target.startswith("/dev/pts/"):
        return None
    try:
        node = os.stat(target)
        made = os.lstat(link)
    except OSError:  # dangling: nobody holds that pty now
        return None
    return target if node.st_ctime_ns <= made.st_mtime_ns else None


def run_serve(args) -> int:
    import numpy as np

    from drivers.base import host_clock_s
    from drivers.kinect_lsl import lsl_url
    from drivers.motionnet import protocol as p
    from drivers.motionnet.pty_board import PtyBoard
    from drivers.sim import back_and_forth, encode_imu_frames, fold_span_s, simulated_recording

    check_serve_args(args)
    shape, seed = getattr(args, "shape", None) or "rectangle", getattr(args, "seed", None) or 0
    options = _simulation_options(args)
    rec = simulated_recording(shape=shape, seed=seed, **options)
    t0, fold_s = fold_span_s(rec)
    period_s = 2 * fold_s  # forward to the IMU's end, then back
    rec = back_and_forth(rec)  # one period, repeated: no seam where the wrist jumps
    imu, kin = rec.imu, rec.kinect
    latency_s = float(rec.meta.get("kinect_latency_s", 0.0))
    imu_t_s = imu.t_s - t0
    # a frame is due at its capture time (its stamp less the latency) plus the latency
    kin_t_s = None if kin is None else kin.t_s - latency_s - t0
    bridge = None if args.no_tcp else _TcpBridge(args.tcp_port)  # fails first if busy
    source_id = lsl_source_id(args.lsl_name, _session_label(shape, seed, options))
    try:
        outlet = None if args.no_lsl else _lsl_outlet(args.lsl_name, source_id)
    except BaseException:
        if bridge is not None:
            bridge.close()
        raise
    board = PtyBoard(link=args.pty_link, info_frame=p.encode_info(serial="SIM00001"))
    stopping = []
    previous = signal.signal(signal.SIGTERM, lambda *_: stopping.append("SIGTERM"))
    print("simulated devices ready (Ctrl-C to stop):", flush=True)
    print(f"  motionnet+serial://{board.port}", flush=True)
    if outlet is not None:
        # the URL that selects this run's outlet, also while another server publishes
        print("  " + lsl_url({"type": "Mocap", "name": args.lsl_name,
                               "source_id": source_id}), flush=True)
    if bridge is not None:
        print(f"  kinect+tcp://127.0.0.1:{bridge.port}", flush=True)
    rng = np.random.default_rng(1)
    device_base_us = int(rng.integers(0, 2**32))  # the board has been on for a while
    start_s = host_clock_s()
    sent_imu = sent_kin = 0  # samples sent so far (over all periods)
    next_status_s = start_s
    try:
        while not stopping:
            now = host_clock_s()
            elapsed = now - start_s
            if args.serve_for is not None and elapsed >= args.serve_for:
                break
            board.poll_commands()
            if bridge is not None:
                bridge.poll()
            # IMU: every sample due by now, as one burst
            due = _due(imu_t_s, elapsed, period_s)
            if due > sent_imu:
                t_rel, k = _periodic(imu_t_s, sent_imu, due, period_s)
                t_us = device_base_us + np.rint(t_rel * 1e6 * (1 + SIM_DEVICE_DRIFT_PPM * 1e-6))
                board.write(encode_imu_frames(imu.slice(k), first_seq=sent_imu, t_us=t_us))
                sent_imu = due
            if now >= next_status_s:
                battery_mv = int(4100 - 2 * elapsed / 60)
                board.write(p.encode_status(battery_mv=battery_mv, flags=0))
                next_status_s += 1.0
            if kin is not None and elapsed >= latency_s:  # frames come latency after capture
                due = _due(kin_t_s, elapsed - latency_s, period_s)
                if due > sent_kin:
                    t_rel, k = _periodic(kin_t_s, sent_kin, due, period_s)
                    _send_kinect(kin, k, t_rel + latency_s, start_s, outlet, bridge)
                    sent_kin = due
            time.sleep(max(0.001, args.burst_ms / 1000.0))
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        board.close()
        if bridge is not None:
            bridge.close()
        del outlet
    print(f"played {host_clock_s() - start_s:.1f} s of the simulated session "
          f"({sent_imu} IMU frames, {sent_kin} Kinect frames due)", flush=True)
    return 0


#: simulate's flags -> simulate_session keywords (used when the simulate command gave them)
_SIMULATE_OPTIONS = {"duration_s": "duration_s", "plane": "plane", "laps": "laps",
                     "words": "n_words", "outages": "n_random_outages", "outage_s": "outage_len_s",
                     "static_s": "static_start_s", "heading_deg": "heading_deg"}


def _session_label(shape: str, seed: int, options: dict) -> str:
    """'words-seed2' ('-air' for a plane other than the desk): what tells two served
    simulations apart."""
    plane = options.get("plane")
    return f"{shape}-seed{seed}" + (f"-{plane}" if plane and plane != "desk" else "")


def _simulation_options(args) -> dict:
    out = {key: getattr(args, flag) for flag, key in _SIMULATE_OPTIONS.items()
           if getattr(args, flag, None) is not None}
    if getattr(args, "latency_ms", None) is not None:
        out["kinect_latency_s"] = args.latency_ms / 1000.0
    if getattr(args, "no_imu_errors", False):
        out["imu_errors"] = False
    return out


def _due(t_rel_s, elapsed_s: float, period_s: float) -> int:
    """How many entries of the stream (play times ``t_rel_s`` within one period, repeated)
    are due after ``elapsed_s``."""
    import numpy as np
    loops, into = divmod(elapsed_s, period_s)
    return int(loops) * len(t_rel_s) + int(np.searchsorted(t_rel_s, into, side="right"))


def _periodic(t_rel_s, first: int, stop: int, period_s: float):
    """(play times, indices) of the entries first..stop-1 of the stream t_rel_s repeated
    every period_s."""
    import numpy as np
    loop, k = np.divmod(np.arange(first, stop), len(t_rel_s))
    return t_rel_s[k] + loop * period_s, k


def _send_kinect(kin, index, t_rel, start_s, outlet, bridge) -> None:
    import numpy as np
    pos = kin.pos_m[index]
    state = kin.state[index].astype(float)
    if outlet is not None:
        rows = np.column_stack([np.nan_to_num(pos), state / 2.0]).astype(np.float32)
        for row, t in zip(rows, t_rel):
            outlet.push_sample(row.tolist(), start_s + float(t))
    if bridge is not None:
        lines = []
        for row, s, t in zip(pos, state, t_rel):
            joint = [None if not math.isfinite(v) else round(float(v), 6) for v in row]
            if s == 0:
                joint = [0.0, 0.0, 0.0]
            lines.append(json.dumps({"t": round(1000.0 + float(t), 6), "body": 0,
                                     "joints": {"WristRight": joint + [int(s)]}}))
        bridge.send(("\n".join(lines) + "\n").encode())


def main(argv=None) -> int:
    """``python -m handfuse_app.serve``: the same as ``handfuse-capture simulate --serve``."""
    import argparse
    parser = argparse.ArgumentParser(prog="python -m handfuse_app.serve", description=__doc__)
    parser.add_argument("--shape", default="rectangle")
    parser.add_argument("--seed", type=int, default=0)
    add_serve_arguments(parser)
    return run_serve(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
