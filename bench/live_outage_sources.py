"""Where the live track's error inside 1-s Kinect outages comes from (an analysis, not a
benchmark suite: ``python -m bench.live_outage_sources [FIRST LAST] [--calibrated]``).

It fuses the accuracy bench's 1-s outage sessions (seeds FIRST..LAST-1, default 0-29) live,
then carries the live filter's state at each outage's last frame through the outage on the
IMU alone, with one part of that state or of the acceleration replaced by the simulator's
truth. How much each replacement lowers the error inside the outages is how much that part
costs. It also prints the filter's velocity error while the Kinect is seen: the lag of the
velocity behind the wrist's, and its part below 0.3 Hz (what a slow acceleration error
leaves, which the Kinect corrects only slowly). --calibrated gives the filter the
nine-pose wizard's calibration of the simulated board, as the bench's 'live cal' column.
"""

from __future__ import annotations

import sys

import numpy as np

from bench.bench_accuracy import _on, _rmse_cm, _wizard_calibration

# what the filter's state is carried through an outage with
_CARRIES = {
    "filter state": (False, False, False),
    "true velocity": (False, True, False),
    "true acceleration": (False, False, True),
    "true position and velocity": (True, True, False),
}
# the velocity's lag behind the wrist is read off these shifts, seconds
_SHIFTS_S = np.arange(-0.02, 0.0401, 0.005)
_SLOW_HZ = 0.3


def _session(seed: int):
    from handfuse_app.simulator import simulate_session

    return simulate_session(shape="words", seed=seed, n_random_outages=3, duration_s=30.0,
                            kinect_drift_m=0.01, static_start_s=2.0, outage_len_s=1.0)


def _live_filter_states(rec, calibration):
    """The live pipeline's signals before its kalman stage, and the live filter's inputs
    and states (n, 3, 3) as the stage computes them (kalman.live_filter)."""
    from pipelines.engine import load_pipeline
    from pipelines.signals import Signals
    from pipelines.stages import kalman

    from profiles.calibration import ImuCalibration

    s = Signals(rec.imu, rec.kinect, mode="live",
                calibration=calibration or ImuCalibration.identity())
    for step in load_pipeline("live").stages:
        if step.stage_name == "kalman":
            cfg = step.settings
            break
        s = step.run(s)
    var = kalman.measured_variances(s.kinect_on_imu_m, s.kinect_var_m2)
    inputs = kalman.bias_filter_inputs(s.imu.t_s, s.acc_kinect_mps2, s.kinect_on_imu_m, var,
                                       s.kinect_lead_s, cfg, causal=True,
                                       gyro_bias_unknown=kalman.gyro_bias_unknown_mask(s))
    xs = kalman.live_filter(inputs, s.acc_earth_mps2, s.diagnostics.get("live_aligned_from"),
                            cfg)[0]
    return inputs, xs


def _truth_derivatives(truth):
    """The true velocity and acceleration on the truth's clock."""
    from scipy.signal import savgol_filter

    dt_s = float(np.median(np.diff(truth.t_s)))
    return tuple(savgol_filter(truth.pos_m, 9, 3, deriv=d, delta=dt_s, axis=0) for d in (1, 2))


def _carried(p, v, acc_mps2, t_s):
    """Positions (n, 3) from p, v on t_s, the acceleration averaged over each step."""
    out = np.empty((t_s.size, 3))
    out[0] = p
    for k in range(1, t_s.size):
        dt = t_s[k] - t_s[k - 1]
        u = 0.5 * (acc_mps2[k - 1] + acc_mps2[k])
        p = p + dt * v + 0.5 * dt * dt * u
        v = v + dt * u
        out[k] = p
    return out


