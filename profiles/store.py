"""Where profiles live, and loading, saving (atomically), listing, deleting and choosing one.

Directory: ``--profiles-dir``, else ``$HANDFUSE_PROFILES``, else ``profiles/`` in the
per-user config directory (platformdirs). The bundled profiles (``default``: the identity)
are found after the user's own. A calibration is named ``NAME[@SERIAL][#WHICH]``: WHICH is a
1-based number as ``profile show`` lists it, or the start of its date; the newest is used
otherwise.
"""

from __future__ import annotations

import os
import re
import stat
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

from handfuse_app.errors import ConfigError, UsageError
from profiles.calibration import ImuCalibration
from profiles.schema import (ANY_DEVICE, CalibrationRecord, Profile, parse_profile,
                             profile_to_dict)

ENV_VAR = "HANDFUSE_PROFILES"
BUNDLED_DIR = Path(__file__).resolve().parent
SUFFIX = ".yaml"
_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}$")


@dataclass(frozen=True)
class ProfileEntry:
    name: str
    path: Path
    bundled: bool


def profiles_directory(explicit: str | os.PathLike | None = None) -> Path:
    """The user's profile directory (not created here); a file in its place, or in the place
    of a directory above it, is named as the flag or variable that gave it."""
    if explicit:
        return _not_a_file(Path(explicit).expanduser(), "--profiles-dir")
    if os.environ.get(ENV_VAR):
        return _not_a_file(Path(os.environ[ENV_VAR]).expanduser(), f"${ENV_VAR}")
    import platformdirs

    return _not_a_file(Path(platformdirs.user_config_dir("handfuse")) / "profiles",
                       "the profile directory")


def _not_a_file(path: Path, given_by: str) -> Path:
    # Checked up the tree: calibrate asks before the wizard, not after the user's nine poses,
    # whether the directory it creates on saving can be made.
    existing = next((p for p in (path, *path.parents) if p.exists()), path)
    if existing.exists() and not existing.is_dir():
        where = "is" if existing == path else f"{existing} is"
        raise UsageError(f"{given_by} {path}: {where} not a directory")
    return path


def check_can_save(directory: Path) -> Path:
    """A UsageError for a profile directory no file can be made in, nor the directory itself
    (/proc/x, a read-only disk; root passes the permission bits): found when saving, it came
    after the wizard's poses and lost the fit. Probed with a temporary file in the directory,
    or in the nearest one above it that exists, where write_profile makes it."""
    existing = next(p for p in (directory, *directory.parents) if p.exists())
    try:
        handle, probe = tempfile.mkstemp(prefix=".handfuse-probe.", dir=existing)
    except OSError as exc:
        what = ("no profile can be saved there" if existing == directory else
                f"cannot be made in {existing}")
        raise UsageError(f"profile directory {directory}: {what} "
                         f"({exc.strerror or exc})") from exc
    os.close(handle)
    os.unlink(probe)
    return directory


def check_name(name: str) -> str:
    if not isinstance(name, str) or not _NAME.match(name):
        raise UsageError(f"profile name {name!r}: use letters, digits, '_', '.', '-' "
                         "(at most 64, not starting with '.' or '-')")
    if name.lower().endswith(SUFFIX):  # 'a.yaml' was saved as a.yaml.yaml
        raise UsageError(f"profile name {name!r}: a profile is named without its file's "
                         f"{SUFFIX} (name it {name[:-len(SUFFIX)]!r})")
    return name


def check_serial(serial: str, flag: str) -> str:
    """A serial to file a calibration under, as the user typed it: NAME@SERIAL must name it
    again, and a '#' there starts the calibration's number."""
    if not serial.strip() or serial != serial.strip():
        raise UsageError(f"{flag} {serial!r}: empty, or blank at an end")
    if "#" in serial:
        raise UsageError(f"{flag} {serial!r}: has a '#', which starts the calibration's "
                         "number in NAME@SERIAL#N, so no --profile could name it")
    return serial


def check_not_bundled(name: str) -> str:
    """A name calibrate may save under. A bundled profile's name is refused, as delete
    refuses to delete it: the user's file of that name would hide the bundled one, and
    every other board would find no calibration in it."""
    bundled = _bundled(name)
    if bundled is None:
        return name
    profile = read_profile_file(bundled)
    what = (profile.description or "a calibration") + (
        ", for any board" if ANY_DEVICE in profile.devices else "")
    raise UsageError(f"--profile {name}: '{name}' is the profile bundled with handfuse: "
                     f"{what}; a calibration saved under its name would hide it from every "
                     "other board: choose another name")


def parse_selector(text: str) -> tuple[str, str | None, str | None]:
    """``NAME[@SERIAL][#WHICH]`` -> (name, serial or None, which or None)."""
    rest, hash_, which = text.partition("#")
    if hash_ and not which:
        raise UsageError(f"--profile {text}: no number after '#' (NAME#N names the N-th "
                         "calibration, as 'profile show' numbers them)")
    name, at, serial = rest.partition("@")
    if at and not serial:  # 'carol@' was taken as carol, the recording's own board
        raise UsageError(f"--profile {text}: no board after '@' (NAME@SERIAL names one; "
                         f"NAME alone, the recording's)")
    return check_name(name), (serial or None), (which or None)


