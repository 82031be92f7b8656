"""How well the search's work units follow its time, per query.

    g++ -O3 -DNDEBUG -std=c++17 -ffp-contract=off -Icpp/include cpp/src/knn.cpp \\
        bench/cpp/knn_profile.cpp -o knn_profile -lpthread
    ./knn_profile ROWS.f32 QUERIES.f32 256 work 96 3 auto /tmp/work-in.txt   # rows/queries: search_data.py
    python bench/fit_work_units.py /tmp/work-in.txt /tmp/work-out.txt

``knn_profile ... work`` runs ``KdTree::query_bounded`` without a budget, as
the Reconstructor searches, and logs per query and repeat the time and the
``SearchWork`` breakdown. Each query's time is the minimum over the repeats
(the same computation each time: the minimum drops the interruptions of a
shared machine). For each way of counting work the script prints its
correlation with that time and its p99 / median beside the time's: the
search budget caps the units, so the closer their tail is to the time's, the
closer a cap of B × the median units comes to a cap of B × the median time.
A least-squares fit of the time to the breakdown (non-negative ns per
counter) is printed too.
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.optimize import nnls

COLUMNS = ("repeat", "time_us", "units", "nodes", "stages", "offers", "leaves", "kernel_runs")


def load(path: str) -> dict[str, np.ndarray]:
    """Per-query columns of a ``knn_profile ... work`` log, time = min over its repeats."""
    a = np.loadtxt(path, ndmin=2)
    if a.shape[1] != len(COLUMNS):
        raise SystemExit(f"{path}: expected {len(COLUMNS)} columns ({' '.join(COLUMNS)}), got {a.shape[1]}")
    passes = [a[a[:, 0] == r] for r in np.unique(a[:, 0])]
    first = passes[0]
    for p in passes[1:]:  # the work is deterministic: every repeat did the same
        if p.shape != first.shape or not np.array_equal(p[:, 2:], first[:, 2:]):
            raise SystemExit(f"{path}: the repeats did not do the same work")
    cols = {c: first[:, i] for i, c in enumerate(COLUMNS)}
    cols["time_us"] = np.min([p[:, 1] for p in passes], axis=0)
    return cols


def ratio(x: np.ndarray) -> float:
    return float(np.percentile(x, 99) / np.median(x))


def report(path: str) -> None:
    c = load(path)
    t = c["time_us"]
    counts = {
        "nodes + kernel runs + offers (before)": c["nodes"] + c["kernel_runs"] + c["offers"],
        "nodes + kernel stages + offers (units now)": c["units"],
        "leaves + kernel stages + offers": c["leaves"] + c["stages"] + c["offers"],
    }
    print(f"{path}: {len(t)} queries; time median {np.median(t):.1f} us, p99/median {ratio(t):.2f}")
    print("| work count | correlation with time | p99/median |")
    print("|---|---|---|")
    for name, x in counts.items():
        print(f"| {name} | {np.corrcoef(x, t)[0, 1]:.3f} | {ratio(x):.2f} |")
    names = ("nodes", "stages", "offers", "leaves", "kernel_runs")
    A = np.stack([c[n] for n in names], axis=1)
    coef, _ = nnls(A, t)
    pred = A @ coef
    r2 = 1 - ((t - pred) ** 2).sum() / ((t - t.mean()) ** 2).sum()
    fit = ", ".join(f"{n} {1e3 * v:.1f}" for n, v in zip(names, coef))
    print(f"non-negative fit, ns per count: {fit}; R^2 {r2:.3f}; its p99/median {ratio(pred):.2f}\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logs", nargs="+", help="knn_profile ... work logs")
    for path in ap.parse_args().logs:
        report(path)


if __name__ == "__main__":
    main()
