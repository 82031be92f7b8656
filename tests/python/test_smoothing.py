"""Rotation smoothing filters."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sparsemocap.smoothing import CausalRotationFilter, causal_lag_frames, zero_phase_smooth


def _ramp(n: int, rate_deg: float = 0.5) -> np.ndarray:
    angles = np.radians(rate_deg) * np.arange(n)
    return Rotation.from_rotvec(np.outer(angles, [0, 0, 1])).as_quat()[:, None, :]


def test_constant_input_is_unchanged() -> None:
    q = np.tile(Rotation.from_rotvec([0.3, -0.2, 0.1]).as_quat(), (20, 3, 1))
    f = CausalRotationFilter(0.4)
    out = np.stack([f(frame) for frame in q])
    np.testing.assert_allclose(out, q, atol=1e-12)
    np.testing.assert_allclose(zero_phase_smooth(q, 0.4), q, atol=1e-12)


def test_sign_flipped_input_is_the_same_rotation() -> None:
    q = _ramp(10)
    flipped = q.copy()
    flipped[::2] *= -1
    f, g = CausalRotationFilter(0.5), CausalRotationFilter(0.5)
    a = np.stack([f(x) for x in q])
    b = np.stack([g(x) for x in flipped])
    np.testing.assert_allclose(np.abs(np.sum(a * b, -1)), 1.0, atol=1e-12)


@pytest.mark.parametrize("alpha", [0.3, 0.6, 0.9])
def test_causal_lag_matches_formula(alpha: float) -> None:
    q = _ramp(200)
    f = CausalRotationFilter(alpha)
    out = np.stack([f(x) for x in q])[:, 0]
    angle = Rotation.from_quat(out).as_rotvec()[:, 2]
    lag = (np.radians(0.5) * np.arange(200) - angle)[100:] / np.radians(0.5)
    np.testing.assert_allclose(lag, causal_lag_frames(alpha), atol=1e-3)


def test_zero_phase_has_no_lag_on_a_ramp() -> None:
    q = _ramp(200)
    out = zero_phase_smooth(q, 0.5)[:, 0]
    angle = Rotation.from_quat(out).as_rotvec()[:, 2]
    np.testing.assert_allclose(angle[50:150], np.radians(0.5) * np.arange(50, 150), atol=1e-6)


def test_smoothing_reduces_jitter() -> None:
    rng = np.random.default_rng(0)
    noisy = Rotation.from_rotvec(rng.normal(scale=0.05, size=(300, 3))).as_quat()[:, None, :]
    out = zero_phase_smooth(noisy, 0.3)

    def jitter(q):
        return np.abs(np.diff(Rotation.from_quat(q[:, 0]).as_rotvec(), axis=0)).mean()

    assert jitter(out) < 0.5 * jitter(noisy)
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0, atol=1e-12)


def test_bad_alpha() -> None:
    with pytest.raises(ValueError):
        CausalRotationFilter(0.0)
    with pytest.raises(ValueError):
        zero_phase_smooth(_ramp(3), 1.5)
