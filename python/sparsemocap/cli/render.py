"""``sparsemocap render``: an animated GIF or a self-contained HTML page of a mocap file."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import SparsemocapError
from ._outputs import check_output_file


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "render",
        help="draw a mocap file (and optionally a second one) as a GIF or HTML animation",
        description="Render a motion (.bvh or .amc) as an animated GIF (matplotlib + Pillow) or as a "
        "self-contained HTML page with a 3D view you can rotate (no network needed to "
        "open it). The camera is fixed and frames the whole clip; a floor grid is drawn. "
        "With --compare a second motion is drawn in orange next to the first (grey-blue), "
        "overlaid or side by side.",
    )
    p.add_argument("motion", metavar="MOTION", help="mocap file (.bvh or .amc)")
    p.add_argument(
        "--compare",
        metavar="OTHER",
        help="second mocap file drawn with the first, e.g. a reconstruction next to the ground truth",
    )
    p.add_argument(
        "--out",
        "-o",
        required=True,
        metavar="FILE",
        help="output file: .gif or .html (the suffix chooses the format)",
    )
    p.add_argument(
        "--fps",
        type=float,
        default=None,
        help="output frame rate (frames are subsampled; default 15 for GIF, 30 for HTML)",
    )
    p.add_argument(
        "--max-frames",
        type=int,
        default=None,
        help="at most this many frames; the rate is lowered so the whole clip fits "
        "(default 240 for GIF, 3000 for HTML)",
    )
    p.add_argument("--title", default=None, help="title line (default: the file name and labels)")
    p.add_argument(
        "--labels",
        nargs="+",
        metavar="LABEL",
        default=None,
        help="legend names of MOTION and OTHER (default: their file names)",
    )
    p.add_argument(
        "--side-by-side",
        action="store_true",
        help="shift the motions apart so they do not overlap (default: overlaid)",
    )
    p.add_argument("--size", default="640x480", metavar="WxH", help="GIF size in pixels (default 640x480)")
    p.add_argument("--asf", default=None, help="skeleton of an AMC MOTION (found by name when omitted)")
    p.add_argument(
        "--units",
        default="cm",
        help="length unit of BVH files: cm, m, mm, inch or metres per unit (default cm)",
    )
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise SparsemocapError(f"--size must look like 640x480, not {text!r}") from None
    if not (64 <= w <= 4096 and 64 <= h <= 4096):
        raise SparsemocapError(f"--size {text}: width and height must be between 64 and 4096")
    return w, h


def run(args: argparse.Namespace) -> int:
    from ..mocap_files import load_motion
    from ..progress import tqdm_progress
    from ..render import GIF_FPS, GIF_MAX_FRAMES, HTML_FPS, HTML_MAX_FRAMES, render

    out = Path(args.out)
    kind = out.suffix.lower()
    if kind not in (".gif", ".html", ".htm"):
        raise SparsemocapError(f"--out {out}: use a .gif or .html file name")
    gif = kind == ".gif"
    check_output_file(out, "--out")
    if gif:
        _size(args.size)
    motions = [load_motion(args.motion, asf=args.asf, units=args.units)]
    if args.compare:
        motions.append(load_motion(args.compare, units=args.units))
    if args.labels is not None and len(args.labels) != len(motions):
        raise SparsemocapError(f"--labels: {len(args.labels)} names for {len(motions)} motions")
    options = dict(
        labels=args.labels,
        fps=args.fps if args.fps is not None else (GIF_FPS if gif else HTML_FPS),
        max_frames=args.max_frames
        if args.max_frames is not None
        else (GIF_MAX_FRAMES if gif else HTML_MAX_FRAMES),
        title=args.title,
        layout="side" if args.side_by_side else "overlay",
    )
    close = lambda: None  # noqa: E731
    if gif:
        options["size"] = _size(args.size)
        progress, close = tqdm_progress("render", quiet=args.quiet)
        options["progress"] = progress
    try:
        path = render(motions, out, **options)
    finally:
        close()
    if not args.quiet:
        print(f"wrote {path} ({path.stat().st_size / 1e3:.0f} kB)", file=sys.stderr)
    return 0
