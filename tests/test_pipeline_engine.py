"""Pipeline YAML: presets load, strict validation names the file and key path."""

import pytest
import yaml
from conftest import run_cli

from handfuse_app.errors import ConfigError
from pipelines.engine import (PRESETS, STAGE_ORDER, describe_stages, load_pipeline,
                              parse_pipeline)


@pytest.mark.parametrize("name", PRESETS)
def test_presets_load(name):
    pipeline = load_pipeline(name)
    assert pipeline.name == name
    assert "kalman" in pipeline.stage_names


def test_thesis_preset_is_the_thesis():
    stages = {s.stage_name: s.settings for s in load_pipeline("thesis").stages}
    assert (stages["lowpass"].acc_cutoff_hz, stages["lowpass"].gyro_cutoff_hz,
            stages["lowpass"].kinect_cutoff_hz, stages["lowpass"].order) == (6, 6, 2, 2)
    assert stages["madgwick"].init == "identity"
    assert stages["axes"].mapping == "thesis"
    assert stages["kalman"].model == "thesis" and not stages["kalman"].smoother
    assert stages["calibrate"].gyro_bias_samples == 200
    assert stages["madgwick"].beta_rad_per_s == 0.1
    assert (stages["sync"].sigma, stages["sync"].sigma_samples,
            stages["sync"].tracked_factor) == ("first_samples", 200, 0.01)
    assert stages["plane"].normal == "y" and "pen" not in stages  # the Kinect xz plane


def _write(tmp_path, text):
    path = tmp_path / "p.yaml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("text, fragment", [
    ("schema: 1\nstages:\n  - nosuch: {}\n", "stage 1 (line 3): unknown stage 'nosuch'"),
    # counted as a user counts them, and the line to edit (was "stages[1]", from 0)
    ("schema: 1\nstages:\n  - lowpass: {}\n\n  # the orientation\n  - madgwick: {beta: 1}\n",
     "stage 2 (line 6): madgwick.beta: unknown parameter"),
    ("schema: 1\nstages:\n  - lowpass: {acc_cutof_hz: 6}\n",
     "stage 1 (line 3): lowpass.acc_cutof_hz: unknown parameter"),
    ("schema: 1\nstages:\n  - lowpass: {acc_cutoff_hz: fast}\n",
     "stage 1 (line 3): lowpass.acc_cutoff_hz: expected a number"),
    ("schema: 1\nstages:\n  - lowpass: {order: 2.5}\n", "lowpass.order: expected a whole number"),
    # as the file spells it (was "got True")
    ("schema: 1\nstages:\n  - lowpass: {order: true}\n",
     "lowpass.order: expected a whole number, got true"),
    ("schema: 1\nstages:\n  - madgwick: {init: magic}\n", "madgwick.init: 'magic' is not one of"),
    ("schema: 1\nstages:\n  - lowpass: {acc_cutoff_hz: -1}\n",
     "lowpass.acc_cutoff_hz: must be 0 (off) or >= 0.01, got -1"),
    # .nan and .inf in the same words
    ("schema: 1\nstages:\n  - sync: {inferred_factor: .nan}\n",
     "sync.inferred_factor: must be a finite number, got .nan"),
    # sizes no sensor comes near ran without a word to a blank page or a failed alignment
    ("schema: 1\nstages:\n  - kalman: {coast_sigma_mps2: 1.0e100}\n",
     "kalman.coast_sigma_mps2: must be <= 1000, got 1e100"),
    ("schema: 1\nstages:\n  - madgwick: {beta_rad_per_s: 1.0e12}\n",
     "madgwick.beta_rad_per_s: must be <= 10, got 1e12"),
    ("schema: 1\nstages:\n  - sync: {kinect_sigma_m: 50}\n",
     "sync.kinect_sigma_m: must be <= 10, got 50"),
    ("schema: 1\nstages:\n  - sync: {tracked_factor: 1.0e300}\n",
     "sync.tracked_factor: must be <= 1e6, got 1e300"),
    ("schema: 1\nstages:\n  - pen: {down_m: 1.0e6, up_m: 2.0e6}\n",
     "pen.down_m: must be <= 1, got 1e6"),
    # it was reported against up_m
    ("schema: 1\nstages:\n  - pen: {down_m: -0.01}\n", "pen.down_m: must be > 0, got -0.01"),
    # a scan over a million seconds of candidate latencies never ended
    ("schema: 1\nstages:\n  - latency: {lag_max_s: 1.0e6}\n",
     "latency.lag_max_s: must be <= 2, got 1e6"),
    # the live alignment never came, and the summary did not say so
    ("schema: 1\nstages:\n  - axes: {live_first_fit_s: 1.0e300}\n",
     "axes.live_first_fit_s: must be <= 900, got 1e300"),
    ("schema: 1\nstages:\n  - axes: {min_energy_ratio: 0.7, max_energy_ratio: 0.1}\n",
     "axes.max_energy_ratio: must be >= min_energy_ratio"),
    # .inf passed the bounds and ended in numpy tracebacks (SVD did not converge)
    ("schema: 1\nstages:\n  - madgwick: {beta_rad_per_s: .inf}\n",
     "madgwick.beta_rad_per_s: must be a finite number, got .inf"),
    ("schema: 1\nstages:\n  - axes: {lag_min_s: -.inf}\n",
     "axes.lag_min_s: must be a finite number, got -.inf"),
    ("schema: 2\nstages:\n  - lowpass: {}\n", "schema: version 2 is not supported"),
    ("stages:\n  - lowpass: {}\n", "schema: missing"),
    ("schema: true\nstages:\n  - lowpass: {}\n", "schema: expected the integer 1, got true"),
    ("schema: 1.0\nstages:\n  - lowpass: {}\n", "schema: expected the integer 1, got 1.0"),
    ("schema: 1\nstages: []\n", "stages: expected a non-empty list"),
    ("schema: 1\nstages:\n  - lowpass: {}\nextra: 1\n", "extra: unknown key"),
    # a number among the keys: "TypeError: '<' not supported between 'str' and 'int'"
    ("schema: 1\nstages:\n  - lowpass: {}\nextra: 1\n2: x\n", "2: unknown key"),
    ("schema: 1\nstages:\n  - lowpass: {6: 6, gyro: 6}\n", "stage 1 (line 3): lowpass.6: unknown"),
    ("schema: 1\nstages: [\n", "not valid YAML"),
    # a tab was "damaged pipeline, not valid YAML at line 3", the cause unsaid
    ("schema: 1\nstages:\n\t- kalman: {}\n",
     "pipeline is not valid YAML at line 3: a tab indents it (YAML indents with spaces)"),
    ("schema: 1\nstages:\n  - lowpass: {order: 2, order: 4}\n",
     "line 3: 'order' is given twice in one mapping"),
    ("schema: 1\nschema: 1\nstages:\n  - lowpass: {}\n", "line 2: 'schema' is given twice"),
    ("schema: 1\nstages:\n  - gravity: {}\n  - lowpass: {}\n  - gravity: {}\n",
     "stage 3 (line 5): stage 'gravity' is already stage 1 (line 3)"),
])
def test_bad_pipeline_names_file_and_key(tmp_path, text, fragment):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_pipeline(path)
    assert path in str(info.value)
    assert fragment in str(info.value)


