"""The calibration-profile file format: data model, validation on load, and plain dicts out.

One profile per user (``<name>.yaml``)::

    schema_version: 1
    name: alice
    devices:                      # keyed by the board's serial; "*" matches any board
      MN000042:                   # oldest first; the newest is used unless one is named
        - date: "2026-12-12T05:40:28Z"
          model: frosio9          # or axis6 (offset + scale per axis)
          poses: 9
          residual_mg: 0.4        # RMS of |a| - 1 g over the poses after the fit
          residual_before_mg: 41.3
          source: sim://nine-pose
          accelerometer: {offset_g: [x, y, z], scale: [[..], [..], [..]]}
          gyroscope: {bias_dps: [x, y, z]}

Every bad value is a ConfigError naming the file and the key path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import date as dt_date, datetime, timezone

import numpy as np

from handfuse_app.errors import ConfigError
from profiles.calibration import ImuCalibration

SCHEMA_VERSION = 1
ANY_DEVICE = "*"
MODELS = ("frosio9", "axis6", "identity")

# Plausibility bounds for a MEMS accelerometer / gyro on a wrist board.
MAX_OFFSET_G = 0.5
SCALE_EIGENVALUE_RANGE = (0.5, 2.0)
MAX_SCALE_CONDITION = 2.0
MAX_GYRO_BIAS_DPS = 50.0
# The fit returns an exactly symmetric S; allow for a hand-edited file's rounding.
_SYMMETRY_TOLERANCE = 1e-6

_TOP_KEYS = {"schema_version", "name", "description", "devices"}
_RECORD_KEYS = {"date", "model", "poses", "residual_mg", "residual_before_mg", "source",
                "accelerometer", "gyroscope"}
_RECORD_REQUIRED = {"date", "accelerometer", "gyroscope"}


@dataclass(frozen=True)
class CalibrationRecord:
    """One calibration of one board, as stored in a profile."""

    date: str  # ISO 8601, UTC
    calibration: ImuCalibration
    model: str = "frosio9"
    poses: int = 0
    residual_mg: float = float("nan")
    residual_before_mg: float = float("nan")
    source: str = ""


@dataclass(frozen=True)
class Profile:
    name: str
    devices: dict = field(default_factory=dict)  # serial -> tuple[CalibrationRecord] (oldest first)
    description: str = ""


def utc_now_iso() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def scale_problem(scale: np.ndarray) -> str | None:
    """Why a scale matrix S is unusable (not symmetric, not positive definite, badly
    conditioned, implausible), or None if it is fine."""
    scale = np.asarray(scale, float)
    if not np.allclose(scale, scale.T, rtol=0.0, atol=_SYMMETRY_TOLERANCE):
        return "is not symmetric"
    eig = np.linalg.eigvalsh(scale)
    if np.any(eig <= 0):
        return f"is not positive definite (eigenvalues {_fmt(eig)})"
    low, high = SCALE_EIGENVALUE_RANGE
    if eig[0] < low or eig[-1] > high:
        return f"has eigenvalues {_fmt(eig)} outside the plausible {low}..{high}"
    if eig[-1] / eig[0] > MAX_SCALE_CONDITION:
        return (f"is badly conditioned (eigenvalue ratio {eig[-1] / eig[0]:.2f} > "
                f"{MAX_SCALE_CONDITION})")
    return None


def offset_problem(offset_g: np.ndarray) -> str | None:
    worst = float(np.max(np.abs(offset_g)))
    if worst > MAX_OFFSET_G:
        return f"reaches {worst:.3f} g, beyond the plausible {MAX_OFFSET_G} g"
    return None


def gyro_bias_problem(bias_dps: np.ndarray) -> str | None:
    worst = float(np.max(np.abs(bias_dps)))
    if worst > MAX_GYRO_BIAS_DPS:
        return f"reaches {worst:.1f} deg/s, beyond the plausible {MAX_GYRO_BIAS_DPS} deg/s"
    return None


def _kind(value) -> str:
    """What a YAML value is, in the file's words (type names read 'got a int')."""
    kinds = {list: "a list", str: "text", bool: "true/false", int: "a number",
             float: "a number"}
    return kinds.get(type(value), type(value).__name__)


