"""UTD Multimodal Human Action Dataset trials: `*_inertial.mat` + `*_skeleton.mat`.

Timing assumption (the files store no timestamps): the inertial sensor runs at its
documented 50 Hz, and the skeleton frames are spread evenly over the same span. The
documented 30 Hz Kinect rate cannot hold as well, since every trial has 2.4-3.1x more
inertial samples than frames; the IMU-vs-Kinect acceleration fit (pipelines.alignment)
then finds the residual offset between the two streams.
Axes: the IMU's are arbitrary (worn on the right wrist); the skeleton is Kinect v1 camera
space in metres, whose x points to the subject's right, as in the interchange contract.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from handfuse_app.errors import DataError
from handfuse_app.samples import TRACKED, ImuStream, KinectStream, Recording

IMU_RATE_HZ = 50.0
RIGHT_WRIST_INDEX = 10  # joint 11 of Skeleton_joint_order.txt
JOINTS = 20


def _load_variable(path: Path, name: str) -> np.ndarray:
    from scipy.io import loadmat

    if not path.exists():
        raise DataError(f"{path}: no such file")
    if not path.is_file():  # loadmat then looked for '<path>.mat' and said that was missing
        raise DataError(f"{path}: is a directory, not a UTD-MHAD .mat file")
    try:
        content = loadmat(str(path))
    except Exception as exc:  # scipy raises several types for a damaged file
        raise DataError(f"{path}: not a readable MATLAB .mat file ({exc})") from exc
    if name not in content:
        found = [k for k in content if not k.startswith("__")]
        # the other file of a trial in this one's place: --utd SKELETON INERTIAL
        other = {"d_iner": "d_skel", "d_skel": "d_iner"}.get(name)
        why = ("the files are given as --utd INERTIAL.mat SKELETON.mat, in that order"
               if other in found else "is this a UTD-MHAD file?")
        raise DataError(f"{path}: no variable '{name}' (found: {', '.join(found) or 'none'}); "
                        + why)
    value = np.asarray(content[name])
    # a string, a cell array or a struct in the variable's place raised ValueError; a
    # complex one lost its imaginary part without a word
    if value.dtype.kind not in "iuf":
        raise DataError(f"{path}: {name} holds {_matlab_kind(value)}, not real numbers; "
                        "is this a UTD-MHAD file?")
    return value.astype(float)


def _matlab_kind(value: np.ndarray) -> str:
    kinds = {"U": "text", "S": "text", "c": "complex numbers", "b": "logical values",
             "O": "a cell array", "V": "a struct"}
    return kinds.get(value.dtype.kind, f"values of type {value.dtype}")


def _check_magnitudes(inertial_path: Path, inertial: np.ndarray, skeleton_path: Path,
                      skeleton: np.ndarray) -> None:
    """The bounds imu.csv and kinect.csv are held to: a trial saved in raw counts or in
    millimetres was fused without a word, to a page of nothing or metres across."""
    from handfuse_app.interchange import _ACC_MAX_G, _GYRO_MAX_DPS, _KINECT_MAX_M

    for columns, limit, unit in ((slice(0, 3), _ACC_MAX_G, "g"),
                                 (slice(3, 6), _GYRO_MAX_DPS, "deg/s")):
        peak = float(np.max(np.abs(inertial[:, columns])))
        if peak > limit:
            what = "acceleration" if unit == "g" else "angular rate"
            raise DataError(f"{inertial_path}: d_iner {what} reaches {peak:.4g}, not "
                            f"plausible in {unit} (raw counts?)")
    with np.errstate(invalid="ignore"):
        far = np.nanmax(np.abs(skeleton)) if np.any(np.isfinite(skeleton)) else 0.0
    if far > _KINECT_MAX_M:
        raise DataError(f"{skeleton_path}: d_skel reaches {far:.4g} m from the camera, not "
                        "plausible in metres (millimetres?)")


def load_utd(inertial_path, skeleton_path, *, joint_index: int = RIGHT_WRIST_INDEX) -> Recording:
    inertial_path, skeleton_path = Path(inertial_path), Path(skeleton_path)
    inertial = _load_variable(inertial_path, "d_iner")
    if inertial.ndim != 2 or inertial.shape[1] != 6 or inertial.shape[0] < 10:
        raise DataError(f"{inertial_path}: d_iner has shape {inertial.shape}, expected (n, 6) "
                        "with n >= 10 (acc x,y,z in g, gyro x,y,z in deg/s)")
    skeleton = _load_variable(skeleton_path, "d_skel")
    if skeleton.ndim != 3 or skeleton.shape[:2] != (JOINTS, 3) or skeleton.shape[2] < 4:
        raise DataError(f"{skeleton_path}: d_skel has shape {skeleton.shape}, expected "
                        f"({JOINTS}, 3, frames) with at least 4 frames")
    if not np.all(np.isfinite(inertial)):
        raise DataError(f"{inertial_path}: d_iner contains NaN or infinite values")
    _check_magnitudes(inertial_path, inertial, skeleton_path, skeleton)
    n_imu = inertial.shape[0]
    t_imu = np.arange(n_imu) / IMU_RATE_HZ
    wrist = skeleton[joint_index].T.copy()
    n_frames = wrist.shape[0]
    t_kinect = np.linspace(0.0, t_imu[-1], n_frames)
    state = np.full(n_frames, TRACKED, dtype=np.int8)
    lost = ~np.all(np.isfinite(wrist), axis=1) | np.all(wrist == 0, axis=1)
    state[lost] = 0
    wrist[lost] = np.nan
    if lost.all():  # as kinect.csv: fused, the track sat at the camera, 0 0 0, exit 0
        raise DataError(f"{skeleton_path}: no frame tracks the right wrist (joint "
                        f"{joint_index + 1}: every one NaN or 0 0 0)")
    imu = ImuStream(t_imu, inertial[:, :3].copy(), inertial[:, 3:].copy(),
                    source=str(inertial_path))
    kinect = KinectStream(t_kinect, wrist, state, source=str(skeleton_path))
    name = inertial_path.name.replace("_inertial.mat", "")
    meta = {"format": "utd-mhad", "imu_rate_hz": IMU_RATE_HZ,
            "kinect_rate_hz": (n_frames - 1) / t_imu[-1],
            "timing": "IMU 50 Hz; skeleton frames spread evenly over the IMU span"}
    other = skeleton_path.name.replace("_skeleton.mat", "")
    if name != inertial_path.name and other != skeleton_path.name and other != name:
        # the dataset's own names: aA_sS_tT_inertial.mat with aA_sS_tT_skeleton.mat
        meta["trial_mismatch"] = (f"{inertial_path.name} and {skeleton_path.name} name "
                                  f"different trials ({name} and {other}); the skeleton is "
                                  "spread over the inertial recording's span regardless")
    return Recording(imu, kinect, meta=meta, name=name)
