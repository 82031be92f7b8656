"""Research harness of issue 10: score reconstruction variants on the HDM05 folds.

Folds (never select on a test take: every variant is scored on the same
held-out takes, and a setting is chosen only by comparing whole-fold means):

* ``lopo`` — leave one performer out over bd / bk / dg: per performer the
  database built without them (``ExperimentRunner`` fold databases, cached
  in ``--cache``).
* ``loto`` — leave one take out: the database of every take, each test take
  searched without its own clip (the rows of its clip are left out of the
  k-d tree; graph and poses use the whole database's arrays with the global
  row numbers, which is what ``subset_database`` gives up to renumbering).

Subsets: ``screen`` = every third take of each performer (in the order of
``discover``), ``full`` = all 189 takes.

Every run reports, besides the variant's error (the project's metric,
``evaluation.metrics.evaluate_take``, pooled over frames) and jitter, the
oracle floor of the same database rows and the *best-of-k*: per frame the
hit among the variant's k-NN hits closest to the truth (so the distance
between what the search offers and what the variant picks is always
visible), and the single-frame nearest neighbour of the variant's features.

    python bench/accuracy/harness.py --variant default --protocol lopo loto --subset screen
    python bench/accuracy/harness.py --variant default --set blend=8 --set alpha_out=0.3

Results are appended to ``bench/accuracy/results.jsonl`` (one line per run).
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sparsemocap.database import MotionDatabase
from sparsemocap.evaluation.baselines import RetargetedPoses
from sparsemocap.evaluation.experiments import ExperimentRunner, prepare_takes
from sparsemocap.evaluation.metrics import evaluate_take, heading_frame_positions, summarize
from sparsemocap.skeleton import Motion

DATA = os.environ.get("SPARSEMOCAP_HDM05", "/work/shared/data/hdm05")
CACHE = os.environ.get("ACCURACY_CACHE", "/tmp/accuracy-cache")
SENSORS = ("lwrist", "rwrist", "lankle", "rankle")
HERE = Path(__file__).resolve().parent


@dataclass(eq=False)
class Take:
    """A held-out take: truth at the database rate and every site's readings."""

    name: str
    performer: str
    motion_class: str
    source: str
    truth: Motion
    values: np.ndarray  # [T, n_sites, 3] specific force, every database site
    site_names: tuple[str, ...]
    orientations: np.ndarray | None = None  # [T, n_sites, 4] sensor -> world (simulated), if any
    oracle_cm: np.ndarray | None = None  # [T] oracle floor per frame
    truth_vectors: np.ndarray | None = None  # [T, 3E] heading-frame evaluated points

    @property
    def n_frames(self) -> int:
        return self.truth.n_frames

    def readings(self, sensors) -> np.ndarray:
        idx = [self.site_names.index(s) for s in sensors]
        return self.values[:, idx]


@dataclass(eq=False)
class Fold:
    """A database and the takes tested against it."""

    name: str
    protocol: str
    db: MotionDatabase
    takes: list[Take]
    poses: dict = field(default_factory=dict)  # skeleton key -> RetargetedPoses of the whole db
    cache: dict = field(default_factory=dict)  # per-fold memo for variants (features, trees)

    def rows_for(self, take: Take) -> np.ndarray | None:
        """Database rows the take may use: all (lopo) or all but its own clip (loto)."""
        if self.protocol == "lopo":
            return None
        own = [
            i
            for i, c in enumerate(self.db.clips)
            if c.name == take.name or (c.source and str(Path(c.source).resolve()) == take.source)
        ]
        return np.flatnonzero(~np.isin(np.asarray(self.db.clip_index), own))

    def poses_for(self, take: Take) -> RetargetedPoses:
        sk = take.truth.skeleton
        key = (sk.names, sk.offsets.tobytes())
        if key not in self.poses:
            self.poses[key] = RetargetedPoses(self.db, sk, "all")
        return self.poses[key]


def _prepare(db: MotionDatabase, files) -> list[Take]:
    out = []
    for p in prepare_takes(files, db):
        s = p.signals
        ori = getattr(s, "orientations", None)
        out.append(
            Take(
                p.name,
                p.performer,
                p.motion_class,
                p.source,
                p.truth,
                np.asarray(s.values, dtype=np.float64),
                tuple(s.sites),
                None if ori is None else np.asarray(ori, dtype=np.float64),
            )
        )
    return out


