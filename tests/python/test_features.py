"""The Reconstructor's issue-10 settings (C++ pipeline): low-pass search
features, kernel blend weights, ankle weights, smoothing stages."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mocap_fixtures import build_two_walkers

from sparsemocap.database import MotionDatabase, build_database
from sparsemocap.errors import ReconstructionError
from sparsemocap.evaluation.experiments import prepare_takes
from sparsemocap.evaluation.metrics import evaluate_take
from sparsemocap.reconstruction import (
    SENSOR_COUNT_SETTINGS,
    Reconstructor,
    ReconstructorConfig,
    sensor_count_defaults,
)
from sparsemocap.smoothing import CausalRotationFilter
from sparsemocap.virtual_sensors import SensorSignals

SENSORS = ("lwrist", "rwrist", "lankle", "rankle")


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> MotionDatabase:
    return build_two_walkers(tmp_path_factory.mktemp("corpus"), tmp_path_factory.mktemp("db") / "db")


def _replay(db: MotionDatabase, clip: int) -> SensorSignals:
    c = db.clips[clip]
    values = np.array(db.accelerations[c.start : c.start + c.length][:, db.site_indices(SENSORS)], float)
    return SensorSignals(np.arange(c.length) / db.fps, values, SENSORS, db.fps)


def test_defaults() -> None:
    cfg = ReconstructorConfig()
    assert list(cfg.feature_lowpass) == [0.3, 0.1] and cfg.lowpass_weight == 2.0
    assert cfg.blend_weighting == "kernel" and cfg.blend_sigma == 3.0
    assert cfg.smoothing_stages == 2 and cfg.smoothing_alpha == 0.5
    assert cfg.k == 1024 and cfg.blend == 64 and cfg.graph.n_paths == 64
    assert list(cfg.effective().weights) == [1.0, 1.0, 2.0, 2.0]  # the ankles weigh 2


@pytest.mark.parametrize("lowpass", [[0.3, 0.1], [0.3], []])
def test_replay_follows_the_clip_with_and_without_lowpass_features(db: MotionDatabase, lowpass) -> None:
    """An exact replay: the readings and their low-passes equal the clip's own
    features (database filter per clip, stream filter from the first frame)."""
    c = db.clips[1]
    rec = Reconstructor(db, SENSORS, k=16, blend=1, smoothing="none", feature_lowpass=lowpass)
    out = rec.run(_replay(db, 1))
    expected = np.arange(c.start, c.start + c.length)
    assert np.array_equal(out.database_frames[8:], expected[8:])
    np.testing.assert_allclose(out.costs[8:], 0.0, atol=1e-3)


def test_lowpass_features_enter_the_search(db: MotionDatabase) -> None:
    """A replay that starts mid-clip: the stream's low-pass starts at that
    reading, the clip's has the clip's past, so the low-passed block adds
    distance at the first frames and none once both have forgotten the start."""
    c = db.clips[2]
    sig = _replay(db, 2)
    assert c.length >= 36
    late = SensorSignals(sig.times[10:] - sig.times[10], sig.values[10:], SENSORS, db.fps)
    plain = Reconstructor(db, SENSORS, k=16, blend=1, smoothing="none", feature_lowpass=[]).run(late)
    low = Reconstructor(db, SENSORS, k=16, blend=1, smoothing="none", feature_lowpass=[0.3]).run(late)
    assert low.costs[1] > plain.costs[1] + 1e-3
    # the extra distance fades as (1 - 0.3) per frame: the two low-passes forget their start
    tail = low.costs[-8:]
    assert np.all(np.diff(tail) < 0) and tail[-1] < 5e-3
    np.testing.assert_allclose(tail[1:] / tail[:-1], 0.7, atol=0.02)
    assert np.array_equal(low.database_frames[-8:], np.arange(c.start + 10, c.start + c.length)[-8:])


def test_kernel_blend_narrows_to_the_best_path(db: MotionDatabase) -> None:
    """A narrow kernel gives the best path's pose (blend 1); the default width mixes in near paths."""
    sig = _replay(db, 1)
    one = Reconstructor(db, SENSORS, k=32, blend=1, smoothing="none").run(sig)
    narrow = Reconstructor(db, SENSORS, k=32, blend_sigma=1e-4, smoothing="none").run(sig)
    wide = Reconstructor(db, SENSORS, k=32, blend_sigma=3.0, smoothing="none").run(sig)
    inverse = Reconstructor(db, SENSORS, k=32, blend_weighting="inverse", smoothing="none").run(sig)
    np.testing.assert_allclose(narrow.joint_positions[8:], one.joint_positions[8:], atol=1e-5)
    assert np.abs(wide.joint_positions[8:] - one.joint_positions[8:]).max() > 1e-3
    # 1/cost with an exact match (cost ~0) is dominated by the best path too
    np.testing.assert_allclose(inverse.joint_positions[8:], one.joint_positions[8:], atol=1e-3)


