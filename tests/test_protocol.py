"""MotionNet protocol v1: codec known answers, resync, CRC rejection, and a property test."""

import random
import struct
from binascii import crc_hqx

from hypothesis import given, settings, strategies as st

from drivers.motionnet import protocol as p


def _sample(i):
    return p.encode_sample(seq=i & 0xFFFF, t_us=(i * 5000) & 0xFFFFFFFF,
                           acc=(i % 100, -i % 77, 8192), gyr=(1, -2, 3), mag=(10, 20, -30))


def test_crc_check_value():
    # the catalogue check value of CRC-16/CCITT-FALSE
    assert p.crc16_ccitt_false(b"123456789") == 0x29B1


def test_sample_frame_layout_known_bytes():
    frame = p.encode_sample(seq=1, t_us=0x01020304, acc=(1, -1, 8192), gyr=(0, 0, 655),
                            mag=(0, 0, 0))
    assert frame[:4] == b"\xa5\x5a\x01\x18"  # sync, type 1, len 24
    assert len(frame) == 30
    assert frame[4:6] == b"\x01\x00" and frame[6:10] == b"\x04\x03\x02\x01"
    assert frame[10:12] == b"\x01\x00" and frame[12:14] == b"\xff\xff"
    crc = struct.unpack("<H", frame[-2:])[0]
    assert crc == crc_hqx(frame[2:-2], 0xFFFF)


def test_round_trip_of_every_frame_type():
    frames = [p.SampleFrame(7, 123456, (1, 2, 3), (-4, -5, -6), (7, 8, 9)),
              p.InfoFrame(200, 8192, 655, 150, "MN123"),
              p.StatusFrame(3900, 1)]
    parser = p.FrameParser()
    out = parser.feed(b"".join(p.encode(f) for f in frames))
    assert out == frames
    assert out[2].low_battery
    assert parser.crc_failures == 0 and parser.garbage_bytes == 0


def test_byte_by_byte_feeding_gives_the_same_frames():
    data = b"".join(_sample(i) for i in range(50))
    parser = p.FrameParser()
    out = []
    for b in data:
        out += parser.feed(bytes([b]))
    assert [f.seq for f in out] == list(range(50))


def test_resync_after_garbage_including_fake_sync_bytes():
    rng = random.Random(1)
    good = [_sample(i) for i in range(200)]
    stream = b""
    for frame in good:
        junk = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 40)))
        stream += junk + (b"\xa5\x5a\x01\x18" if rng.random() < 0.2 else b"") + frame
    parser = p.FrameParser()
    out = parser.feed(stream)
    assert [f.seq for f in out] == list(range(200))
    assert parser.garbage_bytes > 0


def test_truncated_frames_are_dropped_and_the_next_one_found():
    frames = [_sample(i) for i in range(10)]
    stream = b"".join(f[:17] if i in (3, 6) else f for i, f in enumerate(frames))
    out = p.FrameParser().feed(stream)
    assert [f.seq for f in out] == [0, 1, 2, 4, 5, 7, 8, 9]


def test_flipped_bytes_never_yield_a_corrupted_sample():
    rng = random.Random(7)
    originals = {i: p.FrameParser().feed(_sample(i))[0] for i in range(5000)}
    stream = bytearray(b"".join(_sample(i) for i in range(5000)))
    flipped = 0
    for k in range(len(stream)):
        if rng.random() < 0.01:
            stream[k] ^= rng.randrange(1, 256)
            flipped += 1
    parser = p.FrameParser()
    out = []
    for k in range(0, len(stream), 97):  # arbitrary chunking
        out += parser.feed(bytes(stream[k:k + 97]))
    assert flipped > 1000
    assert all(f == originals[f.seq] for f in out)  # every accepted sample is intact
    assert 3000 < len(out) < 5000  # ~74 % of 30-byte frames survive 1 % flips
    assert parser.crc_failures > 500


def test_length_byte_mismatch_is_resync_not_crc_failure():
    bad = bytearray(_sample(1))
    bad[3] = 23
    parser = p.FrameParser()
    assert parser.feed(bytes(bad) + _sample(2))[0].seq == 2
    assert parser.crc_failures == 0


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(st.binary(max_size=64),
                          st.builds(_sample, st.integers(0, 70000)),
                          st.just(b"\xa5\x5a"), st.just(b"\xa5\x5a\x01\x18")),
                max_size=30),
       st.integers(1, 64))
def test_property_arbitrary_bytes_never_raise_nor_yield_bad_crc(pieces, chunk):
    data = b"".join(pieces)
    parser = p.FrameParser()
    out = []
    for k in range(0, len(data), chunk):
        out += parser.feed(data[k:k + chunk])
    for frame in out:
        encoded = p.encode(frame)
        # re-encoding reproduces bytes present in the input, whose CRC therefore matched
        assert encoded in data
        assert crc_hqx(encoded[2:-2], 0xFFFF) == struct.unpack("<H", encoded[-2:])[0]
    assert parser.pending_bytes <= p.FrameParser.MAX_FRAME + chunk
