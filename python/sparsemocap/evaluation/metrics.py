"""Error metrics of a reconstructed motion against its ground truth.

The main metric (DESIGN.md 1.5; ``docs/evaluation.md`` states it in full):

1. **Joints.**  The evaluated points are the *bone ends* of the skeleton
   (:func:`evaluated_nodes`): the distal end of every segment, i.e. every
   node other than the root whose rest offset from its parent is non-zero,
   where siblings with the same offset (which are the same point in every
   pose) count once, as the first of them in node order.  On an ASF skeleton
   this is exactly ``{skeleton.bone_end(b)}`` over the non-root bones ``b``:
   each bone's first child node, or its ``<bone>_end`` node for a leaf.  On
   the HDM05/CMU skeleton that is 30 points (node indices in
   ``docs/evaluation.md``).  The *reduced* set (:func:`reduced_nodes`) drops
   the hands, fingers, thumbs and toes, i.e. every node of
   :func:`~sparsemocap.sites.extremity_nodes` (18 points on HDM05).
2. **Frame.**  Both the true and the reconstructed pose are put through
   forward kinematics on the *truth's* skeleton (the test performer's own
   bone lengths), with their own local rotations including the root
   rotation.  Each is then expressed relative to its own root position in
   its own heading frame (:func:`heading_frame_positions`: yaw from the
   horizontal hip-to-hip axis, :func:`~sparsemocap.sites.hip_nodes`; +X
   left, +Y up, +Z forward).  Global position and heading are therefore not
   evaluated (accelerations do not observe them); root pitch and roll are.
3. **Error.**  Per frame ``t`` the root-mean-square over the ``E`` evaluated
   points of the Euclidean distance, in centimetres::

       rms[t] = 100 · sqrt( (1/E) · Σ_e |p̂[t,e] − p[t,e]|² )

   and the take's (or test set's) error is the mean of ``rms[t]`` over all
   test frames (:func:`summarize` weights takes by their frame count).

Further metrics in :class:`TakeMetrics`: per-joint position error, local and
heading-frame global joint angle errors, and jitter.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, overload

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import SparsemocapError
from ..forward_kinematics import forward_kinematics, heading_rotation
from ..sites import extremity_nodes, hip_nodes
from ..skeleton import Motion, Skeleton

__all__ = [
    "JOINT_SETS",
    "evaluated_nodes",
    "reduced_nodes",
    "joint_set_nodes",
    "rotating_nodes",
    "heading_frame_positions",
    "heading_frame_orientations",
    "rms_error",
    "joint_distances",
    "geodesic_angle",
    "jitter",
    "check_rotations",
    "TakeMetrics",
    "Summary",
    "evaluate_take",
    "summarize",
]

#: Names of the joint sets of the position metric.
JOINT_SETS = ("all", "reduced")

#: Offsets shorter than this (metres) count as zero; offsets closer than this
#: count as equal (the same point).
_SAME_POINT = 1e-9


# --------------------------------------------------------------------------- joint sets


def evaluated_nodes(skeleton: Skeleton) -> np.ndarray:
    """Node indices of the bone ends, the points of the main metric.

    Every non-root node ``j`` with a non-zero rest offset is the distal end
    of the segment from its parent; a node whose offset is zero coincides
    with its parent, and siblings with equal offsets coincide with each other
    in every pose, so each such point is counted once: as the earliest node
    in (topological) node order, and not at all if it is the root.  (Siblings
    share a parent, hence a frame, so equal offsets mean the same point.)  On an
    ASF skeleton this is ``sorted({skeleton.bone_end(b)})`` over the non-root
    bones ``b`` (30 nodes on HDM05/CMU).

    Returns:
        ``int64`` array, ascending.
    """
    offsets = skeleton.offsets
    parents = skeleton.parents
    # point[j] = index of the earliest node at the same place as node j
    point = np.arange(skeleton.n_nodes)
    kept: list[int] = []
    for j in range(1, skeleton.n_nodes):
        p = parents[j]
        if np.linalg.norm(offsets[j]) <= _SAME_POINT:
            point[j] = point[p]
            continue
        for k in range(1, j):  # an earlier sibling at the same offset is the same point
            if parents[k] == p and np.linalg.norm(offsets[k] - offsets[j]) <= _SAME_POINT:
                point[j] = point[k]
                break
        else:
            kept.append(j)
    return np.asarray(kept, dtype=np.int64)


def reduced_nodes(skeleton: Skeleton) -> np.ndarray:
    """:func:`evaluated_nodes` without the hands, fingers, thumbs and toes
    (every node of :func:`~sparsemocap.sites.extremity_nodes`; 18 on HDM05)."""
    excluded = set(extremity_nodes(skeleton))
    return np.asarray([j for j in evaluated_nodes(skeleton) if j not in excluded], dtype=np.int64)


def joint_set_nodes(skeleton: Skeleton, joint_set: str = "all") -> np.ndarray:
    """The node indices of joint set ``"all"`` or ``"reduced"``."""
    if joint_set == "all":
        return evaluated_nodes(skeleton)
    if joint_set == "reduced":
        return reduced_nodes(skeleton)
    raise SparsemocapError(f"unknown joint set {joint_set!r}; expected one of {', '.join(JOINT_SETS)}")


def rotating_nodes(skeleton: Skeleton, include_root: bool = False) -> np.ndarray:
    """Nodes whose rotation the mocap animates: not end nodes and, for
    skeletons that list ``dofs`` (ASF), with at least one rotational dof
    (HDM05: 28 without the root, as ``lhipjoint``/``rhipjoint`` have none).

    The root is left out unless ``include_root``: its local rotation holds
    the global heading, which the metrics do not evaluate.
    """
    nodes = []
    for j in range(skeleton.n_nodes):
        if skeleton.is_end[j] or (j == 0 and not include_root):
            continue
        if skeleton.dofs is not None and not any(
            d in ("rx", "ry", "rz") for d in (x.lower() for x in skeleton.dofs[j])
        ):
            continue
        nodes.append(j)
    return np.asarray(nodes, dtype=np.int64)


# --------------------------------------------------------------------------- poses


def check_rotations(rotations: np.ndarray, skeleton: Skeleton, what: str = "rotations") -> np.ndarray:
    """``rotations`` as float64 ``[T, J, 4]`` unit quaternions, or a clear error.

    Quaternions are renormalised (float32 database rotations are off unit
    length by ~1e-7); zero, NaN or infinite ones are refused.
    """
    q = np.asarray(rotations, dtype=np.float64)
    if q.ndim != 3 or q.shape[1:] != (skeleton.n_nodes, 4):
        raise SparsemocapError(
            f"{what} must have shape [T, {skeleton.n_nodes}, 4] for skeleton "
            f"{skeleton.name!r}, got {list(q.shape)}"
        )
    if not np.all(np.isfinite(q)):
        raise SparsemocapError(f"{what} contain NaN or infinite values")
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm < 1e-6):
        raise SparsemocapError(f"{what} contain zero quaternions")
    return q / norm


@overload
def _heading_frame_pose(
    skeleton: Skeleton, rotations: np.ndarray, orientations: Literal[True] = ...
) -> tuple[np.ndarray, np.ndarray]: ...
@overload
def _heading_frame_pose(
    skeleton: Skeleton, rotations: np.ndarray, orientations: Literal[False]
) -> tuple[np.ndarray, None]: ...
def _heading_frame_pose(
    skeleton: Skeleton, rotations: np.ndarray, orientations: bool = True
) -> tuple[np.ndarray, np.ndarray | None]:
    """Positions ``[T, J, 3]`` relative to the root and, if asked, global
    orientations ``[T, J, 4]``, both in the heading frame (one FK pass)."""
    pose = forward_kinematics(skeleton, rotations)  # root at the origin
    left, right = hip_nodes(skeleton)
    heading_inv = heading_rotation(pose.positions[:, left], pose.positions[:, right]).inv()
    inv = heading_inv.as_matrix()  # [T, 3, 3]
    positions = np.einsum("tij,tnj->tni", inv, pose.positions - pose.positions[:, :1])
    if not orientations:
        return positions, None
    t, j, _ = pose.orientations.shape
    per_node = Rotation.from_quat(np.repeat(heading_inv.as_quat(), j, axis=0))  # frame-major
    ori = (per_node * Rotation.from_quat(pose.orientations.reshape(-1, 4))).as_quat()
    return positions, ori.reshape(t, j, 4)


def heading_frame_positions(
    skeleton: Skeleton, rotations: np.ndarray, nodes: Sequence[int] | np.ndarray | None = None
) -> np.ndarray:
    """Node positions relative to the root in the root's heading frame.

    Forward kinematics of ``rotations`` (``[T, J, 4]`` local x-first
    quaternions, root rotation included) on ``skeleton``; the root
    translation plays no part.  The heading is the yaw of the horizontal
    hip-to-hip axis (:func:`~sparsemocap.sites.hip_nodes`): +X left, +Y up,
    +Z forward.

    Args:
        skeleton: whose bone offsets are used.
        rotations: ``[T, J, 4]``.
        nodes: which nodes to return (all when None).

    Returns:
        ``[T, len(nodes), 3]`` float64, metres.
    """
    positions, _ = _heading_frame_pose(skeleton, check_rotations(rotations, skeleton), False)
    return positions if nodes is None else positions[:, np.asarray(nodes, dtype=np.int64)]


def heading_frame_orientations(skeleton: Skeleton, rotations: np.ndarray) -> np.ndarray:
    """Global node orientations with the heading removed, ``[T, J, 4]``
    (``H⁻¹ · G_j``; ``H`` from the hips as in :func:`heading_frame_positions`)."""
    return _heading_frame_pose(skeleton, check_rotations(rotations, skeleton))[1]


# --------------------------------------------------------------------------- elementary metrics


def joint_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distance per frame and joint of ``[T, E, 3]`` arrays → ``[T, E]``."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 3 or a.shape[2] != 3:
        raise SparsemocapError(f"positions must both be [T, E, 3], got {list(a.shape)} and {list(b.shape)}")
    return np.linalg.norm(a - b, axis=-1)


def rms_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per frame, the root-mean-square over joints of the distance between
    ``[T, E, 3]`` positions ``a`` and ``b``: ``[T]``, in the unit of the input."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 3 or a.shape[2] != 3 or a.shape[1] == 0:
        raise SparsemocapError(f"positions must both be [T, E>0, 3], got {list(a.shape)} and {list(b.shape)}")
    return np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1), axis=-1))


def geodesic_angle(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Angle in radians, in ``[0, π]``, of the rotation between x-first unit
    quaternions ``q1`` and ``q2`` (``2·atan2(|q1* q2|_vec, |w|)``; ``q`` and
    ``−q`` are the same rotation).  Broadcasts over leading axes."""
    q1, q2 = np.asarray(q1, dtype=np.float64), np.asarray(q2, dtype=np.float64)
    q1 = q1 / np.linalg.norm(q1, axis=-1, keepdims=True)
    q2 = q2 / np.linalg.norm(q2, axis=-1, keepdims=True)
    # relative rotation r = q1⁻¹ q2; w = <q1, q2>, |vec| = |w1 v2 − w2 v1 − v1 × v2|
    w = np.sum(q1 * q2, axis=-1)
    v1, v2 = q1[..., :3], q2[..., :3]
    vec = q1[..., 3:4] * v2 - q2[..., 3:4] * v1 - np.cross(v1, v2)
    return 2.0 * np.arctan2(np.linalg.norm(vec, axis=-1), np.abs(w))


