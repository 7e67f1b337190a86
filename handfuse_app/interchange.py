"""Interchange CSV files (DESIGN.md section 4, a contract): imu.csv, kinect.csv, trajectory.csv.

Comma-separated, one header row, ``#`` comment lines allowed before it. Readers validate at
the boundary and raise ``DataError`` with one line naming the file, row or column.
"""

from __future__ import annotations

import csv
import io
import math
import sys
from pathlib import Path

import numpy as np

from handfuse_app.errors import DataError, number_text
from handfuse_app.rows import all_finite, any_nonzero, norms
from handfuse_app.samples import ImuStream, KinectStream, Trajectory, NOT_TRACKED

IMU_COLUMNS = ("t", "ax", "ay", "az", "gx", "gy", "gz")
IMU_OPTIONAL = ("mx", "my", "mz", "seq")
KINECT_COLUMNS = ("t", "x", "y", "z", "state")
TRAJECTORY_COLUMNS = ("t", "x", "y", "z")

# Median sample steps beyond these are not a wrist IMU (>= 10 Hz) or a Kinect (>= 2 Hz)
# timed in seconds.
_IMU_MAX_STEP_S = 0.1
_KINECT_MAX_STEP_S = 0.5
# A resting accelerometer reads 1 g; readings whose median magnitude is near 9.81 are m/s^2.
_MS2_MEDIAN_NORM_MIN = 4.0
# Angular rate in rad/s instead of deg/s is not detectable reliably; values above this are
# physically implausible for a wrist in deg/s (the typical board saturates at 500-2000).
_GYRO_MAX_DPS = 5000.0
# ... nor accelerations above this (g: boards saturate at 2-16 g), nor Kinect positions
# farther than this (m: its depth range ends at about 8 m); such a value runs without error
# to a summary blaming the motion
_ACC_MAX_G = 100.0
_KINECT_MAX_M = 20.0