def _fmt(values) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in np.ravel(values)) + "]"


class _Checker:
    """Validation helpers that know the file name for their messages."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, what: str):
        where = f"{key}: " if key else ""  # no key path: the document's top level
        raise ConfigError(f"{self.source}: {where}{what}")

    def mapping(self, value, key: str, *, allowed: set, required: set = frozenset()) -> dict:
        if not isinstance(value, dict):
            at = "" if key else " at the top level"
            self.fail(key, f"expected a mapping{at}, got {_kind(value)}")
        for name in value:
            if name not in allowed:
                self.fail(f"{key}.{name}" if key else str(name),
                          f"unknown key (known: {', '.join(sorted(allowed))})")
        for name in sorted(required - set(value)):
            self.fail(f"{key}.{name}" if key else name, "missing")
        return value

    def array(self, value, key: str, shape: tuple) -> np.ndarray:
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{self.source}: {key}: expected numbers, got {value!r}") from exc
        if arr.shape != shape:
            self.fail(key, f"expected shape {shape}, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            self.fail(key, "contains a value that is not finite")
        return arr

    def number(self, value, key: str, *, integer: bool = False, at_least=None) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, f"expected a number, got {value!r}")
        if integer and not isinstance(value, int):
            self.fail(key, f"expected a whole number, got {value!r}")
        if not math.isfinite(value):
            self.fail(key, "is not finite")
        if at_least is not None and value < at_least:
            self.fail(key, f"is {value}, expected at least {at_least}")
        return value

    def text(self, value, key: str) -> str:
        if not isinstance(value, str):
            self.fail(key, f"expected a string, got {value!r}")
        return value


def _parse_record(check: _Checker, raw, key: str) -> CalibrationRecord:
    rec = check.mapping(raw, key, allowed=_RECORD_KEYS, required=_RECORD_REQUIRED)
    date = rec["date"]
    if isinstance(date, datetime):  # YAML turns an unquoted timestamp into a datetime
        if date.tzinfo is not None:  # 13:00+02:00 is 11:00Z, not 13:00Z
            date = date.astimezone(timezone.utc)
        date = date.strftime("%Y-%m-%dT%H:%M:%SZ")
    elif isinstance(date, dt_date):  # ... and an unquoted day (2026-12-20) into a date
        date = date.isoformat()
    date = check.text(date, f"{key}.date")
    try:
        moment = datetime.fromisoformat(date.replace("Z", "+00:00"))
    except ValueError as exc:
        raise ConfigError(f"{check.source}: {key}.date: not an ISO 8601 date: {date!r}") from exc
    if moment.tzinfo is not None and moment.utcoffset():
        # written with an offset (quoted, so YAML left it text): in UTC, as the dates are
        # compared as text to find the newest calibration
        date = moment.astimezone(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    acc = check.mapping(rec["accelerometer"], f"{key}.accelerometer",
                        allowed={"offset_g", "scale"}, required={"offset_g", "scale"})
    gyro = check.mapping(rec["gyroscope"], f"{key}.gyroscope", allowed={"bias_dps"},
                         required={"bias_dps"})
    offset_g = check.array(acc["offset_g"], f"{key}.accelerometer.offset_g", (3,))
    scale = check.array(acc["scale"], f"{key}.accelerometer.scale", (3, 3))
    bias_dps = check.array(gyro["bias_dps"], f"{key}.gyroscope.bias_dps", (3,))
    for problem, where in ((offset_problem(offset_g), "accelerometer.offset_g"),
                           (scale_problem(scale), "accelerometer.scale"),
                           (gyro_bias_problem(bias_dps), "gyroscope.bias_dps")):
        if problem:
            check.fail(f"{key}.{where}", problem)
    model = check.text(rec.get("model", "frosio9"), f"{key}.model")
    if model not in MODELS:
        check.fail(f"{key}.model", f"unknown model {model!r} (known: {', '.join(MODELS)})")
    # a count and RMS values: a hand edit to -3 poses or -5 mg was shown as if measured
    poses = check.number(rec.get("poses", 0), f"{key}.poses", integer=True, at_least=0)
    residual = check.number(rec.get("residual_mg", float("nan")), f"{key}.residual_mg",
                            at_least=0) if "residual_mg" in rec else float("nan")
    before = check.number(rec["residual_before_mg"], f"{key}.residual_before_mg",
                          at_least=0) if "residual_before_mg" in rec else float("nan")
    source = check.text(rec.get("source", ""), f"{key}.source")
    scale = 0.5 * (scale + scale.T)
    return CalibrationRecord(date=date, calibration=ImuCalibration(offset_g, scale, bias_dps),
                             model=model, poses=int(poses), residual_mg=float(residual),
                             residual_before_mg=float(before), source=source)


def parse_profile(data, *, source: str, expected_name: str | None = None) -> Profile:
    """Validate a loaded YAML document; ``source`` (the file) names every error."""
    check = _Checker(source)
    if data is None:
        check.fail("(document)", "empty file, expected a profile mapping")
    doc = check.mapping(data, "", allowed=_TOP_KEYS, required={"schema_version", "devices"})
    version = doc["schema_version"]
    if isinstance(version, bool) or not isinstance(version, int):
        check.fail("schema_version", f"expected a whole number, got {version!r}")
    if version > SCHEMA_VERSION:
        check.fail("schema_version", f"is {version}, newer than this handfuse understands "
                                     f"({SCHEMA_VERSION}); upgrade handfuse")
    if version < 1:
        check.fail("schema_version", f"is {version}, expected {SCHEMA_VERSION}")
    name = check.text(doc.get("name", expected_name or ""), "name")
    if expected_name is not None and name != expected_name:
        check.fail("name", f"is {name!r} but the file is named for profile {expected_name!r}")
    devices_raw = doc["devices"]
    if not isinstance(devices_raw, dict):
        check.fail("devices", f"expected a mapping of serial -> list, got "
                              f"{type(devices_raw).__name__}")
    devices = {}
    for serial, records in devices_raw.items():
        key = f"devices.{serial}"
        if not isinstance(serial, str) or not serial:
            check.fail(key, "device serial must be a non-empty string")
        if not isinstance(records, list) or not records:
            check.fail(key, "expected a non-empty list of calibrations")
        parsed = [_parse_record(check, r, f"{key}[{i}]") for i, r in enumerate(records)]
        devices[serial] = tuple(sorted(parsed, key=lambda r: r.date))
    description = check.text(doc.get("description", ""), "description")
    return Profile(name=name, devices=devices, description=description)


def record_to_dict(record: CalibrationRecord) -> dict:
    """Plain types (YAML and JSON); accelerometer / gyroscope blocks per DESIGN.md section 4."""
    cal = record.calibration
    out = {"date": record.date, "model": record.model, "poses": record.poses}
    for name in ("residual_mg", "residual_before_mg"):
        value = getattr(record, name)
        if math.isfinite(value):
            out[name] = round(float(value), 4)
    if record.source:
        out["source"] = record.source
    out["accelerometer"] = {"offset_g": [float(v) for v in cal.offset_g],
                            "scale": [[float(v) for v in row] for row in cal.scale]}
    out["gyroscope"] = {"bias_dps": [float(v) for v in cal.gyro_bias_dps]}
    return out


def profile_to_dict(profile: Profile) -> dict:
    out = {"schema_version": SCHEMA_VERSION, "name": profile.name}
    if profile.description:
        out["description"] = profile.description
    out["devices"] = {serial: [record_to_dict(r) for r in records]
                      for serial, records in profile.devices.items()}
    return out
