"""Damaged session files: a few bad bytes cost only the chunks they hit.

A damaged file header, 'XDF:' magic or stream header once cost whole sessions: the
reader resumed only at chunks of streams it already knew, so no stream header after the
damage was read, and a chunk followed by one of a stream it did not know was not resumed
at. Each case below knows exactly which chunks it damaged and asserts what the reader,
``repair`` and pyxdf (reading the repaired copy) then hold.
"""

import struct
from dataclasses import dataclass
from typing import Optional

import numpy as np
import pytest
import pyxdf

from handfuse_app import session_xdf as sx
from handfuse_app.errors import DataError
from tests.test_session_xdf import _chunk_starts, _overwrite, _write_demo

NAMES = {1: "MotionNet", 2: "Kinect", 3: "markers"}  # the stream ids _write_demo gives
DEMO_COUNTS = {"MotionNet": 400, "Kinect": 60, "markers": 2}
MAGIC, FILE_HEADER = 0, 1  # their numbers in a _layout


@dataclass(frozen=True)
class Chunk:
    start: int
    end: int
    tag: int  # 0: the 'XDF:' magic, taken as a chunk of its own
    sid: Optional[int]
    samples: int


def _layout(data: bytes) -> list:
    """The magic, then every chunk of a whole session file, with its stream and samples."""
    view = memoryview(data)
    starts = _chunk_starts(data)
    ends = [at for at, _ in starts[1:]] + [len(data)]
    chunks = [Chunk(0, len(sx.MAGIC), 0, None, 0)]
    for (at, tag), end in zip(starts, ends):
        _, body = sx._read_varlen(view, at)
        sid = struct.unpack_from("<I", data, body + 2)[0] if tag in sx._STREAM_TAGS else None
        samples = sx._read_varlen(view, body + 6)[0] if tag == sx.TAG_SAMPLES else 0
        chunks.append(Chunk(at, end, tag, sid, samples))
    assert chunks[FILE_HEADER].tag == sx.TAG_FILE_HEADER
    return chunks


@dataclass
class Survivors:
    counts: dict  # stream name -> samples read
    left_out_bytes: int
    places: int
    first_at: int  # the first byte left out


def _survivors(chunks: list, hit: set) -> Survivors:
    """What must be read when the chunks numbered ``hit`` are damaged: every stream whose
    header is not among them, with the samples of its chunks not hit. Left out: the
    chunks hit and every chunk of a stream lost with its header, at as many places as
    they make runs of neighbouring chunks."""
    lost_sids = {chunks[i].sid for i in hit if chunks[i].tag == sx.TAG_STREAM_HEADER}
    lost = [i in hit or c.sid in lost_sids for i, c in enumerate(chunks)]
    counts = {name: sum(c.samples for c, gone in zip(chunks, lost) if c.sid == sid and not gone)
              for sid, name in NAMES.items() if sid not in lost_sids}
    return Survivors(
        counts,
        left_out_bytes=sum(c.end - c.start for c, gone in zip(chunks, lost) if gone),
        places=sum(gone and not (k and lost[k - 1]) for k, gone in enumerate(lost)),
        first_at=next(c.start for c, gone in zip(chunks, lost) if gone))


def _where(expected: Survivors) -> str:
    """How the damage warning counts the bytes and places left out."""
    more = expected.places - 1
    places = f" and {more} more place{'s' if more > 1 else ''}" if more else ""
    return (f"damaged data skipped: {expected.left_out_bytes} bytes at byte "
            f"{expected.first_at}{places}, ")


def _counts(recording) -> dict:
    return {s["name"]: s["sample_count"] for s in recording.meta["streams"]}


def _assert_recovered(path, expected: Survivors) -> tuple:
    """The reader, repair and pyxdf (on the repaired copy) hold exactly ``expected``;
    returns the damage warning and the repaired copy."""
    rec = sx.read_session(path)
    assert _counts(rec) == expected.counts
    warning = rec.meta["damage_warning"]
    assert _where(expected) in warning and "\n" not in warning
    report = sx.repair(path)
    assert (report.damaged_bytes, report.damaged_places) == (expected.left_out_bytes,
                                                             expected.places)
    again = sx.read_session(report.out)
    assert not again.meta["damaged"] and _counts(again) == expected.counts
    streams, header = pyxdf.load_xdf(report.out, dejitter_timestamps=False)
    assert {s["info"]["name"][0]: len(s["time_stamps"]) for s in streams} == expected.counts
    assert header["info"]["version"] == ["1.0"]  # a file header, if a new one
    return warning, report.out


