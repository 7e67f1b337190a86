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
from handfuse_app.interchange import (read_imu_csv, read_kinect_csv, write_imu_csv,
                                      write_kinect_csv)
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
    path = Path(path)
    try:
        # -sig: a byte-order mark (a spreadsheet's save) is no part of the first line, as
        # for imu.csv and kinect.csv; it hid the header: "missing column(s) t, x, y, z, pen"
        lines = path.read_text(encoding="utf-8-sig").splitlines()
    except FileNotFoundError as exc:
        raise DataError(f"{path}: no such file") from exc
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not a text CSV file ({exc.reason})") from exc
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    normal = None
    start = 0
    while start < len(lines) and (not lines[start].strip() or lines[start].startswith("#")):
        text = lines[start].lstrip("# ").strip()
        if text.startswith(_NORMAL_TAG):
            try:
                normal = np.array([float(c) for c in text[len(_NORMAL_TAG):].split(",")])
            except ValueError as exc:
                raise DataError(f"{path}: line {start + 1}: bad plane_normal comment") from exc
        start += 1
    if start >= len(lines):
        raise DataError(f"{path}: empty file (no header row)")
    header = [h.strip() for h in lines[start].split(",")]
    missing = [c for c in TRUTH_COLUMNS if c not in header]
    if missing:
        raise DataError(f"{path}: missing column(s) {', '.join(missing)} "
                        f"(expected {','.join(TRUTH_COLUMNS)}[,{','.join(TRUTH_QUAT_COLUMNS)}])")
    try:
        data = np.loadtxt(lines[start + 1:], delimiter=",", ndmin=2)
    except ValueError as exc:
        raise DataError(f"{path}: {' '.join(str(exc).split())}") from exc
    if data.shape[0] == 0:
        raise DataError(f"{path}: no data rows after the header")
    if data.shape[1] != len(header):
        raise DataError(f"{path}: rows have {data.shape[1]} fields, the header has {len(header)}")
    col = {name: data[:, i] for i, name in enumerate(header)}
    t_s = col["t"]
    if np.any(np.diff(t_s) <= 0):
        raise DataError(f"{path}: column 't' must be strictly increasing")
    quat = (np.column_stack([col[c] for c in TRUTH_QUAT_COLUMNS])
            if all(c in col for c in TRUTH_QUAT_COLUMNS) else None)
    return TruthTrack(t_s, np.column_stack([col["x"], col["y"], col["z"]]),
                      col["pen"] > 0.5, quat=quat, plane_normal=normal)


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
    meta = {}
    if (path / "meta.json").exists():
        try:
            meta = json.loads((path / "meta.json").read_text(encoding="utf-8"))
        except ValueError as exc:
            raise DataError(f"{path / 'meta.json'}: not valid JSON ({exc})") from exc
    if truth is not None and truth.plane_normal is None and "plane_normal" in meta:
        truth = TruthTrack(truth.t_s, truth.pos_m, truth.pen_down, truth.quat,
                           np.asarray(meta["plane_normal"], dtype=float))
    return Recording(imu, kinect, truth, meta, name=str(meta.get("name", path.name)))
