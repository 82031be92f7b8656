"""``sparsemocap build-db``: build a motion database from mocap files."""

from __future__ import annotations

import argparse
import json
import sys
import time


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "build-db",
        help="build a motion database from ASF/AMC and BVH files",
        description="Build a motion database directory (manifest.json + .npy arrays) from mocap "
        "files. Inputs are files or folders searched recursively for .amc and .bvh. "
        "The ASF of an AMC is found by the HDM05 (HDM_<performer>_... -> "
        "HDM_<performer>.asf) and CMU (07_05.amc -> 07.asf) conventions in the same "
        "folder or an asf/ folder beside it or its parents, or given with --asf.",
    )
    p.add_argument("out_dir", metavar="OUT_DIR", help="database directory to create")
    p.add_argument("inputs", metavar="INPUT", nargs="+", help="mocap files or folders")
    p.add_argument(
        "--fps",
        type=float,
        default=30.0,
        help="database frame rate in frames per second (default: 30, as in the paper)",
    )
    p.add_argument(
        "--exclude-performer",
        action="append",
        default=[],
        metavar="NAME",
        help="leave out every take of this performer (repeatable), e.g. for "
        "leave-one-performer-out evaluation",
    )
    p.add_argument("--asf", metavar="FILE", help="use this ASF skeleton for every AMC file")
    p.add_argument(
        "--labels",
        metavar="CSV",
        help="CSV with columns file,performer,class that overrides the labels read from file names",
    )
    p.add_argument(
        "--units",
        default="cm",
        help="length unit of BVH files: m, cm, mm, inch or metres per unit (default: cm)",
    )
    p.add_argument(
        "--step",
        type=int,
        default=None,
        metavar="N",
        help="half-width in source frames of the central difference for simulated "
        "accelerations (default: about 1/30 s at each file's rate)",
    )
    p.add_argument(
        "--jobs",
        "-j",
        type=int,
        default=1,
        help="local worker processes reading and simulating the takes (default: 1); the arrays are "
        "identical whatever the number",
    )
    p.add_argument(
        "--augment-speeds",
        type=_speeds,
        default=(),
        metavar="S1,S2",
        help="opt-in database augmentation: add a time-warped copy of every take at each of these "
        "speeds (e.g. 0.8,1.25; 0.8 = slower); finite, > 0, not 1, no duplicates",
    )
    p.add_argument(
        "--mirror",
        action="store_true",
        help="opt-in database augmentation: add a left-right mirrored copy of every take (and of "
        "each time-warped copy). Copies keep their take's source, so leave-one-take-out drops them. "
        "With --augment-speeds 0.8,1.25 and k=2048: -1.1 cm for a performer not in the database "
        "(docs/accuracy.md (m)); the database is 6x larger and the search slower",
    )
    add_dask_arguments(p)
    p.add_argument(
        "--skip-errors",
        action="store_true",
        help="build from the readable takes when some cannot be read (they are listed in the summary); "
        "by default every unreadable take is named and nothing is written",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="replace OUT_DIR if it is a sparsemocap database (in place, atomically for readers); "
        "anything else is never replaced",
    )
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=run)


def _speeds(text: str) -> tuple[float, ...]:
    """``0.8,1.25`` -> (0.8, 1.25) (range checks are build_database's)."""
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected comma-separated numbers, e.g. 0.8,1.25"
        ) from None


def add_dask_arguments(p: argparse.ArgumentParser) -> None:
    """``--scheduler`` / ``--dask-local`` (shared with ``evaluate``)."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="run the per-take work on the Dask workers of this scheduler (tcp://host:8786); needs "
        "sparsemocap[dask] and a folder shared with the workers (OUT_DIR's)",
    )
    g.add_argument(
        "--dask-local",
        metavar="N",
        type=int,
        default=None,
        help="start a local Dask cluster of N worker processes (loopback only) for the per-take work",
    )


def run(args: argparse.Namespace) -> int:
    from ..database import build_database
    from ..progress import tqdm_progress

    progress, close = tqdm_progress("build-db", args.quiet)
    t0 = time.perf_counter()
    report: dict = {}
    try:
        db = build_database(
            args.inputs,
            args.out_dir,
            fps=args.fps,
            exclude_performers=args.exclude_performer,
            asf=args.asf,
            labels=args.labels,
            step=args.step,
            units=args.units,
            jobs=args.jobs,
            overwrite=args.force,
            progress=progress,
            scheduler=args.scheduler,
            dask_local=args.dask_local,
            skip_errors=args.skip_errors,
            report=report,
            augment_speeds=args.augment_speeds,
            mirror=args.mirror,
        )
    finally:
        close()
    for f in report.get("failed", []):
        print(f"sparsemocap build-db: skipped {f['file']}: {f['error']}", file=sys.stderr)
    if not args.quiet:
        summary = db.summary()
        summary["build_seconds"] = round(time.perf_counter() - t0, 2)
        summary["skipped"] = report.get("failed", [])
        summary["phase_seconds"] = {k: round(v, 2) for k, v in report.get("seconds", {}).items()}
        print(json.dumps(summary, indent=2))
    return 0
