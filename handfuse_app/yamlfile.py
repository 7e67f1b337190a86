"""Reading a YAML configuration file with errors that name the file and line."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from handfuse_app.errors import ConfigError


# a pipeline or profile is a few kB; past this a file is something else
_MAX_YAML_BYTES = 10_000_000


def load_yaml(path: Path, *, what: str = "file"):
    """``yaml.safe_load`` of a file, refusing a key given twice; unreadable or invalid YAML
    is a ConfigError.

    ``what`` names the kind of file in the message ("profile", "pipeline").
    """
    import yaml

    path = Path(path)
    try:
        # read at most that much: /dev/zero named by mistake was read until memory ran out
        # (a pipe, as from <(...), is read as a file is)
        with open(path, "rb") as f:
            data = f.read(_MAX_YAML_BYTES + 1)
        if len(data) > _MAX_YAML_BYTES:
            raise ConfigError(f"{path}: too large for a {what} file (over "
                              f"{_MAX_YAML_BYTES // 1_000_000} MB)")
        text = data.decode("utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {what} ({exc.strerror or exc})") from exc
    except UnicodeDecodeError as exc:  # a binary file, or text saved in another encoding
        raise ConfigError(f"{path}: damaged {what}, not UTF-8 text "
                          f"(byte 0x{exc.object[exc.start]:02x} at offset {exc.start})") from exc
    try:
        return yaml.load(text, Loader=_strict_loader())  # noqa: S506 (a SafeLoader)
    except _DuplicateKey as exc:
        raise ConfigError(f"{path}: line {exc.line}: '{exc.key}' is given twice in one "
                          "mapping") from exc
    except (yaml.YAMLError, RecursionError) as exc:
        raise ConfigError(f"{path}: {what} is not valid YAML{_invalid_yaml(exc, text)}") \
            from exc


def _invalid_yaml(exc, text: str) -> str:
    """_yaml_problem in the pure-Python parser's words, which say more than libyaml's ('but
    found the end of the file', not 'did not find expected node content'): a file that
    does not parse is read again by it; thousands of nested brackets, past its recursion
    limit, are 'nested too deeply' (a RecursionError traceback before)."""
    import yaml

    if _safe_loader() is not yaml.SafeLoader:
        try:
            yaml.load(text, Loader=_strict_loader(pure_python=True))  # noqa: S506
        except (yaml.YAMLError, RecursionError, _DuplicateKey) as pure:
            exc = pure
    if isinstance(exc, RecursionError):
        return ": nested too deeply"
    return _yaml_problem(exc, text) if isinstance(exc, yaml.YAMLError) else ""


def _yaml_problem(exc, text: str) -> str:
    """' at line N: why' for a YAML error: the parser's own words (an unclosed bracket), or
    that a tab indents the line, the common slip (YAML indents with spaces only)."""
    mark = getattr(exc, "problem_mark", None)
    if mark is None:
        return ""
    lines = text.splitlines()
    line = lines[mark.line] if mark.line < len(lines) else ""
    if "\t" in line[: mark.column + 1]:
        why = "a tab indents it (YAML indents with spaces)"
    else:
        why = (getattr(exc, "problem", None) or "").replace("'<stream end>'", "the end of "
                                                               "the file")
    return f" at line {mark.line + 1}" + (f": {why}" if why else "")


def item_lines(path: Path, key: str) -> tuple:
    """The 1-based line of each item of the list under the top-level ``key`` of a YAML
    file that load_yaml read (() where there is none): error messages point at the line
    a user edits, not at a list index they would count from 0."""
    import yaml

    try:
        root = yaml.compose(Path(path).read_text(encoding="utf-8"), Loader=_safe_loader())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return ()
    if not isinstance(root, yaml.MappingNode):
        return ()
    for key_node, value in root.value:
        if isinstance(key_node, yaml.ScalarNode) and key_node.value == key and \
                isinstance(value, yaml.SequenceNode):
            return tuple(item.start_mark.line + 1 for item in value.value)
    return ()


class _DuplicateKey(Exception):
    def __init__(self, key, line: int):
        super().__init__(key)
        self.key, self.line = key, line


def _safe_loader():
    """libyaml's SafeLoader where PyYAML was built with it: the pure-Python one took 35 ms
    for each read of a 40-line pipeline file, twice per fusion (load_yaml, item_lines)."""
    import yaml

    return getattr(yaml, "CSafeLoader", yaml.SafeLoader)


@lru_cache(maxsize=None)
def _strict_loader(pure_python: bool = False):
    """yaml.SafeLoader that refuses a key given twice in one mapping: safe_load keeps the
    last silently, so a pasted ``beta_rad_per_s`` would override the one the user edited.
    libyaml's (_safe_loader) unless pure_python. Built on first use: yaml is not imported
    for --help."""
    import yaml

    class StrictSafeLoader(yaml.SafeLoader if pure_python else _safe_loader()):
        def construct_mapping(self, node, deep=False):
            seen = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)
                if not isinstance(key, (str, int, float, bool)) or key is None:
                    continue  # unhashable or odd keys: SafeLoader's own errors name them
                if key in seen:
                    raise _DuplicateKey(key, key_node.start_mark.line + 1)
                seen.add(key)
            return super().construct_mapping(node, deep=deep)

    return StrictSafeLoader
