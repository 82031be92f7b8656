"""``sparsemocap demo``: reconstruct a held-out take and show it next to the truth."""

from __future__ import annotations

import argparse
from pathlib import Path

from .. import _core

#: the one default sensor list (sparsemocap::default_sensors(), C++)
_DEFAULT_SENSORS = ",".join(_core.DEFAULT_SENSORS)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="build a database, reconstruct a held-out take, write pictures",
        description="The main job for a new user: build a motion database from DATA_DIR without "
        "one performer, simulate 4 virtual sensors (wrists and ankles) on a take of "
        "that performer, reconstruct it, and write the reconstructed BVH, a "
        "side-by-side GIF and HTML page of truth and reconstruction, the per-frame "
        "error plot and a summary (also printed). Without DATA_DIR a small fixed set "
        "of CMU takes is downloaded into the cache first.",
    )
    p.add_argument(
        "data_dir",
        metavar="DATA_DIR",
        nargs="?",
        help="folder of ASF/AMC or BVH takes of at least two performers (default: download the CMU demo set)",
    )
    p.add_argument(
        "--out", default="sparsemocap-demo", metavar="DIR", help="output folder (default: ./sparsemocap-demo)"
    )
    p.add_argument("--performer", help="performer to hold out (default: the first by name)")
    p.add_argument("--take", help="test take, a file name or stem (default: the performer's longest take)")
    p.add_argument(
        "--sensors",
        default=_DEFAULT_SENSORS,
        help=f"virtual sensors (default: {_DEFAULT_SENSORS})",
    )
    p.add_argument("--db", metavar="DIR", help="database folder to build or reuse (default: OUT/database)")
    p.add_argument("--jobs", "-j", type=int, default=2, help="processes for the build (default: 2)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..demo import run_demo
    from ..progress import tqdm_progress
    from ..sites import parse_sensor_list
    from ._outputs import check_output_dir

    check_output_dir(args.out, "--out")  # before the build (issue 13, item 7)
    if args.db and not Path(args.db).is_dir():  # an existing database is reused, maybe read-only
        check_output_dir(args.db, "--db")
    data_dir = args.data_dir
    if data_dir is None:
        from ..download import fetch_demo_data

        data_dir = fetch_demo_data()
    progress, close = tqdm_progress("database", args.quiet)
    try:
        result = run_demo(
            data_dir,
            args.out,
            performer=args.performer,
            take=args.take,
            sensors=parse_sensor_list(args.sensors),
            db_dir=args.db,
            jobs=args.jobs,
            progress=progress,
        )
    finally:
        close()
    print(result.files["summary"].read_text(encoding="utf-8"), end="")
    print(f"  written to         {result.out_dir}")
    return 0
