"""Baselines that every reconstruction method is compared with.

Each returns reconstructed local rotations ``[T, J, 4]`` (x-first) so that it
goes through the same :func:`~sparsemocap.evaluation.metrics.evaluate_take`
as a real method:

* :func:`mean_pose` — the database's mean pose, every frame.
* :func:`nearest_neighbour` — per frame, the database pose whose sensor
  features are nearest (single-frame k = 1 search, no temporal model).
* :func:`oracle_floor` — per frame, the database pose nearest to the *truth*
  under the main metric itself.  It needs the answer, so it is no method;
  it is the floor below which no method that outputs one database pose per
  frame can go, and it separates the method's error from the database's.

``mask`` arguments (boolean ``[N]``) restrict the database rows that may be
used, so that one database of every take serves all folds of a protocol
(:func:`~sparsemocap.evaluation.protocols.database_mask`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from .. import _core
from ..database import MotionDatabase
from ..errors import SparsemocapError
from ..forward_kinematics import forward_kinematics, heading_rotation
from ..rotations import chordal_mean
from ..sites import hip_nodes
from ..skeleton import Motion, Skeleton
from ..virtual_sensors import SensorSignals
from .metrics import (
    Summary,
    check_rotations,
    evaluate_take,
    heading_frame_positions,
    joint_set_nodes,
    summarize,
)
from .protocols import TakeLike, check_held_out, prepare_test_take

__all__ = [
    "chordal_mean",
    "mean_pose",
    "nearest_neighbour",
    "RetargetedPoses",
    "oracle_floor",
    "BASELINES",
    "run_baselines",
]

#: Database frames processed at once by forward kinematics and distances.
DEFAULT_CHUNK = 8192


def _rows(db: MotionDatabase, mask: np.ndarray | None) -> np.ndarray:
    """Database row indices allowed by ``mask`` (all rows when None)."""
    if mask is None:
        return np.arange(db.n_frames)
    rows = np.flatnonzero(_rows_mask(db, mask))
    if rows.size == 0:
        raise SparsemocapError(f"{db.path}: the mask leaves no database frame")
    return rows


def _rows_mask(db: MotionDatabase, mask: np.ndarray) -> np.ndarray:
    """``mask`` checked to be boolean ``[N]``."""
    mask = np.asarray(mask)
    if mask.dtype != bool or mask.shape != (db.n_frames,):
        raise SparsemocapError(
            f"mask must be a boolean array of the database's {db.n_frames} rows, "
            f"got {mask.dtype} {list(mask.shape)}"
        )
    return mask


def _db_rotations(db: MotionDatabase, rows: np.ndarray) -> np.ndarray:
    """float64 unit quaternions of database ``rows`` (stored as float32)."""
    return check_rotations(db.rotations[rows], db.skeleton, f"{db.path}: rotations")


# --------------------------------------------------------------------------- mean pose


def _heading_free_root(skeleton: Skeleton, rotations: np.ndarray) -> np.ndarray:
    """Root rotations with the heading (from the hips) removed, ``[T, 4]``."""
    pose = forward_kinematics(skeleton, rotations)
    left, right = hip_nodes(skeleton)
    heading = heading_rotation(pose.positions[:, left], pose.positions[:, right])
    return (heading.inv() * Rotation.from_quat(rotations[:, 0])).as_quat()


def mean_pose(
    db: MotionDatabase, n_frames: int = 1, mask: np.ndarray | None = None, chunk: int = DEFAULT_CHUNK
) -> np.ndarray:
    """The database's mean pose, repeated ``n_frames`` times: ``[n_frames, J, 4]``.

    Per node, the :func:`chordal_mean` of its local rotations over the
    database rows; for the root, of its rotation with the heading removed
    (``H⁻¹ · R_root``), since the heading of the database frames is
    arbitrary and the metrics remove it anyway.  End nodes stay identity.

    Args:
        db: the database.
        n_frames: how many frames to return (the length of the test take).
        mask: database rows to average over (all when None).
        chunk: rows processed at once.
    """
    if isinstance(n_frames, bool) or not isinstance(n_frames, (int, np.integer)) or n_frames < 1:
        raise SparsemocapError(f"n_frames must be a positive integer, got {n_frames!r}")
    rows = _rows(db, mask)
    skeleton = db.skeleton
    scatter = np.zeros((skeleton.n_nodes, 4, 4))
    for start in range(0, rows.size, chunk):
        rot = _db_rotations(db, rows[start : start + chunk])
        rot[:, 0] = _heading_free_root(skeleton, rot)
        scatter += np.einsum("tji,tjk->jik", rot, rot)
    pose = np.zeros((skeleton.n_nodes, 4))
    pose[:, 3] = 1.0
    for j in range(skeleton.n_nodes):
        if not skeleton.is_end[j]:
            _, vectors = np.linalg.eigh(scatter[j])
            q = vectors[:, -1]
            pose[j] = q if q[3] >= 0 else -q
    return np.repeat(pose[None], int(n_frames), axis=0)


# --------------------------------------------------------------------------- nearest neighbour


def _signal_features(
    db: MotionDatabase, signals: SensorSignals | np.ndarray, sensors: Sequence[str] | None
) -> tuple[np.ndarray, list[str]]:
    if isinstance(signals, SensorSignals):
        if signals.kind != "specific_force":
            raise SparsemocapError(
                f"the database's features are specific force; these signals are {signals.kind!r}"
            )
        if abs(signals.fps - db.fps) > 1e-6 * db.fps:
            raise SparsemocapError(
                f"signals are at {signals.fps:g} Hz, the database at {db.fps:g} Hz; "
                f"simulate or resample them at the database rate"
            )
        sensors = list(signals.sites if sensors is None else sensors)
        values = signals.select(sensors).values
    else:
        if sensors is None:
            raise SparsemocapError("give the sensor names of a raw signal array")
        sensors = list(sensors)
        values = np.asarray(signals, dtype=np.float64)
        if values.ndim == 2:
            values = values.reshape(values.shape[0], -1, 3)
        if values.ndim != 3 or values.shape[1:] != (len(sensors), 3):
            raise SparsemocapError(
                f"signals must be [T, {len(sensors)}, 3] or [T, {3 * len(sensors)}], "
                f"got {list(np.shape(signals))}"
            )
    feats = values.reshape(values.shape[0], -1)
    if not np.all(np.isfinite(feats)):
        raise SparsemocapError(
            "sensor signals contain NaN or infinite samples (missing data); "
            "fill or drop them before the nearest-neighbour baseline"
        )
    return np.ascontiguousarray(feats, dtype=np.float32), sensors


def nearest_neighbour(
    db: MotionDatabase,
    sensor_signals: SensorSignals | np.ndarray,
    sensors: Sequence[str] | None = None,
    weights: Sequence[float] | np.ndarray | None = None,
    mask: np.ndarray | None = None,
    threads: int = 1,
    return_index: bool = False,
):
    """Single-frame nearest neighbour: per frame the database pose whose
    sensor features are closest (``k = 1``, weighted Euclidean, exact
    :class:`sparsemocap._core.KdTree`; ties go to the lowest row).

    Args:
        db: the database.
        sensor_signals: :class:`~sparsemocap.virtual_sensors.SensorSignals`
            (specific force at the database rate), or an array
            ``[T, S, 3]`` / ``[T, 3S]`` in the order of ``sensors``.
        sensors: site names used as features (default: all of the signals').
        weights: one weight per sensor (or per feature), as the k-d tree takes.
        mask: database rows that may be returned.
        threads: query threads (0 = all cores).
        return_index: also return the database rows and feature distances.

    Returns:
        ``rotations [T, J, 4]``, or ``(rotations, rows [T], distances [T])``.
    """
    feats, sensors = _signal_features(db, sensor_signals, sensors)
    rows = _rows(db, mask)
    data = db.features(sensors)
    if rows.size != db.n_frames:
        data = np.ascontiguousarray(data[rows])
    tree = _core.KdTree(data, None if weights is None else np.asarray(weights, dtype=np.float32))
    idx, dist = tree.query(feats, 1, threads=threads)
    found = rows[idx[:, 0]]
    rotations = _db_rotations(db, found)
    if return_index:
        return rotations, found, dist[:, 0].astype(np.float64)
    return rotations


# --------------------------------------------------------------------------- oracle floor


class RetargetedPoses:
    """Database poses retargeted onto one test skeleton, for the oracle.

    Every allowed database frame's rotations (root included) are applied to
    ``skeleton`` and the evaluated points (joint set ``joint_set``) are
    expressed relative to the root in the heading frame, exactly as
    :func:`~sparsemocap.evaluation.metrics.evaluate_take` does, and kept as
    flattened float64 vectors ``[N, 3E]`` (``24·E`` bytes per frame: 720 B on
    HDM05).  Build one per test performer and :meth:`query` every take.
    """

    def __init__(
        self,
        db: MotionDatabase,
        skeleton: Skeleton,
        joint_set: str = "all",
        mask: np.ndarray | None = None,
        chunk: int = DEFAULT_CHUNK,
    ) -> None:
        if not db.skeleton.same_topology(skeleton):
            raise SparsemocapError(
                f"{db.path}: database skeleton {db.skeleton.name!r} does not have "
                f"the joints of the test skeleton {skeleton.name!r}"
            )
        self.db = db
        self.skeleton = skeleton
        self.joint_set = joint_set
        self.nodes = joint_set_nodes(skeleton, joint_set)
        self.rows = _rows(db, mask)
        self.chunk = int(chunk)
        n = self.rows.size
        self.vectors = np.empty((n, 3 * self.nodes.size))
        for start in range(0, n, self.chunk):
            rot = _db_rotations(self.db, self.rows[start : start + self.chunk])
            self.vectors[start : start + len(rot)] = heading_frame_positions(
                skeleton, rot, self.nodes
            ).reshape(len(rot), -1)
        self.norms = np.einsum("nd,nd->n", self.vectors, self.vectors)

    def query(
        self, truth: Motion | np.ndarray, mask: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Per test frame the allowed database row with the smallest RMS
        distance to the truth, and that distance in cm.

        Rows are those these poses were built from, further restricted by
        ``mask`` (boolean over all database rows) when given, so that poses
        of a whole database serve every leave-one-take-out fold.

        The search is exact: RMS over the ``E`` points is ``‖a − b‖ / √E``
        of the flattened vectors, so the minimum RMS is the Euclidean nearest
        neighbour; ``‖a − b‖² = |a|² + |b|² − 2 a·b`` is evaluated in float64
        blocks (rounding ≲ 1e-15 m²) and the reported distance is recomputed
        directly for the chosen row.  Ties go to the lowest row.

        Args:
            truth: a take on ``self.skeleton`` (its rotations), or its
                heading-frame positions ``[T, E, 3]`` of ``self.nodes``.

        Returns:
            ``(rows [T], rms_cm [T])``.
        """
        if isinstance(truth, Motion):
            if not truth.skeleton.same_topology(self.skeleton):
                raise SparsemocapError(f"take {truth.name!r} is not on the skeleton of these poses")
            target = heading_frame_positions(self.skeleton, truth.rotations, self.nodes)
        else:
            target = np.asarray(truth, dtype=np.float64)
            if target.ndim != 3 or target.shape[1:] != (self.nodes.size, 3):
                raise SparsemocapError(
                    f"positions must be [T, {self.nodes.size}, 3], got {list(target.shape)}"
                )
        allowed = None
        if mask is not None:
            allowed = np.asarray(_rows_mask(self.db, mask))[self.rows]
            if not allowed.any():
                raise SparsemocapError(f"{self.db.path}: the mask leaves none of these poses' frames")
            if allowed.all():
                allowed = None
        t = target.shape[0]
        a = target.reshape(t, -1)
        a_norm = np.einsum("td,td->t", a, a)
        best = np.full(t, np.inf)
        best_row = np.zeros(t, dtype=np.int64)
        block_t = max(1, (1 << 23) // self.chunk)  # ≤ 64 MB of distances per block
        for t0 in range(0, t, block_t):
            at, an = a[t0 : t0 + block_t], a_norm[t0 : t0 + block_t]
            for start in range(0, self.rows.size, self.chunk):
                b = self.vectors[start : start + self.chunk]
                d2 = an[:, None] + self.norms[None, start : start + self.chunk] - 2.0 * (at @ b.T)
                if allowed is not None:
                    d2[:, ~allowed[start : start + self.chunk]] = np.inf
                k = np.argmin(d2, axis=1)  # first minimum: lowest row
                val = d2[np.arange(len(k)), k]
                better = val < best[t0 : t0 + block_t]
                best[t0 : t0 + block_t][better] = val[better]
                best_row[t0 : t0 + block_t][better] = start + k[better]
        diff = self.vectors[best_row] - a
        rms_cm = np.sqrt(np.einsum("td,td->t", diff, diff) / self.nodes.size) * 100.0
        return self.rows[best_row], rms_cm


def oracle_floor(
    db: MotionDatabase,
    truth: Motion,
    joint_set: str = "all",
    mask: np.ndarray | None = None,
    poses: RetargetedPoses | None = None,
    allow_overlap: bool = False,
    return_index: bool = False,
):
    """The oracle floor: per frame the database pose closest to the truth
    under the main metric itself.

    Every allowed database frame's rotations are retargeted onto the truth's
    skeleton, their evaluated points taken relative to the root in the
    heading frame, and per test frame the database frame with the smallest
    RMS distance is chosen (exact search, :meth:`RetargetedPoses.query`).
    Its rotations evaluated with
    :func:`~sparsemocap.evaluation.metrics.evaluate_take` give that same
    minimum; no method that outputs one database pose per frame can do better.

    Args:
        db: the database.
        truth: the held-out take (at the database rate).
        joint_set: ``"all"`` (the main metric) or ``"reduced"``.
        mask: database rows that may be used.
        poses: precomputed :class:`RetargetedPoses` of ``db`` for
            ``truth.skeleton`` (else built here); they may hold more rows
            than ``mask`` allows (e.g. the whole database), ``mask`` then
            restricts the search.
        allow_overlap: permit a database holding the test performer (the
            take itself is always refused), see
            :func:`~sparsemocap.evaluation.protocols.check_held_out`.
        return_index: also return the rows and per-frame RMS (cm).

    Returns:
        ``rotations [T, J, 4]``, or ``(rotations, rows [T], rms_cm [T])``.
    """
    check_held_out(db, truth, mask=mask, allow_overlap=allow_overlap)
    if poses is None:
        poses = RetargetedPoses(db, truth.skeleton, joint_set, mask)
    else:
        same_skeleton = poses.skeleton is truth.skeleton or (
            poses.skeleton.same_topology(truth.skeleton)
            and np.array_equal(poses.skeleton.offsets, truth.skeleton.offsets)
        )
        if poses.db is not db or poses.joint_set != joint_set or not same_skeleton:
            raise SparsemocapError(
                "the precomputed poses are for another database, joint set or skeleton than this call"
            )
    rows, rms_cm = poses.query(truth, mask)
    rotations = _db_rotations(db, rows)
    if return_index:
        return rotations, rows, rms_cm
    return rotations


# --------------------------------------------------------------------------- runner

#: Baseline names understood by :func:`run_baselines`.
BASELINES = ("oracle", "nearest_neighbour", "mean_pose")


def run_baselines(
    db: MotionDatabase,
    takes: Sequence[TakeLike],
    sensors: Sequence[str],
    weights: Sequence[float] | None = None,
    mask: np.ndarray | None = None,
    allow_overlap: bool = False,
    baselines: Sequence[str] = BASELINES,
    threads: int = 1,
    poses_cache: dict | None = None,
) -> dict[str, Summary]:
    """Evaluate the baselines on held-out takes against one database.

    Args:
        db: the fold's database (or one of every take, with ``mask``).
        takes: the test takes (files, or motions at any rate).
        sensors: the sensor sites used as input (nearest neighbour).
        weights: per-sensor feature weights (nearest neighbour).
        mask: database rows of the fold.
        allow_overlap: leave-one-take-out (the performer may be in the database).
        baselines: which of :data:`BASELINES` to run.
        threads: k-d tree query threads.
        poses_cache: a dict kept by the caller across calls with the same
            ``db`` (e.g. the folds of leave-one-take-out on one database):
            the oracle's :class:`~sparsemocap.evaluation.baselines.RetargetedPoses`
            of the *whole* database per test skeleton are stored in it and
            ``mask`` restricts their search.  Without it, poses of the masked
            rows are built for this call only.

    Returns:
        ``{baseline: Summary}`` (frame-weighted over the takes).
    """
    unknown = [b for b in baselines if b not in BASELINES]
    if unknown:
        raise SparsemocapError(f"unknown baseline(s) {unknown}; known: {', '.join(BASELINES)}")
    check_held_out(db, [t for t in takes], mask=mask, allow_overlap=allow_overlap)
    results: dict[str, list] = {b: [] for b in baselines}
    poses: dict = {} if poses_cache is None else poses_cache
    poses_mask = mask if poses_cache is None else None
    mean = mean_pose(db, 1, mask=mask)[0] if "mean_pose" in baselines else None
    for take in takes:
        truth, signals = prepare_test_take(take, db, sensors)
        if "oracle" in baselines:
            key = (id(db), truth.skeleton.names, truth.skeleton.offsets.tobytes())  # poses keep db alive
            if key not in poses:
                poses[key] = RetargetedPoses(db, truth.skeleton, "all", poses_mask)
            rot = oracle_floor(db, truth, mask=mask, poses=poses[key], allow_overlap=allow_overlap)
            results["oracle"].append(evaluate_take(truth, rot))
        if "nearest_neighbour" in baselines:
            rot = nearest_neighbour(db, signals, sensors, weights, mask=mask, threads=threads)
            results["nearest_neighbour"].append(evaluate_take(truth, rot))
        if "mean_pose" in baselines:
            rot = np.repeat(mean[None], truth.n_frames, axis=0)
            results["mean_pose"].append(evaluate_take(truth, rot))
    return {b: summarize(v) for b, v in results.items()}
