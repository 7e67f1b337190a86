"""A note for a person kept waiting by the first run on a machine, while numba compiles
the fusion's kernels into its cache (later runs load them at once)."""

from __future__ import annotations

import importlib.util
import os
import sys
import threading
from pathlib import Path

# a run that loads the kernels from the cache is done long before this
NOTE_AFTER_S = 2.0


def note_wanted(stream, quiet: bool = False) -> bool:
    """Whether a wait is explained: to a person at a terminal, not into a script's log,
    where an error after it would no longer be the one line."""
    isatty = getattr(stream, "isatty", None)
    return not quiet and callable(isatty) and bool(isatty())


def kernels_cached() -> bool:
    """Whether numba's cache beside pipelines/kernels.py holds compiled kernels (found
    without importing it: that would load numba). A cache kept elsewhere
    (NUMBA_CACHE_DIR) counts as present."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return True
    spec = importlib.util.find_spec("pipelines.kernels")
    if spec is None or spec.origin is None:
        return True
    return any((Path(spec.origin).parent / "__pycache__").glob("kernels.*.nbi"))


def compile_note(what: str, stream=None) -> threading.Timer | None:
    """A started timer that writes, after NOTE_AFTER_S, why the first run waits (cancel it
    when the work is done); None where no note is wanted or the kernels are cached."""
    stream = sys.stderr if stream is None else stream
    if not note_wanted(stream) or kernels_cached():
        return None
    note = threading.Timer(NOTE_AFTER_S, lambda: stream.write(
        f"{what}: the fusion's kernels are compiled on the first run on a machine "
        "(up to half a minute, once) ...\n"))
    note.daemon = True
    note.start()
    return note
