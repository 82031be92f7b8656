"""Reconstruction error and speed as one parameter of the Reconstructor varies.

    python bench/sweep_parameters.py DB_DIR TAKES_DIR --performer bd --param max_step --values 1,2,4,8
    python bench/sweep_parameters.py /tmp/db_nobd ../shared/data/hdm05 --performer bd --param k --values 16,64,256

The test takes are every take of ``--performer`` under TAKES_DIR (which must
not be in the database: leave-one-performer-out), optionally every n-th
(``--every``).  For each value the same takes are reconstructed with
virtual sensors (``evaluation.prepare_test_take``) and scored with the main
metric (``evaluation.evaluate_take``, mean over all frames).  All values run
in one process, so their timings are comparable.
"""

from __future__ import annotations

import argparse
import time

from sparsemocap.database import MotionDatabase
from sparsemocap.evaluation import check_held_out, evaluate_take, prepare_test_take, summarize
from sparsemocap.mocap_files import discover
from sparsemocap.reconstruction import Reconstructor


def _value(text: str) -> object:
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("db")
    ap.add_argument("takes")
    ap.add_argument("--performer", required=True)
    ap.add_argument("--param", required=True, help="a keyword of Reconstructor, e.g. max_step")
    ap.add_argument("--values", required=True, help="comma-separated values")
    ap.add_argument("--sensors", default="lwrist,rwrist,lankle,rankle")
    ap.add_argument("--every", type=int, default=1, help="use every n-th take")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="further fixed Reconstructor keywords",
    )
    args = ap.parse_args()
    db = MotionDatabase.open(args.db, verify=False)
    sensors = args.sensors.split(",")
    files = [f for f in discover([args.takes]) if f.performer == args.performer][:: args.every]
    check_held_out(db, files)
    prepared = [prepare_test_take(f, db, sensors) for f in files]
    fixed = {k: _value(v) for k, v in (s.split("=", 1) for s in args.set)}
    frames = sum(t.n_frames for t, _ in prepared)
    print(
        f"{len(files)} takes of {args.performer} ({frames} frames), sensors {args.sensors}, "
        f"fixed {fixed or '{}'}"
    )
    print(f"| {args.param} | mean RMS cm | reduced cm | reconstructed-frame ratio | ms/frame |")
    print("|---|---|---|---|---|")
    for value in (_value(v) for v in args.values.split(",")):
        kwargs = {**fixed, args.param: value}
        metrics, ratio_num, t0 = [], 0, time.perf_counter()
        for truth, signals in prepared:
            rec = Reconstructor(db, sensors, **kwargs)
            out = rec.run(signals)
            ratio_num += out.stats.get("reconstructed_frames", 0)
            metrics.append(evaluate_take(truth, out.motion.rotations))
        elapsed = time.perf_counter() - t0
        s = summarize(metrics)
        print(
            f"| {value} | {s.rms_cm:.2f} | {s.rms_reduced_cm:.2f} | {ratio_num / frames:.3f} | "
            f"{1e3 * elapsed / frames:.2f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
