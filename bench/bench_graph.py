"""Benchmark of the neighbourhood graph with acceleration reconstruction.

    python bench/bench_graph.py            # synthetic databases of 11k and 385k frames
    python bench/bench_graph.py --pushes 5000

Per-push wall time of ``_core.NeighbourhoodGraph.push`` (single thread,
measured around the Python call, so it includes the binding: array
conversion and building the returned GraphPath objects; the binding's own
cost is measured separately with k = 1 and printed as "binding"), median and
99th percentile, and the bytes of the window state. k = 256 hits per frame,
w = 8, M = 8, max_step = 4, 4 sensors of the 7 sites, 8 paths reported.

Modes:
  tautges   reconstruction off (temporal edges only)
  paper     reconstruction when no path reaches M (the paper's rule)
  always    reconstruction at every frame for every node without a temporal
            edge: the worst case, k x k' re-simulations per push

Synthetic data: sensor kinematics of clips of 100..500 frames (smooth random
site trajectories, root walking and turning). The hit stream imitates a k-NN
search on such a database: 32 of the 256 hits follow the query's true
trajectory and its neighbours (temporal edges exist), the rest are scattered
frames (no temporal edge; they need reconstruction), as in the paper's Table
1 where about 95 % of the frames needed reconstruction.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sparsemocap import _core

K, W, SENSORS = 256, 8, [0, 1, 2, 3]
FPS = 30.0


def smooth(rng: np.random.Generator, n: int, dims: int, width: int = 15) -> np.ndarray:
    raw = rng.normal(size=(n + width, dims))
    c = np.cumsum(raw, axis=0)
    return (c[width:] - c[:-width]) / np.sqrt(width)


def synthetic_kinematics(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    lengths = []
    while sum(lengths) < n:
        lengths.append(int(rng.integers(100, 501)))
    lengths[-1] -= sum(lengths) - n
    clip = np.repeat(np.arange(len(lengths), dtype=np.int32), lengths)
    pos = (0.3 * smooth(rng, n, 21)).reshape(n, 7, 3).astype(np.float32)
    q = smooth(rng, n, 28).reshape(n, 7, 4)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    vel = np.zeros((n, 3), np.float32)
    vel[:, 2] = 1.0 + 0.3 * smooth(rng, n, 1)[:, 0]
    return {
        "clip_index": clip,
        "site_positions": pos,
        "site_orientations": q.astype(np.float32),
        "root_velocity": vel,
        "root_height": (1.0 + 0.02 * smooth(rng, n, 1)[:, 0]).astype(np.float32),
        "root_yaw_rate": (0.3 * smooth(rng, n, 1)[:, 0]).astype(np.float32),
    }


def hit_stream(n: int, pushes: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    idx = np.empty((pushes, K), np.int64)
    truth = int(rng.integers(0, n - 1))
    for t in range(pushes):
        truth = truth + 1 if truth + 1 < n and rng.random() > 0.02 else int(rng.integers(0, n - 1))
        near = np.clip(truth + rng.integers(-40, 41, 32), 0, n - 1)
        idx[t, :32] = near
        idx[t, 32:] = rng.integers(0, n, K - 32)
    dist = np.sort(rng.uniform(0.5, 5.0, (pushes, K)).astype(np.float32), axis=1)
    measured = rng.normal(0.0, 4.0, (pushes, 3 * len(SENSORS))).astype(np.float32)
    measured[:, 1::3] += 9.81
    return idx, dist, measured


def run(
    graph: _core.NeighbourhoodGraph, idx: np.ndarray, dist: np.ndarray, measured: np.ndarray
) -> np.ndarray:
    times = np.empty(len(idx))
    clock = time.perf_counter_ns
    for t in range(len(idx)):
        t0 = clock()
        graph.push(idx[t], dist[t], measured[t])
        times[t] = clock() - t0
    return times[W + 1 :] / 1e3  # microseconds, after warm-up


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pushes", type=int, default=3000)
    ap.add_argument("--sizes", type=str, default="11000,385000")
    args = ap.parse_args()

    print(
        f"k = {K}, w = {W}, M = {W}, max_step = 4, {len(SENSORS)} sensors, "
        f"{args.pushes} pushes, single thread; times in microseconds per push"
    )
    print(
        f"{'frames':>8} {'mode':>8} {'median':>8} {'p99':>8} {'max':>8} {'recon %':>8} "
        f"{'edges/frame':>11} {'state bytes':>12}"
    )
    for n in (int(s) for s in args.sizes.split(",")):
        kin = synthetic_kinematics(n)
        idx, dist, measured = hit_stream(n, args.pushes)
        for mode in ("tautges", "paper", "always"):
            g = _core.NeighbourhoodGraph(
                **kin,
                fps=FPS,
                sites=SENSORS,
                window=W,
                max_step=4,
                n_paths=8,
                accel_edges=mode != "tautges",
                trigger="always" if mode == "always" else "no_path_reaches_min",
            )
            us = run(g, idx, dist, measured)
            s = g.stats
            print(
                f"{n:>8} {mode:>8} {np.median(us):8.1f} {np.percentile(us, 99):8.1f} {us.max():8.1f} "
                f"{100 * s['ratio']:8.1f} {s['reconstructed_edges'] / s['frames']:11.1f} "
                f"{g.state_bytes:>12}"
            )
        one = _core.NeighbourhoodGraph(**kin, fps=FPS, sites=SENSORS, window=W, accel_edges=False, n_paths=1)
        us = run(one, idx[:, :1], dist[:, :1], measured)
        print(
            f"{n:>8} {'binding':>8} {np.median(us):8.1f} {np.percentile(us, 99):8.1f} {us.max():8.1f} "
            f"{'':>8} {'':>11} {one.state_bytes:>12}   (k = 1, no reconstruction)"
        )


if __name__ == "__main__":
    main()
