"""Scaling of the search and of the whole online step, latency and memory; PNG plots.

    python bench/bench_scaling.py DB_DIR [--out docs/img] [--frames 300] [--max-frames 2000000]

1. k-NN search (one query at a time, single thread) versus database size:
   the first N rows (10k ... all real frames, then mirrored and time-warped
   copies up to --max-frames, bench/augment_db.py), k = 16 / 64 / 256 /
   1024, our KdTree and napf side by side (napf only if installed); the
   memory of each tree (process RSS grown by building it).
2. Whole online step (Reconstructor.push, mode select, 4 sensors, k = 256,
   w = 8, the other settings the defaults) versus N: median ms per frame, the
   memory the Reconstructor adds (RSS after its first push, which builds its
   k-d tree, minus RSS before) and the database arrays' bytes.
3. Whole step on the real database versus k (w = 8) and versus w (k = 256),
   and the window state (NeighbourhoodGraph.state_bytes) versus k and w.
The step timings of 2 and of 3 are each taken round robin: one reconstructor
per configuration, every frame pushed to all of them in turn.

Queries: the out-of-class held-out takes of bench/search_data.py
(consecutive frames). Writes scaling_search.png, scaling_step.png and
scaling_memory.png; prints markdown tables and the process's peak RSS.
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import os
import resource
import time
from pathlib import Path

import numpy as np

from sparsemocap import _core
from sparsemocap.database import MotionDatabase
from sparsemocap.reconstruction import Reconstructor

try:
    from augment_db import augmented, first_rows
    from search_data import SENSORS4, heldout_queries
except ImportError:
    from bench.augment_db import augmented, first_rows
    from bench.search_data import SENSORS4, heldout_queries

MB = 1 << 20


def rss_bytes() -> int:
    """Resident set size of this process now, after returning freed heap to the OS."""
    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except OSError:  # not glibc
        pass
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def peak_rss_bytes() -> int:
    """Peak resident set size of this process so far (Linux: ru_maxrss in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def per_query_us(fn, Q: np.ndarray, k: int, repeat: int = 3) -> float:
    best = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for q in Q:
            fn(q, k)
        best.append((time.perf_counter() - t0) / len(Q))
    return 1e6 * float(np.median(best))


def search_scaling(rows: np.ndarray, Q: np.ndarray, sizes: list[int], ks: list[int]) -> dict:
    try:
        import napf
    except ImportError:
        napf = None
    out: dict = {"ours": {k: [] for k in ks}, "napf": {k: [] for k in ks}, "tree_bytes": []}
    for n in sizes:
        before = rss_bytes()
        tree = _core.KdTree(rows[:n])
        out["tree_bytes"].append((n, rss_bytes() - before))
        kdt = napf.KDT(np.ascontiguousarray(rows[:n]), metric=2) if napf else None
        for k in ks:
            if k > n:
                continue
            out["ours"][k].append((n, per_query_us(lambda q, kk, t=tree: t.query(q, kk), Q, k)))
            if kdt is not None:
                out["napf"][k].append(
                    (n, per_query_us(lambda q, kk, t=kdt: t.knn_search(q[None, :], kk, 1), Q, k))
                )
            print(
                f"search N={n} k={k}: ours {out['ours'][k][-1][1]:.0f} us"
                + (f", napf {out['napf'][k][-1][1]:.0f} us" if kdt is not None else ""),
                flush=True,
            )
        del tree, kdt
    return out


def make_stepper(db: MotionDatabase, first: np.ndarray, k: int, w: int) -> tuple[object, int]:
    """A Reconstructor's core after one untimed push (which builds the k-d tree
    of the sensor subset), and the RSS it added."""
    before = rss_bytes()
    core = Reconstructor(db, SENSORS4, k=k, window=w, mode="select")._core
    core.push(first)
    return core, rss_bytes() - before


def round_robin_ms(cores: list, readings: np.ndarray) -> list[float]:
    """Median ms of push per reconstructor, pushing each frame to all of them in
    turn, so that load changes during the run hit every configuration alike."""
    times: list[list[float]] = [[] for _ in cores]
    for frame in readings:
        for i, core in enumerate(cores):
            t0 = time.perf_counter()
            core.push(frame)
            times[i].append(time.perf_counter() - t0)
    return [1e3 * float(np.median(t)) for t in times]


def explain(core) -> str:
    """What a reconstructor's time went to: the share of frames that ran the
    reconstruction edges and the search's share of its time (its own counters)."""
    st = core.stats
    share = st["search_seconds_per_frame"] / max(st["seconds_per_frame"], 1e-12)
    return f"reconstruction at {100 * st['ratio']:.0f} % of frames, search {100 * share:.0f} % of the time"


def window_state_bytes(db: MotionDatabase, Q: np.ndarray, k: int, w: int, frames: int = 30) -> int:
    """NeighbourhoodGraph.state_bytes after ``frames`` pushes (constant after warm-up)."""
    tree = _core.KdTree(np.ascontiguousarray(db.features(SENSORS4), np.float32))
    graph = _core.NeighbourhoodGraph(
        db.clip_index,
        db.site_positions,
        db.site_orientations,
        db.root_velocity,
        db.root_height,
        db.root_yaw_rate,
        db.fps,
        db.site_indices(SENSORS4),
        window=w,
        n_paths=64,
    )
    for q in Q[:frames]:
        i, d = tree.query(q, k)
        graph.push(i, d, q)
    return graph.state_bytes


def database_bytes(db: MotionDatabase) -> int:
    """Bytes of the database's arrays (all of them resident once touched)."""
    return sum(db.array(name).nbytes for name in db.manifest["arrays"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("db")
    ap.add_argument("--out", default="docs/img")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--max-frames", type=int, default=2_000_000, help="largest (augmented) database")
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    real = MotionDatabase.open(args.db, verify=False)
    Q = np.concatenate(heldout_queries("heldout-out", SENSORS4, real.fps, limit=args.frames))[: args.frames]
    Q = np.ascontiguousarray(Q, np.float32)
    readings = Q.reshape(len(Q), -1, 3).astype(np.float64)

    # 3. The real database: step versus k and w, window state.
    configs = [(k, 8) for k in (16, 64, 256, 1024)] + [(256, w) for w in (3, 4, 16)]
    cores = [make_stepper(real, readings[0], k, w)[0] for k, w in configs]
    ms = dict(zip(configs, round_robin_ms(cores, readings[1:]), strict=True))
    for (k, w), core in zip(configs, cores, strict=True):
        print(f"step k={k} w={w}: {ms[(k, w)]:.3f} ms; {explain(core)}", flush=True)
    del cores
    by_k = [(k, ms[(k, 8)]) for k in (16, 64, 256, 1024)]
    by_w = [(w, ms[(256, w)]) for w in (3, 4, 8, 16)]
    state = {(k, w): window_state_bytes(real, Q, k, w) for k in (16, 64, 256, 1024) for w in (3, 8, 16)}

    # 1, 2. Versus N, up to the augmented database.
    t0 = time.perf_counter()
    big = augmented(real, max(args.max_frames, len(real)))
    print(
        f"augmented database: {len(big)} frames, {len(big.clips)} clips, {database_bytes(big) / MB:.0f} MB "
        f"in {time.perf_counter() - t0:.1f} s",
        flush=True,
    )
    del real
    rows = np.ascontiguousarray(big.features(SENSORS4), np.float32)
    real_frames = sum(c.length for c in big.clips if c.name.endswith("~orig-x1"))
    sizes = sorted(
        {n for n in (10_000, 30_000, 100_000, 200_000) if n < real_frames}
        | {real_frames}
        | {n for n in (1_000_000, 2_000_000) if real_frames < n <= len(big)}
        | {len(big)}
    )
    ks = [16, 64, 256, 1024]
    res = search_scaling(rows, Q, sizes, ks)
    del rows
    cores, grown, nbytes = [], [], []
    for n in sizes:
        db = first_rows(big, n)
        core, g = make_stepper(db, readings[0], 256, 8)
        cores.append(core)
        grown.append(g)
        nbytes.append(database_bytes(db))
        print(f"N={n}: Reconstructor +{g / MB:.0f} MB, peak RSS {peak_rss_bytes() / MB:.0f} MB", flush=True)
    # More configurations versus N (k = 64 and 1024, w = 8), in the same round robin.
    others = [(64, 8), (1024, 8)]
    for k, w in others:
        for n in sizes:
            cores.append(make_stepper(first_rows(big, n), readings[0], k, w)[0])
    print(f"{len(cores)} reconstructors, peak RSS {peak_rss_bytes() / MB:.0f} MB", flush=True)
    step = round_robin_ms(cores, readings[1:])
    steps = list(zip(sizes, step[: len(sizes)], grown, nbytes, strict=True))
    by_n = {(256, 8): step[: len(sizes)]}
    for i, kw in enumerate(others):
        by_n[kw] = step[len(sizes) * (i + 1) : len(sizes) * (i + 2)]
    for (n, t, _, _), core in zip(steps, cores[: len(sizes)], strict=True):
        print(f"step N={n} k=256 w=8: {t:.3f} ms; {explain(core)}", flush=True)
    for i, (k, w) in enumerate(others):
        for j, n in enumerate(sizes):
            core = cores[len(sizes) * (i + 1) + j]
            print(f"step N={n} k={k} w={w}: {by_n[(k, w)][j]:.3f} ms; {explain(core)}", flush=True)
    del cores
    peak = peak_rss_bytes()

    print_tables(res, ks, steps, state, by_k, by_w, real_frames, peak)
    plots(plt, Path(args.out), res, ks, steps, by_n, sizes, by_k, by_w, real_frames)


def print_tables(res, ks, steps, state, by_k, by_w, real_frames, peak) -> None:
    """Markdown tables of everything measured."""
    tree = dict(res["tree_bytes"])
    print("\n| N | search µs, k = " + " / ".join(map(str, ks)) + " (ours) | napf | tree MB (RSS) |")
    print("|---|---|---|---|")
    for n, _ in res["tree_bytes"]:
        ours = " / ".join(f"{dict(res['ours'][k]).get(n, float('nan')):.0f}" for k in ks)
        napf = (
            " / ".join(f"{dict(res['napf'][k]).get(n, float('nan')):.0f}" for k in ks)
            if res["napf"][ks[0]]
            else "–"
        )
        tag = "" if n <= real_frames else " (augmented)"
        print(f"| {n:,}{tag} | {ours} | {napf} | {tree[n] / MB:.1f} |")
    print("\n| N | step median ms (k 256, w 8) | Reconstructor MB (RSS) | database arrays MB |")
    print("|---|---|---|---|")
    for n, ms, grown, nbytes in steps:
        tag = "" if n <= real_frames else " (augmented)"
        print(f"| {n:,}{tag} | {ms:.3f} | {grown / MB:.0f} | {nbytes / MB:.0f} |")
    print("\n| k | window state KiB, w = 3 / 8 / 16 |")
    print("|---|---|")
    for k in (16, 64, 256, 1024):
        print(f"| {k} | " + " / ".join(f"{state[(k, w)] / 1024:.0f}" for w in (3, 8, 16)) + " |")
    print("\nstep vs k (w 8): " + ", ".join(f"k={k}: {t:.3f} ms" for k, t in by_k))
    print("step vs w (k 256): " + ", ".join(f"w={w}: {t:.3f} ms" for w, t in by_w))
    print(f"peak RSS of the process: {peak / MB:.0f} MB")


def plots(plt, out: Path, res, ks, steps, by_n, sizes, by_k, by_w, real_frames) -> None:
    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 4))
    for lib, style in (("ours", "-o"), ("napf", "--s")):
        for k in ks:
            pts = res[lib][k]
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], style, label=f"{lib} k={k}")
    ax.axvline(real_frames, color="grey", lw=0.8, ls=":")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("database rows (right of the dotted line: with mirrored / time-warped copies)")
    ax.set_ylabel("µs per query (one at a time)")
    ax.set_title("Exact k-NN search, D = 12, real queries")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(out / "scaling_search.png", dpi=120)

    fig, (a0, a1, a2) = plt.subplots(1, 3, figsize=(11, 3.5))
    for (k, w), ms in sorted(by_n.items()):
        a0.plot(sizes, ms, "-o", label=f"k = {k}, w = {w}")
    a0.axvline(real_frames, color="grey", lw=0.8, ls=":")
    a0.set_xscale("log")
    a0.set_xlabel("database rows")
    a0.set_ylabel("median ms per frame")
    a0.legend(fontsize=7)
    a1.plot([p[0] for p in by_k], [p[1] for p in by_k], "-o", label="w = 8")
    a1.set_xscale("log")
    a1.set_xlabel("k")
    a1.legend(fontsize=7)
    a2.plot([p[0] for p in by_w], [p[1] for p in by_w], "-o", label="k = 256")
    a2.set_xlabel("w")
    a2.legend(fontsize=7)
    fig.suptitle(f"Whole online step (select, 4 sensors); k and w on the {real_frames:,} real frames")
    fig.tight_layout()
    fig.savefig(out / "scaling_step.png", dpi=120)

    fig, ax = plt.subplots(figsize=(6, 4))
    ns = [p[0] for p in steps]
    ax.plot(ns, [p[3] / MB for p in steps], "-o", label="database arrays")
    ax.plot(ns, [p[2] / MB for p in steps], "-s", label="Reconstructor (k = 256, w = 8: 36-D tree, features)")
    ax.plot(
        [p[0] for p in res["tree_bytes"]],
        [p[1] / MB for p in res["tree_bytes"]],
        "-^",
        label="KdTree, D = 12",
    )
    ax.axvline(real_frames, color="grey", lw=0.8, ls=":")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("database rows")
    ax.set_ylabel("MB resident")
    ax.set_title("Memory versus database size")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "scaling_memory.png", dpi=120)
    print(f"wrote {out}/scaling_search.png, scaling_step.png, scaling_memory.png")


if __name__ == "__main__":
    main()
