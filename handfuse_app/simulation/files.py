"""A simulated session on disk: imu.csv, kinect.csv, truth.csv, meta.json in one directory.

truth.csv: ``t,x,y,z,pen,qw,qx,qy,qz`` (seconds, metres in the Kinect frame, 1 = pen down,
the true orientation body -> IMU earth), one row per IMU sample; a ``# plane_normal=...``
comment carries the writing-plane normal.
"""

from __future__ import annotations

import json
import os
import secrets
import stat
from pathlib import Path

import numpy as np

from handfuse_app.errors import DataError, HandfuseError, UsageError
from handfuse_app.interchange import (read_imu_csv, read_kinect_csv, read_table_columns,
                                      write_imu_csv, write_kinect_csv)
from handfuse_app.samples import Recording, TruthTrack

TRUTH_COLUMNS = ("t", "x", "y", "z", "pen")
TRUTH_QUAT_COLUMNS = ("qw", "qx", "qy", "qz")
_NORMAL_TAG = "plane_normal="


def write_truth_csv(path, truth: TruthTrack) -> None:
    header = list(TRUTH_COLUMNS)
    columns = [truth.t_s[:, None], truth.pos_m, truth.pen_down.astype(float)[:, None]]
    formats = ["%.6f", "%.7f", "%.7f", "%.7f", "%d"]
    if truth.quat is not None:
        header += list(TRUTH_QUAT_COLUMNS)
        columns.append(truth.quat)
        formats += ["%.9f"] * 4
    comments = ["ground truth written by handfuse simulate"]
    if truth.plane_normal is not None:
        comments.append(_NORMAL_TAG + ",".join(f"{c + 0.0:.9f}" for c in truth.plane_normal))
    np.savetxt(path, np.column_stack(columns), fmt=formats, delimiter=",",
               header="\n".join(f"# {c}" for c in comments) + "\n" + ",".join(header),
               comments="")


def read_truth_csv(path) -> TruthTrack:
    # the careful CSV reader of imu.csv: a bad cell named by row and column ("could not
    # convert string '' to float64" was numpy's), a NaN refused, a byte-order mark read
    col = read_table_columns(path, TRUTH_COLUMNS, TRUTH_QUAT_COLUMNS)
    quat = (np.column_stack([col[c] for c in TRUTH_QUAT_COLUMNS])
            if all(c in col for c in TRUTH_QUAT_COLUMNS) else None)
    return TruthTrack(col["t"].copy(), np.column_stack([col["x"], col["y"], col["z"]]),
                      col["pen"] > 0.5, quat=quat, plane_normal=_plane_normal(Path(path)))


def _plane_normal(path: Path):
    """The '# plane_normal=...' comment above the header, if there is one."""
    with open(path, encoding="utf-8-sig") as f:  # read_table_columns read it already
        for number, line in enumerate(f, start=1):
            text = line.strip()
            if text and not text.startswith("#"):
                return None
            text = text.lstrip("# ").strip()
            if text.startswith(_NORMAL_TAG):
                try:
                    return np.array([float(c) for c in text[len(_NORMAL_TAG):].split(",")])
                except ValueError as exc:
                    raise DataError(f"{path}: line {number}: bad plane_normal comment") from exc
    return None


SESSION_FILES = ("imu.csv", "kinect.csv", "truth.csv", "meta.json")


