"""simulate_session: a complete IMU + Kinect recording with its exact ground truth.

Frames. Kinect camera space K: x to the sensor's left, y up, z away from the sensor. IMU
earth frame E: z up, yaw zero for the sensor at t = 0 (what an orientation filter started
from the first accelerometer reading uses). Body frame: the sensor's. With the heading h, the
angle the sensor's yaw makes with the thesis' hand-aligned set-up,
``v_K = R_kinect_from_earth v_E`` and ``R_kinect_from_earth = B Rz(h)`` where B is the
thesis' axis mapping (eqs. 7-9: Kx = -Ex, Kz = Ey) written for earth z up (Ky = Ez).

IMU physics: specific force ``f_body = R(q)^T (a_E / g + e_z)`` in g (a level sensor at rest
reads +1 g on z) and the body angular rate of q(t), both from analytic derivatives.
"""

from __future__ import annotations

import numpy as np

from handfuse_app.errors import KeywordValueError, UsageError
from handfuse_app.samples import ImuStream, Recording, TruthTrack
from handfuse_app.simulation.attitude import WristAttitude, quat_to_matrix
from handfuse_app.simulation.path import build_path
from handfuse_app.simulation.sensors import ImuErrors, KinectModel, kinect_frames

GRAVITY_M_S2 = 9.80665
SHAPES = ("rectangle", "triangle", "star", "words")
PLANES = ("desk", "air", "tilted")
AXES_AT_ZERO_HEADING = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
META_VERSION = 1


def kinect_from_earth(heading_deg: float) -> np.ndarray:
    """The exact rotation taking IMU-earth vectors to Kinect vectors for a sensor heading."""
    h = np.deg2rad(heading_deg)
    rz = np.array([[np.cos(h), -np.sin(h), 0.0], [np.sin(h), np.cos(h), 0.0], [0.0, 0.0, 1.0]])
    return AXES_AT_ZERO_HEADING @ rz


def _writing_plane(plane: str, rng, tilt_deg: float):
    """(origin, [u, v, normal] as columns) in the Kinect frame; the sheet is centred on origin."""
    if plane == "air":  # standing, writing in a vertical plane facing the camera (UTD-MHAD)
        origin = [rng.uniform(0.05, 0.2), rng.uniform(0.0, 0.2), rng.uniform(1.8, 2.2)]
        u, v = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]
    else:  # seated at a desk between the writer and the camera; the page runs towards it
        origin = [rng.uniform(-0.05, 0.05), rng.uniform(-0.35, -0.25), rng.uniform(0.9, 1.1)]
        a = np.deg2rad(tilt_deg if plane == "tilted" else 0.0)  # far edge raised, like a slope
        u, v = [1.0, 0.0, 0.0], [0.0, np.sin(a), -np.cos(a)]
    axes = np.column_stack([u, v, np.cross(u, v)])
    return np.asarray(origin, dtype=float), axes


def _check_outages(outages_s, duration_s: float) -> list:
    checked = []
    for item in outages_s:
        try:
            start, end = (float(x) for x in item)
        except (TypeError, ValueError) as exc:
            raise UsageError(f"outages_s: {item!r} is not a (start_s, end_s) pair") from exc
        if not 0.0 <= start < end <= duration_s:
            raise UsageError(f"outages_s: ({start}, {end}) must satisfy 0 <= start < end <= "
                             f"the session duration {duration_s:.1f} s")
        checked.append((start, end))
    return checked


