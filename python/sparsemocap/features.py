"""Search features of the k-NN step: the raw readings and their causal low-pass.

A frame's feature vector is ``[s_t, l_t]`` per sensor set, where ``s_t`` is
the reading (specific force, ``3·S`` values) and ``l_t`` its causal
exponential low-pass ``l_t = α s_t + (1 − α) l_{t−1}`` (``l_0 = s_0``).
The same filter runs over each database clip from its first frame and over
the live stream from its first frame, so database and query features are
made alike.  The low-passed block carries what the last few hundred
milliseconds looked like (the gravity direction of each limb, the average
of a swing) and so separates candidates that one noisy reading does not.

Measured on the HDM05 folds (issue 10, ``bench/accuracy``; 4 sensors,
every third take): the nearest neighbour drops from 24.8 to 22.4 cm (leave
one performer out) and the whole method from 19.8 to 19.4 cm with α = 0.3
and the low-passed block weighted 2 (its squared distance counts twice).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .errors import ReconstructionError

__all__ = ["lowpass", "lowpass_clips", "LowpassStream", "FeatureStream", "search_features", "search_weights"]


def _check_alpha(alpha: float) -> float:
    alpha = float(alpha)
    if not 0.0 < alpha <= 1.0:
        raise ReconstructionError(f"feature low-pass gain must be in (0, 1], got {alpha}")
    return alpha


def lowpass(values: np.ndarray, alpha: float) -> np.ndarray:
    """Causal exponential low-pass of ``[T, D]`` along time, started at the first row."""
    alpha = _check_alpha(alpha)
    x = np.asarray(values, dtype=np.float64)
    out = np.empty_like(x)
    if len(x) == 0:
        return out
    state = x[0].copy()
    for t in range(len(x)):
        state += alpha * (x[t] - state)
        out[t] = state
    return out


def lowpass_clips(values: np.ndarray, clip_index: np.ndarray, alpha: float) -> np.ndarray:
    """:func:`lowpass` of ``[N, D]`` database rows, restarted at every clip.

    Rows of one clip must be contiguous and in time order (the database
    layout); a clip starts wherever ``clip_index`` changes.
    """
    alpha = _check_alpha(alpha)
    x = np.asarray(values, dtype=np.float64)
    clip = np.asarray(clip_index)
    if clip.shape != (x.shape[0],):
        raise ReconstructionError(f"clip_index must have {x.shape[0]} rows, got {list(clip.shape)}")
    out = np.empty_like(x)
    if len(x) == 0:
        return out
    starts = np.flatnonzero(np.r_[True, clip[1:] != clip[:-1]])
    ends = np.r_[starts[1:], len(x)]
    # vectorised over clips: one step per time index within the clips
    lengths = ends - starts
    state = x[starts].copy()
    for t in range(int(lengths.max())):
        live = lengths > t
        rows = starts[live] + t
        state[live] += alpha * (x[rows] - state[live])
        out[rows] = state[live]
    return out


class LowpassStream:
    """The causal low-pass of a live stream, one reading at a time."""

    def __init__(self, alpha: float) -> None:
        self.alpha = _check_alpha(alpha)
        self._state: np.ndarray | None = None

    def reset(self) -> None:
        self._state = None

    def __call__(self, reading: np.ndarray) -> np.ndarray:
        x = np.asarray(reading, dtype=np.float64)
        if self._state is None or self._state.shape != x.shape:
            self._state = x.copy()
        else:
            self._state += self.alpha * (x - self._state)
        return self._state.copy()


def _alphas(alpha: float | Sequence[float] | None) -> tuple[float, ...]:
    if alpha is None:
        return ()
    if isinstance(alpha, (int, float)):
        return (_check_alpha(alpha),)
    return tuple(_check_alpha(a) for a in alpha)


def search_features(
    raw: np.ndarray, clip_index: np.ndarray, alpha: float | Sequence[float] | None
) -> np.ndarray:
    """Database search features: the readings ``[N, 3S]``, then one block
    of their per-clip low-pass per gain in ``alpha`` (none for ``None``),
    float32, C-contiguous."""
    raw = np.asarray(raw)
    blocks = [raw] + [lowpass_clips(raw, clip_index, a) for a in _alphas(alpha)]
    return np.ascontiguousarray(np.concatenate(blocks, axis=1), dtype=np.float32)


def search_weights(
    sensor_weights: np.ndarray,
    alpha: float | Sequence[float] | None,
    lowpass_weight: float | Sequence[float],
) -> np.ndarray:
    """k-d tree weights, one per 3-column block: the sensors' weights for
    the readings, then times each low-passed block's weight (one weight, or
    one per gain of ``alpha``)."""
    w = np.asarray(sensor_weights, dtype=np.float32)
    alphas = _alphas(alpha)
    lw = np.atleast_1d(np.asarray(lowpass_weight, dtype=np.float64))
    if lw.size == 1:
        lw = np.repeat(lw, len(alphas))
    if alphas and (lw.size != len(alphas) or not np.all(np.isfinite(lw)) or np.any(lw < 0)):
        raise ReconstructionError(
            f"lowpass_weight must be {len(alphas)} finite value(s) >= 0, got {list(np.atleast_1d(lowpass_weight))}"
        )
    return np.concatenate([w] + [w * np.float32(x) for x in lw[: len(alphas)]])


class FeatureStream:
    """The search features of a live stream: per reading, the reading and
    its causal low-pass for each gain (the query side of
    :func:`search_features`)."""

    def __init__(self, alpha: float | Sequence[float] | None) -> None:
        self.filters = [LowpassStream(a) for a in _alphas(alpha)]

    def __len__(self) -> int:
        return len(self.filters)

    def __call__(self, reading: np.ndarray) -> list[np.ndarray]:
        """The low-passed readings, one per gain."""
        return [f(reading) for f in self.filters]