def prepare_fold_takes(fold: Fold, files) -> list[Take]:
    """The fold's test takes from ``files``, each with its per-frame oracle over
    the rows it may use and its heading-frame evaluated points."""
    takes = _prepare(fold.db, files)
    for take in takes:
        poses = fold.poses_for(take)
        rows = fold.rows_for(take)
        mask = None
        if rows is not None:
            mask = np.zeros(fold.db.n_frames, dtype=bool)
            mask[rows] = True
        _, take.oracle_cm = poses.query(take.truth, mask)
        take.truth_vectors = heading_frame_positions(
            take.truth.skeleton, take.truth.rotations, poses.nodes
        ).reshape(take.n_frames, -1)
    return takes


class _TakeUnpickler(pickle.Unpickler):
    """Reads a cache written by this module run as a script (``__main__.Take``)
    from any importer (compare_results.py, smalldb.py)."""

    def find_class(self, module: str, name: str):
        if module == "__main__" and name in ("Take",):
            return globals()[name]
        return super().find_class(module, name)


def load_folds(protocol: str, cache: str = CACHE) -> list[Fold]:
    """The folds of a protocol with prepared takes and per-frame oracle (cached as pickles)."""
    runner = ExperimentRunner([DATA], "lopo" if protocol == "lopo" else "loto", cache=cache, jobs=1)
    folds = []
    if protocol == "lopo":
        groups = [(f.name, runner.database_path(f.name), f.test) for f in runner.folds]
    else:
        path = runner.database_path(runner.folds[0].name)
        groups = [("all", path, tuple(f for fold in runner.folds for f in fold.test))]
    for name, path, files in groups:
        db = MotionDatabase.open(path, verify=False)
        pkl = Path(cache) / f"takes-{protocol}-{name}-{Path(path).name}.pkl"
        fold = Fold(name, protocol, db, [])
        if pkl.is_file():
            with open(pkl, "rb") as fh:
                fold.takes = _TakeUnpickler(fh).load()
        else:
            fold.takes = prepare_fold_takes(fold, files)
            with open(pkl, "wb") as fh:
                pickle.dump(fold.takes, fh)
        folds.append(fold)
    return folds


def attach_orientations(fold: Fold, cache: str = CACHE) -> None:
    """Simulated sensor orientations of the fold's takes, ``take.orientations``
    [T, n_sites, 4]: every site's sensor-to-heading-frame rotation computed
    exactly as the database's ``site_orientations`` (``database.clip_arrays``
    of the source take).  The hip heading they are expressed in cancels in
    every feature the variants make of them (relative to a sensor's heading)."""
    if all(t.orientations is not None for t in fold.takes):
        return
    from sparsemocap.database import clip_arrays
    from sparsemocap.mocap_files import load_motion

    pkl = Path(cache) / f"ori-{fold.protocol}-{fold.name}-{Path(fold.db.path).name}.pkl"
    if pkl.is_file():
        with open(pkl, "rb") as fh:
            table = pickle.load(fh)
    else:
        table = {}
        for take in fold.takes:
            arr = clip_arrays(
                load_motion(take.source), fps=fold.db.fps, step=fold.db.manifest.get("sensor_step")
            )
            ori = np.asarray(arr.arrays["site_orientations"], dtype=np.float64)
            assert ori.shape[0] == take.n_frames, (take.name, ori.shape, take.n_frames)
            table[take.name] = ori
        with open(pkl, "wb") as fh:
            pickle.dump(table, fh)
    for take in fold.takes:
        take.orientations = table[take.name]


def subset(takes: list[Take], which: str) -> list[Take]:
    """``full``: all; ``screen``: every third take of each performer."""
    if which == "full":
        return list(takes)
    out = []
    for perf in sorted({t.performer for t in takes}):
        out += [t for t in takes if t.performer == perf][::3]
    return out


def best_of_k_cm(fold: Fold, take: Take, hits: np.ndarray) -> np.ndarray:
    """Per frame, the RMS error (cm) of the hit closest to the truth."""
    poses = fold.poses_for(take)
    assert poses.rows.size == fold.db.n_frames
    out = np.empty(take.n_frames)
    e = poses.nodes.size
    for t in range(take.n_frames):
        d = poses.vectors[hits[t]] - take.truth_vectors[t]
        out[t] = np.sqrt(np.min(np.einsum("kd,kd->k", d, d)) / e) * 100.0
    return out


