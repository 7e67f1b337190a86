"""`handfuse-capture repair`: complete a session cut off by a crash, or leave out its damaged
bytes (the original is kept); an intact session is left alone."""

from __future__ import annotations

HELP = ("repair a session file cut off by a crash or a full disk, or with damaged bytes "
        "(writes a new file)")


def add_arguments(parser) -> None:
    parser.add_argument("session", type="path", metavar="SESSION.xdf", help="the damaged session")
    parser.add_argument("--out", type="path", metavar="FILE",
                        help="repaired copy (default SESSION.repaired.xdf; never overwritten)")


def run(args) -> int:
    import os

    from handfuse_app.errors import UsageError
    from handfuse_app.outputs import check_name
    from handfuse_app.session_xdf import repair

    if args.out is not None:  # XDF bytes named r.csv would later be read as a CSV
        check_name("--out", args.out, "XDF")
    if os.path.isdir(args.session):  # "cannot read the session (Is a directory)"
        raise UsageError(f"{args.session}: is a directory; repair mends a session file "
                         "(.xdf), and a directory's CSV files are read as they are")
    report = repair(args.session, out=args.out, require_samples=True)
    if report.intact:
        print(f"{report.source}: intact (every stream closed with its footer, no damaged or "
              "cut-off bytes): nothing to repair, nothing written")
        return 0
    from handfuse_app.report import count

    # the streams the copy closes, with what each holds
    closed = ", ".join(f"{name}: {count(n, 'sample')}" for name, n in report.sample_counts.items())
    damaged = (f"left out {report.damaged_bytes} damaged bytes at "
               f"{count(report.damaged_places, 'place')}, " if report.damaged_places else "")
    # the whole samples of a cut-off chunk are written anew: the copy can be the larger
    cut = (f"re-packed the {count(report.salvaged_samples, 'whole sample')} of "
           f"{report.dropped_bytes} cut-off bytes (the rest dropped)" if report.salvaged_samples
           else f"dropped {report.dropped_bytes} cut-off bytes")
    footers = "a footer" if report.footers_added == 1 else "footers"
    # every stream closed already (damage alone): 'closed 0 streams with footers ()'
    closing = (f", closed {count(report.footers_added, 'stream')} with {footers} ({closed})"
               if report.footers_added else "")
    print(f"wrote {report.out}: kept {report.kept_bytes} bytes as they were, {damaged}{cut}"
          f"{closing}")
    return 0
