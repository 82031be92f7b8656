"""Calibration accuracy on sessions simulated from real HDM05 takes.

For the held-out performer bd: random mounting rotations and ±50 mg biases,
MPU-6050 noise; calibrated (a) against bd's own poses (the poses held
exactly: the estimator's accuracy) and (b) against the database's standard
poses (other performers: the posture mismatch a user would have).  Reports
the recovered rotation and bias errors and the mean RMS reconstruction error
of six bd takes: perfectly mounted, mounted uncalibrated, calibrated (a),
calibrated (b).

    python bench/bench_calibration.py [--data ../shared/data] [--db DB] [--seeds 3]

Without ``--db`` a database of bk and dg (bd held out) is built in a
temporary folder.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "python"))

from calibration_fixtures import mount, noisy, own_poses, random_mounts, session

from sparsemocap.database import MotionDatabase, build_database
from sparsemocap.evaluation.metrics import evaluate_take
from sparsemocap.evaluation.protocols import prepare_test_take
from sparsemocap.reconstruction import Reconstructor
from sparsemocap.sensors.calibration import calibrate, standard_poses

SENSORS = ["lwrist", "rwrist", "lankle", "rankle"]
TAKES = [
    "squat1Reps/HDM_bd_squat1Reps_001_120.amc",
    "grabHighR/HDM_bd_grabHighR_002_120.amc",
    "sneak2StepsLStart/HDM_bd_sneak2StepsLStart_002_120.amc",
    "throwBasketball/HDM_bd_throwBasketball_001_120.amc",
    "kickLFront1Reps/HDM_bd_kickLFront1Reps_001_120.amc",
    "jogLeftCircle4StepsRstart/HDM_bd_jogLeftCircle4StepsRstart_001_120.amc",
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "shared" / "data"))
    ap.add_argument("--db", default=None)
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args()
    hdm05 = Path(args.data) / "hdm05"
    tmp = None
    if args.db is None:
        tmp = tempfile.TemporaryDirectory()
        args.db = str(Path(tmp.name) / "db")
        build_database([hdm05], args.db, exclude_performers=["bd"])
    db = MotionDatabase.open(args.db)
    ideal, _ = session(hdm05, sites=SENSORS)
    own, ref = own_poses(hdm05, SENSORS), standard_poses(db)
    takes = [prepare_test_take(hdm05 / "amc" / t, db, SENSORS) for t in TAKES]
    rec = Reconstructor(db, SENSORS)
    errors: dict[str, list[float]] = {k: [] for k in ("perfect", "mounted", "own", "database")}
    recovery = {"own": [], "database": []}
    for seed in range(args.seeds):
        rot, bias = random_mounts(len(SENSORS), 1000 + seed)
        measured = noisy(mount(ideal, rot, bias), seed)
        cals = {"own": calibrate(measured, own), "database": calibrate(measured, ref)}
        for name, cal in cals.items():
            for i, s in enumerate(SENSORS):
                c = cal.sensors[s]
                deg = float(np.degrees((c.rotation.inv() * rot[i]).magnitude()))
                recovery[name].append((s, deg, float(np.abs(c.bias - bias[i]).max())))
        for k, (truth, sig) in enumerate(takes):
            cases = {"perfect": noisy(sig, 10 + k), "mounted": noisy(mount(sig, rot, bias), 10 + k)}
            for name, cal in cals.items():
                cases[name] = cal.apply_signals(cases["mounted"])
            for name, signals in cases.items():
                rec.reset()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    result = rec.run(signals)
                errors[name].append(evaluate_take(truth, result.motion.rotations).rms_cm)
    print(f"{args.seeds} seeds x {len(SENSORS)} sensors, {len(TAKES)} bd takes, database {db.path}")
    for name, rows in recovery.items():
        by_site = {s: [] for s in SENSORS}
        for s, deg, b in rows:
            by_site[s].append((deg, b))
        text = ", ".join(
            f"{s} {max(d for d, _ in v):.2f} deg / {max(b for _, b in v):.3f} m/s^2"
            for s, v in by_site.items()
        )
        print(f"calibrated against {name} poses, worst per sensor: {text}")
    base = np.mean(errors["perfect"])
    for name, values in errors.items():
        m = float(np.mean(values))
        print(f"mean RMS {name:>9}: {m:6.2f} cm ({100 * (m / base - 1):+.1f} % vs perfectly mounted)")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
