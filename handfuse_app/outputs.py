"""Checks on output paths, made before any (slow) work: a clear refusal, never a lost file.

A recording is never overwritten, not even with --force: an output that is one of the
command's input files is refused outright.
"""

from __future__ import annotations

import errno
import os
import re
from pathlib import Path
from typing import Optional

from handfuse_app.errors import HandfuseError, UsageError

# What a session directory's loader reads (inputs.load_recording_path, simulation files).
_SESSION_DIR_FILES = ("imu.csv", "kinect.csv", "truth.csv", "meta.json")
_XDF_MAGIC = b"XDF:"


def input_files(args) -> set[Path]:
    """Resolved paths of every file the shared input flags read (see inputs.py)."""
    names = [getattr(args, "imu", None), getattr(args, "kinect", None)]
    names += list(getattr(args, "utd", None) or [])
    session = getattr(args, "session", None)
    files = {Path(n).resolve() for n in names if n}
    if session:
        files |= input_files_of(session)
    return files


def input_files_of(source) -> set[Path]:
    """Resolved paths of the files one session (a directory, an .xdf file, or a UTD-MHAD
    *_inertial.mat with its *_skeleton.mat) is read from."""
    path = Path(source)
    if path.is_dir():
        return {(path / name).resolve() for name in _SESSION_DIR_FILES}
    files = {path.resolve()}
    if path.name.lower().endswith("_inertial.mat"):
        files.add(path.with_name(path.name[: -len("_inertial.mat")] + "_skeleton.mat").resolve())
    return files


def is_recording(path: Path) -> bool:
    """An existing file that holds a recording (see recording_kind)."""
    return recording_kind(path) is not None


def recording_kind(path) -> Optional[str]:
    """What recording an existing file holds, or None: a session file (XDF), one of a
    session directory's files (the recorded or simulated data beside imu.csv), a MATLAB
    file (UTD-MHAD's trials), or a CSV of recorded samples by any name and in any of the
    separators a spreadsheet uses (a lab's alice_t3_imu.csv, imucal's sessions). A symbolic
    link is judged by the file it points to."""
    path = Path(path)
    if not path.is_file():
        return None
    path = path.resolve()
    if path.name in _SESSION_DIR_FILES and (path.parent / "imu.csv").is_file():
        return f"a session's {path.name}"
    try:
        with open(path, "rb") as f:
            top = f.read(_CSV_TOP_BYTES)
    except OSError:
        return None
    if top.startswith(_XDF_MAGIC):
        return "a session file"
    if top.startswith(_MAT_MAGICS):
        return "a MATLAB file"
    return _samples_kind(top)


_MAT_MAGICS = (b"MATLAB", b"\x89HDF")  # MATLAB up to v7, and v7.3 (HDF5)
# What a recording's CSV header or comments carry (DESIGN.md section 4): IMU columns, the
# Kinect's tracking state, or the simulator's ground truth. A trajectory fuse wrote has none.
_IMU_COLUMNS = {"ax", "ay", "az", "gx", "gy", "gz"}
_KINECT_COLUMNS = {"x", "y", "z", "state"}
_TRUTH_COMMENT = "ground truth"
_CSV_TOP_BYTES = 64 * 1024
_CELL_SEPARATORS = re.compile(r"[,;\t|]")


def _samples_kind(top: bytes) -> Optional[str]:
    """'IMU samples', 'Kinect samples' or 'ground truth' where the top of a file reads as
    such a CSV; None otherwise."""
    try:
        text = top.decode("utf-8-sig")
    except UnicodeDecodeError:
        return None
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("#"):
            if stripped[1:].strip().lower().startswith(_TRUTH_COMMENT):
                return "ground truth"
            continue
        if stripped:
            columns = {c.strip().strip('"').lower() for c in _CELL_SEPARATORS.split(stripped)}
            # acc_x / gyr_x and the like: imucal's sessions, other loggers
            if _IMU_COLUMNS <= columns or (any(c.startswith("acc") for c in columns)
                                           and any(c.startswith("gyr") for c in columns)):
                return "IMU samples"
            return "Kinect samples" if _KINECT_COLUMNS <= columns else None
    return None