def _bundled(name: str) -> Path | None:
    path = BUNDLED_DIR / f"{name}{SUFFIX}"
    return path if path.is_file() else None


def list_profiles(directory: Path) -> list[ProfileEntry]:
    """User profiles, then bundled ones not shadowed by a user profile of the same name."""
    entries = {}
    if directory.is_dir():
        for path in sorted(directory.glob(f"*{SUFFIX}")):
            if _NAME.match(path.stem):
                entries[path.stem] = ProfileEntry(path.stem, path, False)
    for path in sorted(BUNDLED_DIR.glob(f"*{SUFFIX}")):
        entries.setdefault(path.stem, ProfileEntry(path.stem, path, True))
    return list(entries.values())


def read_profile_file(path: Path, *, expected_name: str | None = None) -> Profile:
    from handfuse_app.yamlfile import load_yaml

    return parse_profile(load_yaml(path, what="profile"), source=str(path),
                         expected_name=expected_name)


def find_profile(name: str, directory: Path) -> ProfileEntry | None:
    check_name(name)
    own = directory / f"{name}{SUFFIX}"
    if own.is_symlink() or own.exists():  # as list_profiles: a directory there is damaged
        return ProfileEntry(name, own, False)
    bundled = _bundled(name)
    return ProfileEntry(name, bundled, True) if bundled else None


def load_profile(name: str, directory: Path) -> tuple[Profile, ProfileEntry]:
    entry = find_profile(name, directory)
    if entry is None:
        known = ", ".join(e.name for e in list_profiles(directory)) or "none"
        raise ConfigError(f"no profile named '{name}' in {directory} (known: {known})")
    return read_profile_file(entry.path, expected_name=name), entry


def write_profile(profile: Profile, directory: Path) -> Path:
    """Write ``<directory>/<name>.yaml`` atomically: a temporary file in the same directory,
    flushed to disk, then renamed over the old one, so a crash never leaves half a profile.
    A symbolic link's target is written; the link stays."""
    import yaml

    check_name(profile.name)
    target = directory / f"{profile.name}{SUFFIX}"
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # /proc/x, or no permission: one line, not a traceback
        from handfuse_app.outputs import write_error

        raise write_error(target, "profile", exc) from exc
    text = yaml.safe_dump(profile_to_dict(profile), sort_keys=False, default_flow_style=None,
                          width=100)
    # Refuse to write what we could not read back.
    parse_profile(yaml.safe_load(text), source=str(target), expected_name=profile.name)
    # a profile linked to a file kept elsewhere (a synced folder) is replaced there: renamed
    # over the link, the new calibration went into a file of its own, the kept one left old
    written = target.resolve() if target.is_symlink() else target
    handle, tmp_name = tempfile.mkstemp(prefix=f".{profile.name}.", suffix=".tmp",
                                        dir=written.parent)
    try:
        if written.exists():  # its mode kept: a 0644 profile came back 0600 (mkstemp's)
            os.chmod(handle, stat.S_IMODE(written.stat().st_mode))
        with os.fdopen(handle, "w", encoding="utf-8") as out:
            out.write(text)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp_name, written)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise
    return target


def check_no_case_twin(name: str, directory: Path) -> str:
    """A name calibrate may make a profile under: not one that differs only in case from a
    profile there is ('Alice' beside 'alice', 'DEFAULT' beside the bundled 'default'): on a
    case-insensitive file system (macOS, Windows) the two are one file."""
    twin = next((e.name for e in list_profiles(directory)
                 if e.name != name and e.name.lower() == name.lower()), None)
    if twin is not None:
        raise UsageError(f"--profile {name}: profile '{twin}' exists, and names that differ "
                         f"only in case are one file on macOS and Windows: use '{twin}' or "
                         "another name")
    return name


def add_calibration(name: str, *, serial: str, record: CalibrationRecord,
                    directory: Path) -> Path:
    """Append a calibration for a board to a user profile (created if new); older ones stay."""
    check_not_bundled(name)
    check_no_case_twin(name, directory)
    with _profile_lock(directory):
        entry = find_profile(name, directory)
        if entry is not None:
            profile = read_profile_file(entry.path, expected_name=name)
        else:
            profile = Profile(name=name)
        devices = dict(profile.devices)
        devices[serial] = tuple(devices.get(serial, ())) + (record,)
        return write_profile(replace(profile, devices=devices), directory)


@contextmanager
def _profile_lock(directory: Path):
    """Held while a profile is read, added to and written back: two calibrations saved to
    one profile at once (two boards in a lab) each read the old file, and the second write
    dropped the first's calibration. An advisory lock on the profiles directory itself (no
    lock file left among the profiles); where the system has none (Windows) nothing is
    locked."""
    try:
        import fcntl

        directory.mkdir(parents=True, exist_ok=True)
        handle = os.open(directory, os.O_RDONLY)
    except (ImportError, OSError):  # no lock to be had: write_profile says why it cannot write
        yield
        return
    try:
        fcntl.flock(handle, fcntl.LOCK_EX)
        yield
    finally:
        os.close(handle)  # and with it the lock


