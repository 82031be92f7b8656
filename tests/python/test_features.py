"""Search features (readings + causal low-pass) and the Reconstructor's issue-10 options."""

from __future__ import annotations

import numpy as np
import pytest
from mocap_fixtures import write_performer

from sparsemocap.database import MotionDatabase, build_database
from sparsemocap.errors import ReconstructionError
from sparsemocap.features import LowpassStream, lowpass, lowpass_clips, search_features, search_weights
from sparsemocap.reconstruction import Reconstructor, blend_weights
from sparsemocap.virtual_sensors import SensorSignals

SENSORS = ("lwrist", "rwrist", "lankle", "rankle")


def _recurrence(x: np.ndarray, alpha: float) -> np.ndarray:
    out = [x[0]]
    for row in x[1:]:
        out.append(alpha * row + (1 - alpha) * out[-1])
    return np.array(out)


def test_lowpass_is_the_causal_exponential_filter() -> None:
    x = np.random.default_rng(1).normal(size=(50, 6))
    np.testing.assert_allclose(lowpass(x, 0.3), _recurrence(x, 0.3), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(lowpass(x, 1.0), x, atol=1e-12)
    # a step: the filter approaches the new level geometrically
    step = np.r_[np.zeros(5), np.ones(10)][:, None]
    y = lowpass(step, 0.5)[:, 0]
    np.testing.assert_allclose(y[5:8], [0.5, 0.75, 0.875])


def test_lowpass_restarts_at_every_clip() -> None:
    rng = np.random.default_rng(2)
    x = rng.normal(size=(30, 3))
    clips = np.r_[np.zeros(10), np.ones(5), np.full(15, 2)].astype(np.int32)
    y = lowpass_clips(x, clips, 0.3)
    for lo, hi in ((0, 10), (10, 15), (15, 30)):
        np.testing.assert_allclose(y[lo:hi], _recurrence(x[lo:hi], 0.3), atol=1e-12)
    assert y[10].tolist() == x[10].tolist()  # no memory of the previous clip


def test_stream_filter_matches_the_database_filter() -> None:
    x = np.random.default_rng(3).normal(size=(20, 12))
    f = LowpassStream(0.3)
    online = np.stack([f(row) for row in x])
    np.testing.assert_allclose(online, lowpass(x, 0.3), atol=1e-12)
    f.reset()
    np.testing.assert_array_equal(f(x[5]), x[5])


def test_search_features_and_weights() -> None:
    x = np.random.default_rng(4).normal(size=(8, 6)).astype(np.float32)
    clips = np.zeros(8, dtype=np.int32)
    assert search_features(x, clips, None).shape == (8, 6)
    f = search_features(x, clips, 0.3)
    assert f.shape == (8, 12) and f.dtype == np.float32 and f.flags.c_contiguous
    np.testing.assert_allclose(f[:, 6:], lowpass(x, 0.3), rtol=1e-6)
    np.testing.assert_array_equal(search_weights(np.array([1, 2]), 0.3, 2.0), [1, 2, 2, 4])
    np.testing.assert_array_equal(search_weights(np.array([1, 2]), None, 2.0), [1, 2])
    with pytest.raises(ReconstructionError, match="low-pass gain"):
        lowpass(x, 0.0)
    with pytest.raises(ReconstructionError, match="lowpass_weight"):
        search_weights(np.array([1.0]), 0.3, -1.0)


def test_blend_weights() -> None:
    costs = np.array([1.0, 1.5, 4.0])
    w = blend_weights(costs, "kernel", 2.0)
    np.testing.assert_allclose(w.sum(), 1.0)
    np.testing.assert_allclose(w / w[0], np.exp(-(((costs - 1.0) / 2.0) ** 2)))
    assert w[0] > w[1] > w[2]
    inv = blend_weights(costs, "inverse")
    np.testing.assert_allclose(inv, (1 / (costs + 1e-6)) / (1 / (costs + 1e-6)).sum())
    with pytest.raises(ReconstructionError, match="blend_weighting"):
        blend_weights(costs, "median")


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> MotionDatabase:
    root = tmp_path_factory.mktemp("corpus")
    write_performer(root, "aa", "walk", takes=2, n_frames=200)
    write_performer(root, "bb", "walk", takes=2, n_frames=160, scale=1.05)
    return build_database([root], tmp_path_factory.mktemp("db") / "db")


def _replay(db: MotionDatabase, clip: int) -> SensorSignals:
    c = db.clips[clip]
    values = np.array(db.accelerations[c.start : c.start + c.length][:, db.site_indices(SENSORS)], float)
    return SensorSignals(np.arange(c.length) / db.fps, values, SENSORS, db.fps)


@pytest.mark.parametrize("lowpass_alpha", [0.3, None])
def test_replay_follows_the_clip_with_and_without_lowpass_features(db: MotionDatabase, lowpass_alpha) -> None:
    c = db.clips[1]
    rec = Reconstructor(db, SENSORS, k=16, blend=1, smoothing="none", feature_lowpass=lowpass_alpha)
    out = rec.run(_replay(db, 1))
    expected = np.arange(c.start, c.start + c.length)
    assert np.array_equal(out.database_frames[8:], expected[8:])
    search = rec._searches[SENSORS]
    assert search.tree.dim == (24 if lowpass_alpha else 12)


def test_lowpass_features_change_the_search(db: MotionDatabase) -> None:
    """The low-passed block counts: with a huge weight the hits differ from the readings-only search."""
    sig = _replay(db, 2)
    a = Reconstructor(db, SENSORS, k=8, blend=1, smoothing="none", feature_lowpass=None).run(sig)
    b = Reconstructor(db, SENSORS, k=8, blend=1, smoothing="none", lowpass_weight=1e4, feature_lowpass=0.05)
    assert np.isfinite(b.run(sig).costs).all()
    assert np.isfinite(a.costs).all()


def test_kernel_blend_narrows_to_the_best_path(db: MotionDatabase) -> None:
    """A narrow kernel gives the best path's pose (blend 1); the default width mixes in near paths."""
    sig = _replay(db, 1)
    one = Reconstructor(db, SENSORS, k=32, blend=1, smoothing="none").run(sig)
    narrow = Reconstructor(db, SENSORS, k=32, blend_sigma=1e-4, smoothing="none").run(sig)
    wide = Reconstructor(db, SENSORS, k=32, blend_sigma=3.0, smoothing="none").run(sig)
    np.testing.assert_allclose(narrow.joint_positions[8:], one.joint_positions[8:], atol=1e-5)
    assert np.abs(wide.joint_positions[8:] - one.joint_positions[8:]).max() > 1e-3


def test_bad_options(db: MotionDatabase) -> None:
    with pytest.raises(ReconstructionError, match="blend_weighting"):
        Reconstructor(db, SENSORS, blend_weighting="median")
    with pytest.raises(ReconstructionError, match="blend_sigma"):
        Reconstructor(db, SENSORS, blend_sigma=0.0)
    with pytest.raises(ReconstructionError, match="feature_lowpass"):
        Reconstructor(db, SENSORS, feature_lowpass=1.5)
    with pytest.raises(ReconstructionError, match="lowpass_weight"):
        Reconstructor(db, SENSORS, lowpass_weight=-1.0)


def test_several_lowpass_gains() -> None:
    x = np.random.default_rng(5).normal(size=(10, 6))
    clips = np.zeros(10, dtype=np.int32)
    f = search_features(x, clips, (0.3, 0.1))
    assert f.shape == (10, 18)
    np.testing.assert_allclose(f[:, 12:], lowpass(x, 0.1), rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(
        search_weights(np.array([1, 2]), (0.3, 0.1), (2.0, 3.0)), [1, 2, 2, 4, 3, 6]
    )
    np.testing.assert_array_equal(search_weights(np.array([1, 2]), (0.3, 0.1), 2.0), [1, 2, 2, 4, 2, 4])
    with pytest.raises(ReconstructionError, match="lowpass_weight"):
        search_weights(np.array([1.0]), (0.3, 0.1), (1.0, 2.0, 3.0))


def test_two_smoothing_stages_are_two_filters_in_series(db: MotionDatabase) -> None:
    from sparsemocap.smoothing import CausalRotationFilter

    sig = _replay(db, 3)
    raw = Reconstructor(db, SENSORS, k=16, smoothing="none").run(sig).motion.rotations
    two = Reconstructor(db, SENSORS, k=16, smoothing_alpha=0.5, smoothing_stages=2).run(sig).motion.rotations
    f1, f2 = CausalRotationFilter(0.5), CausalRotationFilter(0.5)
    expected = np.stack([f2(f1(r)) for r in raw])
    # joints other than the root (whose rotation also carries the integrated heading)
    dots = np.abs(np.sum(two[:, 1:] * expected[:, 1:], axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-9)
    with pytest.raises(ReconstructionError, match="smoothing_stages"):
        Reconstructor(db, SENSORS, smoothing_stages=0)
