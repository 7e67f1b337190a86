"""``sim://...``: simulated devices, so that record / fuse can be tried without hardware.

- ``sim://writing?shape=rectangle&seed=0[&stream=imu|kinect][&speed=1][&loop=1]``
  ``[&plane=desk][&duration_s=S][&outages=N][&laps=N][&words=N]`` plays a
  simulated writing session (``handfuse_app.simulator.simulate_session``; a small built-in
  rectangle if that module is absent) in real time; ``loop=1`` plays it forward and back
  over and over (``back_and_forth``). The IMU side is quantised to int16
  with the typical board scales, encoded as MotionNet v1 frames and decoded by the same
  parser and decoder as the serial / HID drivers. The simulation's parameters take what
  ``handfuse-capture simulate``'s flags of the same meaning take (the same checks).
- ``sim://nine-pose`` is the calibration wizard's simulated board
  (``drivers.sim_ninepose.NinePoseDriver``).
"""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple, Optional

import numpy as np

from drivers.base import DriverUrl
from drivers.motionnet import protocol as p
from drivers.motionnet.decoder import MotionNetDecoder
from drivers.playback import RecordingPlayer
from handfuse_app.errors import KeywordValueError, UsageError

_ACC_SCALE = p.TYPICAL_ACC_LSB_PER_G
_GYR_SCALE = p.TYPICAL_GYR_LSB_PER_DPS_X10 / 10.0
_MAG_SCALE = p.TYPICAL_MAG_NT_PER_LSB


#: URL parameter -> (the simulate flag it stands for (its dest), type)
_SIM_PARAMS = {"shape": ("shape", str), "seed": ("seed", int), "plane": ("plane", str),
               "duration_s": ("duration_s", float), "outages": ("outages", int),
               "laps": ("laps", int), "words": ("words", int)}


class UrlParamNames:
    """Names simulate's values as this URL's parameters, for the simulate command's checks
    (``handfuse_app.commands.simulate.check_values``)."""

    def __init__(self, url_text: str):
        self.url_text = url_text
        self.params = {dest: name for name, (dest, _kind) in _SIM_PARAMS.items()}

    def subject(self, dest: str) -> str:
        return f"device URL '{self.url_text}': parameter '{self.params[dest]}'"

    def given(self, dest: str, value: str = "") -> Optional[str]:
        """'shape=words'; None for a value the URL cannot set (--static-s)."""
        name = self.params.get(dest)
        if name is None:
            return None
        return f"{name}={value}" if value else name


class SimDriver(RecordingPlayer):
    schemes = ("sim",)

    @classmethod
    def for_url(cls, url: DriverUrl) -> type:
        """The class serving this sim URL (the registry asks before constructing)."""
        if url.netloc == "nine-pose":
            from drivers.sim_ninepose import NinePoseDriver
            return NinePoseDriver
        if url.netloc in ("writing", ""):
            return cls
        raise UsageError(f"device URL '{url.text}': unknown simulation '{url.netloc}' "
                         "(known: writing, nine-pose)")

    def __init__(self, url: DriverUrl):
        if self.for_url(url) is not SimDriver:
            raise UsageError(f"device URL '{url.text}' is served by another class; build it "
                             "with drivers.registry.open_driver")
        super().__init__(url)
        from handfuse_app.commands.simulate import SESSION_KEYWORDS, check_values

        given = {dest: url.param(name, None, kind) for name, (dest, kind) in _SIM_PARAMS.items()}
        self.names = UrlParamNames(url.text)
        check_values(given, self.names)
        self.shape = given.pop("shape") or "rectangle"
        self.seed = given.pop("seed") or 0
        self.options = {SESSION_KEYWORDS[dest]: value for dest, value in given.items()
                        if value is not None}
        self.decoder = MotionNetDecoder(source=url.text)
        self._seq = 0

    def _load(self):
        from handfuse_app.commands.simulate import session_error
        try:
            rec = simulated_recording(shape=self.shape, seed=self.seed, **self.options)
        except KeywordValueError as exc:  # outages that do not fit the session, say
            raise session_error(exc, self.names) from exc
        # looped from its end to its start the wrist jumps 10-20 cm, drawn as a line
        return back_and_forth(rec) if self.loop else rec

    def _emit(self, batch):
        if self.stream != "imu":
            return super()._emit(batch)
        frames = encode_imu_frames(batch, first_seq=self._seq)
        self._seq += len(batch)
        decoded = self.decoder.feed(frames, 0.0)
        # the simulator's clock is exact: keep its times, take the values off the wire
        out = replace(decoded, t_s=self._host_times(batch.t_s), source=self.url.text)
        self.stats.samples += len(out)
        self.stats.crc_failures = self.decoder.crc_failures
        return out

    @property
    def info(self) -> dict:
        out = super().info
        out.update(device="MotionNet (simulated)" if self.stream == "imu" else "Kinect (simulated)",
                   shape=self.shape, seed=str(self.seed))
        if self.stream == "imu":
            out.update(serial="SIM00001", rate_hz="200")
        else:
            out.update(joint="WristRight", rate_hz="30")
        return out


