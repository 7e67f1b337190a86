"""The Butterworth stage: a cutoff the recording's rate cannot carry is said, once."""

import numpy as np
import pytest
from scipy import signal as sps

from conftest import shared_data
from handfuse_app.cli import main
from handfuse_app.samples import ImuStream
from pipelines.engine import build_settings
from pipelines.signals import Signals
from pipelines.stages.lowpass import LowPass


def _imu_50hz(n=500, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 50.0
    return ImuStream(t, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)) * 50, None, None,
                     source="imu")


def _run(**settings):
    stage = LowPass(build_settings(LowPass.Settings, settings, "test.lowpass"))
    return stage.run(Signals(_imu_50hz(), None))


def test_a_cutoff_above_nyquist_warns_once_naming_setting_rate_and_cutoff_used():
    out = _run(acc_cutoff_hz=30.0, gyro_cutoff_hz=6.0)
    assert out.warnings == ("lowpass: acc_cutoff_hz 30 Hz is above the Nyquist frequency of "
                            "the 50-Hz IMU recording (25 Hz); filtering at 24.75 Hz",)
    # the filtering itself is what it always was: designed at 0.99 of Nyquist (padlen:
    # three filter lengths, as the stage pads)
    b, a = sps.butter(2, 0.99)
    np.testing.assert_allclose(out.imu.acc_g, sps.filtfilt(b, a, _imu_50hz().acc_g, axis=0,
                                                           padlen=9))


def test_two_settings_too_high_are_one_line():
    (line,) = _run(acc_cutoff_hz=30.0, gyro_cutoff_hz=100.0).warnings
    assert "acc_cutoff_hz 30 Hz" in line and "gyro_cutoff_hz 100 Hz" in line
    # as the file spells it (it said 1e+12)
    assert "acc_cutoff_hz 1e12 Hz is above" in _run(acc_cutoff_hz=1e12).warnings[0]


def test_a_cutoff_just_below_nyquist_is_not_called_above_it():
    # fuse with acc_cutoff_hz 99.9 on a 200-Hz recording said "99.9 Hz is above the
    # Nyquist frequency ... (100 Hz)"
    (line,) = _run(acc_cutoff_hz=24.9).warnings
    assert line == ("lowpass: acc_cutoff_hz 24.9 Hz is within 1% of the Nyquist frequency of "
                    "the 50-Hz IMU recording (25 Hz); filtering at 24.75 Hz")


@pytest.mark.parametrize("cutoff_hz", [6.0, 24.0, 0.0])
def test_a_valid_cutoff_is_silent_and_filters_as_before(cutoff_hz):
    out = _run(acc_cutoff_hz=cutoff_hz)
    assert out.warnings == ()
    expected = _imu_50hz().acc_g
    if cutoff_hz:
        b, a = sps.butter(2, cutoff_hz / 25.0)
        expected = sps.filtfilt(b, a, expected, axis=0, padlen=9)
    np.testing.assert_allclose(out.imu.acc_g, expected)


def test_fuse_of_a_50_hz_utd_trial_says_it_once(tmp_path, capsys):
    inertial = shared_data("utd-mhad", "a9_s1_t1_inertial.mat")
    skeleton = shared_data("utd-mhad", "a9_s1_t1_skeleton.mat")
    yaml_path = tmp_path / "hi.yaml"
    yaml_path.write_text("schema: 1\nstages:\n  - lowpass: {acc_cutoff_hz: 30.0}\n"
                         "  - madgwick: {}\n  - gravity: {}\n  - axes: {}\n  - sync: {}\n"
                         "  - kalman: {}\n")
    assert main(["fuse", "--utd", str(inertial), str(skeleton), "--pipeline", str(yaml_path),
                 "--out", str(tmp_path / "t.csv")]) == 0
    err = capsys.readouterr().err.splitlines()
    assert [line for line in err if "lowpass" in line] == [
        f"warning: {yaml_path}: lowpass: acc_cutoff_hz 30 Hz is above the Nyquist frequency "
        "of the 50-Hz IMU recording (25 Hz); filtering at 24.75 Hz"]


@pytest.mark.parametrize("cutoff", [0.02, 0.12, 0.6, 0.99])
@pytest.mark.parametrize("n", [2, 40, 3000])
def test_the_zero_phase_kernel_gives_scipys_filtfilt_bit_for_bit(cutoff, n):
    from pipelines.kernels import filtfilt_second_order

    x = np.random.default_rng(n).normal(size=(n, 3)).cumsum(axis=0)
    b, a = sps.butter(2, cutoff)
    padlen = min(9, n - 1)  # as the stage pads
    expected = sps.filtfilt(b, a, x, axis=0, padlen=padlen)
    for kernel in (filtfilt_second_order, filtfilt_second_order.py_func):
        got = kernel(b, a, x, padlen, sps.lfilter_zi(b, a))
        assert np.array_equal(got, expected)
        assert got.flags.c_contiguous


@pytest.mark.parametrize("order", [1, 2, 4])
def test_every_order_filters_as_scipys_filtfilt(order):
    from pipelines.stages.lowpass import lowpass

    x = np.random.default_rng(order).normal(size=(500, 3))
    b, a = sps.butter(order, 6.0 / 25.0)
    expected = sps.filtfilt(b, a, x, axis=0, padlen=3 * len(b))
    got = lowpass(x, cutoff_hz=6.0, rate_hz=50.0, order=order, causal=False)
    assert np.array_equal(got, expected)
