"""Session XDF: pyxdf reads what we write; crash safety, tolerant reading and repair."""

import os
import struct

import numpy as np
import pytest
import pyxdf

from handfuse_app import session_xdf as sx
from handfuse_app.errors import UsageError


def _write_demo(path, *, n_imu=400, n_kin=60, close=True):
    w = sx.SessionWriter(str(path))
    imu = w.add_stream(name="MotionNet", type="IMU", channels=sx.IMU_CHANNELS, rate_hz=200,
                       desc={"device": {"serial": "MN000042", "rate_hz": "200"},
                             "handfuse_profile": {"name": "alice"}})
    kin = w.add_stream(name="Kinect", type="Mocap", channels=sx.MOCAP_CHANNELS, rate_hz=30)
    mk = w.add_stream(name="markers", type="Markers", channels=[("marker", "")], rate_hz=0,
                      fmt="string")
    t = 100.0 + np.arange(n_imu) / 200.0
    vals = np.column_stack([np.tile([0.0, 0.0, 1.0], (n_imu, 1)), np.zeros((n_imu, 3)),
                            np.zeros((n_imu, 3)), np.arange(n_imu)])
    tk = 100.0 + np.arange(n_kin) / 30.0
    state = np.where(np.arange(n_kin) % 10 == 0, 0, 2)
    kvals = np.column_stack([np.tile([0.1, 0.2, 1.5], (n_kin, 1)), state])
    w.append(mk, [100.0], ["start"])
    for k in range(0, n_imu, 50):  # several chunks
        w.append(imu, t[k:k + 50], vals[k:k + 50])
        w.flush()
    w.append(kin, tk, kvals)
    w.append(mk, [101.0], ["note: ünïcode"])
    w.add_clock_mapping(imu, [(100.5, 1234.5), (101.5, 1234.49)])
    if close:
        w.close()
    else:
        w.flush()
        w.abandon()
    return t, vals, tk, state


def test_pyxdf_reads_streams_headers_and_footers(tmp_path):
    path = tmp_path / "s.xdf"
    t, vals, tk, _ = _write_demo(path)
    streams, header = pyxdf.load_xdf(str(path))
    by_type = {s["info"]["type"][0]: s for s in streams}
    imu = by_type["IMU"]
    assert imu["time_series"].shape == (400, 10)
    np.testing.assert_allclose(imu["time_stamps"], t)
    np.testing.assert_array_equal(imu["time_series"], vals)
    labels = [c["label"][0] for c in imu["info"]["desc"][0]["channels"][0]["channel"]]
    assert labels == ["ax", "ay", "az", "gx", "gy", "gz", "mx", "my", "mz", "seq"]
    assert imu["info"]["desc"][0]["device"][0]["serial"] == ["MN000042"]
    assert imu["footer"]["info"]["sample_count"] == ["400"]
    assert imu["footer"]["info"]["clock_mapping"][0]["offset"][0]["offset_s"] == ["1234.500000000"]
    assert len(by_type["Mocap"]["time_stamps"]) == 60
    assert [m[0] for m in by_type["Markers"]["time_series"]] == ["start", "note: ünïcode"]
    assert header["info"]["recorder"] == ["handfuse"]


def test_read_session_gives_a_recording(tmp_path):
    path = tmp_path / "s.xdf"
    t, vals, tk, state = _write_demo(path)
    rec = sx.read_session(path)
    np.testing.assert_allclose(rec.imu.t_s, t)
    np.testing.assert_allclose(rec.imu.acc_g[:, 2], 1.0)
    assert rec.imu.seq.tolist() == list(range(400))
    assert rec.kinect.state.tolist() == state.tolist()
    assert np.isnan(rec.kinect.pos_m[0]).all() and rec.kinect.pos_m[1].tolist() == [0.1, 0.2, 1.5]
    assert rec.meta["markers"] == [(100.0, "start"), (101.0, "note: ünïcode")]
    assert rec.meta["profile"] == {"name": "alice"}
    assert rec.meta["devices"]["MotionNet"]["serial"] == "MN000042"
    assert rec.meta["truncated"] is False


def test_never_overwrites_and_names_the_file(tmp_path):
    path = tmp_path / "s.xdf"
    path.write_bytes(b"precious")
    with pytest.raises(UsageError, match="already exists"):
        sx.SessionWriter(str(path))
    assert path.read_bytes() == b"precious"
    with pytest.raises(UsageError, match="nodir"):
        sx.SessionWriter(str(tmp_path / "nodir" / "s.xdf"))