def encode_imu_frames(imu, *, first_seq: int = 0, t_us: Optional[np.ndarray] = None) -> bytes:
    """MotionNet sample frames for an ImuStream, quantised with the typical board scales.

    ``t_us`` is the device clock of each sample (default: microseconds since the first)."""
    n = len(imu)
    acc = _quantise(imu.acc_g * _ACC_SCALE)
    gyr = _quantise(imu.gyro_dps * _GYR_SCALE)
    mag = (_quantise(imu.mag / _MAG_SCALE) if imu.mag is not None
           else np.zeros((n, 3), dtype=np.int64))
    if t_us is None:
        t_us = np.rint((imu.t_s - imu.t_s[0]) * 1e6)
    t_us = np.asarray(t_us).astype(np.int64) & 0xFFFFFFFF
    out = bytearray()
    for i in range(n):
        out += p.encode_sample(seq=(first_seq + i) & 0xFFFF, t_us=int(t_us[i]),
                               acc=tuple(int(v) for v in acc[i]),
                               gyr=tuple(int(v) for v in gyr[i]),
                               mag=tuple(int(v) for v in mag[i]))
    return bytes(out)


class FoldPlan(NamedTuple):
    """One period of a stream played forward and back: the play time of each entry (s,
    from 0, increasing), the sample it plays, and whether it plays backwards."""

    t_s: np.ndarray
    index: np.ndarray
    backwards: np.ndarray


def fold_schedule(x_s: np.ndarray, fold_s: float) -> FoldPlan:
    """A stream at session times ``x_s`` (s from the session's start) played forward up to
    ``fold_s`` and then backwards to the start, period 2 fold_s, and so on.

    Looped from its end back to its start, a session jumps there (a written line's end to
    the page's first word: 16-18 cm), and a recording across the seam drew that jump as a
    straight line; played back and forth, the wrist is where it was, at rest (a session
    starts and ends at rest). Samples outside [0, fold_s] are left out; one at either
    fold is played once, not twice in a row."""
    x_s = np.asarray(x_s, dtype=float)
    inside = np.flatnonzero((x_s >= 0) & (x_s <= fold_s))
    back = inside[(x_s[inside] > 0) & (x_s[inside] < fold_s)][::-1]
    t_s = np.concatenate([x_s[inside], 2 * fold_s - x_s[back]])
    backwards = np.concatenate([np.zeros(len(inside), bool), np.ones(len(back), bool)])
    return FoldPlan(t_s, np.concatenate([inside, back]), backwards)


def played_imu(imu, index: np.ndarray, backwards: np.ndarray, *, gyro_bias_dps):
    """The IMU samples ``index`` as a board moving through them (backwards where marked)
    would read them: played backwards in time, the specific force reads the same and the
    rotation turns the other way: the rate is negated, its bias (an offset of the sensor,
    not of the motion) kept."""
    out = imu.slice(index)
    gyro = out.gyro_dps.copy()
    gyro[backwards] = 2 * np.asarray(gyro_bias_dps) - gyro[backwards]
    return replace(out, gyro_dps=gyro)


def gyro_bias_dps(meta: dict) -> np.ndarray:
    """The simulated gyroscope's bias (zero for a session that states none)."""
    try:
        return np.asarray(meta["calibration"]["gyroscope"]["bias_dps"], dtype=float)
    except (KeyError, TypeError):
        return np.zeros(3)