def _outage_errors(rec, calibration) -> dict:
    """RMSE cm inside the session's outages: Kinect held, the live pipeline's track, and
    the filter's state carried through each outage as _CARRIES says."""
    from handfuse_app import metrics
    from handfuse_app.inputs import fuse

    truth = rec.truth
    inputs, xs = _live_filter_states(rec, calibration)
    t = inputs.t_s
    vel_mps, acc_mps2 = _truth_derivatives(truth)
    true_p, true_v, true_a = (_on(t, truth.t_s, x) for x in (truth.pos_m, vel_mps, acc_mps2))
    measured = np.isfinite(inputs.var_m2[:, 0])
    carried = {name: np.full((t.size, 3), np.nan) for name in _CARRIES}
    intervals = metrics.outage_intervals(rec.kinect)
    for start_s, end_s in intervals:
        inside = np.flatnonzero((t >= start_s) & (t < end_s))
        before = np.flatnonzero(measured[:inside[0] + 1]) if inside.size else []
        if not len(before):
            continue
        span = np.arange(before[-1], inside[-1] + 1)
        for name, (pos_true, vel_true, acc_true) in _CARRIES.items():
            k0 = span[0]
            p = true_p[k0] if pos_true else xs[k0, :, 0]
            v = true_v[k0] if vel_true else xs[k0, :, 1]
            acc = true_a[span] if acc_true else inputs.acc_mps2[span] - xs[k0, :, 2]
            carried[name][span] = _carried(p, v, acc, t[span])
    mask = metrics.in_intervals(truth.t_s, intervals)
    live = fuse(rec, pipeline_name="live", mode="live", calibration=calibration).trajectory
    row = {"hold": _rmse_cm(metrics.kinect_hold(rec.kinect, truth.t_s), truth.pos_m, mask),
           "live": _rmse_cm(_on(truth.t_s, live.t_s, live.pos_m), truth.pos_m, mask)}
    for name, track in carried.items():
        row[name] = _rmse_cm(_on(truth.t_s, t, np.nan_to_num(track)), truth.pos_m, mask)
    row.update(_velocity_errors(t, xs[:, :, 1], truth.t_s, vel_mps, measured))
    return row


def _velocity_errors(t_s, vel_mps, truth_t_s, true_v, measured) -> dict:
    """The filter's velocity against the truth's after the first 10 s, where the Kinect is
    seen: RMS cm/s as it is, at the shift that fits best (and that shift), and below
    _SLOW_HZ."""
    from scipy.signal import butter, sosfiltfilt

    seen = (t_s > t_s[0] + 10.0) & measured
    rms = [np.sqrt(np.mean(np.sum((vel_mps[seen] - _on(t_s[seen] - shift, truth_t_s,
                                                      true_v)) ** 2, axis=1)))
           for shift in _SHIFTS_S]
    later = t_s > t_s[0] + 10.0
    error = vel_mps[later] - _on(t_s[later], truth_t_s, true_v)
    sos = butter(4, _SLOW_HZ, fs=1.0 / float(np.median(np.diff(t_s))), output="sos")
    slow = sosfiltfilt(sos, error, axis=0)
    best = int(np.argmin(rms))
    zero = int(np.argmin(np.abs(_SHIFTS_S)))
    return {"velocity cm/s": 100 * rms[zero], "best-shift velocity cm/s": 100 * rms[best],
            "velocity lag ms": 1000 * _SHIFTS_S[best],
            "slow velocity cm/s": 100 * float(np.sqrt(np.mean(np.sum(slow ** 2, axis=1))))}


def main(argv: list[str]) -> int:
    calibrated = "--calibrated" in argv
    numbers = [int(a) for a in argv if not a.startswith("--")]
    first, last = numbers if len(numbers) == 2 else (0, 30)
    rows = []
    for seed in range(first, last):
        rec = _session(seed)
        rows.append(_outage_errors(rec, _wizard_calibration(rec) if calibrated else None))
    med = {key: float(np.nanmedian([r[key] for r in rows])) for key in rows[0]}
    board = "calibrated by the wizard" if calibrated else "uncalibrated"
    print(f"Simulated words, 1-s outages, seeds {first}-{last - 1}, {board} board: RMSE inside "
          "outages, median over sessions (cm; ratio against holding the last frame)")
    for key in ("hold", "live", *_CARRIES):
        label = key if key in ("hold", "live") else f"carried, {key}"
        print(f"  {label:40s} {med[key]:5.2f}  {med[key] / med['hold']:.3f} x")
    print(f"The live filter's velocity while the Kinect is seen (after 10 s; median over "
          f"sessions): {med['velocity cm/s']:.2f} cm/s RMS off the wrist's, "
          f"{med['best-shift velocity cm/s']:.2f} cm/s read {med['velocity lag ms']:.0f} ms "
          f"late; below {_SLOW_HZ} Hz {med['slow velocity cm/s']:.2f} cm/s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
