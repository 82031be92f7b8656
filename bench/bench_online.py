"""Per-frame time of the online core on real databases: k-d tree search +
neighbourhood graph + acceleration reconstruction, single thread.

    python bench/bench_online.py DB_DIR TEST_INPUT... [--k 256] [--window 8] [--frames 3000]

The query stream is the virtual sensors (lwrist, rwrist, lankle, rankle by
default) of mocap takes that are NOT in the database (e.g. a held-out HDM05
performer, or Bandai dataset-1 takes against a dataset-2 database).  Each
frame is timed around ``KdTree.query`` and ``NeighbourhoodGraph.push`` (the
Python calls, binding included), with reconstruction on (the paper's rule)
and off (Tautges) in the same process, interleaved take by take (the takes
form one continuous stream per graph, so counters cover all of them).  Prints
median and 99th percentile per stage, the graph's window-state memory and
the reconstruction counters (the paper's Table 1).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sparsemocap import _core
from sparsemocap.database import MotionDatabase
from sparsemocap.mocap_files import discover, load_motion
from sparsemocap.sites import default_sites
from sparsemocap.virtual_sensors import simulate


def streams(db: MotionDatabase, inputs: list[str], sensors: list[str], limit: int) -> list[np.ndarray]:
    """Feature rows ``[T, 3S]`` float32 of each test take, up to ``limit`` frames in all."""
    out, total = [], 0
    held = {(c.name, c.performer) for c in db.clips}
    for entry in discover(inputs):
        motion = load_motion(entry)
        if (motion.name, motion.performer) in held:
            continue
        sig = simulate(motion, default_sites(motion.skeleton, sensors), fps_out=db.fps)
        out.append(np.ascontiguousarray(sig.features(), dtype=np.float32))
        total += len(out[-1])
        if total >= limit:
            break
    return out


def make_graph(
    db: MotionDatabase, sites: list[int], reconstruct: bool, window: int
) -> _core.NeighbourhoodGraph:
    return _core.NeighbourhoodGraph(
        db.clip_index,
        db.site_positions,
        db.site_orientations,
        db.root_velocity,
        db.root_height,
        db.root_yaw_rate,
        db.fps,
        sites,
        None,
        window=window,
        accel_edges=reconstruct,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("db")
    ap.add_argument("inputs", nargs="+")
    ap.add_argument("--sensors", default="lwrist,rwrist,lankle,rankle")
    ap.add_argument("--k", type=int, default=256)
    ap.add_argument("--window", type=int, default=8)
    ap.add_argument("--frames", type=int, default=3000)
    args = ap.parse_args()
    sensors = args.sensors.split(",")
    db = MotionDatabase.open(args.db, verify=False)
    t0 = time.perf_counter()
    tree = _core.KdTree(db.features(sensors))
    build = time.perf_counter() - t0
    sites = db.site_indices(sensors)
    takes = streams(db, args.inputs, sensors, args.frames)
    if not takes:
        raise SystemExit("no test take outside the database among the inputs")
    graphs = {
        "paper (R)": make_graph(db, sites, True, args.window),
        "tautges (UR)": make_graph(db, sites, False, args.window),
    }
    search, times = [], {name: [] for name in graphs}
    for rows in takes:
        for name, graph in graphs.items():
            for q in rows:
                a = time.perf_counter()
                idx, dist = tree.query(q, args.k)
                b = time.perf_counter()
                graph.push(idx, dist, q)
                c = time.perf_counter()
                if name == "paper (R)":
                    search.append(b - a)
                times[name].append(c - b)
    frames = sum(len(r) for r in takes)
    print(f"database {args.db}: {db.n_frames} frames, {len(db.clips)} clips; tree build {build:.2f} s")
    print(
        f"queries: {frames} frames from {len(takes)} held-out takes; k={args.k}, w={args.window}, "
        f"sensors={','.join(sensors)}; single thread"
    )
    print("| stage | median ms | p99 ms |")
    print("|---|---|---|")
    s = np.array(search) * 1e3
    print(f"| k-d tree search | {np.median(s):.3f} | {np.percentile(s, 99):.3f} |")
    for name, t in times.items():
        t = np.array(t) * 1e3
        total = s + t
        print(f"| graph {name} | {np.median(t):.3f} | {np.percentile(t, 99):.3f} |")
        print(f"| search + graph {name} | {np.median(total):.3f} | {np.percentile(total, 99):.3f} |")
    for name, graph in graphs.items():
        st = graph.stats
        print(
            f"{name}: state {graph.state_bytes / 1024:.1f} KiB; frames {st['frames']}, reconstructed "
            f"frames {st['reconstructed_frames']} (ratio {st['ratio']:.3f}), reconstructed paths "
            f"{st['reconstructed_paths']}"
        )


if __name__ == "__main__":
    main()