def delete_profile(name: str, directory: Path) -> Path:
    entry = find_profile(name, directory)
    if entry is None:
        raise ConfigError(f"no profile named '{name}' in {directory}")
    if entry.bundled:
        raise ConfigError(f"profile '{name}' is bundled with handfuse ({entry.path}) and "
                          "cannot be deleted")
    if entry.path.is_dir():  # never removed with what the user keeps in it
        raise ConfigError(f"{entry.path}: is a directory, not a profile; not deleted")
    entry.path.unlink()
    return entry.path


def select_record(profile: Profile, *, source: str, serial: str | None = None,
                  which: str | None = None) -> tuple[str, int, CalibrationRecord]:
    """(device key, 1-based number, record) of the calibration to use."""
    devices = profile.devices
    where = f"profile '{profile.name}' ({source})"
    if not devices:
        raise ConfigError(f"{where}: has no calibrations")
    if serial is not None:
        key = serial if serial in devices else ANY_DEVICE if ANY_DEVICE in devices else None
        if key is None:  # the way to apply another board's anyway, for who means to
            other = next(iter(devices))
            raise ConfigError(f"{where}: no calibration for device '{serial}' "
                              f"(has: {', '.join(devices)}); calibrate this board, or name "
                              f"another's as {profile.name}@{other}")
    elif len(devices) == 1:
        key = next(iter(devices))
    else:
        raise ConfigError(f"{where}: has calibrations for several devices "
                          f"({', '.join(devices)}); name one as {profile.name}@SERIAL")
    records = devices[key]
    if which is None:
        return key, len(records), records[-1]
    if which.isdigit() and 1 <= int(which) <= len(records):
        return key, int(which), records[int(which) - 1]
    matches = [] if which.isdigit() else [i for i, r in enumerate(records)
                                          if r.date.startswith(which)]
    if not matches:  # one message for every miss: '#-1' was "no calibration dated '-1...'"
        raise ConfigError(f"{where}: no calibration #{which} for device '{key}', "
                          f"{_numbering(records)}")
    return key, matches[-1] + 1, records[matches[-1]]


def _numbering(records) -> str:
    """What '#' can name of a device's calibrations (numbered in the order they were added)."""
    n = len(records)
    if n == 1:
        numbers, dated = "#N is the N-th (#1 here)", "its date"
    else:
        numbers, dated = f"#N is the N-th, #1 the oldest to #{n} the newest", "one's date"
    return f"which has {n}: {numbers}, or the start of {dated} (#{records[-1].date[:10]})"


def recording_serial(meta: dict) -> str | None:
    """The IMU board's serial a recording's ``meta`` names (``serial``, or a device entry of a
    session file's ``devices``), or None."""
    if meta.get("serial"):
        return str(meta["serial"])
    for device in (meta.get("devices") or {}).values():
        if isinstance(device, dict) and device.get("serial") and \
                device.get("kind", "imu") == "imu":  # not the Kinect's
            return str(device["serial"])
    return None


def resolve_calibration(name: str | None, profiles_dir: str | None,
                        serial: str | None = None) -> ImuCalibration:
    """The calibration fuse / export / record apply. ``name`` is ``NAME[@SERIAL][#WHICH]``;
    None means no profile (identity). ``serial`` is the recording's board, if known."""
    return resolve_calibration_described(name, profiles_dir, serial)[0]


def resolve_calibration_described(name: str | None, profiles_dir: str | None,
                                  serial: str | None = None) -> tuple[ImuCalibration, str]:
    """resolve_calibration, and one line on which calibration that is ('' for none): a
    recording that names no board gets the profile's only one, which deserves a word."""
    if name is None:
        return ImuCalibration.identity(), ""
    base, named_serial, which = parse_selector(name)
    directory = profiles_directory(profiles_dir)
    profile, entry = load_profile(base, directory)
    key, number, record = select_record(profile, source=str(entry.path),
                                        serial=named_serial or serial, which=which)
    board = "any board" if key == ANY_DEVICE else f"board {key}"
    text = (f"calibration: profile '{profile.name}', {board}, calibration {number} of "
            f"{len(profile.devices[key])} ({record.date})")
    if named_serial is None and serial is None and key != ANY_DEVICE:
        text += "; the recording names no board: the profile's only one"
    return record.calibration, text


def add_profile_arguments(parser, *, required: bool = False) -> None:
    """``--profile`` and ``--profiles-dir`` for a command that applies or writes a profile."""
    parser.add_argument("--profile", metavar="NAME", required=required,
                        help="calibration profile: NAME, NAME@SERIAL or NAME#N "
                             "(the newest calibration unless one is named)")
    parser.add_argument("--profiles-dir", metavar="DIR",
                        help=f"profile directory (default: ${ENV_VAR} or the per-user "
                             "config directory)")