def jitter(positions: np.ndarray, fps: float) -> float:
    """Mean magnitude of the third time derivative of ``[T, E, 3]`` positions.

    The derivative is the third finite difference
    ``(p[t+3] − 3 p[t+2] + 3 p[t+1] − p[t]) · fps³`` (exact for cubics),
    and the result is its Euclidean norm averaged over the ``T − 3``
    differences and the ``E`` joints, in the input's length unit per s³
    (m/s³ for metres).  NaN when ``T < 4``.
    """
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 3 or p.shape[2] != 3:
        raise SparsemocapError(f"positions must be [T, E, 3], got {list(p.shape)}")
    if not (np.isfinite(fps) and fps > 0):
        raise SparsemocapError(f"frame rate must be positive, got {fps}")
    if p.shape[0] < 4 or p.shape[1] == 0:
        return float("nan")
    return float(np.mean(np.linalg.norm(np.diff(p, n=3, axis=0), axis=-1)) * fps**3)


# --------------------------------------------------------------------------- one take


@dataclass(eq=False)
class TakeMetrics:
    """Every metric of one reconstructed take.

    Attributes:
        name: the take's name.
        fps: frame rate of the evaluated frames.
        n_frames: ``T``.
        joint_nodes: node indices of the main metric (:func:`evaluated_nodes`).
        joint_names: their node names.
        reduced_nodes: node indices of the reduced set (:func:`reduced_nodes`).
        per_frame_rms_cm: ``[T]`` RMS joint position error, cm (main metric).
        per_frame_rms_reduced_cm: ``[T]`` the same over the reduced set.
        per_joint_cm: ``[E]`` mean over frames of each point's distance, cm.
        angle_nodes: node indices of the angle metrics (:func:`rotating_nodes`).
        per_joint_angle_deg: ``[R]`` mean over frames of the geodesic angle
            between reconstructed and true *local* rotations, degrees.
        global_angle_nodes: :func:`rotating_nodes` with the root.
        per_joint_global_angle_deg: ``[R+1]`` the same for global
            orientations in the heading frame (``H⁻¹ G_j``), degrees.
        jitter_reconstructed, jitter_truth: mean magnitude of the third derivative of the
            evaluated points' heading-frame positions, m/s³ (:func:`jitter`).
    """

    name: str
    fps: float
    n_frames: int
    joint_nodes: np.ndarray
    joint_names: tuple[str, ...]
    reduced_nodes: np.ndarray
    per_frame_rms_cm: np.ndarray
    per_frame_rms_reduced_cm: np.ndarray
    per_joint_cm: np.ndarray
    angle_nodes: np.ndarray
    per_joint_angle_deg: np.ndarray
    global_angle_nodes: np.ndarray
    per_joint_global_angle_deg: np.ndarray
    jitter_reconstructed: float
    jitter_truth: float

    @property
    def rms_cm(self) -> float:
        """The main metric: mean over frames of the per-frame RMS error, cm."""
        return float(np.mean(self.per_frame_rms_cm))

    @property
    def rms_reduced_cm(self) -> float:
        """Mean per-frame RMS error over the reduced joint set, cm."""
        return float(np.mean(self.per_frame_rms_reduced_cm))

    @property
    def angle_error_deg(self) -> float:
        """Mean local joint angle error over frames and rotating joints, degrees."""
        return float(np.mean(self.per_joint_angle_deg))

    @property
    def global_angle_error_deg(self) -> float:
        """Mean heading-frame global orientation error (root included), degrees."""
        return float(np.mean(self.per_joint_global_angle_deg))

    def to_dict(self, per_frame: bool = False) -> dict:
        """JSON-serialisable summary; ``per_frame`` adds the per-frame arrays."""
        d = {
            "name": self.name,
            "fps": self.fps,
            "n_frames": self.n_frames,
            "rms_cm": self.rms_cm,
            "rms_reduced_cm": self.rms_reduced_cm,
            "angle_error_deg": self.angle_error_deg,
            "global_angle_error_deg": self.global_angle_error_deg,
            "jitter_reconstructed": self.jitter_reconstructed,
            "jitter_truth": self.jitter_truth,
            "per_joint_cm": dict(zip(self.joint_names, self.per_joint_cm.tolist())),
        }
        if per_frame:
            d["per_frame_rms_cm"] = self.per_frame_rms_cm.tolist()
            d["per_frame_rms_reduced_cm"] = self.per_frame_rms_reduced_cm.tolist()
        return d


