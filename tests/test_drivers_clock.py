"""Device->host clock mapping under Bluetooth-like burst delivery (synthetic, seeded)."""

import numpy as np

from drivers.clock import EnvelopeClock


def _bursty(seed, *, n=6000, rate_hz=200.0, drift_ppm=50.0, offset_s=1234.5):
    rng = np.random.default_rng(seed)
    host_true = 10.0 + np.arange(n) / rate_hz
    device = (host_true - offset_s) * (1 + drift_ppm * 1e-6)
    # frames wait for the next 40 ms radio slot, plus 2 ms transport and exponential jitter;
    # now and then a slot is missed entirely (a 120 ms hold-up)
    slot = np.ceil(host_true / 0.04) * 0.04
    slot += np.where(rng.random(n) < 0.02, 0.12, 0.0)
    rx = slot + 0.002 + rng.exponential(0.004, n)
    rx = np.maximum.accumulate(rx)  # a serial link delivers in order
    return device, rx, host_true


def test_mapping_follows_drift_not_jitter():
    device, rx, truth = _bursty(5)
    clock = EnvelopeClock()
    mapped = np.concatenate([clock.map(device[k:k + 8], rx[k:k + 8])
                             for k in range(0, device.size, 8)])
    settled = slice(1000, None)  # after 5 s
    err = mapped[settled] - truth[settled]
    raw_err = rx[settled] - truth[settled]
    # a constant lag (the minimum transport latency) is all that is left
    assert np.ptp(err) < 0.003
    assert 0.0 <= np.median(err) < 0.006
    assert np.ptp(raw_err) > 0.04  # what the receive times alone would give
    assert -80 < clock.drift_ppm < -20  # host - device offset shrinks at 50 ppm
    assert np.all(np.diff(mapped) > 0)


def test_a_late_first_burst_is_slewed_out_not_jumped():
    device, rx, truth = _bursty(6, drift_ppm=0.0)
    rx[:100] = rx[100]  # the first half second arrives in one stale clump
    clock = EnvelopeClock()
    mapped = np.concatenate([clock.map(device[k:k + 8], rx[k:k + 8])
                             for k in range(0, device.size, 8)])
    steps = np.diff(mapped)
    assert steps.min() >= 0.5 * 0.005 - 1e-9  # never closer than (1 - slew) of 5 ms
    assert np.ptp(mapped[2000:] - truth[2000:]) < 0.003


def test_reset_forgets_the_old_offset():
    clock = EnvelopeClock()
    clock.map(np.arange(0, 5, 0.005), np.arange(0, 5, 0.005) + 100.0)
    clock.reset()
    out = clock.map(np.array([0.0]), np.array([7.0]))
    assert out[0] == 7.0