def test_at_most_the_last_second_is_unwritten(tmp_path):
    """The flush policy, driven by a fake clock: a reader sees everything older than 1 s."""
    now = [0.0]
    path = tmp_path / "s.xdf"
    w = sx.SessionWriter(str(path), clock=lambda: now[0])
    sid = w.add_stream(name="imu", type="IMU", channels=sx.IMU_CHANNELS, rate_hz=200)
    for k in range(2000):  # 10 s at 200 Hz, polled after every sample
        now[0] = k / 200.0
        w.append(sid, [now[0]], [[0.0] * 9 + [k]])
        w.poll()
        if k % 97 == 0:
            seen = sx.parse_file(str(path)).streams[sid].time_stamps()
            newest = seen[-1] if seen.size else -1.0
            assert newest >= now[0] - 1.0
    w.abandon()


def test_every_truncation_reads_and_repairs(tmp_path):
    path = tmp_path / "s.xdf"
    _write_demo(path, n_imu=120, n_kin=20)
    data = path.read_bytes()
    previous = -1
    for cut in list(range(4, len(data), 53)) + [len(data) - 1]:
        piece = tmp_path / f"cut{cut}.xdf"
        piece.write_bytes(data[:cut])
        rec = sx.read_session(piece)  # never raises
        n = 0 if rec.imu is None else len(rec.imu)
        assert n >= previous  # more bytes never give fewer samples
        previous = n
        report = sx.repair(piece)
        streams, _ = pyxdf.load_xdf(report.out)
        imu = [s for s in streams if s["info"]["type"][0] == "IMU"]
        got = len(imu[0]["time_stamps"]) if imu else 0
        assert got == n
        if imu and got:
            assert imu[0]["footer"]["info"]["sample_count"] == [str(n)]
        os.remove(report.out)
    assert previous == 120


def test_repair_keeps_the_original_and_refuses_to_overwrite(tmp_path):
    path = tmp_path / "s.xdf"
    _write_demo(path, close=False)  # no footers: as after SIGKILL
    before = path.read_bytes()
    report = sx.repair(path)
    assert path.read_bytes() == before
    assert report.footers_added == 3 and report.sample_counts["MotionNet"] == 400
    with pytest.raises(UsageError, match=r"^--out \(default\) .*s.repaired.xdf: already exists"):
        sx.repair(path)
    with pytest.raises(UsageError, match=r"^--out .*s.xdf: already exists"):
        sx.repair(path, out=str(path))  # the flag the user gave is named


def test_repair_leaves_an_intact_session_alone(tmp_path):
    """A closed session has nothing to repair: it wrote a copy anyway (with a Boundary
    chunk more), a second file to tell apart from the first."""
    path = tmp_path / "s.xdf"
    _write_demo(path)
    report = sx.repair(path)
    assert report.intact and report.out is None and report.footers_added == 0
    assert sorted(os.listdir(tmp_path)) == ["s.xdf"]
    # one byte short of its last footer, it is not intact
    (tmp_path / "cut.xdf").write_bytes(path.read_bytes()[:-1])
    report = sx.repair(tmp_path / "cut.xdf")
    assert not report.intact and report.footers_added == 3
    assert (tmp_path / "cut.repaired.xdf").exists()


def _chunk_starts(data: bytes):
    """(offset, tag) of each chunk of a whole session file, after its 'XDF:' magic."""
    at, starts = 4, []
    while at < len(data):
        length, body = sx._read_varlen(memoryview(data), at)
        starts.append((at, struct.unpack_from("<H", data, body)[0]))
        at = body + length
    return starts