def check_output(flag: str, path, *, force: bool, inputs: set[Path] = frozenset(),
                 holds: tuple = ()) -> Path:
    """Refuse an output path that would fail, or destroy something, once written.
    ``holds``: (what, suffixes) for check_name, checked before "file exists": a misnamed
    page.png given --svg was "file exists (use --force ...)", and named so only once
    --force was added."""
    path = Path(path)
    if path.resolve() in inputs:
        raise UsageError(f"{flag} {path}: is one of the inputs (a recording is never "
                         "overwritten, not even with --force)")
    kind = recording_kind(path)
    if kind is not None:
        raise UsageError(f"{flag} {path}: holds a recording ({kind}; a recording is never "
                         "overwritten, not even with --force)")
    if path.is_file() and not os.stat(path).st_mode & 0o222:
        # the rename replaced it, protection and all (and root passes any check)
        raise UsageError(f"{flag} {path}: is write-protected (not overwritten, not even "
                         "with --force)")
    if path.is_dir():
        raise UsageError(f"{flag} {path}: is a directory (give a file name)")
    if holds:
        check_name(flag, path, *holds)
    if not path.parent.is_dir():
        if path.parent.exists():
            raise UsageError(f"{flag} {path}: {path.parent} is a file, not a directory")
        raise UsageError(f"{flag} {path}: directory {path.parent} does not exist")
    if path.exists() and not force:
        raise UsageError(f"{flag} {path}: file exists (use --force to overwrite)")
    check_writable(flag, path)
    return path


def check_writable(flag: str, path) -> None:
    """Refuse a directory no file can be made in (/proc, a read-only disk), before the work:
    its permission bits do not tell (root passes them), and found only when writing, an
    export had written its other outputs by then and a recording went on without its live
    page. Probed as replace_safely writes: a temporary file beside the (link's target)
    file. A full disk is the machine's failure (exit 1), as in write_error."""
    import tempfile

    path = Path(path)
    if path.exists() and not path.is_file():  # a device or FIFO is written into
        return
    target = path.resolve() if path.is_symlink() else path
    try:
        fd, probe = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.")
    except OSError as exc:
        reason = exc.strerror or str(exc)
        if exc.errno in (errno.ENOSPC, errno.EDQUOT):
            raise HandfuseError(f"{flag} {path}: cannot make a file there ({reason})") from exc
        raise UsageError(f"{flag} {path}: cannot write there ({reason})") from exc
    os.close(fd)
    os.unlink(probe)


def replace_safely(path, write) -> None:
    """Call write(p) for a temporary file renamed over path, so a failed write leaves no half
    file and keeps the old one; or straight into path when that is not a regular file (a
    device such as /dev/stdout, a FIFO), which a rename would replace with a file. A
    symbolic link's target is written; the link stays."""
    path = Path(path)
    if path.exists() and not path.is_file():  # (through any link) a device, a FIFO
        write(path)
        return
    target = path.resolve() if path.is_symlink() else path
    tmp = target.with_name(f".{target.name}.tmp{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_trajectory_output(path: Path, result, *, command: str, trajectory=None,
                            what: str = "") -> None:
    """The fused trajectory CSV (or another trajectory of the result, named by what in
    the comment line), written by replace_safely."""
    from handfuse_app.interchange import (IMU_ONLY_FRAME, KINECT_FRAME,
                                          trajectory_columns_comment, write_trajectory_csv)
    from handfuse_app.report import pipeline_file

    source = pipeline_file(result.pipeline)
    comments = (f"handfuse {command}, pipeline {result.pipeline.name}"
                + ("" if source is None else f" from {source}")
                + f", mode {result.signals.mode}" + (f", {what}" if what else ""),)
    truth = getattr(result.recording, "truth", None)
    if truth is not None and len(truth.t_s):  # a simulated session: evaluate checks it
        from handfuse_app.source_truth import comment

        comments += (comment(truth),)
    trajectory = result.trajectory if trajectory is None else trajectory
    # the header's names are a contract and carry no units: a reader finds them here
    frame = KINECT_FRAME if getattr(result.recording, "kinect", None) is not None \
        else IMU_ONLY_FRAME
    comments += (trajectory_columns_comment(trajectory, frame=frame),)
    try:
        replace_safely(path, lambda p: write_trajectory_csv(p, trajectory, comments=comments))
    except OSError as exc:  # named as the user gave it, not the temporary file
        raise write_error(path, "CSV", exc) from exc


def write_error(path, what: str, exc: OSError) -> HandfuseError:
    """One line for an output that could not be written: a full disk or a file-size limit
    is a failure of the machine (exit 1), anything else a path that cannot be written
    (exit 2)."""
    reason = exc.strerror or str(exc)
    if exc.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT):
        return HandfuseError(f"{path}: writing the {what} file failed ({reason})")
    return UsageError(f"{path}: cannot write the {what} file ({reason})")


def check_name(flag: str, path, what: str, suffixes: tuple = ()) -> None:
    """An output holding ``what`` (CSV, PNG, XDF ...) is named with one of ``suffixes``
    (default: .what), as other programs pick the format by the name (PNG bytes in page.jpg
    mislead them); a device or FIFO (/dev/stdout) is written into whatever its name."""
    path = Path(path)
    suffixes = suffixes or (f".{what.lower()}",)
    if path.exists() and not path.is_file():
        return
    if path.suffix.lower() not in suffixes:
        raise UsageError(f"{flag} {path}: the file would hold {what}; name it "
                         f"{path.with_suffix(suffixes[0])}")
