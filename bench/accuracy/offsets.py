"""Where the error sits: the output's per-take mean offset and its dynamic fit.

For each test take of the screen subset (Reference variant, the Reconstructor
itself), over the evaluated points in the heading frame:

* **mean offset**: |mean over the take of (output − truth)| per point, cm,
  averaged over points and takes — a take-level posture error;
* **common offset**: the same offset averaged over a performer's takes
  first — what every take of that performer shares (style, proportions);
* **std ratio**: the output's standard deviation over time against the
  truth's (< 1: the blend shrinks the motion);
* **LS gain**: least-squares gain of the truth on the output after removing
  each take's means (< 1 with a std ratio near 1: the output's motion is
  partly uncorrelated with the truth, not shrunk).

Usage (``ACCURACY_CACHE`` as for harness.py):

    python bench/accuracy/offsets.py lopo [orientation=1] [KEY=VALUE ...]
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import harness
import variants

from sparsemocap.evaluation.metrics import heading_frame_positions

# the cached takes were pickled by harness.py run as __main__
sys.modules["__main__"].Take = harness.Take
sys.modules["__main__"].Fold = harness.Fold


def main(argv: list[str]) -> int:
    protocol, options = argv[0], dict(a.split("=", 1) for a in argv[1:])
    if "orientation" in options:
        options["orientation"] = bool(int(options["orientation"]))
    variant = variants.Reference(**options)
    ratios, gains, offsets, per_perf = [], [], [], {}
    for fold in harness.load_folds(protocol):
        variant.prepare_fold(fold)
        for take in harness.subset(fold.takes, "screen"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                out = variant.run_take(fold, take, fold.rows_for(take))
            nodes = fold.poses_for(take).nodes
            rec = heading_frame_positions(take.truth.skeleton, out["rotations"], nodes).reshape(
                take.n_frames, -1
            )
            tru = take.truth_vectors
            rc, tc = rec - rec.mean(0), tru - tru.mean(0)
            ratios.append(rc.std(0).mean() / tc.std(0).mean())
            gains.append((rc * tc).sum() / (rc * rc).sum())
            diff = rec.mean(0) - tru.mean(0)
            per_perf.setdefault(take.performer, []).append(diff)
            offsets.append(np.linalg.norm(diff.reshape(-1, 3), axis=1).mean() * 100)
    print(
        f"{protocol} {options}: std ratio {np.mean(ratios):.3f}, LS gain {np.mean(gains):.3f}, "
        f"mean offset {np.mean(offsets):.1f} cm"
    )
    for perf, diffs in sorted(per_perf.items()):
        common = np.linalg.norm(np.mean(diffs, 0).reshape(-1, 3), axis=1).mean() * 100
        print(f"  {perf}: common offset {common:.1f} cm over {len(diffs)} takes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
