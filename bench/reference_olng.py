"""Reference implementation of the online search in plain NumPy/SciPy.

The same algorithm as the C++ core (cpp/include/sparsemocap/graph.hpp), written
for clarity, to check the core against and to measure its speed-up:

* k-NN search with ``scipy.spatial.cKDTree`` (exact, Euclidean);
* the online lazy neighbourhood graph with temporal edges: node i of column
  t-1 -> node j of column t when both frames lie in one clip and
  1 <= j - i <= max_step; each node keeps the best path ending at it (longest,
  capped at w, then lowest summed cost, then lowest database index); a
  w-node path drops its oldest node when extended; the cost of a path is its
  mean node distance; the frame's result is the best ``n_paths`` paths with
  at least M nodes by cost (ties: lower hit slot), or the longest paths when
  none has M nodes.

Scope: this reference covers the graph with temporal edges (``accel_edges``
off, the Tautges 2011 graph). The acceleration-reconstruction edges are not
re-implemented here yet; the test and the benchmark compare it with the C++
core in that mode (``accel_edges=False``).

    python bench/reference_olng.py DB_DIR [--frames 300] [--k 256] [--window 8]

runs both on the held-out takes of bench/search_data.py and prints the
end-to-end time per frame (search + graph) and the speed-up.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass
class RefPath:
    nodes: np.ndarray  # database frames, oldest first
    cost: float
    length: int
    slot: int
    reaches_min_path: bool


class ReferenceGraph:
    """The neighbourhood graph with temporal edges, in NumPy."""

    def __init__(
        self,
        clip_index: np.ndarray,
        window: int = 8,
        min_path: int | None = None,
        max_step: int = 2,
        n_paths: int = 16,
    ) -> None:
        self.clip = np.asarray(clip_index)
        self.w = int(window)
        self.min_path = int(min_path) if min_path else self.w
        self.max_step = int(max_step)
        self.n_paths = int(n_paths)
        self.prev = None  # (index, dist, len, sum, frames [k, w], dists [k, w]) of column t-1

    def reset(self) -> None:
        self.prev = None

    def push(self, indices: np.ndarray, distances: np.ndarray) -> list[RefPath]:
        idx = np.asarray(indices, np.int64)
        dist = np.asarray(distances, np.float64)
        k, w = len(idx), self.w
        length = np.ones(k, np.int64)
        total = dist.copy()
        frames = np.full((k, w), -1, np.int64)  # the path's frames, newest last
        dists = np.zeros((k, w), np.float64)  # their node distances
        frames[:, -1] = idx
        dists[:, -1] = dist
        if self.prev is not None:
            p_idx, p_len, p_sum, p_frames, p_dists = self.prev
            step = idx[:, None] - p_idx[None, :]  # [k_new, k_prev]
            ok = (
                (step >= 1) & (step <= self.max_step) & (self.clip[idx][:, None] == self.clip[p_idx][None, :])
            )
            # Extending predecessor i by node j: length, summed cost.
            full = p_len >= w
            base = np.where(full, p_sum - p_dists[:, 0 if w > 1 else -1], p_sum)
            ext_len = np.minimum(p_len + 1, w)
            ext_sum = (base - 0.0)[None, :] + dist[:, None]
            cand_len = np.where(ok, ext_len[None, :], -1)
            best_len = cand_len.max(axis=1)
            tie = ok & (cand_len == best_len[:, None])
            cand_sum = np.where(tie, ext_sum, np.inf)
            best_sum = cand_sum.min(axis=1)
            tie &= cand_sum == best_sum[:, None]
            # Remaining ties: the lower database index, then the lower slot.
            order = np.lexsort((np.arange(len(p_idx)), p_idx))
            rank = np.empty(len(p_idx), np.int64)
            rank[order] = np.arange(len(p_idx))
            pick = np.where(tie, rank[None, :], np.iinfo(np.int64).max).argmin(axis=1)
            linked = tie.any(axis=1)
            i = pick[linked]
            length[linked] = ext_len[i]
            total[linked] = ext_sum[linked, i]
            frames[linked, :-1] = p_frames[i, 1:]
            dists[linked, :-1] = p_dists[i, 1:]
        self.prev = (idx, length, total, frames, dists)
        cost = total / length
        slots = np.arange(k)
        reach = length >= self.min_path
        if reach.any():
            cand = slots[reach]
            order = cand[np.lexsort((cand, cost[cand]))]
        else:
            order = np.lexsort((slots, cost, -length))
        out = []
        for j in order[: self.n_paths]:
            out.append(
                RefPath(
                    frames[j, w - length[j] :].copy(), float(cost[j]), int(length[j]), int(j), bool(reach[j])
                )
            )
        return out


class ReferenceOnline:
    """cKDTree search + ReferenceGraph, one frame at a time."""

    def __init__(self, features: np.ndarray, clip_index: np.ndarray, k: int = 256, **graph) -> None:
        self.tree = cKDTree(np.asarray(features, np.float64))
        self.k = k
        self.graph = ReferenceGraph(clip_index, **graph)

    def push(self, reading: np.ndarray) -> list[RefPath]:
        d, i = self.tree.query(np.asarray(reading, np.float64), k=self.k)
        return self.graph.push(i, d)


def main() -> None:
    from sparsemocap import _core
    from sparsemocap.database import MotionDatabase

    try:
        from search_data import SENSORS4, heldout_queries
    except ImportError:
        from bench.search_data import SENSORS4, heldout_queries

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("db")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--k", type=int, default=256)
    ap.add_argument("--window", type=int, default=8)
    args = ap.parse_args()
    db = MotionDatabase.open(args.db, verify=False)
    feats = np.ascontiguousarray(db.features(SENSORS4), np.float32)
    Q = np.concatenate(heldout_queries("heldout-out", SENSORS4, db.fps, limit=args.frames))[: args.frames]
    Q = np.ascontiguousarray(Q, np.float32)
    ref = ReferenceOnline(feats, db.clip_index, k=args.k, window=args.window)
    tree = _core.KdTree(feats)
    sites = db.site_indices(SENSORS4)
    graph = _core.NeighbourhoodGraph(
        db.clip_index,
        db.site_positions,
        db.site_orientations,
        db.root_velocity,
        db.root_height,
        db.root_yaw_rate,
        db.fps,
        sites,
        window=args.window,
        accel_edges=False,
    )
    t_ref, t_core, same = 0.0, 0.0, 0
    for q in Q:
        t0 = time.perf_counter()
        a = ref.push(q)
        t1 = time.perf_counter()
        i, d = tree.query(q, args.k)
        b = graph.push(i, d)
        t2 = time.perf_counter()
        t_ref += t1 - t0
        t_core += t2 - t1
        same += bool(a) and np.array_equal(a[0].nodes, np.asarray(b[0].nodes))
    n = len(Q)
    print(
        f"{n} frames, {db.n_frames} database frames, k={args.k}, w={args.window}, temporal edges: "
        f"reference (cKDTree + NumPy graph) {1e3 * t_ref / n:.2f} ms/frame, core {1e3 * t_core / n:.3f} ms/frame, "
        f"speed-up {t_ref / t_core:.1f}x; best paths identical in {same}/{n} frames"
    )


if __name__ == "__main__":
    main()
