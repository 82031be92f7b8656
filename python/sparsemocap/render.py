"""Animations of mocap skeletons to share: an animated GIF and a self-contained HTML page.

What is drawn:

* Bones as lines from every node to its parent, one colour per motion (the
  first, e.g. the ground truth, in grey-blue; the second, e.g. a
  reconstruction, in orange), with a legend naming them.  Bones of the
  body's left side (known from the node names) are drawn in a lighter shade
  of the same colour, so that left and right, and so the facing direction,
  can be told apart.  Each skeleton also
  casts a faint "shadow" (its bones projected onto the floor), which helps
  to judge depth.
* A floor grid (0.5 m squares by default) at the height of the lowest point
  of any motion in any frame, covering the ground the motions cross.
* A fixed camera chosen from the bounding box of all frames of all motions,
  so that every body stays in view over the whole clip.  It looks across the
  longer horizontal extent of the box (a walk goes across the picture),
  turned by 30° and raised by 15° for depth.  World is Y-up (the package
  convention); nothing is mirrored.

Two motions are shown either **overlaid** (``layout="overlay"``, default:
both at their own positions, the usual way to compare a reconstruction with
the truth when both are expressed in the same frame) or **side by side**
(``layout="side"``: each one shifted across the picture so they never
overlap).

Frames are sampled on a common clock at the output rate (motions of
different frame rates or lengths are aligned by time; a shorter one holds
its last pose).  When the clip would need more than ``max_frames`` frames,
the output rate is lowered so that the whole clip still fits (playback stays
in real time).

GIF: matplotlib (Agg) 3D axes with equal aspect, quantised with one shared
palette by Pillow.  HTML: one page with no external resources; the frames
are embedded as JSON (integer millimetres) and a small inline script draws
them on a ``<canvas>`` with a perspective camera (drag to rotate, wheel to
zoom, double-click to reset, space to play/pause, arrow keys to step, a
frame slider; the address may carry a start state such as
``page.html#frame=120&yaw=90&pitch=20&zoom=0.8&paused``, yaw and pitch in
degrees).

Entry points: :func:`render_gif`, :func:`render_html` (motions or position
arrays) and :func:`render_positions` (raw ``[T, J, 3]`` arrays plus parents,
format chosen by the file suffix).
"""

from __future__ import annotations

import html
import json
import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Union

import numpy as np

from .atomic import atomic_path
from .errors import SparsemocapError
from .progress import ProgressCallback
from .skeleton import Motion

__all__ = [
    "Track",
    "Scene",
    "COLORS",
    "make_tracks",
    "make_scene",
    "render_gif",
    "render_html",
    "render_positions",
    "render",
    "frames_json",
    "lighter",
]

