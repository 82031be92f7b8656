"""bench/accuracy/harness.py's per-class figures (the jitter target "in every table")."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sparsemocap.evaluation.metrics import evaluate_take, summarize
from sparsemocap.mocap_files import load_motion
from sparsemocap.resample import resample

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench" / "accuracy"))
from harness import jitter_misses, parse_run, per_class


def _metrics(hdm05_dir: Path, motion_class: str, noise_deg: float, seed: int, take: int = 0):
    """A take of the class evaluated against itself with per-frame root rotation noise."""
    amc = sorted((hdm05_dir / "amc" / motion_class).glob("HDM_bd_*.amc"))[take]
    truth = resample(load_motion(amc), 30.0)
    rot = truth.rotations.copy()
    if noise_deg > 0:
        rng = np.random.default_rng(seed)
        kick = Rotation.from_rotvec(np.deg2rad(noise_deg) * rng.standard_normal((truth.n_frames, 3)))
        rot[:, 0] = (kick * Rotation.from_quat(rot[:, 0])).as_quat()
    m = evaluate_take(truth, rot, name=amc.stem)
    m.motion_class = motion_class
    return m


def test_per_class_pools_each_class_alone_and_flags_the_shaking_one(hdm05_dir: Path) -> None:
    calm = [_metrics(hdm05_dir, "grabHighR", 0.0, 0), _metrics(hdm05_dir, "grabHighR", 0.0, 1, take=1)]
    shaking = [_metrics(hdm05_dir, "squat1Reps", 5.0, 2)]
    table = per_class(calm + shaking)
    assert sorted(table) == ["grabHighR", "squat1Reps"]
    for cls, group in (("grabHighR", calm), ("squat1Reps", shaking)):
        s = summarize(group)
        assert table[cls]["rms_cm"] == pytest.approx(s.rms_cm)
        assert table[cls]["jitter"] == pytest.approx(s.jitter_reconstructed)
        assert table[cls]["jitter_truth"] == pytest.approx(s.jitter_truth)
        assert table[cls]["frames"] == s.n_frames
    # a root wobble of 5 degrees a frame shakes every point far beyond the truth's jitter
    assert table["squat1Reps"]["jitter"] > 2 * table["squat1Reps"]["jitter_truth"]
    assert table["grabHighR"]["jitter"] < 2 * table["grabHighR"]["jitter_truth"]
    s = summarize(calm + shaking)
    res = {"jitter": s.jitter_reconstructed, "jitter_truth": s.jitter_truth, "per_class": table}
    misses = jitter_misses(res)
    assert any(m.startswith("squat1Reps ") for m in misses)
    assert not any(m.startswith("grabHighR ") for m in misses)


def test_parse_run_reads_labels_and_typed_options() -> None:
    """The --run syntax (also bench_latency.py's --config): label, then
    key=value pairs read as int, float, bool / None, comma lists or text."""
    label, options = parse_run(
        "s7 defaults:k=512;local_regression=0.5;mirror=True;augment=0.8,1.25;scorer=kernel"
    )
    assert label == "s7 defaults"
    assert options == {
        "k": 512,
        "local_regression": 0.5,
        "mirror": True,
        "augment": [0.8, 1.25],
        "scorer": "kernel",
    }
    assert parse_run("plain") == ("plain", {})
