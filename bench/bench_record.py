"""CPU share of `record` at 200 Hz IMU + 30 Hz Kinect (target < 5 % of one core).

Devices come from `simulate --serve` (MotionNet on a pty, Kinect on LSL). The CPU time of
the measured process is read from /proc between WARMUP_S and WARMUP_S + WINDOW_S of its
run, so start-up is left out (the interpreter, imports, and loading the compiled kernels on
the first live-fusion call: together about 3 s of a 2-core machine). Baseline, measured in the same run on the same
devices: a bare reader (pyserial read + pylsl pull, no parsing, no file) — the floor any
recorder pays to receive the data.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
import uuid

WARMUP_S = 5.0
WINDOW_S = 15.0
TARGET_SHARE = 0.05
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

BARE_READER = r"""
import sys, time, serial, pylsl
port = serial.Serial(sys.argv[1], 115200, timeout=0.02)
port.write(b"START\n")
inlet = pylsl.StreamInlet(pylsl.resolve_bypred(f"name='{sys.argv[2]}'", 1, 5)[0])
end = time.monotonic() + float(sys.argv[3])
n = 0
while time.monotonic() < end:
    n += len(port.read(max(1, port.in_waiting)))
    inlet.pull_chunk(timeout=0.0)
port.write(b"STOP\n")
"""


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _share(cmd: list[str]) -> float:
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            stdin=subprocess.DEVNULL)
    try:
        time.sleep(WARMUP_S)
        c0, t0 = _cpu_s(proc.pid), time.monotonic()
        time.sleep(WINDOW_S)
        c1, t1 = _cpu_s(proc.pid), time.monotonic()
    finally:
        proc.wait(60)
    return (c1 - c0) / (t1 - t0)


def main() -> None:
    name = f"bench-{uuid.uuid4().hex[:6]}"
    serve = subprocess.Popen([sys.executable, "-m", "handfuse_app.serve", "--no-tcp",
                              "--lsl-name", name, "--serve-for", "150"], cwd=REPO,
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        urls = [serve.stdout.readline() for _ in range(3)][1:]
        imu_url, lsl_url = (u.strip() for u in urls)
        port = imu_url.split("://", 1)[1]
        run_s = str(WARMUP_S + WINDOW_S + 1.0)
        bare = _share([sys.executable, "-c", BARE_READER, port, name, run_s])
        with tempfile.TemporaryDirectory() as tmp:
            record = [sys.executable, "-m", "handfuse_app", "record", "--imu", imu_url,
                      "--kinect", lsl_url, "--duration", run_s, "--quiet"]
            ours = _share(record + ["--out", os.path.join(tmp, "a.xdf")])
            no_live = _share(record + ["--out", os.path.join(tmp, "b.xdf"), "--no-live"])
            with_page = _share(record + ["--out", os.path.join(tmp, "c.xdf"), "--live-page",
                                         os.path.join(tmp, "live.png")])
    finally:
        serve.send_signal(signal.SIGTERM)
        serve.wait(10)
    print(f"record (200 Hz MotionNet on a pty + 30 Hz LSL Kinect): {100 * ours:5.2f} % "
          f"of one core (target < {100 * TARGET_SHARE:.0f} %)")
    print(f"record --no-live (recording only, no live fusion): {100 * no_live:5.2f} %")
    print(f"record --live-page (the page redrawn from the whole session, about once a "
          f"second): {100 * with_page:5.2f} %")
    print(f"baseline bare reader (pyserial + pylsl, no parsing, no file): {100 * bare:5.2f} %")
    ratio = (lambda x: x / bare if bare > 0 else float("inf"))  # noqa: E731
    print(f"record / bare reader: {ratio(ours):.2f}x; record --no-live / bare reader: "
          f"{ratio(no_live):.2f}x")


if __name__ == "__main__":
    main()
