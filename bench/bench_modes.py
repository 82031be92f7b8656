"""Leave-one-performer-out error and per-frame time of every pose-synthesis mode,
with and without acceleration reconstruction (issue 4's table).

    python bench/bench_modes.py HDM05_DIR CACHE_DIR [--performers bd,bk,dg] [--every 1]

For each performer a database of the other performers is built (cached in
CACHE_DIR), every take of the performer is reconstructed from its 4 virtual
sensors (lwrist, rwrist, lankle, rankle) with each configuration, and scored
with the main metric (``evaluation.evaluate_take``; mean over all frames).
All configurations run in one process on the same inputs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from sparsemocap.database import MotionDatabase, build_database
from sparsemocap.evaluation import check_held_out, evaluate_take, prepare_test_take, summarize
from sparsemocap.mocap_files import discover
from sparsemocap.reconstruction import Reconstructor

SENSORS = ["lwrist", "rwrist", "lankle", "rankle"]
CONFIGS = [("select", True), ("select", False), ("optimise", True), ("optimise", False)]


def fold_database(data: str, cache: Path, performer: str) -> MotionDatabase:
    path = cache / f"without-{performer}"
    if (path / "manifest.json").is_file():
        return MotionDatabase.open(path, verify=False)
    return build_database([data], path, exclude_performers=[performer], jobs=2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data")
    ap.add_argument("cache")
    ap.add_argument("--performers", default="bd,bk,dg")
    ap.add_argument("--every", type=int, default=1)
    args = ap.parse_args()
    files = discover([args.data])
    rows: dict[tuple[str, bool], list] = {c: [] for c in CONFIGS}
    times: dict[tuple[str, bool], list[float]] = {c: [] for c in CONFIGS}
    per_fold = []
    for performer in args.performers.split(","):
        db = fold_database(args.data, Path(args.cache), performer)
        tests = [f for f in files if f.performer == performer][:: args.every]
        check_held_out(db, tests)
        prepared = [prepare_test_take(f, db, SENSORS) for f in tests]
        fold = {}
        for mode, recon in CONFIGS:
            metrics, frames = [], 0
            for truth, signals in prepared:
                out = Reconstructor(db, SENSORS, mode=mode, reconstruct_accelerations=recon).run(signals)
                metrics.append(evaluate_take(truth, out.motion.rotations))
                times[(mode, recon)].append(out.stats["seconds_per_frame"])
                frames += truth.n_frames
            rows[(mode, recon)].extend(metrics)
            fold[(mode, recon)] = summarize(metrics).rms_cm
        per_fold.append((performer, fold))
        print(
            f"fold {performer}: "
            + ", ".join(f"{m}{'+R' if r else ''} {v:.2f}" for (m, r), v in fold.items()),
            flush=True,
        )
    print(
        "\n| mode | acceleration reconstruction | mean RMS cm (all frames) | fold means cm | "
        "reduced cm | ms/frame (median over takes) |"
    )
    print("|---|---|---|---|---|---|")
    for mode, recon in CONFIGS:
        s = summarize(rows[(mode, recon)])
        folds = " / ".join(f"{f[(mode, recon)]:.2f}" for _, f in per_fold)
        print(
            f"| {mode} | {'on' if recon else 'off'} | {s.rms_cm:.2f} | {folds} | {s.rms_reduced_cm:.2f} | "
            f"{1e3 * float(np.median(times[(mode, recon)])):.2f} |"
        )


if __name__ == "__main__":
    main()
