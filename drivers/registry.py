"""Driver selection by URL scheme: built-ins plus entry points in group ``handfuse.drivers``.

Built-ins are named as "module:Class" strings and imported only when used.
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points

from drivers.base import Driver, DriverUrl
from handfuse_app.errors import MissingDependencyError, UsageError

ENTRY_POINT_GROUP = "handfuse.drivers"

# scheme -> "module:Class", imported only when used.
BUILTIN: dict[str, str] = {
    "motionnet+serial": "drivers.motionnet.serial_driver:MotionNetSerialDriver",
    "motionnet+hid": "drivers.motionnet.hid_driver:MotionNetHidDriver",
    "kinect+lsl": "drivers.kinect_lsl:KinectLslDriver",
    "kinect+tcp": "drivers.kinect_tcp:KinectTcpDriver",
    "replay": "drivers.replay:ReplayDriver",
    "sim": "drivers.sim:SimDriver",
}


def _entry_point_drivers() -> dict[str, object]:
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def known_schemes() -> list[str]:
    return sorted(set(BUILTIN) | set(_entry_point_drivers()))


def driver_class(scheme: str) -> type[Driver]:
    if scheme in BUILTIN:
        module_name, class_name = BUILTIN[scheme].split(":")
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name and not exc.name.startswith(("drivers", "handfuse_app")):
                raise MissingDependencyError(exc.name, f"driver '{scheme}'") from exc
            raise
        return getattr(module, class_name)
    third_party = _entry_point_drivers()
    if scheme in third_party:
        return third_party[scheme].load()
    raise UsageError(f"unknown device URL scheme '{scheme}://' (known: "
                     f"{', '.join(known_schemes()) or 'none'})")


def class_for_url(parsed: DriverUrl) -> type[Driver]:
    """The driver class for a parsed URL; a class may delegate on the URL (``for_url``),
    as ``sim://`` does for ``sim://nine-pose``."""
    cls = driver_class(parsed.scheme)
    chooser = getattr(cls, "for_url", None)
    return chooser(parsed) if chooser is not None else cls


def open_driver(url: str) -> Driver:
    """Build (not yet open) the driver for a URL; use it as a context manager."""
    parsed = DriverUrl.parse(url)
    driver = class_for_url(parsed)(parsed)
    if parsed.scheme in BUILTIN:  # built-ins read every parameter when built; others may not
        parsed.check_no_unknown_params()
    return driver
