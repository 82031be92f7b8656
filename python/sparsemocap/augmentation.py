"""Database augmentation: time-warped and mirrored copies of each take's clip.

``build_database(..., augment_speeds=(0.8, 1.25), mirror=True)`` (``sparsemocap
build-db --augment-speeds 0.8,1.25 --mirror``) adds, for every take, copies of
its clip made on the database arrays at the database rate (what
docs/accuracy.md, section (m), measured with ``bench/accuracy/augment.py``):

* **Time warp** by a speed s (0.8 = slower, a longer clip; 1.25 = faster):
  clip frame t' samples source frame s·t', linearly interpolated
  (quaternions: normalised lerp in one hemisphere). Velocities and the yaw
  rate scale by s, the free acceleration p̈ by s².
* **Mirror** (left ↔ right): the reflection M = diag(−1, 1, 1) of the heading
  frame (+X is the body's left). Heading-frame vectors get x negated, sensor
  orientations become M R M (quaternion (x, y, z, w) → (x, −y, −z, w)), the
  yaw rate is negated, left and right sites and joints swap places. The joint
  rotations are the reflected ones turned per node by the rest-frame rotation
  C_j that carries the node's own bone onto the reflection of its mirror
  node's bone, R'_j = C_parent⁻¹ (M R_m(j) M) C_j, computed from the clip's own
  skeleton (an AMC's ASF): a rest skeleton that is not exactly left-right
  symmetric (HDM05's is not: the plain reflection misses the reflected joint
  positions by 2.6 cm on average, 6.8 cm at most) then still gets every bone
  along the reflected bone. A skeleton for which this cannot be made right is
  refused (:func:`mirror_tables`, naming the skeleton and the joint).
* In every copy the specific force is recomputed from the copy's own free
  acceleration and sensor orientation, f = Rᵀ(p̈ − g).

The copies are: each speed, then (with ``mirror``) the mirror of the real clip
and of every warped copy, named ``NAME~x0.8``, ``NAME~mirror``,
``NAME~mirror~x0.8``, with the real clip's performer, class and **source**
(so that leave-one-take-out, which matches clips by source, leaves a take's
copies out with it).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from .errors import DatabaseError
from .rotations import quat_multiply
from .skeleton import Skeleton

__all__ = [
    "MirrorTables",
    "check_speeds",
    "copies_of",
    "copy_name",
    "mirror_permutation",
    "rest_alignments",
    "mirror_tables",
    "mirror_rotations",
    "warp_samples",
    "copy_rows",
    "augment_clip",
]

HEADING_VECTORS = ("free_accelerations", "site_positions", "joint_positions", "root_velocity")
QUATERNIONS = ("site_orientations", "rotations")
SITE_ARRAYS = ("free_accelerations", "site_positions", "site_orientations")  # accelerations: recomputed
JOINT_ARRAYS = ("rotations", "joint_positions")
_MIRROR = np.array([-1.0, 1.0, 1.0])
#: largest angle (degrees) between a turned bone and the reflected one before a skeleton is refused
MIRROR_TOLERANCE_DEG = 5.0


class MirrorTables(NamedTuple):
    """What mirroring needs: the joint and site permutations (each index's
    mirror image) and the rest alignments C_j, ``[J, 4]`` or one per row
    ``[N, J, 4]``; ``align`` None keeps the plain reflection M R M of the
    joint rotations (right only for a symmetric rest skeleton)."""

    perm: np.ndarray
    site_perm: np.ndarray
    align: np.ndarray | None


def check_speeds(speeds: Iterable[float] | None) -> tuple[float, ...]:
    """The speeds of the time-warped copies, checked: finite, > 0, not 1.0
    (the real clip), no duplicates.

    Raises:
        DatabaseError: naming the offending value.
    """
    out: list[float] = []
    for s in () if speeds is None else speeds:
        try:
            v = float(s)
        except (TypeError, ValueError):
            raise DatabaseError(f"augmentation speed {s!r}: not a number") from None
        if not math.isfinite(v) or v <= 0.0:
            raise DatabaseError(f"augmentation speed {s!r}: must be a finite number > 0")
        if v == 1.0:
            raise DatabaseError("augmentation speed 1.0: that is the real clip; give only other speeds")
        if v in out:
            raise DatabaseError(f"augmentation speed {v:g} given twice")
        out.append(v)
    return tuple(out)


def copies_of(speeds: Sequence[float], mirror: bool) -> list[tuple[bool, float]]:
    """The (mirror, speed) copies of a clip in database order: each speed, then
    (with ``mirror``) the mirror of the real clip and of every warped copy."""
    out = [(False, float(s)) for s in speeds]
    if mirror:
        out += [(True, 1.0)] + [(True, float(s)) for s in speeds]
    return out


def copy_name(name: str, mirror: bool, speed: float) -> str:
    """``NAME~x0.8``, ``NAME~mirror``, ``NAME~mirror~x0.8``."""
    return name + ("~mirror" if mirror else "") + ("" if speed == 1.0 else f"~x{speed:g}")


def _swap_side(n: str) -> str:
    if re.fullmatch(r"[lr][a-z].*", n):  # HDM05 / CMU ASF: lhumerus, rhumerus
        return ("r" if n[0] == "l" else "l") + n[1:]
    m = re.match(r"(Left|Right|left|right)(?=[A-Z_]|$)", n)  # BVH: LeftArm, RightArm
    if m:
        side = m.group(1)
        other = {"Left": "Right", "Right": "Left", "left": "right", "right": "left"}[side]
        return other + n[len(side) :]
    return re.sub(r"_([LR])(?=(_|$))", lambda k: "_" + ("R" if k.group(1) == "L" else "L"), n)


def mirror_permutation(names: Sequence[str]) -> np.ndarray:
    """Index of each name's mirror image (``lwrist`` ↔ ``rwrist``, ``Hand_L`` ↔
    ``Hand_R``, ``LeftArm`` ↔ ``RightArm``); a name without a side maps to itself,
    a sided name whose partner is missing to itself as well (see :func:`mirror_tables`)."""
    index = {n: i for i, n in enumerate(names)}
    return np.array([index.get(_swap_side(n), i) for i, n in enumerate(names)], dtype=np.int64)


def _quat_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (x-first quaternion) that turns direction a onto direction b."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    d = float(a @ b)
    if d < -1.0 + 1e-12:  # opposite: half a turn about any axis normal to a
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return np.append(axis / np.linalg.norm(axis), 0.0)
    q = np.append(np.cross(a, b), 1.0 + d)
    return q / np.linalg.norm(q)


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """q v q* for unit quaternions q [..., 4] and vectors v [..., 3]."""
    u, w = q[..., :3], q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def _rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """q* v q for unit quaternions q [..., 4] (x y z w) and vectors v [..., 3]."""
    return _rotate(q * np.array([-1.0, -1.0, -1.0, 1.0]), v)


def rest_alignments(skeleton: Skeleton, perm: np.ndarray, label: str | None = None) -> np.ndarray:
    """Per node j the rest-frame rotation C_j ``[J, 4]`` that turns its bones
    (its children's offsets) onto the reflections of its mirror node's bones,
    C_j o_c ∥ M o_m(c) (identity for a node without a bone); for several
    distinct bones the least-squares rotation (Kabsch).

    Raises:
        DatabaseError: a node whose bones cannot be turned onto the reflected
            ones by one rotation (within :data:`MIRROR_TOLERANCE_DEG`).
    """
    label = label or f"mirror augmentation: skeleton {skeleton.name or '(unnamed)'!r}"
    names = list(skeleton.names)
    parents = np.asarray(skeleton.parents)
    offsets = np.asarray(skeleton.offsets, dtype=np.float64)
    align = np.tile([0.0, 0.0, 0.0, 1.0], (len(names), 1))
    for j in range(len(names)):
        kids = [c for c in np.flatnonzero(parents == j) if np.linalg.norm(offsets[c]) > 1e-9]
        if not kids:
            continue
        src = offsets[kids]
        dst = offsets[perm[kids]] * _MIRROR
        unit = src / np.linalg.norm(src, axis=1, keepdims=True)
        if np.allclose(unit, unit[0]):
            align[j] = _quat_between(src[0], dst[0])
            continue
        from scipy.spatial.transform import Rotation

        align[j] = Rotation.align_vectors(dst, src)[0].as_quat()
        turned = _rotate(align[j], src)
        cos = np.sum(turned * dst, axis=1) / (np.linalg.norm(turned, axis=1) * np.linalg.norm(dst, axis=1))
        worst = float(np.degrees(np.arccos(np.clip(cos.min(), -1.0, 1.0))))
        if worst > MIRROR_TOLERANCE_DEG:
            raise DatabaseError(
                f"{label}: the bones of joint {names[j]!r} cannot be turned onto their mirror images "
                f"by one rotation (off by {worst:.1f} degrees); it cannot be mirrored"
            )
    return align


def mirror_tables(skeleton: Skeleton, site_names: Sequence[str], site_joints: Sequence[str]) -> MirrorTables:
    """The joint and site permutations and per node the rest alignment C_j [J, 4]
    for mirroring clips recorded on ``skeleton`` (see the module docstring).

    Refused, naming the skeleton and the joint: no left/right pairs in the joint
    names; a sided joint without its partner; a pair whose parents are not each
    other's mirror; a node whose bones cannot be turned onto the reflected
    bones by one rotation (within :data:`MIRROR_TOLERANCE_DEG`); a sensor site
    whose mirror site is not on the mirror joint.

    Raises:
        DatabaseError
    """
    names = list(skeleton.names)
    label = f"mirror augmentation: skeleton {skeleton.name or '(unnamed)'!r}"
    perm = mirror_permutation(names)
    if np.array_equal(perm, np.arange(len(names))):
        raise DatabaseError(
            f"{label}: no left/right joint pairs found in its joint names (lhumerus/rhumerus, "
            "Hand_L/Hand_R or LeftArm/RightArm); it cannot be mirrored"
        )
    for j, n in enumerate(names):
        # l…/r… (ASF) names are sided only when the partner exists (root, lowerback are not)
        if perm[j] == j and _swap_side(n) != n and not re.fullmatch(r"[lr][a-z].*", n):
            raise DatabaseError(f"{label}: joint {n!r} has no mirror joint {_swap_side(n)!r}")
    parents = np.asarray(skeleton.parents)
    for j, n in enumerate(names):
        p, pm = parents[j], parents[perm[j]]
        if (p < 0) != (pm < 0) or (p >= 0 and perm[p] != pm):
            raise DatabaseError(
                f"{label}: joint {n!r} and its mirror {names[perm[j]]!r} have parents that are not "
                "each other's mirror"
            )
    align = rest_alignments(skeleton, perm, label)
    site_perm = mirror_permutation(site_names)
    for s, n in enumerate(site_names):
        m = site_perm[s]
        if site_joints[s] in names and site_joints[m] in names:
            if perm[names.index(site_joints[s])] != names.index(site_joints[m]):
                raise DatabaseError(
                    f"{label}: sensor site {n!r} is on joint {site_joints[s]!r} but its mirror site "
                    f"{site_names[m]!r} is on {site_joints[m]!r}, not its mirror joint"
                )
    return MirrorTables(perm, site_perm, align)


def warp_samples(length: int, speed: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame of a clip's copy at ``speed``: source frames i0, i1 and the
    weight of i1 (copy frame t' samples source frame s·t')."""
    n_out = int(np.floor((length - 1) / speed + 1e-9)) + 1
    u = np.arange(n_out) * speed
    i0 = np.floor(u + 1e-9).astype(np.int64)
    frac = np.clip(u - i0, 0.0, 1.0)
    i0 = np.minimum(i0, length - 1)
    i1 = np.minimum(i0 + 1, length - 1)
    return i0, i1, frac


def _nlerp(a: np.ndarray, b: np.ndarray, f: np.ndarray) -> np.ndarray:
    b = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0, -b, b)
    q = (1.0 - f) * a + f * b
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def mirror_rotations(reflected: np.ndarray, parents: np.ndarray, align: np.ndarray) -> np.ndarray:
    """Rotations ``[N, J, 4]`` already reflected (``M R_m(j) M`` on node j) →
    the mirror on a rest skeleton that is not symmetric, ``C_parent⁻¹ (M R_m(j) M) C_j``;
    ``align`` the C_j ``[J, 4]`` (:func:`rest_alignments`) or one per row ``[N, J, 4]``."""
    align = np.broadcast_to(align, reflected.shape)
    out = quat_multiply(reflected, align)
    inv = align * np.array([-1.0, -1.0, -1.0, 1.0])
    for j, p in enumerate(parents):
        if p >= 0:
            out[:, j] = quat_multiply(inv[:, p], out[:, j])
    return out


