"""``sparsemocap view``: play mocap files in a live 3D view (a local web page, viser)."""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "view",
        help="play a mocap file (and optionally a second one) in a live 3D web view",
        description="Serve a local web page (viser) that plays MOTION (.bvh or .amc) in 3D, with "
        "OTHER beside it when --compare is given. Open the printed address in a browser; "
        "rotate with the mouse; play/pause, frame and speed are in the side panel. "
        "Stop with Ctrl-C.",
    )
    p.add_argument("motion", metavar="MOTION", help="mocap file (.bvh or .amc)")
    p.add_argument("--compare", metavar="OTHER", help="second mocap file shown with the first")
    p.add_argument("--labels", nargs="+", metavar="LABEL", help="names of MOTION and OTHER")
    p.add_argument(
        "--side-by-side", action="store_true", help="shift the motions apart so they do not overlap"
    )
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to serve on (default 127.0.0.1: this machine only; 0.0.0.0 for the network)",
    )
    p.add_argument("--port", type=int, default=8080, help="port (default 8080; 0 picks a free one)")
    p.add_argument("--speed", type=float, default=1.0, help="playback speed (default 1)")
    p.add_argument("--once", action="store_true", help="play once and exit instead of looping")
    p.add_argument(
        "--stop-after",
        type=float,
        default=None,
        metavar="SECONDS",
        help="exit after this many seconds (for scripts and tests)",
    )
    p.add_argument("--asf", default=None, help="skeleton of an AMC MOTION (found by name when omitted)")
    p.add_argument("--units", default="cm", help="length unit of BVH files (default cm)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..errors import SparsemocapError
    from ..mocap_files import load_motion
    from ..render import make_scene, make_tracks
    from ..viewer import LiveView, free_port, play

    if args.speed <= 0:
        raise SparsemocapError("--speed must be positive")
    motions = [load_motion(args.motion, asf=args.asf, units=args.units)]
    if args.compare:
        motions.append(load_motion(args.compare, units=args.units))
    if args.labels is not None and len(args.labels) != len(motions):
        raise SparsemocapError(f"--labels: {len(args.labels)} names for {len(motions)} motions")
    tracks = make_tracks(motions, labels=args.labels)
    # The scene lays the tracks out (side by side) and gives the box to frame.
    scene = make_scene(
        tracks, fps=tracks[0].fps, max_frames=10**9, layout="side" if args.side_by_side else "overlay"
    )
    port = free_port(args.host) if args.port == 0 else args.port
    with LiveView(
        [t.parents for t in scene.tracks],
        labels=[t.label for t in scene.tracks],
        colors=[t.color for t in scene.tracks],
        host=args.host,
        port=port,
        title=motions[0].name or "sparsemocap",
        bounds=(scene.lo, scene.hi),
        floor=scene.floor,
        names=[list(t.names or ()) for t in scene.tracks] if all(t.names for t in scene.tracks) else None,
    ) as view:
        print(f"sparsemocap view: serving {view.url} (Ctrl-C to stop)", file=sys.stderr, flush=True)
        try:
            play(view, scene.tracks, speed=args.speed, loop=not args.once, stop_after=args.stop_after)
        except KeyboardInterrupt:
            pass
    return 0