def test_two_smoothing_stages_are_two_filters_in_series(db: MotionDatabase) -> None:
    sig = _replay(db, 3)
    raw = Reconstructor(db, SENSORS, k=16, smoothing="none").run(sig).motion.rotations
    two = Reconstructor(db, SENSORS, k=16, smoothing_alpha=0.5, smoothing_stages=2).run(sig).motion.rotations
    f1, f2 = CausalRotationFilter(0.5), CausalRotationFilter(0.5)
    expected = np.stack([f2(f1(r)) for r in raw])
    # joints other than the root (whose rotation also carries the integrated heading)
    dots = np.abs(np.sum(two[:, 1:] * expected[:, 1:], axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-9)


def test_bad_options(db: MotionDatabase) -> None:
    with pytest.raises(ReconstructionError, match="blend_weighting"):
        Reconstructor(db, SENSORS, blend_weighting="median")
    with pytest.raises(ReconstructionError, match="blend_sigma"):
        Reconstructor(db, SENSORS, blend_sigma=0.0)
    with pytest.raises(ReconstructionError, match="feature_lowpass"):
        Reconstructor(db, SENSORS, feature_lowpass=[1.5])
    with pytest.raises(ReconstructionError, match="lowpass_weight"):
        Reconstructor(db, SENSORS, lowpass_weight=-1.0)
    with pytest.raises(ReconstructionError, match="smoothing_stages"):
        Reconstructor(db, SENSORS, smoothing_stages=0)


def test_spread_adaptive_smoothing(db: MotionDatabase) -> None:
    """smoothing_spread lowers the filter's gain by the blended paths' spread: one path (no
    spread) or a huge scale leaves the plain filter; a small scale smooths more."""
    sig = _replay(db, 3)
    plain = Reconstructor(db, SENSORS, k=16).run(sig).motion.rotations
    one = Reconstructor(db, SENSORS, k=16, blend=1).run(sig).motion.rotations
    one_adaptive = Reconstructor(db, SENSORS, k=16, blend=1, smoothing_spread=0.01).run(sig).motion.rotations
    np.testing.assert_array_equal(one_adaptive, one)  # d = 0: the gain is smoothing_alpha exactly
    huge = Reconstructor(db, SENSORS, k=16, smoothing_spread=1e6).run(sig).motion.rotations
    np.testing.assert_allclose(huge, plain, atol=1e-9)
    tight = Reconstructor(db, SENSORS, k=16, smoothing_spread=0.01).run(sig).motion.rotations
    assert np.abs(tight - plain).max() > 1e-3

    def shake(r: np.ndarray) -> float:  # mean |third difference| of the non-root rotations
        return float(np.abs(np.diff(r[:, 1:], n=3, axis=0)).mean())

    assert shake(tight) < shake(plain)
    with pytest.raises(ReconstructionError, match="smoothing_spread"):
        Reconstructor(db, SENSORS, smoothing_spread=-1.0)


@pytest.mark.parametrize(
    ("sensors", "expected"),
    [
        (("rwrist",), (0.6, 3, 0.3, 2.0)),
        (("lwrist", "rwrist"), (0.5, 2, 0.3, 2.0)),
        (SENSORS, (0.5, 2, 0.0, 3.0)),
    ],
)
def test_the_output_filter_follows_the_number_of_sensors(db: MotionDatabase, sensors, expected) -> None:
    """1-2 sensors smooth more by default (the jitter target of issue 10) and
    blend with a narrower kernel; a setting given explicitly wins, one field
    at a time."""

    def fields(c: ReconstructorConfig) -> tuple:
        return (c.smoothing_alpha, c.smoothing_stages, c.smoothing_spread, c.blend_sigma)

    cfg = Reconstructor(db, list(sensors), k=16).config
    assert fields(cfg) == pytest.approx(expected)
    assert sensor_count_defaults(len(sensors)) == dict(zip(SENSOR_COUNT_SETTINGS, expected, strict=True))
    same = ReconstructorConfig.for_sensors(list(sensors))
    assert fields(same) == pytest.approx(expected)
    assert list(same.sensors) == list(sensors)
    given = Reconstructor(db, list(sensors), k=16, smoothing_alpha=0.9, blend_sigma=5.0).config
    assert (given.smoothing_alpha, given.blend_sigma) == (0.9, 5.0)
    assert (given.smoothing_stages, given.smoothing_spread) == pytest.approx(expected[1:3])
    # a config handed in is used as it is
    handed = ReconstructorConfig()
    handed.sensors, handed.k = list(sensors), 16
    assert Reconstructor(db, config=handed).config.smoothing_spread == 0.0


@pytest.mark.slow
def test_one_and_two_sensor_filters_lower_the_jitter_on_held_out_hdm05_takes(
    hdm05_dir: Path, tmp_path: Path
) -> None:
    """Performer out on real data (database of bk and dg in three classes,
    three takes of bd): the 1- and 2-sensor defaults shake less than the
    filter of 4 sensors, at about the same error."""
    classes = ("jogLeftCircle4StepsRstart", "kickLFront1Reps", "throwBasketball")
    files = [p for c in classes for p in sorted((hdm05_dir / "amc" / c).glob("HDM_*.amc"))]
    db = build_database([p for p in files if "_bd_" not in p.name], tmp_path / "db", jobs=2)
    tests = [next(p for p in files if "_bd_" in p.name and c in p.name) for c in classes]
    four = {k: v for k, v in sensor_count_defaults(4).items() if k.startswith("smoothing")}
    for sensors in (["rwrist"], ["lwrist", "rwrist"]):
        takes = prepare_takes(tests, db, sensors)
        result = {}
        for label, filt in (("default", {}), ("four", four)):
            rec = Reconstructor(db, sensors, **filt)
            metrics = []
            for take in takes:
                rec.reset()
                metrics.append(evaluate_take(take.truth, rec.run(take.signals).motion.rotations))
            frames = np.array([m.n_frames for m in metrics], float)
            result[label] = (
                float(np.average([m.rms_cm for m in metrics], weights=frames)),
                float(np.average([m.jitter_reconstructed for m in metrics], weights=frames)),
            )
        (err, jit), (err4, jit4) = result["default"], result["four"]
        # measured: 1 sensor 20.89 cm / 132 m/s^3 against 20.67 / 184; 2 sensors
        # 19.30 / 130 against 19.27 / 140 (the full folds: docs/accuracy.md (o))
        assert jit < (0.8 if len(sensors) == 1 else 0.97) * jit4, (sensors, result)
        assert err < err4 + 0.5, (sensors, result)
