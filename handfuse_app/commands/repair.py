"""`handfuse-capture repair`: complete a session cut off by a crash (the original is kept)."""

from __future__ import annotations

HELP = "repair a session file cut off by a crash or a full disk (writes a new file)"


def add_arguments(parser) -> None:
    parser.add_argument("session", metavar="SESSION.xdf", help="the damaged session")
    parser.add_argument("--out", metavar="FILE",
                        help="repaired copy (default SESSION.repaired.xdf; never overwritten)")


def run(args) -> int:
    from handfuse_app.session_xdf import repair

    report = repair(args.session, out=args.out, require_samples=True)
    counts = ", ".join(f"{name} {n}" for name, n in report.sample_counts.items()) or "complete"
    print(f"wrote {report.out}: kept {report.kept_bytes} bytes, dropped "
          f"{report.dropped_bytes} cut-off bytes, salvaged {report.salvaged_samples} samples, "
          f"added {report.footers_added} footers ({counts})")
    return 0
