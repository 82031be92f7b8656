"""Tests of frame-rate conversion (:mod:`sparsemocap.resample`)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import sparsemocap.resample as resample_module
from sparsemocap.errors import SparsemocapError
from sparsemocap.resample import (
    MAX_FPS,
    MIN_FPS,
    check_output_size,
    resample,
    resample_vectors,
    resampled_length,
)
from sparsemocap.skeleton import Motion, Skeleton


def chain_skeleton(n: int) -> Skeleton:
    """A chain of ``n`` joints plus an end node, 10 cm bones."""
    names = tuple(f"j{k}" for k in range(n)) + (f"j{n - 1}_end",)
    offsets = np.zeros((n + 1, 3))
    offsets[1:, 1] = 0.1
    return Skeleton(
        names=names,
        parents=np.arange(-1, n),
        offsets=offsets,
        rotation_orders=("ZXY",) * n + ("",),
        is_end=np.arange(n + 1) == n,
    )


def make_motion(quats: np.ndarray, fps: float, translation: np.ndarray | None = None) -> Motion:
    """A clip on a chain from ``[T, J, 4]`` joint quaternions (end node added)."""
    t, j, _ = quats.shape
    rots = np.concatenate([quats, np.tile([0.0, 0, 0, 1], (t, 1, 1))], axis=1)
    if translation is None:
        translation = np.zeros((t, 3))
    return Motion(chain_skeleton(j), fps, translation, rots, name="synthetic")


def hdm05_like(n_frames: int = 481, fps: float = 120.0) -> Motion:
    """31 nodes with smooth, large sinusoidal rotations and a walking root, as
    an HDM05 take at 120 Hz."""
    t = np.arange(n_frames) / fps
    rng = np.random.default_rng(5)
    amp, freq, phase = rng.uniform(0.2, 1.5, (3, 30, 3))
    angles = amp * np.sin(2 * np.pi * freq * t[:, None, None] + 6 * phase)
    quats = Rotation.from_euler("ZXY", angles.reshape(-1, 3)).as_quat().reshape(n_frames, 30, 4)
    root = np.stack([np.sin(t), 0.9 + 0.02 * np.sin(9 * t), 1.2 * t], axis=1)
    return make_motion(quats, fps, root)


def angle_between(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    return (Rotation.from_quat(q0).inv() * Rotation.from_quat(q1)).magnitude()


# --------------------------------------------------------------------------
# resample
# --------------------------------------------------------------------------


def test_slerp_is_not_componentwise() -> None:
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    q = Rotation.from_rotvec(np.outer(np.radians([0.0, 170.0]), axis)).as_quat()
    m = make_motion(q[:, None, :], fps=1.0)
    out = resample(m, fps=4.0)
    assert out.n_frames == 5 and out.fps == 4.0
    got = out.rotations[:, 0]
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-12)
    rotvec = Rotation.from_quat(got).as_rotvec()
    np.testing.assert_allclose(
        np.degrees(np.linalg.norm(rotvec, axis=1)), [0, 42.5, 85, 127.5, 170], atol=1e-9
    )
    np.testing.assert_allclose(
        rotvec[1:] / np.linalg.norm(rotvec[1:], axis=1)[:, None], np.tile(axis, (4, 1)), atol=1e-12
    )
    # componentwise (normalised) interpolation would give another angle at 1/4
    nlerp = (0.75 * q[0] + 0.25 * q[1]) / np.linalg.norm(0.75 * q[0] + 0.25 * q[1])
    assert abs(np.degrees(Rotation.from_quat(nlerp).magnitude()) - 42.5) > 1.0


def test_slerp_takes_the_short_way_across_quaternion_signs() -> None:
    q = Rotation.from_euler("y", [[10], [30]], degrees=True).as_quat()
    q[1] *= -1  # the same rotation, other hemisphere
    out = resample(make_motion(q[:, None, :], fps=1.0), fps=2.0)
    assert np.degrees(Rotation.from_quat(out.rotations[1, 0]).magnitude()) == pytest.approx(20)
    # the sign follows the left source frame, so quaternions stay continuous
    assert np.dot(out.rotations[1, 0], q[0]) > 0


def test_120_to_30_keeps_every_fourth_frame_exactly() -> None:
    m = hdm05_like()
    out = resample(m, 30.0)
    assert out.n_frames == 121 and out.fps == 30.0
    assert np.array_equal(out.rotations, m.rotations[::4])
    assert np.array_equal(out.root_translation, m.root_translation[::4])
    assert out.skeleton is m.skeleton and out.name == m.name


def test_same_rate_is_an_exact_copy() -> None:
    m = hdm05_like(50)
    out = resample(m, 120.0)
    assert np.array_equal(out.rotations, m.rotations)
    assert np.array_equal(out.root_translation, m.root_translation)
    assert out.rotations is not m.rotations and out.fps == 120.0


def test_bvh_frame_time_rounding_counts_as_same_rate() -> None:
    m = hdm05_like(128, fps=1 / 0.0333333)  # Bandai: 30.00003 fps
    out = resample(m, 30.0)
    assert out.n_frames == 128 and out.fps == 30.0
    assert np.array_equal(out.rotations, m.rotations)
    strict = resample(m, 30.0, rate_tolerance=0.0)
    assert strict.n_frames == 127


@pytest.mark.parametrize(
    "n, src, dst, expected",
    [
        (481, 120, 30, 121),
        (480, 120, 30, 120),
        (2, 30, 120, 5),
        (100, 120, 25, 21),
        (11, 10, 30, 31),
        (1, 120, 30, 1),
        (7, 30, 30, 7),
        (10, 100, 7, 1),
        (31, 120, 29.97, 8),
    ],
)
def test_frame_count_formula(n: int, src: float, dst: float, expected: int) -> None:
    assert resampled_length(n, src, dst) == expected
    m = hdm05_like(n, fps=src)
    out = resample(m, dst)
    assert out.n_frames == expected
    assert resample_vectors(m.root_translation, src, dst).shape == (expected, 3)


def test_upsampling_is_linear_in_translation() -> None:
    t = np.arange(5) / 10.0
    m = make_motion(np.tile([0.0, 0, 0, 1], (5, 2, 1)), 10.0, np.outer(t, [1.0, -2.0, 0.5]))
    out = resample(m, 25.0)
    times = np.arange(out.n_frames) / 25.0
    np.testing.assert_allclose(out.root_translation, np.outer(times, [1.0, -2.0, 0.5]), atol=1e-14)
    np.testing.assert_allclose(out.rotations[..., 3], 1.0)


def test_single_frame_and_errors() -> None:
    m = hdm05_like(1)
    out = resample(m, 30.0)
    assert out.n_frames == 1 and out.fps == 30.0
    assert np.array_equal(out.rotations, m.rotations)
    with pytest.raises(SparsemocapError, match="without frames"):
        resample(m.slice(0, 0), 30.0)
    for bad in (0.0, -30.0, float("nan"), float("inf")):
        with pytest.raises(SparsemocapError, match="outside the supported 1-10000 Hz"):
            resample(m, bad)


@pytest.mark.parametrize(("src", "dst"), [(30.0, 1e7), (30.0, 0.05), (1e-6, 30.0), (120.0, 10_000.5)])
def test_rates_outside_the_supported_range_are_refused(src: float, dst: float) -> None:
    """Issue 13, item 2: ``build-db --fps 1e7`` and a 1e-6 Hz source are refused."""
    m = hdm05_like(5)
    m.fps = src
    with pytest.raises(SparsemocapError, match=r"(source|target) fps: .* Hz is outside the supported"):
        resample(m, dst)
    with pytest.raises(SparsemocapError, match="outside the supported"):
        resample_vectors(np.zeros((5, 3)), src, dst)
    with pytest.raises(SparsemocapError, match="outside the supported"):
        resampled_length(5, src, dst)


def test_limits_are_inclusive() -> None:
    assert resampled_length(3, MIN_FPS, MAX_FPS) == 20_001
    assert resampled_length(20_001, MAX_FPS, MIN_FPS) == 3


def test_output_that_would_not_fit_in_memory_is_refused_before_allocating() -> None:
    """A request whose output cannot fit is one error with the numbers, not a MemoryError."""
    # 1e6 frames at 1 Hz of 1000 values (a broadcast view: no memory) to 10 kHz
    # would be 1e10 frames, about 300 TiB: more than any machine has.
    values = np.broadcast_to(np.zeros(1), (1_000_000, 1000))
    with pytest.raises(SparsemocapError) as info:
        resample_vectors(values, 1.0, 10_000.0)
    text = str(info.value)
    assert "1000000 frames from 1 Hz to 10000 Hz would make 9,999,990,001 frames of 1000 values" in text
    assert "of memory available" in text and "\n" not in text
    with pytest.raises(SparsemocapError, match="would make 1,000,000,000,000 frames"):
        resample_vectors(np.zeros((9, 2)), 120, 30, n_out=10**12)


def test_memory_check_uses_what_is_available(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(resample_module, "_available_memory", lambda: 10_000)
    m = hdm05_like(121)  # 1 s at 120 Hz, 31 nodes: 127 values a frame
    with pytest.raises(SparsemocapError, match=r"resampling synthetic: 121 frames from 120 Hz to 30 Hz"):
        resample(m, 30.0)
    assert check_output_size(121, 2, 31, 120.0, 30.0) == 2  # 2 * (48 + 4*8*31) < 10,000 bytes
    monkeypatch.setattr(resample_module, "_available_memory", lambda: 1 << 40)
    assert resample(m, 30.0).n_frames == 31


@st.composite
def clips(draw: st.DrawFn) -> Motion:
    t = draw(st.integers(2, 25))
    j = draw(st.integers(1, 4))
    seed = draw(st.integers(0, 2**32 - 1))
    quats = Rotation.random(t * j, random_state=seed).as_quat().reshape(t, j, 4)
    rng = np.random.default_rng(seed)
    fps = draw(st.floats(1.0, 240.0))
    return make_motion(quats, fps, rng.normal(size=(t, 3)))


@settings(max_examples=200, deadline=None)
@given(m=clips(), dst=st.floats(1.0, 240.0))
def test_resample_properties(m: Motion, dst: float) -> None:
    out = resample(m, dst)
    n = out.n_frames
    assert n == resampled_length(m.n_frames, m.fps, dst)
    assert (n - 1) / dst <= m.duration + 1e-9 + 1e-5 * m.duration
    np.testing.assert_allclose(np.linalg.norm(out.rotations, axis=-1), 1.0, atol=1e-12)
    step = 1.0 if abs(m.fps / dst - 1) <= 1e-5 else m.fps / dst
    u = np.minimum(np.arange(n) * step, m.n_frames - 1)
    i = np.minimum(np.floor(u + 1e-9).astype(int), m.n_frames - 2)
    f = u - i
    for k in range(m.skeleton.n_nodes):
        q0, q1, q = m.rotations[i, k], m.rotations[i + 1, k], out.rotations[:, k]
        whole = angle_between(q0, q1)
        # on the geodesic between the neighbours, at the right fraction
        np.testing.assert_allclose(angle_between(q0, q), f * whole, atol=1e-5)
        np.testing.assert_allclose(angle_between(q, q1), (1 - f) * whole, atol=1e-5)
    lerp = (1 - f)[:, None] * m.root_translation[i] + f[:, None] * m.root_translation[i + 1]
    np.testing.assert_allclose(out.root_translation, lerp, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(m=clips(), factor=st.integers(2, 6))
def test_upsample_then_downsample_is_identity(m: Motion, factor: int) -> None:
    m.fps = 30.0
    up = resample(m, 30.0 * factor)
    assert up.n_frames == (m.n_frames - 1) * factor + 1
    down = resample(up, 30.0)
    assert np.array_equal(down.rotations, m.rotations)
    assert np.array_equal(down.root_translation, m.root_translation)


# --------------------------------------------------------------------------
# resample_vectors
# --------------------------------------------------------------------------


def test_vectors_linear_signal_any_shape() -> None:
    t = np.arange(37) / 120.0
    values = 3.0 + t[:, None, None] * np.arange(6.0).reshape(1, 3, 2)
    out = resample_vectors(values, 120.0, 50.0)
    assert out.shape == (resampled_length(37, 120, 50), 3, 2) and out.dtype == np.float64
    times = np.arange(out.shape[0]) / 50.0
    np.testing.assert_allclose(out, 3.0 + times[:, None, None] * np.arange(6.0).reshape(1, 3, 2), atol=1e-12)


def test_vectors_match_motion_resampling() -> None:
    m = hdm05_like(300)
    for dst in (30.0, 47.3, 200.0):
        out = resample(m, dst)
        np.testing.assert_array_equal(resample_vectors(m.root_translation, m.fps, dst), out.root_translation)


def test_vectors_n_out_and_edge_cases() -> None:
    values = np.arange(9.0)  # 1-D series at 120 Hz
    np.testing.assert_array_equal(resample_vectors(values, 120, 30), [0.0, 4.0, 8.0])
    # more samples than the source covers repeat the last one; fewer truncate
    np.testing.assert_array_equal(resample_vectors(values, 120, 30, n_out=5), [0, 4, 8, 8, 8])
    np.testing.assert_array_equal(resample_vectors(values, 120, 30, n_out=2), [0, 4])
    assert resample_vectors(values, 120, 30, n_out=0).shape == (0,)
    np.testing.assert_array_equal(resample_vectors(values, 120, 120), values)
    np.testing.assert_array_equal(resample_vectors([[1.0, 2.0]], 120, 30, n_out=3), [[1, 2]] * 3)
    with pytest.raises(SparsemocapError):
        resample_vectors(np.zeros((0, 3)), 120, 30)
    with pytest.raises(SparsemocapError):
        resample_vectors(values, 120, 0)
    with pytest.raises(SparsemocapError):
        resample_vectors(values, 120, 30, n_out=-1)


@settings(max_examples=200, deadline=None)
@given(
    t=st.integers(1, 40), src=st.floats(1.0, 500.0), dst=st.floats(1.0, 500.0), seed=st.integers(0, 2**32 - 1)
)
def test_vectors_stay_within_neighbours(t: int, src: float, dst: float, seed: int) -> None:
    values = np.random.default_rng(seed).normal(size=(t, 2))
    out = resample_vectors(values, src, dst)
    assert out.shape == (resampled_length(t, src, dst), 2)
    assert np.array_equal(out[0], values[0])
    assert (out.min(axis=0) >= values.min(axis=0) - 1e-12).all()
    assert (out.max(axis=0) <= values.max(axis=0) + 1e-12).all()


@pytest.mark.parametrize("fps", [1e7, 0.05])
def test_build_db_at_an_absurd_rate_is_refused_by_the_resampler(tmp_path, capsys, fps: float) -> None:
    """``build-db --fps 1e7`` ran unbounded: the resampling layer refuses it, nothing is written."""
    from mocap_fixtures import write_performer

    from sparsemocap.cli import main

    write_performer(tmp_path / "data", "aa", "walk", takes=1, n_frames=24)
    out = tmp_path / "db"
    assert main(["build-db", str(out), str(tmp_path / "data"), "--fps", str(fps), "-q"]) == 1
    assert not out.exists()
    err = capsys.readouterr().err
    assert "target fps" in err and "outside the supported 1-10000 Hz" in err and len(err.splitlines()) == 1
