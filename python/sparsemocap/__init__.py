"""sparsemocap: full-body motion capture from sparse body-worn accelerometers.

The package reconstructs every joint of a mocap skeleton from 1–6
accelerometers by online search of a database of real optical motion capture
(Cui et al. 2017, extending Tautges et al. 2011).

Conventions: metres, seconds, Y-up world, gravity ``(0, -9.81, 0)``,
quaternions x-first (``x, y, z, w``) as in :mod:`scipy.spatial.transform`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

try:
    from . import _core
except ImportError as exc:  # pragma: no cover - depends on the installation
    raise ImportError(
        f"sparsemocap: the compiled module sparsemocap._core cannot be imported ({exc}). "
        "Build and install the package with its C++ core: `pip install .` in the source tree "
        "(for development `pip install --no-build-isolation -e .`; a C++17 compiler, CMake and "
        "nanoflann are needed, see the README's quick start)."
    ) from exc

__version__: str = _core.__version__
from .errors import (
    DatabaseError,
    MocapFormatError,
    ReconstructionError,
    SensorError,
    SparsemocapError,
)
from .forward_kinematics import forward_kinematics, motion_positions
from .skeleton import Motion, Skeleton

if TYPE_CHECKING:
    from .bvh import read_bvh, write_bvh
    from .database import MotionDatabase, build_database
    from .mocap_files import load_motion
    from .reconstruction import Reconstruction, Reconstructor, ReconstructorConfig
    from .recording import read_recording, write_recording

#: the public API loaded on first use (``from sparsemocap import Reconstructor``):
#: name -> module, so that ``import sparsemocap`` stays light
_LAZY = {
    "Reconstructor": "reconstruction",
    "Reconstruction": "reconstruction",
    "ReconstructorConfig": "reconstruction",
    "MotionDatabase": "database",
    "build_database": "database",
    "load_motion": "mocap_files",
    "read_bvh": "bvh",
    "write_bvh": "bvh",
    "read_recording": "recording",
    "write_recording": "recording",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'sparsemocap' has no attribute {name!r}")
    from importlib import import_module

    value = getattr(import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "__version__",
    "Reconstructor",
    "Reconstruction",
    "ReconstructorConfig",
    "MotionDatabase",
    "build_database",
    "load_motion",
    "read_bvh",
    "write_bvh",
    "read_recording",
    "write_recording",
    "Skeleton",
    "Motion",
    "forward_kinematics",
    "motion_positions",
    "SparsemocapError",
    "MocapFormatError",
    "DatabaseError",
    "SensorError",
    "ReconstructionError",
]