def evaluate_take(
    truth: Motion, reconstructed_rotations: np.ndarray | Motion, name: str | None = None
) -> TakeMetrics:
    """All metrics of a reconstruction of the take ``truth``.

    Args:
        truth: the held-out take at the evaluation frame rate (e.g.
            :func:`~sparsemocap.resample.resample` to the database's 30 fps),
            on the test performer's own skeleton.
        reconstructed_rotations: ``[T, J, 4]`` local x-first quaternions on
            the same skeleton topology (root rotation included), one frame
            per frame of ``truth``; or a :class:`Motion` holding them.  They
            are applied to ``truth.skeleton`` (its bone lengths) — whatever
            skeleton they came from.
        name: label of the take (``truth.name`` by default).

    Returns:
        :class:`TakeMetrics`; ``.rms_cm`` is the main metric.

    Raises:
        SparsemocapError: wrong shape, frame count or topology, or
            non-finite rotations.
    """
    skeleton = truth.skeleton
    if isinstance(reconstructed_rotations, Motion):
        if not reconstructed_rotations.skeleton.same_topology(skeleton):
            raise SparsemocapError(
                f"reconstruction skeleton {reconstructed_rotations.skeleton.name!r} "
                f"does not have the topology of {skeleton.name!r}"
            )
        reconstructed_rotations = reconstructed_rotations.rotations
    rec = check_rotations(reconstructed_rotations, skeleton, "reconstructed rotations")
    true = check_rotations(truth.rotations, skeleton, "true rotations")
    if rec.shape[0] != true.shape[0]:
        raise SparsemocapError(
            f"reconstruction has {rec.shape[0]} frames, the truth {truth.name!r} {true.shape[0]} "
            f"(at {truth.fps:g} fps); resample the truth to the reconstruction's rate first"
        )
    if rec.shape[0] == 0:
        raise SparsemocapError(f"take {truth.name!r} has no frames to evaluate")
    nodes = evaluated_nodes(skeleton)
    reduced = reduced_nodes(skeleton)
    in_reduced = np.isin(nodes, reduced)
    pos_true, ori_true = _heading_frame_pose(skeleton, true)
    pos_rec, ori_rec = _heading_frame_pose(skeleton, rec)
    p_true, p_rec = pos_true[:, nodes], pos_rec[:, nodes]
    dist = joint_distances(p_rec, p_true)  # metres
    per_frame = np.sqrt(np.mean(dist**2, axis=1)) * 100.0
    per_frame_reduced = np.sqrt(np.mean(dist[:, in_reduced] ** 2, axis=1)) * 100.0

    local_nodes = rotating_nodes(skeleton)
    local_angle = np.degrees(geodesic_angle(rec[:, local_nodes], true[:, local_nodes]))
    global_nodes = rotating_nodes(skeleton, include_root=True)
    global_angle = np.degrees(geodesic_angle(ori_rec[:, global_nodes], ori_true[:, global_nodes]))

    return TakeMetrics(
        name=truth.name if name is None else name,
        fps=float(truth.fps),
        n_frames=int(rec.shape[0]),
        joint_nodes=nodes,
        joint_names=tuple(skeleton.names[j] for j in nodes),
        reduced_nodes=reduced,
        per_frame_rms_cm=per_frame,
        per_frame_rms_reduced_cm=per_frame_reduced,
        per_joint_cm=dist.mean(axis=0) * 100.0,
        angle_nodes=local_nodes,
        per_joint_angle_deg=local_angle.mean(axis=0),
        global_angle_nodes=global_nodes,
        per_joint_global_angle_deg=global_angle.mean(axis=0),
        jitter_reconstructed=jitter(p_rec, truth.fps),
        jitter_truth=jitter(p_true, truth.fps),
    )