def filter_lag_ms(make_filter, takes: list[Take], fps: float, max_shift: int = 10) -> float:
    """Lag of a live output filter, ms: the filter run over the *true* local
    rotations of ``takes``; the delay (frames, parabolic refinement) that
    best aligns the filtered heading-frame positions with the truth's."""
    num = np.zeros(max_shift + 1)
    den = np.zeros(max_shift + 1)
    for take in takes:
        f = make_filter()
        if f is None:
            return 0.0
        rot = take.truth.rotations
        filtered = np.stack([f(r) for r in rot])
        nodes = np.arange(1, rot.shape[1])
        a = heading_frame_positions(take.truth.skeleton, filtered, nodes)
        b = heading_frame_positions(take.truth.skeleton, rot, nodes)
        for sft in range(max_shift + 1):
            if sft < len(a):
                d = a[sft:] - b[: len(b) - sft]
                num[sft] += np.sum(d * d)
                den[sft] += d.shape[0]
    err = num / np.maximum(den, 1)
    i = int(np.argmin(err))
    frac = 0.0
    if 0 < i < max_shift:
        y0, y1, y2 = err[i - 1], err[i], err[i + 1]
        denom = y0 - 2 * y1 + y2
        frac = 0.5 * (y0 - y2) / denom if denom > 0 else 0.0
    return (i + frac) / fps * 1000.0


def score(variant, protocol: str, which: str, folds: list[Fold] | None = None, log=print) -> dict:
    """Run ``variant`` on the protocol's (subset of) takes; pooled and per-performer numbers."""
    folds = folds if folds is not None else load_folds(protocol)
    t0 = time.perf_counter()
    metrics, oracle, bestk, nn, extra = [], [], [], [], {}
    for fold in folds:
        variant.prepare_fold(fold)
        for take in subset(fold.takes, which):
            rows = fold.rows_for(take)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                out = variant.run_take(fold, take, rows)
            m = evaluate_take(take.truth, out["rotations"], name=take.name)
            m.performer = take.performer  # for the per-fold table
            m.motion_class = take.motion_class  # for the per-class table
            metrics.append(m)
            oracle.append(take.oracle_cm)
            if out.get("hits") is not None:
                bestk.append(best_of_k_cm(fold, take, out["hits"]))
                nn_rot = fold.db.rotations[out["hits"][:, 0]].astype(np.float64)
                nn.append(evaluate_take(take.truth, nn_rot).per_frame_rms_cm)
            for key, value in out.get("extra", {}).items():
                extra.setdefault(key, []).append(value)
    s = summarize(metrics)
    if hasattr(variant, "make_filter"):
        lag_takes = subset(folds[0].takes, "screen")[:12]
        extra["lag_ms"] = [filter_lag_ms(variant.make_filter, lag_takes, folds[0].db.fps)]
    per_perf = {}
    for perf in sorted({m.performer for m in metrics}):
        per_perf[perf] = summarize([m for m in metrics if m.performer == perf]).rms_cm
    res = {
        "protocol": protocol,
        "subset": which,
        "rms_cm": s.rms_cm,
        "reduced_cm": s.rms_reduced_cm,
        "jitter": s.jitter_reconstructed,
        "jitter_truth": s.jitter_truth,
        "oracle_cm": float(np.concatenate(oracle).mean()),
        "best_of_k_cm": float(np.concatenate(bestk).mean()) if bestk else None,
        "nn_cm": float(np.concatenate(nn).mean()) if nn else None,
        "per_performer": per_perf,
        "per_class": per_class(metrics),
        "frames": s.n_frames,
        "takes": s.n_takes,
        "seconds": time.perf_counter() - t0,
    }
    for key, values in extra.items():  # per-take scalars, or per-frame arrays pooled over frames
        res[key] = float(np.mean(np.concatenate([np.atleast_1d(v) for v in values])))
    res["extra_keys"] = sorted(extra)
    return res


def per_class(metrics: list) -> dict[str, dict[str, float]]:
    """Per motion class (the take's class from its file name, as the paper's
    Fig. 4): error, jitter of the output and of the truth over the class's
    frames, and the frame count, pooled as :func:`summarize` pools."""
    out = {}
    for cls in sorted({m.motion_class for m in metrics}):
        s = summarize([m for m in metrics if m.motion_class == cls])
        out[cls] = {
            "rms_cm": s.rms_cm,
            "jitter": s.jitter_reconstructed,
            "jitter_truth": s.jitter_truth,
            "frames": s.n_frames,
        }
    return out


def jitter_misses(res: dict, factor: float = 2.0) -> list[str]:
    """The classes (and ``all``) whose jitter is above ``factor`` times the truth's."""
    rows = {"all": {"jitter": res["jitter"], "jitter_truth": res["jitter_truth"]}}
    rows.update(res.get("per_class", {}))
    return [
        f"{name} {r['jitter']:.0f}/{factor * r['jitter_truth']:.0f}"
        for name, r in rows.items()
        if r["jitter"] > factor * r["jitter_truth"]
    ]


