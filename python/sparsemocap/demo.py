"""The demo: from mocap data to a reconstruction next to the truth.

:func:`run_demo` builds a database without one performer, simulates four
virtual sensors (wrists and ankles) on a take of that performer,
reconstructs it, and writes into the output folder:

* ``reconstruction.bvh`` — the reconstructed motion (root heading and
  position are integrated estimates);
* ``comparison.gif`` and ``comparison.html`` — ground truth and
  reconstruction side by side (the HTML page is self-contained: rotate with
  the mouse, no network needed);
* ``per_frame_error.png`` — the RMS joint error of every frame;
* ``summary.txt`` and ``summary.json`` — the numbers, also printed.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .bvh import write_bvh
from .database import MotionDatabase, build_database
from .errors import SparsemocapError
from .evaluation import (
    evaluate_take,
    heading_frame_positions,
    mean_pose,
    nearest_neighbour,
    prepare_test_take,
)
from .evaluation.report import plot_per_frame
from .mocap_files import MocapFile, discover
from .progress import ProgressCallback
from .reconstruction import DEFAULT_SENSORS, Reconstructor

__all__ = ["DemoResult", "choose_take", "run_demo"]


@dataclass
class DemoResult:
    """What :func:`run_demo` produced: the output folder, files and numbers."""

    out_dir: Path
    files: dict[str, Path]
    summary: dict


def choose_take(
    files: Sequence[MocapFile], performer: str | None = None, take: str | None = None
) -> MocapFile:
    """The test take: ``take`` (a file stem or path) if given, else the
    longest take of ``performer`` (default: the first performer by name)."""
    if take is not None:
        for f in files:
            if take in (f.path.stem, str(f.path), f.path.name):
                return f
        raise SparsemocapError(f"take {take!r} is not among the {len(files)} mocap files found")
    performers = sorted({f.performer for f in files if f.performer})
    if len(performers) < 2:
        raise SparsemocapError(
            f"the demo needs takes of at least two performers (one is held out); found {performers or 'none'}"
        )
    performer = performer or performers[0]
    own = [f for f in files if f.performer == performer]
    if not own:
        raise SparsemocapError(f"no take of performer {performer!r}; performers are {performers}")
    # the longest take shows the most motion; file size is a cheap proxy for length
    return max(own, key=lambda f: (f.path.stat().st_size, f.path.name))


def _standing(positions: np.ndarray, root_height: np.ndarray) -> np.ndarray:
    """Root-relative heading-frame positions lifted to the root's height."""
    out = positions.copy()
    out[..., 1] += root_height[:, None]
    return out


