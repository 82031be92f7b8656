"""Strict reader and writer of Biovision Hierarchy (BVH) files.

Reading converts a BVH file to the internal data model
(:class:`~sparsemocap.skeleton.Motion`): metres, x-first unit quaternions,
Y-up world, nodes in file (depth-first) order.

Conventions of the conversion:

* Euler channels become a local quaternion with
  ``Rotation.from_euler(order, angles, degrees=True)`` where ``order`` is the
  channel order of the file in upper case (intrinsic), e.g. ``"ZXY"`` for
  ``Zrotation Xrotation Yrotation``.  It is kept in
  :attr:`Skeleton.rotation_orders`.
* Position channels of a non-root joint replace its ``OFFSET``; they must be
  constant over the clip (the data model has no per-frame joint translation).
* The root's position channels give ``root_translation`` (its ``OFFSET``
  when it has none); the root's offset in the skeleton is zero.
* ``End Site`` becomes an end node (``is_end``) named ``<parent>_end``
  (``<parent>_end_2``, ... when that name is taken).
* With ``collapse_static_root`` a placeholder ROOT is dropped and its only
  child becomes the root: the Bandai-Namco layout ``joint_Root`` → ``Hips``,
  a ROOT with exactly one child, a joint with position channels, where the
  ROOT's channels are constant.  Four Bandai dataset-1 takes (cyclic loops)
  also move ``joint_Root`` while ``Hips`` translates; such a ROOT is dropped
  too, since the data model cannot hold two translating nodes.  The ROOT's
  transform (per frame) is composed into the child, so ``root_translation``
  is the world trajectory of ``Hips``.

The reader never trusts the file: every malformation raises
:class:`~sparsemocap.errors.MocapFormatError` with file and line.  One kind
of damage cannot be detected: a file cut inside the very last number of the
last frame row still looks complete.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass, field
from itertools import chain
from os import PathLike
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ._files import read_regular_file
from .atomic import atomic_path
from .errors import MocapFormatError, SparsemocapError
from .resample import MAX_FPS, MIN_FPS
from .skeleton import Motion, Skeleton

__all__ = ["read_bvh", "write_bvh", "units_to_metres", "UNITS"]

#: Metres per file unit of the named BVH length units.
UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254}

#: Deepest joint nesting accepted (real skeletons are < 30 deep).
MAX_DEPTH = 512

#: Position channels may vary by this much (metres) and still count as constant.
_POSITION_TOLERANCE = 1e-6
#: Channels of a static ROOT (degrees or file units) may vary by this much.
_ANGLE_TOLERANCE = 1e-6

_CHANNEL_NAMES = {f"{a.lower()}{kind}": f"{a}{kind}" for a in "XYZ" for kind in ("position", "rotation")}
_INT_RE = re.compile(r"[0-9]+\Z")


def units_to_metres(units: str | float) -> float:
    """Metres per file unit for ``units`` ("m", "cm", "mm", "inch", or a number,
    also written as a string such as ``"0.01"`` — the form a command line gives)."""
    if isinstance(units, str):
        if units in UNITS:
            return UNITS[units]
        try:
            scale = float(units)
        except ValueError:
            raise SparsemocapError(
                f"unknown length unit {units!r}; use one of {sorted(UNITS)} "
                "or a number of metres per file unit"
            ) from None
    else:
        scale = float(units)
    if not (math.isfinite(scale) and scale > 0):
        raise SparsemocapError(f"metres per file unit must be positive, got {units!r}")
    return scale


# --------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------


@dataclass
class _Node:
    """A node of the hierarchy as parsed (file units)."""

    name: str
    parent: int
    line: int
    is_end: bool = False
    offset: np.ndarray | None = None
    channels: list[str] | None = None
    first_column: int = 0
    children: list[int] = field(default_factory=list)

    def columns(self, kind: str) -> tuple[list[int], str]:
        """Frame-row columns of the ``position``/``rotation`` channels and their axes."""
        cols, axes = [], ""
        for k, ch in enumerate(self.channels or ()):
            if ch.endswith(kind):
                cols.append(self.first_column + k)
                axes += ch[0]
        return cols, axes

    def position_columns(self) -> list[int] | None:
        """Columns of X, Y, Z position (in that order), or None without them."""
        cols, axes = self.columns("position")
        if not cols:
            return None
        return [cols[axes.index(a)] for a in "XYZ"]


class _Lexer:
    """Whitespace tokens of the header, with line numbers (1-based)."""

    def __init__(self, lines: list[str], path: str) -> None:
        self.lines = lines
        self.path = path
        self.index = -1  # index of the current line
        self.tokens: list[str] = []
        self.pos = 0

    @property
    def line(self) -> int:
        """1-based number of the current line."""
        return max(self.index + 1, 1)

    def error(self, message: str, line: int | None = None) -> MocapFormatError:
        return MocapFormatError(message, self.path, self.line if line is None else line)

    def next(self, expected: str) -> tuple[str, int]:
        """The next token and its line; a truncation error names ``expected``."""
        while self.pos >= len(self.tokens):
            if self.index + 1 >= len(self.lines):
                raise self.error(f"unexpected end of file (truncated?): expected {expected}", len(self.lines))
            self.index += 1
            self.tokens = self.lines[self.index].split()
            self.pos = 0
        self.pos += 1
        return self.tokens[self.pos - 1], self.index + 1

    def rest_of_line(self) -> list[str]:
        """The remaining tokens of the current line (consumed)."""
        rest = self.tokens[self.pos :]
        self.pos = len(self.tokens)
        return rest


def _parse_float(token: str, lex: _Lexer, what: str) -> float:
    """A finite float; strict (no underscores, NaN or inf)."""
    try:
        if "_" in token:
            raise ValueError
        value = float(token)
    except ValueError:
        raise lex.error(f"{what}: {token!r} is not a number") from None
    if not math.isfinite(value):
        raise lex.error(f"{what}: {token!r} is not a finite number")
    return value


def _parse_channels(tokens: list[str], lex: _Lexer, node: _Node) -> list[str]:
    """Validate a ``CHANNELS n name...`` line (tokens after the keyword)."""
    if not tokens or not _INT_RE.match(tokens[0]):
        raise lex.error(f"CHANNELS of {node.name!r} must start with a channel count")
    count, names = int(tokens[0]), tokens[1:]
    if count != len(names):
        raise lex.error(f"CHANNELS of {node.name!r} says {count} channels but lists {len(names)}")
    if count not in (3, 6):
        raise lex.error(
            f"CHANNELS of {node.name!r}: {count} channels; only 3 (rotation or position) or 6 are supported"
        )
    channels = []
    for nm in names:
        ch = _CHANNEL_NAMES.get(nm.lower())
        if ch is None:
            raise lex.error(f"CHANNELS of {node.name!r}: unknown channel {nm!r}")
        channels.append(ch)
    if len(set(channels)) != count:
        raise lex.error(f"CHANNELS of {node.name!r}: repeated channel in {' '.join(names)}")
    n_pos = sum(ch.endswith("position") for ch in channels)
    if n_pos not in (0, 3) or (count == 6 and n_pos != 3):
        raise lex.error(
            f"CHANNELS of {node.name!r}: {' '.join(names)} is neither 3 rotations, 3 positions nor 3 of each"
        )
    return channels


def _open_node(
    lex: _Lexer, nodes: list[_Node], stack: list[int], keyword: str, line: int, names: set[str]
) -> None:
    """Parse ``ROOT name {``, ``JOINT name {`` or ``End Site {`` and push the node."""
    rest = lex.rest_of_line()
    brace = bool(rest) and rest[-1] == "{"
    if brace:
        rest = rest[:-1]
    parent = stack[-1] if stack else -1
    if keyword == "End":
        if rest != ["Site"]:
            raise lex.error("expected 'End Site'", line)
        node = _Node(name="", parent=parent, line=line, is_end=True)
    else:
        if not rest:
            raise lex.error(f"{keyword} without a name", line)
        node = _Node(name=" ".join(rest), parent=parent, line=line)
        if node.name in names:
            raise lex.error(f"duplicate joint name {node.name!r}", line)
        names.add(node.name)
    if len(stack) >= MAX_DEPTH:
        raise lex.error(f"hierarchy nested deeper than {MAX_DEPTH} levels", line)
    if not brace:
        tok, ln = lex.next(f"'{{' after {keyword}")
        if tok != "{":
            raise lex.error(f"expected '{{' after {keyword}, found {tok!r}", ln)
    if parent >= 0:
        nodes[parent].children.append(len(nodes))
    stack.append(len(nodes))
    nodes.append(node)


def _check_complete(node: _Node, lex: _Lexer, line: int, before: str) -> None:
    """A node needs its OFFSET (and CHANNELS unless an End Site) before ``before``."""
    label = f"End Site of {node.name!r}" if node.is_end else repr(node.name)
    if node.offset is None:
        raise lex.error(f"{label} has no OFFSET before {before}", line)
    if not node.is_end and node.channels is None:
        raise lex.error(f"joint {label} has no CHANNELS before {before}", line)


def _parse_hierarchy(lex: _Lexer) -> list[_Node]:
    """Parse ``HIERARCHY`` up to the ``}`` closing the root (iteratively)."""
    tok, ln = lex.next("HIERARCHY")
    if tok != "HIERARCHY":
        raise lex.error(f"expected HIERARCHY at the start of the file, found {tok!r}", ln)
    tok, ln = lex.next("ROOT")
    if tok != "ROOT":
        raise lex.error(f"expected ROOT after HIERARCHY, found {tok!r}", ln)
    nodes: list[_Node] = []
    stack: list[int] = []
    names: set[str] = set()
    _open_node(lex, nodes, stack, "ROOT", ln, names)
    while stack:
        node = nodes[stack[-1]]
        label = f"End Site of {nodes[node.parent].name!r}" if node.is_end else repr(node.name)
        tok, ln = lex.next(f"'}}' closing {label}")
        if tok == "OFFSET":
            if node.offset is not None or node.children:
                raise lex.error(f"misplaced or repeated OFFSET in {label}", ln)
            values = lex.rest_of_line()
            if len(values) != 3:
                raise lex.error(f"OFFSET of {label} needs 3 numbers, found {len(values)}", ln)
            node.offset = np.array([_parse_float(v, lex, f"OFFSET of {label}") for v in values])
        elif tok == "CHANNELS":
            if node.is_end:
                raise lex.error(f"{label} cannot have CHANNELS", ln)
            if node.channels is not None or node.children:
                raise lex.error(f"misplaced or repeated CHANNELS in {label}", ln)
            node.channels = _parse_channels(lex.rest_of_line(), lex, node)
        elif tok in ("JOINT", "End"):
            if node.is_end:
                raise lex.error(f"{label} cannot have children", ln)
            _check_complete(node, lex, ln, f"its child {tok}")
            _open_node(lex, nodes, stack, tok, ln, names)
        elif tok == "}":
            _check_complete(node, lex, ln, "'}'")
            stack.pop()
        elif tok in ("MOTION", "ROOT"):
            raise lex.error(f"unbalanced braces: {tok} before {label} was closed", ln)
        else:
            raise lex.error(f"unknown keyword {tok!r} in {label}", ln)
    return nodes


def _parse_motion_header(lex: _Lexer) -> tuple[int, float, int]:
    """Parse ``MOTION``, ``Frames: n`` and ``Frame Time: dt``; also return
    the line of ``Frames:``."""
    tok, ln = lex.next("MOTION")
    if tok == "}":
        raise lex.error("unbalanced braces: '}' after the ROOT was closed", ln)
    if tok == "ROOT":
        raise lex.error("several ROOT hierarchies in one file are not supported", ln)
    if tok != "MOTION":
        raise lex.error(f"expected MOTION after the hierarchy, found {tok!r}", ln)
    if lex.rest_of_line():
        raise lex.error("unexpected text after MOTION", ln)
    tok, ln = lex.next("'Frames:'")
    rest = lex.rest_of_line()
    if tok != "Frames:":
        raise lex.error(f"expected 'Frames:', found {tok!r}", ln)
    if len(rest) != 1 or not _INT_RE.match(rest[0]):
        raise lex.error(f"'Frames:' needs one non-negative integer, found {' '.join(rest)!r}", ln)
    n_frames, frames_line = int(rest[0]), ln
    if n_frames < 1:
        raise lex.error("'Frames:' is 0; a clip needs at least one frame", ln)
    tok, ln = lex.next("'Frame Time:'")
    rest = lex.rest_of_line()
    if tok != "Frame" or not rest or rest[0] != "Time:":
        raise lex.error(f"expected 'Frame Time:', found {' '.join([tok] + rest)!r}", ln)
    if len(rest) != 2:
        raise lex.error("'Frame Time:' needs exactly one number", ln)
    frame_time = _parse_float(rest[1], lex, "Frame Time")
    if frame_time <= 0:
        raise lex.error(f"Frame Time must be positive, found {rest[1]}", ln)
    # A rate outside MIN_FPS..MAX_FPS is damage, and resampling it would
    # ask for any amount of memory (Frame Time 1e6 s: 46 GiB at 30 Hz).
    if not 1.0 / MAX_FPS <= frame_time <= 1.0 / MIN_FPS:
        raise lex.error(
            f"Frame Time {rest[1]} s is {_rate_text(frame_time)}; the supported frame rates are "
            f"{MIN_FPS:g}-{MAX_FPS:g} Hz (Frame Time {1 / MAX_FPS:g}-{1 / MIN_FPS:g} s)",
            ln,
        )
    return n_frames, frame_time, frames_line


def _rate_text(frame_time: float) -> str:
    """``"1e-06 Hz"`` for a frame time, without overflowing on denormals."""
    rate = 1.0 / frame_time
    return f"{rate:.6g} Hz" if math.isfinite(rate) else "an unbounded frame rate"


def _bad_token_line(rows: list[list[str]], first_line: int) -> tuple[int | None, str]:
    """Line number and text of the first token that is not a number."""
    for k, row in enumerate(rows):
        for tok in row:
            try:
                if "_" in tok:
                    raise ValueError
                float(tok)
            except ValueError:
                return first_line + k, tok
    return None, "frame data"  # pragma: no cover - numpy and float() disagreed


def _parse_frames(
    lines: list[str], first: int, n_frames: int, n_channels: int, frames_line: int, path: str
) -> np.ndarray:
    """The frame rows ``lines[first:]`` as a ``[T, C]`` array (file units)."""
    rows = [ln.split() for ln in lines[first:]]
    counts = np.fromiter(map(len, rows), dtype=np.int64, count=len(rows))
    nonempty = np.flatnonzero(counts)
    # Report the first offending row in file order: a short/long row or an extra row.
    wrong = nonempty[counts[nonempty] != n_channels]
    k_wrong = int(wrong[0]) if len(wrong) else len(rows)
    k_extra = int(nonempty[n_frames]) if len(nonempty) > n_frames else len(rows)
    if k_extra < k_wrong:
        raise MocapFormatError(f"more frame rows than 'Frames: {n_frames}'", path, first + 1 + k_extra)
    if k_wrong < len(rows):
        raise MocapFormatError(
            f"frame row has {counts[k_wrong]} numbers, expected {n_channels} (one per channel)",
            path,
            first + 1 + k_wrong,
        )
    if len(nonempty) < n_frames:
        raise MocapFormatError(
            f"'Frames: {n_frames}' but the file has only {len(nonempty)} frame rows (truncated?)",
            path,
            frames_line,
        )
    try:
        if any("_" in ln for ln in lines[first:]):
            raise ValueError  # float() accepts "1_0"; BVH does not
        data = np.array(list(chain.from_iterable(rows)), dtype=np.float64)
    except ValueError:
        line, tok = _bad_token_line(rows, first + 1)
        raise MocapFormatError(f"{tok!r} is not a number", path, line) from None
    data = data.reshape(n_frames, n_channels)
    finite = np.isfinite(data)
    if not finite.all():
        k = int(np.flatnonzero(~finite.all(axis=1))[0])
        raise MocapFormatError("frame row contains NaN or infinity", path, first + 1 + int(nonempty[k]))
    return data


def _end_names(nodes: list[_Node]) -> None:
    """Name End Sites ``<parent>_end`` (``_end_2``, ... if taken)."""
    taken = {n.name for n in nodes if not n.is_end}
    last: dict[str, int] = {}  # per base, the last suffix tried: linear, not O(n²)
    for node in nodes:
        if node.is_end:
            base = f"{nodes[node.parent].name}_end"
            k = last.get(base)
            if k is None:
                name, k = base, 1
            else:  # every suffix up to k is taken already
                k += 1
                name = f"{base}_{k}"
            while name in taken:
                k += 1
                name = f"{base}_{k}"
            last[base] = k
            node.name = name
            taken.add(name)


def _local_rotations(nodes: list[_Node], data: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """``[T, J, 4]`` local quaternions from the Euler channels, and the orders."""
    t = data.shape[0]
    rotations = np.zeros((t, len(nodes), 4))
    rotations[..., 3] = 1.0
    orders: list[str] = []
    groups: dict[str, tuple[list[int], list[list[int]]]] = {}
    for j, node in enumerate(nodes):
        cols, order = node.columns("rotation")
        orders.append(order)
        if cols:
            groups.setdefault(order, ([], []))
            groups[order][0].append(j)
            groups[order][1].append(cols)
    # One scipy call per Euler order (not per joint): its per-call cost dominates.
    for order, (joints, joint_cols) in groups.items():
        angles = data[:, np.array(joint_cols)].reshape(-1, 3)
        quats = Rotation.from_euler(order, angles, degrees=True).as_quat()
        rotations[:, joints] = quats.reshape(t, len(joints), 4)
    return rotations, orders


def _is_collapsible_root(nodes: list[_Node], data: np.ndarray, scale: float) -> bool:
    """The Bandai layout: a placeholder ROOT whose only child is a translating joint.

    The ROOT must be constant (``joint_Root`` of most takes), or its child's
    position channels must vary (a few takes move ``joint_Root`` as well as
    ``Hips``); otherwise the ROOT is a real joint and is kept.
    """
    root = nodes[0]
    if len(root.children) != 1:
        return False
    child = nodes[root.children[0]]
    cols = child.position_columns()
    if child.is_end or cols is None:
        return False
    block = data[:, root.first_column : root.first_column + len(root.channels or ())]
    if np.all(np.ptp(block, axis=0) <= _ANGLE_TOLERANCE):
        return True
    return bool(np.max(np.ptp(data[:, cols] * scale, axis=0)) > _POSITION_TOLERANCE)


def _build_motion(
    nodes: list[_Node], data: np.ndarray, scale: float, fps: float, path: str, collapse: bool
) -> Motion:
    """Convert parsed nodes and frame data (file units) to a :class:`Motion`."""
    _end_names(nodes)
    rotations, orders = _local_rotations(nodes, data)
    collapse = collapse and _is_collapsible_root(nodes, data, scale)
    root = 1 if collapse else 0
    offsets = np.array([n.offset for n in nodes]) * scale
    for j, node in enumerate(nodes[root + 1 :], start=root + 1):
        cols = node.position_columns()
        if cols is None:
            continue
        pos = data[:, cols] * scale
        spread = float(np.max(np.ptp(pos, axis=0)))
        if spread > _POSITION_TOLERANCE:
            hint = (
                " (read with collapse_static_root=True to make it the root)"
                if j == 1 and len(nodes[0].children) == 1
                else ""
            )
            raise MocapFormatError(
                f"joint {node.name!r} has position channels that change over time "
                f"(by up to {spread:.3g} m); per-frame joint translations are not "
                f"supported{hint}",
                path,
                node.line,
            )
        offsets[j] = pos[0]

    cols = nodes[root].position_columns()
    translation = (
        np.broadcast_to(offsets[root], (data.shape[0], 3)).copy() if cols is None else data[:, cols] * scale
    )
    if collapse:
        # Fold the ROOT transform (per frame) into its child, the new root.
        r_root = Rotation.from_quat(rotations[:, 0])
        root_cols = nodes[0].position_columns()
        t_root = offsets[0] if root_cols is None else data[:, root_cols] * scale
        translation = t_root + r_root.apply(translation)
        rotations[:, 1] = (r_root * Rotation.from_quat(rotations[:, 1])).as_quat()
        nodes, rotations, orders, offsets = nodes[1:], rotations[:, 1:], orders[1:], offsets[1:]
    offsets[0] = 0.0
    stem = Path(path).stem
    skeleton = Skeleton(
        names=tuple(n.name for n in nodes),
        parents=np.array([n.parent - root for n in nodes], dtype=np.int64),
        offsets=offsets,
        rotation_orders=tuple(orders),
        is_end=np.array([n.is_end for n in nodes], dtype=bool),
        name=stem,
    )
    return Motion(
        skeleton=skeleton,
        fps=fps,
        root_translation=translation,
        rotations=np.ascontiguousarray(rotations),
        name=stem,
        source=path,
    )


def read_bvh(
    path: str | PathLike[str], units: str | float = "cm", collapse_static_root: bool = True
) -> Motion:
    """Read a BVH file into a :class:`Motion` (metres, x-first quaternions).

    Args:
        path: the ``.bvh`` file (decoded as Latin-1, so any byte is
            accepted in joint names).
        units: the file's length unit: ``"m"``, ``"cm"`` (default, as most
            BVH files), ``"mm"``, ``"inch"``, or metres per file unit.
        collapse_static_root: drop a placeholder ROOT whose only child is a
            joint with position channels (Bandai ``joint_Root`` → ``Hips``)
            and make that child the root (see the module docstring).

    Returns:
        The clip; ``fps`` is ``1 / Frame Time`` at full precision, ``name``
        the file stem, ``source`` the path.

    Raises:
        MocapFormatError: on any malformation, with file and line.
        SparsemocapError: for an unknown ``units``.
    """
    scale = units_to_metres(units)
    spath = str(path)
    raw = read_regular_file(path)  # never blocks on a FIFO or device
    if not raw:
        raise MocapFormatError("file is empty", spath, None)
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]  # a UTF-8 byte order mark written by some editors
    lines = raw.decode("latin-1").split("\n")
    lex = _Lexer(lines, spath)
    nodes = _parse_hierarchy(lex)
    n_frames, frame_time, frames_line = _parse_motion_header(lex)
    col = 0
    for node in nodes:
        node.first_column = col
        col += len(node.channels or ())
    data = _parse_frames(lines, lex.index + 1, n_frames, col, frames_line, spath)
    return _build_motion(nodes, data, scale, 1.0 / frame_time, spath, collapse_static_root)


# --------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------


def _check_name(name: str) -> None:
    """Names must survive the reader's whitespace splitting unchanged."""
    tokens = name.split()
    if not tokens or " ".join(tokens) != name or "{" in tokens or "}" in tokens:
        raise SparsemocapError(
            f"node name {name!r} cannot be written to BVH (empty, braces, or non-single-space whitespace)"
        )


def _euler_degrees(quats: np.ndarray, order: str) -> np.ndarray:
    """``[T, 3]`` Euler angles in ``order``, unwrapped so frames do not jump 360°."""
    with warnings.catch_warnings():
        # At gimbal lock scipy picks one of the equivalent angle sets: fine here.
        warnings.simplefilter("ignore", UserWarning)
        angles = Rotation.from_quat(quats).as_euler(order, degrees=True)
    return np.unwrap(angles, axis=0, period=360.0)


def _depth_first(skeleton: Skeleton) -> list[tuple[str, int]]:
    """Events ``("open", j)`` / ``("close", j)`` of a depth-first walk."""
    children: list[list[int]] = [[] for _ in range(skeleton.n_nodes)]
    for j in range(1, skeleton.n_nodes):
        children[skeleton.parents[j]].append(j)
    events: list[tuple[str, int]] = []
    stack = [("open", 0)]
    while stack:
        kind, j = stack.pop()
        events.append((kind, j))
        if kind == "open":
            stack.append(("close", j))
            stack.extend(("open", c) for c in reversed(children[j]))
    return events


def _hierarchy_text(motion: Motion, scale: float, precision: int) -> tuple[list[str], list[np.ndarray]]:
    """Header lines and the per-joint ``[T, k]`` channel blocks in file order."""
    sk = motion.skeleton
    n_children = np.bincount(sk.parents[1:], minlength=sk.n_nodes)
    lines = ["HIERARCHY"]
    blocks: list[np.ndarray] = []
    depth = 0

    def fmt(v: np.ndarray) -> str:
        return " ".join(f"{x:.{precision}f}" for x in np.round(v, precision) + 0.0)

    for kind, j in _depth_first(sk):
        pad = "  " * depth
        site = j > 0 and sk.is_end[j] and n_children[j] == 0
        if kind == "close":
            depth -= 1
            lines.append("  " * depth + "}")
            continue
        if site:
            lines.append(f"{pad}End Site")
        else:
            _check_name(sk.names[j])
            lines.append(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {sk.names[j]}")
        lines.append(pad + "{")
        offset = np.zeros(3) if j == 0 else sk.offsets[j] / scale
        lines.append(f"{pad}  OFFSET {fmt(offset)}")
        if not site:
            order = sk.rotation_orders[j] or "ZXY"
            if sorted(order) != ["X", "Y", "Z"]:
                raise SparsemocapError(f"node {sk.names[j]!r} has rotation order {order!r}")
            rot = " ".join(f"{a}rotation" for a in order)
            angles = _euler_degrees(motion.rotations[:, j], order)
            if j == 0:
                lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition {rot}")
                blocks.append(np.hstack([motion.root_translation / scale, angles]))
            else:
                lines.append(f"{pad}  CHANNELS 3 {rot}")
                blocks.append(angles)
        depth += 1
    return lines, blocks


def write_bvh(
    motion: Motion, path: str | PathLike[str], precision: int = 6, units: str | float = "cm"
) -> None:
    """Write ``motion`` as a BVH file (atomically: temp file + rename).

    Every joint gets three rotation channels in its ``rotation_orders``
    (``"ZXY"`` when empty), the root also ``Xposition Yposition Zposition``
    first; angles in degrees, unwrapped over time.  End nodes without
    children become ``End Site``.  The root ``OFFSET`` is ``0 0 0``.

    Args:
        motion: the clip (metres).
        path: destination file.
        precision: decimals of every written number except ``Frame Time``
            (written as ``repr(1 / fps)``, full precision).
        units: length unit of the file, as for :func:`read_bvh`.
    """
    scale = units_to_metres(units)
    if motion.n_frames < 1:
        raise SparsemocapError("cannot write a clip without frames to BVH")
    if not 0 <= int(precision) <= 17:
        raise SparsemocapError(f"precision must be 0..17, got {precision}")
    lines, blocks = _hierarchy_text(motion, scale, int(precision))
    lines += ["MOTION", f"Frames: {motion.n_frames}", f"Frame Time: {1.0 / motion.fps!r}"]
    # Rounding first and adding 0.0 avoids writing "-0.000000".
    data = np.round(np.hstack(blocks), int(precision)) + 0.0
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "w", encoding="latin-1", newline="\n") as fh:
        fh.write("\n".join(lines) + "\n")
        np.savetxt(fh, data, fmt=f"%.{int(precision)}f", delimiter=" ")