# --------------------------------------------------------------------------- many takes


@dataclass(eq=False)
class Summary:
    """Metrics over a set of takes, each frame weighted equally.

    ``rms_cm`` is the mean of the per-frame RMS error over *all* frames of
    all takes (so long takes weigh more), likewise the other means; jitter is
    weighted by each take's number of third differences (``T − 3``).
    """

    n_takes: int
    n_frames: int
    rms_cm: float
    rms_reduced_cm: float
    angle_error_deg: float
    global_angle_error_deg: float
    jitter_reconstructed: float
    jitter_truth: float
    joint_names: tuple[str, ...]
    per_joint_cm: np.ndarray
    takes: list[TakeMetrics]

    def to_dict(self, per_take: bool = False) -> dict:
        """JSON-serialisable form (without per-take details unless asked)."""
        d = {
            k: getattr(self, k)
            for k in (
                "n_takes",
                "n_frames",
                "rms_cm",
                "rms_reduced_cm",
                "angle_error_deg",
                "global_angle_error_deg",
                "jitter_reconstructed",
                "jitter_truth",
            )
        }
        d["per_joint_cm"] = dict(zip(self.joint_names, self.per_joint_cm.tolist()))
        if per_take:
            d["takes"] = [t.to_dict() for t in self.takes]
        return d