def copy_rows(
    src: dict[str, np.ndarray],
    i0: np.ndarray,
    i1: np.ndarray,
    frac: np.ndarray,
    speed: float,
    mirror: MirrorTables | None,
    parents: np.ndarray,
    gravity: np.ndarray,
) -> dict[str, np.ndarray]:
    """The per-frame arrays of a copy (not ``clip_index`` / ``frame_index``) at
    rows sampled between source rows ``i0`` and ``i1`` with weight ``frac``
    (:func:`warp_samples`): resampled, velocities × s, free accelerations ×
    s², mirrored when ``mirror`` is given, and the specific force recomputed,
    f = Rᵀ(p̈ − g) with the copy's own orientations."""
    out: dict[str, np.ndarray] = {}
    for name in ("site_positions", "joint_positions", "root_velocity", "root_height", "root_yaw_rate"):
        a, b = np.asarray(src[name][i0], np.float64), np.asarray(src[name][i1], np.float64)
        f = frac.reshape((-1,) + (1,) * (a.ndim - 1))
        out[name] = (1.0 - f) * a + f * b
    for name in QUATERNIONS:
        a, b = np.asarray(src[name][i0], np.float64), np.asarray(src[name][i1], np.float64)
        out[name] = _nlerp(a, b, frac.reshape((-1,) + (1,) * (a.ndim - 1)))
    a = np.asarray(src["free_accelerations"][i0], np.float64)
    b = np.asarray(src["free_accelerations"][i1], np.float64)
    out["free_accelerations"] = (speed * speed) * ((1.0 - frac[:, None, None]) * a + frac[:, None, None] * b)
    out["root_velocity"] *= speed
    out["root_yaw_rate"] *= speed
    if mirror is not None:
        for name in HEADING_VECTORS:
            out[name][..., 0] *= -1.0
        for name in QUATERNIONS:
            out[name][..., 1:3] *= -1.0
        out["root_yaw_rate"] *= -1.0
        for name in SITE_ARRAYS:
            out[name] = out[name][:, mirror.site_perm]
        for name in JOINT_ARRAYS:
            out[name] = out[name][:, mirror.perm]
        if mirror.align is not None:
            out["rotations"] = mirror_rotations(out["rotations"], parents, mirror.align)
    out["accelerations"] = _rotate_inverse(out["site_orientations"], out["free_accelerations"] - gravity)
    return out


