"""Build a pipeline from YAML and run it.

A pipeline file::

    schema: 1
    name: default
    description: ...
    stages:
      - lowpass: {acc_cutoff_hz: 6.0}
      - madgwick: {}

Each stage is registered with ``@stage("name")`` on a class with a frozen ``Settings``
dataclass (typed fields, defaults, a ``doc`` in the field metadata) and a method
``run(signals) -> Signals``. Unknown stages or keys and ill-typed values are
``ConfigError``s naming the file and the key path.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import re
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Literal, get_args, get_origin


from handfuse_app.errors import ConfigError, number_text

SCHEMA_VERSION = 1
PRESET_DIR = Path(__file__).resolve().parent
PRESETS = ("default", "thesis", "live")
# Stage modules, imported when a pipeline is built (registration is a side effect).
STAGE_MODULES = ("lowpass", "calibrate", "orientation", "gravity", "axes", "latency", "sync",
                 "kalman", "plane", "pen", "flatten")

# The order stages run in, each reading what earlier ones wrote, and the stages each cannot
# do without. Listed otherwise, a stage found nothing to work on and passed the signals on
# untouched (calibrate after madgwick, pen before plane), or kalman failed naming the wrong
# stage ('madgwick, axes, kalman': "needs the axes stage before it"). Without sync the
# Kalman filter gets no Kinect frame and dead-reckons the IMU alone: a minimal pipeline
# of madgwick, gravity, axes and kalman ran without a word to 5 m off the truth.
STAGE_ORDER = ("lowpass", "calibrate", "madgwick", "gravity", "axes", "latency", "sync",
               "kalman", "plane", "pen", "flatten")
STAGE_NEEDS = {"gravity": ("madgwick",), "axes": ("gravity",), "latency": ("axes",),
               "kalman": ("axes", "sync"), "plane": ("kalman",), "pen": ("plane",),
               "flatten": ("pen",)}

_REGISTRY: dict[str, type] = {}
# A number to YAML 1.2 and JSON, text to PyYAML's YAML 1.1, which wants a point and a signed
# exponent (1.0e-3, 1.5e+3): 1e-3 and 1.5e3 were "expected a number, got '1e-3'".
_EXPONENT_NUMBER = re.compile(r"^[-+]?[0-9]+(?:\.[0-9]*)?[eE][-+]?[0-9]+$")


def stage(name: str) -> Callable[[type], type]:
    def register(cls: type) -> type:
        cls.stage_name = name
        _REGISTRY[name] = cls
        return cls
    return register


def registry() -> dict[str, type]:
    for module in STAGE_MODULES:
        importlib.import_module(f"pipelines.stages.{module}")
    return dict(_REGISTRY)


def param(default, doc: str, *, above: float | None = None, at_least: float | None = None,
          at_most: float | None = None, infinite: bool = False, zero_is_off: bool = False,
          **kwargs):
    """A settings field with its documentation; `above` / `at_least` / `at_most` bound a
    number (None passes: an optional setting left unset; at_most keeps out values no
    sensor or hand comes near, which run without error to a blank page); `infinite` lets
    .inf mean "no limit"; `zero_is_off` lets 0 through the bounds, where it turns the
    setting off and a value just above it ended in a traceback or a scan without end."""
    return dataclasses.field(default=default, metadata={"doc": doc, "above": above,
                                                        "at_least": at_least,
                                                        "at_most": at_most,
                                                        "infinite": infinite,
                                                        "zero_is_off": zero_is_off},
                             **kwargs)


def _bound_problem(settings) -> tuple[str, str] | None:
    """The first field outside the bounds its param() declares."""
    for f in dataclasses.fields(settings):
        value = getattr(settings, f.name)
        if value is None or isinstance(value, bool) or \
                (value == 0 and f.metadata.get("zero_is_off")):
            continue
        # .inf passes every lower bound, and most stages turn it into a window length or a
        # gain, where it ends in a traceback deep in numpy: only "no limit" settings take it.
        if isinstance(value, float) and math.isinf(value) and \
                not (value > 0 and f.metadata.get("infinite")):
            return f.name, f"must be a finite number, got {'.inf' if value > 0 else '-.inf'}"
        above, at_least = f.metadata.get("above"), f.metadata.get("at_least")
        off = "0 (off) or " if f.metadata.get("zero_is_off") else ""
        if above is not None and not value > above:
            return f.name, f"must be {off}> {number_text(above)}, got {number_text(value)}"
        if at_least is not None and not value >= at_least:
            return f.name, f"must be {off}>= {number_text(at_least)}, got {number_text(value)}"
        at_most = f.metadata.get("at_most")
        if at_most is not None and not value <= at_most:
            return f.name, f"must be <= {number_text(at_most)}, got {number_text(value)}"
    return None


def _as_yaml(value: Any) -> str:
    """A value quoted back as the YAML file spells it: true, not Python's True; 2020-01-01,
    not datetime.date(2020, 1, 1). Long text and lists are cut short: a pasted list of
    100,000 numbers made a 690-kB error line, nested aliases a MemoryError traceback."""
    import datetime
    import reprlib

    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, float) and "e" in repr(value):  # 2.0 stays 2.0: not a whole number
        return number_text(value)
    if isinstance(value, (datetime.date, datetime.datetime)):
        return value.isoformat()
    short = reprlib.Repr()
    short.maxstring = short.maxother = 60
    short.maxlevel = 2
    return short.repr(value)


def _check_value(value: Any, kind: Any, where: str) -> Any:
    """Validate and normalise one YAML value against a type annotation."""
    origin = get_origin(kind)
    if origin is Literal:
        choices = get_args(kind)
        if value not in choices:
            raise ConfigError(f"{where}: {_as_yaml(value)} is not one of "
                              f"{', '.join(map(repr, choices))}")
        return value
    if origin is typing.Union:
        options = get_args(kind)
        if type(None) in options and (value is None or (
                isinstance(value, str) and value.strip().lower() in ("none", "null"))):
            return None  # the descriptions say 'none'; YAML spells it null
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return _check_value(value, option, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{where}: {value!r} has the wrong type")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {_as_yaml(value)}")
        inner = get_args(kind)
        if len(inner) == 2 and inner[1] is Ellipsis:
            return tuple(_check_value(v, inner[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(inner):
            raise ConfigError(f"{where}: expected {len(inner)} values, got {len(value)}")
        return tuple(_check_value(v, k, f"{where}[{i}]") for i, (v, k) in enumerate(zip(value, inner)))
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {_as_yaml(value)}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected a whole number, got {_as_yaml(value)}")
        return value
    if kind is float:
        if isinstance(value, str) and value.strip().lower() in ("inf", ".inf", "infinity"):
            return float("inf")
        if isinstance(value, str) and _EXPONENT_NUMBER.match(value):
            value = float(value)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {_as_yaml(value)}")
        if value != value:  # YAML's .nan: no setting means anything with it
            raise ConfigError(f"{where}: must be a finite number, got .nan")
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected text, got {_as_yaml(value)}")
        return value
    raise TypeError(f"unsupported settings type {kind!r}")  # a programming error


def build_settings(cls: type, raw: Any, where: str):
    """Settings dataclass instance from a YAML mapping, strictly validated."""
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: expected a mapping of parameters, got {_as_yaml(raw)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(raw) - set(fields), key=str)  # YAML keys may be numbers too
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}: unknown parameter (known: "
                          f"{', '.join(sorted(fields))})")
    values = {name: _check_value(value, hints[name], f"{where}.{name}") for name, value in raw.items()}
    settings = cls(**values)
    problem = _bound_problem(settings)
    check = getattr(settings, "validate", None)
    if problem is None and check is not None:
        problem = check()
    if problem:
        key, message = problem
        raise ConfigError(f"{where}.{key}: {message}")
    return settings


@dataclass(frozen=True)
class Pipeline:
    name: str
    description: str
    source: str
    stages: tuple
    lines: tuple = ()  # the file line of each stage (item_lines), () where not from a file

    def run(self, signals):
        for step in self.stages:
            signals = step.run(signals)
        return signals

    @property
    def stage_names(self) -> list[str]:
        return [s.stage_name for s in self.stages]

    def check_order(self) -> None:
        """A ConfigError naming the file for a stage listed after one that runs later, or
        without the stage it needs before it."""
        names = self.stage_names
        for index, name in enumerate(names):
            where = f"{self.source}: {_stage_ref(index, self.lines)}"
            later = [n for n in names[:index] if STAGE_ORDER.index(n) > STAGE_ORDER.index(name)]
            if later:
                raise ConfigError(f"{where}: stage '{name}' must come before '{later[0]}' "
                                  f"({_stage_ref(names.index(later[0]), self.lines)}); "
                                  f"stages run in the order {', '.join(STAGE_ORDER)}")
            missing = [need for need in STAGE_NEEDS.get(name, ()) if need not in names]
            if missing:
                raise ConfigError(f"{where}: stage '{name}' needs stage '{missing[0]}' "
                                  "before it")


def _stage_ref(index: int, lines: tuple) -> str:
    """'stage 2 (line 9)': a stage as a user counts the list, with its line where known."""
    line = f" (line {lines[index]})" if index < len(lines) else ""
    return f"stage {index + 1}{line}"


def parse_pipeline(document: Any, source: str, lines: tuple = ()) -> Pipeline:
    """The pipeline a YAML document describes; lines: each stage's line in the file
    (yamlfile.item_lines), for the messages."""
    if not isinstance(document, dict):
        raise ConfigError(f"{source}: a pipeline file is a mapping with 'schema' and 'stages'")
    allowed = {"schema", "name", "description", "stages"}
    unknown = sorted(set(document) - allowed, key=str)
    if unknown:
        raise ConfigError(f"{source}: {unknown[0]}: unknown key (known: {', '.join(sorted(allowed))})")
    schema = document.get("schema")
    if schema is None:
        raise ConfigError(f"{source}: schema: missing (this version reads schema {SCHEMA_VERSION})")
    if type(schema) is not int:  # true and 1.0 equal 1 in Python; a version is an integer
        raise ConfigError(f"{source}: schema: expected the integer {SCHEMA_VERSION}, "
                          f"got {_as_yaml(schema)}")
    if schema != SCHEMA_VERSION:
        raise ConfigError(f"{source}: schema: version {schema!r} is not supported "
                          f"(this version reads schema {SCHEMA_VERSION})")
    stages_raw = document.get("stages")
    if not isinstance(stages_raw, list) or not stages_raw:
        raise ConfigError(f"{source}: stages: expected a non-empty list of stages")
    known = registry()
    stages = []
    for index, item in enumerate(stages_raw):
        where = f"{source}: {_stage_ref(index, lines)}"
        if isinstance(item, str):
            item = {item: {}}
        if isinstance(item, dict) and len(item) > 1:
            first, *rest = item
            # a stage below another without its '- ', whether or not the first has
            # parameters ("- lowpass: {...}" then "  madgwick: {}")
            if first in known and rest[0] in known:
                raise ConfigError(f"{where}: '{rest[0]}' is at the indent of '{first}'; "
                                  f"each stage is its own list item ('- {rest[0]}: ...')")
            if first in known and item[first] is None:  # "- lowpass:" then a key below it
                raise ConfigError(f"{where}: '{rest[0]}' is at the indent of '{first}'; a "
                                  f"stage's parameters go under it, indented further, or as "
                                  f"'{first}: {{{rest[0]}: ...}}'")
        if not isinstance(item, dict) or len(item) != 1:
            raise ConfigError(f"{where}: each stage is 'name: {{parameters}}'")
        (name, raw), = item.items()
        if name not in known:
            raise ConfigError(f"{where}: unknown stage '{name}' (known: {', '.join(sorted(known))})")
        earlier = [s.stage_name for s in stages]
        if name in earlier:  # gravity twice takes 1 g off twice; settings belong in one entry
            raise ConfigError(f"{where}: stage '{name}' is already "
                              f"{_stage_ref(earlier.index(name), lines)} "
                              "(each stage runs once: give all its settings there)")
        cls = known[name]
        stages.append(cls(build_settings(cls.Settings, raw, f"{where}: {name}")))
    text = {}
    for key, absent in (("name", Path(source).stem), ("description", "")):
        value = document.get(key)  # a bare 'description:' is None: as if not given
        if value is not None and not isinstance(value, str):  # 'name: [1, 2]' was shown
            raise ConfigError(f"{source}: {key}: expected text, got {_as_yaml(value)}")
        text[key] = absent if value is None else value
    return Pipeline(text["name"], text["description"], source, tuple(stages), tuple(lines))


def load_pipeline(name_or_path: str) -> Pipeline:
    """A preset by name (default, thesis, live) or a user's YAML file by path."""
    if name_or_path in PRESETS:
        path = PRESET_DIR / f"{name_or_path}.yaml"
    else:
        path = Path(name_or_path)
        if not path.exists():
            raise ConfigError(f"pipeline '{name_or_path}': no such preset ({', '.join(PRESETS)}) "
                              "or file")
    from handfuse_app.yamlfile import item_lines, load_yaml

    document = load_yaml(path, what="pipeline")
    pipeline = parse_pipeline(document, str(path), item_lines(path, "stages"))
    pipeline.check_order()
    return pipeline


