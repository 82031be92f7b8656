"""Build time, size on disk and peak memory of database builds.

Usage:
    python bench/bench_build_db.py OUT_ROOT NAME=INPUT [NAME=INPUT ...] [--jobs N]

e.g. ``python bench/bench_build_db.py /tmp/dbs hdm05=../shared/data/hdm05
bandai2=/tmp/bandai2``.  Each build runs in its own child process so that its
peak resident memory (``ru_maxrss`` of the child and its workers) is its own.
Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

CHILD = """
import json, sys, time
from sparsemocap.database import build_database
t0 = time.perf_counter()
db = build_database([sys.argv[2]], sys.argv[1], jobs=int(sys.argv[3]), overwrite=True)
print(json.dumps({"seconds": time.perf_counter() - t0, "frames": db.n_frames,
                  "clips": len(db.clips), "bytes": db.size_bytes()}))
"""


def run_one(out: Path, source: str, jobs: int) -> dict:
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(out), source, str(jobs)], capture_output=True, text=True, check=True
    )
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    # ru_maxrss of RUSAGE_CHILDREN is the largest child so far (KiB on Linux)
    result["peak_rss_mb"] = max(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, before) / 1024
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out_root")
    ap.add_argument("inputs", nargs="+", metavar="NAME=INPUT")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    rows = []
    for item in args.inputs:
        name, source = item.split("=", 1)
        t0 = time.perf_counter()
        r = run_one(Path(args.out_root) / name, source, args.jobs)
        r["wall"] = time.perf_counter() - t0
        rows.append((name, r))
    print("| database | clips | frames | build s | size MB | peak RSS MB (largest process) |")
    print("|---|---|---|---|---|---|")
    for name, r in rows:
        print(
            f"| {name} | {r['clips']} | {r['frames']} | {r['seconds']:.1f} | "
            f"{r['bytes'] / 1e6:.1f} | {r['peak_rss_mb']:.0f} |"
        )


if __name__ == "__main__":
    main()
