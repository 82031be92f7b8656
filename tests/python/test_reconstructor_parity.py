"""The C++ pipeline (``sparsemocap.reconstruction.Reconstructor`` over
``_core.Reconstructor``) gives the same poses as the Python pipeline it
replaced (``bench/reference_reconstruction.py``, a frozen copy) on a real
held-out HDM05 take: select and optimise, with and without acceleration
edges, through a NaN gap that drops a sensor and brings it back.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from sparsemocap.database import MotionDatabase
from sparsemocap.evaluation import evaluate_take, prepare_test_take
from sparsemocap.reconstruction import MODES, Reconstructor

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from reference_reconstruction import Reconstructor as ReferenceReconstructor

SENSORS = ("lwrist", "rwrist", "lankle", "rankle")
ATOL = 1e-5
#: the settings of the frozen reference (the defaults before issue 10 changed
#: the features, weights, blend and smoothing), given to the C++ pipeline
REFERENCE_SETTINGS = dict(
    weights=[1.0] * 4,
    n_paths=16,
    blend=16,
    smoothing_alpha=0.4,
    smoothing_stages=1,
    feature_lowpass=[],
    blend_weighting="inverse",
    local_regression=0.0,  # the correction without orientations (session 8): the reference has none
)


@pytest.fixture(scope="module")
def take(hdm05_dir: Path, hdm05_db_without_bd: Path):
    """The database, the truth and the signals of one bd take with a gap in lankle."""
    db = MotionDatabase.open(hdm05_db_without_bd, verify=False)
    path = sorted(hdm05_dir.glob("amc/jogLeftCircle4StepsRstart/HDM_bd_*.amc"))[0]
    truth, signals = prepare_test_take(path, db, SENSORS)
    assert signals.n_frames > 45
    # 15 frames missing: held for max_gap = 5 frames, then dropped, then back
    signals.values[20:35, SENSORS.index("lankle")] = np.nan
    return db, truth, signals


def _run(cls: type, db: MotionDatabase, signals, smoothing: str | None = None, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = cls(db, SENSORS, **kw).run(signals, smoothing=smoothing)
    return out, [str(w.message) for w in caught if issubclass(w.category, UserWarning)]


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("accel_edges", [True, False])
def test_same_poses_as_the_python_pipeline(take, mode: str, accel_edges: bool) -> None:
    db, truth, signals = take
    ref, ref_warnings = _run(
        ReferenceReconstructor, db, signals, mode=mode, reconstruct_accelerations=accel_edges
    )
    new, new_warnings = _run(
        Reconstructor, db, signals, mode=mode, accel_edges=accel_edges, k=256, **REFERENCE_SETTINGS
    )

    np.testing.assert_allclose(new.motion.rotations, ref.motion.rotations, atol=ATOL, rtol=0)
    np.testing.assert_allclose(new.motion.root_translation, ref.motion.root_translation, atol=ATOL, rtol=0)
    np.testing.assert_allclose(new.joint_positions, ref.joint_positions, atol=ATOL, rtol=0)
    assert np.array_equal(new.database_frames, ref.database_frames)
    np.testing.assert_allclose(new.costs, ref.costs, rtol=1e-9)
    assert np.array_equal(new.reconstructed, ref.reconstructed)
    assert new.sensors == ref.sensors == SENSORS
    # the gap dropped lankle once, with the same warning
    assert len(new_warnings) == 1 and "lankle" in new_warnings[0]
    assert new_warnings == ref_warnings
    counters = [k for k in ref.stats if not k.endswith("seconds_per_frame")]
    assert {k: new.stats[k] for k in counters} == {k: ref.stats[k] for k in counters}
    if not accel_edges:
        assert new.stats["reconstructed_frames"] == 0
    # the metric the paper's experiments report, within rounding
    m_ref = evaluate_take(truth, ref.motion.rotations)
    m_new = evaluate_take(truth, new.motion.rotations)
    assert m_new.rms_cm == pytest.approx(m_ref.rms_cm, abs=1e-3)


def test_push_and_offline_smoothing_match(take) -> None:
    db, _truth, signals = take
    ref = ReferenceReconstructor(db, SENSORS, k=64)
    new = Reconstructor(db, SENSORS, k=64, **REFERENCE_SETTINGS)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # either class of SensorDroppedWarning
        for t in range(signals.n_frames):
            a, b = ref.push(signals.values[t]), new.push(signals.values[t])
            np.testing.assert_allclose(b.rotations, a.rotations, atol=ATOL, rtol=0)
            np.testing.assert_allclose(b.root_translation, a.root_translation, atol=ATOL, rtol=0)
            np.testing.assert_allclose(b.joint_positions, a.joint_positions, atol=ATOL, rtol=0)
            assert np.array_equal(b.database_frames, a.database_frames)
            assert (b.cost, b.path_length, b.reconstructed, b.sensors) == (
                a.cost,
                a.path_length,
                a.reconstructed,
                a.sensors,
            )
    assert new.stats["frames"] == ref.stats["frames"]
    for smoothing in ("zero-phase", "none", "causal"):
        ref.reset()
        new.reset()
        a, _ = _run(lambda *_a, **_k: ref, db, signals, smoothing=smoothing)
        b, _ = _run(lambda *_a, **_k: new, db, signals, smoothing=smoothing)
        np.testing.assert_allclose(b.motion.rotations, a.motion.rotations, atol=ATOL, rtol=0)
