"""Batch throughput: whole recordings reconstructed on 1 and on 2 threads.

    python bench/bench_throughput.py DB_DIR [--copies 4]

The held-out takes of bench/search_data.py (both groups, 4 sensors) are
reconstructed whole (``Reconstructor.run``, mode select, k = 256, w = 8, one
C++ call per recording with the GIL released), one reconstructor per
thread sharing one database; ``--copies`` repeats the list so both threads
stay busy. Prints frames per second for 1 and 2 threads (same work).
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ThreadPoolExecutor

from sparsemocap.database import MotionDatabase
from sparsemocap.reconstruction import Reconstructor

try:
    from search_data import SENSORS4, heldout_files
except ImportError:
    from bench.search_data import SENSORS4, heldout_files

from sparsemocap.mocap_files import load_motion
from sparsemocap.sites import default_sites
from sparsemocap.virtual_sensors import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("db")
    ap.add_argument("--copies", type=int, default=2)
    args = ap.parse_args()
    db = MotionDatabase.open(args.db, verify=False)
    recordings = []
    for group in ("heldout-in", "heldout-out"):
        for f in heldout_files(group):
            m = load_motion(f)
            recordings.append(simulate(m, default_sites(m.skeleton, SENSORS4), fps_out=db.fps))
    work = recordings * args.copies
    frames = sum(r.n_frames for r in work)
    print(
        f"{len(work)} recordings, {frames} frames; database {db.n_frames} frames; {os.cpu_count()} cores (shared)"
    )
    for threads in (1, 2):
        recs = [Reconstructor(db, SENSORS4, k=256, window=8, mode="select") for _ in range(threads)]
        for r in recs:  # build each reconstructor's tree before timing
            r.run(work[0])

        def job(i: int, recs=recs, threads=threads) -> int:
            rec = recs[i % threads]
            done = 0
            for r in work[i::threads]:
                rec.reset()
                done += len(rec.run(r).database_frames)
            return done

        t0 = time.perf_counter()
        with ThreadPoolExecutor(threads) as pool:
            total = sum(pool.map(job, range(threads)))
        dt = time.perf_counter() - t0
        assert total == frames
        print(f"| {threads} thread(s) | {frames / dt:.0f} frames/s | {dt:.1f} s |")


if __name__ == "__main__":
    main()