def _parse_value(text: str):
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    if text in ("True", "False", "None"):
        return {"True": True, "False": False, "None": None}[text]
    if "," in text:
        return [_parse_value(x) for x in text.split(",")]
    return text


def _parse_item(item: str):
    key, _, value = item.partition("=")
    return key.strip(), _parse_value(value.strip())


def parse_run(spec: str) -> tuple[str, dict]:
    """``"LABEL:key=value;key=value"`` -> (label, options); values are read as
    int, float, True / False / None, a comma list, else text (``--run``, and
    bench/bench_latency.py's ``--config``)."""
    label, _, rest = spec.partition(":")
    return label, dict(_parse_item(x) for x in rest.split(";") if x)


def _line(label: str, options: dict, res: dict) -> str:
    return (
        f"{label} {options} {res['protocol']}/{res['subset']}: {res['rms_cm']:.2f} cm "
        f"(reduced {res['reduced_cm']:.2f}; per performer "
        + " ".join(f"{k} {v:.2f}" for k, v in res["per_performer"].items())
        + f") jitter {res['jitter']:.0f} (truth {res['jitter_truth']:.0f}) oracle {res['oracle_cm']:.2f}"
        + (f" best-of-k {res['best_of_k_cm']:.2f} nn {res['nn_cm']:.2f}" if res["best_of_k_cm"] else "")
        + "".join(f" {k} {res[k]:.3g}" for k in res.get("extra_keys", []))
        + f" [{res['frames']} frames, {res['seconds']:.0f} s]"
        + "\n  per class: "
        + " ".join(
            f"{c} {r['rms_cm']:.2f}/{r['jitter']:.0f}({r['jitter_truth']:.0f})"
            for c, r in res.get("per_class", {}).items()
        )
        + "\n  jitter > 2x truth: "
        + (", ".join(jitter_misses(res)) or "none")
    )


def variant_registry() -> dict:
    """Every variant of the harness by its ``--variant`` name."""
    sys.path.insert(0, str(HERE))
    import gyro
    import limbs
    import locreg
    import metric
    import prefer_real
    import scorer
    import variants

    return {
        **variants.VARIANTS,
        "learned": scorer.Learned,
        "metric": metric.LearnedMetric,
        "metric-parts": metric.LearnedMetricParts,
        "gyro": gyro.Gyro,
        "locreg": locreg.LocReg,
        "locreg-metric": locreg._metric_variant(),
        "prefer-real": prefer_real.PreferReal,
        "limbs": limbs.Limbs,
    }


def main(argv=None) -> int:
    sys.path.insert(0, str(HERE))
    import augment

    all_variants = variant_registry()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", default="default", choices=sorted(all_variants))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="variant option")
    ap.add_argument(
        "--run",
        action="append",
        default=[],
        metavar="LABEL:K=V;K=V",
        help="a run with its own options (repeatable; the folds are loaded once); --set applies to all",
    )
    ap.add_argument("--protocol", nargs="+", default=["lopo"], choices=["lopo", "loto"])
    ap.add_argument("--subset", default="screen", choices=["screen", "full"])
    ap.add_argument("--label", default="", help="name of the run in results.jsonl")
    ap.add_argument("--out", default=str(HERE / "results.jsonl"))
    args = ap.parse_args(argv)
    common = dict(_parse_item(item) for item in args.set)
    runs = []
    for spec in args.run or [args.label or args.variant]:
        label, own = parse_run(spec)
        runs.append((label, {**common, **own}))
    for protocol in args.protocol:
        folds = load_folds(protocol)
        augmented = {}  # (speeds, mirror) -> the folds with copies (bench/accuracy/augment.py)
        for label, options in runs:
            opts = {k: v for k, v in options.items() if k not in augment.HARNESS_OPTIONS}
            speeds = augment.parse_speeds(options.get("augment"))
            mirror = bool(options.get("mirror", 0))
            fix = bool(options.get("mirror_fix", 1))
            key = (speeds, mirror, fix)
            if key not in augmented:
                augmented.clear()  # one augmented set of folds in memory at a time
                augmented[key] = [augment.augment_fold(f, speeds, mirror, fix) for f in folds]
            variant = all_variants[args.variant](**opts)
            if options.get("hits"):
                variant = augment.WithHits(
                    variant,
                    bool(opts.get("orientation")),
                    int(opts.get("k", 512)),
                    aug_oracle=bool(augment.copies_of(speeds, mirror)),
                )
            res = score(variant, protocol, args.subset, augmented[key])
            res.update(variant=args.variant, options=options, label=label)
            print(_line(label, options, res), flush=True)
            with open(args.out, "a") as fh:
                fh.write(json.dumps(res) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
