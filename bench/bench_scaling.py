"""Scaling of the search and of the whole online step; PNG plots.

    python bench/bench_scaling.py DB_DIR [--out docs/img] [--frames 300]

1. k-NN search (one query at a time, single thread) versus database size:
   the first N rows of the database (10k ... all), k = 16 / 64 / 256 / 1024,
   our KdTree and napf side by side (napf only if installed).
2. Whole online step (Reconstructor.push, mode select, 4 sensors) on the
   full database versus k (w = 8) and versus w (k = 256).

Queries: the out-of-class held-out takes of bench/search_data.py
(consecutive frames). Writes scaling_search.png and scaling_step.png.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from sparsemocap import _core
from sparsemocap.database import MotionDatabase
from sparsemocap.reconstruction import Reconstructor

try:
    from search_data import SENSORS4, heldout_queries
except ImportError:
    from bench.search_data import SENSORS4, heldout_queries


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
    out = {"ours": {k: [] for k in ks}, "napf": {k: [] for k in ks}}
    for n in sizes:
        tree = _core.KdTree(rows[:n])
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
    return out


def step_ms(db: MotionDatabase, readings: np.ndarray, k: int, w: int) -> float:
    rec = Reconstructor(db, SENSORS4, k=k, window=w, mode="select")
    core = rec._core
    times = []
    for frame in readings:
        t0 = time.perf_counter()
        core.push(frame)
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("db")
    ap.add_argument("--out", default="docs/img")
    ap.add_argument("--frames", type=int, default=300)
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    db = MotionDatabase.open(args.db, verify=False)
    rows = np.ascontiguousarray(db.features(SENSORS4), np.float32)
    Q = np.concatenate(heldout_queries("heldout-out", SENSORS4, db.fps, limit=args.frames))[: args.frames]
    Q = np.ascontiguousarray(Q, np.float32)
    sizes = [n for n in (10_000, 30_000, 100_000, 200_000) if n < len(rows)] + [len(rows)]
    ks = [16, 64, 256, 1024]
    res = search_scaling(rows, Q, sizes, ks)

    readings = Q.reshape(len(Q), -1, 3).astype(np.float64)
    by_k = [(k, step_ms(db, readings, k, 8)) for k in (16, 64, 256, 1024)]
    by_w = [(w, step_ms(db, readings, 256, w)) for w in (3, 4, 8, 16)]
    for k, t in by_k:
        print(f"step k={k} w=8: {t:.3f} ms")
    for w, t in by_w:
        print(f"step k=256 w={w}: {t:.3f} ms")

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 4))
    for lib, style in (("ours", "-o"), ("napf", "--s")):
        for k in ks:
            pts = res[lib][k]
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], style, label=f"{lib} k={k}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("database rows")
    ax.set_ylabel("µs per query (one at a time)")
    ax.set_title("Exact k-NN search, D = 12, real queries")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(out / "scaling_search.png", dpi=120)

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(8, 3.5))
    a1.plot([p[0] for p in by_k], [p[1] for p in by_k], "-o")
    a1.set_xscale("log")
    a1.set_xlabel("k (w = 8)")
    a1.set_ylabel("median ms per frame")
    a2.plot([p[0] for p in by_w], [p[1] for p in by_w], "-o")
    a2.set_xlabel("w (k = 256)")
    fig.suptitle(f"Whole online step (select, 4 sensors), {db.n_frames} frames")
    fig.tight_layout()
    fig.savefig(out / "scaling_step.png", dpi=120)
    print(f"wrote {out / 'scaling_search.png'} and {out / 'scaling_step.png'}")


if __name__ == "__main__":
    main()