def _random_outages(rng, *, count: int, length_s: float, lo_s: float, hi_s: float,
                    taken: list) -> list:
    """Non-overlapping outages with at least 1 s of tracking between them, inside [lo, hi]."""
    placed = list(taken)
    out = []
    for _ in range(count):
        for _attempt in range(2000):
            start = rng.uniform(lo_s, hi_s - length_s) if hi_s - length_s > lo_s else None
            if start is None:
                break
            if all(start + length_s + 1.0 <= a or start >= b + 1.0 for a, b in placed):
                placed.append((start, start + length_s))
                out.append((float(start), float(start + length_s)))
                break
        else:
            start = None
        if start is None:
            where = "from 1 s into the writing to 1 s before the end"
            if hi_s - length_s <= lo_s:
                raise KeywordValueError(
                    "n_random_outages", f"has no room for a {length_s:g}-s outage: outages are "
                                        f"placed {where}, and the writing here "
                                        f"({lo_s - 1.0:.1f}-{hi_s + 1.0:.1f} s) is too short "
                                        "for that")
            raise KeywordValueError(
                "n_random_outages", f"does not fit {count} outages of {length_s:g} s, 1 s "
                                    f"apart, {where} ({lo_s:.1f}-{hi_s:.1f} s here)")
    return sorted(out)


