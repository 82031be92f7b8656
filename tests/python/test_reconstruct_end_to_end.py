"""Issue 4's acceptance: a held-out HDM05 take reconstructed through the CLI.

The performer bd is excluded from the database; 4 virtual sensors are
simulated on one of bd's takes with ``sparsemocap simulate``; ``sparsemocap
reconstruct`` writes a BVH, which our reader reads back; its error under the
main metric (DESIGN.md 1.5) must be far below the mean-pose baseline.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sparsemocap.bvh import read_bvh, write_bvh
from sparsemocap.cli import main
from sparsemocap.database import MotionDatabase
from sparsemocap.evaluation import evaluate_take, mean_pose
from sparsemocap.forward_kinematics import motion_positions
from sparsemocap.mocap_files import load_motion
from sparsemocap.resample import resample

TAKE = "amc/jogLeftCircle4StepsRstart/HDM_bd_jogLeftCircle4StepsRstart_001_120.amc"


def _by_name(motion, skeleton) -> np.ndarray:
    """Rotations of ``motion`` reordered to ``skeleton``'s node order."""
    order = [motion.skeleton.index(n) for n in skeleton.names]
    return motion.rotations[:, order]


def test_bvh_of_a_real_take_round_trips_within_1mm(hdm05_dir: Path, tmp_path: Path) -> None:
    motion = load_motion(hdm05_dir / TAKE)
    write_bvh(motion, tmp_path / "take.bvh")
    back = read_bvh(tmp_path / "take.bvh")
    a = motion_positions(motion).positions
    b = motion_positions(back).positions[:, [back.skeleton.index(n) for n in motion.skeleton.names]]
    assert np.abs(a - b).max() < 1e-3


@pytest.mark.slow
def test_held_out_take_through_the_cli(
    hdm05_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db_dir, rec, out = tmp_path / "db", tmp_path / "rec.csv", tmp_path / "out.bvh"
    # a subset of classes keeps the build short; the performer bd stays out
    classes = [
        hdm05_dir / "amc" / c
        for c in ("jogLeftCircle4StepsRstart", "sneak2StepsLStart", "hopBothLegs1hops", "kickLFront1Reps")
    ]
    assert (
        main(["build-db", str(db_dir), *map(str, classes), "--exclude-performer", "bd", "-j", "2", "-q"]) == 0
    )
    assert (
        main(
            [
                "simulate",
                str(hdm05_dir / TAKE),
                "--sensors",
                "lwrist,rwrist,lankle,rankle",
                "--out",
                str(rec),
                "--fps",
                "30",
            ]
        )
        == 0
    )
    db = MotionDatabase.open(db_dir)
    assert "bd" not in db.performers
    truth = resample(load_motion(hdm05_dir / TAKE), db.fps)
    baseline = evaluate_take(truth, mean_pose(db, truth.n_frames))
    for mode in ("select", "optimise"):
        assert (
            main(
                [
                    "reconstruct",
                    "--db",
                    str(db_dir),
                    "--input",
                    str(rec),
                    "--out",
                    str(out),
                    "--mode",
                    mode,
                    "-q",
                ]
            )
            == 0
        )
        result = read_bvh(out)
        assert result.n_frames == truth.n_frames
        method = evaluate_take(truth, _by_name(result, truth.skeleton))
        capsys.readouterr()
        print(
            f"\nheld-out {Path(TAKE).stem}, {mode}: reconstruction {method.rms_cm:.2f} cm, "
            f"mean pose {baseline.rms_cm:.2f} cm, {truth.n_frames} frames"
        )
        assert method.rms_cm < 0.7 * baseline.rms_cm
