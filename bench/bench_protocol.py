"""MotionNet frame parser throughput (target >= 200,000 frames/s).

Baseline, measured in the same run: a byte-by-byte state machine with a bitwise CRC, the
textbook first implementation of such a parser.
"""

from __future__ import annotations

import random
import time

from drivers.motionnet import protocol as p

TARGET_FRAMES_PER_S = 200_000


def _crc_bitwise(data) -> int:
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def naive_parse(data: bytes) -> int:
    """Baseline: a state machine over single bytes; returns frames accepted."""
    state, need, frame, count = 0, 0, bytearray(), 0
    for b in data:
        if state == 0:
            state = 1 if b == 0xA5 else 0
        elif state == 1:
            state = 2 if b == 0x5A else (1 if b == 0xA5 else 0)
            frame = bytearray()
        else:
            frame.append(b)
            if len(frame) == 2:
                need = 2 + frame[1] + 2
            if len(frame) >= 2 and len(frame) == need:
                if _crc_bitwise(frame[:-2]) == frame[-2] | (frame[-1] << 8):
                    count += 1
                state = 0
    return count


def _stream(n: int, *, flip: float = 0.0) -> bytes:
    rng = random.Random(0)
    data = bytearray(b"".join(p.encode_sample(seq=i & 0xFFFF, t_us=i * 5000,
                                              acc=(i % 100, 2, 8192), gyr=(4, 5, 6),
                                              mag=(7, 8, 9)) for i in range(n)))
    for k in range(len(data)):
        if flip and rng.random() < flip:
            data[k] ^= 0xFF
    return bytes(data)


def _rate(fn, data: bytes, frames: int, repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn(data)
        best = min(best, time.perf_counter() - start)
    return frames / best


def _ours(data: bytes) -> int:
    parser = p.FrameParser()
    n = 0
    for k in range(0, len(data), 4096):  # reads the size a serial driver gets
        n += len(parser.feed(data[k:k + 4096]))
    return n


def main() -> None:
    n = 200_000
    clean = _stream(n)
    noisy = _stream(n, flip=0.01)
    ours_clean = _rate(_ours, clean, n)
    ours_noisy = _rate(_ours, noisy, _ours(noisy))
    small = clean[: 30 * 20_000]
    base_clean = _rate(naive_parse, small, 20_000, repeat=1)
    print(f"FrameParser, clean stream:        {ours_clean:12,.0f} frames/s "
          f"({ours_clean / TARGET_FRAMES_PER_S:.1f}x the 200,000 target)")
    print(f"FrameParser, 1 % bytes flipped:   {ours_noisy:12,.0f} frames/s accepted")
    print(f"baseline byte-by-byte + bitwise CRC: {base_clean:9,.0f} frames/s")
    print(f"speed-up over the baseline: {ours_clean / base_clean:.1f}x; "
          f"200 Hz board uses {200 / ours_clean * 100:.3f} % of one core for parsing")


if __name__ == "__main__":
    main()
