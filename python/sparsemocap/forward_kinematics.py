"""Vectorised forward kinematics and the root heading frame.

All functions work on whole clips at once (``[T, ...]`` arrays); the loop runs
over the nodes of the skeleton (tens), never over frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .skeleton import Motion, Skeleton

__all__ = [
    "Pose",
    "forward_kinematics",
    "motion_positions",
    "heading_rotation",
    "to_heading_frame",
]


@dataclass
class Pose:
    """Global node positions ``[T, J, 3]`` (metres) and orientations
    ``[T, J, 4]`` (x-first unit quaternions, local-to-world)."""

    positions: np.ndarray
    orientations: np.ndarray


def forward_kinematics(
    skeleton: Skeleton, rotations: np.ndarray, root_translation: np.ndarray | None = None
) -> Pose:
    """Global positions and orientations of every node in every frame.

    Args:
        skeleton: the kinematic tree (offsets in metres).
        rotations: ``[T, J, 4]`` local x-first quaternions.
        root_translation: ``[T, 3]`` root positions; zeros when omitted.

    Returns:
        :class:`Pose` with ``positions[t, j] = p_parent + G_parent · offset_j``
        and ``orientations[t, j] = G_parent · q_j``.
    """
    rotations = np.asarray(rotations, dtype=np.float64)
    t, j, _ = rotations.shape
    if j != skeleton.n_nodes:
        raise ValueError(f"rotations have {j} nodes, skeleton {skeleton.name!r} has {skeleton.n_nodes}")
    positions = np.empty((t, j, 3))
    orientations = np.empty((t, j, 4))
    globals_: list[Rotation] = [None] * j  # filled in parent-first order below
    parents = skeleton.parents
    offsets = np.array(skeleton.offsets)  # writable copy: scipy rejects read-only buffers
    for n in range(j):
        local = Rotation.from_quat(rotations[:, n])
        p = parents[n]
        if p < 0:
            globals_[n] = local
            positions[:, n] = 0.0 if root_translation is None else root_translation
        else:
            globals_[n] = globals_[p] * local
            positions[:, n] = positions[:, p] + globals_[p].apply(offsets[n])
        orientations[:, n] = globals_[n].as_quat()
    return Pose(positions, orientations)


def motion_positions(motion: Motion) -> Pose:
    """:func:`forward_kinematics` of a :class:`Motion`."""
    return forward_kinematics(motion.skeleton, motion.rotations, motion.root_translation)


def heading_rotation(left: np.ndarray, right: np.ndarray) -> Rotation:
    """Rotation about world Y from the heading frame to the world, per frame.

    The heading is taken from the horizontal projection of the left–right
    axis (``left - right``, e.g. hip to hip), which stays horizontal when the
    body bends forward or lies down.  In the heading frame the body's left is
    +X, up is +Y and forward is +Z (right-handed, Y-up).

    Args:
        left, right: ``[T, 3]`` world positions of a left and a right node.
    """
    lateral = np.asarray(left, dtype=np.float64) - np.asarray(right, dtype=np.float64)
    # forward = lateral × up is horizontal and points to the front for a
    # left-pointing lateral axis in a right-handed Y-up world.
    yaw = np.arctan2(lateral[:, 2], lateral[:, 0])  # angle of lateral from +X about -Y
    return Rotation.from_rotvec(np.outer(-yaw, [0.0, 1.0, 0.0]))


def to_heading_frame(positions: np.ndarray, origin: np.ndarray, heading: Rotation) -> np.ndarray:
    """Express ``positions`` (``[T, ..., 3]``) relative to ``origin`` (``[T, 3]``)
    in the heading frame given by ``heading`` (heading-to-world, per frame)."""
    rel = (
        np.asarray(positions, dtype=np.float64) - np.asarray(origin)[:, None, :]
        if np.asarray(positions).ndim == 3
        else np.asarray(positions) - np.asarray(origin)
    )
    inv = heading.inv()
    if rel.ndim == 2:
        return inv.apply(rel)
    t, n, _ = rel.shape
    out = np.empty_like(rel)
    for k in range(n):
        out[:, k] = inv.apply(rel[:, k])
    return out
