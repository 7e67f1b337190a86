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


def _try_it_block() -> list[str]:
    section = README[README.index("## Try it"):]
    block = section[section.index("```sh\n") + len("```sh\n"):]
    return [line for line in block[:block.index("```")].splitlines()
            if line.strip() and not line.startswith("#")]


def test_the_try_it_block_writes_into_a_scratch_directory_git_ignores():
    """It wrote a9.*, words* and utd-pages/ into the repository root, and a second run was
    refused (the outputs existed)."""
    import os
    import shlex

    lines = _try_it_block()
    made = re.fullmatch(r"rm -rf (\w+) && mkdir \1 && cd \1", lines[0])
    assert made, lines[0]
    scratch = made.group(1)
    assert f"/{scratch}/" in (REPO / ".gitignore").read_text().splitlines()
    # the tool and the recordings, from inside it (the recordings beside the clone)
    names = dict(word.split("=", 1) for word in shlex.split(lines[1]))
    here = REPO / scratch
    assert os.path.normpath(here / names["H"]) == str(REPO / ".venv" / "bin" / "handfuse-capture")
    assert os.path.normpath(here / names["U"]) == str(REPO.parent / "shared" / "data" / "utd-mhad")
    # every output stays in it
    outputs = [words[i + 1] for line in lines[2:] for words in [shlex.split(line)]
               for i, word in enumerate(words[:-1])
               if word in ("--out", "--out-dir", "--png", "--svg", "--csv", "--inkml")]
    assert len(outputs) >= 8 and all(not o.startswith(("/", "..", "$")) for o in outputs), outputs


def test_the_device_block_uses_commands_and_flags_the_cli_knows():
    """'With your devices' is for users with hardware: no test runs it against a board, so at
    least every line of it must parse as the CLI spells its commands and flags."""
    import shlex

    from handfuse_app.cli import build_parser

    section = README[README.index("## With your devices"):]
    block = section[section.index("```sh\n") + len("```sh\n"):]
    block = block[:block.index("```")].replace("\\\n", " ")
    lines = [line.split("#")[0] if " # " in line or "  #" in line else line
             for line in block.splitlines() if line.strip()]
    assert len(lines) >= 5
    parser = build_parser()
    for line in lines:
        words = shlex.split(line)
        assert words[0] == "handfuse-capture", line
        args = parser.parse_args(words[1:])  # argparse exits (SystemExit) on an unknown flag
        assert args.command == words[1], line