#: Colours of the motions in order: ground truth grey-blue, reconstruction
#: orange, then further distinct colours.
COLORS = ("#4c72b0", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")

GIF_FPS = 15.0
GIF_MAX_FRAMES = 240
HTML_FPS = 30.0
HTML_MAX_FRAMES = 3000
GRID_STEP = 0.5  # metres
_YAW_OFFSET = math.radians(30.0)
_PITCH = math.radians(15.0)

MotionLike = Union[Motion, np.ndarray, "Track"]


@dataclass
class Track:
    """One skeleton animation: global positions of its nodes over time.

    Attributes:
        positions: ``[T, J, 3]`` world positions, metres, Y-up.
        parents: ``[J]`` parent index of every node, ``-1`` for the root.
        fps: frame rate of ``positions``.
        label: name shown in the legend.
        color: line colour (``#rrggbb``).
        names: node names, if known; bones of the body's left side
            (``lfemur``, ``LeftArm``, ``UpperArm_L``, …) are then drawn in a
            lighter shade, so that left and right can be told apart.
    """

    positions: np.ndarray
    parents: np.ndarray
    fps: float
    label: str
    color: str
    names: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        self.positions = np.asarray(self.positions, dtype=np.float64)
        self.parents = np.asarray(self.parents, dtype=np.int64)
        if self.positions.ndim != 3 or self.positions.shape[2] != 3 or self.positions.shape[0] < 1:
            raise SparsemocapError(
                f"positions of {self.label!r} must have shape [T>=1, J, 3], got {self.positions.shape}"
            )
        j = self.positions.shape[1]
        if self.parents.shape != (j,):
            raise SparsemocapError(
                f"parents of {self.label!r} must have {j} entries (one per node), got {self.parents.shape}"
            )
        if np.any(self.parents >= np.arange(j)) or np.any(self.parents < -1):
            raise SparsemocapError(f"parents of {self.label!r} must point to earlier nodes or be -1")
        if not np.all(np.isfinite(self.positions)):
            raise SparsemocapError(f"positions of {self.label!r} contain NaN or infinity")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise SparsemocapError(f"frame rate of {self.label!r} must be positive, got {self.fps}")

    @property
    def n_frames(self) -> int:
        """Frames of the track."""
        return int(self.positions.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.n_frames - 1) / self.fps

    def bones(self) -> np.ndarray:
        """``[B, 2]`` (child, parent) node pairs."""
        child = np.flatnonzero(self.parents >= 0)
        return np.stack([child, self.parents[child]], axis=1)

    def left_nodes(self) -> np.ndarray:
        """``[J]`` bool: nodes on the body's left side (by name; all False without names)."""
        if self.names is None or len(self.names) != len(self.parents):
            return np.zeros(len(self.parents), dtype=bool)
        return np.array([bool(_LEFT.search(n)) for n in self.names])


# ASF (lfemur, lhumerus_end, …), CMU BVH (LeftArm, LHipJoint), Bandai (UpperArm_L), mixamo (mixamorig:LeftArm)
_LEFT = re.compile(
    r"^(l(hip|femur|tibia|foot|toes|clavicle|humerus|radius|wrist|hand|fingers|thumb|shoulder)"
    r"|left|l_)|[_.:]l$|[_.:]left|^left|(?<=:)left|_l_",
    re.IGNORECASE,
)


def make_tracks(
    motions: Sequence[MotionLike],
    *,
    labels: Sequence[str] | None = None,
    parents: Sequence[Any] | np.ndarray | None = None,
    source_fps: float | Sequence[float] | None = None,
    colors: Sequence[str] | None = None,
    names: Sequence[Any] | None = None,
) -> list[Track]:
    """Turn motions or position arrays into :class:`Track` objects.

    Args:
        motions: :class:`~sparsemocap.skeleton.Motion` objects (positions by
            forward kinematics), ``[T, J, 3]`` arrays (then ``parents`` and
            ``source_fps`` are needed) or tracks (passed through).
        labels: legend names; default the motion names, else "motion 1", ….
        parents: for arrays, one ``[J]`` parent array for all or one per item.
        source_fps: for arrays, one frame rate for all or one per item.
        colors: line colours; default :data:`COLORS`.
        names: for arrays, node names (one list for all or one per item),
            used to shade the left side.
    """
    from .forward_kinematics import motion_positions

    if len(motions) == 0:
        raise SparsemocapError("nothing to render: no motion given")
    n = len(motions)
    if labels is not None and len(labels) != n:
        raise SparsemocapError(f"{len(labels)} labels for {n} motions")
    colors = list(colors) if colors is not None else [COLORS[i % len(COLORS)] for i in range(n)]
    tracks = []
    for i, m in enumerate(motions):
        label = labels[i] if labels is not None else None
        if isinstance(m, Track):
            tracks.append(
                m if label is None else Track(m.positions, m.parents, m.fps, label, m.color, m.names)
            )
            continue
        if isinstance(m, Motion):
            pos = motion_positions(m).positions
            tracks.append(
                Track(
                    pos,
                    m.skeleton.parents,
                    m.fps,
                    label or m.name or f"motion {i + 1}",
                    colors[i],
                    m.skeleton.names,
                )
            )
            continue
        arr = np.asarray(m, dtype=np.float64)
        if parents is None:
            raise SparsemocapError("position arrays need their skeleton's parents (parents=...)")
        par = parents[i] if _is_per_item(parents, n) else parents
        if source_fps is None:
            raise SparsemocapError("position arrays need their frame rate (source_fps=...)")
        fps = source_fps[i] if isinstance(source_fps, (list, tuple, np.ndarray)) else source_fps
        nm = None
        if names is not None:
            nm = tuple(names[i]) if _is_per_item(names, n) else tuple(names)
        tracks.append(Track(arr, np.asarray(par), float(fps), label or f"motion {i + 1}", colors[i], nm))
    return tracks


def _is_per_item(parents: Any, n: int) -> bool:
    if isinstance(parents, np.ndarray):
        return parents.ndim == 2 or parents.dtype == object
    return len(parents) == n and all(isinstance(p, (list, tuple, np.ndarray)) for p in parents)


@dataclass
class Scene:
    """Tracks sampled on a common clock, laid out, with the camera and floor.

    Attributes:
        tracks: the tracks (with ``layout`` offsets applied to positions).
        fps: output frame rate.
        frames: ``[N]`` output frame times in seconds.
        indices: per track ``[N]`` source frame index shown at each output frame.
        lo, hi: ``[3]`` bounding box of all frames of all tracks (metres).
        floor: height of the floor (lowest ``y`` of any node in any frame).
        grid: ``(xmin, xmax, zmin, zmax, step)`` of the floor grid.
        yaw, pitch: camera direction (radians); the camera sits at
            ``target + d·(cos p sin y, sin p, cos p cos y)``.
        title: title line.
    """

    tracks: list[Track]
    fps: float
    frames: np.ndarray
    indices: list[np.ndarray]
    lo: np.ndarray
    hi: np.ndarray
    floor: float
    grid: tuple[float, float, float, float, float]
    yaw: float
    pitch: float
    title: str

    @property
    def n_frames(self) -> int:
        """Frames of the animation."""
        return int(self.frames.shape[0])

    @property
    def target(self) -> np.ndarray:
        """Centre of the scene's bounding box, where the camera looks."""
        return (self.lo + self.hi) / 2


def make_scene(
    tracks: Sequence[Track],
    *,
    fps: float,
    max_frames: int,
    layout: str = "overlay",
    title: str = "",
    grid_step: float = GRID_STEP,
    gif_timing: bool = False,
) -> Scene:
    """Sample ``tracks`` at ``fps`` (lowered to fit ``max_frames``), lay them out, frame the camera.

    With ``gif_timing`` the rate is adjusted so that one frame lasts a whole
    number of centiseconds (at least 2), as GIF stores it.
    """
    if layout not in ("overlay", "side"):
        raise SparsemocapError(f"layout must be 'overlay' or 'side', not {layout!r}")
    if not (np.isfinite(fps) and fps > 0):
        raise SparsemocapError(f"output frame rate must be positive, got {fps}")
    if max_frames < 1:
        raise SparsemocapError(f"max_frames must be at least 1, got {max_frames}")
    tracks = [Track(t.positions.copy(), t.parents, t.fps, t.label, t.color, t.names) for t in tracks]
    duration = max(t.duration for t in tracks)
    n = int(math.floor(duration * fps + 1e-9)) + 1
    if n > max_frames:
        fps = (max_frames - 1) / duration if max_frames > 1 else fps
    if gif_timing:
        # GIF delays are whole centiseconds (and browsers slow down delays
        # under 20 ms): use the nearest rate whose frame delay is exact and
        # that still fits the whole clip in max_frames.
        cs = max(2, int(round(100.0 / fps)))
        while cs < 65535 and int(math.floor(duration * 100.0 / cs + 1e-9)) + 1 > max_frames:
            cs += 1
        fps = 100.0 / cs
    n = min(int(math.floor(duration * fps + 1e-9)) + 1, max_frames)
    times = np.arange(n) / fps
    indices = [np.clip(np.rint(times * t.fps).astype(np.int64), 0, t.n_frames - 1) for t in tracks]

    # Camera: look across the longer horizontal extent of everything.
    all_pos = np.concatenate([t.positions.reshape(-1, 3) for t in tracks])
    ext = all_pos.max(0) - all_pos.min(0)
    across_x = ext[0] >= ext[2]
    if layout == "side" and len(tracks) > 1:
        axis = 0 if across_x else 2
        sign = 1.0 if across_x else -1.0  # screen right is +x (front view) or -z (side view)
        cursor = None
        for t in tracks:
            lo_t = t.positions[..., axis].min()
            hi_t = t.positions[..., axis].max()
            if cursor is not None:
                if sign > 0:
                    shift = cursor - lo_t
                else:
                    shift = cursor - hi_t
                t.positions[..., axis] += shift
                lo_t, hi_t = lo_t + shift, hi_t + shift
            margin = 0.4
            cursor = hi_t + margin if sign > 0 else lo_t - margin
        all_pos = np.concatenate([t.positions.reshape(-1, 3) for t in tracks])
    lo, hi = all_pos.min(0), all_pos.max(0)
    floor = float(lo[1])
    yaw = (0.0 if across_x else math.pi / 2) + _YAW_OFFSET
    pad = max(grid_step, 0.25)
    g = (
        math.floor((lo[0] - pad) / grid_step) * grid_step,
        math.ceil((hi[0] + pad) / grid_step) * grid_step,
        math.floor((lo[2] - pad) / grid_step) * grid_step,
        math.ceil((hi[2] + pad) / grid_step) * grid_step,
        float(grid_step),
    )
    return Scene(tracks, float(fps), times, indices, lo, hi, floor, g, yaw, _PITCH, title)


def lighter(color: str, amount: float = 0.45) -> str:
    """``color`` mixed with white (the shade of left-side bones)."""
    c = color.lstrip("#")
    rgb = [int(c[k : k + 2], 16) for k in (0, 2, 4)]
    return "#" + "".join(f"{round(v + (255 - v) * amount):02x}" for v in rgb)


def _default_title(tracks: Sequence[Track], motions: Sequence[MotionLike]) -> str:
    first = motions[0]
    if isinstance(first, Motion):
        extra = ", ".join(x for x in (first.performer, first.motion_class) if x)
        name = first.name or tracks[0].label
        return f"{name} ({extra})" if extra else name
    return " vs ".join(t.label for t in tracks)


def _check_suffix(path: Path, suffixes: tuple[str, ...], what: str) -> None:
    if path.suffix.lower() not in suffixes:
        raise SparsemocapError(f"{path}: a {what} file must end in {' or '.join(suffixes)}")


def _atomic_write(path: Path, write) -> None:
    """``write(tmp)`` then rename onto ``path`` (:func:`sparsemocap.atomic.atomic_path`)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        write(tmp)


# --------------------------------------------------------------------------- GIF


def _plot_coords(p: np.ndarray) -> np.ndarray:
    """World (x, y up, z) to matplotlib's (X, Y, Z up): (x, -z, y), a rotation (no mirror)."""
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def render_gif(
    motions: Sequence[MotionLike],
    path: str | os.PathLike[str],
    *,
    labels: Sequence[str] | None = None,
    fps: float = GIF_FPS,
    max_frames: int = GIF_MAX_FRAMES,
    title: str | None = None,
    layout: str = "overlay",
    parents: Any = None,
    source_fps: float | Sequence[float] | None = None,
    colors: Sequence[str] | None = None,
    size: tuple[int, int] = (640, 480),
    names: Sequence[Any] | None = None,
    progress: ProgressCallback | None = None,
) -> Path:
    """Write an animated GIF of one or more motions.

    Args:
        motions: motions, ``[T, J, 3]`` position arrays or tracks (see
            :func:`make_tracks`; arrays need ``parents`` and ``source_fps``).
        path: output ``.gif`` file (written atomically).
        labels: legend names.
        fps: output frame rate (frames are subsampled; default 15).
        max_frames: at most this many frames; the rate is lowered to fit.
        title: title line; default the first motion's name and labels.
        layout: ``"overlay"`` or ``"side"`` (side by side).
        size: ``(width, height)`` in pixels.
        names: for arrays, node names (to shade the left side lighter).
        progress: called as ``progress(done, total, "frame")``.

    Returns:
        The path written.
    """
    path = Path(path)
    _check_suffix(path, (".gif",), "GIF")
    tracks = make_tracks(
        motions, labels=labels, parents=parents, source_fps=source_fps, colors=colors, names=names
    )
    scene = make_scene(
        tracks,
        fps=fps,
        max_frames=max_frames,
        layout=layout,
        gif_timing=True,
        title=_default_title(tracks, motions) if title is None else title,
    )
    frames = _gif_frames(scene, size, progress)
    duration_ms = int(round(1000.0 / scene.fps))

    def write(tmp: Path) -> None:
        frames[0].save(
            tmp,
            format="GIF",
            save_all=True,
            append_images=frames[1:],
            duration=duration_ms,
            loop=0,
            disposal=1,
        )

    _atomic_write(path, write)
    return path


def _fit_box(
    fig: Any, ax: Any, aspect: tuple, lo: np.ndarray, hi: np.ndarray, area: tuple[float, float, float, float]
) -> None:
    """Zoom and move the 3D axes so that the projected box fills ``area``
    (figure fractions ``x0, y0, x1, y1``)."""
    from mpl_toolkits.mplot3d import proj3d

    corners = np.array(
        [[(hi if c & 1 else lo)[0], (hi if c & 2 else lo)[1], (hi if c & 4 else lo)[2]] for c in range(8)]
    )
    size = fig.get_size_inches() * fig.dpi
    zoom = 1.0
    for _ in range(5):
        fig.canvas.draw()
        xs, ys, _z = proj3d.proj_transform(corners[:, 0], corners[:, 1], corners[:, 2], ax.get_proj())
        frac = ax.transData.transform(np.column_stack([xs, ys])) / size
        w, h = np.ptp(frac[:, 0]), np.ptp(frac[:, 1])
        scale = min((area[2] - area[0]) / max(w, 1e-6), (area[3] - area[1]) / max(h, 1e-6))
        centre = (frac.min(0) + frac.max(0)) / 2
        want = np.array([(area[0] + area[2]) / 2, (area[1] + area[3]) / 2])
        pos = ax.get_position()
        ax.set_position((pos.x0 + want[0] - centre[0], pos.y0 + want[1] - centre[1], pos.width, pos.height))
        if abs(scale - 1.0) < 0.01:
            break
        zoom *= scale
        ax.set_box_aspect(aspect, zoom=zoom)


def _gif_frames(scene: Scene, size: tuple[int, int], progress: ProgressCallback | None) -> list:
    try:
        import matplotlib

        matplotlib.use("Agg", force=False)
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D
        from mpl_toolkits.mplot3d.art3d import Line3DCollection
        from PIL import Image
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise SparsemocapError(
            f"GIF output needs matplotlib and Pillow ({exc.name} is missing): pip install 'sparsemocap[plot]'"
        ) from exc

    width, height = size
    dpi = 100
    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi, facecolor="white")
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0), projection="3d")
    ax.set_proj_type("persp", focal_length=2.0)  # a 53° lens: little distortion
    xmin, xmax, zmin, zmax, step = scene.grid
    # The camera frames the bounding box of every frame (plus a small margin),
    # standing on the floor; the grid may run out to the picture's edges.
    margin = 0.1
    box_lo = _plot_coords(scene.lo - margin)
    box_hi = _plot_coords(scene.hi + margin)
    box_lo, box_hi = np.minimum(box_lo, box_hi), np.maximum(box_lo, box_hi)
    box_lo[2] = scene.floor
    ax.set_xlim(box_lo[0], box_hi[0])
    ax.set_ylim(box_lo[1], box_hi[1])
    ax.set_zlim(box_lo[2], box_hi[2])
    aspect = tuple(np.maximum(box_hi - box_lo, 1e-3))
    ax.set_box_aspect(aspect)
    ax.view_init(
        elev=math.degrees(scene.pitch),
        azim=math.degrees(math.atan2(-math.cos(scene.yaw), math.sin(scene.yaw))),
    )
    ax.set_axis_off()
    legend_rows = (len(scene.tracks) + 2) // 3
    top = 1.0 - (30 + 22 * legend_rows) / height
    _fit_box(fig, ax, aspect, box_lo, box_hi, (0.03, 0.07, 0.97, top))

    grid_segments = []
    for x in np.arange(xmin, xmax + step / 2, step):
        grid_segments.append([(x, -zmin, scene.floor), (x, -zmax, scene.floor)])
    for z in np.arange(zmin, zmax + step / 2, step):
        grid_segments.append([(xmin, -z, scene.floor), (xmax, -z, scene.floor)])
    ax.add_collection3d(Line3DCollection(grid_segments, colors="#c8c8c8", linewidths=0.6), autolim=False)

    bone_art, shadow_art, bones = [], [], []
    for t in scene.tracks:
        b = t.bones()
        bones.append(b)
        empty = np.zeros((len(b), 2, 3))
        left = t.left_nodes()[b[:, 0]]
        shadow = Line3DCollection(empty, colors="#000000", linewidths=2.0, alpha=0.10)
        lines = Line3DCollection(
            empty, colors=[lighter(t.color) if lf else t.color for lf in left], linewidths=2.4
        )
        ax.add_collection3d(shadow, autolim=False)
        ax.add_collection3d(lines, autolim=False)
        bone_art.append(lines)
        shadow_art.append(shadow)
    handles = [Line2D([], [], color=t.color, lw=2.4, label=t.label) for t in scene.tracks]
    title_h = 28 / height  # figure fraction of the title line
    if scene.title:
        fig.text(0.02, 1.0 - title_h / 2, scene.title, fontsize=10, va="center", ha="left")
    fig.legend(
        handles=handles,
        loc="upper left",
        bbox_to_anchor=(0.01, 1.0 - title_h + 0.01),
        fontsize=8,
        frameon=False,
        ncols=min(len(handles), 3),
        handlelength=1.6,
    )
    label = fig.text(0.02, 0.02, "", fontsize=8, color="#333333", family="monospace")
    fig.text(0.98, 0.02, f"grid {step:g} m", fontsize=8, color="#777777", ha="right")

    images = []
    palette_image = None  # one palette for every frame: no flicker, small file
    first = scene.tracks[0]
    for k in range(scene.n_frames):
        for t, b, lines, shadow, idx in zip(scene.tracks, bones, bone_art, shadow_art, scene.indices):
            p = _plot_coords(t.positions[idx[k]])
            seg = np.stack([p[b[:, 0]], p[b[:, 1]]], axis=1)
            lines.set_segments(seg)
            sh = seg.copy()
            sh[..., 2] = scene.floor
            shadow.set_segments(sh)
        label.set_text(
            f"t = {scene.frames[k]:6.2f} s   frame {scene.indices[0][k] + 1}/{first.n_frames}"
            f" @ {first.fps:g} fps"
        )
        fig.canvas.draw()
        rgba = np.asarray(fig.canvas.buffer_rgba())
        img = Image.fromarray(rgba[..., :3].copy())
        if palette_image is None:
            palette_image = img.quantize(colors=96, method=Image.Quantize.MEDIANCUT)
            img = palette_image
        else:
            img = img.quantize(palette=palette_image, dither=Image.Dither.NONE)
        images.append(img)
        if progress is not None:
            progress(k + 1, scene.n_frames, "frame")
    return images


