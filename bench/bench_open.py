"""Time to open a database: the C++ reader with and without checksums, and MotionDatabase.open.

    python bench/bench_open.py DB_DIR [--repeat 5]

Prints the median of ``--repeat`` opens of each kind (the files are in the
page cache after the first one).
"""

from __future__ import annotations

import argparse
import statistics
import time

from sparsemocap import _core
from sparsemocap.database import MotionDatabase


def timed(fn, repeat: int) -> float:
    fn()  # warm the page cache
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("db")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    rows = [
        (
            "_core.Database(dir, verify=False): manifest, dtypes, shapes, sizes, clip rows",
            lambda: _core.Database(args.db, False),
        ),
        ("_core.Database(dir, verify=True): + SHA-256 of every array", lambda: _core.Database(args.db, True)),
        ("MotionDatabase.open(dir, verify=False)", lambda: MotionDatabase.open(args.db, verify=False)),
        ("MotionDatabase.open(dir) (default verify)", lambda: MotionDatabase.open(args.db)),
    ]
    print("| open | median ms |")
    print("|---|---|")
    for label, fn in rows:
        print(f"| {label} | {timed(fn, args.repeat):.1f} |")


if __name__ == "__main__":
    main()
