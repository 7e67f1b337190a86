"""The session simulator's public entry points (implemented in handfuse_app.simulation)."""

from handfuse_app.simulation import *  # noqa: F401,F403
from handfuse_app.simulation import __all__  # noqa: F401