# --------------------------------------------------------------------------- HTML


def frames_json(scene: Scene) -> dict:
    """The data embedded in the HTML page.

    Keys: ``title``, ``fps`` (output rate), ``n_frames``, ``times`` (s),
    ``units`` (``"mm"``), ``floor`` (mm), ``grid`` (``xmin, xmax, zmin, zmax,
    step`` in mm), ``bounds`` (``[[x, y, z] lo, hi]`` mm), ``camera``
    (``yaw``, ``pitch`` radians, ``target`` mm) and ``tracks``: per track
    ``label``, ``color``, ``color_left`` (lighter, for left-side bones),
    ``fps`` (source), ``parents`` ``[J]``, ``left`` (indices of left-side
    nodes), ``source_frames`` ``[N]`` and ``positions`` ``[N][J][3]``
    integer mm.
    """

    def mm(a: np.ndarray) -> Any:
        return np.rint(np.asarray(a) * 1000.0).astype(np.int64).tolist()

    tracks = []
    for t, idx in zip(scene.tracks, scene.indices):
        tracks.append(
            {
                "label": t.label,
                "color": t.color,
                "fps": t.fps,
                "color_left": lighter(t.color),
                "parents": t.parents.tolist(),
                "left": np.flatnonzero(t.left_nodes()).tolist(),
                "source_frames": idx.tolist(),
                "positions": mm(t.positions[idx]),
            }
        )
    xmin, xmax, zmin, zmax, step = scene.grid
    return {
        "title": scene.title,
        "fps": scene.fps,
        "n_frames": scene.n_frames,
        "times": [round(float(x), 4) for x in scene.frames],
        "units": "mm",
        "floor": int(round(scene.floor * 1000)),
        "grid": [int(round(v * 1000)) for v in (xmin, xmax, zmin, zmax, step)],
        "bounds": [mm(scene.lo), mm(scene.hi)],
        "camera": {"yaw": scene.yaw, "pitch": scene.pitch, "target": mm(scene.target)},
        "tracks": tracks,
    }