def _demo(tmp_path, name="s.xdf"):
    path = tmp_path / name
    _write_demo(path)
    return path, _layout(path.read_bytes())


@pytest.mark.parametrize("damage", ["garbled text", "length zeroed"])
def test_a_damaged_file_header_costs_only_itself(tmp_path, damage):
    """'nothing to salvage (no stream header in its N bytes)' for a session whose every
    stream header and sample after the file header was intact."""
    path, chunks = _demo(tmp_path)
    header = chunks[FILE_HEADER]
    if damage == "garbled text":  # as b[40:200] = b'x' * 160 of a recorded session
        _overwrite(path, header.start + 20, b"x" * (header.end - header.start - 30))
    else:  # the chunk's length width and length: b[4:9] = bytes(5)
        _overwrite(path, header.start, bytes(5))
    expected = _survivors(chunks, {FILE_HEADER})
    assert expected.counts == DEMO_COUNTS and expected.places == 1
    warning, _ = _assert_recovered(path, expected)
    assert warning.startswith(f"{path}: the file header was damaged; damaged data skipped: ")
    assert sx.read_session(path).meta["file_header"] == {}


def test_a_file_without_its_magic_is_read_only_if_it_holds_a_session(tmp_path):
    """A session whose 'XDF:' was overwritten was 'not an XDF file'; a text file, an image
    (even with XML in it) or random bytes still are."""
    path, chunks = _demo(tmp_path)
    _overwrite(path, 0, bytes(4))
    warning, repaired = _assert_recovered(path, _survivors(chunks, {MAGIC}))
    assert warning.startswith(f"{path}: the file's 'XDF:' magic was damaged; ")
    assert sx.read_session(path).meta["file_header"]["recorder"] == "handfuse"
    assert open(repaired, "rb").read(4) == sx.MAGIC
    # the magic and the file header after it, as one damaged place
    both, _ = _demo(tmp_path, "both.xdf")
    _overwrite(both, 0, bytes(9))
    warning, _ = _assert_recovered(both, _survivors(chunks, {MAGIC, FILE_HEADER}))
    assert warning.startswith(f"{both}: the file header was damaged (its 'XDF:' magic too); ")
    # a PNG whose text chunk holds the XML of a stream header, without XDF's chunk around
    xml = sx._xml("info", {"name": "x", "channel_count": 1, "channel_format": "float32"})
    others = {"notes.xdf": "not a session\n<?xml version='1.0'?>\n".encode() * 100,
              "picture.xdf": (b"\x89PNG\r\n\x1a\n" + struct.pack(">I", len(xml)) + b"tEXt"
                              + xml + bytes(4)),
              "noise.xdf": np.random.default_rng(0).bytes(50_000)}
    for name, content in others.items():
        (tmp_path / name).write_bytes(content)
        for read in (sx.read_session, sx.repair):
            with pytest.raises(DataError, match=r"not an XDF file \(no 'XDF:' magic\)$"):
                read(tmp_path / name)


def test_a_gzip_compressed_session_is_named_as_one_with_a_free_name_to_unzip_to(tmp_path):
    """An .xdfz (gzip, as pyxdf reads) was accepted by name and then called "not an XDF
    file (no 'XDF:' magic)"; the advice must not name a file that is there."""
    import gzip

    path, _ = _demo(tmp_path)
    packed = gzip.compress(path.read_bytes())
    for name, advised in [("a.xdfz", "a.xdf"), ("b.xdf.gz", "b.xdf"),
                          ("session.xdf", "session.unzipped.xdf")]:
        (tmp_path / name).write_bytes(packed)
        for read in (sx.read_session, sx.repair):
            with pytest.raises(DataError) as info:
                read(tmp_path / name)
            assert str(info.value) == (f"{tmp_path / name}: is gzip-compressed XDF; "
                                       f"decompress it first: gunzip -c {tmp_path / name} > "
                                       f"{tmp_path / advised}")
    (tmp_path / "a.xdf").write_bytes(b"")  # taken: the next free name is advised
    with pytest.raises(DataError, match=r"gunzip -c \S+a\.xdfz > \S+a\.unzipped\.xdf$"):
        sx.read_session(tmp_path / "a.xdfz")


