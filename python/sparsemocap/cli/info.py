"""``sparsemocap info``: summarise a database and verify every checksum."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..errors import DatabaseError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "info",
        help="print a database summary and verify its checksums",
        description="Print the summary of a motion database (frames, clips, performers, classes, "
        "frame rate, sensors, size on disk) and verify the SHA-256 of every array. "
        "Exits with status 1 and names the damaged file when a check fails.",
    )
    p.add_argument("db_dir", metavar="DB_DIR", help="database directory")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-verify", action="store_true", help="skip the checksum verification")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..database import MotionDatabase, verify_database
    from ._outputs import describe_path

    where = Path(args.db_dir)
    if not where.is_dir():  # say what is there, not "does not exist" for a file
        kind = describe_path(where)
        what = "does not exist" if kind == "nothing" else f"is {kind}"
        raise DatabaseError(f"{where}: {what}, not a database directory")
    if not args.no_verify:
        problems = verify_database(args.db_dir)
        if problems:
            for problem in problems:
                print(f"sparsemocap info: damaged: {problem}", file=sys.stderr)
            return 1
    db = MotionDatabase.open(args.db_dir, verify=False)
    summary = db.summary()
    summary["checksums"] = "skipped" if args.no_verify else "ok"
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    per_perf: dict[str, int] = {}
    for c in db.clips:
        per_perf[c.performer or "?"] = per_perf.get(c.performer or "?", 0) + c.length
    print(f"database   {summary['path']}")
    print(f"frames     {summary['frames']} at {summary['fps']:g} fps ({summary['duration_s'] / 60:.1f} min)")
    print(f"clips      {summary['clips']}")
    print("performers " + ", ".join(f"{p} ({n} frames)" for p, n in sorted(per_perf.items())))
    print(f"classes    {len(summary['classes'])}: " + ", ".join(c or "?" for c in summary["classes"]))
    print(f"sensors    {', '.join(summary['sensors'])}")
    print(f"skeleton   {summary['skeleton']} ({summary['nodes']} nodes)")
    print(f"size       {summary['size_bytes'] / 1e6:.1f} MB")
    print(f"schema     {summary['schema_version']} (written by sparsemocap {summary['package_version']})")
    print(f"checksums  {summary['checksums']}")
    return 0
