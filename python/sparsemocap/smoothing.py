"""Smoothing of rotation sequences, on the sphere rather than on Euler angles.

Both filters are first-order exponential smoothers applied to unit
quaternions per joint, ``q_t = normalise((1 − α)·q_{t−1} + α·q'_t)`` with
``q'_t`` sign-aligned to ``q_{t−1}`` (normalised linear interpolation,
which follows the great circle for the small steps between frames).

* :class:`CausalRotationFilter` — live use, no look-ahead (the C++
  ``sparsemocap::Reconstructor`` runs the same filter per frame; this class
  is for callers that smooth in Python).  For a steady
  rate of rotation its lag is ``(1 − α)/α`` frames (α = 0.4, the default of the Reconstructor → 1.5 frames,
  50 ms at 30 fps).
* :func:`zero_phase_smooth` — offline: the same filter forwards and then
  backwards over the whole sequence, so the lags cancel (zero phase) at the
  price of needing the future.
"""

from __future__ import annotations

import numpy as np

from .rotations import exponential_step as _step

__all__ = ["CausalRotationFilter", "zero_phase_smooth", "causal_lag_frames"]


def causal_lag_frames(alpha: float) -> float:
    """Lag in frames of the causal filter with gain ``alpha`` for a steady rotation."""
    return (1.0 - alpha) / alpha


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
        """Filter one ``[J, 4]`` frame and return the smoothed frame."""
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
