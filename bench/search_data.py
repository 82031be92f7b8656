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

Two feature spaces: the raw readings ``[T, 3S]`` (D = 12 for 4 sensors), and
the space the Reconstructor's tree actually searches (``search_space``): the
readings followed by their causal low-passes (``ReconstructorConfig``'s
``feature_lowpass``, D = 36 for 4 sensors with the defaults), every column
scaled by the square root of its weight (sensor weight, times
``lowpass_weight`` for a low-passed block), exactly as ``KdTree`` folds the
weights in. Unweighted Euclidean search over those rows is the
Reconstructor's search, so every library can be given them as they are.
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


def default_sensor_weight(sensor: str) -> float:
    """The Reconstructor's k-NN weight of a sensor when none is given (reconstructor.cpp)."""
    return 2.0 if sensor in ("lankle", "rankle") else 1.0


def lowpass(raw: np.ndarray, starts: np.ndarray, gains: list[float]) -> np.ndarray:
    """``[T, D * (1 + G)]`` float32: the readings, then one causal low-pass per gain,
    restarted at every row where ``starts`` is true; the arithmetic of
    cpp/src/feature_filter.cpp (double state, s += a (x - s)), so the rows equal
    the C++ features bit for bit."""
    x = np.asarray(raw, np.float64)
    out = [np.asarray(raw, np.float32)]
    for a in gains:
        y = np.empty_like(x)
        s = x[0].copy()
        for t in range(len(x)):
            s = x[t].copy() if starts[t] else s + a * (x[t] - s)
            y[t] = s
        out.append(y.astype(np.float32))
    return np.ascontiguousarray(np.concatenate(out, axis=1))


def search_scale(sensors: list[str], n_gains: int, lowpass_weight: float) -> np.ndarray:
    """Per-column float32 sqrt(weight) of the search space (KdTree's scale)."""
    w = [default_sensor_weight(s) for s in sensors for _ in range(3)]
    per_col = np.array(w + [x * lowpass_weight for _ in range(n_gains) for x in w], np.float32)
    return np.sqrt(per_col).astype(np.float32)


def search_space(features: np.ndarray, starts: np.ndarray, sensors: list[str]) -> np.ndarray:
    """Rows of the Reconstructor's default search space from raw readings ``[T, 3S]``."""
    from sparsemocap import _core

    cfg = _core.ReconstructorConfig()
    gains = list(cfg.feature_lowpass)
    rows = lowpass(features, starts, gains)
    return np.ascontiguousarray(
        rows * search_scale(sensors, len(gains), cfg.lowpass_weight)[None, :], np.float32
    )


def database_search_space(db, sensors: list[str]) -> np.ndarray:
    """The database's rows in the Reconstructor's search space (filters restart per clip)."""
    clip = np.asarray(db.clip_index)
    starts = np.ones(len(clip), bool)
    starts[1:] = clip[1:] != clip[:-1]
    return search_space(np.asarray(db.features(sensors), np.float32), starts, sensors)


def take_search_space(take: np.ndarray, sensors: list[str]) -> np.ndarray:
    """A query stream in the search space: its filters start at its first frame, as a stream's do."""
    starts = np.zeros(len(take), bool)
    starts[0] = True
    return search_space(take, starts, sensors)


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
    write_f32(f"{prefix}-feat4.f32", database_search_space(db, SENSORS4))
    for group in ("heldout-in", "heldout-out"):
        takes = heldout_queries(group, SENSORS4, db.fps)
        q = np.concatenate(takes)
        write_f32(f"{prefix}-{group}4.f32", q)
        write_f32(
            f"{prefix}-{group}-feat4.f32", np.concatenate([take_search_space(t, SENSORS4) for t in takes])
        )
        print(f"{group}: {len(q)} query frames")


if __name__ == "__main__":
    main(sys.argv)
