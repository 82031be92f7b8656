"""Time to open a database: the C++ reader with and without checksums, and MotionDatabase.open.

    python bench/bench_open.py DB_DIR [--repeat 5] [--verify]

Prints the median of ``--repeat`` opens of each kind (the files are in the
page cache after the first one), round robin in one process. "Previous
MotionDatabase.open" is what open() did before it took its metadata from the
C++ reader: the same C++ open, then the manifest parsed again with
``json.loads`` and the skeleton, sites and clips built from that dict (kept
as ``MotionDatabase(path, manifest_dict, arrays)``, the in-memory form). The
SHA-256 rows (a full read of every array) run only with ``--verify``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable

from sparsemocap import _core
from sparsemocap.database import ARRAY_SPECS, MotionDatabase


def previous_open(path: str) -> MotionDatabase:
    """MotionDatabase.open as it was: the manifest parsed a second time in Python."""
    core = _core.Database(path, False)
    manifest = json.loads(core.manifest_json)
    return MotionDatabase(path, manifest, {name: core.array(name) for name in ARRAY_SPECS}, core)


def first_use(path: str) -> None:
    """The new open, then what the old one built eagerly (clips, manifest dict)."""
    db = MotionDatabase.open(path, verify=False)
    db.clips  # noqa: B018 - built on first use
    db.manifest  # noqa: B018 - parsed on first use


def round_robin(rows: list[tuple[str, Callable[[], object]]], repeat: int) -> list[float]:
    """Median ms of each row, the rows interleaved so that load changes hit them alike."""
    for _, fn in rows:
        fn()  # warm the page cache
    times: list[list[float]] = [[] for _ in rows]
    for _ in range(repeat):
        for i, (_, fn) in enumerate(rows):
            t0 = time.perf_counter()
            fn()
            times[i].append(time.perf_counter() - t0)
    return [1e3 * statistics.median(t) for t in times]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("db")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--verify", action="store_true", help="also time the SHA-256 opens (slow)")
    args = ap.parse_args()
    rows: list[tuple[str, Callable[[], object]]] = [
        (
            "`_core.Database(dir, verify=False)`: manifest, dtypes, shapes, sizes, clip rows",
            lambda: _core.Database(args.db, False),
        ),
        (
            "previous `MotionDatabase.open(dir, verify=False)` (manifest parsed again in Python)",
            lambda: previous_open(args.db),
        ),
        (
            "**`MotionDatabase.open(dir, verify=False)`** (metadata from the C++ reader)",
            lambda: MotionDatabase.open(args.db, verify=False),
        ),
        ("`MotionDatabase.open` + first use of `clips` and `manifest`", lambda: first_use(args.db)),
    ]
    if args.verify:
        rows += [
            (
                "`_core.Database(dir, verify=True)`: + SHA-256 of every array",
                lambda: _core.Database(args.db, True),
            ),
            ("`MotionDatabase.open(dir, verify=True)`", lambda: MotionDatabase.open(args.db, verify=True)),
        ]
    print("| open | median ms |")
    print("|---|---|")
    for (label, _), ms in zip(rows, round_robin(rows, args.repeat), strict=True):
        print(f"| {label} | {ms:.1f} |")


if __name__ == "__main__":
    main()
