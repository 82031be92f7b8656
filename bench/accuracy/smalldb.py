"""A small database to check a variant's robustness (issue 10, docs/accuracy.md (n)).

The database of tests/python/test_orientation.py's slow test: the HDM05
takes of bk and dg in four classes (jogLeftCircle4StepsRstart, squat1Reps,
kickLFront1Reps, grabHighR; about 3,000 frames), tested on bd's first take
of each class (performer out). Built once into ``--dir`` (default
``/tmp/accuracy-smalldb``, never the repository), then scored with the
harness's ``score`` as a one-fold LOPO protocol. Prints the mean (pooled
over frames, the harness's metric), the mean of the per-take errors (the
test's number) and every take's error; appends the run to
``bench/accuracy/results-smalldb.jsonl``.

    python bench/accuracy/smalldb.py --variant reference --run "no correction:orientation=1;orientation_local_regression=0"
    python bench/accuracy/smalldb.py --variant locreg --set sensor_weights=1,1,2,2 --set ori_weight=20 \\
        --set window=4 --run "W4 lam 10 sigma 6:lr_lam=10;lr_sigma=6"
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
CLASSES = ("jogLeftCircle4StepsRstart", "squat1Reps", "kickLFront1Reps", "grabHighR")


def small_fold(directory: Path, hdm05: Path):
    """The small database (built on first use) and its four bd takes as a harness Fold."""
    import harness

    from sparsemocap.database import MotionDatabase, build_database

    files = [p for c in CLASSES for p in sorted((hdm05 / "amc" / c).glob("HDM_*.amc"))]
    tests = [next(p for p in files if "_bd_" in p.name and c in p.name) for c in CLASSES]
    path = directory / "small4-db"
    if not (path / "manifest.json").is_file():
        build_database([p for p in files if "_bd_" not in p.name], path, jobs=1)
    db = MotionDatabase.open(path, verify=False)
    fold = harness.Fold("small4", "lopo", db, [])
    pkl = directory / "small4-takes.pkl"
    if pkl.is_file():
        with open(pkl, "rb") as fh:
            fold.takes = pickle.load(fh)
    else:
        fold.takes = harness.prepare_fold_takes(fold, tests)
        with open(pkl, "wb") as fh:
            pickle.dump(fold.takes, fh)
    return fold


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", default="locreg")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--run", action="append", default=[], metavar="LABEL:K=V;K=V")
    ap.add_argument("--dir", default="/tmp/accuracy-smalldb")
    ap.add_argument("--out", default=str(HERE / "results-smalldb.jsonl"))
    ap.add_argument(
        "--diagnose",
        action="store_true",
        help="locreg only, robust options on (e.g. lr_neff=1e-15): per take the percentiles of the fit's "
        "extrapolation d (SDs), the correction's angle and n_eff, and the before-filter error change",
    )
    args = ap.parse_args(argv)
    directory = Path(args.dir)
    directory.mkdir(parents=True, exist_ok=True)
    # the takes' simulated orientations are cached beside the database, not in the fold cache
    os.environ["ACCURACY_CACHE"] = str(directory)
    sys.path.insert(0, str(HERE))
    import harness

    from sparsemocap.evaluation.metrics import evaluate_take

    all_variants = harness.variant_registry()
    hdm05 = Path(os.environ.get("SPARSEMOCAP_HDM05", Path(os.environ["SPARSEMOCAP_DATA"]) / "hdm05"))
    fold = small_fold(directory, hdm05)
    common = dict(harness._parse_item(item) for item in args.set)
    for spec in args.run or [args.variant]:
        label, _, rest = spec.partition(":")
        options = dict(common)
        options.update(dict(harness._parse_item(x) for x in rest.split(";") if x))
        variant = all_variants[args.variant](**options)
        per_take = {}
        run_take = variant.run_take

        def recorded(fold_, take, rows, run_take=run_take, per_take=per_take, v=variant):
            out = run_take(fold_, take, rows)
            per_take[take.name] = float(evaluate_take(take.truth, out["rotations"]).rms_cm)
            if args.diagnose and getattr(v, "stats", None):
                d = np.array(v.stats["maha"])
                ang = np.degrees(np.array(v.corr_norm))
                gain = (
                    evaluate_take(take.truth, v.corr_rot).per_frame_rms_cm
                    - evaluate_take(take.truth, v.blend_rot).per_frame_rms_cm
                ).mean()
                print(
                    f"  {take.name}: d median / 90 % / 99 % {np.percentile(d, [50, 90, 99]).round(1)}, "
                    f"angle median / 90 % {np.percentile(ang, [50, 90]).round(1)} deg, "
                    f"n_eff median {np.median(v.stats['neff']):.0f}, "
                    f"before the filter corrected - blend {gain:+.2f} cm",
                    flush=True,
                )
            return out

        variant.run_take = recorded
        res = harness.score(variant, "lopo", "full", [fold])
        res.update(variant=args.variant, options=options, label=label, per_take=per_take)
        res["mean_take_cm"] = float(np.mean(list(per_take.values())))
        print(
            f"{label} {options}: {res['rms_cm']:.2f} cm pooled, {res['mean_take_cm']:.2f} mean of takes, "
            f"jitter {res['jitter']:.0f}; "
            + " ".join(f"{k} {v:.2f}" for k, v in per_take.items())
            + "".join(f" {k} {res[k]:.3g}" for k in res.get("extra_keys", [])),
            flush=True,
        )
        with open(args.out, "a") as fh:
            fh.write(json.dumps(res) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
