"""Run the paper's experiments under both protocols and write the reports.

Usage:
    python bench/run_paper_experiments.py [--data DIR] [--out results/hdm05]
        [--protocols lopo,loto] [--experiments all] [--cache DIR] [--jobs N]

For each protocol this is exactly

    sparsemocap evaluate --experiment all --protocol P --data DATA --out OUT/P [--cache DIR] [-j N]

(``sparsemocap evaluate --help``; ``docs/evaluation.md`` section 8; DATA defaults to ``$SPARSEMOCAP_DATA/hdm05``,
else ``../shared/data/hdm05`` next to the repository): error
versus number of sensors, error per motion class, reconstruction statistics
per class, per-frame error of one take and robustness to sensor errors, with
the Reconstructor's default settings.  Each ``OUT/P`` receives ``report.md``,
``results.json`` and the figures; the fold databases go to the cache (never
into ``OUT``, which may be inside the repository).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from sparsemocap.cli import main as cli

REPO = Path(__file__).resolve().parents[1]
# $SPARSEMOCAP_DATA/hdm05 when set (a git worktree has no ../shared next to it)
DATA = (
    Path(os.environ["SPARSEMOCAP_DATA"]) / "hdm05"
    if os.environ.get("SPARSEMOCAP_DATA")
    else REPO.parent / "shared" / "data" / "hdm05"
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA))
    ap.add_argument("--out", default=str(REPO / "results" / "hdm05"))
    ap.add_argument("--protocols", default="lopo,loto")
    ap.add_argument("--experiments", default="all")
    ap.add_argument("--cache", default=None)
    ap.add_argument("--jobs", type=int, default=None)
    args = ap.parse_args()
    for protocol in args.protocols.split(","):
        argv = [
            "evaluate",
            "--experiment",
            args.experiments,
            "--protocol",
            protocol,
            "--data",
            args.data,
            "--out",
            str(Path(args.out) / protocol),
        ]
        if args.cache:
            argv += ["--cache", args.cache]
        if args.jobs:
            argv += ["--jobs", str(args.jobs)]
        t0 = time.perf_counter()
        print("sparsemocap " + " ".join(argv), flush=True)
        status = cli(argv)
        print(f"{protocol}: exit {status}, {time.perf_counter() - t0:.0f} s", flush=True)
        if status:
            return status
    return 0


if __name__ == "__main__":
    sys.exit(main())
