"""One exception hierarchy for the whole application, mapped to exit codes in one place.

Exit status (DESIGN.md section 5): 0 success; 2 bad input or usage; 1 any other failure;
130 interrupted. Messages are one line naming the file / field and what is wrong.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


def number_text(value: float, digits: int = 6) -> str:
    """A number quoted in a message as a user would type it: 0.01, 1000, 1e9 (not
    Python's 1e+09), to ``digits`` significant digits."""
    text = f"{value:.{digits}g}"
    if "e" not in text:
        return text
    mantissa, exponent = text.split("e")
    return f"{mantissa}e{int(exponent)}"


class HandfuseError(Exception):
    """Base class of every error handfuse reports to a user."""

    exit_code = EXIT_FAILURE


class UsageError(HandfuseError):
    """Bad command-line flags or values."""

    exit_code = EXIT_BAD_INPUT


class KeywordValueError(UsageError):
    """A library function's keyword argument with a value it cannot take. The command or
    URL the value came from names it as its user gave it (simulate_session's
    ``n_random_outages`` is simulate's --outages and a sim:// URL's 'outages')."""

    def __init__(self, keyword: str, problem: str):
        super().__init__(f"{keyword}: {problem}")
        self.keyword = keyword
        self.problem = problem  # a verb phrase: "must ..."


class ConfigError(HandfuseError):
    """A bad pipeline YAML, profile or other configuration file."""

    exit_code = EXIT_BAD_INPUT


class DataError(HandfuseError):
    """A recording that cannot be used: missing columns, bad timestamps, wrong units..."""

    exit_code = EXIT_BAD_INPUT


class DriverError(HandfuseError):
    """A device or transport failed (port vanished, stream lost, missing driver package)."""

    exit_code = EXIT_FAILURE


class DeviceNotFoundError(DriverError):
    """The device a URL names is not there at all: the URL is what is wrong (exit 2).
    Drivers that reconnect treat it like any other DriverError while retrying."""

    exit_code = EXIT_BAD_INPUT


class MissingDependencyError(DriverError):
    """An optional package a driver needs is not installed."""

    def __init__(self, package: str, purpose: str):
        super().__init__(f"{purpose} needs the Python package '{package}' (pip install {package})")
        self.package = package


def one_line(error: BaseException) -> str:
    """The message of an error folded onto one line, for stderr."""
    text = " ".join(str(error).split())
    return text or type(error).__name__