def test_a_session_that_was_never_closed_is_read_with_a_warning(tmp_path, capsys):
    """Killed between two chunks (kill -9): no byte is cut off, but no stream has its
    footer. fuse and export read it without a word, and 'repair' then added 3 footers."""
    from handfuse_app.cli import main
    from handfuse_app.inputs import session_file_warnings

    whole = tmp_path / "whole.xdf"
    _write_demo(whole, n_imu=2000)
    assert session_file_warnings(sx.read_session(whole)) == []
    data = whole.read_bytes()
    first_footer = next(at for at, tag in _chunk_starts(data) if tag == sx.TAG_STREAM_FOOTER)
    killed = tmp_path / "killed.xdf"
    killed.write_bytes(data[:first_footer])  # stopped as it began to write the footers
    never = tmp_path / "never.xdf"
    _write_demo(never, close=False)  # no boundary, clock offsets or footers: as after SIGKILL
    for path in (killed, never):
        rec = sx.read_session(path)
        assert rec.meta["unclosed"] and not rec.meta["truncated"]
        assert session_file_warnings(rec) == [
            f"{path}: the session file was not closed (a recorder stopped abruptly, or is "
            f"still recording); every sample in it was read ('handfuse-capture repair "
            f"{path}' writes a closed copy)"]
    assert len(sx.read_session(killed).imu) == 2000
    assert main(["fuse", str(killed), "--out", str(tmp_path / "t.csv")]) == 0
    err = capsys.readouterr().err.splitlines()
    assert [line for line in err if "not closed" in line] == [
        f"warning: {killed}: the session file was not closed (a recorder stopped abruptly, "
        f"or is still recording); every sample in it was read ('handfuse-capture repair "
        f"{killed}' writes a closed copy)"]
    # the closed copy repair writes is read without it; one cut mid-chunk keeps its own
    repaired = sx.read_session(sx.repair(killed).out)
    assert not repaired.meta["unclosed"] and session_file_warnings(repaired) == []
    cut = tmp_path / "cut.xdf"
    cut.write_bytes(data[:first_footer - 3])
    warnings = session_file_warnings(sx.read_session(cut))
    assert len(warnings) == 1 and "the session file is cut off" in warnings[0]


def test_a_session_of_two_kinects_names_the_one_fused(tmp_path):
    # the first Mocap stream was fused without a word
    from handfuse_app.inputs import input_warnings

    path = tmp_path / "two.xdf"
    w = sx.SessionWriter(str(path))
    imu = w.add_stream(name="MotionNet", type="IMU", channels=sx.IMU_CHANNELS, rate_hz=200)
    kinects = [w.add_stream(name=name, type="Mocap", channels=sx.MOCAP_CHANNELS, rate_hz=30)
               for name in ("Kinect", "Kinect2")]
    t = 100.0 + np.arange(400) / 200.0
    w.append(imu, t, np.column_stack([np.tile([0.0, 0.0, 1.0], (400, 1)), np.zeros((400, 3)),
                                      np.zeros((400, 3)), np.arange(400)]))
    tk = 100.0 + np.arange(60) / 30.0
    for kin in kinects:
        w.append(kin, tk, np.column_stack([np.tile([0.1, 0.2, 1.5], (60, 1)), np.full(60, 2)]))
    w.close()
    rec = sx.read_session(str(path))
    assert [w.split(": ", 1)[1] for w in input_warnings(rec) if "Kinect streams" in w] == [
        "2 Kinect streams ('Kinect', 'Kinect2'): fused with the first, 'Kinect'"]
    _write_demo(tmp_path / "one.xdf")
    assert not [w for w in input_warnings(sx.read_session(str(tmp_path / "one.xdf")))
                if "Kinect streams" in w]


def test_a_damaged_length_byte_skips_to_the_next_boundary(tmp_path):
    path = tmp_path / "s.xdf"
    w = sx.SessionWriter(str(path))
    sid = w.add_stream(name="imu", type="IMU", channels=sx.IMU_CHANNELS, rate_hz=200)
    w.append(sid, [1.0], [[0.0] * 10])
    w.sync()
    damaged_at = w.bytes_written
    w.append(sid, [2.0], [[0.0] * 10])
    w.sync()
    w.append(sid, [3.0], [[0.0] * 10])
    w.close()
    data = bytearray(path.read_bytes())
    data[damaged_at] = 0x7F  # not a valid length width
    path.write_bytes(bytes(data))
    rec = sx.read_session(path)
    assert rec.imu.t_s.tolist() == [1.0, 3.0]
    assert rec.meta["damaged"]


def test_varlen_and_chunk_layout_known_bytes():
    assert sx._varlen(5) == b"\x01\x05"
    assert sx._varlen(300) == b"\x04" + struct.pack("<I", 300)
    assert sx._chunk(5, sx.BOUNDARY_UUID)[:4] == b"\x01\x12\x05\x00"