def simulate_session(*, shape: str = "rectangle", seed: int = 0, duration_s: float | None = None,
                     imu_rate_hz: float = 200.0, kinect_rate_hz: float = 30.0,
                     kinect_latency_s: float = 0.05, kinect_noise_m: float = 0.004,
                     kinect_drift_m: float = 0.01, kinect_jitter_s: float = 0.004,
                     kinect_outlier_rate_hz: float = 0.05, outages_s=(),
                     n_random_outages: int = 0, outage_len_s: float = 1.0,
                     static_start_s: float = 2.0, heading_deg: float | None = None,
                     plane: str = "desk", plane_tilt_deg: float = 20.0, imu_errors: bool = True,
                     laps: int = 1, n_words: int = 4) -> Recording:
    """A seeded session of writing `shape` with the true path, attitude and sensor errors.

    duration_s None: as long as the shape takes (laps times, or n_words words); otherwise the
    shape is repeated (or words continue) to fill it and the end is cut or padded at rest.
    """
    if shape not in SHAPES:
        raise UsageError(f"shape: {shape!r} is not one of {', '.join(SHAPES)}")
    if plane not in PLANES:
        raise UsageError(f"plane: {plane!r} is not one of {', '.join(PLANES)}")
    for name, value in (("imu_rate_hz", imu_rate_hz), ("kinect_rate_hz", kinect_rate_hz)):
        if not value > 0:
            raise UsageError(f"{name}: must be positive, got {value}")
    if duration_s is not None and not duration_s > static_start_s:
        raise UsageError(f"duration_s: {duration_s} s must be longer than the static start "
                         f"({static_start_s} s)")
    if static_start_s < 0 or kinect_latency_s < 0 or laps < 1 or n_words < 1:
        raise UsageError("static_start_s and kinect_latency_s must be >= 0, laps and n_words >= 1")
    # independent streams per component, so that e.g. adding outages keeps the same path
    rng_path, rng_att, rng_head, rng_imu, rng_kin, rng_out = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(6))

    path = build_path(shape=shape, rng=rng_path, static_start_s=static_start_s, laps=laps,
                      n_words=n_words, duration_s=duration_s)
    duration = float(path.duration_s if duration_s is None else duration_s)
    origin, axes = _writing_plane(plane, rng_path, plane_tilt_deg)
    heading = float(rng_head.uniform(-180.0, 180.0) if heading_deg is None else heading_deg)
    r_ke = kinect_from_earth(heading)

    t = np.arange(int(np.floor(duration * imu_rate_hz)) + 1) / imu_rate_hz
    uvh, duvh, dduvh, pen = path.evaluate(t)
    pos_k = origin + uvh @ axes.T
    acc_earth = (dduvh @ axes.T) @ r_ke  # rows: R_ke^T a_K
    attitude = WristAttitude.random(rng_att, tilt_deg=(20.0, 45.0) if plane == "air"
                                    else (5.0, 20.0), start_s=static_start_s)
    quat, rate_rad_s = attitude.evaluate(t, uv_m=uvh[:, :2], duv_m_s=duvh[:, :2],
                                         uv0_m=uvh[0, :2])
    f_earth_g = acc_earth / GRAVITY_M_S2 + np.array([0.0, 0.0, 1.0])
    f_body_g = np.einsum("nji,nj->ni", quat_to_matrix(quat), f_earth_g)
    errors = ImuErrors.random(rng_imu) if imu_errors else ImuErrors.none()
    acc_g, gyro_dps = errors.apply(f_body_g, np.rad2deg(rate_rad_s), rng_imu)
    imu = ImuStream(t, acc_g, gyro_dps, seq=np.arange(t.shape[0], dtype=np.int64),
                    source="simulator")

    outages = _check_outages(outages_s, duration)
    outages += _random_outages(rng_out, count=int(n_random_outages), length_s=outage_len_s,
                               lo_s=static_start_s + 1.0, hi_s=duration - 1.0, taken=outages)
    outages.sort()
    model = KinectModel(rate_hz=kinect_rate_hz, latency_s=kinect_latency_s,
                        noise_m=kinect_noise_m, drift_m=kinect_drift_m, jitter_s=kinect_jitter_s,
                        outlier_rate_hz=kinect_outlier_rate_hz)
    kinect, kinect_facts = kinect_frames(
        truth_at=lambda times: origin + path.evaluate(times)[0] @ axes.T,
        duration_s=duration, model=model, outages_s=np.array(outages).reshape(-1, 2),
        rng=rng_kin)

    truth = TruthTrack(t, pos_k, pen, quat=quat, plane_normal=axes[:, 2].copy())
    meta = {
        "simulator_version": META_VERSION,
        "seed": int(seed), "shape": shape, "plane": plane, "duration_s": duration,
        "laps": int(laps), "n_words": int(n_words), "static_start_s": float(static_start_s),
        "gravity_m_s2": GRAVITY_M_S2,
        "imu_rate_hz": float(imu_rate_hz), "imu_errors": bool(imu_errors),
        "calibration": errors.as_meta(),
        "conventions": "Kinect camera space (x sensor's left, y up, z away), metres; "
                       "quat body -> IMU earth (Hamilton, scalar first); IMU earth z up, yaw 0 "
                       "at t = 0; v_kinect = R_kinect_from_earth v_earth; Kinect row i captured "
                       "at kinect_capture_t0_s + i / kinect_rate_hz, stamped latency + jitter "
                       "later",
        "heading_deg": heading, "R_kinect_from_earth": r_ke.tolist(),
        "plane_origin_m": origin.tolist(), "plane_u_axis": axes[:, 0].tolist(),
        "plane_v_axis": axes[:, 1].tolist(), "plane_normal": axes[:, 2].tolist(),
        "plane_tilt_deg": float(plane_tilt_deg if plane == "tilted" else 0.0),
        "wrist_tilt_deg": [float(np.rad2deg(attitude.roll0_rad)),
                           float(np.rad2deg(attitude.pitch0_rad))],
        "kinect_rate_hz": float(kinect_rate_hz), "kinect_latency_s": float(kinect_latency_s),
        "kinect_noise_m": float(kinect_noise_m),
        "kinect_depth_noise_factor": model.depth_noise_factor,
        "kinect_drift_m": float(kinect_drift_m), "kinect_jitter_s": float(kinect_jitter_s),
        "kinect_inferred_edge_s": model.inferred_edge_s,
        "kinect_inferred_noise_factor": model.inferred_noise_factor,
        "kinect_outlier_rate_hz": float(kinect_outlier_rate_hz),
        "outages_s": [list(o) for o in outages],
        "sheets": path.sheets,
        **kinect_facts,
    }
    return Recording(imu, kinect, truth, meta, name=f"sim-{shape}-{seed}")


def true_calibration(meta: dict):
    """The ImuCalibration that exactly undoes a simulated session's accelerometer/gyro errors."""
    from profiles.calibration import ImuCalibration

    cal = meta["calibration"]
    return ImuCalibration(np.asarray(cal["accelerometer"]["offset_g"], dtype=float),
                          np.asarray(cal["accelerometer"]["scale"], dtype=float),
                          np.asarray(cal["gyroscope"]["bias_dps"], dtype=float))
