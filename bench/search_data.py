"""Real search queries for the benchmarks: virtual sensors of held-out takes.

The takes are the rows of a labels CSV (``bench/data/heldout_bandai.csv``)
whose performer is ``heldout-in`` (takes of classes the database also holds:
walk, run, dash) or ``heldout-out`` (every take of a class the database lacks:
bow, dance-short, kick). Build the database with that labels file and both
``--exclude-performer`` flags so neither group is in it (docs/performance.md):

    sparsemocap build-db /tmp/perf-db-bandai /tmp/bandai2 \\
        $SPARSEMOCAP_DATA/bandai/dataset-1 -j 2 --labels bench/data/heldout_bandai.csv \\
        --exclude-performer heldout-in --exclude-performer heldout-out

    python bench/search_data.py DB_DIR OUT_PREFIX   # raw .f32 files for bench/cpp/knn_profile
"""

from __future__ import annotations

import csv
import os
import struct
import sys
from pathlib import Path

import numpy as np

from sparsemocap.mocap_files import load_motion
from sparsemocap.sites import default_sites
from sparsemocap.virtual_sensors import simulate

HERE = Path(__file__).resolve().parent
LABELS = HERE / "data" / "heldout_bandai.csv"
SENSORS4 = ["lwrist", "rwrist", "lankle", "rankle"]
SENSORS6 = ["lwrist", "rwrist", "lankle", "rankle", "head", "pelvis"]


def bandai_dataset1() -> Path:
    """Folder of the Bandai dataset-1 BVH files under ``$SPARSEMOCAP_DATA``."""
    root = Path(os.environ.get("SPARSEMOCAP_DATA", "/work/shared/data")) / "bandai" / "dataset-1"
    data = root / "data"
    return data if data.is_dir() else root


def heldout_files(group: str, labels: Path = LABELS, folder: Path | None = None) -> list[Path]:
    """BVH files of the labels CSV rows whose performer is ``group``."""
    folder = folder or bandai_dataset1()
    with labels.open(newline="", encoding="utf-8") as fh:
        stems = [row["file"] for row in csv.DictReader(fh) if row["performer"] == group]
    files = [folder / f"{s}.bvh" for s in stems]
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        raise SystemExit(f"held-out takes not found: {missing[:3]}")
    return files


def take_features(path: Path, sensors: list[str], fps: float) -> np.ndarray:
    """Virtual-sensor feature rows ``[T, 3S]`` float32 of one take at ``fps``."""
    motion = load_motion(path)
    sig = simulate(motion, default_sites(motion.skeleton, sensors), fps_out=fps)
    return np.ascontiguousarray(sig.features(), dtype=np.float32)


def heldout_queries(group: str, sensors: list[str], fps: float, limit: int | None = None) -> list[np.ndarray]:
    """Feature streams of the held-out takes of ``group``, up to ``limit`` frames in all."""
    out, total = [], 0
    for f in heldout_files(group):
        out.append(take_features(f, sensors, fps))
        total += len(out[-1])
        if limit is not None and total >= limit:
            break
    return out


def write_f32(path: str | Path, rows: np.ndarray) -> None:
    """Raw matrix file for bench/cpp/knn_profile: uint64 n, uint64 dim, float32 rows."""
    rows = np.ascontiguousarray(rows, np.float32)
    with open(path, "wb") as fh:
        fh.write(struct.pack("<QQ", *rows.shape))
        fh.write(rows.tobytes())


def main(argv: list[str]) -> None:
    from sparsemocap import _core

    db_dir, prefix = argv[1], argv[2]
    db = _core.Database(db_dir)
    write_f32(f"{prefix}-rows4.f32", db.features(SENSORS4))
    for group in ("heldout-in", "heldout-out"):
        q = np.concatenate(heldout_queries(group, SENSORS4, db.fps))
        write_f32(f"{prefix}-{group}4.f32", q)
        print(f"{group}: {len(q)} query frames")


if __name__ == "__main__":
    main(sys.argv)
