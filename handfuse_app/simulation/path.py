"""The true wrist path: a chain of segments with exact position, velocity and acceleration.

Every segment is written in writing-plane coordinates (u, v, h): u left-to-right for the
writer, v up the page, h along the plane normal (the pen-lift height). Each segment starts and
ends at rest (speed and acceleration zero), so the chain is C2 wherever segments meet and the
IMU can be synthesised from analytic derivatives instead of numerical ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LETTER_W_M = 0.216  # US letter sheet, short side along u
LETTER_H_M = 0.279

_E_H = np.array([0.0, 0.0, 1.0])


# --- time maps: s(t) in [0, 1] with ds/dt and d2s/dt2, zero rate and acceleration at both ends

def _min_jerk(t_s: np.ndarray, duration_s: float):
    x = np.clip(t_s / duration_s, 0.0, 1.0)
    s = x ** 3 * (10.0 - 15.0 * x + 6.0 * x * x)
    ds = 30.0 * x * x * (1.0 - x) ** 2 / duration_s
    dds = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / duration_s ** 2
    return s, ds, dds


def _plateau(t_s: np.ndarray, duration_s: float, ramp_s: float):
    """Constant ds/dt between smooth ramps (3x^2-2x^3 in rate), for fluent word strokes."""
    rate = 1.0 / (duration_s - ramp_s)
    t = np.clip(t_s, 0.0, duration_s)
    s = rate * (ramp_s / 2.0 + t - ramp_s)
    ds = np.full_like(t, rate)
    dds = np.zeros_like(t)
    head = t < ramp_s
    x = t[head] / ramp_s
    s[head] = rate * ramp_s * (x ** 3 - x ** 4 / 2.0)
    ds[head] = rate * (3.0 * x * x - 2.0 * x ** 3)
    dds[head] = rate * 6.0 * x * (1.0 - x) / ramp_s
    tail = t > duration_s - ramp_s
    y = (duration_s - t[tail]) / ramp_s
    s[tail] = 1.0 - rate * ramp_s * (y ** 3 - y ** 4 / 2.0)
    ds[tail] = rate * (3.0 * y * y - 2.0 * y ** 3)
    dds[tail] = -rate * 6.0 * y * (1.0 - y) / ramp_s
    return s, ds, dds


def _chain(p_s, dp_s, ddp_s, s, ds, dds):
    """Position, velocity, acceleration of p(s(t)) from derivatives in s and in t."""
    return p_s, dp_s * ds[:, None], ddp_s * (ds * ds)[:, None] + dp_s * dds[:, None]


# --- segments

@dataclass(frozen=True)
class Rest:
    duration_s: float
    point: np.ndarray
    pen_down: bool = False

    def evaluate(self, t_s: np.ndarray):
        n = t_s.shape[0]
        return np.tile(self.point, (n, 1)), np.zeros((n, 3)), np.zeros((n, 3))

    def end(self) -> np.ndarray:
        return self.point


@dataclass(frozen=True)
class Move:
    """Straight from a to b with a minimum-jerk profile, plus an optional lift bump along h."""

    duration_s: float
    a: np.ndarray
    b: np.ndarray
    bump_m: float = 0.0
    pen_down: bool = False

    def evaluate(self, t_s: np.ndarray):
        s, ds, dds = _min_jerk(t_s, self.duration_s)
        # bump 64 s^3 (1-s)^3: peak 1 at s = 1/2, flat (value, slope, curvature 0) at both ends
        bump = 64.0 * s ** 3 * (1.0 - s) ** 3
        dbump = 192.0 * s * s * (1.0 - s) ** 2 * (1.0 - 2.0 * s)
        ddbump = 384.0 * s * (1.0 - s) * ((1.0 - 2.0 * s) ** 2 - s * (1.0 - s))
        step = self.b - self.a
        p = self.a + s[:, None] * step + self.bump_m * bump[:, None] * _E_H
        dp = step + self.bump_m * dbump[:, None] * _E_H
        ddp = self.bump_m * ddbump[:, None] * _E_H
        return _chain(p, dp, ddp, s, ds, dds)

    def end(self) -> np.ndarray:
        return self.b


@dataclass(frozen=True)
class CursiveStroke:
    """A run of cursive loops on the plane (a Hollerbach-style oscillation model).

    In the stroke parameter s in [0, 1], with phase phi = 2 pi L s for L letters:
    v = H(s) (1 - cos phi) / 2 (baseline to letter top and back), u = W s + A sin phi + k v
    (advance, loop, slant). H(s) is a smooth random letter-height profile.
    """

    duration_s: float
    start: np.ndarray
    n_letters: int
    width_m: float
    loop_m: float
    slant: float
    height_m: float
    height_wave: tuple  # ((amplitude_m, cycles, phase_rad), ...)
    ramp_s: float = 0.25
    pen_down: bool = True

    def shape(self, s: np.ndarray):
        """(p, dp/ds, d2p/ds2) in plane coordinates relative to the start."""
        n_l = self.n_letters
        phi = 2.0 * np.pi * n_l * s
        height = np.full_like(s, self.height_m)
        dheight = np.zeros_like(s)
        ddheight = np.zeros_like(s)
        for amp, cycles, phase in self.height_wave:
            w = 2.0 * np.pi * cycles
            height += amp * np.sin(w * s + phase)
            dheight += amp * w * np.cos(w * s + phase)
            ddheight -= amp * w * w * np.sin(w * s + phase)
        c = (1.0 - np.cos(phi)) / 2.0
        dc = np.pi * n_l * np.sin(phi)
        ddc = 2.0 * (np.pi * n_l) ** 2 * np.cos(phi)
        v = height * c
        dv = dheight * c + height * dc
        ddv = ddheight * c + 2.0 * dheight * dc + height * ddc
        k = 2.0 * np.pi * n_l
        u = self.width_m * s + self.loop_m * np.sin(phi) + self.slant * v
        du = self.width_m + self.loop_m * k * np.cos(phi) + self.slant * dv
        ddu = -self.loop_m * k * k * np.sin(phi) + self.slant * ddv
        zero = np.zeros_like(s)
        stack = lambda a, b: np.column_stack([a, b, zero])  # noqa: E731
        return stack(u, v), stack(du, dv), stack(ddu, ddv)

    def evaluate(self, t_s: np.ndarray):
        s, ds, dds = _plateau(t_s, self.duration_s, self.ramp_s)
        p, dp, ddp = self.shape(s)
        return _chain(p + self.start, dp, ddp, s, ds, dds)

    def end(self) -> np.ndarray:
        p, _, _ = self.shape(np.array([1.0]))
        return p[0] + self.start


class Path:
    """Segments laid end to end in time; evaluate() is vectorised over sorted times."""

    def __init__(self, segments: list, sheets: int = 1):
        self.segments = list(segments)
        self.sheets = sheets  # words: how many sheets the lines filled (see _words)
        durations = np.array([seg.duration_s for seg in self.segments])
        self.starts_s = np.concatenate([[0.0], np.cumsum(durations)[:-1]])
        self.duration_s = float(durations.sum())

    def evaluate(self, t_s: np.ndarray):
        """(pos, vel, acc, pen_down) in plane coordinates at sorted times t_s.

        Times before 0 or after the end repeat the first / last point at rest.
        """
        t_s = np.asarray(t_s, dtype=float)
        n = t_s.shape[0]
        pos, vel, acc = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        pen = np.zeros(n, dtype=bool)
        bounds = np.searchsorted(t_s, self.starts_s, side="left")
        bounds[0] = 0
        bounds = np.append(bounds, n)
        for i, seg in enumerate(self.segments):
            lo, hi = bounds[i], bounds[i + 1]
            if hi <= lo:
                continue
            p, v, a = seg.evaluate(t_s[lo:hi] - self.starts_s[i])
            pos[lo:hi], vel[lo:hi], acc[lo:hi] = p, v, a
            pen[lo:hi] = seg.pen_down
        return pos, vel, acc, pen


# --- shapes

def _polygon(corners_uv: np.ndarray, *, rng, laps: int, speed_m_s: tuple) -> list:
    """Pen-down straight strokes corner to corner, stopping briefly at each corner."""
    segments = []
    pts = [np.array([u, v, 0.0]) for u, v in corners_uv]
    for _ in range(laps):
        for a, b in zip(pts, pts[1:] + pts[:1]):
            length = float(np.linalg.norm(b - a))
            segments.append(Move(length / rng.uniform(*speed_m_s), a, b, pen_down=True))
            segments.append(Rest(rng.uniform(0.05, 0.15), b, pen_down=True))
    return segments


def shape_corners(shape: str) -> np.ndarray:
    """Corners (u, v) in metres of a closed shape centred in a letter sheet, in drawing order."""
    w, h = LETTER_W_M / 2.0, LETTER_H_M / 2.0
    if shape == "rectangle":
        return np.array([[-w, h], [w, h], [w, -h], [-w, -h]])
    if shape == "triangle":
        return np.array([[0.0, h], [w, -h], [-w, -h]])
    if shape == "star":
        # {5/2} star; its bounding box is scaled to fill the sheet exactly
        angles = np.deg2rad(90.0 + 144.0 * np.arange(5))
        pts = np.column_stack([np.cos(angles), np.sin(angles)])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        return (pts - (lo + hi) / 2.0) / (hi - lo) * [LETTER_W_M, LETTER_H_M]
    raise ValueError(shape)


def _stroke_length_m(stroke: CursiveStroke) -> float:
    p, _, _ = stroke.shape(np.linspace(0.0, 1.0, 400))
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def _cursive(rng, start: np.ndarray, n_letters: int, speed_m_s: tuple) -> CursiveStroke:
    letter_w = rng.uniform(0.022, 0.032)
    width = n_letters * letter_w
    # loop amplitude above W / (2 pi L) makes the advance run backwards at letter tops: loops
    loop = rng.uniform(1.8, 2.8) * letter_w / (2.0 * np.pi)
    # letter heights within about 3-6 cm (DESIGN: handwriting done with the wrist)
    wave = tuple((rng.uniform(0.001, 0.004), rng.uniform(0.3, max(0.6, n_letters / 2.0)),
                  rng.uniform(0.0, 2.0 * np.pi)) for _ in range(3))
    base = CursiveStroke(1.0, start, n_letters, width, loop, rng.uniform(0.1, 0.35),
                         rng.uniform(0.04, 0.045), wave)
    duration = max(0.6, _stroke_length_m(base) / rng.uniform(*speed_m_s))
    return CursiveStroke(duration, start, n_letters, width, loop, base.slant, base.height_m, wave,
                         ramp_s=min(0.25, duration / 4.0))


def _lift(rng, a: np.ndarray, b: np.ndarray) -> Move:
    dist = float(np.linalg.norm(b[:2] - a[:2]))
    return Move(0.6 + dist / rng.uniform(0.2, 0.35), a, b, bump_m=rng.uniform(0.015, 0.03))


def _words(rng, *, target_s: float, n_words: int, speed_m_s: tuple) -> tuple[list, int]:
    """Lines of cursive words across the sheet; a word is one or two strokes with pen lifts.
    Returns the segments and how many sheets they filled (three lines each; a full sheet is
    followed by a fresh one at the same place on the desk, so a page of them all shows the
    later sheets written over the first)."""
    w, h = LETTER_W_M / 2.0, LETTER_H_M / 2.0
    line_v = h - 0.07
    u = -w + 0.01
    segments: list = []
    elapsed = 0.0
    word = 0
    sheets = 1
    while (word < n_words) if target_s <= 0 else (elapsed < target_s):
        n_letters = int(rng.integers(2, 7))
        chunks = [n_letters]
        if n_letters >= 4 and rng.random() < 0.5:
            cut = int(rng.integers(2, n_letters - 1))
            chunks = [cut, n_letters - cut]
        approx_w = n_letters * 0.032 + 0.01
        if u + approx_w > w:
            u = -w + 0.01
            line_v -= 0.075
            if line_v < -h + 0.01:
                line_v = h - 0.07  # next sheet, same place on the desk
                sheets += 1
        for k, letters in enumerate(chunks):
            start = np.array([u + (0.006 if k else 0.0), line_v, 0.0])
            stroke = _cursive(rng, start, letters, speed_m_s)
            if segments:
                segments.append(_lift(rng, segments[-1].end(), start))
                elapsed += segments[-1].duration_s
            segments.append(stroke)
            elapsed += stroke.duration_s
            u = float(stroke.end()[0])
        u += rng.uniform(0.02, 0.03)
        word += 1
    return segments, sheets


def build_path(*, shape: str, rng, static_start_s: float, laps: int = 1, n_words: int = 4,
               duration_s: float | None = None, speed_m_s: tuple = (0.10, 0.16)) -> Path:
    """The whole session: rest hovering above the start, approach, writing, lift, rest."""
    tail_s = 1.0
    sheets = 1
    if shape == "words":
        # with a duration, words continue until it is filled (at least one word)
        target = 0.0 if duration_s is None else max(duration_s - static_start_s - tail_s - 0.6,
                                                    1e-9)
        body, sheets = _words(rng, target_s=target, n_words=n_words, speed_m_s=speed_m_s)
    else:
        corners = shape_corners(shape)
        body = _polygon(corners, rng=rng, laps=laps, speed_m_s=speed_m_s)
        if duration_s is not None:
            need = duration_s - static_start_s - tail_s - 0.6
            elapsed = sum(seg.duration_s for seg in body)
            while elapsed < need:
                lap = _polygon(corners, rng=rng, laps=1, speed_m_s=speed_m_s)
                body += lap
                elapsed += sum(seg.duration_s for seg in lap)
    first = body[0].a if isinstance(body[0], Move) else body[0].start
    hover_m = rng.uniform(0.015, 0.03)
    hover = first + hover_m * _E_H
    last = body[-1].end()
    segments = [Rest(static_start_s, hover), Move(0.6, hover, first)] + body
    segments += [Move(0.5, last, last + hover_m * _E_H), Rest(0.5, last + hover_m * _E_H)]
    total = sum(seg.duration_s for seg in segments)
    if duration_s is not None and total < duration_s:
        segments.append(Rest(duration_s - total + 1.0, last + hover_m * _E_H))
    return Path(segments, sheets)
