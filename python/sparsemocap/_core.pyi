"""Type stub of the compiled module sparsemocap._core (private)."""

from os import PathLike
from typing import ClassVar

import numpy as np
import numpy.typing as npt

from .errors import DatabaseError as DatabaseError
from .errors import ReconstructionError as ReconstructionError
from .errors import SensorError as SensorError
from .errors import SparsemocapError as SparsemocapError

__version__: str

# --- errors, KdTree, Database (bind_errors.cpp, bind_knn.cpp, bind_database.cpp) ---

class InvalidArgumentError(SparsemocapError, ValueError):
    """A bad argument to the compiled core (NaN/inf, k out of range, wrong shape, …)."""

class KdTree:
    """Exact k-NN, weighted Euclidean distance (not squared); ties by ascending row index."""

    def __init__(
        self,
        data: npt.ArrayLike,
        weights: npt.ArrayLike | None = None,
        leaf_size: int = 96,
        rotation: str = "auto",
    ) -> None: ...
    def query(
        self, q: npt.ArrayLike, k: int, threads: int = 1
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float32]]:
        """[D] -> ([k], [k]); [M, D] -> ([M, k], [M, k])."""
    def query_bounded(
        self, q: npt.ArrayLike, k: int, max_work: int
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float32], int, bool]:
        """[D] -> ([k], [k], work units, complete); max_work 0 = exact."""
    @property
    def size(self) -> int: ...
    @property
    def dim(self) -> int: ...
    @property
    def leaf_size(self) -> int: ...
    @property
    def rotated(self) -> bool: ...
    @property
    def weights(self) -> npt.NDArray[np.float32]: ...
    def __len__(self) -> int: ...

class ClipInfo:
    @property
    def name(self) -> str: ...
    @property
    def performer(self) -> str: ...
    @property
    def motion_class(self) -> str: ...
    @property
    def source(self) -> str: ...
    @property
    def source_fps(self) -> float: ...
    @property
    def start(self) -> int: ...
    @property
    def length(self) -> int: ...

class SiteInfo:
    @property
    def name(self) -> str: ...
    @property
    def joint(self) -> str: ...
    @property
    def offset(self) -> tuple[float, float, float]: ...
    @property
    def mount(self) -> tuple[float, float, float, float]: ...

SHA256_HARDWARE: bool

def sha256_hex(data: object, portable: bool = False) -> str:
    """Hex SHA-256 of a C-contiguous buffer (the C++ code that checks database files)."""

class Database:
    """A database directory read by the C++ reader; arrays are read-only zero-copy views."""

    array_names: ClassVar[list[str]]
    def __init__(self, path: str | PathLike[str], verify: bool = False) -> None: ...
    @property
    def path(self) -> str: ...
    @property
    def manifest_json(self) -> str: ...
    @property
    def schema_version(self) -> int: ...
    @property
    def package_version(self) -> str: ...
    @property
    def created(self) -> str: ...
    @property
    def n_frames(self) -> int: ...
    def __len__(self) -> int: ...
    @property
    def fps(self) -> float: ...
    @property
    def sensor_step(self) -> int | None: ...
    @property
    def gravity(self) -> tuple[float, float, float]: ...
    @property
    def skeleton_name(self) -> str: ...
    @property
    def n_nodes(self) -> int: ...
    @property
    def node_names(self) -> list[str]: ...
    @property
    def node_parents(self) -> list[int]: ...
    @property
    def node_offsets(self) -> npt.NDArray[np.float64]: ...
    @property
    def rotation_orders(self) -> list[str]: ...
    @property
    def node_is_end(self) -> list[bool]: ...
    @property
    def bone_axes(self) -> npt.NDArray[np.float64] | None: ...
    @property
    def node_dofs(self) -> list[list[str]] | None: ...
    @property
    def n_sites(self) -> int: ...
    @property
    def site_names(self) -> list[str]: ...
    @property
    def sites(self) -> list[SiteInfo]: ...
    def site_index(self, name: str) -> int: ...
    @property
    def clips(self) -> list[ClipInfo]: ...
    def clip_of(self, frame: int) -> int: ...
    def features(self, sites: list[str]) -> npt.NDArray[np.float32]: ...
    def array(self, name: str) -> npt.NDArray[np.float32] | npt.NDArray[np.int32]: ...
    @property
    def accelerations(self) -> npt.NDArray[np.float32]: ...
    @property
    def free_accelerations(self) -> npt.NDArray[np.float32]: ...
    @property
    def site_positions(self) -> npt.NDArray[np.float32]: ...
    @property
    def site_orientations(self) -> npt.NDArray[np.float32]: ...
    @property
    def root_velocity(self) -> npt.NDArray[np.float32]: ...
    @property
    def root_height(self) -> npt.NDArray[np.float32]: ...
    @property
    def root_yaw_rate(self) -> npt.NDArray[np.float32]: ...
    @property
    def rotations(self) -> npt.NDArray[np.float32]: ...
    @property
    def joint_positions(self) -> npt.NDArray[np.float32]: ...
    @property
    def clip_index(self) -> npt.NDArray[np.int32]: ...
    @property
    def frame_index(self) -> npt.NDArray[np.int32]: ...