def summarize(takes: Sequence[TakeMetrics]) -> Summary:
    """Frame-weighted means of :class:`TakeMetrics` of several takes.

    Raises:
        SparsemocapError: no takes, or takes evaluated on different joint sets.
    """
    takes = list(takes)
    if not takes:
        raise SparsemocapError("no takes to summarize")
    names = takes[0].joint_names
    if any(t.joint_names != names for t in takes):
        raise SparsemocapError("takes were evaluated on different joint sets (skeletons)")
    frames = np.array([t.n_frames for t in takes], dtype=np.float64)
    w = frames / frames.sum()

    def mean(values: Sequence[float]) -> float:
        return float(np.dot(w, values))

    def mean_jitter(attr: str) -> float:
        weights = np.array([max(t.n_frames - 3, 0) for t in takes], dtype=np.float64)
        vals = np.array([getattr(t, attr) for t in takes])
        ok = weights > 0
        return float(np.dot(weights[ok], vals[ok]) / weights[ok].sum()) if ok.any() else float("nan")

    return Summary(
        n_takes=len(takes),
        n_frames=int(frames.sum()),
        rms_cm=mean([t.rms_cm for t in takes]),
        rms_reduced_cm=mean([t.rms_reduced_cm for t in takes]),
        angle_error_deg=mean([t.angle_error_deg for t in takes]),
        global_angle_error_deg=mean([t.global_angle_error_deg for t in takes]),
        jitter_reconstructed=mean_jitter("jitter_reconstructed"),
        jitter_truth=mean_jitter("jitter_truth"),
        joint_names=names,
        per_joint_cm=np.sum([wi * t.per_joint_cm for wi, t in zip(w, takes)], axis=0),
        takes=takes,
    )