def render_html(
    motions: Sequence[MotionLike],
    path: str | os.PathLike[str],
    *,
    labels: Sequence[str] | None = None,
    fps: float = HTML_FPS,
    max_frames: int = HTML_MAX_FRAMES,
    title: str | None = None,
    layout: str = "overlay",
    parents: Any = None,
    source_fps: float | Sequence[float] | None = None,
    colors: Sequence[str] | None = None,
    names: Sequence[Any] | None = None,
) -> Path:
    """Write a self-contained HTML page with an interactive 3D view of the motions.

    The page needs no network: the script and the frames (JSON, integer mm)
    are inline.  Arguments as for :func:`render_gif` (default 30 fps, at
    most 3000 frames).

    Returns:
        The path written.
    """
    path = Path(path)
    _check_suffix(path, (".html", ".htm"), "HTML")
    tracks = make_tracks(
        motions, labels=labels, parents=parents, source_fps=source_fps, colors=colors, names=names
    )
    scene = make_scene(
        tracks,
        fps=fps,
        max_frames=max_frames,
        layout=layout,
        title=_default_title(tracks, motions) if title is None else title,
    )
    page = _html_page(scene)
    _atomic_write(path, lambda tmp: tmp.write_text(page, encoding="utf-8"))
    return path


def _html_page(scene: Scene) -> str:
    data = json.dumps(frames_json(scene), separators=(",", ":"))
    # Inside <script>, "</" could close the element: escape every "<".
    data = data.replace("<", "\\u003c")
    legend = "".join(
        f'<span class="key"><i style="background:{html.escape(t.color)}"></i>{html.escape(t.label)}</span>'
        for t in scene.tracks
    )
    title = html.escape(scene.title or "sparsemocap")
    return (
        _HTML_TEMPLATE.replace("%TITLE%", title)
        .replace("%LEGEND%", legend)
        .replace("%DATA%", data)
        .replace("%SCRIPT%", _VIEWER_JS)
    )


