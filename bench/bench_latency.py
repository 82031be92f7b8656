"""Per-frame latency of the whole online step (sparsemocap.Reconstructor.push).

    python bench/bench_latency.py DB_DIR [--k 256] [--window 8] [--frames 1500]

For each pose mode (select, optimise) and sensor set (4: wrists and ankles;
6: plus head and pelvis), the held-out Bandai takes of bench/search_data.py
are streamed frame by frame through one Reconstructor (single thread):
in-class takes (walk/run/dash, classes the database holds) and out-of-class
takes (bow/dance/kick, classes it lacks). Each push is timed (the C++ step
and the binding); prints median / p99 / max in ms, the share of the frame
spent in the k-NN search (the Reconstructor's own counters), the p99 / median
of the search's work units per frame (deterministic, independent of the
machine's load), the share of searches the search budget cut, and the time
of the first push (it builds the sensor subset's features and k-d tree).
With ``--repeat R`` every group is streamed R times and one more column gives
the p99 / median of each frame's fastest pass: the same computation timed R
times, so the virtual machine's interruptions (which hit one pass, not all)
drop out and what remains is the code's own tail.

``--config "LABEL:key=value;key=value"`` (repeatable) compares settings side
by side in the one process: every group is streamed under each config in
turn (any Reconstructor keyword; ``k`` and ``window`` default to ``--k`` and
``--window``), e.g. the session-7 defaults against the session-8 ones:

    python bench/bench_latency.py DB --modes select --warm --repeat 3 \
        --config "s7:k=512;local_regression=0" --config "s8:k=1024"
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from sparsemocap.database import MotionDatabase
from sparsemocap.reconstruction import Reconstructor

try:
    from search_data import SENSORS4, SENSORS6, heldout_files
except ImportError:
    from bench.search_data import SENSORS4, SENSORS6, heldout_files

sys.path.insert(0, str(Path(__file__).resolve().parent / "accuracy"))
from harness import parse_run  # the --run syntax of the accuracy harness

from sparsemocap.mocap_files import load_motion
from sparsemocap.sites import default_sites
from sparsemocap.virtual_sensors import simulate


def readings(group: str, sensors: list[str], fps: float, limit: int) -> list[np.ndarray]:
    """[T, S, 3] float64 readings of each held-out take of ``group``, ``limit`` frames in all."""
    out, total = [], 0
    for f in heldout_files(group):
        motion = load_motion(f)
        sig = simulate(motion, default_sites(motion.skeleton, sensors), fps_out=fps)
        out.append(np.asarray(sig.values, np.float64))
        total += len(out[-1])
        if total >= limit:
            break
    return out


def run(
    db: MotionDatabase,
    takes: list[np.ndarray],
    sensors: list[str],
    mode: str,
    k: int,
    w: int,
    budget: float | None = None,
    warm: bool = False,
    repeat: int = 1,
    history: int | None = None,
    one_stream: bool = False,
    settings: dict | None = None,
) -> dict:
    rec = Reconstructor(
        db,
        sensors,
        k=k,
        window=w,
        mode=mode,
        search_budget=budget,
        search_history=history,
        **(settings or {}),
    )
    core = rec._core  # the C++ step itself (the Python wrapper adds a FramePose per frame)
    t0 = time.perf_counter()
    core.push(takes[0][0])  # the first push builds the sensor subset's tree: not a per-frame cost
    first_push = time.perf_counter() - t0
    if warm:  # page in what the stream touches (the first pass of a fresh process pays the faults)
        rec.reset()
        for take in takes:
            if not one_stream:
                rec.reset()
            for frame in take:
                core.push(frame)
    passes = []
    for _ in range(repeat):
        times, work = [], []
        cut = 0
        rec.reset()
        for take in takes:
            if not one_stream:
                rec.reset()
            before = core.stats["search_work"]
            cut_before = core.stats["searches_cut"]
            for frame in take:
                t0 = time.perf_counter()
                core.push(frame)
                times.append(time.perf_counter() - t0)
                done = core.stats["search_work"]
                work.append(done - before)
                before = done
            cut += core.stats["searches_cut"] - cut_before
        passes.append(times)
    st = rec._core.stats
    w = np.array(work, float)  # the same in every pass: the work is deterministic
    t = np.array(passes[0]) * 1e3
    # Each frame's cost is the same computation in every pass; its minimum over
    # the passes drops the interruptions that a shared virtual machine adds.
    t_min = np.min(np.array(passes), axis=0) * 1e3
    share = None
    parts = [st.get(f"{key}_seconds_per_frame") for key in ("search", "graph", "pose")]
    if all(isinstance(p, float) for p in parts) and sum(parts) > 0:
        share = parts[0] / sum(parts)
    return {
        "frames": len(t),
        "median": float(np.median(t)),
        "p99": float(np.percentile(t, 99)),
        "max": float(t.max()),
        "share": share,
        "min_ratio": float(np.percentile(t_min, 99) / np.median(t_min)),
        "work_ratio": float(np.percentile(w, 99) / np.median(w)),
        "cut": cut / len(t),
        "first_push": first_push * 1e3,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("db")
    ap.add_argument("--k", type=int, default=256)
    ap.add_argument("--window", type=int, default=8)
    ap.add_argument("--frames", type=int, default=1500, help="frames per take group")
    ap.add_argument("--modes", nargs="+", default=["select", "optimise"])
    ap.add_argument(
        "--search-budget",
        type=float,
        default=None,
        help="the Reconstructor's search_budget (default: its default)",
    )
    ap.add_argument(
        "--search-history",
        type=int,
        default=None,
        help="the Reconstructor's search_history (default: its default)",
    )
    ap.add_argument(
        "--one-stream",
        action="store_true",
        help="stream each group's takes as one stream (no reset between them: the budget's history "
        "fills with the stream's own searches)",
    )
    ap.add_argument("--warm", action="store_true", help="stream every group once untimed first (caches warm)")
    ap.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="timed passes over each group; adds the p99/median of each frame's fastest pass",
    )
    ap.add_argument(
        "--config",
        action="append",
        default=[],
        metavar="LABEL:key=value;...",
        help="settings to compare side by side (repeatable; see the module docstring)",
    )
    args = ap.parse_args()
    configs = [parse_run(c) for c in args.config] or [("", {})]
    db = MotionDatabase.open(args.db, verify=False)
    print(
        f"database {args.db}: {db.n_frames} frames; k={args.k}, w={args.window}; "
        f"search_budget={'default' if args.search_budget is None else args.search_budget}; "
        f"search_history={'default' if args.search_history is None else args.search_history}; single thread; "
        f"{platform.machine()}, {os.cpu_count()} cores (shared)"
    )
    print(
        "| config | mode | sensors | take | frames | median ms | p99 ms | max ms | p99/median | search share "
        "| per-frame min of passes, p99/median | search work p99/median | searches cut | first push ms |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for sensors in (SENSORS4, SENSORS6):
        streams = {
            label: readings(group, sensors, db.fps, args.frames)
            for group, label in (("heldout-in", "in-class"), ("heldout-out", "out-of-class"))
        }
        for mode in args.modes:
            for (label, takes), (name, settings) in ((s, c) for s in streams.items() for c in configs):
                settings = dict(settings)
                r = run(
                    db,
                    takes,
                    sensors,
                    mode,
                    settings.pop("k", args.k),
                    settings.pop("window", args.window),
                    args.search_budget,
                    args.warm,
                    args.repeat,
                    args.search_history,
                    args.one_stream,
                    settings,
                )
                share = "" if r["share"] is None else f"{r['share']:.0%}"
                print(
                    f"| {name} | {mode} | {len(sensors)} | {label} | {r['frames']} | {r['median']:.3f} | "
                    f"{r['p99']:.3f} | {r['max']:.3f} | {r['p99'] / r['median']:.1f} | {share} | {r['min_ratio']:.2f} | "
                    f"{r['work_ratio']:.2f} | {r['cut']:.1%} | {r['first_push']:.0f} |"
                )


if __name__ == "__main__":
    main()
