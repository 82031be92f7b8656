"""Benchmark and held-out evaluation of the pose solver (``_core.PoseSolver``).

    python bench/bench_pose_solver.py timing                 # per-solve time
    python bench/bench_pose_solver.py heldout                # select vs optimise
    python bench/bench_pose_solver.py heldout --grid         # weight search

timing
    Wall time of one ``PoseSolver.solve`` call measured around the Python
    call (it includes the binding's array conversion), median and 99th
    percentile over a stream of real database frames: the candidates are K
    consecutive-ish database poses around a moving frame, 4 sensors (wrists
    and ankles), the HDM05 skeleton (J = 38 nodes, 30 free joints, n = 90
    parameters), K = 8, 16, 32, with the default iteration cap.

heldout
    Leave-one-performer-out on HDM05: the database without performer bd
    (``--db``, default /tmp/db_nobd), the test takes HDM_bd_*_001_120.amc of
    every motion class, virtual sensors as the database's (4 sensors).  The
    Reconstructor (k = 256, w = 8, n_paths = 32, blend = 1, no smoothing)
    runs once per take; per frame the newest nodes of its best paths (best
    first) and their costs are kept (cached in ``--cache``).  Then:

      select     the best path's newest pose (the paper's rule)
      optimise   PoseSolver.solve with the newest nodes of the best K paths
                 as candidates (weights 1 / (cost + 1e-6), as the
                 Reconstructor's blend), root motion, root acceleration
                 (free acceleration of the pelvis site) and site
                 accelerations (free accelerations of the used sites) =
                 their weighted means, the current reading, previous = the
                 solver's own outputs.  Rows: the defaults (control "given")
                 for K = 8, 16, 32; no control term; the output-sequence
                 control term (central / backward stencil, two weights, and
                 with the integrated instead of the given root acceleration)

    Error: the package's main metric (sparsemocap.evaluation.metrics):
    per frame the RMS over the 30 bone ends (all non-root nodes with a
    distinct position) of the distance between reconstructed and true
    positions, both relative to their root in their own heading frame, on
    the test performer's skeleton; cm, mean over all frames of all takes.
    Also with the Reconstructor's causal rotation filter (alpha 0.6) applied
    to both outputs.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from sparsemocap import _core
from sparsemocap.database import MotionDatabase
from sparsemocap.evaluation.metrics import evaluate_take
from sparsemocap.evaluation.protocols import prepare_test_take
from sparsemocap.smoothing import CausalRotationFilter

# The candidates come from the Python pipeline the solver's defaults were
# chosen with (the frozen reference): the C++ Reconstructor does not expose
# its per-frame paths.
sys.path.insert(0, str(Path(__file__).resolve().parent))
from reference_reconstruction import Reconstructor as ReferenceReconstructor

SENSORS = ("lwrist", "rwrist", "lankle", "rankle")
DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "hdm05"


def make_solver(db: MotionDatabase, sensors=SENSORS, weights=None, **config) -> _core.PoseSolver:
    """A PoseSolver on the database skeleton with the sites of ``sensors``."""
    sk = db.skeleton
    sites = [db.sites[i] for i in db.site_indices(list(sensors))]
    return _core.PoseSolver(
        sk.parents,
        sk.offsets,
        [sk.index(s.joint) for s in sites],
        np.array([s.offset for s in sites]),
        np.array([s.mount for s in sites]),
        weights,
        db.fps,
        **config,
    )


class CandidatePoses:
    """Database poses with the root rotation in the heading frame."""

    def __init__(self, db: MotionDatabase) -> None:
        self.db = db
        root = db.skeleton.names[0]
        site = next(i for i, s in enumerate(db.sites) if s.joint == root and not np.any(s.offset))
        self.root_site = site
        self.mount_inv = Rotation.from_quat(np.array(db.sites[site].mount)).inv()

    def poses(self, frames: np.ndarray) -> np.ndarray:
        rot = np.array(self.db.rotations[frames], dtype=np.float64)
        root = Rotation.from_quat(
            np.array(self.db.site_orientations[frames, self.root_site], dtype=np.float64)
        )
        rot[:, 0] = (root * self.mount_inv).as_quat()
        return rot

    def root_motion(self, frames: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, float, float]:
        db = self.db
        return (
            weights @ np.asarray(db.root_velocity[frames], float),
            float(weights @ np.asarray(db.root_yaw_rate[frames], float)),
            float(weights @ np.asarray(db.root_height[frames], float)),
        )

    def root_acceleration(self, frames: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """Weighted mean free acceleration of the root site (heading frame)."""
        return weights @ np.asarray(self.db.free_accelerations[frames, self.root_site], float)


# ------------------------------------------------------------------------ timing


def timing(db: MotionDatabase, n_solves: int, ks=(8, 16, 32), **config) -> dict:
    cp = CandidatePoses(db)
    free = np.asarray(db.free_accelerations[:, db.site_indices(list(SENSORS))], float)
    rng = np.random.default_rng(0)
    acc = np.asarray(db.accelerations[:, db.site_indices(list(SENSORS))], float)
    out = {}
    for k in ks:
        solver = make_solver(db, **config)
        times, cpu, iters = [], [], []
        start = int(rng.integers(100, db.n_frames - n_solves - 100))
        for t in range(n_solves):
            centre = start + t
            frames = np.clip(centre + rng.integers(-40, 40, size=k), 0, db.n_frames - 1)
            frames[0] = centre
            weights = 1.0 / (1.0 + rng.random(k))
            weights /= weights.sum()
            cand = cp.poses(frames)
            vel, yaw, h = cp.root_motion(frames, weights)
            s = acc[centre]
            acc_root = cp.root_acceleration(frames, weights)
            sacc = weights @ free[frames].reshape(k, -1)
            t0, c0 = time.perf_counter(), time.thread_time()
            _, info = solver.solve(cand, weights, None, vel, yaw, h, s, acc_root, sacc)
            cpu.append(time.thread_time() - c0)
            times.append(time.perf_counter() - t0)
            iters.append(info["iterations"])
        ms = np.array(times[2:]) * 1e3  # the first two frames have no control term
        cms = np.array(cpu[2:]) * 1e3
        out[k] = {
            "median_ms": float(np.median(ms)),
            "p99_ms": float(np.percentile(ms, 99)),
            "cpu_median_ms": float(np.median(cms)),
            "cpu_p99_ms": float(np.percentile(cms, 99)),
            "mean_iterations": float(np.mean(iters[2:])),
            "n_parameters": info["n_parameters"],
        }
        print(
            f"K={k:3d}  n={info['n_parameters']}  wall median {out[k]['median_ms']:.3f} ms  "
            f"p99 {out[k]['p99_ms']:.3f} ms   thread CPU median {out[k]['cpu_median_ms']:.3f} ms  "
            f"p99 {out[k]['cpu_p99_ms']:.3f} ms  iterations {out[k]['mean_iterations']:.2f}"
        )
    return out


# ------------------------------------------------------------------------ held-out


class _Recorder(ReferenceReconstructor):
    """The reference pipeline, keeping the newest node and cost of every path."""

    def reset(self) -> None:
        super().reset()
        self.recorded: list[tuple[np.ndarray, np.ndarray]] = []

    def _synthesise(self, paths, active, search):
        frames = np.array([p.nodes[-1] for p in paths], dtype=np.int64)
        costs = np.array([p.cost for p in paths], dtype=np.float64)
        self.recorded.append((frames, costs))
        return super()._synthesise(paths, active, search)


def collect(db: MotionDatabase, data: Path, cache: Path, n_paths: int, pattern: str) -> list[dict]:
    """Truth, readings and per-frame candidates of every test take (cached)."""
    if cache.exists():
        z = np.load(cache, allow_pickle=True)
        return list(z["takes"])
    takes = sorted(data.glob(f"amc/*/{pattern}"))
    if not takes:
        sys.exit(f"no test takes under {data}")
    rec = _Recorder(db, sensors=SENSORS, k=256, window=8, n_paths=n_paths, blend=1, smoothing="none")
    out = []
    for path in takes:
        truth, signals = prepare_test_take(path, db, list(SENSORS))
        rec.reset()
        t0 = time.perf_counter()
        result = rec.run(signals)
        frames = np.full((truth.n_frames, n_paths), -1, np.int64)
        costs = np.full((truth.n_frames, n_paths), np.inf)
        for t, (f, c) in enumerate(rec.recorded):
            frames[t, : len(f)] = f
            costs[t, : len(c)] = c
        assert np.array_equal(frames[:, 0], result.database_frames)
        out.append(
            {"name": path.stem, "truth": truth, "readings": signals.values, "frames": frames, "costs": costs}
        )
        print(f"  {path.stem}: {truth.n_frames} frames, {time.perf_counter() - t0:.1f} s", flush=True)
    np.savez(cache, takes=np.array(out, dtype=object), allow_pickle=True)
    return out


def run_select(cp: CandidatePoses, take: dict) -> np.ndarray:
    return cp.poses(take["frames"][:, 0])


def run_optimise(
    db: MotionDatabase,
    cp: CandidatePoses,
    take: dict,
    n_candidates: int,
    config: dict,
    timings: list | None = None,
    diagnostics: list | None = None,
) -> np.ndarray:
    config = dict(config)
    use_acc = bool(config.pop("root_acceleration", True))
    solver = make_solver(db, **config)
    given = solver.config["control"] == "given"
    free = np.asarray(db.free_accelerations[:, db.site_indices(list(SENSORS))], float) if given else None
    frames_all, costs_all, readings = take["frames"], take["costs"], take["readings"]
    out = np.empty((frames_all.shape[0], db.skeleton.n_nodes, 4))
    for t in range(frames_all.shape[0]):
        valid = frames_all[t] >= 0
        frames = frames_all[t][valid][:n_candidates]
        w = 1.0 / (costs_all[t][valid][:n_candidates] + 1e-6)
        w /= w.sum()
        vel, yaw, h = cp.root_motion(frames, w)
        cand = cp.poses(frames)
        t0 = time.perf_counter()
        acc = cp.root_acceleration(frames, w) if use_acc else None
        sacc = np.einsum("k,ksc->sc", w, free[frames]) if given else None
        out[t], info = solver.solve(cand, w, None, vel, yaw, h, readings[t], acc, sacc)
        if timings is not None:
            timings.append(time.perf_counter() - t0)
        if diagnostics is not None and info["control_active"]:
            diagnostics.append((info["before"]["control_distance"], info["after"]["control_distance"]))
    return out


def causal(rotations: np.ndarray, alpha: float = 0.6) -> np.ndarray:
    f = CausalRotationFilter(alpha)
    return np.stack([f(r) for r in rotations])


def error_cm(takes: list[dict], rotations: list[np.ndarray]) -> float:
    """Mean over all frames of the per-frame RMS error (cm)."""
    per_frame = [evaluate_take(tk["truth"], r).per_frame_rms_cm for tk, r in zip(takes, rotations)]
    return float(np.mean(np.concatenate(per_frame)))


def heldout(args) -> None:
    db = MotionDatabase.open(args.db, verify=False)
    cp = CandidatePoses(db)
    pattern = "HDM_bd_*_001_120.amc" if args.takes == "001" else "HDM_bd_*.amc"
    cache = Path(args.cache if args.takes == "001" else str(args.cache).replace(".npz", "_all.npz"))
    takes = collect(db, Path(args.data), cache, n_paths=32, pattern=pattern)
    n_frames = sum(tk["truth"].n_frames for tk in takes)
    print(f"{len(takes)} takes, {n_frames} frames")
    sel = [run_select(cp, tk) for tk in takes]
    print(
        f"select                       {error_cm(takes, sel):6.2f} cm   causal-smoothed "
        f"{error_cm(takes, [causal(r) for r in sel]):6.2f} cm"
    )

    def report(label: str, n_cand: int, config: dict) -> float:
        timings: list[float] = []
        diag: list[tuple[float, float]] = []
        opt = [run_optimise(db, cp, tk, n_cand, config, timings, diag) for tk in takes]
        e, es = error_cm(takes, opt), error_cm(takes, [causal(r) for r in opt])
        ms = np.array(timings) * 1e3
        d = np.mean(np.array(diag), axis=0)
        print(
            f"{label:28s} {e:6.2f} cm   causal-smoothed {es:6.2f} cm   "
            f"solve median {np.median(ms):.2f} ms p99 {np.percentile(ms, 99):.2f} ms   "
            f"control distance {d[0]:.1f} -> {d[1]:.1f} m/s^2",
            flush=True,
        )
        return e

    if args.grid:
        results = []
        grid = (
            json.loads(args.grid)
            if args.grid != "default"
            else {
                "K": [8, 16, 32],
                "w_control": [0.0, 1e-4, 1e-3, 1e-2],
                "w_smooth": [0.0, 1.0, 10.0, 100.0],
                "prior_epsilon": [1e-3, 1e-2, 1e-1],
            }
        )
        keys = list(grid)
        for values in itertools.product(*(grid[k] for k in keys)):
            cfg = dict(zip(keys, values))
            n_cand = int(cfg.pop("K", args.candidates))
            label = " ".join(f"{k}={v}" for k, v in cfg.items()) + f" K={n_cand}"
            results.append((report(label, n_cand, cfg), label))
        results.sort()
        print("best:", results[:5])
    else:
        for k in (8, 16, 32):
            report(f"optimise (defaults) K={k}", k, {})
        report(f"no control K={args.candidates}", args.candidates, {"w_control": 0.0})
        for stencil in ("central", "backward"):
            for w in (1e-5, 1e-3):
                report(
                    f"sequence {stencil} w={w:g} K={args.candidates}",
                    args.candidates,
                    {"control": "sequence", "stencil": stencil, "w_control": w},
                )
        report(
            f"sequence, integrated root K={args.candidates}",
            args.candidates,
            {"control": "sequence", "w_control": 1e-3, "root_acceleration": False},
        )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("what", choices=("timing", "heldout"))
    p.add_argument("--db", default="/tmp/db_nobd")
    p.add_argument("--data", default=str(DATA))
    p.add_argument("--cache", default="/tmp/bench_pose_solver_cache.npz")
    p.add_argument("--solves", type=int, default=2000)
    p.add_argument("--candidates", type=int, default=32)
    p.add_argument(
        "--takes",
        choices=("001", "all"),
        default="001",
        help="the test takes: HDM_bd_*_001_120.amc (default) or every take of bd",
    )
    p.add_argument(
        "--grid",
        nargs="?",
        const="default",
        default=None,
        help="weight search; optionally a JSON dict of lists, e.g. '{\"w_control\": [0, 1e-3]}'",
    )
    args = p.parse_args()
    if args.what == "timing":
        db = MotionDatabase.open(args.db, verify=False)
        for control in ("given", "sequence"):
            print(f"control={control}")
            timing(db, args.solves, control=control)
    else:
        heldout(args)


if __name__ == "__main__":
    main()