def test_inf_is_taken_where_it_means_no_limit(tmp_path):
    path = _write(tmp_path, "schema: 1\nstages:\n  - madgwick\n  - gravity\n"
                            "  - axes: {max_energy_ratio: .inf}\n  - sync\n"
                            "  - kalman: {live_imu_only_max_s: .inf}\n")
    stages = {s.stage_name: s.settings for s in load_pipeline(path).stages}
    assert stages["kalman"].live_imu_only_max_s == float("inf")


@pytest.mark.parametrize("stages, fragment", [
    # calibrate after madgwick was run, on an orientation already computed
    ("madgwick, calibrate, gravity, axes, kalman",
     "stage 2 (line 2): stage 'calibrate' must come before 'madgwick' (stage 1 (line 2)); "
     "stages run in "
     "the order lowpass, calibrate, madgwick,"),
    # sync had shifted the frames by no latency, the summary gave the latency found after
    ("madgwick, gravity, axes, sync, latency, kalman",
     "stage 5 (line 2): stage 'latency' must come before 'sync' (stage 4 (line 2))"),
    # was "the Kalman stage needs the axes stage before it", of a list with axes before it
    ("madgwick, axes, kalman", "stage 2 (line 2): stage 'axes' needs stage 'gravity' before it"),
    ("madgwick, gravity, axes, sync, kalman, pen",
     "stage 6 (line 2): stage 'pen' needs stage 'plane'"),
    # without sync the filter saw no Kinect frame: IMU dead reckoning, 5 m off, unsaid
    ("madgwick, gravity, axes, kalman", "stage 4 (line 2): stage 'kalman' needs stage 'sync'"),
])
def test_stages_out_of_order_or_without_what_they_read_name_the_file(tmp_path, stages,
                                                                      fragment):
    path = _write(tmp_path, f"schema: 1\nstages: [{stages}]\n")
    with pytest.raises(ConfigError) as info:
        load_pipeline(path)
    assert str(info.value).startswith(f"{path}: ") and fragment in str(info.value)


