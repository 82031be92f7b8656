"""sparsemocap: full-body motion capture from sparse body-worn accelerometers.

The package reconstructs every joint of a mocap skeleton from 1–6
accelerometers by online search of a database of real optical motion capture
(Cui et al. 2017, extending Tautges et al. 2011).

Conventions: metres, seconds, Y-up world, gravity ``(0, -9.81, 0)``,
quaternions x-first (``x, y, z, w``) as in :mod:`scipy.spatial.transform`.
"""

from __future__ import annotations

from ._core import __version__
from .errors import (
    DatabaseError,
    MocapFormatError,
    ReconstructionError,
    SensorError,
    SparsemocapError,
)
from .forward_kinematics import forward_kinematics, motion_positions
from .skeleton import Motion, Skeleton

__all__ = [
    "__version__",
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