def test_a_damaged_stream_header_costs_that_stream_only(tmp_path):
    """100 bytes zeroed in the Kinect's header lost the Kinect, the markers and most IMU
    samples after it ('left out ... damaged bytes at 11 places')."""
    path, chunks = _demo(tmp_path)
    kinect = next(i for i, c in enumerate(chunks) if c.tag == sx.TAG_STREAM_HEADER and c.sid == 2)
    _overwrite(path, chunks[kinect].start + 60, bytes(100))
    expected = _survivors(chunks, {kinect})
    assert expected.counts == {"MotionNet": 400, "markers": 2}
    warning, _ = _assert_recovered(path, expected)
    assert warning.startswith(f"{path}: the header of stream 2 was damaged, so none of its "
                              "samples could be read; damaged data skipped: ")


def test_a_chunk_between_two_damaged_ones_is_read(tmp_path):
    """A chunk to resume at once had to be followed by a plausible chunk: one right before
    more damage was lost with it."""
    path, chunks = _demo(tmp_path)
    imu = [i for i, c in enumerate(chunks) if c.tag == sx.TAG_SAMPLES and c.sid == 1]
    hit = {imu[2], imu[4]}
    assert imu[3] == imu[2] + 1 and imu[4] == imu[3] + 1  # neighbours in the file
    for i in hit:
        _overwrite(path, chunks[i].start, b"\xee" * 12)
    expected = _survivors(chunks, hit)
    assert expected.counts["MotionNet"] == 300 and expected.places == 2
    _assert_recovered(path, expected)


@pytest.mark.parametrize("seed", range(6))
def test_random_bytes_at_several_chunks_cost_those_chunks(tmp_path, seed):
    """Random bytes over the start of a header (the file's or a stream's) and of three
    other chunks of any kind: exactly what those chunks held is lost."""
    path, chunks = _demo(tmp_path)
    rng = np.random.default_rng(seed)
    headers = [i for i, c in enumerate(chunks)
               if c.tag in (sx.TAG_FILE_HEADER, sx.TAG_STREAM_HEADER)]
    header = int(rng.choice(headers))
    others = rng.choice([i for i in range(FILE_HEADER, len(chunks)) if i != header], 3,
                        replace=False)
    hit = {header, *map(int, others)}
    for i in sorted(hit):  # within the chunk: its head, and perhaps some of its content
        size = min(int(rng.integers(6, 41)), chunks[i].end - chunks[i].start)
        _overwrite(path, chunks[i].start, rng.bytes(size))
    expected = _survivors(chunks, hit)
    warning, _ = _assert_recovered(path, expected)
    assert ("the file header was damaged" in warning) == (FILE_HEADER in hit)
    lost = sorted(chunks[i].sid for i in hit if chunks[i].tag == sx.TAG_STREAM_HEADER)
    if len(lost) == 1:
        assert f"the header of stream {lost[0]} was damaged, so none of its samples" in warning
    elif lost:
        assert (f"the headers of streams {', '.join(map(str, lost))} were damaged, so none "
                "of their samples") in warning
    else:
        assert "the header of stream" not in warning


def test_repair_of_damage_alone_does_not_speak_of_closing_no_stream(tmp_path, capsys):
    # 'closed 0 streams with footers ()' when every stream had its footer already
    from handfuse_app.cli import main

    path = tmp_path / "s.xdf"
    _write_demo(path)  # closed: footers written
    _overwrite(path, path.stat().st_size // 2, np.random.default_rng(3).bytes(200))
    assert main(["repair", str(path)]) == 0
    out = capsys.readouterr().out
    assert "damaged bytes at" in out and "closed 0" not in out and "()" not in out, out


def test_a_streams_first_chunk_damaged_counts_its_seconds(tmp_path):
    """The IMU's first 50 samples (0.25 s) damaged read 'about 0.000 s of samples lost':
    no stamp of the stream came before them."""
    path, chunks = _demo(tmp_path)
    first = next(i for i, c in enumerate(chunks) if c.tag == sx.TAG_SAMPLES and c.sid == 1)
    _overwrite(path, chunks[first].start, b"\xee" * 12)
    expected = _survivors(chunks, {first})
    assert expected.counts["MotionNet"] == 350
    warning, _ = _assert_recovered(path, expected)
    assert "about 0.250 s of samples lost" in warning, warning
