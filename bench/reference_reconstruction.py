"""REFERENCE IMPLEMENTATION (frozen copy of python/sparsemocap/reconstruction.py
before the pipeline moved to C++, issue 9): the per-frame pipeline in Python
over _core.KdTree / NeighbourhoodGraph / PoseSolver.  Kept as the reference
that tests/python/test_reconstructor_parity.py and bench/bench_online.py
compare the C++ ``sparsemocap::Reconstructor`` with.  Do not change its
behaviour.

Online full-body reconstruction from sparse accelerometer readings.

One sensor frame in, one pose out (DESIGN.md 1.4):

1. k-nearest-neighbour search of the reading in the database features
   (:class:`sparsemocap._core.KdTree`, weighted Euclidean);
2. the online lazy neighbourhood graph links the hits to the previous
   column by temporal edges, and — where the database has no transition —
   by acceleration-reconstruction edges
   (:class:`sparsemocap._core.NeighbourhoodGraph`);
3. pose synthesis from the best paths: ``mode="select"`` takes the pose of
   the best path's newest node, or a cost-weighted blend of the best
   ``blend`` paths' poses (quaternions sign-aligned, averaged, normalised);
   ``mode="optimise"`` minimises Tautges' energy over the pose in C++
   (:class:`sparsemocap._core.PoseSolver`): a prior under the local
   distribution of the best paths' poses, a smoothness term and a control
   term matching the sensor readings;
4. optional smoothing (causal for live use, zero-phase offline).

The pose is the database pose *relative to the root in the heading frame*:
accelerations carry no global position or heading.  For display, the root
heading and position are integrated from the chosen frames' root yaw rate
and velocity — an **estimate** that drifts (``Reconstruction.root_is_estimate``).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from sparsemocap import _core
from sparsemocap.database import MotionDatabase
from sparsemocap.errors import ReconstructionError, SensorError
from sparsemocap.resample import resample_vectors
from sparsemocap.skeleton import Motion
from sparsemocap.virtual_sensors import SensorSignals

__all__ = [
    "DEFAULT_SENSORS",
    "MODES",
    "SensorDroppedWarning",
    "FramePose",
    "Reconstruction",
    "Reconstructor",
]

DEFAULT_SENSORS = ("lwrist", "rwrist", "lankle", "rankle")
MODES = ("select", "optimise")
#: candidate poses handed to the pose solver in ``mode="optimise"``
OPTIMISE_CANDIDATES = 32


class SensorDroppedWarning(UserWarning):
    """A sensor delivered no valid sample for too long and left the search."""


@dataclass
class FramePose:
    """The reconstruction of one sensor frame.

    Attributes:
        rotations: ``[J, 4]`` local node rotations (x-first).  The root
            rotation carries the *estimated* heading.
        root_translation: ``[3]`` estimated root position, metres (integrated).
        joint_positions: ``[J, 3]`` node positions relative to the root in
            the heading frame (the database skeleton), metres.
        database_frames: newest database frame of each blended path.
        cost: cost of the best path (mean weighted distance, m/s²).
        path_length: nodes on the best path.
        reconstructed: the best path contains an acceleration-reconstruction edge.
        sensors: sensors used for this frame.
    """

    rotations: np.ndarray
    root_translation: np.ndarray
    joint_positions: np.ndarray
    database_frames: np.ndarray
    cost: float
    path_length: int
    reconstructed: bool
    sensors: tuple[str, ...]


@dataclass
class Reconstruction:
    """A reconstructed recording.

    Attributes:
        motion: the poses on the database skeleton at the database rate;
            root translation and heading are integrated estimates.
        joint_positions: ``[T, J, 3]`` root-relative heading-frame positions.
        database_frames: ``[T]`` database frame of the best path's newest node.
        costs: ``[T]`` best-path cost.
        reconstructed: ``[T]`` whether the best path used a reconstruction edge.
        stats: the graph's counters (the paper's Table 1) and timing.
        sensors: the sensors searched.
        root_is_estimate: always True: see the module docstring.
    """

    motion: Motion
    joint_positions: np.ndarray
    database_frames: np.ndarray
    costs: np.ndarray
    reconstructed: np.ndarray
    stats: dict
    sensors: tuple[str, ...]
    root_is_estimate: bool = True


@dataclass
class _SensorState:
    """Gap bookkeeping of one sensor: last good sample and missing-frame count."""

    last: np.ndarray | None = None
    missing: int = 0
    dropped: bool = False


@dataclass
class _Search:
    """A k-d tree and a graph for one subset of sensors."""

    sensors: tuple[str, ...]
    tree: _core.KdTree
    graph: _core.NeighbourhoodGraph
    solver: _core.PoseSolver | None


class Reconstructor:
    """Online reconstruction of full-body poses from sensor frames.

    Defaults were chosen by ``bench/sweep_parameters.py`` on a held-out
    performer (HDM05 bd, every third take, database of bk and dg, 4
    sensors): blending the best 16 paths lowered the mean RMS error from
    20.2 to 18.8 cm, ``max_step`` 2 was best among 1/2/4/8 (19.3/18.7/18.8/
    19.1 cm), smoothing gain 0.4 among 0.2–1.0, and k = 256, w = 8 among
    k ∈ {32, 128, 256, 1024}, w ∈ {4, 8, 16, 32} (differences ≤ 0.5 cm).

    Args:
        database: a :class:`MotionDatabase` or the path of one.
        sensors: the sensors of the stream, in the order of a frame's rows.
        weights: k-NN weight per sensor (default 1 each).
        k: nearest neighbours per frame.
        window: columns ``w`` of the neighbourhood graph.
        min_path: minimum path length ``M`` in ``[3, w]`` (default ``w``).
        max_step: largest database step ``j − i`` of a temporal edge (tempo
            variation tolerated).
        n_paths: best paths reported by the graph per frame.
        blend: number of best paths whose poses are blended (1 = the best
            path's pose, the paper's rule).
        mode: pose synthesis, one of :data:`MODES`.
        reconstruct_accelerations: False gives the Tautges 2011 baseline
            (temporal edges only).
        threshold: a reconstruction edge is accepted when its distance is
            below this (m/s², the k-NN metric).
        smoothing: ``"causal"`` (live; lag ``(1 − alpha)/alpha`` frames),
            ``"none"``; :meth:`run` also takes ``"zero-phase"`` (offline).
        smoothing_alpha: filter gain in ``(0, 1]``; 1 means no smoothing.
        max_gap: frames a sensor may miss (NaN) before it is dropped from
            the search; within the gap its last good sample is held.
    """

    def __init__(
        self,
        database: MotionDatabase | str | Path,
        sensors: Sequence[str] = DEFAULT_SENSORS,
        weights: Sequence[float] | None = None,
        k: int = 256,
        window: int = 8,
        min_path: int | None = None,
        max_step: int = 2,
        n_paths: int = 16,
        blend: int = 16,
        mode: str = "select",
        reconstruct_accelerations: bool = True,
        threshold: float = math.inf,
        smoothing: str = "causal",
        smoothing_alpha: float = 0.4,
        max_gap: int = 5,
    ) -> None:
        self.db = database if isinstance(database, MotionDatabase) else MotionDatabase.open(database)
        if mode not in MODES:
            raise ReconstructionError(f"mode {mode!r} is not one of {list(MODES)}")
        if smoothing not in ("causal", "none"):
            raise ReconstructionError(f"live smoothing {smoothing!r} is not 'causal' or 'none'")
        if not 0.0 < smoothing_alpha <= 1.0:
            raise ReconstructionError(f"smoothing_alpha must be in (0, 1], got {smoothing_alpha}")
        if not 1 <= blend <= n_paths:
            raise ReconstructionError(f"blend must be in [1, n_paths={n_paths}], got {blend}")
        if mode == "optimise":
            # the solver's prior is the distribution of many candidates
            n_paths = max(n_paths, OPTIMISE_CANDIDATES)
            blend = max(blend, OPTIMISE_CANDIDATES)
        if k < 1 or k > self.db.n_frames:
            raise ReconstructionError(f"k must be in [1, {self.db.n_frames}] (database frames), got {k}")
        self.sensors = tuple(sensors)
        if not self.sensors or len(set(self.sensors)) != len(self.sensors):
            raise ReconstructionError(f"sensors must be distinct and non-empty, got {list(sensors)}")
        self._site_index = dict(zip(self.sensors, self.db.site_indices(self.sensors)))
        w = np.ones(len(self.sensors)) if weights is None else np.asarray(weights, dtype=float)
        if w.shape != (len(self.sensors),) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ReconstructionError(f"weights must be {len(self.sensors)} finite values >= 0")
        self._weights = dict(zip(self.sensors, w.tolist()))
        self.k, self.blend, self.mode, self.max_gap = k, blend, mode, max_gap
        self._graph_args = dict(
            window=window,
            min_path=min_path,
            max_step=max_step,
            n_paths=n_paths,
            accel_edges=reconstruct_accelerations,  # the binding keyword was `reconstruct`
            threshold=threshold,
        )
        self.smoothing, self.smoothing_alpha = smoothing, smoothing_alpha
        self._pelvis_mount_inv = self._pelvis_mount()
        # plain ndarray views: indexing a np.memmap per frame is slow
        self._arrays = {
            name: np.asarray(self.db.array(name))
            for name in (
                "rotations",
                "site_orientations",
                "joint_positions",
                "root_velocity",
                "root_yaw_rate",
                "root_height",
                "free_accelerations",
            )
        }
        self._searches: dict[tuple[str, ...], _Search] = {}
        self._totals: dict[str, float] = {}
        self.reset()

    # -- set-up --------------------------------------------------------------
    def _pelvis_mount(self) -> Rotation:
        """Inverse mount of the root site: turns its stored orientation into the
        root's own rotation in the heading frame."""
        root_name = self.db.skeleton.names[0]
        for site in self.db.sites:
            if site.joint == root_name and not np.any(site.offset):
                self._root_site = self.db.site_names.index(site.name)
                return Rotation.from_quat(np.array(site.mount)).inv().as_quat()
        raise ReconstructionError(
            f"{self.db.path}: no sensor site on the root node {root_name!r}; "
            "cannot express the root rotation in the heading frame"
        )

    def _search(self, sensors: tuple[str, ...]) -> _Search:
        """The tree and graph of a sensor subset (built once, then cached)."""
        found = self._searches.get(sensors)
        if found is None:
            features = self.db.features(list(sensors))
            weights = np.array([self._weights[s] for s in sensors], dtype=np.float32)
            tree = _core.KdTree(features, weights)
            db = self.db
            graph = _core.NeighbourhoodGraph(
                db.clip_index,
                db.site_positions,
                db.site_orientations,
                db.root_velocity,
                db.root_height,
                db.root_yaw_rate,
                db.fps,
                [self._site_index[s] for s in sensors],
                weights.tolist(),
                **self._graph_args,
            )
            solver = self._make_solver(sensors) if self.mode == "optimise" else None
            found = self._searches[sensors] = _Search(sensors, tree, graph, solver)
        return found

    def _make_solver(self, sensors: tuple[str, ...]) -> _core.PoseSolver:
        """The pose solver of a sensor subset, with its measured default weights."""
        skel = self.db.skeleton
        sites = [self.db.sites[i] for i in self.db.site_indices(sensors)]
        return _core.PoseSolver(
            skel.parents,
            skel.offsets,
            [skel.index(s.joint) for s in sites],
            np.array([s.offset for s in sites]),
            np.array([s.mount for s in sites]),
            [self._weights[s] for s in sensors],
            self.db.fps,
        )

    def reset(self) -> None:
        """Forget the stream: empty windows, filters, gap state and counters."""
        for search in self._searches.values():
            search.graph.reset()
            if search.solver is not None:
                search.solver.reset()
        self._state = {s: _SensorState() for s in self.sensors}
        self._active: tuple[str, ...] = self.sensors
        self._filter = CausalRotationFilter(self.smoothing_alpha) if self.smoothing == "causal" else None
        self._yaw = 0.0
        self._root = None
        self._last_pose: FramePose | None = None
        self._totals = {"frames": 0, "search_s": 0.0, "graph_s": 0.0, "pose_s": 0.0}
        self._graph_stats: dict[str, float] = {}

    # -- per frame -------------------------------------------------------------
    def push(self, frame: np.ndarray) -> FramePose:
        """Reconstruct one sensor frame.

        Args:
            frame: ``[S, 3]`` (or ``[3·S]``) readings in the order of
                ``sensors``, m/s²; NaN marks a missing sample.

        Returns:
            The pose of this frame.
        """
        values = np.asarray(frame, dtype=np.float64).reshape(len(self.sensors), 3)
        active = self._update_gaps(values)
        if not active:
            if self._last_pose is None:
                raise SensorError("no sensor has delivered a valid sample yet")
            return self._last_pose
        if active != self._active:
            self._switch(active)
        search = self._search(active)
        query = np.concatenate([self._state[s].last for s in active]).astype(np.float32)

        t0 = time.perf_counter()
        indices, distances = search.tree.query(query, self.k)
        t1 = time.perf_counter()
        paths = search.graph.push(indices, distances, query)
        t2 = time.perf_counter()
        pose = self._synthesise(paths, active, search)
        t3 = time.perf_counter()
        self._totals["frames"] += 1
        self._totals["search_s"] += t1 - t0
        self._totals["graph_s"] += t2 - t1
        self._totals["pose_s"] += t3 - t2
        self._last_pose = pose
        return pose

    def _update_gaps(self, values: np.ndarray) -> tuple[str, ...]:
        """Hold short gaps, drop sensors missing longer than ``max_gap`` frames."""
        for s, row in zip(self.sensors, values):
            st = self._state[s]
            if np.all(np.isfinite(row)):
                st.last, st.missing, st.dropped = row, 0, False
                continue
            st.missing += 1
            if st.last is None or (st.missing > self.max_gap and not st.dropped):
                if not st.dropped and st.last is not None:
                    warnings.warn(
                        f"sensor {s!r} missing for {st.missing} frames: dropped from the "
                        "search until it delivers again",
                        SensorDroppedWarning,
                        stacklevel=3,
                    )
                st.dropped = True
        return tuple(
            s for s in self.sensors if self._state[s].last is not None and not self._state[s].dropped
        )

    def _switch(self, active: tuple[str, ...]) -> None:
        """Start a fresh window on another sensor subset (paths do not carry over)."""
        self._accumulate_stats()
        search = self._search(active)
        search.graph.reset()
        if search.solver is not None:
            search.solver.reset()
        self._active = active

    def _synthesise(self, paths: list, active: tuple[str, ...], search: _Search) -> FramePose:
        if not paths:
            raise ReconstructionError("the neighbourhood graph returned no path")
        chosen = paths[: self.blend]
        frames = np.array([p.nodes[-1] for p in chosen], dtype=np.int64)
        costs = np.array([p.cost for p in chosen])
        weights = 1.0 / (costs + 1e-6)
        weights /= weights.sum()
        a = self._arrays
        rotations = a["rotations"][frames].astype(np.float64)  # [P, J, 4]
        # the root's own rotation in the heading frame (heading removed)
        rotations[:, 0] = quat_multiply(
            a["site_orientations"][frames, self._root_site], self._pelvis_mount_inv
        )
        velocity = weights @ a["root_velocity"][frames]
        yaw_rate = float(weights @ a["root_yaw_rate"][frames])
        height = float(weights @ a["root_height"][frames])
        if search.solver is None:
            local = _blend_quaternions(rotations, weights)
            positions = np.einsum("p,pjk->jk", weights, a["joint_positions"][frames])
        else:
            local, positions = self._optimise(
                search, active, rotations, frames, weights, velocity, yaw_rate, height
            )
        if self._filter is not None:
            local = self._filter(local)
        local = local.copy()
        local[0], root_pos = self._integrate_root(local[0], velocity, yaw_rate, height)
        best = paths[0]
        return FramePose(
            local,
            root_pos,
            positions,
            frames,
            float(best.cost),
            int(best.length),
            bool(best.n_reconstructed > 0),
            active,
        )

    def _optimise(
        self,
        search: _Search,
        active: tuple[str, ...],
        rotations: np.ndarray,
        frames: np.ndarray,
        weights: np.ndarray,
        velocity: np.ndarray,
        yaw_rate: float,
        height: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The solver's pose and its root-relative heading-frame positions."""
        free = self._arrays["free_accelerations"][frames]  # [P, 7, 3]
        root_acc = weights @ free[:, self._root_site]
        site_acc = np.einsum("p,psc->sc", weights, free[:, [self._site_index[s] for s in active]])
        measured = np.stack([self._state[s].last for s in active])
        pose, _info = search.solver.solve(
            rotations, weights, None, velocity, yaw_rate, height, measured, root_acc, site_acc
        )
        positions = search.solver.forward_kinematics(pose)["positions"]
        return pose, positions

    def _integrate_root(
        self, root_heading_frame: np.ndarray, velocity: np.ndarray, yaw_rate: float, height: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Dead-reckon the root: heading from yaw rates, position from velocities."""
        if self._root is None:
            self._root = np.array([0.0, height, 0.0])
        else:
            dt = 1.0 / self.db.fps
            self._yaw += yaw_rate * dt
            self._root = self._root + _yaw_apply(self._yaw, velocity) * dt
            self._root[1] = height
        return quat_multiply(_yaw_quat(self._yaw), root_heading_frame), self._root.copy()

    # -- whole recordings --------------------------------------------------------
    def run(
        self,
        recording: SensorSignals,
        smoothing: str | None = None,
        on_frame: Callable[[int, FramePose, np.ndarray], None] | None = None,
    ) -> Reconstruction:
        """Reconstruct a whole recording (resampled to the database rate if needed).

        Args:
            recording: signals with at least the reconstructor's sensors.
            smoothing: ``None`` keeps the live setting; ``"zero-phase"``
                smooths the whole sequence forwards and backwards afterwards
                (no lag; offline only); ``"none"`` or ``"causal"``.
            on_frame: called as ``on_frame(t, pose, reading [S, 3])`` after
                each frame (e.g. a live view).
        """
        signals = self._prepare(recording)
        live_filter = self._filter
        if smoothing == "zero-phase" or smoothing == "none":
            self._filter = None
        elif smoothing == "causal":
            self._filter = CausalRotationFilter(self.smoothing_alpha)
        elif smoothing is not None:
            raise ReconstructionError(f"smoothing {smoothing!r} is not one of 'causal', 'zero-phase', 'none'")
        try:
            poses = []
            for t, frame in enumerate(signals):
                poses.append(self.push(frame))
                if on_frame is not None:
                    on_frame(t, poses[-1], frame)
        finally:
            self._filter = live_filter
        rotations = np.stack([p.rotations for p in poses])
        if smoothing == "zero-phase":
            rotations = zero_phase_smooth(rotations, self.smoothing_alpha)
        motion = Motion(
            self.db.skeleton,
            self.db.fps,
            np.stack([p.root_translation for p in poses]),
            rotations,
            name=Path(recording.source).stem if recording.source else "reconstruction",
            source=recording.source,
        )
        return Reconstruction(
            motion=motion,
            joint_positions=np.stack([p.joint_positions for p in poses]),
            database_frames=np.array([p.database_frames[0] for p in poses]),
            costs=np.array([p.cost for p in poses]),
            reconstructed=np.array([p.reconstructed for p in poses]),
            stats=self.stats,
            sensors=self._active,
        )

    def _prepare(self, recording: SensorSignals) -> np.ndarray:
        """``[T, S, 3]`` readings of our sensors at the database rate."""
        if recording.kind != "specific_force":
            raise SensorError(
                f"recording {recording.source or ''} holds {recording.kind!r} signals; "
                "the database is searched with specific force (sensor frame, gravity "
                "included)"
            )
        missing = [s for s in self.sensors if s not in recording.sites]
        if missing:
            raise SensorError(
                f"recording {recording.source or ''} lacks sensor(s) {missing}; it has "
                f"{list(recording.sites)}"
            )
        values = recording.select(self.sensors).values
        if abs(recording.fps - self.db.fps) > 1e-6 * self.db.fps:
            warnings.warn(
                f"recording at {recording.fps:g} Hz resampled to the database rate {self.db.fps:g} Hz",
                stacklevel=3,
            )
            values = resample_vectors(values, recording.fps, self.db.fps)
        return values

    # -- counters -----------------------------------------------------------------
    def _accumulate_stats(self) -> None:
        graph = self._searches.get(self._active)
        if graph is None:
            return
        for key, value in graph.graph.stats.items():
            if key != "ratio":
                self._graph_stats[key] = self._graph_stats.get(key, 0) + value

    @property
    def stats(self) -> dict:
        """Counters since :meth:`reset`: the graph's (the paper's Table 1:
        ``reconstructed_frames``, ``ratio``, ``reconstructed_paths``) and the
        mean seconds per frame of search, graph and pose synthesis."""
        totals = dict(self._graph_stats)
        current = self._searches.get(self._active)
        if current is not None:
            for key, value in current.graph.stats.items():
                if key != "ratio":
                    totals[key] = totals.get(key, 0) + value
        frames = max(int(self._totals["frames"]), 1)
        totals["ratio"] = totals.get("reconstructed_frames", 0) / frames
        for key in ("search_s", "graph_s", "pose_s"):
            totals[f"{key[:-2]}_seconds_per_frame"] = self._totals[key] / frames
        totals["seconds_per_frame"] = sum(self._totals[k] for k in ("search_s", "graph_s", "pose_s")) / frames
        return totals


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of x-first quaternions (broadcasting); ``a·b`` applies ``b`` first.

    Written out because scipy's Rotation costs ~0.5 ms per construction,
    too much on the per-frame path; tests check it against scipy.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def _yaw_quat(angle: float) -> np.ndarray:
    """x-first quaternion of a rotation by ``angle`` about +Y."""
    return np.array([0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2)])


def _yaw_apply(angle: float, v: np.ndarray) -> np.ndarray:
    """``R_y(angle) · v``."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * v[0] + s * v[2], v[1], -s * v[0] + c * v[2]])


def _blend_quaternions(quats: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted mean of ``[P, J, 4]`` quaternions per joint.

    Signs are aligned to the first (best) path's quaternion (q and −q are the
    same rotation), then the weighted sum is normalised — the chordal mean,
    accurate for the nearby rotations that the best paths hold.
    """
    if quats.shape[0] == 1:
        return quats[0]
    ref = quats[0]
    signs = np.where(np.einsum("pjk,jk->pj", quats, ref) < 0, -1.0, 1.0)
    mean = np.einsum("p,pj,pjk->jk", weights, signs, quats)
    return mean / np.linalg.norm(mean, axis=1, keepdims=True)


# -- the smoothing filters of smoothing.py at the time of the copy ----------------


def _step(previous: np.ndarray, current: np.ndarray, alpha: float) -> np.ndarray:
    signs = np.where(np.sum(previous * current, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    mixed = (1.0 - alpha) * previous + alpha * signs * current
    return mixed / np.linalg.norm(mixed, axis=-1, keepdims=True)


class CausalRotationFilter:
    """Exponential smoothing of ``[J, 4]`` quaternion frames, one call per frame.

    Args:
        alpha: gain in ``(0, 1]``; 1 passes frames through unchanged.
    """

    def __init__(self, alpha: float) -> None:
        if not 0.0 < alpha <= 1.0:
            raise ValueError(f"alpha must be in (0, 1], got {alpha}")
        self.alpha = alpha
        self._state: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the past."""
        self._state = None

    def __call__(self, quats: np.ndarray) -> np.ndarray:
        quats = np.asarray(quats, dtype=np.float64)
        if self._state is None or self._state.shape != quats.shape:
            self._state = quats / np.linalg.norm(quats, axis=-1, keepdims=True)
        else:
            self._state = _step(self._state, quats, self.alpha)
        return self._state.copy()


def zero_phase_smooth(rotations: np.ndarray, alpha: float) -> np.ndarray:
    """Forward–backward exponential smoothing of ``[T, J, 4]`` quaternions."""
    rotations = np.asarray(rotations, dtype=np.float64)
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f"alpha must be in (0, 1], got {alpha}")
    out = rotations / np.linalg.norm(rotations, axis=-1, keepdims=True)
    for t in range(1, len(out)):
        out[t] = _step(out[t - 1], out[t], alpha)
    for t in range(len(out) - 2, -1, -1):
        out[t] = _step(out[t + 1], out[t], alpha)
    return out