def test_a_number_written_with_an_exponent_is_a_number(tmp_path):
    # PyYAML reads 1e-3 and 1.5e1 as text (YAML 1.1): "expected a number, got '1e-3'"
    path = _write(tmp_path, "schema: 1\nstages:\n  - lowpass: {acc_cutoff_hz: 1.5e1}\n"
                            "  - madgwick\n  - gravity\n  - axes\n"
                            "  - latency: {lag_step_s: 5E-3}\n  - sync\n  - kalman\n")
    stages = {s.stage_name: s.settings for s in load_pipeline(path).stages}
    assert (stages["lowpass"].acc_cutoff_hz, stages["latency"].lag_step_s) == (15.0, 0.005)


def test_a_pipeline_that_is_not_utf8_text_is_a_config_error(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_bytes(b"schema: 1\n\xff\xfe stages\n")
    with pytest.raises(ConfigError, match=r"p.yaml: damaged pipeline, not UTF-8 text "
                                          r"\(byte 0xff at offset 10\)"):
        load_pipeline(str(path))


def test_missing_pipeline_file_is_a_config_error():
    with pytest.raises(ConfigError, match="no such preset"):
        load_pipeline("does-not-exist.yaml")


def test_every_stage_summary_is_whole_sentences():
    summaries = [line for line in describe_stages().splitlines() if not line.startswith("  ")]
    assert len(summaries) == 11
    # in the order they run, as a pipeline file lists them
    assert [line.split(":")[0] for line in summaries] == list(STAGE_ORDER)
    for line in summaries:  # the pen stage's wraps onto a second docstring line
        assert line.endswith("."), line


def test_every_parameter_is_documented_with_a_default():
    text = describe_stages()
    for line in text.splitlines():
        if line.startswith("  "):
            name, _, rest = line.strip().partition(" = ")
            assert rest.split("  ", 1)[1].strip(), f"parameter {name} has no doc"


def test_the_stage_list_gives_each_parameter_its_bounds():
    lines = {line.strip().split(" = ")[0]: line for line in describe_stages().splitlines()
             if line.startswith("  ")}
    assert " = 3.0 [> 0, <= 1000]  " in lines["coast_sigma_mps2"]
    assert " = 0.1 [>= 0, <= 10]  " in lines["beta_rad_per_s"]
    assert " = True  " in lines["level_unpinned"]  # none declared
    assert " = 6.0 [0 or >= 0.01]  " in lines["acc_cutoff_hz"]
    # ranges once checked only by the stage, unlisted here and quoting no value
    # ("lowpass.order: must be between 1 and 8")
    for name, bounds in (("order", "[>= 1, <= 8]"), ("min_score", "[>= 0, <= 1]"),
                         ("fit_middle_share", "[>= 0.1, <= 1]"),
                         ("surface_percentile", "[>= 0, <= 100]"),
                         ("stop_max_share", "[>= 0, <= 0.5]"), ("stop_dip_share", "[> 0, <= 1]")):
        assert f" {bounds}  " in lines[name], lines[name]


@pytest.mark.parametrize("stage, value, message", [
    ("kalman: {gate_sigma: 0}", "gate_sigma", "must be > 0"),
    ("sync: {kinect_sigma_m: -0.01}", "kinect_sigma_m", "must be > 0"),
    ("sync: {sigma_samples: 1}", "sigma_samples", "must be >= 2"),
    ("axes: {live_edge_s: -0.1}", "live_edge_s", "must be >= 0"),
    ("axes: {live_refit_s: 1.0e-9}", "live_refit_s", "must be >= 0.25"),
    ("axes: {live_min_refit_s: 0.01}", "live_min_refit_s", "must be >= 0.25"),
    ("pen: {stop_phase_factor: 0.5}", "stop_phase_factor", "must be >= 1"),
    ("lowpass: {order: 9}", "order", "must be <= 8, got 9$"),
    ("pen: {surface_percentile: 120}", "surface_percentile", "must be <= 100, got 120$"),
    # values next to 0 or far beyond any session ended in a traceback (a singular filter
    # design, an empty argmax, 173 GiB or a replay of no sample) or never ended
    ("lowpass: {kinect_cutoff_hz: 1.0e-9}", "kinect_cutoff_hz", r"must be 0 \(off\) or >= 0.01"),
    ("axes: {fit_low_hz: 1.0e-9}", "fit_low_hz", "must be >= 0.01"),
    ("axes: {lag_fit_low_hz: 1.0e-9}", "lag_fit_low_hz", "must be >= 0.01"),
    ("axes: {heading_window_s: 1.0e-9}", "heading_window_s", r"must be 0 \(off\) or >= 1"),
    ("latency: {lag_step_s: 1.0e-9}", "lag_step_s", "must be >= 0.001"),
    ("pen: {stop_window_s: 0.01}", "stop_window_s", r"must be 0 \(off\) or >= 0.05"),
    ("pen: {stop_window_s: 1.0e6}", "stop_window_s", "must be <= 600"),
    ("pen: {surface_window_s: 1.0e6}", "surface_window_s", "must be <= 600"),
    ("kalman: {live_replay_s: 1.0e-9}", "live_replay_s", r"must be 0 \(off\) or >= 0.1"),
    ("plane: {live_refit_s: 1.0e-9}", "live_refit_s", "must be >= 0.25"),
])
def test_declared_bounds_are_enforced(stage, value, message):
    with pytest.raises(ConfigError, match=f"{value}: {message}"):
        parse_pipeline(yaml.safe_load(f"schema: 1\nstages:\n  - {stage}\n"), "p.yaml")


@pytest.mark.parametrize("stage", ["lowpass: {acc_cutoff_hz: 0}", "axes: {heading_window_s: 0}",
                                   "pen: {stop_window_s: 0}", "kalman: {live_replay_s: 0}"])
def test_zero_turns_a_setting_off_below_its_bounds(stage):
    parse_pipeline(yaml.safe_load(f"schema: 1\nstages:\n  - {stage}\n"), "p.yaml")


def test_an_unset_optional_bounded_setting_passes():
    pipeline = parse_pipeline(yaml.safe_load("schema: 1\nstages:\n  - sync: {}\n"), "p.yaml")
    assert pipeline.stages[0].settings.kinect_sigma_m is None


def test_a_user_pipeline_file_is_named_in_the_summary_and_its_name_is_text(tmp_path, capsys):
    """A copy of default.yaml still calls itself 'default': the summary said 'pipeline
    default (offline)' as for the preset; and 'name: [1, 2]' was shown as 'pipeline [1, 2]'."""
    from handfuse_app.cli import main
    from pipelines.engine import PRESET_DIR

    session = tmp_path / "s"
    assert main(["simulate", "--shape", "rectangle", "--out", str(session)]) == 0
    mine = tmp_path / "mine.yaml"
    mine.write_text((PRESET_DIR / "default.yaml").read_text())
    capsys.readouterr()
    assert main(["fuse", str(session), "--pipeline", str(mine), "--out",
                 str(tmp_path / "t.csv")]) == 0
    assert "pipeline default (mine.yaml, offline)" in capsys.readouterr().out
    # ... and in the trajectory it wrote, which said 'pipeline default' as the preset's
    assert (tmp_path / "t.csv").read_text().startswith(
        "# handfuse fuse, pipeline default from mine.yaml, mode offline\n")
    assert main(["fuse", str(session), "--out", str(tmp_path / "u.csv")]) == 0
    assert "pipeline default (offline)" in capsys.readouterr().out
    assert (tmp_path / "u.csv").read_text().startswith(
        "# handfuse fuse, pipeline default, mode offline\n")
    mine.write_text(mine.read_text().replace("name: default", "name: [1, 2]"))
    assert main(["fuse", str(session), "--pipeline", str(mine), "--out",
                 str(tmp_path / "v.csv")]) == 2
    assert capsys.readouterr().err.strip() == \
        f"handfuse-capture fuse: {mine}: name: expected text, got [1, 2]"


def test_the_default_preset_run_live_points_to_the_live_preset(tmp_path):
    from handfuse_app.cli import main

    session = tmp_path / "s"
    assert main(["simulate", "--shape", "rectangle", "--out", str(session)]) == 0
    default_live = run_cli("fuse", session, "--pipeline", "default", "--mode", "live",
                           "--out", tmp_path / "a.csv")
    assert default_live.returncode == 0
    assert "the live preset is tuned for that (--mode live alone)" in default_live.stderr
    live = run_cli("fuse", session, "--mode", "live", "--out", tmp_path / "b.csv")
    assert live.returncode == 0 and "warning" not in live.stderr
    # ... and the live preset run offline to the default (words seed 1: pen-down 1.05 cm
    # against 0.70, without a word)
    live_offline = run_cli("fuse", session, "--pipeline", "live", "--mode", "offline",
                           "--out", tmp_path / "c.csv")
    assert live_offline.returncode == 0
    assert live_offline.stderr == ("warning: --pipeline live --mode offline runs the live "
                                   "preset's settings offline, its smoother off; the default "
                                   "preset is tuned for that (no --pipeline)\n")


def test_parameters_at_the_stage_names_indent_are_named(tmp_path):
    """'- lowpass:' with its parameters on the next lines at the same indent is one mapping
    of two keys: the error said only "each stage is 'name: {parameters}'"."""
    from handfuse_app.errors import ConfigError
    from pipelines.engine import load_pipeline

    path = tmp_path / "mine.yaml"
    path.write_text("schema: 1\nstages:\n  - lowpass:\n    acc_cutoff_hz: 6\n  - calibrate: {}\n")
    with pytest.raises(ConfigError, match=r"stage 1 \(line 3\): 'acc_cutoff_hz' is at the indent "
                                          r"of 'lowpass'; a stage's parameters go under it"):
        load_pipeline(str(path))
    path.write_text("schema: 1\nstages:\n  - lowpass:\n    calibrate: {}\n")
    with pytest.raises(ConfigError, match=r"stage 1 \(line 3\): 'calibrate' is at the indent of "
                                          r"'lowpass'; each stage is its own list item"):
        load_pipeline(str(path))
    # ... and so is one below a stage with parameters (it was "each stage is 'name:
    # {parameters}'", the stage's own '- ' forgotten unsaid)
    path.write_text("schema: 1\nstages:\n  - lowpass: {acc_cutoff_hz: 15.0}\n"
                    "    madgwick: {}\n")
    with pytest.raises(ConfigError, match=r"stage 1 \(line 3\): 'madgwick' is at the indent of "
                                          r"'lowpass'; each stage is its own list item "
                                          r"\('- madgwick: ...'\)$"):
        load_pipeline(str(path))


def test_a_blank_name_or_description_is_as_if_not_given(tmp_path):
    from pipelines.engine import load_pipeline

    path = tmp_path / "mine.yaml"
    path.write_text("schema: 1\nname:\ndescription:\nstages: [lowpass]\n")
    pipeline = load_pipeline(str(path))
    assert (pipeline.name, pipeline.description) == ("mine", "")


@pytest.mark.parametrize("gyro_bias, too_many, said", [
    # first_samples: 100000 on a 3632-sample session averaged the writing into the bias
    ("first_samples", 100000, "the gyro bias is their mean, motion and all"),
    # still_start: no rest can be that long ('no still start' without a word)
    ("still_start", 10 ** 20, "no still start can be that long, so the gyro bias is learnt "
                              "while moving"),
])
def test_a_gyro_bias_over_more_samples_than_the_recording_is_said(gyro_bias, too_many, said):
    from dataclasses import replace

    from handfuse_app.simulator import simulate_session
    from pipelines.signals import Signals
    from pipelines.stages.calibrate import Calibrate

    rec = simulate_session(shape="words", seed=1, n_words=1)
    for n, expected in ((too_many, (f"calibrate: gyro_bias_samples {too_many} is more than "
                                    f"the recording's {len(rec.imu)} samples: {said}",)),
                        (100, ())):
        settings = replace(Calibrate.Settings(), gyro_bias=gyro_bias, gyro_bias_samples=n)
        assert Calibrate(settings).run(Signals(rec.imu, None)).warnings == expected


def test_a_latency_nothing_found_or_assumed_is_not_reported_as_measured(tmp_path, capsys):
    """A pipeline without the latency stage, on a slowly drawn rectangle (its motion shows
    no latency): the summary said 'Kinect latency 0 ms' as if measured."""
    from handfuse_app.cli import main
    from pipelines.engine import PRESET_DIR

    session = tmp_path / "s"
    assert main(["simulate", "--shape", "rectangle", "--seed", "0", "--out", str(session)]) == 0
    mine = tmp_path / "nolatency.yaml"
    mine.write_text("".join(line for line in (PRESET_DIR / "default.yaml").open()
                            if "latency" not in line))
    capsys.readouterr()
    assert main(["fuse", str(session), "--pipeline", str(mine), "--out",
                 str(tmp_path / "t.csv")]) == 0
    assert "Kinect latency 0 ms (the motion does not show it: none applied)" in \
        capsys.readouterr().out


def test_bound_messages_quote_the_value_and_none_reads_as_null(tmp_path):
    """A value under a lower bound is quoted back as the others are; an optional setting
    takes 'none' as the stage descriptions write it (YAML's null)."""
    from pipelines.engine import describe_stages

    low = tmp_path / "low.yaml"
    low.write_text("schema: 1\nstages:\n  - kalman: {live_replay_s: -1}\n")
    with pytest.raises(ConfigError, match=r"live_replay_s: must be 0 \(off\) or >= 0.1, got -1$"):
        load_pipeline(str(low))
    for spelling in ("none", "None", "null"):
        path = tmp_path / f"{spelling}.yaml"
        path.write_text(f"schema: 1\nstages:\n  - madgwick: {{beta_gyro_known_rad_per_s: "
                        f"{spelling}}}\n")
        stage = load_pipeline(str(path)).stages[0]
        assert stage.settings.beta_gyro_known_rad_per_s is None
    assert "beta_gyro_known_rad_per_s = none [" in describe_stages()


def test_a_long_or_odd_bad_value_is_quoted_short_as_the_file_spells_it(tmp_path):
    """A pasted list of 100,000 numbers made a 690-kB error line; aliases nested 25 deep a
    MemoryError traceback; a date read back as datetime.date(2020, 1, 1)."""
    numbers = ", ".join(str(i) for i in range(100_000))
    path = _write(tmp_path, f"schema: 1\nstages:\n  - lowpass: {{order: [{numbers}]}}\n")
    with pytest.raises(ConfigError, match=r"lowpass\.order: expected a whole number, got "
                                          r"\[0, 1, 2, 3, 4, 5, \.\.\.\]$"):
        load_pipeline(path)
    aliases = "".join(f", &a{i} [*a{i - 1}, *a{i - 1}]" for i in range(1, 25))
    path = _write(tmp_path, f"schema: 1\nstages:\n  - lowpass: {{order: [&a0 [x, x]{aliases}]}}\n")
    with pytest.raises(ConfigError) as info:
        load_pipeline(path)
    assert len(str(info.value)) < 300
    path = _write(tmp_path, "schema: 1\nstages:\n  - lowpass: {acc_cutoff_hz: 2020-01-01}\n")
    with pytest.raises(ConfigError, match=r"expected a number, got 2020-01-01$"):
        load_pipeline(path)


def test_a_pipeline_nested_thousands_deep_is_a_config_error(tmp_path):
    """A RecursionError traceback from the YAML parser before."""
    path = _write(tmp_path, "schema: 1\nstages:\n  - lowpass: {order: " + "[" * 5000 +
                  "]" * 5000 + "}\n")
    done = run_cli("pipelines", path)
    assert done.returncode == 2
    assert done.stderr.splitlines() == [
        f"handfuse-capture pipelines: {path}: pipeline is not valid YAML: nested too deeply"]


def test_the_pure_python_yaml_parser_nested_too_deeply_is_a_config_error(tmp_path,
                                                                        monkeypatch):
    """Where PyYAML has no libyaml, its own parser recursed into a RecursionError."""
    from handfuse_app import yamlfile

    monkeypatch.setattr(yamlfile, "_safe_loader", lambda: yaml.SafeLoader)
    yamlfile._strict_loader.cache_clear()
    path = _write(tmp_path, "schema: 1\nstages:\n  - lowpass: {order: " + "[" * 5000 +
                  "]" * 5000 + "}\n")
    try:
        with pytest.raises(ConfigError, match="pipeline is not valid YAML: nested too deeply"):
            load_pipeline(path)
    finally:
        yamlfile._strict_loader.cache_clear()


def test_a_device_named_as_the_pipeline_is_not_read_for_ever():
    """/dev/zero given as the pipeline was read until the process was killed for memory."""
    done = run_cli("pipelines", "/dev/zero")
    assert done.returncode == 2
    assert done.stderr.splitlines() == [
        "handfuse-capture pipelines: /dev/zero: too large for a pipeline file (over 10 MB)"]
