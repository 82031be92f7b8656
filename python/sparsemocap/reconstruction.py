"""Online full-body reconstruction from sparse accelerometer readings.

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

The pipeline runs in C++ (``sparsemocap::Reconstructor``, bound as
:class:`sparsemocap._core.Reconstructor`): one call per frame
(:meth:`Reconstructor.push`) or per recording (:meth:`Reconstructor.run`),
with the GIL released.  Its settings are one
:class:`sparsemocap._core.ReconstructorConfig` with the one set of defaults;
the keyword arguments of :class:`Reconstructor` only set fields of it.

The pose is the database pose *relative to the root in the heading frame*:
accelerations carry no global position or heading.  For display, the root
heading and position are integrated from the chosen frames' root yaw rate
and velocity — an **estimate** that drifts (``Reconstruction.root_is_estimate``).
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import _core
from .database import MotionDatabase
from .errors import ReconstructionError, SensorError
from .resample import resample_orientations, resample_vectors
from .skeleton import Motion
from .smoothing import zero_phase_smooth
from .virtual_sensors import SensorSignals

__all__ = [
    "DEFAULT_SENSORS",
    "MODES",
    "SENSOR_COUNT_SETTINGS",
    "SensorDroppedWarning",
    "FramePose",
    "Reconstruction",
    "Reconstructor",
    "ReconstructorConfig",
    "make_config",
    "default_settings",
    "sensor_count_defaults",
]

ReconstructorConfig = _core.ReconstructorConfig
#: the default k (C++ ReconstructorConfig), fitted to a smaller database
_DEFAULT_K: int = int(ReconstructorConfig().k)
#: the sensors of a stream when none are given (defined in C++: one place)
DEFAULT_SENSORS: tuple[str, ...] = tuple(_core.DEFAULT_SENSORS)
MODES = ("select", "optimise")
#: candidate poses handed to the pose solver in ``mode="optimise"``
OPTIMISE_CANDIDATES: int = _core.ReconstructorConfig.OPTIMISE_CANDIDATES

#: keyword argument of :class:`Reconstructor` → field of the config
_CONFIG_FIELDS: dict[str, str] = {
    "sensors": "sensors",
    "weights": "weights",
    "k": "k",
    "window": "graph.window",
    "min_path": "graph.min_path",
    "max_step": "graph.max_step",
    "n_paths": "graph.n_paths",
    "blend": "blend",
    "mode": "mode",
    "accel_edges": "graph.accel_edges",
    "threshold": "graph.threshold",
    "smoothing": "smoothing",
    "smoothing_alpha": "smoothing_alpha",
    "max_gap": "max_gap",
    "smoothing_stages": "smoothing_stages",
    "feature_lowpass": "feature_lowpass",
    "lowpass_weight": "lowpass_weight",
    "blend_weighting": "blend_weighting",
    "blend_sigma": "blend_sigma",
    "local_regression": "local_regression",
    "orientation_local_regression": "orientation_local_regression",
    "local_regression_sigma": "local_regression_sigma",
    "local_regression_paths": "local_regression_paths",
    "local_regression_orientation_block": "local_regression_orientation_block",
    "local_regression_max_distance": "local_regression_max_distance",
    "local_regression_readings_block": "local_regression_readings_block",
    "local_regression_lags": "local_regression_lags",
    "local_regression_smoothing": "local_regression_smoothing",
    "orientation_weight": "orientation_weight",
    "orientation_heading": "orientation_heading",
    "orientation_window": "orientation_window",
    "angular_velocity_weight": "angular_velocity_weight",
    "angular_velocity_lowpass": "angular_velocity_lowpass",
    "search_budget": "search_budget",
    "search_history": "search_history",
    "smoothing_spread": "smoothing_spread",
}


#: settings whose default depends on the number of sensors (the output
#: filter's, which smooths more with 1-2 sensors, and the blend's kernel,
#: narrower with 1-2; C++ ``sensor_count_defaults``)
SENSOR_COUNT_SETTINGS: tuple[str, ...] = (
    "smoothing_alpha",
    "smoothing_stages",
    "smoothing_spread",
    "blend_sigma",
)


def sensor_count_defaults(n_sensors: int) -> dict[str, Any]:
    """The defaults that follow the number of sensors of a stream:
    ``{"smoothing_alpha": …, "smoothing_stages": …, "smoothing_spread": …,
    "blend_sigma": …}`` (1 sensor: 3 filter stages of 0.6, spread 0.3 m,
    σ 2; 2 sensors: 2 stages of 0.5, spread 0.3 m, σ 2; more: 2 stages of
    0.5, no spread, σ 3; docs/accuracy.md (o) and (s))."""
    return dict(zip(SENSOR_COUNT_SETTINGS, _core.sensor_count_defaults(int(n_sensors)), strict=True))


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
        orientation: the search included the sensors' orientations.
        angular_velocity: the search included the sensors' angular velocities.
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
    orientation: bool = False
    angular_velocity: bool = False


def make_config(config: ReconstructorConfig | None = None, **fields: Any) -> ReconstructorConfig:
    """A validated copy of ``config`` (default: the defaults) with ``fields`` set.

    ``fields`` are the keyword arguments of :class:`Reconstructor` (``k``,
    ``window``, ``max_step``, …; ``None`` leaves a field as it is).
    ``reconstruct_accelerations`` is the old name of ``accel_edges``.
    Starting from the defaults (``config`` None), the output filter's
    settings not given (:data:`SENSOR_COUNT_SETTINGS`) are those of the
    number of sensors (:func:`sensor_count_defaults`).

    Raises:
        ReconstructionError: naming the first bad field.
    """
    if "reconstruct_accelerations" in fields:
        old = fields.pop("reconstruct_accelerations")
        if fields.get("accel_edges") is None:
            fields["accel_edges"] = old
    cfg = ReconstructorConfig() if config is None else _copy(config)
    if config is None:
        sensors = fields.get("sensors")
        n = len(DEFAULT_SENSORS) if sensors is None else len(list(sensors))
        for name, value in sensor_count_defaults(n).items():
            if fields.get(name) is None:
                fields[name] = value
    for name, value in fields.items():
        if value is None:
            continue
        path = _CONFIG_FIELDS.get(name)
        if path is None:
            raise ReconstructionError(
                f"unknown Reconstructor setting {name!r}; known: {sorted(_CONFIG_FIELDS)}"
            )
        if name in ("sensors", "weights", "feature_lowpass", "orientation_heading"):
            value = (
                [str(v) for v in value]
                if name in ("sensors", "orientation_heading")
                else [float(v) for v in np.ravel(value)]
            )
        if name == "threshold":
            value = float(value)
        owner, _, attr = path.rpartition(".")
        target = getattr(cfg, owner) if owner else cfg
        try:
            setattr(target, attr, value)
        except TypeError as exc:
            raise ReconstructionError(f"{name}: {exc}") from None
    cfg.validate()
    return cfg


def default_settings(
    config: ReconstructorConfig | None = None, sensors: Sequence[str] | None = None
) -> dict[str, Any]:
    """The keyword arguments of :class:`Reconstructor` with the values of
    ``config`` (default: the defaults for ``sensors``, default
    :data:`DEFAULT_SENSORS`), e.g. ``{"k": 256, "window": 8, …}``;
    ``min_path`` 0 and empty ``weights`` read ``None``."""
    if config is not None and sensors is not None:
        raise ReconstructionError("default_settings: give a config or sensors, not both")
    cfg = make_config(sensors=sensors) if config is None else config
    out: dict[str, Any] = {}
    for name, path in _CONFIG_FIELDS.items():
        owner, _, attr = path.rpartition(".")
        out[name] = getattr(getattr(cfg, owner) if owner else cfg, attr)
    out["sensors"] = tuple(out["sensors"])
    out["min_path"] = out["min_path"] or None
    out["weights"] = out["weights"] or None
    out["orientation_heading"] = tuple(out["orientation_heading"]) or None
    return out


def _copy(config: ReconstructorConfig) -> ReconstructorConfig:
    if not isinstance(config, ReconstructorConfig):
        raise ReconstructionError(f"config must be a ReconstructorConfig, got {type(config).__name__}")
    return copy.copy(config)


def _make_core(db: MotionDatabase, cfg: ReconstructorConfig) -> _core.Reconstructor:
    """The C++ pipeline over ``db``: its C++ reader, or its arrays when it is in memory."""
    if db.core is not None:
        return _core.Reconstructor(db.core, cfg)
    skel = db.skeleton
    sites = [(s.name, s.joint, list(map(float, s.offset)), list(map(float, s.mount))) for s in db.sites]
    arrays = {name: db.array(name) for name in db.manifest["arrays"]}
    return _core.Reconstructor.from_arrays(
        str(db.path),
        db.fps,
        list(skel.names),
        [int(p) for p in skel.parents],
        skel.offsets,
        sites,
        arrays,
        cfg,
        db.gravity,
    )


class Reconstructor:
    """Online reconstruction of full-body poses from sensor frames.

    A thin wrapper of the C++ :class:`sparsemocap._core.Reconstructor`; all
    settings live in one :class:`ReconstructorConfig` with one set of
    defaults: ``max_step`` 2 and w = 8 from ``bench/sweep_parameters.py`` on
    a held-out performer; the features (readings plus their low-passes 0.3
    and 0.1, weight 2), the ankles' weight 2, the kernel blend of 64 paths
    (σ 3) and two smoothing stages of gain 0.5 (63 ms lag) from issue 10
    (``bench/accuracy``, ``docs/accuracy.md``): leave one performer out
    20.15 → 19.41 cm, leave one take out 12.83 → 11.68 cm, jitter 1143 / 887
    → 211 / 152 m/s³ (the truth's: 117); since session 8 k = 1024 and the
    local linear correction without orientations (``local_regression`` 3 on
    the readings, 4 lags, low-pass 0.5; ``docs/accuracy.md`` (s)).  With the sensors' orientations
    (:meth:`run`, :meth:`push`) the search adds each sensor's orientation in
    the body heading frame (weight 20, graph window 4; heading from a
    pelvis sensor or the ankles): 19.41 → 16.92 cm and 11.68 → 9.87 cm on
    the same folds (``docs/accuracy.md`` (g)).

    Args:
        database: a :class:`MotionDatabase` or the path of one.
        sensors: the sensors of the stream, in the order of a frame's rows.
        weights: k-NN weight per sensor (default 2 for the ankles, 1 otherwise).
        k: nearest neighbours per frame (default 1024; the default on a
            database of fewer frames: all of them).
        window: columns ``w`` of the neighbourhood graph.
        min_path: minimum path length ``M`` in ``[3, w]`` (default ``w``).
        max_step: largest database step ``j − i`` of a temporal edge.
        n_paths: best paths reported by the graph per frame.
        blend: number of best paths whose poses are blended (1 = the best
            path's pose, the paper's rule).
        mode: pose synthesis, one of :data:`MODES`.
        reconstruct_accelerations: old name of ``accel_edges``.
        threshold: a reconstruction edge is accepted when its distance is
            below this (m/s², the k-NN metric).
        smoothing: ``"causal"`` (live; lag ``(1 − alpha)/alpha`` frames),
            ``"none"``; :meth:`run` also takes ``"zero-phase"`` (offline).
        smoothing_alpha: filter gain in ``(0, 1]``; 1 means no smoothing.
            Its default, like ``smoothing_stages``' and ``smoothing_spread``'s,
            follows the number of sensors (:func:`sensor_count_defaults`: 1-2
            sensors smooth more, where the candidates disagree most).
        max_gap: frames a sensor may miss (NaN) before it is dropped from
            the search; within the gap its last good sample is held.
        accel_edges: False gives the Tautges 2011 baseline (temporal edges
            only, no acceleration-reconstruction edges).
        smoothing_stages: causal filters in series (lag ``stages·(1 − alpha)/alpha``).
        feature_lowpass: gains of the causal low-passes of the readings
            searched with them (``[]`` = the readings only; issue 10).
        lowpass_weight: k-NN weight of each low-passed block.
        blend_weighting: ``"kernel"`` (exp(−((c − c_min)/blend_sigma)²)) or
            ``"inverse"`` (1/c) weights of the blended paths.
        blend_sigma: the kernel's width, m/s² of path cost.
        local_regression: local linear correction of the blended pose
            (mode select; 0 = off): the ridge, relative to the features'
            mean variance, of a weighted linear fit of the blended paths'
            poses on their search features, whose value at the query turns
            the blend (docs/accuracy.md (l)); for streams without
            orientations, default 3 (since session 8, with the readings
            block, 4 lags and a low-pass of 0.5: docs/accuracy.md (s)).
        orientation_local_regression: the same for a stream with
            orientations (default 3, with the next four settings' defaults:
            docs/accuracy.md (n)).
        local_regression_sigma: kernel width (m/s² of path cost) of that
            fit's weights (default 12; 0 = ``blend_sigma``).
        local_regression_paths: the best paths the fit runs over (default
            128; the blend keeps its own ``blend``).
        local_regression_orientation_block: with orientations, fit on the
            orientation features only (default on).
        local_regression_max_distance: the correction scaled by min(1,
            this / d), d the length of its move in standard deviations of
            the candidates' features (the fit extrapolates beyond; default
            3; 0 = no limit; docs/accuracy.md (n)).
        local_regression_readings_block: without orientations, fit on the
            newest readings only (not their low-passes; default on).
        local_regression_lags: without orientations, each path's fitted
            features averaged over its newest this many nodes, against the
            query's at the same lags (default 4; a stream with orientations
            fits the newest node only).
        local_regression_smoothing: without orientations, gain of a causal
            low-pass of the correction over the frames (default 0.5; 1 =
            none). ``local_regression=0`` gives the blend of session 7.
        orientation_weight: scale of the orientation features (m/s² of
            search distance per rotation-matrix entry), used when the
            stream has orientations (:meth:`push` / :meth:`run`).
        orientation_heading: sensors whose mean heading frames the
            orientation features (default: a sensor on the root node — the
            pelvis — else the two ankles, else every sensor).
        orientation_window: the graph window of a stream with orientations
            (0 = ``window``; default 4, chosen on the HDM05 screen folds).
        angular_velocity_weight: scale of the angular-velocity features
            (m/s² of search distance per rad/s), used when the stream has
            angular velocities (a gyroscope; :meth:`push` / :meth:`run`).
        angular_velocity_lowpass: gain in (0, 1] of the angular velocities'
            causal low-pass (1 = the rates as given).
        search_budget: the k-NN search's work budget per frame, in multiples
            of the median work of the stream's last ``search_history``
            searches (0 = exact search every frame). A search that reaches
            it stops with the k nearest rows of the leaves it scanned: it
            bounds the slow frames (``docs/performance.md``). Counts work,
            not time: deterministic.
        search_history: searches whose median sets the budget (default 512;
            at a stream's start the database's own rows searched as queries).
        smoothing_spread: spread-adaptive smoothing (m; 0 = off; default
            0.3 for 1-2 sensors, off for more): each frame's gain is
            ``smoothing_alpha · s² / (s² + d²)``, ``d`` the blended paths'
            RMS joint-position spread.
        config: a :class:`ReconstructorConfig` to start from; the keyword
            arguments given (not ``None``) override its fields.

    Every argument left ``None`` keeps the config's value: there is no
    second set of defaults here.
    """

    def __init__(
        self,
        database: MotionDatabase | str | Path,
        sensors: Sequence[str] | None = None,
        weights: Sequence[float] | None = None,
        k: int | None = None,
        window: int | None = None,
        min_path: int | None = None,
        max_step: int | None = None,
        n_paths: int | None = None,
        blend: int | None = None,
        mode: str | None = None,
        reconstruct_accelerations: bool | None = None,
        threshold: float | None = None,
        smoothing: str | None = None,
        smoothing_alpha: float | None = None,
        max_gap: int | None = None,
        *,
        accel_edges: bool | None = None,
        smoothing_stages: int | None = None,
        feature_lowpass: Sequence[float] | float | None = None,
        lowpass_weight: float | None = None,
        blend_weighting: str | None = None,
        blend_sigma: float | None = None,
        local_regression: float | None = None,
        orientation_local_regression: float | None = None,
        local_regression_sigma: float | None = None,
        local_regression_paths: int | None = None,
        local_regression_orientation_block: bool | None = None,
        local_regression_max_distance: float | None = None,
        local_regression_readings_block: bool | None = None,
        local_regression_lags: int | None = None,
        local_regression_smoothing: float | None = None,
        orientation_weight: float | None = None,
        orientation_heading: Sequence[str] | None = None,
        orientation_window: int | None = None,
        angular_velocity_weight: float | None = None,
        angular_velocity_lowpass: float | None = None,
        search_budget: float | None = None,
        search_history: int | None = None,
        smoothing_spread: float | None = None,
        config: ReconstructorConfig | None = None,
    ) -> None:
        self.db = database if isinstance(database, MotionDatabase) else MotionDatabase.open(database)
        cfg = make_config(
            config,
            sensors=sensors,
            weights=weights,
            k=k,
            window=window,
            min_path=min_path,
            max_step=max_step,
            n_paths=n_paths,
            blend=blend,
            mode=mode,
            reconstruct_accelerations=reconstruct_accelerations,
            accel_edges=accel_edges,
            threshold=threshold,
            smoothing=smoothing,
            smoothing_alpha=smoothing_alpha,
            max_gap=max_gap,
            smoothing_stages=smoothing_stages,
            feature_lowpass=feature_lowpass,
            lowpass_weight=lowpass_weight,
            blend_weighting=blend_weighting,
            blend_sigma=blend_sigma,
            local_regression=local_regression,
            orientation_local_regression=orientation_local_regression,
            local_regression_sigma=local_regression_sigma,
            local_regression_paths=local_regression_paths,
            local_regression_orientation_block=local_regression_orientation_block,
            local_regression_max_distance=local_regression_max_distance,
            local_regression_readings_block=local_regression_readings_block,
            local_regression_lags=local_regression_lags,
            local_regression_smoothing=local_regression_smoothing,
            orientation_weight=orientation_weight,
            orientation_heading=orientation_heading,
            orientation_window=orientation_window,
            angular_velocity_weight=angular_velocity_weight,
            angular_velocity_lowpass=angular_velocity_lowpass,
            search_budget=search_budget,
            search_history=search_history,
            smoothing_spread=smoothing_spread,
        )
        if config is None and cfg.k == _DEFAULT_K and cfg.k > self.db.n_frames:
            # the default k on a database smaller than it: every frame is a hit
            # (any other k, or a config's, still has to fit)
            cfg.k = self.db.n_frames
        self._core = _make_core(self.db, cfg)
        #: the effective settings (mode optimise raises n_paths and blend)
        self.config: ReconstructorConfig = self._core.config
        self.sensors: tuple[str, ...] = tuple(self.config.sensors)
        self.k, self.blend, self.mode = self.config.k, self.config.blend, self.config.mode
        self.max_gap = self.config.max_gap
        self.smoothing, self.smoothing_alpha = self.config.smoothing, self.config.smoothing_alpha

    def reset(self) -> None:
        """Forget the stream: empty windows, filters, gap state and counters."""
        self._core.reset()

    def prepare(
        self, sensors: Sequence[str], orientation: bool = False, angular_velocity: bool = False
    ) -> None:
        """Build the search (features, k-d tree, graph) of a sensor subset now.

        A sensor that drops mid-stream switches the search to the remaining
        sensors, whose k-d tree is otherwise built at that frame (about a
        second on a 400k-frame database: the live stream stalls once).  This
        is the one method that may run on another thread while frames are
        pushed; the poses are the same either way.

        Args:
            sensors: names among :attr:`sensors` (any order).
            orientation: for a stream with orientations.
            angular_velocity: for a stream with angular velocities.

        Raises:
            ReconstructionError: an unknown or repeated sensor.
        """
        names = list(sensors)
        unknown = [s for s in names if s not in self.sensors]
        if unknown or len(set(names)) != len(names):
            raise ReconstructionError(
                f"prepare: sensors {names} must be distinct names among {list(self.sensors)}"
            )
        self._core.prepare(sorted(self.sensors.index(s) for s in names), orientation, angular_velocity)

    def prepare_dropouts(self, orientation: bool = False, angular_velocity: bool = False) -> None:
        """Build the searches of every subset without one of the sensors
        (:meth:`prepare`; one k-d tree each, e.g. about 90 MB for 3 sensors of
        a 400k-frame database), so a single dropout never stalls the stream."""
        if len(self.sensors) < 2:
            return
        for gone in self.sensors:
            self.prepare([s for s in self.sensors if s != gone], orientation, angular_velocity)

    # -- per frame -------------------------------------------------------------
    def push(
        self,
        frame: np.ndarray,
        orientation: np.ndarray | None = None,
        angular_velocity: np.ndarray | None = None,
    ) -> FramePose:
        """Reconstruct one sensor frame.

        Args:
            frame: ``[S, 3]`` (or ``[3·S]``) readings in the order of
                ``sensors``, m/s²; NaN marks a missing sample.
            orientation: ``[S, 4]`` x-first sensor → world quaternions (any
                heading): the search then includes each sensor's orientation
                in the body heading frame.  A stream has orientations at
                every frame or at none (until :meth:`reset`).
            angular_velocity: ``[S, 3]`` each sensor's angular velocity in
                its own frame, rad/s (a gyroscope): the search then includes
                them (low-passed).  Every frame or none, like orientations;
                a 6-axis IMU gives them without orientations.

        Returns:
            The pose of this frame.
        """
        quats = None if orientation is None else np.asarray(orientation, dtype=np.float64)
        rates = None if angular_velocity is None else np.asarray(angular_velocity, dtype=np.float64)
        return self._frame_pose(
            self._core.push(np.asarray(frame, dtype=np.float64), quats, rates), stacklevel=3
        )

    def _frame_pose(self, raw: tuple, stacklevel: int) -> FramePose:
        rotations, root, positions, frames, cost, length, reconstructed, sensors, dropped, _held = raw
        for sensor, missing in dropped:
            self._warn_dropped(sensor, missing, stacklevel + 1)
        return FramePose(
            rotations,
            root,
            positions,
            frames,
            cost,
            length,
            reconstructed,
            tuple(self.sensors[i] for i in sensors),
        )

    def _warn_dropped(self, sensor: int, missing: int, stacklevel: int) -> None:
        warnings.warn(
            f"sensor {self.sensors[sensor]!r} missing for {missing} frames: dropped from the "
            "search until it delivers again",
            SensorDroppedWarning,
            stacklevel=stacklevel,
        )

    # -- whole recordings --------------------------------------------------------
    def run(
        self,
        recording: SensorSignals,
        smoothing: str | None = None,
        on_frame: Callable[[int, FramePose, np.ndarray], None] | None = None,
        orientation: bool | None = None,
        angular_velocity: bool | None = None,
    ) -> Reconstruction:
        """Reconstruct a whole recording (resampled to the database rate if needed).

        One call into C++ for the whole recording (unless ``on_frame`` is given).

        Args:
            recording: signals with at least the reconstructor's sensors.
            smoothing: ``None`` keeps the live setting; ``"zero-phase"``
                smooths the whole sequence forwards and backwards afterwards
                (no lag; offline only); ``"none"`` or ``"causal"``.
            on_frame: called as ``on_frame(t, pose, reading [S, 3])`` after
                each frame (e.g. a live view).
            orientation: search with the recording's sensor orientations
                (``recording.orientations``): ``None`` when it has them,
                ``True`` always (:class:`SensorError` if it has none),
                ``False`` never.  :attr:`Reconstruction.orientation` says
                which was done.
            angular_velocity: the same for the recording's angular
                velocities (``recording.angular_velocities``, a gyroscope's
                rates); :attr:`Reconstruction.angular_velocity` says which.
        """
        if smoothing not in (None, "causal", "zero-phase", "none"):
            raise ReconstructionError(f"smoothing {smoothing!r} is not one of 'causal', 'zero-phase', 'none'")
        signals = np.ascontiguousarray(self._prepare(recording), dtype=np.float64)
        quats = self._orientations(recording, signals.shape[0], orientation)
        rates = self._angular_velocities(recording, signals.shape[0], angular_velocity)
        live = None if smoothing is None else "causal" if smoothing == "causal" else "none"
        if on_frame is None:
            out = self._core.run(signals, live, None, quats, rates)
        else:
            out = self._core.run(
                signals,
                live,
                lambda t, raw: on_frame(t, self._frame_pose(raw, stacklevel=2), signals[t]),
                quats,
                rates,
            )
        for _frame, sensor, missing in out["drops"]:
            self._warn_dropped(sensor, missing, stacklevel=2)
        rotations = out["rotations"]
        if smoothing == "zero-phase":
            rotations = zero_phase_smooth(rotations, self.smoothing_alpha)
        motion = Motion(
            self.db.skeleton,
            self.db.fps,
            out["root_translation"],
            rotations,
            name=Path(recording.source).stem if recording.source else "reconstruction",
            source=recording.source,
        )
        return Reconstruction(
            motion=motion,
            joint_positions=out["joint_positions"],
            database_frames=out["database_frames"],
            costs=out["costs"],
            reconstructed=out["reconstructed"],
            stats=self.stats,
            sensors=tuple(self.sensors[i] for i in self._core.active_sensors),
            orientation=quats is not None,
            angular_velocity=rates is not None,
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

    def _optional_input(
        self, recording: SensorSignals, field: str, wanted: bool | None, what: str, plural: str, how: str
    ) -> np.ndarray | None:
        # what: "orientation"; plural: "orientations"; how: where they come from
        """Our sensors' ``recording.<field>`` (orientations, angular velocities)
        when the search uses them: None when not ``wanted`` (None: when the
        recording has them) or when a sensor has none at all (a warning: it
        would only be dropped as missing, e.g. a plain accelerometer beside
        IMUs); SensorError when ``wanted`` is True and they are not there."""
        if wanted is False or (wanted is None and getattr(recording, field) is None):
            return None
        source = recording.source or ""
        if getattr(recording, field) is None:
            missing = "sensor orientations" if field == "orientations" else plural
            raise SensorError(f"recording {source} has no {missing} ({how}); cannot search with {what}")
        values = getattr(recording.select(self.sensors), field)
        blank = [s for i, s in enumerate(self.sensors) if not np.isfinite(values[:, i]).all(axis=-1).any()]
        if blank:
            if wanted:
                raise SensorError(
                    f"recording {source}: sensor(s) {blank} have no {what}; cannot search with {what}"
                )
            warnings.warn(
                f"recording {source}: sensor(s) {blank} have no {what}; searching without {plural}",
                stacklevel=4,
            )
            return None
        return values

    def _orientations(
        self, recording: SensorSignals, n_frames: int, wanted: bool | None
    ) -> np.ndarray | None:
        """``[T, S, 4]`` orientations of our sensors at the database rate, or None."""
        how = (
            "the <site>_qx..qw columns or the NPZ array 'orientations'; `sparsemocap simulate "
            "--orientation` writes them"
        )
        quats = self._optional_input(recording, "orientations", wanted, "orientation", "orientations", how)
        if quats is None:
            return None
        if abs(recording.fps - self.db.fps) > 1e-6 * self.db.fps:
            # slerp, NaN next to a missing sample: the same frames as the values
            quats = resample_orientations(quats, recording.fps, self.db.fps, n_frames)
        return np.ascontiguousarray(quats, dtype=np.float64)

    def _angular_velocities(
        self, recording: SensorSignals, n_frames: int, wanted: bool | None
    ) -> np.ndarray | None:
        """``[T, S, 3]`` angular velocities of our sensors at the database rate, or None."""
        how = (
            "the <site>_gx..gz columns or the NPZ array 'angular_velocities'; `sparsemocap simulate "
            "--angular-velocity` writes them"
        )
        rates = self._optional_input(
            recording, "angular_velocities", wanted, "angular velocity", "angular velocities", how
        )
        if rates is None:
            return None
        if abs(recording.fps - self.db.fps) > 1e-6 * self.db.fps:
            rates = resample_vectors(rates, recording.fps, self.db.fps, n_frames)
        return np.ascontiguousarray(rates, dtype=np.float64)

    # -- counters -----------------------------------------------------------------
    @property
    def stats(self) -> dict:
        """Counters since :meth:`reset`: the graph's (the paper's Table 1:
        ``reconstructed_frames``, ``ratio``, ``reconstructed_paths``), summed
        over the sensor subsets searched, and the mean seconds per frame of
        search, graph and pose synthesis."""
        return self._core.stats
