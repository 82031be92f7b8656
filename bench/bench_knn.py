"""Benchmark of sparsemocap._core.KdTree against a numpy brute-force search.

    python bench/bench_knn.py                 # synthetic rows, N = 10k and 385k
    python bench/bench_knn.py DB_DIR [SITES]  # real features of a database
                                              # (SITES: comma list, default
                                              # lwrist,rwrist,lankle,rankle)

Both searches run in this process on the same rows and queries; D = 12
(4 sensors), k = 256 (the paper's neighbourhood size). Not a test: it prints
a table. The brute force below is also the reference the tree is checked
against (same distances up to float rounding, same rows except at ties).

Synthetic rows imitate accelerometer readings of one body: a few smooth
latent variables turn every sensor (gravity, 9.81 m/s^2, seen at changing
tilts) and drive its motion acceleration, plus 0.3 m/s^2 sensor noise, so the
rows lie near a low-dimensional manifold like real mocap features.
Independent noise in all 12 columns would be a much harder (and
unrealistic) case for any k-d tree: it degrades towards a linear scan.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from sparsemocap import _core

K = 256
N_QUERIES = 200


def smooth_noise(rng: np.random.Generator, n: int, dims: int, width: int) -> np.ndarray:
    """Gaussian noise low-passed by a moving average of ``width`` frames."""
    raw = rng.normal(size=(n + width, dims))
    c = np.cumsum(raw, axis=0)
    return (c[width:] - c[:-width]) / np.sqrt(width)


def synthetic_rows(n: int, sensors: int = 4, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    # One body: a few smooth latent variables drive every sensor (the limbs
    # move together), so the rows have a low intrinsic dimension.
    latent = smooth_noise(rng, n, 4, 45) / 6.0
    velocity = np.gradient(latent, axis=0) * 30.0
    mix = np.random.default_rng(1234)  # the same body for every call
    rows = np.empty((n, 3 * sensors), np.float32)
    for s in range(sensors):
        a = mix.normal(size=(4, 2))
        b = mix.normal(size=(4, 3))
        ang = latent @ a
        pitch, roll = ang[:, 0], ang[:, 1]
        g = 9.81 * np.stack(
            [np.sin(pitch), np.cos(pitch) * np.cos(roll), np.cos(pitch) * np.sin(roll)], axis=1
        )
        motion = 1.5 * (velocity @ b) + 0.3 * rng.normal(size=(n, 3))
        rows[:, 3 * s : 3 * s + 3] = g + motion
    return rows


def brute_force(data: np.ndarray, queries: np.ndarray, k: int, chunk: int = 16):
    """Exact k-NN by full distance computation (float64 distances, float32 input).

    ||x - q||^2 = ||x||^2 - 2 x.q + ||q||^2 in float64, then argpartition and a
    (distance, index) sort of the k best; returns plain distances.
    """
    x = data.astype(np.float64)
    xx = np.einsum("ij,ij->i", x, x)
    out_i = np.empty((len(queries), k), np.int64)
    out_d = np.empty((len(queries), k), np.float32)
    for a in range(0, len(queries), chunk):
        q = queries[a : a + chunk].astype(np.float64)
        d2 = xx[None, :] - 2.0 * q @ x.T + np.einsum("ij,ij->i", q, q)[:, None]
        np.maximum(d2, 0.0, out=d2)
        part = np.argpartition(d2, k - 1, axis=1)[:, :k]
        pd = np.take_along_axis(d2, part, axis=1)
        order = np.lexsort((part, pd), axis=1)
        out_i[a : a + chunk] = np.take_along_axis(part, order, axis=1)
        out_d[a : a + chunk] = np.sqrt(np.take_along_axis(pd, order, axis=1))
    return out_i, out_d


def timed(fn, repeat: int = 1):
    best = float("inf")
    result = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


def agreement(tree_i, tree_d, ref_i, ref_d) -> tuple[float, float]:
    """Max distance difference, and the fraction of rows whose hit sets agree
    below the k-th distance (ties at the boundary may differ in order)."""
    diff = float(np.max(np.abs(tree_d.astype(np.float64) - ref_d)))
    same = 0
    for r in range(len(tree_i)):
        kth = ref_d[r, -1]
        tol = 1e-4 * max(1.0, float(kth))
        a = set(tree_i[r][tree_d[r] < kth - tol].tolist())
        b = set(ref_i[r][ref_d[r] < kth - tol].tolist())
        same += a == b
    return diff, same / len(tree_i)


def run(label: str, data: np.ndarray, queries: np.ndarray) -> dict:
    build_s, tree = timed(lambda: _core.KdTree(data), repeat=1)
    # One query at a time, as the online reconstruction does (includes the
    # binding overhead).
    one_s, _ = timed(lambda: [tree.query(q, K) for q in queries], repeat=2)
    batch1_s, (ti, td) = timed(lambda: tree.query(queries, K, threads=1), repeat=2)
    threads = os.cpu_count() or 1
    batchn_s, _ = timed(lambda: tree.query(queries, K, threads=0), repeat=2)
    brute_s, (bi, bd) = timed(lambda: brute_force(data, queries, K), repeat=1)
    diff, same = agreement(ti, td, bi, bd)
    m = len(queries)
    return {
        "label": label,
        "n": len(data),
        "dim": data.shape[1],
        "build_ms": 1e3 * build_s,
        "one_us": 1e6 * one_s / m,
        "batch1_us": 1e6 * batch1_s / m,
        "batchn_us": 1e6 * batchn_s / m,
        "threads": threads,
        "brute_us": 1e6 * brute_s / m,
        "max_diff": diff,
        "agree": same,
    }


def main(argv: list[str]) -> None:
    cases = []
    if len(argv) > 1:
        sites = (argv[2] if len(argv) > 2 else "lwrist,rwrist,lankle,rankle").split(",")
        db = _core.Database(argv[1])
        feats = db.features(sites)
        rng = np.random.default_rng(1)
        pick = rng.choice(len(feats), size=min(N_QUERIES, len(feats)), replace=False)
        noise = rng.normal(scale=0.3, size=(len(pick), feats.shape[1])).astype(np.float32)
        cases.append((f"database {os.path.basename(os.path.normpath(argv[1]))}", feats, feats[pick] + noise))
    else:
        for n in (10_000, 385_000):
            data = synthetic_rows(n)
            queries = synthetic_rows(N_QUERIES, seed=99)  # an unseen "take"
            cases.append((f"synthetic {n // 1000}k", data, queries))

    print(f"k-NN benchmark: k = {K}, {N_QUERIES} queries, numpy {np.__version__}")
    head = (
        f"{'data':<18} {'N':>8} {'D':>3} {'build ms':>9} {'1-by-1 us':>10} {'batch us':>9} "
        f"{'batch/all us':>13} {'brute us':>9} {'speed-up':>9} {'max |dd|':>9} {'agree':>6}"
    )
    print(head)
    print("-" * len(head))
    for label, data, queries in cases:
        r = run(label, np.ascontiguousarray(data, np.float32), np.ascontiguousarray(queries, np.float32))
        print(
            f"{r['label']:<18} {r['n']:>8} {r['dim']:>3} {r['build_ms']:>9.1f} {r['one_us']:>10.1f} "
            f"{r['batch1_us']:>9.1f} {r['batchn_us']:>13.1f} {r['brute_us']:>9.1f} "
            f"{r['brute_us'] / r['one_us']:>8.1f}x {r['max_diff']:>9.2e} {r['agree']:>6.0%}"
        )
    print(
        f"1-by-1: tree.query(q, k) per query; batch: query([M, D], k, threads=1); "
        f"batch/all: threads=0 ({os.cpu_count()} cores); speed-up: brute / 1-by-1"
    )


if __name__ == "__main__":
    main(sys.argv)
