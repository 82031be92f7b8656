"""Per-frame time of the online pipeline and its Python share, before and after
the pipeline moved to C++ (issue 9), side by side in one process.

    python bench/bench_online.py DB_DIR TEST_INPUT... [--frames 2000] [--modes select,optimise]

The query stream is the virtual sensors (lwrist, rwrist, lankle, rankle by
default) of mocap takes that are NOT in the database (e.g. a held-out HDM05
performer).  Two reconstructors run on the same frames, interleaved frame by
frame (their order alternating), one stream per take:

* **before**: ``bench/reference_reconstruction.py``, the Python pipeline over
  ``_core.KdTree`` / ``NeighbourhoodGraph`` / ``PoseSolver`` (up to four
  Python/C++ crossings and up to 32 path objects per frame);
* **after**: :class:`sparsemocap.reconstruction.Reconstructor`, one call into
  ``sparsemocap::Reconstructor`` per frame.

Both do the same C++ work (same search, graph and solver; their poses are
identical, tests/python/test_reconstructor_parity.py), which the C++
Reconstructor times itself (steady clock around search, graph and pose).
The **Python share** of a frame is its wall time (``push`` as a Python
caller sees it) minus that C++ work.  ``run`` is one call per recording
(after) against the reference's loop over ``push`` (before).  The first take
of each sensor subset builds its k-d tree: one warm-up take is run first and
not counted.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from sparsemocap.database import MotionDatabase
from sparsemocap.mocap_files import discover, load_motion
from sparsemocap.reconstruction import Reconstructor
from sparsemocap.sites import default_sites
from sparsemocap.virtual_sensors import SensorSignals, simulate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reference_reconstruction import Reconstructor as ReferenceReconstructor


def held_out_takes(
    db: MotionDatabase, inputs: list[str], sensors: list[str], limit: int
) -> list[SensorSignals]:
    """Virtual sensor signals of test takes outside the database, up to ``limit`` frames in all."""
    out, total = [], 0
    held = {(c.name, c.performer) for c in db.clips}
    for entry in discover(inputs):
        motion = load_motion(entry)
        if (motion.name, motion.performer) in held:
            continue
        sig = simulate(
            motion,
            default_sites(motion.skeleton, sensors),
            fps_out=db.fps,
            step=db.manifest.get("sensor_step"),
        )
        out.append(sig)
        total += sig.n_frames
        if total >= limit:
            break
    return out


def cpp_seconds(rec: Reconstructor) -> float:
    """Seconds the C++ Reconstructor spent in search, graph and pose since its reset."""
    s = rec.stats
    return s["seconds_per_frame"] * max(int(s["frames"]), 1) if s["frames"] else 0.0


def bench_mode(db: MotionDatabase, takes: list[SensorSignals], sensors: list[str], mode: str) -> dict:
    ref = ReferenceReconstructor(db, sensors, mode=mode)
    new = Reconstructor(db, sensors, mode=mode)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref.run(takes[0])  # warm-up: builds the k-d trees
        new.run(takes[0])
        wall_ref, wall_new, work = [], [], []
        for sig in takes[1:]:
            ref.reset()
            new.reset()
            values = sig.select(sensors).values
            for t, frame in enumerate(values):
                before = cpp_seconds(new)
                pair = [(ref, wall_ref), (new, wall_new)]
                for rec, times in pair if t % 2 == 0 else pair[::-1]:
                    a = time.perf_counter()
                    rec.push(frame)
                    times.append(time.perf_counter() - a)
                work.append(cpp_seconds(new) - before)
        run_ref = run_new = 0.0
        for sig in takes[1:]:
            ref.reset()
            new.reset()
            a = time.perf_counter()
            ref.run(sig)
            b = time.perf_counter()
            new.run(sig)
            c = time.perf_counter()
            run_ref, run_new = run_ref + b - a, run_new + c - b
    wall_ref, wall_new, work = (np.array(x) * 1e3 for x in (wall_ref, wall_new, work))
    n = len(work)
    return {
        "mode": mode,
        "frames": n,
        "wall_ref": wall_ref,
        "wall_new": wall_new,
        "work": work,
        "run_ref": 1e3 * run_ref / n,
        "run_new": 1e3 * run_new / n,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("db")
    ap.add_argument("inputs", nargs="+")
    ap.add_argument("--sensors", default="lwrist,rwrist,lankle,rankle")
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--modes", default="select,optimise")
    args = ap.parse_args()
    sensors = args.sensors.split(",")
    db = MotionDatabase.open(args.db, verify=False)
    takes = held_out_takes(db, args.inputs, sensors, args.frames)
    if len(takes) < 2:
        raise SystemExit("need at least two test takes outside the database among the inputs")
    print(f"database {args.db}: {db.n_frames} frames, {len(db.clips)} clips")
    print(
        f"{sum(s.n_frames for s in takes[1:])} frames from {len(takes) - 1} held-out takes (+1 warm-up); "
        f"sensors={','.join(sensors)}; the Reconstructor's defaults; single thread"
    )
    print()
    print(
        "| mode | push wall ms before (median / mean) | after (median / mean) | C++ work ms (median / mean) "
        "| Python share before (median / mean ms, % of time) | after (median / mean ms, %) "
        "| run() ms/frame before | after |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for mode in args.modes.split(","):
        r = bench_mode(db, takes, sensors, mode)
        share_ref = r["wall_ref"] - r["work"]
        share_new = r["wall_new"] - r["work"]
        print(
            f"| {mode} | {np.median(r['wall_ref']):.3f} / {r['wall_ref'].mean():.3f} "
            f"| {np.median(r['wall_new']):.3f} / {r['wall_new'].mean():.3f} "
            f"| {np.median(r['work']):.3f} / {r['work'].mean():.3f} "
            f"| {np.median(share_ref):.3f} / {share_ref.mean():.3f} ({100 * share_ref.sum() / r['wall_ref'].sum():.0f} %) "
            f"| {np.median(share_new):.3f} / {share_new.mean():.3f} ({100 * share_new.sum() / r['wall_new'].sum():.0f} %) "
            f"| {r['run_ref']:.3f} | {r['run_new']:.3f} |"
        )


if __name__ == "__main__":
    main()