def _read_table(path: Path) -> tuple[list[str], str, int]:
    """Header, the text of the data rows, and the 1-based line number of the header."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError as exc:
        raise DataError(f"{path}: no such file") from exc
    except IsADirectoryError as exc:
        raise DataError(f"{path}: is a directory, expected a CSV file") from exc
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not a text CSV file ({exc.reason})") from exc
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror})") from exc
    lines = text.splitlines()
    header_index = 0
    while header_index < len(lines) and (not lines[header_index].strip()
                                         or lines[header_index].lstrip().startswith("#")):
        header_index += 1
    if header_index >= len(lines):
        raise DataError(f"{path}: empty file (no header row)")
    header = [h.strip() for h in next(csv.reader([lines[header_index]]))]
    body = "\n".join(line for line in lines[header_index + 1:] if line.strip())
    return header, body, header_index + 1


def _data_line(path: Path, header_line: int, index: int) -> int:
    """The 1-based file line of data row `index` (0-based; the blank lines that readers
    skip are no rows). For error messages only: it reads the file again. Counting from the
    header put an error below a blank line on the line above it."""
    seen = -1
    try:
        with open(path, encoding="utf-8-sig", errors="replace") as f:
            for number, line in enumerate(f, start=1):
                if number > header_line and line.strip(" \t\r\n,"):
                    seen += 1
                    if seen == index:
                        return number
    except OSError:
        pass
    return header_line + 1 + index


def _read_header(path: Path) -> tuple[list[str], int]:
    """The header row and its 1-based line number, reading only the top of the file."""
    try:
        with open(path, encoding="utf-8-sig") as f:
            for number, line in enumerate(f, start=1):
                if line.strip() and not line.lstrip().startswith("#"):
                    return [h.strip() for h in next(csv.reader([line]))], number
    except (OSError, UnicodeDecodeError):
        pass  # _read_table says what is wrong
    header, _, header_line = _read_table(path)
    return header, header_line


# a trajectory has t,x,y,z too, as kinect.csv does: its pen column tells them apart
_TRAJECTORY_MARK = TRAJECTORY_COLUMNS + ("pen",)


def csv_kind(path) -> str | None:
    """'imu', 'kinect' or 'trajectory' by the columns of the file's header; None for any
    other CSV, or one that cannot be read (the readers say why). Only a regular file is
    looked into: opening a FIFO waits for a writer that may never come."""
    if not Path(path).is_file():
        return None
    try:
        names = set(_read_header(Path(path))[0])
    except DataError:
        return None
    for kind, columns in (("trajectory", _TRAJECTORY_MARK),
                          ("imu", IMU_COLUMNS), ("kinect", KINECT_COLUMNS)):
        if set(columns) <= names:
            return kind
    return None


# From this much text on, the compiled parser (handfuse_app.csv_numbers) reads the rows;
# below it numpy's reader is quicker than importing numba for it (0.5-0.9 s)
_COMPILED_PARSER_BYTES = 8_000_000


def _compiled_parser_pays(n_bytes: int) -> bool:
    """Whether to read n_bytes of rows with the compiled parser: a long file, or any once
    numba is loaded (a session's kinect.csv after its long imu.csv)."""
    return n_bytes >= _COMPILED_PARSER_BYTES or "numba" in sys.modules


def _data_bytes(path: Path, header_line: int) -> memoryview | None:
    """The file's bytes after its first header_line lines (None: it has no more)."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    start = 0
    for _ in range(header_line):
        start = data.find(b"\n", start) + 1
        if start == 0:
            return None
    return memoryview(data)[start:]  # not a copy of an hour's 54 MB


def _fast_file_matrix(path: Path, header_line: int, index: dict[str, int],
                      width: int) -> np.ndarray | None:
    """The data rows read straight from the file by the compiled parser, or where it gives
    up, by numpy's C reader (no text copy of a long recording in Python); None when
    anything is irregular."""
    import warnings

    table = None
    if _compiled_parser_pays(path.stat().st_size):
        from handfuse_app.csv_numbers import parse_rows

        data = _data_bytes(path, header_line)
        table = parse_rows(data, width) if data else None
    if table is None:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "no data": the careful parser says it
                table = np.loadtxt(path, delimiter=",", ndmin=2, dtype=float, comments=None,
                                   skiprows=header_line, encoding="utf-8-sig")
        except (ValueError, UnicodeDecodeError, OSError):
            return None
    if table.shape[0] == 0 or table.shape[1] != width:
        return None
    out = table[:, list(index.values())] if list(index.values()) != list(range(width)) \
        else table
    return out if np.all(np.isfinite(out)) else None


def _columns(path: Path, header: list[str], required: tuple[str, ...],
             optional: tuple[str, ...] = ()) -> dict[str, int]:
    missing = [c for c in required if c not in header]
    if missing:
        raise DataError(f"{path}: missing column(s) {', '.join(missing)} "
                        f"(header is: {','.join(header)}; expected {','.join(required)})"
                        + _header_hint(header, missing))
    duplicated = sorted({c for c in header if header.count(c) > 1})
    if duplicated:
        raise DataError(f"{path}: column(s) {', '.join(duplicated)} appear more than once")
    return {c: header.index(c) for c in required + optional if c in header}


# what a spreadsheet's export may separate its cells with instead
_OTHER_SEPARATORS = (";", "\t", "|", " ")


def _header_hint(header: list[str], missing: list[str]) -> str:
    """Why columns that seem to be there are missing: the header is separated by another
    character (a spreadsheet's 't;ax;ay;...' is one column), or its names are not lower
    case ('T,AX,...'); '' when neither finds a missing column."""
    hints = []
    cells = header
    for separator in _OTHER_SEPARATORS:
        split = [name.strip() for cell in header for name in cell.split(separator)]
        if any(separator in cell for cell in header) and \
                any(c in split or c in (n.lower() for n in split) for c in missing):
            hints.append(f"the header is separated by {separator!r}, not ','")
            cells = split
            break
    if any(c not in cells and c in (n.lower() for n in cells) for c in missing):
        hints.append("column names are lower case")
    # another file of a session given in this one's place (kinect.csv as --imu or TRUTH)
    names = {n.lower() for n in cells}
    for kind, columns in (("an IMU file's", IMU_COLUMNS), ("a Kinect file's", KINECT_COLUMNS)):
        if set(columns) <= names and not set(missing) <= names:
            hints.append(f"the header is {kind} ({','.join(columns)})")
    if set(_TRAJECTORY_MARK) <= names and "pen" not in missing:
        hints.append("the file is a fused trajectory (what fuse writes), not a recording")
    return "".join(f"; {hint}" for hint in hints)


def _fast_matrix(body: str, index: dict[str, int], width: int,
                 allow_empty: tuple[str, ...]) -> np.ndarray | None:
    """All rows parsed by numpy's C reader, or None when anything is irregular (then the
    row-by-row parser runs and names the bad row)."""
    if not body.strip():
        return None
    if _compiled_parser_pays(len(body)):
        from handfuse_app.csv_numbers import parse_rows

        table = parse_rows(body.encode("utf-8"), width, empty_as_nan=bool(allow_empty))
        if table is not None:
            return _checked_columns(table, index, allow_empty)
    if allow_empty:  # empty cells read as NaN
        body = body.replace(",,", ",nan,").replace(",,", ",nan,").replace(",\n", ",nan\n")
        if body.endswith(","):
            body += "nan"
    try:
        table = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2, dtype=float,
                           comments=None)
    except ValueError:
        return None
    if table.shape[1] != width:
        return None
    return _checked_columns(table, index, allow_empty)


def _checked_columns(table: np.ndarray, index: dict[str, int],
                     allow_empty: tuple[str, ...]) -> np.ndarray | None:
    """The named columns of table, or None where one that must be is not finite."""
    out = table[:, [index[name] for name in index]]
    empty_ok = [name in allow_empty for name in index]
    finite = np.isfinite(out)
    if not np.all(finite | np.array(empty_ok)[None, :]):
        return None
    return out


def _parse_matrix(path: Path, rows: list[list[str]], index: dict[str, int], header_line: int,
                  width: int, *, allow_empty: tuple[str, ...] = (), body: str | None = None
                  ) -> np.ndarray:
    if body is not None:
        fast = _fast_matrix(body, index, width, allow_empty)
        if fast is not None:
            return fast
    if rows is None:
        rows = [row for row in csv.reader(io.StringIO(body)) if row and any(c.strip() for c in row)]
    names = list(index)
    out = np.empty((len(rows), len(names)))
    for r, row in enumerate(rows):
        if len(row) != width:
            line = _data_line(path, header_line, r)
            raise DataError(f"{path}: row {line} has {len(row)} fields, the header has {width}")
        for c, name in enumerate(names):
            cell = row[index[name]].strip()
            if cell == "" and name in allow_empty:
                out[r, c] = math.nan
                continue
            try:
                value = float(cell)
            except ValueError:
                raise DataError(f"{path}: row {_data_line(path, header_line, r)}, column "
                                f"'{name}': '{cell}' is not a number") from None
            if not math.isfinite(value) and name not in allow_empty:
                raise DataError(f"{path}: row {_data_line(path, header_line, r)}, column "
                                f"'{name}': value is {cell}")
            out[r, c] = value
    return out


def _check_times(path: Path, t_s: np.ndarray, header_line: int) -> None:
    if t_s.size == 0:
        raise DataError(f"{path}: no data rows after the header")
    steps = np.diff(t_s)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        row = _data_line(path, header_line, int(bad[0]) + 1)
        what = "duplicate" if steps[bad[0]] == 0 else "decreasing"
        raise DataError(f"{path}: row {row}, column 't': {what} timestamp {float(t_s[bad[0] + 1]):g} "
                        f"(t must be strictly increasing seconds)")


def _check_seconds(path: Path, t_s: np.ndarray, *, max_step_s: float, what: str) -> None:
    """A median step far longer than the device's sample period means the times are not
    in seconds (milliseconds are the usual mistake)."""
    if t_s.size < 3:
        return
    step = float(np.median(np.diff(t_s)))
    if step > max_step_s:
        raise DataError(f"{path}: column 't': {what} samples are {step:g} apart (median); t must "
                        f"be in seconds (milliseconds? divide by 1000)")


def read_table_columns(path, required: tuple[str, ...], optional: tuple[str, ...] = ()
                       ) -> dict[str, np.ndarray]:
    """The named columns of a CSV with a 't' column (comment lines before the header are
    skipped), each cell checked: a bad one is named by its row and column, and t must be
    strictly increasing."""
    path = Path(path)
    header, header_line = _read_header(path)
    index = _columns(path, header, required, optional)
    data = _fast_file_matrix(path, header_line, index, len(header))
    if data is None:  # something is irregular: the careful parser names the row
        header, body, header_line = _read_table(path)
        data = _parse_matrix(path, None, index, header_line, len(header), body=body)
    col = {n: data[:, i] for i, n in enumerate(index)}
    _check_times(path, col["t"], header_line)
    return col


def read_imu_csv(path) -> ImuStream:
    path = Path(path)
    col = read_table_columns(path, IMU_COLUMNS, IMU_OPTIONAL)
    t_s = col["t"].copy()
    _check_seconds(path, t_s, max_step_s=_IMU_MAX_STEP_S, what="IMU")
    acc_g = np.column_stack([col["ax"], col["ay"], col["az"]])
    gyro_dps = np.column_stack([col["gx"], col["gy"], col["gz"]])
    over = np.flatnonzero(any_nonzero(np.abs(acc_g) > _ACC_MAX_G))
    if over.size:
        raise DataError(f"{path}: columns ax,ay,az reach "
                        f"{number_text(np.max(np.abs(acc_g[over[0]])), 3)} "
                        f"at t = {t_s[over[0]]:.3f} s, not plausible in g (raw counts?)")
    norm = np.median(norms(acc_g))
    if norm > _MS2_MEDIAN_NORM_MIN:
        raise DataError(f"{path}: columns ax,ay,az look like m/s^2 (median |a| = {norm:.2f}); "
                        "imu.csv wants acceleration in g (divide by 9.80665)")
    peak = float(np.max(np.abs(gyro_dps)))
    if peak > _GYRO_MAX_DPS:
        raise DataError(f"{path}: columns gx,gy,gz reach {peak:.0f}, not plausible in deg/s "
                        "(raw counts?)")
    mag = None
    if all(c in col for c in ("mx", "my", "mz")):
        mag = np.column_stack([col["mx"], col["my"], col["mz"]])
    seq = col["seq"].astype(np.int64) if "seq" in col else None
    return ImuStream(t_s, acc_g, gyro_dps, mag, seq, source=str(path))


def read_kinect_csv(path) -> KinectStream:
    path = Path(path)
    header, body, header_line = _read_table(path)
    index = _columns(path, header, KINECT_COLUMNS)
    data = _parse_matrix(path, None, index, header_line, len(header),
                         allow_empty=("x", "y", "z"), body=body)
    t_s = data[:, 0].copy()
    _check_times(path, t_s, header_line)
    _check_seconds(path, t_s, max_step_s=_KINECT_MAX_STEP_S, what="Kinect")
    pos_m = data[:, 1:4].copy()
    state_raw = data[:, 4]
    bad_state = np.flatnonzero(~np.isin(state_raw, (0, 1, 2)))
    if bad_state.size:
        row = _data_line(path, header_line, int(bad_state[0]))
        raise DataError(f"{path}: row {row}, column 'state': {float(state_raw[bad_state[0]]):g} "
                        "is not 0 (NotTracked), 1 (Inferred) or 2 (Tracked)")
    state = state_raw.astype(np.int8)
    missing = (state > NOT_TRACKED) & ~all_finite(pos_m)
    if missing.any():
        row = _data_line(path, header_line, int(np.flatnonzero(missing)[0]))
        raise DataError(f"{path}: row {row}: state is tracked but x,y,z are empty or not finite")
    far = np.flatnonzero(any_nonzero(np.abs(np.nan_to_num(pos_m)) > _KINECT_MAX_M)
                         & (state > NOT_TRACKED))
    if far.size:
        row = _data_line(path, header_line, int(far[0]))
        raise DataError(f"{path}: row {row}: x,y,z "
                        f"{number_text(np.max(np.abs(pos_m[far[0]])), 3)} m from "
                        "the camera, not plausible in metres (millimetres?)")
    pos_m[state == NOT_TRACKED] = np.nan
    if not np.any(state > NOT_TRACKED):
        raise DataError(f"{path}: no tracked sample (every row has state 0)")
    span = np.nanmax(np.abs(pos_m))
    if span > 20.0:
        raise DataError(f"{path}: positions reach {span:.0f}; kinect.csv wants metres "
                        "(millimetres?)")
    return KinectStream(t_s, pos_m, state, source=str(path))


def _write_rows(path: Path, header: list[str], columns: list[np.ndarray], formats: list[str],
                comments: tuple[str, ...] = ()) -> None:
    table = np.column_stack(columns) if columns else np.empty((0, 0))
    with open(path, "w", encoding="utf-8", newline="\n") as out:
        for comment in comments:
            out.write(f"# {comment}\n")
        out.write(",".join(header) + "\n")
        row_format = ",".join(formats) + "\n"
        for row in table:
            out.write((row_format % tuple(row)).replace("nan", ""))


def write_imu_csv(path, imu: ImuStream, *, comments: tuple[str, ...] = ()) -> None:
    header = list(IMU_COLUMNS)
    columns = [imu.t_s[:, None], imu.acc_g, imu.gyro_dps]
    formats = ["%.6f"] + ["%.6f"] * 6
    if imu.mag is not None:
        header += ["mx", "my", "mz"]
        columns.append(imu.mag)
        formats += ["%.4f"] * 3
    if imu.seq is not None:
        header.append("seq")
        columns.append(imu.seq[:, None])
        formats.append("%d")
    _write_rows(Path(path), header, columns, formats, comments)


def write_kinect_csv(path, kinect: KinectStream, *, comments: tuple[str, ...] = ()) -> None:
    _write_rows(Path(path), list(KINECT_COLUMNS),
                [kinect.t_s[:, None], kinect.pos_m, kinect.state[:, None]],
                ["%.6f", "%.6f", "%.6f", "%.6f", "%d"], comments)


def _trajectory_layout(trajectory: Trajectory) -> tuple[list[str], list[np.ndarray], list[str]]:
    """Header, column blocks and formats of a trajectory CSV: t,x,y,z first, then
    qw,qx,qy,qz, sx,sy,sz, pen and extra columns when present."""
    header = list(TRAJECTORY_COLUMNS)
    columns = [trajectory.t_s[:, None], trajectory.pos_m]
    formats = ["%.6f", "%.6f", "%.6f", "%.6f"]
    if trajectory.quat is not None:
        header += ["qw", "qx", "qy", "qz"]
        columns.append(trajectory.quat)
        formats += ["%.7f"] * 4
    if trajectory.sigma_m is not None:
        header += ["sx", "sy", "sz"]
        columns.append(trajectory.sigma_m)
        formats += ["%.6f"] * 3
    if trajectory.pen is not None:
        header.append("pen")
        columns.append(trajectory.pen.astype(np.int8)[:, None])
        formats.append("%d")
    for name, values in trajectory.extra.items():
        header.append(name)
        columns.append(np.asarray(values, dtype=float)[:, None])
        formats.append("%.6g")
    return header, columns, formats


def write_trajectory_csv(path, trajectory: Trajectory, *, comments: tuple[str, ...] = ()) -> None:
    """t,x,y,z first, then qw,qx,qy,qz, sx,sy,sz, pen and extra columns when present."""
    header, columns, formats = _trajectory_layout(trajectory)
    _write_rows(Path(path), header, columns, formats, comments)


KINECT_FRAME = "Kinect camera space (x to the sensor's left, y up, z away from it)"
IMU_ONLY_FRAME = "IMU dead reckoning from where it started (no Kinect placed it)"
# What each column a pipeline writes holds, for the comment line above the header: the
# header's names are a contract (DESIGN.md section 4) and carry no units. An extra column
# not listed here is named without a unit.
_COLUMN_MEANINGS = {
    "t": "t s, on the recording's clock",
    "qw": "qw,qx,qy,qz IMU orientation, sensor body to IMU earth (Hamilton, scalar first)",
    "sx": "sx,sy,sz m, standard deviations of x,y,z",
    "pen": "pen 1 down, 0 up",
    "height_m": "height_m m off the writing surface along the page's normal (+: lifted)",
}


def trajectory_columns_comment(trajectory: Trajectory, *, frame: str = KINECT_FRAME) -> str:
    """The comment line (without '# ') giving the unit and meaning of each column a
    trajectory CSV of this trajectory holds, positions in ``frame``."""
    header, _, _ = _trajectory_layout(trajectory)
    empty = "" if np.all(np.isfinite(trajectory.pos_m)) else ", empty where not known yet"
    parts = []
    for name in header:
        if name == "x":
            parts.append(f"x,y,z m, {frame}{empty}")
        elif name in _COLUMN_MEANINGS:
            parts.append(_COLUMN_MEANINGS[name])
        elif name not in TRAJECTORY_COLUMNS + ("qx", "qy", "qz", "sy", "sz"):
            parts.append(name)
    return "columns: " + "; ".join(parts)


def read_trajectory_csv(path) -> Trajectory:
    path = Path(path)
    header, body, header_line = _read_table(path)
    known = ("qw", "qx", "qy", "qz", "sx", "sy", "sz", "pen")
    extra_names = tuple(h for h in header if h not in TRAJECTORY_COLUMNS + known)
    index = _columns(path, header, TRAJECTORY_COLUMNS, known + extra_names)
    # x,y,z are empty where the position is not known (live mode, before the first
    # Kinect frame reached the filter)
    data = _parse_matrix(path, None, index, header_line, len(header),
                         allow_empty=("x", "y", "z") + known + extra_names, body=body)
    col = {n: data[:, i] for i, n in enumerate(index)}
    _check_times(path, col["t"], header_line)
    stack = lambda names: (np.column_stack([col[n] for n in names])  # noqa: E731
                           if all(n in col for n in names) else None)
    pen = np.nan_to_num(col["pen"]) > 0.5 if "pen" in col else None
    return Trajectory(col["t"].copy(), stack(("x", "y", "z")), stack(("qw", "qx", "qy", "qz")),
                      stack(("sx", "sy", "sz")), pen, {n: col[n] for n in extra_names})
