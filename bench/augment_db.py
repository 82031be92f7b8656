"""An augmented in-memory motion database: mirrored and time-warped copies of a real one.

For the scaling benchmark (bench/bench_scaling.py, issue 12: latency and
memory up to 2,000,000 frames) from the 412,024 real frames. The copies are
made on the database arrays (docs/database-format.md), not by rebuilding
from mocap:

* **Mirror** (left <-> right): the reflection M = diag(-1, 1, 1) of the
  heading frame (+X is the body's left). Vectors in the heading frame
  (site and joint positions, free accelerations, root velocity) get x
  negated; a rotation R becomes M R M, i.e. the quaternion (x, y, z, w) ->
  (x, -y, -z, w) (sensor orientations and joint rotations); the yaw rate is
  negated (the specific force in the sensor frame, f = R^T (a - g), becomes
  (M R M)^T (M a - g) = M f since M g = g). Left and right sites and joints
  swap places (names ``l…``/``r…`` and ``…_L``/``…_R``). Exact for the
  sensor arrays, which are all the search reads; the joint rotations get
  the plain reflection, which is *not* a mirror on the Bandai skeleton
  (its rest frames are turned: 39 cm off) nor on HDM05's. That does not
  matter for timing; ``sparsemocap build-db --mirror``
  (:mod:`sparsemocap.augmentation`) turns them right.
* **Time warp** by a speed s (0.8 = slower, longer clips; 1.25 = faster):
  clip frame t' samples source time s t' (frames at the database rate),
  linearly interpolated (quaternions: normalised lerp in one hemisphere).
  Velocities and yaw rates scale by s, the free acceleration p'' by s^2.
* In every copy the specific force is then computed from the copy's own free
  acceleration and sensor orientation, f = R^T (p'' - g), the relation the
  real arrays satisfy (mirrored: M f, as it should).

The copies of a row are :func:`sparsemocap.augmentation.copy_rows` (the
build option's own code); this module only lays them out past the real rows.

Rows of the result: the real database first (so its first 412,024 rows are
the real frames), then the copies in the order (mirror, speed) =
(no, 0.8), (no, 1.25), (yes, 1), (yes, 0.8), (yes, 1.25), whole clips until
``n_frames`` rows (the last clip cut short).
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from sparsemocap import augmentation
from sparsemocap.augmentation import MirrorTables, mirror_permutation
from sparsemocap.database import MotionDatabase

__all__ = ["COPIES", "CHUNK", "warp_samples", "augmented", "first_rows"]

COPIES = [(False, 1.0), (False, 0.8), (False, 1.25), (True, 1.0), (True, 0.8), (True, 1.25)]
CHUNK = 65_536  # rows converted at a time (bounds the temporaries)


def warp_samples(starts: np.ndarray, lengths: np.ndarray, speed: float) -> tuple[np.ndarray, ...]:
    """Per output row of the copies of every clip at ``speed``, one clip after
    another: source rows i0, i1, weight of i1, and the copies' clip lengths
    (:func:`sparsemocap.augmentation.warp_samples` per clip)."""
    per_clip = [augmentation.warp_samples(int(n), speed) for n in lengths]
    i0 = np.concatenate([start + p[0] for start, p in zip(starts, per_clip, strict=True)])
    i1 = np.concatenate([start + p[1] for start, p in zip(starts, per_clip, strict=True)])
    frac = np.concatenate([p[2] for p in per_clip])
    return i0, i1, frac, np.array([len(p[0]) for p in per_clip], dtype=np.int64)


def augmented(db: MotionDatabase, n_frames: int) -> MotionDatabase:
    """An in-memory database of ``n_frames`` rows: ``db`` and its copies (module docstring)."""
    names = list(db.manifest["arrays"])
    src = {name: db.array(name) for name in names}
    out = {name: np.empty((n_frames,) + src[name].shape[1:], src[name].dtype) for name in names}
    plain_mirror = MirrorTables(
        mirror_permutation(db.skeleton.names), mirror_permutation(db.site_names), None
    )
    parents = np.asarray(db.skeleton.parents)
    gravity = np.asarray(db.gravity, dtype=np.float64)
    starts = np.array([c.start for c in db.clips], np.int64)
    lengths = np.array([c.length for c in db.clips], np.int64)
    clips: list[dict] = []
    row = 0
    for mirror, speed in COPIES:
        if row >= n_frames:
            break
        i0, i1, frac, out_len = warp_samples(starts, lengths, speed)
        take = min(len(i0), n_frames - row)
        for lo in range(0, take, CHUNK):
            hi = min(lo + CHUNK, take)
            if not mirror and speed == 1.0:  # the real frames, unchanged
                part = {name: src[name][lo:hi] for name in names if name not in ("clip_index", "frame_index")}
            else:
                tables = plain_mirror if mirror else None
                part = augmentation.copy_rows(
                    src, i0[lo:hi], i1[lo:hi], frac[lo:hi], speed, tables, parents, gravity
                )
            for name, a in part.items():
                out[name][row + lo : row + hi] = a
        tag = f"{'mirror' if mirror else 'orig'}-x{speed:g}"
        for c, n in zip(db.clips, out_len, strict=True):
            n = int(min(n, n_frames - row))
            if n <= 0:
                break
            out["clip_index"][row : row + n] = len(clips)
            out["frame_index"][row : row + n] = np.arange(n)
            clips.append(dict(asdict(c), name=f"{c.name}~{tag}", start=row, length=n))
            row += n
    for a in out.values():
        a.setflags(write=False)
    manifest = dict(db.manifest, clips=clips, n_frames=n_frames, augmented_from=str(db.path))
    return MotionDatabase(db.path, manifest, out)


def first_rows(db: MotionDatabase, n: int) -> MotionDatabase:
    """The first ``n`` rows of an in-memory database (views; the last clip cut short)."""
    clips = []
    for c in db.manifest["clips"]:
        if c["start"] >= n:
            break
        clips.append(dict(c, length=min(c["length"], n - c["start"])))
    arrays = {name: db.array(name)[:n] for name in db.manifest["arrays"]}
    return MotionDatabase(db.path, dict(db.manifest, clips=clips, n_frames=n), arrays)