def test_a_labrecorder_style_kinect_stream_is_read_by_label_with_offsets(tmp_path):
    """Another recorder's file: LSL Kinect labels, stamps on the sender's clock + offsets."""
    path = tmp_path / "lab.xdf"
    labels = ["HandRight_X", "WristRight_Conf", "WristRight_Z", "WristRight_Y", "WristRight_X"]
    header = {"name": "Kinect", "type": "Mocap", "channel_count": 5, "nominal_srate": "30",
              "channel_format": "float32",
              "desc": {"channels": {"channel": [{"label": lab} for lab in labels]}}}
    t = np.arange(30) / 30
    conf = np.where(np.arange(30) % 3 == 0, 0.5, 1.0)
    values = np.column_stack([np.full(30, 9.0), conf, np.full(30, 2.0), np.full(30, 0.25),
                              np.full(30, -0.5)])
    stream = sx._Stream(7, "Kinect", "Mocap", 5, "float32", 30.0, [t], [values])
    offsets = b"".join(sx._chunk(sx.TAG_CLOCK_OFFSET, struct.pack("<Idd", 7, tc, 0.5))
                       for tc in (0.0, 5.0))  # sender -> recorder clock: +0.5 s
    path.write_bytes(sx.MAGIC + sx._chunk(sx.TAG_FILE_HEADER, sx._xml("info", {"version": "1.0"}))
                     + sx._chunk(sx.TAG_STREAM_HEADER,
                                 struct.pack("<I", 7) + sx._xml("info", header))
                     + sx._samples_chunk(stream) + offsets)
    rec = sx.read_session(path)
    np.testing.assert_allclose(rec.kinect.t_s, t + 0.5)
    np.testing.assert_allclose(rec.kinect.pos_m[0], [-0.5, 0.25, 2.0])
    assert rec.kinect.state[:3].tolist() == [1, 2, 2]
    streams, _ = pyxdf.load_xdf(str(path))  # pyxdf agrees on the corrected times
    np.testing.assert_allclose(streams[0]["time_stamps"], t + 0.5, atol=1e-9)


# --- bytes overwritten in the middle (XDF has no checksums) --------------------------------

def _overwrite(path, at, garbage):
    data = bytearray(path.read_bytes())
    data[at:at + len(garbage)] = garbage
    path.write_bytes(bytes(data))


def _assert_only_written_samples(rec, t, vals):
    index = np.searchsorted(t, rec.imu.t_s)
    assert np.all(index < len(t)) and np.array_equal(t[index], rec.imu.t_s)
    np.testing.assert_array_equal(rec.imu.acc_g, vals[index, :3])
    np.testing.assert_array_equal(rec.imu.seq, vals[index, 9])


@pytest.mark.parametrize("seed", range(6))
def test_random_bytes_in_the_middle_are_skipped_not_read_as_samples(tmp_path, seed):
    path = tmp_path / "s.xdf"
    t, vals, _, _ = _write_demo(path)
    rng = np.random.default_rng(seed)
    middle = path.stat().st_size // 2 + int(rng.integers(-2000, 2000))
    _overwrite(path, middle, rng.bytes(200))
    rec = sx.read_session(path)  # never raises
    _assert_only_written_samples(rec, t, vals)
    assert len(rec.imu) >= 400 - 50 - 3  # at most one 50-sample chunk and the bytes' own
    assert rec.meta["damaged"] and not rec.meta["truncated"]
    warning = rec.meta["damage_warning"]
    assert "\n" not in warning and f"{path}: damaged data skipped: " in warning
    assert " bytes at byte " in warning and " s of samples lost" in warning
    assert f"handfuse-capture repair {path}" in warning
    # the repaired copy holds exactly what was read, and pyxdf reads only those samples
    report = sx.repair(path)
    assert report.damaged_places >= 1
    again = sx.read_session(report.out)
    assert not again.meta["damaged"]
    np.testing.assert_array_equal(again.imu.t_s, rec.imu.t_s)
    streams, _ = pyxdf.load_xdf(report.out, dejitter_timestamps=False)
    imu = next(s for s in streams if s["info"]["type"][0] == "IMU")
    np.testing.assert_array_equal(imu["time_stamps"], rec.imu.t_s)


