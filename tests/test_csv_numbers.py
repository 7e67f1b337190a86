"""The compiled CSV row parser: numpy's numbers bit for bit, or it gives up."""

import io

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from handfuse_app import interchange
from handfuse_app.csv_numbers import parse_rows
from handfuse_app.errors import DataError

# the formats recordings come in: handfuse's own (%.6f, %.9f), a logger's %g or %e, repr
_FORMATS = ("{:.6f}", "{:.9f}", "{:.3f}", "{:g}", "{:.10g}", "{:e}", "{:.17g}", "{!r}", "{:.0f}")


def _numpy(text: str) -> np.ndarray:
    return np.loadtxt(io.StringIO(text), delimiter=",", ndmin=2, comments=None)


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


@settings(max_examples=300, deadline=None)
@given(values=st.lists(st.floats(min_value=-1e7, max_value=1e7, allow_nan=False,
                                 allow_subnormal=False), min_size=1, max_size=40),
       width=st.integers(1, 8), fmt=st.sampled_from(_FORMATS),
       line_end=st.sampled_from(["\n", "\r\n"]), final_newline=st.booleans())
def test_the_numbers_are_numpys_to_the_bit(values, width, fmt, line_end, final_newline):
    values = values[: max(width, len(values) // width * width)]
    values += [0.0] * (-len(values) % width)
    rows = [values[i:i + width] for i in range(0, len(values), width)]
    text = line_end.join(",".join(fmt.format(v) for v in row) for row in rows)
    text += line_end if final_newline else ""
    got = parse_rows(text.encode(), width)
    if got is None:  # allowed only where the value is not exact to compute
        assert fmt in ("{:.17g}", "{!r}", "{:e}", "{:.10g}", "{:g}") or \
            max(abs(v) for v in values) >= 1e6, text
        return
    assert _same_bits(got, _numpy(text))


@pytest.mark.parametrize("fmt", ["{:.6f}", "{:.9f}"])
def test_handfuses_own_formats_are_never_given_up(fmt):
    rng = np.random.default_rng(3)
    table = rng.normal(0.0, 100.0, size=(500, 7))
    text = "\n".join(",".join(fmt.format(v) for v in row) for row in table) + "\n"
    got = parse_rows(text.encode(), 7)
    assert got is not None and _same_bits(got, _numpy(text))


@pytest.mark.parametrize("text", [
    "nan,1\n", "inf,1\n", "1, 2\n", " 1,2\n", "1,2\n\n3,4\n", "1,2,3\n", "1\n", "-,2\n",
    ".,2\n", "1e,2\n", "1e400,2\n", "0.12345678901234567,2\n", "1;2\n", "1,2 \n",
    "\u00b51,2\n", "1,,\n", "0x10,2\n", "1,2\n3\n"])
def test_what_it_does_not_read_it_gives_up(text):
    assert parse_rows(text.encode("utf-8"), 2) is None


def test_empty_cells_are_nan_where_asked():
    got = parse_rows(b"1,,3\n,2,\r\n", 3, empty_as_nan=True)
    assert np.array_equal(got, [[1, np.nan, 3], [np.nan, 2, np.nan]], equal_nan=True)
    assert parse_rows(b"1,-,3\n", 3, empty_as_nan=True) is None
    assert parse_rows(b"1,,3\n", 3) is None


def _session_files(tmp_path):
    from handfuse_app.simulator import simulate_session

    rec = simulate_session(shape="words", seed=4, n_random_outages=2, duration_s=12.0)
    assert np.any(~np.isfinite(rec.kinect.pos_m))  # empty cells in kinect.csv
    interchange.write_imu_csv(tmp_path / "imu.csv", rec.imu)
    interchange.write_kinect_csv(tmp_path / "kinect.csv", rec.kinect)
    return tmp_path / "imu.csv", tmp_path / "kinect.csv"


def _read_with(monkeypatch, compiled: bool, imu_path, kinect_path):
    monkeypatch.setattr(interchange, "_compiled_parser_pays", lambda n_bytes: compiled)
    return interchange.read_imu_csv(imu_path), interchange.read_kinect_csv(kinect_path)


def test_a_session_reads_the_same_with_either_parser(tmp_path, monkeypatch):
    imu_path, kinect_path = _session_files(tmp_path)
    (imu_c, kin_c), (imu_n, kin_n) = (_read_with(monkeypatch, flag, imu_path, kinect_path)
                                      for flag in (True, False))
    for a, b in ((imu_c.t_s, imu_n.t_s), (imu_c.acc_g, imu_n.acc_g),
                 (imu_c.gyro_dps, imu_n.gyro_dps), (kin_c.t_s, kin_n.t_s)):
        assert _same_bits(a, b)
    assert np.array_equal(imu_c.seq, imu_n.seq) and np.array_equal(kin_c.state, kin_n.state)
    assert np.array_equal(kin_c.pos_m, kin_n.pos_m, equal_nan=True)


def test_a_bad_cell_is_named_as_before_on_the_compiled_path(tmp_path, monkeypatch):
    imu_path, _ = _session_files(tmp_path)
    lines = imu_path.read_text().splitlines()
    bad_line = len(lines) - 3
    cells = lines[bad_line].split(",")
    cells[2] = "0.1x"
    lines[bad_line] = ",".join(cells)
    imu_path.write_text("\n".join(lines) + "\n")
    messages = []
    for compiled in (True, False):
        monkeypatch.setattr(interchange, "_compiled_parser_pays", lambda n, c=compiled: c)
        with pytest.raises(DataError) as caught:
            interchange.read_imu_csv(imu_path)
        messages.append(str(caught.value))
    assert messages[0] == messages[1] and f"row {bad_line + 1}" in messages[0]
    assert "'0.1x' is not a number" in messages[0]