def augment_clip(clip, speeds: Sequence[float], mirror: bool, gravity: Sequence[float]) -> list:
    """The copies (:func:`copies_of`) of one :class:`~sparsemocap.database.ClipArrays`,
    as ClipArrays of their own (same performer, class and source; names marked,
    see :func:`copy_name`).  ``speeds`` must have passed :func:`check_speeds`.

    Raises:
        DatabaseError: ``mirror`` on a skeleton that cannot be mirrored (:func:`mirror_tables`).
    """
    from .database import ARRAY_SPECS, ClipArrays

    copies = copies_of(speeds, mirror)
    if not copies:
        return []
    tables = None
    if mirror:
        tables = mirror_tables(clip.skeleton, [s.name for s in clip.sites], [s.joint for s in clip.sites])
    parents = np.asarray(clip.skeleton.parents)
    g = np.asarray(gravity, dtype=np.float64)
    out = []
    for mir, speed in copies:
        i0, i1, frac = warp_samples(len(clip.arrays["root_height"]), speed)
        arrays = copy_rows(clip.arrays, i0, i1, frac, speed, tables if mir else None, parents, g)
        arrays["frame_index"] = np.arange(len(i0))
        arrays = {k: np.ascontiguousarray(v, dtype=ARRAY_SPECS[k][0]) for k, v in arrays.items()}
        info = replace(
            clip.info, name=copy_name(clip.info.name, mir, speed), length=len(arrays["frame_index"])
        )
        out.append(ClipArrays(info, clip.skeleton, clip.sites, arrays))
    return out