_HTML_TEMPLATE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="sparsemocap render">
<title>%TITLE%</title>
<style>
  html, body { margin: 0; height: 100%; font: 14px system-ui, sans-serif; color: #222; background: #fff; }
  body { display: flex; flex-direction: column; }
  header { padding: 6px 12px; display: flex; gap: 18px; align-items: baseline; flex-wrap: wrap; }
  header h1 { font-size: 15px; margin: 0; font-weight: 600; }
  .key { margin-right: 14px; white-space: nowrap; }
  .key i { display: inline-block; width: 22px; height: 4px; margin: 0 6px 3px 0; vertical-align: middle; }
  #wrap { flex: 1; min-height: 200px; position: relative; }
  canvas { position: absolute; inset: 0; width: 100%; height: 100%; cursor: grab; touch-action: none; }
  footer { padding: 6px 12px; display: flex; gap: 10px; align-items: center; }
  footer input[type=range] { flex: 1; }
  #clock { font-family: ui-monospace, monospace; font-size: 12px; min-width: 15em; }
  .hint { color: #888; font-size: 12px; }
  button, select { font: inherit; }
</style>
</head>
<body>
<header><h1>%TITLE%</h1><div>%LEGEND%</div>
<span class="hint">drag: rotate &middot; wheel: zoom &middot; double-click: reset &middot; space: play/pause &middot; &larr;/&rarr;: step</span></header>
<div id="wrap"><canvas id="view"></canvas></div>
<footer>
<button id="play" type="button">Pause</button>
<input id="slider" type="range" min="0" value="0" step="1" aria-label="frame">
<select id="speed" aria-label="speed"><option value="0.25">0.25&times;</option><option value="0.5">0.5&times;</option>
<option value="1" selected>1&times;</option><option value="2">2&times;</option></select>
<span id="clock"></span>
</footer>
<script type="application/json" id="motion-data">%DATA%</script>
<script>
%SCRIPT%
</script>
</body>
</html>
"""

_VIEWER_JS = r"""
(function () {
  "use strict";
  var D = JSON.parse(document.getElementById("motion-data").textContent);
  var canvas = document.getElementById("view"), ctx = canvas.getContext("2d");
  var slider = document.getElementById("slider"), playBtn = document.getElementById("play");
  var speedSel = document.getElementById("speed"), clock = document.getElementById("clock");
  var N = D.n_frames, FOV = 40 * Math.PI / 180;
  var target = D.camera.target.map(function (v) { return v / 1000; });
  var cam = { yaw: 0, pitch: 0, dist: 1, zoom: 1 };
  var frame = 0, playing = N > 1, t0 = null, f0 = 0;
  slider.max = String(N - 1);
  var tracks = D.tracks.map(function (t) {
    var isLeft = {}, sides = [[], []];
    t.left.forEach(function (j) { isLeft[j] = true; });
    for (var j = 0; j < t.parents.length; j++)
      if (t.parents[j] >= 0) sides[isLeft[j] ? 1 : 0].push([j, t.parents[j]]);
    return { t: t, bones: sides[0].concat(sides[1]), sides: sides };
  });

  function basis() {
    var cp = Math.cos(cam.pitch), sp = Math.sin(cam.pitch), cy = Math.cos(cam.yaw), sy = Math.sin(cam.yaw);
    var back = [cp * sy, sp, cp * cy];            // from target to eye
    var f = [-back[0], -back[1], -back[2]];       // viewing direction
    var r = [f[1] * 0 - f[2] * 1, f[2] * 0 - f[0] * 0, f[0] * 1 - f[1] * 0]; // f x up
    var n = Math.hypot(r[0], r[1], r[2]) || 1; r = [r[0] / n, r[1] / n, r[2] / n];
    var u = [r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2], r[0] * f[1] - r[1] * f[0]];
    return { f: f, r: r, u: u, back: back };
  }
  function focal() { return 0.5 * canvas.height / Math.tan(FOV / 2); }
  // Distance at which every corner of the bounding box fits the canvas.
  function fitDistance() {
    var B = basis(), F = focal(), lo = D.bounds[0], hi = D.bounds[1], d = 0.5;
    var hw = 0.45 * canvas.width, hh = 0.45 * canvas.height;
    for (var c = 0; c < 8; c++) {
      var p = [(c & 1 ? hi[0] : lo[0]) / 1000 - target[0], (c & 2 ? hi[1] : lo[1]) / 1000 - target[1],
               (c & 4 ? hi[2] : lo[2]) / 1000 - target[2]];
      var x = p[0] * B.r[0] + p[1] * B.r[1] + p[2] * B.r[2];
      var y = p[0] * B.u[0] + p[1] * B.u[1] + p[2] * B.u[2];
      var z = p[0] * B.f[0] + p[1] * B.f[1] + p[2] * B.f[2];
      d = Math.max(d, Math.abs(x) * F / hw - z, Math.abs(y) * F / hh - z);
    }
    return d;
  }
  function resetView() {
    cam.yaw = D.camera.yaw; cam.pitch = D.camera.pitch; cam.zoom = 1;
    resize(); cam.dist = fitDistance(); draw();
  }
  function resize() {
    var dpr = window.devicePixelRatio || 1, rect = canvas.getBoundingClientRect();
    canvas.width = Math.max(1, Math.round(rect.width * dpr));
    canvas.height = Math.max(1, Math.round(rect.height * dpr));
  }
  function projector() {
    var B = basis(), F = focal(), dist = cam.dist * cam.zoom;
    var eye = [target[0] + B.back[0] * dist, target[1] + B.back[1] * dist, target[2] + B.back[2] * dist];
    var cx = canvas.width / 2, cy = canvas.height / 2;
    return function (x, y, z) {
      var dx = x - eye[0], dy = y - eye[1], dz = z - eye[2];
      var zc = dx * B.f[0] + dy * B.f[1] + dz * B.f[2];
      if (zc < 0.05) return null;
      var s = F / zc;
      return [cx + s * (dx * B.r[0] + dy * B.r[1] + dz * B.r[2]),
              cy - s * (dx * B.u[0] + dy * B.u[1] + dz * B.u[2])];
    };
  }
  function line(P, a, b) {
    var p = P(a[0], a[1], a[2]), q = P(b[0], b[1], b[2]);
    if (p && q) { ctx.moveTo(p[0], p[1]); ctx.lineTo(q[0], q[1]); }
  }
  function draw() {
    var P = projector(), dpr = window.devicePixelRatio || 1, g = D.grid, fl = D.floor / 1000;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = "#ffffff"; ctx.fillRect(0, 0, canvas.width, canvas.height);
    ctx.lineCap = "round";
    ctx.beginPath(); ctx.strokeStyle = "#d0d0d0"; ctx.lineWidth = 1 * dpr;
    for (var x = g[0]; x <= g[1] + 1; x += g[4]) line(P, [x / 1000, fl, g[2] / 1000], [x / 1000, fl, g[3] / 1000]);
    for (var z = g[2]; z <= g[3] + 1; z += g[4]) line(P, [g[0] / 1000, fl, z / 1000], [g[1] / 1000, fl, z / 1000]);
    ctx.stroke();
    tracks.forEach(function (T) {
      var pos = T.t.positions[frame];
      ctx.beginPath(); ctx.strokeStyle = "rgba(0,0,0,0.10)"; ctx.lineWidth = 3 * dpr;
      T.bones.forEach(function (b) {
        var a = pos[b[0]], c = pos[b[1]];
        line(P, [a[0] / 1000, fl, a[2] / 1000], [c[0] / 1000, fl, c[2] / 1000]);
      });
      ctx.stroke();
    });
    tracks.forEach(function (T) {
      var pos = T.t.positions[frame];
      [T.t.color, T.t.color_left].forEach(function (color, side) {
        ctx.beginPath(); ctx.strokeStyle = color; ctx.lineWidth = 3 * dpr;
        T.sides[side].forEach(function (b) {
          var a = pos[b[0]], c = pos[b[1]];
          line(P, [a[0] / 1000, a[1] / 1000, a[2] / 1000], [c[0] / 1000, c[1] / 1000, c[2] / 1000]);
        });
        ctx.stroke();
      });
    });
    var t1 = D.tracks[0];
    clock.textContent = "t = " + D.times[frame].toFixed(2) + " s  frame " + (t1.source_frames[frame] + 1) +
      " (" + (frame + 1) + "/" + N + ")";
    slider.value = String(frame);
  }
  function setFrame(k) { frame = Math.max(0, Math.min(N - 1, k)); draw(); }
  function setPlaying(on) {
    playing = on && N > 1; playBtn.textContent = playing ? "Pause" : "Play"; t0 = null;
    if (playing) requestAnimationFrame(tick);
  }
  function tick(now) {
    if (!playing) return;
    if (t0 === null) { t0 = now; f0 = frame; }
    var k = f0 + Math.floor((now - t0) / 1000 * D.fps * parseFloat(speedSel.value));
    if (k >= N) { t0 = now; f0 = 0; k = 0; }
    if (k !== frame) setFrame(k);
    requestAnimationFrame(tick);
  }
  var drag = null;
  canvas.addEventListener("pointerdown", function (e) {
    drag = { x: e.clientX, y: e.clientY, yaw: cam.yaw, pitch: cam.pitch };
    canvas.setPointerCapture(e.pointerId); canvas.style.cursor = "grabbing";
  });
  canvas.addEventListener("pointermove", function (e) {
    if (!drag) return;
    cam.yaw = drag.yaw - (e.clientX - drag.x) * 0.01;
    cam.pitch = Math.max(-1.45, Math.min(1.45, drag.pitch + (e.clientY - drag.y) * 0.01));
    draw();
  });
  function endDrag() { drag = null; canvas.style.cursor = "grab"; }
  canvas.addEventListener("pointerup", endDrag);
  canvas.addEventListener("pointercancel", endDrag);
  canvas.addEventListener("wheel", function (e) {
    e.preventDefault();
    cam.zoom = Math.max(0.1, Math.min(20, cam.zoom * Math.exp(e.deltaY * 0.001)));
    draw();
  }, { passive: false });
  canvas.addEventListener("dblclick", resetView);
  slider.addEventListener("input", function () { setPlaying(false); setFrame(parseInt(slider.value, 10)); });
  playBtn.addEventListener("click", function () { setPlaying(!playing); });
  speedSel.addEventListener("change", function () { t0 = null; });
  window.addEventListener("keydown", function (e) {
    if (e.key === " ") { e.preventDefault(); setPlaying(!playing); }
    else if (e.key === "ArrowRight") { setPlaying(false); setFrame(frame + 1); }
    else if (e.key === "ArrowLeft") { setPlaying(false); setFrame(frame - 1); }
  });
  window.addEventListener("resize", function () { resize(); draw(); });
  resetView();
  // Optional start state from the address: #frame=120&yaw=90&pitch=20&zoom=0.8&paused
  var opts = {};
  location.hash.replace(/^#/, "").split("&").forEach(function (kv) {
    var p = kv.split("="); if (p[0]) opts[p[0]] = p.length > 1 ? decodeURIComponent(p[1]) : "1";
  });
  if (opts.yaw !== undefined) cam.yaw = parseFloat(opts.yaw) * Math.PI / 180;
  if (opts.pitch !== undefined) cam.pitch = parseFloat(opts.pitch) * Math.PI / 180;
  if (opts.yaw !== undefined || opts.pitch !== undefined) cam.dist = fitDistance();
  if (opts.zoom !== undefined) cam.zoom = parseFloat(opts.zoom) || 1;
  if (opts.frame !== undefined) frame = Math.max(0, Math.min(N - 1, parseInt(opts.frame, 10) || 0));
  if (opts.paused !== undefined) playing = false;
  draw();
  setPlaying(playing);
})();
"""


# --------------------------------------------------------------------------- dispatch


def render_positions(
    path: str | os.PathLike[str],
    positions: Sequence[np.ndarray] | np.ndarray,
    parents: Any,
    fps: float | Sequence[float],
    *,
    labels: Sequence[str] | None = None,
    **options: Any,
) -> Path:
    """Render raw positions (e.g. a reconstruction) to ``.gif`` or ``.html`` by suffix.

    Args:
        path: output file; its suffix chooses the format.
        positions: one ``[T, J, 3]`` array (metres, Y-up) or a list of them.
        parents: ``[J]`` parent indices (``-1`` root), one for all or one per array.
        fps: frame rate of the arrays (one or one per array).
        labels: legend names, e.g. ``["ground truth", "reconstruction"]``.
        **options: passed to :func:`render_gif` / :func:`render_html`
            (``fps`` there is the output rate: give it as ``out_fps``).
    """
    if isinstance(positions, np.ndarray) and positions.ndim == 3:
        positions = [positions]
    out_fps = options.pop("out_fps", None)
    if out_fps is not None:
        options["fps"] = out_fps
    return render(list(positions), path, labels=labels, parents=parents, source_fps=fps, **options)


def render(motions: Sequence[MotionLike], path: str | os.PathLike[str], **options: Any) -> Path:
    """:func:`render_gif` or :func:`render_html` chosen by the suffix of ``path``."""
    suffix = Path(path).suffix.lower()
    if suffix == ".gif":
        return render_gif(motions, path, **options)
    if suffix in (".html", ".htm"):
        options.pop("size", None)
        options.pop("progress", None)
        return render_html(motions, path, **options)
    raise SparsemocapError(f"{path}: unknown output format {suffix or '(none)'}; use .gif or .html")
