"""`handfuse-capture`: the command-line entry point.

Each sub-command lives in ``handfuse_app/commands/<name>.py`` and provides ``HELP`` (one
line), ``add_arguments(parser)`` and ``run(args) -> int``. Command modules import heavy
libraries (numpy, OpenCV, ...) inside ``run`` so that ``--help`` stays fast.
Errors are mapped to exit codes here and nowhere else.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import sys

from handfuse_app import __version__
from handfuse_app.errors import (EXIT_BAD_INPUT, EXIT_FAILURE, EXIT_INTERRUPTED,
                                 HandfuseError, one_line)

# Order is the order shown in --help.
COMMANDS = ("demo", "fuse", "export", "plot", "evaluate", "simulate", "record", "repair",
            "devices", "calibrate", "profile", "pipelines")


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as one line and exit status 2, and takes no
    abbreviated option: `export --out t.csv` was read as --out-dir and refused for a flag
    the user never typed."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # pragma: no cover - exercised via CLI tests
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        sys.exit(EXIT_BAD_INPUT)


def _as_typed(parser, option_string: str, values) -> str:
    """The option's value as the user typed it ('100', not the parsed 100.0): the token
    after this spelling's next occurrence, or after its '='."""
    typed, counts = parser.typed, parser.typed_seen
    wanted = counts.get(option_string, 0)
    counts[option_string] = wanted + 1
    seen = 0
    for i, token in enumerate(typed):
        if token == option_string or token.startswith(option_string + "="):
            if seen == wanted:
                if "=" in token:
                    return token.split("=", 1)[1]
                if not isinstance(values, list) and i + 1 < len(typed):
                    return typed[i + 1]
                break
            seen += 1
    return " ".join(map(str, values)) if isinstance(values, list) else str(values)


