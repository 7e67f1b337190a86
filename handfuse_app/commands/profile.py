"""`handfuse-capture profile list [--json] | show NAME [--json] | delete NAME [--yes]`."""

from __future__ import annotations

HELP = "list, show or delete per-user calibration profiles"


def add_arguments(parser) -> None:
    actions = parser.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True
    parents = []
    for name, text in (("list", "list the profiles"),
                       ("show", "show a profile's calibrations"),
                       ("delete", "delete a profile (its file)")):
        sub = actions.add_parser(name, help=text, description=text)
        sub.add_argument("--profiles-dir", type="path", metavar="DIR",
                         help="profile directory (default: $HANDFUSE_PROFILES or the per-user "
                              "config directory)")
        parents.append(sub)
    parents[0].add_argument("--json", action="store_true",
                            help="machine-readable output (name, path, bundled, devices, "
                                 "calibrations, newest; damaged: the error)")
    parents[1].add_argument("name", metavar="NAME",
                            help="NAME, NAME@SERIAL or NAME#N: the calibration that is used")
    parents[1].add_argument("--json", action="store_true",
                            help="machine-readable output (offset_g, scale, bias_dps; "
                                 "gyro_bias_calibrated false: bias_dps is zeros, not a bias)")
    parents[2].add_argument("name", metavar="NAME",
                            help="the profile to delete, every calibration in it (not "
                                 "NAME@SERIAL or NAME#N: one file holds them all)")
    parents[2].add_argument("--yes", action="store_true",
                            help="delete without asking (asked at a terminal; needed "
                                 "without one)")


def run(args) -> int:
    from profiles import store

    directory = store.profiles_directory(args.profiles_dir)
    if args.action == "list":
        return _list(store, directory, as_json=args.json)
    if args.action == "show":
        return _show(store, directory, args.name, as_json=args.json)
    if "@" in args.name or "#" in args.name:  # check_name would explain the letters allowed
        from handfuse_app.errors import UsageError

        raise UsageError(f"'{args.name}' names one calibration; profile delete takes a "
                         "profile NAME and deletes all its calibrations")
    name = store.check_name(args.name)
    if not args.yes and not _delete_confirmed(store, directory, name):
        print(f"profile '{name}' kept")
        return 1
    path = store.delete_profile(name, directory)
    print(f"deleted profile '{name}' ({path})")
    return 0


def _delete_confirmed(store, directory, name: str) -> bool:
    """Asked at a terminal; without one a UsageError: a user's calibrations went at once,
    unasked, even from a script."""
    from handfuse_app.report import count

    import sys

    from handfuse_app.errors import ConfigError, UsageError

    entry = store.find_profile(name, directory)
    if entry is None or entry.bundled or entry.path.is_dir():
        return True  # delete_profile says why it will not
    try:
        profile = store.read_profile_file(entry.path, expected_name=name)
        what = count(sum(len(r) for r in profile.devices.values()), "calibration")
    except ConfigError:
        what = "a damaged profile"
    if not sys.stdin.isatty():
        raise UsageError(f"profile delete {name}: would delete {what} ({entry.path}); give "
                         "--yes to confirm (no terminal to ask at)")
    try:
        answer = input(f"delete profile '{name}', {what} ({entry.path})? [y/N] ")
    except EOFError:  # Ctrl-D: no answer is no (it was a traceback)
        print()
        return False
    return answer.strip().lower() in ("y", "yes")


def _list(store, directory, *, as_json: bool = False) -> int:
    from handfuse_app.report import count

    import json

    from handfuse_app.errors import ConfigError

    listed = []
    for entry in store.list_profiles(directory):
        item = {"name": entry.name, "path": str(entry.path), "bundled": entry.bundled}
        try:
            profile = store.read_profile_file(entry.path, expected_name=entry.name)
        except ConfigError as exc:  # list the others; `show` gives the error in full
            listed.append(dict(item, damaged=str(exc)))
            continue
        records = [r for rs in profile.devices.values() for r in rs]
        listed.append(dict(item, devices=len(profile.devices), calibrations=len(records),
                           newest=max((r.date for r in records), default=None)))
    if as_json:
        print(json.dumps({"directory": str(directory), "profiles": listed}, indent=2))
        return 0
    # the bundled ones are listed with them, so "none yet" is of the user's own
    print(f"profiles in {directory}" + ("" if directory.is_dir() else
                                        " (none of your own yet; calibrate makes one)"))
    for item in listed:
        if "damaged" in item:
            print(f"  {item['name']}: DAMAGED ({item['damaged']})")
            continue
        tag = " (bundled)" if item["bundled"] else ""
        print(f"  {item['name']}{tag}: {count(item['devices'], 'device')}, "
              f"{count(item['calibrations'], 'calibration')}, newest {item['newest'] or '-'}")
    return 0


def _show(store, directory, selector: str, *, as_json: bool) -> int:
    import json

    from handfuse_app.errors import ConfigError
    from profiles.schema import SCHEMA_VERSION, record_to_dict

    name, serial, which = store.parse_selector(selector)
    profile, entry = store.load_profile(name, directory)
    try:
        used = store.select_record(profile, source=str(entry.path), serial=serial, which=which)
    except ConfigError:
        if serial or which:
            raise
        used = None  # several devices and none named: list them all, mark none as used
    if as_json:
        out = {"schema_version": SCHEMA_VERSION, "name": profile.name, "path": str(entry.path),
               "bundled": entry.bundled}
        if used is not None:
            key, number, record = used
            block = record_to_dict(record)
            out.update(serial=key, number=number, date=record.date,
                       accelerometer=block["accelerometer"], gyroscope=block["gyroscope"],
                       gyro_bias_calibrated=record.calibration.gyro_bias_calibrated)
        out["devices"] = {key: [dict(record_to_dict(r), number=i + 1,
                                     gyro_bias_calibrated=r.calibration.gyro_bias_calibrated)
                                for i, r in enumerate(records)]
                          for key, records in profile.devices.items()}
        print(json.dumps(out, indent=2))
        return 0
    print(f"profile '{profile.name}' ({entry.path}{', bundled' if entry.bundled else ''})")
    if profile.description:
        print(f"  {profile.description}")
    for key, records in profile.devices.items():
        print(f"  device {key}:")
        for i, record in enumerate(records, start=1):
            mark = "  <- used" if used is not None and used[:2] == (key, i) else ""
            cal = record.calibration
            residual = ("" if record.residual_mg != record.residual_mg else  # NaN: none kept
                        f", residual {record.residual_mg:.3f} mg (before "
                        f"{record.residual_before_mg:.2f} mg)")
            print(f"    #{i} {record.date}  {record.model}, {record.poses} poses{residual}{mark}")
            bias = (_vec(cal.gyro_bias_dps, "{:+.4f}") if cal.gyro_bias_calibrated
                    else "not calibrated")  # stored as zeros, which would read as a bias
            print("       offset_g " + _vec(cal.offset_g, "{:+.5f}") + "  bias_dps " + bias)
            print("       scale    " + "  ".join(_vec(row, "{:+.5f}") for row in cal.scale))
    return 0


def _vec(values, fmt: str) -> str:
    return "[" + ", ".join(fmt.format(float(v)) for v in values) + "]"