# --- neighbourhood graph, acceleration reconstruction (bind_graph.cpp) ---

class GraphPath:
    """One path ending in the newest column; nodes are database frames, oldest first."""

    @property
    def nodes(self) -> npt.NDArray[np.int64]: ...
    @property
    def cost(self) -> float: ...
    @property
    def length(self) -> int: ...
    @property
    def n_temporal(self) -> int: ...
    @property
    def n_reconstructed(self) -> int: ...
    @property
    def reaches_min_path(self) -> bool: ...
    @property
    def slot(self) -> int: ...

class NeighbourhoodGraph:
    """Online lazy neighbourhood graph with acceleration-reconstruction edges."""

    def __init__(
        self,
        clip_index: npt.ArrayLike,
        site_positions: npt.ArrayLike | None,
        site_orientations: npt.ArrayLike | None,
        root_velocity: npt.ArrayLike | None,
        root_height: npt.ArrayLike | None,
        root_yaw_rate: npt.ArrayLike | None,
        fps: float,
        sites: list[int],
        weights: list[float] | None = None,
        window: int = 8,
        min_path: int | None = None,
        max_step: int = 2,
        n_paths: int = 16,
        accel_edges: bool = True,
        threshold: float = ...,
        trigger: str = "no_path_reaches_min",
        stencil: str = "central",
        reconstruction_cost_weight: float = 0.0,
    ) -> None: ...
    def push(
        self,
        indices: npt.ArrayLike,
        distances: npt.ArrayLike,
        measured: npt.ArrayLike | None = None,
    ) -> list[GraphPath]: ...
    def reset(self) -> None: ...
    @property
    def stats(self) -> dict[str, int | float]: ...
    @property
    def last_frame(self) -> dict[str, int | bool]: ...
    def specific_force(self, i: int, j: int) -> npt.NDArray[np.float32]: ...
    def reconstruction_distance(self, i: int, j: int, measured: npt.ArrayLike) -> float: ...
    @property
    def window(self) -> int: ...
    @property
    def min_path(self) -> int: ...
    @property
    def max_step(self) -> int: ...
    @property
    def n_paths(self) -> int: ...
    @property
    def accel_edges(self) -> bool: ...
    @property
    def threshold(self) -> float: ...
    @property
    def trigger(self) -> str: ...
    @property
    def stencil(self) -> str: ...
    @property
    def reconstruction_cost_weight(self) -> float: ...
    @property
    def sites(self) -> list[int]: ...
    @property
    def weights(self) -> list[float]: ...
    @property
    def n_sensors(self) -> int: ...
    @property
    def size(self) -> int: ...
    @property
    def state_bytes(self) -> int: ...

# --- pose solver: energy-minimisation pose synthesis (bind_pose_solver.cpp) ---

class PoseSolver:
    """Tautges-style energy minimisation over the pose of frame t (one per stream)."""

    def __init__(
        self,
        parents: npt.ArrayLike,
        offsets: npt.ArrayLike,
        site_joints: list[int],
        site_offsets: npt.ArrayLike,
        site_mounts: npt.ArrayLike,
        weights: list[float] | None = None,
        fps: float = 30.0,
        *,
        w_control: float = ...,
        w_prior: float = ...,
        w_smooth: float = ...,
        iterations: int = ...,
        damping: float = ...,
        pca_components: int = ...,
        prior_epsilon: float = ...,
        smooth_order: int = ...,
        stencil: str = "central",
        tolerance: float = ...,
        control: str = ...,
    ) -> None: ...
    def solve(
        self,
        candidates: npt.ArrayLike,
        candidate_weights: npt.ArrayLike | None,
        previous: npt.ArrayLike | None,
        root_velocity: npt.ArrayLike,
        yaw_rate: float,
        height: float,
        measured: npt.ArrayLike,
        root_acceleration: npt.ArrayLike | None = None,
        site_accelerations: npt.ArrayLike | None = None,
    ) -> tuple[npt.NDArray[np.float64], dict[str, object]]:
        """candidates [K, J, 4] -> (pose [J, 4], info)."""
    def reset(self) -> None: ...
    def forward_kinematics(self, pose: npt.ArrayLike) -> dict[str, npt.NDArray[np.float64]]: ...
    @property
    def history_length(self) -> int: ...
    @property
    def n_nodes(self) -> int: ...
    @property
    def n_sensors(self) -> int: ...
    @property
    def fps(self) -> float: ...
    @property
    def weights(self) -> list[float]: ...
    @property
    def config(self) -> dict[str, float | int | str]: ...