def describe_stages() -> str:
    """Human-readable list of every stage and parameter with its default (for docs/--help),
    the stages in the order they run (as a pipeline file lists them; alphabetically, axes
    came first and lowpass ninth)."""
    lines = []
    for name, cls in sorted(registry().items(), key=lambda item: STAGE_ORDER.index(item[0])):
        summary = (cls.__doc__ or "").strip().split("\n\n")[0]  # a summary may wrap lines
        lines.append(f"{name}: {' '.join(summary.split())}")
        for f in dataclasses.fields(cls.Settings):
            default = "none" if f.default is None else repr(f.default)
            lines.append(f"  {f.name} = {default}{_bounds_text(f.metadata)}  "
                         f"{f.metadata.get('doc', '')}")
    return "\n".join(lines)


def describe_pipeline(pipeline: Pipeline) -> str:
    """A pipeline's stages as its file would list them, each with the settings that differ
    from the stage's defaults ('  - lowpass: {acc_cutoff_hz: 8.0}'): what a copied and
    edited preset really changes."""
    lines = []
    for step in pipeline.stages:
        changed = [f"{f.name}: {_as_yaml(getattr(step.settings, f.name))}"
                   for f in dataclasses.fields(step.settings)
                   if getattr(step.settings, f.name) != f.default]
        lines.append(f"  - {step.stage_name}: {{{', '.join(changed)}}}")
    return "\n".join(lines)


def _bounds_text(metadata) -> str:
    """' [> 0, <= 1000]', ' [0 or >= 0.01]': the bounds a param() declares ('' for none)."""
    parts = [f"{sign} {number_text(metadata[key])}" for key, sign in
             (("above", ">"), ("at_least", ">="), ("at_most", "<="))
             if metadata.get(key) is not None]
    off = "0 or " if parts and metadata.get("zero_is_off") else ""
    return f" [{off}{', '.join(parts)}]" if parts else ""
