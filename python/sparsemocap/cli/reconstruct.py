"""``sparsemocap reconstruct``: full-body motion from a sensor recording."""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

from ..reconstruction import default_settings
from ._options import add_frame_options

#: the one set of defaults (sparsemocap::ReconstructorConfig), for the help texts
_DEFAULTS = default_settings()


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "reconstruct",
        help="reconstruct full-body motion from a sensor recording",
        description="Reconstruct a full-body pose sequence from a sensor recording (CSV or NPZ, "
        "see the README) by online search of a motion database, and write it as BVH "
        "(three rotation channels per joint, six on the root, degrees). The pose is "
        "exact relative to the root; the root's heading and position in the BVH are "
        "integrated estimates. A recording at another frame rate than the database "
        "is resampled to the database rate (with a warning).",
    )
    p.add_argument("--db", required=True, metavar="DB_DIR", help="motion database directory")
    p.add_argument("--input", required=True, metavar="REC", help="sensor recording (.csv or .npz)")
    p.add_argument("--out", required=True, metavar="OUT.bvh", help="BVH file to write")
    p.add_argument(
        "--sensors",
        default=None,
        help="comma-separated sensors to use (default: every recording sensor that the "
        "database has, in the recording's order)",
    )
    p.add_argument(
        "--mode",
        choices=("select", "optimise"),
        default="select",
        help="pose synthesis: 'select' = pose of the best path (or a blend of the best "
        "--blend paths); 'optimise' = energy minimisation over the pose (prior "
        "of the best 32 paths' poses, smoothness, sensor control term) in C++",
    )
    p.add_argument(
        "--no-accel-edges",
        "--no-accel-reconstruction",
        dest="no_accel_reconstruction",
        action="store_true",
        help="no acceleration-reconstruction edges: temporal edges only (the Tautges 2011 baseline); "
        "--no-accel-reconstruction is the old spelling",
    )
    p.add_argument(
        "-k",
        type=int,
        default=None,
        help="nearest neighbours per frame (default: the ReconstructorConfig's, 1024)",
    )
    p.add_argument(
        "--window", type=int, default=None, help=f"graph window w in frames (default: {_DEFAULTS['window']})"
    )
    p.add_argument("--min-path", type=int, default=None, help="minimum path length M in [3, w] (default: w)")
    p.add_argument(
        "--max-step",
        type=int,
        default=None,
        help=f"largest database step of a temporal edge (default: {_DEFAULTS['max_step']})",
    )
    p.add_argument(
        "--blend",
        type=int,
        default=None,
        help=f"blend the poses of the best N paths by cost (default: {_DEFAULTS['blend']}; 1 = the best "
        "path's pose only, the paper's rule)",
    )
    p.add_argument(
        "--smoothing",
        choices=("causal", "zero-phase", "none"),
        default="causal",
        help="output smoothing: causal (live, small lag), zero-phase (offline, no lag) "
        "or none (default: causal)",
    )
    p.add_argument(
        "--no-orientation",
        action="store_true",
        help="ignore the recording's sensor orientations (by default a recording with orientation "
        "columns is searched with them: each sensor's orientation in the body heading frame)",
    )
    p.add_argument(
        "--orientation-weight",
        type=float,
        default=None,
        metavar="W",
        help=f"scale of the orientation features (default: {_DEFAULTS['orientation_weight']:g})",
    )
    p.add_argument(
        "--no-angular-velocity",
        action="store_true",
        help="ignore the recording's angular velocities (by default a recording with angular-velocity "
        "columns, a gyroscope's rates, is searched with them)",
    )
    p.add_argument(
        "--angular-velocity-weight",
        type=float,
        default=None,
        metavar="W",
        help=f"scale of the angular-velocity features (default: {_DEFAULTS['angular_velocity_weight']:g})",
    )
    add_frame_options(p)
    p.add_argument(
        "--positions",
        metavar="FILE",
        help="also write root-relative heading-frame joint positions (.csv or .npz)",
    )
    p.add_argument("--units", default="cm", help="length unit of the BVH written (default: cm)")
    p.add_argument(
        "--view",
        action="store_true",
        help="show the skeleton frame by frame in a live 3D view (a local web page, "
        "viser) while reconstructing, with the sensor signals beside it; paced at "
        "the database frame rate",
    )
    p.add_argument("--port", type=int, default=8080, help="port of the live view (default: 8080)")
    p.add_argument("--quiet", "-q", action="store_true", help="print no summary")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..bvh import units_to_metres, write_bvh
    from ..database import MotionDatabase
    from ..errors import SensorError
    from ..reconstruction import Reconstructor
    from ..recording import read_recording
    from ._outputs import check_input_file, check_output_file

    # Every output is checked before the reconstruction runs: a bad path
    # must not cost the work (issue 13, item 7).
    check_output_file(args.out, "--out")
    if args.positions:
        check_output_file(args.positions, "--positions")
    units_to_metres(args.units)
    check_input_file(args.input, "--input")
    db = MotionDatabase.open(args.db)
    recording = read_recording(args.input)
    if args.sensors:
        sensors = [s.strip() for s in args.sensors.split(",") if s.strip()]
    else:
        sensors = [s for s in recording.sites if s in db.site_names]
        if not sensors:
            raise SensorError(
                f"{args.input}: none of its sensors {list(recording.sites)} is in the "
                f"database ({list(db.site_names)})"
            )
    rec = Reconstructor(
        db,
        sensors,
        k=args.k,
        window=args.window,
        min_path=args.min_path,
        max_step=args.max_step,
        # the graph reports at least as many paths as are blended
        n_paths=None if args.blend is None else max(_DEFAULTS["n_paths"], args.blend),
        blend=args.blend,
        mode=args.mode,
        accel_edges=not args.no_accel_reconstruction,
        smoothing="none" if args.smoothing == "zero-phase" else args.smoothing,
        orientation_weight=args.orientation_weight,
        angular_velocity_weight=args.angular_velocity_weight,
        search_budget=args.search_budget,
        smoothing_spread=args.smoothing_spread,
    )
    # Every database stores its sites' orientations (a required array), so
    # the recording decides: with orientation columns they are searched.
    # None: with them when the recording has them, and a sensor without any
    # turns them off with a warning (Reconstructor.run), as for the rates
    use_orientation = False if args.no_orientation else None
    if recording.orientations is not None and use_orientation is None and not args.quiet:
        print(
            "sparsemocap reconstruct: searching with the recording's sensor orientations "
            "(--no-orientation to ignore them)",
            file=sys.stderr,
        )
    # the same for a gyroscope's rates; None: a sensor without any turns them off (a warning)
    use_angular = False if args.no_angular_velocity else None
    if recording.angular_velocities is not None and use_angular is None and not args.quiet:
        print(
            "sparsemocap reconstruct: searching with the recording's angular velocities "
            "(--no-angular-velocity to ignore them)",
            file=sys.stderr,
        )
    view, on_frame = _live_view(args, db, rec) if args.view else (None, None)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = rec.run(
                recording,
                smoothing=args.smoothing,
                on_frame=on_frame,
                orientation=use_orientation,
                angular_velocity=use_angular,
            )
    finally:
        if view is not None:
            view.close()
    for w in caught:
        print(f"sparsemocap reconstruct: warning: {w.message}", file=sys.stderr)
    write_bvh(result.motion, args.out, units=args.units)
    if args.positions:
        write_positions(args.positions, result.joint_positions, db.skeleton.names, db.fps)
    if not args.quiet:
        summary = {
            "frames": result.motion.n_frames,
            "sensors": list(result.sensors),
            "orientation": result.orientation,
            "angular_velocity": result.angular_velocity,
            "out": str(args.out),
            **{k: result.stats[k] for k in sorted(result.stats)},
        }
        print(json.dumps(summary, indent=2))
    return 0


def _live_view(args: argparse.Namespace, db, rec):
    """A viser view and the per-frame callback that feeds it, paced to real time."""
    from ..viewer import reconstruction_view

    view, on_frame = reconstruction_view(
        db.skeleton,
        rec.sensors,
        label="reconstruction",
        title=f"sparsemocap reconstruct {args.input}",
        port=args.port,
        pace_fps=db.fps,
    )
    print(f"sparsemocap reconstruct: live view at {view.url}", file=sys.stderr)
    return view, on_frame


def write_positions(path: str, positions, names, fps: float) -> None:
    """Joint positions ``[T, J, 3]`` (m) as NPZ (``positions``, ``names``, ``fps``) or CSV."""
    import numpy as np

    out = Path(path)
    if out.suffix.lower() == ".npz":
        np.savez(out, positions=np.asarray(positions, np.float32), names=np.array(names), fps=fps)
        return
    header = ["time"] + [f"{n}_{a}" for n in names for a in "xyz"]
    t = np.arange(len(positions)) / fps
    table = np.column_stack([t, np.asarray(positions).reshape(len(positions), -1)])
    np.savetxt(out, table, delimiter=",", header=",".join(header), comments="", fmt="%.6g")