def _path(text: str) -> str:
    """A file or directory argument (type="path"): an empty one is refused, as Path('') is
    the current directory ('--out .: is a directory', 'fuse ""' read the directory)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("empty path (give a file or directory name)")
    return text


class _StoreOnce(argparse._StoreAction):
    """A one-value option given twice is refused: argparse keeps the last silently, and
    `--png a.png --png b.png` then wrote one page where two were asked for. So is an
    option given once in each of its spellings (record's --duration and --duration-s)."""

    def __call__(self, parser, namespace, values, option_string=None):
        if option_string is not None:
            given = parser.given_once
            shown = _as_typed(parser, option_string, values)
            if self.dest in given:
                first, value = given[self.dest]
                what = (f"{first} given twice" if first == option_string
                        else f"{first} and {option_string} are one option, given twice")
                takes = (f"give all its values after one {first}" if self.nargs == "+"
                         else "it takes one value")
                parser.error(f"{what} ({value} and {shown}): {takes}")
            given[self.dest] = (option_string, shown)
        super().__call__(parser, namespace, values, option_string)


class _CommandParser(_Parser):
    """A sub-command's parser (and its own sub-commands', as profile list's): it refuses
    arguments it does not know itself, and a one-value option given twice. argparse
    leaves unknown ones to the top-level parser, whose message named no sub-command
    ('handfuse-capture: error: unrecognized arguments')."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # the registry is shared with argument groups: their options are checked too
        self.register("action", None, _StoreOnce)
        self.register("action", "store", _StoreOnce)
        self.register("type", "path", _path)
        self.given_once = {}

    def parse_known_args(self, args=None, namespace=None):
        self.given_once = {}
        self.typed_seen = {}
        self.typed = list(sys.argv[1:] if args is None else args)
        namespace, extras = super().parse_known_args(args, namespace)
        if extras:
            self.error(self._too_many(namespace, extras)
                       or f"unrecognized arguments: {' '.join(extras)}")
        return namespace, extras

    def _too_many(self, namespace, extras):
        """`fuse r0 w2 --out x.csv`: the message for words beyond a command's one
        positional argument ('unrecognized arguments: w2' did not say one SESSION is
        taken); None when the extras are not only such words (an unknown option's value
        is one of them)."""
        positional = [a for a in self._actions if not a.option_strings
                      and not isinstance(a, argparse._SubParsersAction)]
        if len(positional) != 1 or positional[0].nargs not in (None, "?"):
            return None
        taken = getattr(namespace, positional[0].dest, None)
        if taken is None or any(e.startswith("-") for e in extras):
            return None
        name = positional[0].metavar or positional[0].dest.upper()
        return f"give one {name}, not {1 + len(extras)}: {' '.join([str(taken), *extras])}"

    def error(self, message: str) -> None:
        # a mistyped option makes the one meant missing: `--outt x.csv` was refused as
        # "the following arguments are required: --out", the typo unnamed
        if message.startswith("the following arguments are required"):
            unknown = [a for a in getattr(self, "typed", ()) if a.startswith("--")
                       and a.split("=", 1)[0] not in self._option_string_actions]
            if unknown:
                message = f"unrecognized arguments: {' '.join(unknown)} ({message})"
        super().error(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="handfuse-capture",
                     description="Capture handwriting from a wrist IMU fused with a Kinect.")
    parser.add_argument("--version", action="version", version=f"handfuse {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_CommandParser)
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"handfuse_app.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"handfuse_app.commands.{name}":
                continue  # command not built yet
            raise
        cmd = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(cmd)
        cmd.set_defaults(_run=module.run)
    return parser


def _settle_pipeline(args) -> None:
    """--mode live without --pipeline means the live preset (the default preset run
    causally gives a rougher track: its settings are made for smoothing)."""
    if getattr(args, "pipeline", "") is None:
        args.pipeline = "live" if getattr(args, "mode", None) == "live" else "default"


# the commands that fuse a recording in this process (record warms its live fusion up
# itself, saying so)
_FUSING_COMMANDS = ("fuse", "export", "plot", "demo")


# what a Ctrl-C leaves, where a user would wonder (a calibration saves only once it is
# accepted, atomically: "interrupted" alone left them looking for a half-written profile)
_INTERRUPTED_NOTES = {"calibrate": ": nothing saved"}


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _settle_pipeline(args)
    if getattr(args, "_run", None) is None:
        parser.print_help(sys.stderr)
        return EXIT_BAD_INPUT
    note = None
    if args.command in _FUSING_COMMANDS:
        from handfuse_app.first_run import compile_note

        note = compile_note(f"handfuse-capture {args.command}")
    try:
        return int(args._run(args) or 0)
    except HandfuseError as exc:
        sys.stderr.write(f"handfuse-capture {args.command}: {one_line(exc)}\n")
        return exc.exit_code
    except KeyboardInterrupt:
        sys.stderr.write(f"interrupted{_INTERRUPTED_NOTES.get(args.command, '')}\n")
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return EXIT_FAILURE
    except OSError as exc:
        # A path the system cannot even look up is the user's (any command's input or
        # output): every stat of it raises, so it is caught here, not at each use.
        if exc.errno not in (errno.ENAMETOOLONG, errno.ELOOP):
            raise
        return _unusable_path(args.command, exc)
    except RuntimeError as exc:
        # Path.resolve (Python < 3.13) turns the ELOOP of a symlink loop into a
        # RuntimeError, the OSError kept as its context; any other one is a bug.
        loop = exc.__context__
        if not (isinstance(loop, OSError) and loop.errno == errno.ELOOP):
            raise
        return _unusable_path(args.command, loop)
    finally:
        if note is not None:
            note.cancel()


def _unusable_path(command: str, exc: OSError) -> int:
    where = f"{exc.filename}: " if exc.filename else ""
    sys.stderr.write(f"handfuse-capture {command}: {where}{exc.strerror.lower()}\n")
    return EXIT_BAD_INPUT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
