"""Shared fixtures: where the real recordings live, and CLI helpers."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


def shared_data(*parts: str) -> Path:
    """A file under ../shared/data, or skip the test saying it is absent."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real recording {path} is absent (../shared/data not present)")
    return path


def run_cli(*args: str, cwd=None, timeout=300) -> subprocess.CompletedProcess:
    """Run handfuse-capture as a user would (a fresh interpreter)."""
    return subprocess.run([sys.executable, "-m", "handfuse_app", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=timeout)
