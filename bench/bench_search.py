"""Exact k-NN search alone: our KdTree against napf, pykdtree, scipy cKDTree and faiss.

    python bench/bench_search.py DB_DIR [--k 16 64 256 512] [--frames 400] [--repeat 5]
        [--space features readings] [--skip "faiss HNSW"]

Every library searches the same rows with the same real queries (the virtual
sensors of held-out Bandai takes, bench/search_data.py): consecutive frames
of an in-class and an out-of-class take, 4 sensors, in one or both spaces:

* ``features``: the space the Reconstructor searches (readings and their two
  causal low-passes, weights folded in: D = 36; search_data.search_space);
* ``readings``: the raw readings alone (D = 12; the previous sessions' space).
 All run in this one process, single
thread, round robin over ``--repeat`` rounds (the median round is
reported), so machine load affects them alike. Two ways of querying:

* one at a time: one Python call per frame, as the online reconstruction
  does (the binding overhead included);
* batched: all frames in one call, one thread.

Rows: ``KdTree`` (plain), ``KdTree warm`` (KnnSession / ``warm_start``:
seeded with the previous frame's hits; same results), napf (nanoflann),
pykdtree, cKDTree, faiss IndexFlatL2 (exact, brute force) and faiss HNSW
(approximate; its recall against the exact hits is printed). Exactness of
ours is checked against cKDTree (float64) on every run.

Needs the ``bench`` extra: ``pip install -e .[bench]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")  # pykdtree and faiss: one thread, like the others

import numpy as np

from sparsemocap import _core

try:
    from search_data import SENSORS4, database_search_space, heldout_queries, take_search_space
except ImportError:  # run from elsewhere
    from bench.search_data import SENSORS4, database_search_space, heldout_queries, take_search_space


def load_libraries() -> dict:
    libs = {}
    for name in ("napf", "pykdtree.kdtree", "scipy.spatial", "faiss"):
        try:
            libs[name] = __import__(name, fromlist=["_"])
        except ImportError:
            print(f"({name} not installed: its rows are skipped; pip install -e .[bench])")
    return libs


class Method:
    """One library: build once, then ``one(q, k)`` and ``batch(Q, k)`` -> indices."""

    def __init__(self, name, build, one, batch, exact=True, reset=None):
        self.name, self.build, self.one, self.batch, self.exact = name, build, one, batch, exact
        self.reset = reset or (lambda: None)


def methods(rows: np.ndarray, libs: dict, skip: set[str]) -> list[Method]:
    out = [m for m in all_methods(rows, libs) if m.name not in skip]
    return out


def all_methods(rows: np.ndarray, libs: dict) -> list[Method]:
    out = []
    tree = _core.KdTree(rows)
    out.append(Method("KdTree", tree, lambda q, k: tree.query(q, k)[0], lambda Q, k: tree.query(Q, k)[0]))
    session = _core.KnnSession(tree)

    def warm_one(q, k):
        return session.query(q, k)[0]

    out.append(
        Method(
            "KdTree warm",
            tree,
            warm_one,
            lambda Q, k: tree.query(Q, k, warm_start=True)[0],
            reset=session.reset,  # each timed pass starts cold
        )
    )
    if "napf" in libs:
        kdt = libs["napf"].KDT(rows, metric=2)
        out.append(
            Method(
                "napf",
                kdt,
                lambda q, k: kdt.knn_search(q[None, :], k, 1)[1][0],
                lambda Q, k: kdt.knn_search(Q, k, 1)[1],
            )
        )
    if "pykdtree.kdtree" in libs:
        pk = libs["pykdtree.kdtree"].KDTree(rows)
        out.append(
            Method(
                "pykdtree", pk, lambda q, k: pk.query(q[None, :], k=k)[1][0], lambda Q, k: pk.query(Q, k=k)[1]
            )
        )
    if "scipy.spatial" in libs:
        ck = libs["scipy.spatial"].cKDTree(rows)
        out.append(
            Method(
                "cKDTree",
                ck,
                lambda q, k: ck.query(q, k=k, workers=1)[1],
                lambda Q, k: ck.query(Q, k=k, workers=1)[1],
            )
        )
    if "faiss" in libs:
        faiss = libs["faiss"]
        faiss.omp_set_num_threads(1)
        flat = faiss.IndexFlatL2(rows.shape[1])
        flat.add(rows)
        out.append(
            Method(
                "faiss Flat",
                flat,
                lambda q, k: flat.search(q[None, :], k)[1][0],
                lambda Q, k: flat.search(Q, k)[1],
            )
        )
        hnsw = faiss.IndexHNSWFlat(rows.shape[1], 32)
        hnsw.hnsw.efConstruction = 80
        hnsw.add(rows)

        def hnsw_one(q, k):
            hnsw.hnsw.efSearch = max(2 * k, 64)
            return hnsw.search(q[None, :], k)[1][0]

        def hnsw_batch(Q, k):
            hnsw.hnsw.efSearch = max(2 * k, 64)
            return hnsw.search(Q, k)[1]

        out.append(Method("faiss HNSW", hnsw, hnsw_one, hnsw_batch, exact=False))
    return out


def time_one(m: Method, Q: np.ndarray, k: int) -> float:
    m.reset()
    t0 = time.perf_counter()
    for q in Q:
        m.one(q, k)
    return (time.perf_counter() - t0) / len(Q)


def time_batch(m: Method, Q: np.ndarray, k: int) -> float:
    t0 = time.perf_counter()
    m.batch(Q, k)
    return (time.perf_counter() - t0) / len(Q)


def check_exact(rows: np.ndarray, Q: np.ndarray, k: int, ms: list[Method], libs: dict) -> dict[str, float]:
    """Agreement of each method's hit sets with cKDTree below the k-th distance
    (ties at the boundary may legitimately differ); recall for approximate ones."""
    if "scipy.spatial" not in libs:
        return {}
    ref_d, ref_i = libs["scipy.spatial"].cKDTree(rows.astype(np.float64)).query(Q.astype(np.float64), k=k)
    out = {}
    for m in ms:
        got = np.asarray(m.batch(Q, k))
        if not m.exact:
            out[m.name] = float(np.mean([len(set(a) & set(b)) / k for a, b in zip(got, ref_i, strict=True)]))
            continue
        ok = 0
        for r in range(len(Q)):
            kth = ref_d[r, -1]
            clear = set(ref_i[r][ref_d[r] < kth * (1 - 1e-5)].tolist())
            ok += clear <= set(got[r].tolist())
        out[m.name] = ok / len(Q)
    # Ours one at a time (and warm) equals our batch exactly.
    tree = ms[0].build
    plain = tree.query(Q, k)[0]
    session = _core.KnnSession(tree)
    warm = np.stack([session.query(q, k)[0] for q in Q])
    assert np.array_equal(plain, warm), "warm-started search differs from the plain search"
    assert np.array_equal(plain, tree.query(Q, k, warm_start=True)[0])
    return out


def space_data(db, space: str, frames: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Rows and the two query sets (in-class, out-of-class) of one space."""
    if space == "features":
        rows = database_search_space(db, SENSORS4)
    else:
        rows = np.ascontiguousarray(db.features(SENSORS4), np.float32)
    queries = {}
    for group, label in (("heldout-in", "in-class"), ("heldout-out", "out-of-class")):
        takes = heldout_queries(group, SENSORS4, db.fps, limit=frames)
        if space == "features":  # each take's filters start at its first frame, as a stream's do
            takes = [take_search_space(t, SENSORS4) for t in takes]
        queries[label] = np.ascontiguousarray(np.concatenate(takes)[:frames], np.float32)
    return rows, queries


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("db")
    ap.add_argument("--k", type=int, nargs="+", default=[16, 64, 256, 512])
    ap.add_argument("--frames", type=int, default=400, help="query frames per take group")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--space", nargs="+", choices=["features", "readings"], default=["features", "readings"])
    ap.add_argument("--skip", nargs="*", default=[], help="method names to leave out, e.g. 'faiss HNSW'")
    args = ap.parse_args()

    libs = load_libraries()
    db = _core.Database(args.db)
    print(
        f"database {args.db}: machine: {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores; load average {os.getloadavg()[0]:.1f}; one thread; "
        f"median of {args.repeat} round-robin rounds"
    )
    print("| space | queries | k | method | one at a time µs | batched µs/query | exact / recall |")
    print("|---|---|---|---|---|---|---|")
    for space in args.space:
        rows, queries = space_data(db, space, args.frames)
        t0 = time.perf_counter()
        ms = methods(rows, libs, set(args.skip))
        print(
            f"({space}: {len(rows)} rows, D = {rows.shape[1]}; indices built in "
            f"{time.perf_counter() - t0:.1f} s; our tree rotated: {ms[0].build.rotated})"
        )
        for label, Q in queries.items():
            for k in args.k:
                agree = check_exact(rows, Q, k, ms, libs)
                one = {m.name: [] for m in ms}
                batch = {m.name: [] for m in ms}
                for _ in range(args.repeat):
                    for m in ms:
                        one[m.name].append(time_one(m, Q, k))
                        batch[m.name].append(time_batch(m, Q, k))
                for m in ms:
                    a = agree.get(m.name)
                    tag = "" if a is None else (f"{a:.0%} exact" if m.exact else f"recall {a:.3f}")
                    print(
                        f"| {space} | {label} ({len(Q)}) | {k} | {m.name} | "
                        f"{1e6 * statistics.median(one[m.name]):.0f} | "
                        f"{1e6 * statistics.median(batch[m.name]):.0f} | {tag} |",
                        flush=True,
                    )


if __name__ == "__main__":
    main()
