"""`handfuse-capture pipelines`: the presets listed, a pipeline file checked and shown, every
stage's settings (describe_stages was reachable only through `python -c`)."""

from __future__ import annotations

from handfuse_app.cli import main
from pipelines.engine import PRESET_DIR, PRESETS, describe_stages


def test_the_presets_are_listed_with_their_files(capsys):
    assert main(["pipelines"]) == 0
    out = capsys.readouterr().out
    for name in PRESETS:  # the file to copy, to make one's own
        assert f"  {name:8} {PRESET_DIR / f'{name}.yaml'}  " in out


def test_a_pipeline_file_is_shown_with_what_it_changes_and_how_it_runs(tmp_path, capsys):
    mine = tmp_path / "mylive.yaml"
    mine.write_text((PRESET_DIR / "live.yaml").read_text().replace("name: live",
                                                                   "name: mylive"))
    assert main(["pipelines", str(mine)]) == 0
    lines = capsys.readouterr().out.splitlines()
    # renamed, the live preset's copy runs offline: fuse would smooth it without a word
    assert lines[0].startswith(f"{mine}: pipeline mylive, 9 stages, runs offline unless "
                               "--mode says otherwise; ")
    assert "  - lowpass: {acc_cutoff_hz: 20.0, gyro_cutoff_hz: 20.0, kinect_cutoff_hz: 0.0}" \
        in lines
    assert "  - gravity: {}" in lines  # nothing changed from the stage's defaults


def test_a_bad_pipeline_file_is_the_one_line_fuse_gives(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("schema: 1\nstages:\n  - lowpass: {acc_cutoff_hz: fast}\n")
    assert main(["pipelines", str(bad)]) == 2
    assert capsys.readouterr().err == (
        f"handfuse-capture pipelines: {bad}: stage 1 (line 3): lowpass.acc_cutoff_hz: "
        "expected a number, got 'fast'\n")
    bad.write_text("schema: 1\nstages:\n  - lowpass: {}\n")  # loads, but fuses nothing
    assert main(["pipelines", str(bad)]) == 2
    assert "no 'kalman' stage" in capsys.readouterr().err


def test_every_stage_is_described(capsys):
    assert main(["pipelines", "--stages"]) == 0
    assert capsys.readouterr().out == describe_stages() + "\n"
    assert main(["pipelines", "default", "--stages"]) == 2
    assert capsys.readouterr().err == ("handfuse-capture pipelines: --stages lists every "
                                       "stage; give it without default\n")
