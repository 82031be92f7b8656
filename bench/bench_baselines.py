"""Baselines on HDM05: oracle floor, single-frame nearest neighbour, mean pose.

Usage:
    python bench/bench_baselines.py [--data ../shared/data/hdm05] [--work /tmp/sparsemocap-bench]
        [--sensors lwrist,rwrist,lankle,rankle] [--protocols performer,take] [--jobs 2]
        [--json results.json]

* ``performer`` (leave one performer out): per performer a database is built
  with :func:`sparsemocap.database.build_database` excluding that performer,
  and all of its takes are evaluated.
* ``take`` (leave one take out): one database of every take is built once;
  each take is evaluated against it with its own rows masked out
  (:func:`sparsemocap.evaluation.database_mask`), which is the same as a
  database built without it.

Errors are the main metric of ``docs/evaluation.md`` (mean over test frames
of the per-frame RMS over the 30 bone ends, cm).  Prints a Markdown table per
protocol: per fold (performer) and the mean of the folds, plus the
frame-weighted mean over all test frames.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from sparsemocap.database import MotionDatabase, build_database
from sparsemocap.evaluation import (
    BASELINES,
    database_mask,
    run_baselines,
    split_leave_one_performer_out,
    split_leave_one_take_out,
    summarize,
)
from sparsemocap.mocap_files import discover

REPO = Path(__file__).resolve().parents[1]
COLUMNS = ("rms_cm", "rms_reduced_cm", "angle_error_deg", "global_angle_error_deg", "jitter_reconstructed")


def _open_or_build(path: Path, data: Path, jobs: int, exclude: list[str]) -> MotionDatabase:
    if (path / "manifest.json").is_file():
        return MotionDatabase.open(path, verify=False)
    return build_database([data], path, exclude_performers=exclude, jobs=jobs, overwrite=True)


def performer_out(data: Path, work: Path, sensors: list[str], jobs: int) -> dict:
    files = discover([data])
    out = {}
    for fold in split_leave_one_performer_out(files):
        t0 = time.perf_counter()
        db = _open_or_build(work / f"without_{fold.name}", data, jobs, [fold.name])
        out[fold.name] = run_baselines(db, fold.test, sensors)
        print(
            f"  performer {fold.name}: {len(fold.test)} takes, database {db.n_frames} frames, "
            f"{time.perf_counter() - t0:.1f} s",
            flush=True,
        )
    return out


def take_out(data: Path, work: Path, sensors: list[str], jobs: int) -> dict:
    files = discover([data])
    db = _open_or_build(work / "all", data, jobs, [])
    cache: dict = {}
    per_take: dict[str, dict] = {}
    t0 = time.perf_counter()
    for k, fold in enumerate(split_leave_one_take_out(files), 1):
        mask = database_mask(db, fold.database)
        per_take[fold.name] = (
            fold.test[0].performer,
            run_baselines(db, fold.test, sensors, mask=mask, allow_overlap=True, poses_cache=cache),
        )
        if k % 20 == 0:
            print(f"  {k} takes, {time.perf_counter() - t0:.1f} s", flush=True)
    # group the single-take summaries per performer
    out = {}
    for performer in sorted({p for p, _ in per_take.values()}):
        out[performer] = {
            b: summarize([t for p, r in per_take.values() if p == performer for t in r[b].takes])
            for b in BASELINES
        }
    return out


def table(title: str, folds: dict) -> str:
    lines = [
        f"### {title}",
        "",
        "| fold | frames | "
        + " | ".join(f"{b} RMS cm" for b in BASELINES)
        + " | "
        + " | ".join(f"{b} reduced cm" for b in BASELINES)
        + " |",
        "|---|---|" + "---|" * (2 * len(BASELINES)),
    ]
    for name, res in folds.items():
        n = res[BASELINES[0]].n_frames
        lines.append(
            f"| {name} | {n} | "
            + " | ".join(f"{res[b].rms_cm:.2f}" for b in BASELINES)
            + " | "
            + " | ".join(f"{res[b].rms_reduced_cm:.2f}" for b in BASELINES)
            + " |"
        )
    mean = {b: sum(r[b].rms_cm for r in folds.values()) / len(folds) for b in BASELINES}
    mean_r = {b: sum(r[b].rms_reduced_cm for r in folds.values()) / len(folds) for b in BASELINES}
    lines.append(
        "| mean of folds | | "
        + " | ".join(f"{mean[b]:.2f}" for b in BASELINES)
        + " | "
        + " | ".join(f"{mean_r[b]:.2f}" for b in BASELINES)
        + " |"
    )
    pooled = {b: summarize([t for r in folds.values() for t in r[b].takes]) for b in BASELINES}
    total = pooled[BASELINES[0]].n_frames
    lines.append(
        f"| all frames | {total} | "
        + " | ".join(f"{pooled[b].rms_cm:.2f}" for b in BASELINES)
        + " | "
        + " | ".join(f"{pooled[b].rms_reduced_cm:.2f}" for b in BASELINES)
        + " |"
    )
    lines += ["", "| all frames | " + " | ".join(COLUMNS) + " |", "|---|" + "---|" * len(COLUMNS)]
    for b in BASELINES:
        lines.append(f"| {b} | " + " | ".join(f"{getattr(pooled[b], c):.2f}" for c in COLUMNS) + " |")
    lines.append(f"| truth jitter | | | | | {pooled[BASELINES[0]].jitter_truth:.2f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data" / "hdm05")
    ap.add_argument("--work", type=Path, default=Path("/tmp/sparsemocap-bench-baselines"))
    ap.add_argument("--sensors", default="lwrist,rwrist,lankle,rankle")
    ap.add_argument("--protocols", default="performer,take")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", type=Path, help="write the summaries to this file")
    args = ap.parse_args()
    sensors = args.sensors.split(",")
    args.work.mkdir(parents=True, exist_ok=True)
    results = {}
    for protocol in args.protocols.split(","):
        t0 = time.perf_counter()
        print(f"leave one {protocol} out, sensors {','.join(sensors)}", flush=True)
        folds = (performer_out if protocol == "performer" else take_out)(
            args.data, args.work, sensors, args.jobs
        )
        print(table(f"leave one {protocol} out ({time.perf_counter() - t0:.0f} s)", folds), flush=True)
        print(flush=True)
        results[protocol] = {name: {b: s.to_dict() for b, s in res.items()} for name, res in folds.items()}
    if args.json:
        args.json.write_text(json.dumps(results, indent=1), encoding="utf-8")


if __name__ == "__main__":
    main()