def run_demo(
    data_dir: str | Path,
    out_dir: str | Path,
    performer: str | None = None,
    take: str | None = None,
    sensors: Sequence[str] = DEFAULT_SENSORS,
    db_dir: str | Path | None = None,
    jobs: int = 2,
    progress: ProgressCallback | None = None,
) -> DemoResult:
    """Run the demo on the mocap files under ``data_dir`` (see the module docstring).

    Args:
        data_dir: a folder of ASF/AMC or BVH takes of at least two performers.
        out_dir: where the outputs go (created).
        performer: the held-out performer (default: the first by name).
        take: the test take (default: that performer's longest take).
        sensors: the virtual sensors.
        db_dir: where to build the database (default ``out_dir/database``);
            an existing database there without the performer is reused.
        jobs: worker processes for the database build.
        progress: ``progress(done, total, what)`` for the build.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = discover([data_dir])
    test = choose_take(files, performer, take)
    held_out = test.performer
    db_path = Path(db_dir) if db_dir is not None else out / "database"
    t0 = time.perf_counter()
    db = _database(db_path, data_dir, held_out, jobs, progress)
    build_s = time.perf_counter() - t0

    truth, signals = prepare_test_take(test, db, sensors)
    rec = Reconstructor(db, sensors)
    t1 = time.perf_counter()
    result = rec.run(signals)
    per_frame_s = (time.perf_counter() - t1) / max(truth.n_frames, 1)
    metrics = evaluate_take(truth, result.motion.rotations, name=test.path.stem)
    baseline = evaluate_take(truth, mean_pose(db, truth.n_frames)).rms_cm
    nn_metrics = evaluate_take(truth, nearest_neighbour(db, signals, sensors))
    nn = nn_metrics.rms_cm

    files_out = {
        "bvh": out / "reconstruction.bvh",
        "gif": out / "comparison.gif",
        "html": out / "comparison.html",
        "plot": out / "per_frame_error.png",
        "summary": out / "summary.txt",
        "json": out / "summary.json",
    }
    write_bvh(result.motion, files_out["bvh"])
    _render(files_out, truth, result, test.path.stem)
    plot_per_frame(
        files_out["plot"],
        test.path.stem,
        {"with_reconstruction": metrics.per_frame_rms_cm, "nearest_neighbour": nn_metrics.per_frame_rms_cm},
        db.fps,
        f"{test.path.stem}: performer {held_out} held out, {len(sensors)} sensors",
    )
    summary = {
        "take": test.path.stem,
        "performer_held_out": held_out,
        "sensors": list(sensors),
        "frames": truth.n_frames,
        "fps": db.fps,
        "database_frames": db.n_frames,
        "database_clips": len(db.clips),
        "database_performers": db.performers,
        "mean_rms_cm": metrics.rms_cm,
        "mean_rms_reduced_cm": metrics.rms_reduced_cm,
        "angle_error_deg": metrics.angle_error_deg,
        "baselines_cm": {"mean_pose": baseline, "nearest_neighbour": nn},
        "reconstructed_frame_ratio": result.stats.get("ratio", 0.0),
        "seconds_per_frame": per_frame_s,
        "database_build_seconds": build_s,
    }
    files_out["json"].write_text(json.dumps(summary, indent=2), encoding="utf-8")
    files_out["summary"].write_text(_summary_text(summary, files_out), encoding="utf-8")
    return DemoResult(out, files_out, summary)


def _database(
    db_path: Path, data_dir: str | Path, held_out: str, jobs: int, progress: ProgressCallback | None
) -> MotionDatabase:
    if (db_path / "manifest.json").is_file():
        db = MotionDatabase.open(db_path)
        if held_out not in db.performers:
            return db
    return build_database(
        [data_dir], db_path, exclude_performers=[held_out], jobs=jobs, overwrite=True, progress=progress
    )


def _render(files: dict[str, Path], truth, result, name: str) -> None:
    from .render import render_positions

    skel = truth.skeleton
    true_pos = _standing(heading_frame_positions(skel, truth.rotations), truth.root_translation[:, 1])
    rec_pos = _standing(
        heading_frame_positions(skel, result.motion.rotations), result.motion.root_translation[:, 1]
    )
    for key in ("gif", "html"):
        render_positions(
            files[key],
            [true_pos, rec_pos],
            skel.parents,
            truth.fps,
            labels=["ground truth", "reconstruction"],
            layout="side",
            title=f"{name} (root-relative, heading frame)",
            names=list(skel.names),
        )


def _summary_text(s: dict, files: dict[str, Path]) -> str:
    lines = [
        f"sparsemocap demo: {s['take']} (performer {s['performer_held_out']} held out of the database)",
        f"  sensors            {', '.join(s['sensors'])}",
        f"  frames             {s['frames']} at {s['fps']:g} fps",
        f"  database           {s['database_frames']} frames, {s['database_clips']} clips, "
        f"performers {', '.join(s['database_performers'])}",
        f"  mean RMS error     {s['mean_rms_cm']:.2f} cm (reduced set {s['mean_rms_reduced_cm']:.2f} cm), "
        f"joint angles {s['angle_error_deg']:.1f} deg",
        f"  baselines          mean pose {s['baselines_cm']['mean_pose']:.2f} cm, single-frame nearest "
        f"neighbour {s['baselines_cm']['nearest_neighbour']:.2f} cm",
        f"  reconstruction     {100 * s['reconstructed_frame_ratio']:.1f} % of frames needed "
        "acceleration reconstruction",
        f"  speed              {1e3 * s['seconds_per_frame']:.2f} ms per frame "
        f"({1 / max(s['seconds_per_frame'], 1e-9):.0f} frames/s)",
        "  files              " + ", ".join(p.name for k, p in files.items() if k != "summary"),
    ]
    return "\n".join(lines) + "\n"
