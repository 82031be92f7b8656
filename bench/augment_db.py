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
  sensor arrays; for the joint rotations it assumes mirror-symmetric rest
  frames (true of the Bandai skeleton up to its rest offsets).
* **Time warp** by a speed s (0.8 = slower, longer clips; 1.25 = faster):
  clip frame t' samples source time s t' (frames at the database rate),
  linearly interpolated (quaternions: normalised lerp in one hemisphere).
  Velocities and yaw rates scale by s, the free acceleration p'' by s^2.
* In every copy the specific force is then computed from the copy's own free
  acceleration and sensor orientation, f = R^T (p'' - g), the relation the
  real arrays satisfy (mirrored: M f, as it should).

Rows of the result: the real database first (so its first 412,024 rows are
the real frames), then the copies in the order (mirror, speed) =
(no, 0.8), (no, 1.25), (yes, 1), (yes, 0.8), (yes, 1.25), whole clips until
``n_frames`` rows (the last clip cut short).
"""

from __future__ import annotations

import re
from dataclasses import asdict

import numpy as np

from sparsemocap.database import MotionDatabase

GRAVITY = np.array([0.0, -9.81, 0.0])
COPIES = [(False, 1.0), (False, 0.8), (False, 1.25), (True, 1.0), (True, 0.8), (True, 1.25)]
SITE_ARRAYS = ("free_accelerations", "site_positions", "site_orientations")  # accelerations: recomputed
JOINT_ARRAYS = ("rotations", "joint_positions")
HEADING_VECTORS = ("free_accelerations", "site_positions", "joint_positions", "root_velocity")
QUATERNIONS = ("site_orientations", "rotations")
CHUNK = 65_536  # rows converted at a time (bounds the temporaries)


def mirror_permutation(names: tuple[str, ...] | list[str]) -> np.ndarray:
    """Index of each name's mirror image: ``lwrist`` <-> ``rwrist``, ``Hand_L`` <-> ``Hand_R``;
    names without a side map to themselves."""

    def swap(n: str) -> str:
        if re.fullmatch(r"[lr][a-z].*", n):
            return ("r" if n[0] == "l" else "l") + n[1:]
        return re.sub(r"_([LR])(?=(_|$))", lambda m: "_" + ("R" if m.group(1) == "L" else "L"), n)

    index = {n: i for i, n in enumerate(names)}
    return np.array([index.get(swap(n), i) for i, n in enumerate(names)])


def rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """q* v q for unit quaternions q [..., 4] (x y z w) and vectors v [..., 3]."""
    u, w = -q[..., :3], q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def nlerp(a: np.ndarray, b: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Normalised lerp of quaternions [..., 4], b taken in a's hemisphere; f broadcast on [..., 1]."""
    b = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0, -b, b)
    q = (1.0 - f) * a + f * b
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def warp_samples(starts: np.ndarray, lengths: np.ndarray, speed: float) -> tuple[np.ndarray, ...]:
    """Per output row of a copy at ``speed``: source rows i0, i1, weight of i1, and the
    clip lengths of the copy (clip frame t' samples source frame s t')."""
    out_len = np.floor((lengths - 1) / speed + 1e-9).astype(np.int64) + 1
    clip = np.repeat(np.arange(len(lengths)), out_len)
    first = np.repeat(np.cumsum(out_len) - out_len, out_len)
    u = (np.arange(int(out_len.sum())) - first) * speed  # source time inside the clip
    i0 = np.floor(u + 1e-9).astype(np.int64)
    frac = np.clip(u - i0, 0.0, 1.0)
    last = lengths[clip] - 1
    i0 = np.minimum(i0, last)
    i1 = np.minimum(i0 + 1, last)
    return starts[clip] + i0, starts[clip] + i1, frac, out_len


def convert(
    src: dict[str, np.ndarray],
    i0: np.ndarray,
    i1: np.ndarray,
    frac: np.ndarray,
    speed: float,
    mirror: bool,
    site_perm: np.ndarray,
    joint_perm: np.ndarray,
) -> dict[str, np.ndarray]:
    """The per-frame arrays (not clip_index / frame_index) of rows sampled at (i0, i1, frac)."""
    out = {}
    for name in ("site_positions", "joint_positions", "root_velocity", "root_height", "root_yaw_rate"):
        a, b = np.asarray(src[name][i0], np.float64), np.asarray(src[name][i1], np.float64)
        f = frac.reshape((-1,) + (1,) * (a.ndim - 1))
        out[name] = (1.0 - f) * a + f * b
    for name in QUATERNIONS:
        a, b = np.asarray(src[name][i0], np.float64), np.asarray(src[name][i1], np.float64)
        out[name] = nlerp(a, b, frac.reshape((-1,) + (1,) * (a.ndim - 1)))
    a, b = (
        np.asarray(src["free_accelerations"][i0], np.float64),
        np.asarray(src["free_accelerations"][i1], np.float64),
    )
    out["free_accelerations"] = (speed * speed) * ((1.0 - frac[:, None, None]) * a + frac[:, None, None] * b)
    out["root_velocity"] *= speed
    out["root_yaw_rate"] *= speed
    if mirror:
        for name in HEADING_VECTORS:
            out[name][..., 0] *= -1.0
        for name in QUATERNIONS:
            out[name][..., 1:3] *= -1.0
        out["root_yaw_rate"] *= -1.0
        for name in SITE_ARRAYS:
            out[name] = out[name][:, site_perm]
        for name in JOINT_ARRAYS:
            out[name] = out[name][:, joint_perm]
    # The specific force of the copy's own motion and orientation, f = R^T (p'' - g).
    out["accelerations"] = rotate_inverse(out["site_orientations"], out["free_accelerations"] - GRAVITY)
    return out


def augmented(db: MotionDatabase, n_frames: int) -> MotionDatabase:
    """An in-memory database of ``n_frames`` rows: ``db`` and its copies (module docstring)."""
    names = list(db.manifest["arrays"])
    src = {name: db.array(name) for name in names}
    out = {name: np.empty((n_frames,) + src[name].shape[1:], src[name].dtype) for name in names}
    site_perm = mirror_permutation(db.site_names)
    joint_perm = mirror_permutation(db.skeleton.names)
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
                part = convert(src, i0[lo:hi], i1[lo:hi], frac[lo:hi], speed, mirror, site_perm, joint_perm)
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
