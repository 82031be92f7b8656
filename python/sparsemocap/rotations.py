"""Quaternion and rotation helpers shared by the package (x-first ``x, y, z, w``).

The one home of the small rotation algebra that numpy code needs on hot or
vectorised paths where building a :class:`scipy.spatial.transform.Rotation`
per call costs too much (~0.5 ms): the Hamilton product, rotations about +Y
(the heading), normalisation, the sign-aligned exponential step of the
smoothing filters, and the chordal mean of a set of rotations.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import SparsemocapError

__all__ = [
    "quat_multiply",
    "yaw_quat",
    "yaw_apply",
    "normalise",
    "exponential_step",
    "chordal_mean",
]


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of x-first quaternions (broadcasting); ``a·b`` applies ``b`` first."""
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


def yaw_quat(angle: float) -> np.ndarray:
    """x-first quaternion of a rotation by ``angle`` (rad) about +Y."""
    return np.array([0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2)])


def yaw_apply(angle: float, v: np.ndarray) -> np.ndarray:
    """``R_y(angle) · v`` for one vector ``[3]``."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * v[0] + s * v[2], v[1], -s * v[0] + c * v[2]])


def normalise(quats: np.ndarray) -> np.ndarray:
    """Quaternions ``[..., 4]`` divided by their norms (float64)."""
    quats = np.asarray(quats, dtype=np.float64)
    return quats / np.linalg.norm(quats, axis=-1, keepdims=True)


def exponential_step(previous: np.ndarray, current: np.ndarray, alpha: float) -> np.ndarray:
    """``normalise((1 − α)·previous + α·±current)``, ``current`` sign-aligned to ``previous``."""
    signs = np.where(np.sum(previous * current, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    mixed = (1.0 - alpha) * previous + alpha * signs * current
    return mixed / np.linalg.norm(mixed, axis=-1, keepdims=True)


def chordal_mean(quats: np.ndarray) -> np.ndarray:
    """Chordal L2 mean of x-first unit quaternions ``[N, 4]`` → ``[4]``.

    The rotation ``q`` minimising ``Σ ‖R(q) − R(q_i)‖²_F`` is the eigenvector
    of ``M = Σ q_i q_iᵀ`` with the largest eigenvalue; it does not depend on
    the signs of the ``q_i`` (``q`` and ``−q`` give the same ``q qᵀ``), so no
    sign alignment is needed.  The result is returned with ``w ≥ 0``.
    """
    q = np.asarray(quats, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != 4 or q.shape[0] == 0:
        raise SparsemocapError(f"quaternions must be [N>0, 4], got {list(q.shape)}")
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    _, vectors = np.linalg.eigh(q.T @ q)
    mean = vectors[:, -1]
    return mean if mean[3] >= 0 else -mean
