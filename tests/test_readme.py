"""The README's examples as a user copies them: what they claim is what they do."""

from __future__ import annotations

import re

from conftest import REPO

README = (REPO / "README.md").read_text(encoding="utf-8")


def test_the_record_example_records_the_whole_simulated_rectangle():
    """`--duration 8` stopped the record 4 s before the simulated rectangle ended: the
    exported page lacked its fourth side."""
    from drivers.sim import simulated_recording

    text = " ".join(README.split())  # the example is wrapped across lines
    found = re.search(r"record --imu '(sim://writing\?shape=rectangle)' --kinect "
                      r"'(sim://writing\?shape=rectangle&stream=kinect)' --out s\.xdf "
                      r"--duration ([0-9.]+)`", text)
    assert found, "the README's record example is gone or reworded"
    recording = simulated_recording(shape="rectangle")
    assert float(found.group(3)) > recording.imu.t_s[-1] > 11.0
    # the line it prints, as quoted
    quoted = re.search(r"`recorded ([0-9.]+) s to s\.xdf: ([0-9]+) IMU samples", text)
    assert quoted and float(quoted.group(1)) == round(recording.imu.t_s[-1], 1)
    assert abs(int(quoted.group(2)) - len(recording.imu.t_s)) <= 5  # the blocks' edges