# --- Reconstructor and its settings (bind_reconstructor.cpp) ---

DEFAULT_SENSORS: tuple[str, ...]

def sensor_count_defaults(n_sensors: int) -> tuple[float, int, float, float]: ...
def orientation_features(quats: npt.ArrayLike, heading: list[int]) -> npt.NDArray[np.float32]: ...
def angular_velocity_features(
    site_orientations: npt.ArrayLike,
    root_yaw_rate: npt.ArrayLike,
    clip_index: npt.ArrayLike,
    sites: list[int],
    fps: float,
) -> npt.NDArray[np.float32]: ...

GRAVITY: tuple[float, float, float]

class GraphConfig:
    """Settings of the neighbourhood graph (C++ defaults)."""

    window: int
    min_path: int
    max_step: int
    n_paths: int
    accel_edges: bool
    threshold: float
    trigger: str
    stencil: str
    reconstruction_cost_weight: float
    def __init__(self, **fields: object) -> None: ...

class PoseSolverConfig:
    """Weights and iterations of the pose solver (C++ defaults)."""

    w_control: float
    w_prior: float
    w_smooth: float
    iterations: int
    damping: float
    pca_components: int
    prior_epsilon: float
    smooth_order: int
    stencil: str
    control: str
    tolerance: float
    def __init__(self, **fields: object) -> None: ...
    def validate(self) -> None: ...

class ReconstructorConfig:
    """Every setting of the Reconstructor, with the one set of defaults."""

    OPTIMISE_CANDIDATES: ClassVar[int]
    sensors: list[str]
    weights: list[float]
    k: int
    blend: int
    mode: str
    smoothing: str
    smoothing_alpha: float
    max_gap: int
    orientation_weight: float
    orientation_heading: list[str]
    orientation_window: int
    angular_velocity_weight: float
    local_regression: float
    orientation_local_regression: float
    local_regression_sigma: float
    local_regression_paths: int
    local_regression_orientation_block: bool
    search_history: int
    angular_velocity_lowpass: float
    search_budget: float
    smoothing_spread: float
    graph: GraphConfig
    solver: PoseSolverConfig
    def __init__(self, **fields: object) -> None: ...
    def validate(self) -> None: ...
    @staticmethod
    def for_sensors(sensors: list[str]) -> ReconstructorConfig: ...
    def effective(self) -> ReconstructorConfig: ...

FrameTuple = tuple[
    npt.NDArray[np.float64],  # rotations [J, 4]
    npt.NDArray[np.float64],  # root_translation [3]
    npt.NDArray[np.float64],  # joint_positions [J, 3]
    npt.NDArray[np.int64],  # database_frames [P]
    float,  # cost
    int,  # path_length
    bool,  # reconstructed
    tuple[int, ...],  # active sensors
    list[tuple[int, int]],  # dropped (sensor, missing)
    bool,  # held
]

class Reconstructor:
    """The online pipeline in C++; not thread-safe (concurrent use raises ReconstructionError)."""

    def __init__(self, database: Database, config: ReconstructorConfig = ...) -> None: ...
    @staticmethod
    def from_arrays(
        path: str,
        fps: float,
        node_names: list[str],
        node_parents: list[int],
        node_offsets: npt.ArrayLike,
        sites: list[tuple[str, str, object, object]],
        arrays: dict[str, npt.ArrayLike],
        config: ReconstructorConfig = ...,
        gravity: tuple[float, float, float] = ...,
    ) -> Reconstructor: ...
    def prepare(
        self, sensors: list[int], orientations: bool = False, angular_velocities: bool = False
    ) -> None: ...
    def push(
        self,
        frame: npt.ArrayLike,
        orientation: npt.ArrayLike | None = None,
        angular_velocity: npt.ArrayLike | None = None,
    ) -> FrameTuple: ...
    def run(
        self,
        readings: npt.ArrayLike,
        smoothing: str | None = None,
        on_frame: object | None = None,
        orientations: npt.ArrayLike | None = None,
        angular_velocities: npt.ArrayLike | None = None,
    ) -> dict[str, object]: ...
    def reset(self) -> None: ...
    @property
    def stats(self) -> dict[str, int | float]: ...
    @property
    def config(self) -> ReconstructorConfig: ...
    @property
    def active_sensors(self) -> list[int]: ...
    @property
    def n_nodes(self) -> int: ...
    @property
    def database(self) -> Database: ...