def _one_chunk_session(path, *, magnetometer=True):
    """4000 IMU samples in one chunk (NaN magnetometer without one, as the recorder writes)."""
    with sx.SessionWriter(str(path)) as w:
        sid = w.add_stream(name="imu", type="IMU", channels=sx.IMU_CHANNELS, rate_hz=200)
        t = 50.0 + np.arange(4000) / 200.0
        vals = np.column_stack([np.tile([0.0, 0.0, 1.0], (4000, 1)), np.zeros((4000, 6)),
                                np.arange(4000)])
        if not magnetometer:
            vals[:, 6:9] = np.nan
        w.append(sid, t, vals)
    return t, vals


def test_damage_inside_one_long_chunk_costs_only_its_own_samples(tmp_path):
    path = tmp_path / "one-chunk.xdf"
    t, vals = _one_chunk_session(path)
    _overwrite(path, path.stat().st_size // 2, np.random.default_rng(7).bytes(200))
    rec = sx.read_session(path)
    _assert_only_written_samples(rec, t, vals)
    assert 4000 - 4 <= len(rec.imu) < 4000  # 200 bytes span at most 4 records of 89 bytes
    assert "about 0.0" in rec.meta["damage_warning"]


def test_a_chunk_length_pointing_past_the_end_is_damage_not_a_cut_off_file(tmp_path):
    """A length field overwritten with a large value once read as 'the file ends in
    this chunk': everything after it was lost."""
    path = tmp_path / "s.xdf"
    t, vals, _, _ = _write_demo(path)
    parsed = sx.parse_file(str(path))
    imu_part = parsed.streams[1].parts[3]  # the fourth IMU chunk
    start = imu_part.span[0]
    _overwrite(path, start, b"\x04" + struct.pack("<I", 10 ** 9))
    rec = sx.read_session(path)
    assert not rec.meta["truncated"] and rec.meta["damaged"]
    _assert_only_written_samples(rec, t, vals)
    assert len(rec.imu) == 350  # only that chunk's 50 samples are gone
    assert f"at byte {start}" in rec.meta["damage_warning"]
    assert "about 0.250 s of samples lost" in rec.meta["damage_warning"]
    assert len(rec.kinect) == 60 and len(rec.meta["markers"]) == 2  # later chunks are read


def test_fuse_of_a_damaged_session_warns_once(tmp_path, capsys):
    from handfuse_app.cli import main

    path = tmp_path / "s.xdf"
    _write_demo(path, n_imu=2000)
    _overwrite(path, path.stat().st_size // 2, np.random.default_rng(3).bytes(200))
    assert main(["fuse", str(path), "--out", str(tmp_path / "t.csv")]) == 0
    err = capsys.readouterr().err.splitlines()
    damaged = [line for line in err if "damaged" in line]
    assert len(damaged) == 1 and damaged[0].startswith(f"warning: {path}: damaged data skipped")


def test_bytes_that_read_as_nan_in_an_imu_reading_are_damage(tmp_path):
    """0xff bytes decode as NaN: a Kinect row may be NaN (not tracked), an IMU reading's
    accelerometer and gyroscope never are; such records are dropped and repaired away."""
    path = tmp_path / "one-chunk.xdf"
    _one_chunk_session(path, magnetometer=False)
    _overwrite(path, path.stat().st_size // 2, b"\xff" * 64)
    rec = sx.read_session(path)
    assert np.isfinite(rec.imu.acc_g).all() and np.isfinite(rec.imu.gyro_dps).all()
    assert 4000 - 3 <= len(rec.imu) < 4000 and rec.meta["damaged"]
    again = sx.read_session(sx.repair(path).out)
    assert not again.meta["damaged"] and len(again.imu) == len(rec.imu)


def test_a_damaged_session_never_closed_is_not_said_to_be_read_whole(tmp_path):
    """'damaged data skipped: ... s of samples lost' was followed by 'the session file was
    not closed ...; every sample in it was read'."""
    from handfuse_app.inputs import session_file_warnings

    path = tmp_path / "s.xdf"
    _write_demo(path, n_imu=2000, close=False)
    _overwrite(path, path.stat().st_size // 2, np.random.default_rng(3).bytes(200))
    warnings = session_file_warnings(sx.read_session(path))
    assert len(warnings) == 2 and "damaged data skipped" in warnings[0]
    assert "was not closed" in warnings[1] and "the rest of it was read" in warnings[1]
    assert "every sample" not in warnings[1]
