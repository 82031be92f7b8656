"""``sparsemocap evaluate``: score the reconstruction on held-out takes, or
run the paper's experiments."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path

from .. import _core
from ._options import add_frame_options

#: the one default sensor list (sparsemocap::default_sensors(), C++)
_DEFAULT_SENSORS = ",".join(_core.DEFAULT_SENSORS)


def register(sub: argparse._SubParsersAction) -> None:
    from ..evaluation.experiments import EXPERIMENTS, PROTOCOL_NAMES
    from ..reconstruction import MODES
    from ..sensors.noise import PRESETS

    p = sub.add_parser(
        "evaluate",
        help="score the reconstruction on held-out takes, or run the paper's experiments",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Evaluate the reconstruction against ground truth. The virtual sensors of each "
        "test take (a mocap file not in the database) are the input, its own motion the "
        "truth. Writes REPORT_DIR/metrics.json, report.md and PNG plots. The metric: per "
        "frame the RMS over the skeleton's bone ends (root excluded) of the distance "
        "between reconstructed and true joint positions, relative to the root in the "
        "heading frame, on the test performer's skeleton, in cm; mean over all frames "
        "(docs/evaluation.md). Both variants (with and without acceleration "
        "reconstruction) and the baselines (nearest neighbour, mean pose, oracle floor) "
        "are run.",
        epilog="examples:\n"
        "  sparsemocap evaluate --db db_without_bd --sensors lwrist,rwrist,lankle,rankle \\\n"
        "      --out report ../shared/data/hdm05/amc/squat1Reps/HDM_bd_squat1Reps_001_120.amc\n"
        "  sparsemocap evaluate --experiment all --data ../shared/data/hdm05 --out results/hdm05\n"
        "\n"
        "--experiment NAME[,NAME] runs one or more of: " + ", ".join(EXPERIMENTS) + " (or all)\n"
        "with the chosen protocol over every performer of --data, building one database per\n"
        "fold into --cache (reused while the data and the package version are unchanged).",
    )
    p.add_argument(
        "inputs",
        nargs="*",
        metavar="TEST_INPUT",
        help="test takes: mocap files or folders (ASF/AMC, BVH) that are not in the database",
    )
    p.add_argument("--db", metavar="DB_DIR", help="motion database directory")
    p.add_argument(
        "--sensors",
        default=_DEFAULT_SENSORS,
        help=f"comma-separated sensor sites used as input (default: {_DEFAULT_SENSORS})",
    )
    p.add_argument("--out", required=True, metavar="REPORT_DIR", help="directory for the report")
    p.add_argument(
        "--mode",
        choices=MODES,
        default=None,
        help=f"pose synthesis of the reconstructor (one of {', '.join(MODES)}; default: its default)",
    )
    p.add_argument(
        "--no-accel-edges",
        "--no-accel-reconstruction",
        dest="no_accel_reconstruction",
        action="store_true",
        help="(old spelling: --no-accel-reconstruction) evaluate the method without acceleration-reconstruction edges (Tautges 2011 OLNG); "
        "the other variant is still run for comparison unless --no-compare",
    )
    p.add_argument(
        "--no-compare",
        action="store_true",
        help="run only the evaluated variant (no with/without comparison)",
    )
    p.add_argument(
        "--noise",
        choices=sorted(PRESETS),
        default=None,
        help="sensor error model applied to the test signals (the database stays ideal)",
    )
    p.add_argument(
        "--misalignment-deg",
        type=float,
        default=None,
        metavar="DEG",
        help="sensors mounted DEG degrees off, about a random axis per sensor (seeded)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor errors (default: 0)")
    p.add_argument(
        "--protocol",
        choices=PROTOCOL_NAMES,
        default="lopo",
        help="lopo (default): refuse a test take whose performer is in the database; "
        "loto: each test take against the database without its own clip (its "
        "performer's other takes allowed)",
    )
    p.add_argument(
        "--allow-overlap",
        action="store_true",
        help="under lopo, allow test performers that are in the database",
    )
    p.add_argument("--asf", default=None, help="one ASF skeleton for every test AMC")
    p.add_argument("--labels", default=None, help="labels CSV (file,performer,class) for the test takes")
    p.add_argument(
        "-k", type=int, default=None, help="nearest neighbours per frame (default: the reconstructor's)"
    )
    p.add_argument("--window", type=int, default=None, help="graph window w (default: the reconstructor's)")
    p.add_argument("--min-path", type=int, default=None, help="minimum path length M (default: w)")
    p.add_argument("--max-step", type=int, default=None, help="largest database step of a temporal edge")
    p.add_argument("--n-paths", type=int, default=None, help="best paths reported per frame")
    p.add_argument("--blend", type=int, default=None, help="blend the poses of the best N paths")
    p.add_argument(
        "--smoothing",
        choices=("causal", "zero-phase", "none"),
        default=None,
        help="output smoothing (default: the reconstructor's, causal)",
    )
    p.add_argument("--smoothing-alpha", type=float, default=None, help="smoothing gain in (0, 1]")
    add_frame_options(p)
    p.add_argument(
        "--orientation",
        action="store_true",
        help="simulate each test sensor's orientation too (as a fused IMU delivers it) and search "
        "with the sensors' orientations in the body heading frame (the database's stored site "
        "orientations; heading from a pelvis sensor when --sensors has one, else the ankles); "
        "with --experiment, every experiment's test takes (with --noise bno085 on held-out "
        "takes, the fused IMU's orientation errors too)",
    )
    p.add_argument(
        "--orientation-weight",
        type=float,
        default=None,
        metavar="W",
        help="scale of the orientation features with --orientation (default: the reconstructor's)",
    )
    p.add_argument(
        "--local-regression",
        type=float,
        default=None,
        metavar="R",
        help="ridge of the local linear correction of the blend for streams without orientations "
        "(0 = off; default: the reconstructor's, 3)",
    )
    p.add_argument(
        "--angular-velocity",
        action="store_true",
        help="simulate each test sensor's angular velocity too (as a gyroscope delivers it, rad/s "
        "in the sensor frame) and search with it (the database's rates from its stored site "
        "orientations); with or without --orientation (a 6-axis IMU gives it without)",
    )
    p.add_argument(
        "--angular-velocity-weight",
        type=float,
        default=None,
        metavar="W",
        help="scale of the angular-velocity features with --angular-velocity (default: the reconstructor's)",
    )
    p.add_argument(
        "--plot-take",
        default=None,
        metavar="NAME",
        help="take of the per-frame plot (default: the longest test take)",
    )
    exp = p.add_argument_group("experiments")
    exp.add_argument(
        "--experiment",
        default=None,
        metavar="NAME",
        help="run experiments instead: " + ", ".join(EXPERIMENTS) + ", or all (comma-separated)",
    )
    exp.add_argument(
        "--data",
        action="append",
        default=None,
        metavar="DIR",
        help="mocap data of the experiments (repeatable), e.g. ../shared/data/hdm05",
    )
    exp.add_argument(
        "--cache",
        default=None,
        metavar="DIR",
        help="fold databases (default: $SPARSEMOCAP_CACHE/evaluate or the user cache)",
    )
    exp.add_argument("--take", default=None, help="take of the per-frame experiment (default: the longest)")
    exp.add_argument(
        "--jobs",
        "-j",
        type=int,
        default=None,
        help="worker processes: for --db, one test take per task (default: 1); for the "
        "experiments (default: all cores)",
    )
    from .build_db import add_dask_arguments

    add_dask_arguments(exp)
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar and no summary")
    p.set_defaults(func=run)


def _settings(args: argparse.Namespace) -> dict:
    return {
        "k": args.k,
        "window": args.window,
        "min_path": args.min_path,
        "max_step": args.max_step,
        "n_paths": args.n_paths,
        "blend": args.blend,
        "mode": args.mode,
        "smoothing": args.smoothing,
        "smoothing_alpha": args.smoothing_alpha,
        "orientation": True if args.orientation else None,
        "orientation_weight": args.orientation_weight,
        "local_regression": args.local_regression,
        "angular_velocity": True if args.angular_velocity else None,
        "angular_velocity_weight": args.angular_velocity_weight,
        "search_budget": args.search_budget,
        "smoothing_spread": args.smoothing_spread,
    }


#: (flag, attribute) of the options written back into the recorded command line.
_OPTIONS = (
    ("--experiment", "experiment"),
    ("--protocol", "protocol"),
    ("--data", "data"),
    ("--db", "db"),
    ("--sensors", "sensors"),
    ("--out", "out"),
    ("--cache", "cache"),
    ("--mode", "mode"),
    ("--no-accel-reconstruction", "no_accel_reconstruction"),
    ("--no-compare", "no_compare"),
    ("--noise", "noise"),
    ("--misalignment-deg", "misalignment_deg"),
    ("--seed", "seed"),
    ("--allow-overlap", "allow_overlap"),
    ("--asf", "asf"),
    ("--labels", "labels"),
    ("-k", "k"),
    ("--window", "window"),
    ("--min-path", "min_path"),
    ("--max-step", "max_step"),
    ("--n-paths", "n_paths"),
    ("--blend", "blend"),
    ("--smoothing", "smoothing"),
    ("--smoothing-alpha", "smoothing_alpha"),
    ("--orientation", "orientation"),
    ("--orientation-weight", "orientation_weight"),
    ("--local-regression", "local_regression"),
    ("--angular-velocity", "angular_velocity"),
    ("--angular-velocity-weight", "angular_velocity_weight"),
    ("--search-budget", "search_budget"),
    ("--smoothing-spread", "smoothing_spread"),
    ("--plot-take", "plot_take"),
    ("--take", "take"),
    ("--jobs", "jobs"),
    ("--scheduler", "scheduler"),
    ("--dask-local", "dask_local"),
)
_DEFAULTS = {"protocol": "lopo", "seed": 0, "sensors": _DEFAULT_SENSORS}


def _command(args: argparse.Namespace) -> str:
    """The command line that reproduces this run (from the parsed options,
    so it is right however the command was invoked)."""
    parts = ["sparsemocap", "evaluate"]
    for flag, attr in _OPTIONS:
        value = getattr(args, attr, None)
        if value is None or value is False or _DEFAULTS.get(attr) == value:
            continue
        if value is True:
            parts.append(flag)
        elif isinstance(value, list):
            for v in value:
                parts += [flag, str(v)]
        else:
            parts += [flag, str(value)]
    parts += [str(i) for i in args.inputs]
    return " ".join(shlex.quote(p) for p in parts)


def run(args: argparse.Namespace) -> int:
    from ..errors import SparsemocapError

    if args.experiment:
        return _run_experiments(args)
    if not args.db:
        raise SparsemocapError("give --db DB_DIR and test takes, or --experiment NAME --data DIR")
    if not args.inputs:
        raise SparsemocapError("no TEST_INPUT given: name the held-out mocap files or folders")
    return _run_evaluation(args)


def _run_evaluation(args: argparse.Namespace) -> int:
    import json

    from ..database import MotionDatabase
    from ..evaluation.experiments import evaluate_database
    from ..evaluation.report import write_evaluation
    from ..mocap_files import discover
    from ..progress import tqdm_progress
    from ..sites import parse_sensor_list

    db = MotionDatabase.open(args.db, verify=False)
    sensors = parse_sensor_list(args.sensors, db.site_names)
    files = discover(args.inputs, asf=args.asf, labels=args.labels)
    if not files:
        from ..errors import SparsemocapError

        raise SparsemocapError(f"no mocap files in {', '.join(args.inputs)}")
    from ..parallel import Runner

    progress, close = tqdm_progress("evaluate", args.quiet)
    runner = Runner(jobs=args.jobs or 1, scheduler=args.scheduler, dask_local=args.dask_local)
    try:
        ev = evaluate_database(
            db,
            files,
            sensors,
            _settings(args),
            reconstruct=not args.no_accel_reconstruction,
            protocol=args.protocol,
            allow_overlap=args.allow_overlap,
            noise=args.noise,
            misalignment_deg=args.misalignment_deg,
            seed=args.seed,
            compare=not args.no_compare,
            progress=progress,
            runner=runner,
        )
    finally:
        runner.close()
        close()
    for f in ev.failed:
        print(f"sparsemocap evaluate: skipped {f['file']}: {f['error']}", file=sys.stderr)
    doc = write_evaluation(ev, args.out, command=_command(args), plot_take=args.plot_take)
    if not args.quiet:
        summary = {
            k: doc[k]
            for k in (
                "mean_rms_cm",
                "mean_rms_reduced_cm",
                "frames",
                "takes",
                "sensors",
                "mode",
                "baselines",
                "reconstruction",
                "seconds_per_frame",
            )
        }
        summary["out"] = str(args.out)
        print(json.dumps(summary, indent=2))
    return 0


def _run_experiments(args: argparse.Namespace) -> int:
    from ..errors import SparsemocapError
    from ..evaluation.experiments import EXPERIMENTS, ExperimentRunner, run_experiments
    from ..evaluation.report import write_experiments
    from ..progress import tqdm_progress

    names = [n.strip() for n in args.experiment.split(",") if n.strip()]
    if "all" in names:
        names = list(EXPERIMENTS)
    unknown = [n for n in names if n not in EXPERIMENTS]
    if unknown or not names:
        raise SparsemocapError(f"unknown experiment(s) {unknown}; known: {', '.join(EXPERIMENTS)}, all")
    if not args.data:
        raise SparsemocapError("--experiment needs --data DIR (the mocap of every fold)")
    if args.inputs or args.db:
        raise SparsemocapError(
            "--experiment builds its own fold databases from --data; do not give --db or TEST_INPUT"
        )
    log = (
        (lambda msg: None)
        if args.quiet
        else (lambda msg: print(f"sparsemocap evaluate: {msg}", file=sys.stderr, flush=True))
    )
    from ..parallel import Runner

    progress, close = tqdm_progress("experiments", args.quiet)
    t0 = time.perf_counter()
    workers = Runner(
        jobs=args.jobs or os.cpu_count() or 1, scheduler=args.scheduler, dask_local=args.dask_local
    )
    try:
        runner = ExperimentRunner(
            args.data,
            protocol=args.protocol,
            cache=args.cache,
            settings=_settings(args),
            seed=args.seed,
            jobs=args.jobs or os.cpu_count() or 1,
            labels=args.labels,
            log=log,
            progress=progress,
            runner=workers,
        )
        doc = run_experiments(runner, names, take=args.take)
    finally:
        workers.close()
        close()
    write_experiments(doc, args.out, command=_command(args))
    if not args.quiet:
        print(
            f"sparsemocap evaluate: {', '.join(names)} done in {time.perf_counter() - t0:.0f} s; "
            f"report in {Path(args.out) / 'report.md'}",
            file=sys.stderr,
        )
    return 0