def fold_span_s(rec) -> tuple[float, float]:
    """(t0, fold_s) of back_and_forth: where the recording's streams start, and how long
    it plays forward from there (to the IMU's last sample) before it turns back; one
    period is 2 fold_s."""
    t0 = min(s.t_s[0] for s in (rec.imu, rec.kinect) if s is not None and len(s))
    return float(t0), float(rec.imu.t_s[-1] - t0)


def back_and_forth(rec):
    """The recording played forward and then backwards (``fold_schedule``), as one
    recording twice as long: looped, it repeats with no seam where the wrist jumps."""
    imu, kin = rec.imu, rec.kinect
    t0, fold_s = fold_span_s(rec)
    plan = fold_schedule(imu.t_s - t0, fold_s)
    played = played_imu(imu, plan.index, plan.backwards, gyro_bias_dps=gyro_bias_dps(rec.meta))
    imu = replace(played, t_s=t0 + plan.t_s)
    if kin is not None:
        latency_s = float(rec.meta.get("kinect_latency_s", 0.0))
        plan = fold_schedule(kin.t_s - latency_s - t0, fold_s)  # at capture: latency kept
        kin = replace(kin.slice(plan.index), t_s=t0 + plan.t_s + latency_s)
    return replace(rec, imu=imu, kinect=kin, truth=None)


def _quantise(values: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(np.nan_to_num(values)), -32768, 32767).astype(np.int64)


def simulated_recording(*, shape: str = "rectangle", seed: int = 0, **options):
    """The simulator's session, or a built-in rectangle when the simulator is absent.

    ``options`` go to ``simulate_session`` (duration_s, plane, ...)."""
    try:
        from handfuse_app.simulator import simulate_session
    except ImportError:
        if shape != "rectangle" or options:
            raise UsageError(f"sim://writing: shape '{shape}' needs handfuse_app.simulator "
                             "(only a plain 'rectangle' is built in)") from None
        return builtin_rectangle(seed=seed)
    from handfuse_app.commands.simulate import DEFAULT_WORDS

    if shape == "words" and "duration_s" not in options and "n_words" not in options:
        options = dict(options, n_words=DEFAULT_WORDS)  # as the simulate command
    return simulate_session(shape=shape, seed=seed, **options)


def builtin_rectangle(*, seed: int = 0, duration_s: float = 20.0, imu_rate_hz: float = 200.0,
                      kinect_rate_hz: float = 30.0):
    """A wrist tracing a 21.6 x 28 cm rectangle in the Kinect x-y plane, sensor axes
    parallel to the Kinect's: enough for the drivers and the recorder to have real data."""
    from handfuse_app.samples import TRACKED, ImuStream, KinectStream, Recording

    rng = np.random.default_rng(seed)
    corners = np.array([[0, 0], [0.216, 0], [0.216, 0.28], [0, 0.28], [0, 0]])

    def position(t):
        phase = np.clip((t - 2.0) / (duration_s - 4.0), 0, 1) * 4
        k = np.minimum(phase.astype(int), 3)
        u = phase - k
        s = u * u * (3 - 2 * u)  # smooth start and stop at each corner
        xy = corners[k] + (corners[k + 1] - corners[k]) * s[:, None]
        return np.column_stack([xy[:, 0] - 0.1, xy[:, 1] + 0.1, np.full(t.shape, 1.5)])

    t_imu = np.arange(0, duration_s, 1 / imu_rate_hz)
    pos = position(t_imu)
    acc_m_s2 = np.gradient(np.gradient(pos, t_imu, axis=0), t_imu, axis=0)
    acc_g = acc_m_s2 / 9.80665 + np.array([0.0, 1.0, 0.0])  # y up: gravity reads +1 g on y
    acc_g += rng.normal(0, 0.003, acc_g.shape)
    gyro = rng.normal(0, 0.05, acc_g.shape)
    mag = np.tile([20000.0, -5000.0, 40000.0], (t_imu.size, 1))
    imu = ImuStream(t_imu, acc_g, gyro, mag, np.arange(t_imu.size), "sim")
    t_k = np.arange(0, duration_s, 1 / kinect_rate_hz)
    kin = KinectStream(t_k, position(t_k) + rng.normal(0, 0.002, (t_k.size, 3)),
                       np.full(t_k.size, TRACKED, dtype=np.int8), "sim")
    return Recording(imu=imu, kinect=kin, meta={"simulated": "builtin rectangle"},
                     name="sim-rectangle")