def write_session_dir(path, recording: Recording) -> Path:
    """Write the session files into a new (or empty) directory and return its path.

    The files go into a hidden sibling first, renamed into place once all are written, so
    an interrupted run never leaves a half session that would read back as a whole one.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UsageError(f"--out {path}: is a file; a session is written into a new or empty "
                         "directory (refusing to overwrite)")
    if path.exists() and any(path.iterdir()):
        raise UsageError(f"--out {path}: already exists and is not an empty directory "
                         "(refusing to overwrite)")
    # through a symlink to an empty directory: replace the directory, keep the link
    target = path.resolve() if path.is_symlink() else path
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        partial = target.parent / f".{target.name}.{os.getpid()}-{secrets.token_hex(4)}.partial"
        os.mkdir(partial)  # fails rather than reuse an existing name
    except OSError as exc:
        raise UsageError(f"--out {path}: cannot create the directory ({exc.strerror})") from exc
    try:
        if target.is_dir():  # the empty directory replaced keeps its permissions
            os.chmod(partial, stat.S_IMODE(target.stat().st_mode))
        try:
            _write_files(partial, recording)
        except OSError as exc:  # a full disk, say: not bad input, but still one line
            raise HandfuseError(f"--out {path}: writing the session failed "
                                f"({exc.strerror or exc}); nothing was written there") from exc
        _move_into_place(partial, target, shown=path)
    except BaseException:
        _remove_partial(partial)
        raise
    return path


def _write_files(directory: Path, recording: Recording) -> None:
    comment = (f"simulated by handfuse: {recording.name}",)
    if recording.imu is not None:
        write_imu_csv(directory / "imu.csv", recording.imu, comments=comment)
    if recording.kinect is not None:
        write_kinect_csv(directory / "kinect.csv", recording.kinect, comments=comment)
    if recording.truth is not None:
        write_truth_csv(directory / "truth.csv", recording.truth)
    (directory / "meta.json").write_text(json.dumps(recording.meta, indent=1) + "\n",
                                         encoding="utf-8")


def _move_into_place(partial: Path, target: Path, *, shown: Path) -> None:
    """rename(2) replaces an empty directory and refuses a non-empty one, so nothing that
    appeared at ``target`` meanwhile can be lost; where rename will not replace a directory
    at all (Windows), rmdir it first: rmdir too removes only an empty directory."""
    try:
        os.rename(partial, target)
        return
    except OSError as exc:
        if not (isinstance(exc, FileExistsError) and target.is_dir()):
            raise _not_placed(shown, exc) from exc
    try:
        os.rmdir(target)
        os.rename(partial, target)
    except OSError as exc:
        raise _not_placed(shown, exc) from exc


def _not_placed(shown: Path, exc: OSError) -> UsageError:
    return UsageError(f"--out {shown}: cannot put the session in place ({exc.strerror or exc}); "
                      "was something written there meanwhile?")


def _remove_partial(partial: Path) -> None:
    """Remove only what this run wrote; anything else keeps the directory (and is kept)."""
    for name in SESSION_FILES:
        try:
            (partial / name).unlink()
        except OSError:
            pass
    try:
        partial.rmdir()
    except OSError:
        pass


def load_session_dir(path) -> Recording:
    """Read a session directory back; truth.csv and meta.json are optional."""
    path = Path(path)
    if not path.is_dir():
        raise DataError(f"{path}: not a session directory")
    imu = read_imu_csv(path / "imu.csv") if (path / "imu.csv").exists() else None
    kinect = read_kinect_csv(path / "kinect.csv") if (path / "kinect.csv").exists() else None
    if imu is None and kinect is None:
        raise DataError(f"{path}: neither imu.csv nor kinect.csv is in the directory")
    truth = read_truth_csv(path / "truth.csv") if (path / "truth.csv").exists() else None
    meta = _read_meta(path / "meta.json") if (path / "meta.json").exists() else {}
    if truth is not None and truth.plane_normal is None and "plane_normal" in meta:
        truth = TruthTrack(truth.t_s, truth.pos_m, truth.pen_down, truth.quat,
                           _meta_normal(path / "meta.json", meta["plane_normal"]))
    return Recording(imu, kinect, truth, meta, name=str(meta.get("name", path.name)))


def _read_meta(path: Path) -> dict:
    """meta.json as the mapping the simulator writes; a list there, or meta.json a
    directory, ended in a traceback (AttributeError, IsADirectoryError)."""
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except ValueError as exc:
        raise DataError(f"{path}: not valid JSON ({exc})") from exc
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    if not isinstance(meta, dict):
        raise DataError(f"{path}: not a JSON object ({{...}}), as the simulator writes")
    return meta


def _meta_normal(path: Path, value) -> np.ndarray:
    try:
        normal = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        normal = None
    if normal is None or normal.shape != (3,) or not np.all(np.isfinite(normal)) \
            or not np.any(normal):
        raise DataError(f"{path}: plane_normal is {json.dumps(value)[:40]}, not three "
                        "finite numbers")
    return normal
