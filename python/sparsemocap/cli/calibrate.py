"""``sparsemocap calibrate``: bias and mounting rotation of each sensor from a
recording of three still poses (docs/calibration.md)."""

from __future__ import annotations

import argparse
import json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate",
        help="estimate each sensor's bias and mounting rotation from a calibration recording",
        description="Estimate, per sensor, the accelerometer bias and the mounting rotation between "
        "the sensor and the database's virtual sensor frame, from a recording in which the wearer "
        "holds still, in this order, for about 3 s each: standing with the arms hanging, lying on "
        "the back, lying face down (see docs/calibration.md). The reference poses are taken from "
        "the database. Writes a JSON file for 'sparsemocap stream --calibration'.",
    )
    p.add_argument("--db", required=True, metavar="DB_DIR", help="motion database directory")
    p.add_argument("--input", required=True, metavar="REC", help="calibration recording (.csv or .npz)")
    p.add_argument("--out", required=True, metavar="CAL.json", help="calibration file to write")
    p.add_argument(
        "--threshold",
        type=float,
        default=0.3,
        help="stillness: largest standard deviation of any axis over 0.5 s, m/s^2 (default: 0.3)",
    )
    p.add_argument("--min-duration", type=float, default=1.5, help="shortest still hold, s (default: 1.5)")
    p.add_argument("--quiet", "-q", action="store_true", help="print no summary")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..database import MotionDatabase
    from ..recording import read_recording
    from ..sensors.calibration import calibrate, standard_poses

    db = MotionDatabase.open(args.db)
    recording = read_recording(args.input)
    cal = calibrate(recording, standard_poses(db), threshold=args.threshold, min_duration=args.min_duration)
    cal.metadata["database"] = str(db.path)
    cal.save(args.out)
    if not args.quiet:
        summary = {
            "out": args.out,
            "poses": list(cal.poses),
            "segments_s": [[a / recording.fps, b / recording.fps] for a, b in json.loads(cal.metadata["segments"])],
            "sensors": {
                s: {"residual": round(c.residual, 4), "observability": c.observability,
                    "bias": [round(float(v), 4) for v in c.bias]}
                for s, c in cal.sensors.items()
            },
        }  # fmt: skip
        print(json.dumps(summary, indent=2))
    return 0
