"""Reading a YAML configuration file with errors that name the file and line."""

from __future__ import annotations

from pathlib import Path

from handfuse_app.errors import ConfigError


def load_yaml(path: Path, *, what: str = "file"):
    """``yaml.safe_load`` of a file; unreadable or invalid YAML is a ConfigError.

    ``what`` names the kind of file in the message ("profile", "pipeline").
    """
    import yaml

    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {what} ({exc.strerror or exc})") from exc
    except UnicodeDecodeError as exc:  # a binary file, or text saved in another encoding
        raise ConfigError(f"{path}: damaged {what}, not UTF-8 text "
                          f"(byte 0x{exc.object[exc.start]:02x} at offset {exc.start})") from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}: damaged {what}, not valid YAML{where}") from exc
