"""pylsl, imported with liblsl's informational log lines off.

liblsl writes INFO lines to stderr as it loads (its configuration, its build): noise
above the record status line and the one-line errors. A configuration of the user's own
(LSLAPICFG, or an lsl_api.cfg where liblsl looks for one) stays in charge: it may carry
a lab's network settings, and the content set here would take precedence over it.
"""

from __future__ import annotations

import os
from pathlib import Path

# liblsl's log levels: -2 errors, -1 warnings, 0 info
_QUIET_CONFIG = "[log]\nlevel = -1\n"


def _user_config_exists() -> bool:
    if os.environ.get("LSLAPICFG"):
        return True
    places = (Path.cwd() / "lsl_api.cfg", Path.home() / "lsl_api" / "lsl_api.cfg",
              Path("/etc/lsl_api/lsl_api.cfg"))
    return any(place.is_file() for place in places)


def import_pylsl():
    """The pylsl module (ImportError if it is missing, RuntimeError if liblsl is).
    liblsl reads its configuration once, on first use: the quiet one set here holds
    only if this comes before any other LSL call."""
    import pylsl

    set_content = getattr(pylsl, "set_config_content", None)  # pylsl >= 1.17
    if set_content is not None and not _user_config_exists():
        set_content(_QUIET_CONFIG)
    return pylsl
