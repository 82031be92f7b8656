"""Strict reader for Acclaim ASF skeletons and AMC motions (HDM05 and CMU dialects).

Conventions (see also :mod:`sparsemocap.skeleton`):

* **Nodes.** The root and every ASF bone become a node located at the *start*
  of the bone.  A leaf bone ``b`` gets an extra end node ``b_end``.  The rest
  offset of a node is its parent bone's ``direction * length``; children of
  the root have zero offset.  Nodes are in depth-first order of
  ``:hierarchy`` (children in the order they are listed).
* **Units.** One ASF length unit is ``1/length`` inch (``:units length``),
  i.e. metres = value * 0.0254 / length; ``length 0.45`` gives 0.056444 m.
  Without ``:units`` the defaults are ``length 1`` (one inch) and
  ``angle deg``.  AMC root translations are in ASF length units.
* **Rotations.**  Let ``C`` be the bone's ``axis`` rotation and ``M`` the
  rotation built from the AMC values of its rotational dofs.  Both are
  composed in *application order* about fixed axes, as listed in the file:
  ``axis a b c XYZ`` rotates about X by a first, then about Y by b, then
  about Z by c, ``C = Rz(c) Ry(b) Rx(a)`` (the numbers are always the X, Y,
  Z angles; the letters give the order); ``dof rx ry rz`` likewise gives
  ``M = Rz Ry Rx`` and ``dof rz rx`` gives ``M = Rx Rz``.  These are
  scipy's *extrinsic* (lower-case) Euler sequences, as in the CMU mocap
  player; on HDM05 the other reading puts arms behind the back and
  bodies upside down.  The node rotation stored in :class:`~sparsemocap.skeleton.Motion`
  is ``C · M · C⁻¹``, which is the bone's rotation expressed in the rest
  (world-aligned) frame, so that all rest offsets are in world axes.  The
  root uses its ``order`` (rotation channels in the order listed) for ``M``
  and ``orientation`` with ``axis`` for ``C``; its translation is the AMC
  translation plus the ASF root ``position``.
* **Missing data.**  ASF bones that an AMC file never mentions get identity
  rotations.  In a file declared ``:FULLY-SPECIFIED`` (all HDM05 and CMU
  files) every frame must list exactly the bones of the first frame; in other
  files a bone missing from a frame gets identity in that frame, except that
  the last frame must list every bone the earlier frames list (anything else
  is a truncated file).  A frame without a ``root`` line is always an error.
* **Angle unit of AMC.**  ``:DEGREES`` or ``:RADIANS``; when neither is
  given, the ASF ``:units angle`` applies.
* **Channels without a model.**  ASF bones may declare ``tx ty tz l`` dofs
  (translation / length channels); they are parsed, but an AMC file that
  animates such a bone is rejected, because the internal model has rigid
  bones.  The root may have ``TX TY TZ RX RY RZ`` in any order or subset.
* **Strictness.**  Every malformed input raises
  :class:`~sparsemocap.errors.MocapFormatError` with file and line (an empty
  file has no line).  Files are read as bytes (Latin-1 comments are fine);
  LF, CRLF and CR line ends are accepted.  Blank lines and ``#`` comments are
  ignored everywhere (in ASF also after data on a line; commas count as
  blanks there, as the Acclaim specification says).  Frame numbers may start
  anywhere but must rise by one.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from itertools import chain
from pathlib import Path
from types import MappingProxyType
from typing import Callable, Union

import numpy as np
from scipy.spatial.transform import Rotation

from ._files import read_regular_file
from .errors import MocapFormatError, SparsemocapError
from .resample import check_fps
from .skeleton import Motion, Skeleton

__all__ = [
    "AsfBone",
    "AsfRoot",
    "AsfSkeleton",
    "AmcFrames",
    "read_asf",
    "read_amc",
    "read_amc_frames",
    "read_asf_amc",
    "fps_from_name",
    "INCH",
    "DEFAULT_FPS",
]

PathLike = Union[str, "os.PathLike[str]"]

INCH = 0.0254
"""Metres per inch; one ASF length unit is ``INCH / length`` metres."""

DEFAULT_FPS = 120.0
"""Frame rate assumed for AMC files whose name does not state one (CMU)."""

_ROT_DOFS = ("rx", "ry", "rz")
_BONE_DOFS = frozenset(("rx", "ry", "rz", "tx", "ty", "tz", "l"))
_ROOT_CHANNELS = frozenset(("tx", "ty", "tz", "rx", "ry", "rz"))
_IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


# --------------------------------------------------------------------------
# Public data classes


def _xyz_euler_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    """Rotation matrix of angles about X, Y, Z (radians, in that order as
    written in ASF) applied in ``order`` about the fixed axes."""
    seq = order.lower()
    return Rotation.from_euler(seq, [angles["xyz".index(a)] for a in seq]).as_matrix()


@dataclass(frozen=True, eq=False)
class AsfBone:
    """One ``begin … end`` block of ``:bonedata``.

    Attributes:
        name: bone name.
        id: the ``id`` value, or None when absent.
        direction: unit vector ``[3]`` of the bone in the rest (world) frame.
        length: bone length in metres.
        axis: the ``axis`` angles ``[3]`` in radians: the angles about X, Y
            and Z as written (whatever the order).
        axis_order: the order of application of the axis angles, upper
            case (e.g. ``"XYZ"``: X first).
        dofs: the dof channels in file order (the AMC value order).
        limits: per dof ``(low, high)`` as written (ASF angle unit for
            rotations), or ``()`` when the bone has no ``limits``.
        line: line of the ``begin`` of the block.
        axis_matrix: ``[3, 3]`` matrix of :attr:`axis_rotation` (cached).
    """

    name: str
    id: int | None
    direction: np.ndarray
    length: float
    axis: np.ndarray
    axis_order: str
    dofs: tuple[str, ...]
    limits: tuple[tuple[float, float], ...]
    line: int
    axis_matrix: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "axis_matrix", _xyz_euler_matrix(self.axis, self.axis_order))

    @property
    def axis_rotation(self) -> Rotation:
        """The bone frame rotation ``C`` (X first for order ``XYZ``)."""
        return Rotation.from_matrix(self.axis_matrix)


@dataclass(frozen=True, eq=False)
class AsfRoot:
    """The ``:root`` section.

    Attributes:
        order: AMC channel order of the root, lower case (``("tx", …, "rz")``).
        axis: order of the ``orientation`` angles, upper case (``"XYZ"``).
        position: rest position ``[3]`` in metres (added to AMC translations).
        orientation: ``[3]`` radians.
        axis_matrix: ``[3, 3]`` matrix of :attr:`axis_rotation` (cached).
    """

    order: tuple[str, ...]
    axis: str
    position: np.ndarray
    orientation: np.ndarray
    axis_matrix: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "axis_matrix", _xyz_euler_matrix(self.orientation, self.axis))

    @property
    def axis_rotation(self) -> Rotation:
        """The root frame rotation ``C_root`` from ``orientation``/``axis``."""
        return Rotation.from_matrix(self.axis_matrix)


@dataclass(frozen=True, eq=False)
class AsfSkeleton:
    """An ASF file: the internal :class:`Skeleton` plus what AMC decoding needs.

    Attributes:
        skeleton: the node tree (metres; see the module docstring).
        root: the ``:root`` section.
        bones: bones by name, in file order.
        hierarchy: children of ``root`` and of every bone, in file order.
        length_scale: metres per ASF length unit (``0.0254 / length``).
        angle_unit: ``"deg"`` or ``"rad"`` (``:units angle``).
        mass: ``:units mass`` (informational).
        version: ``:version`` or ``""``.
        name: ``:name`` or ``""``.
        path: the file read.
    """

    skeleton: Skeleton
    root: AsfRoot
    bones: Mapping[str, AsfBone]
    hierarchy: Mapping[str, tuple[str, ...]]
    length_scale: float
    angle_unit: str
    mass: float
    version: str
    name: str
    path: str

    def channels(self, bone: str) -> tuple[str, ...]:
        """AMC channels of ``bone`` (``"root"`` gives the root order)."""
        return self.root.order if bone == "root" else self.bones[bone].dofs


@dataclass(frozen=True, eq=False)
class AmcFrames:
    """The raw content of an AMC file, before conversion to rotations.

    Attributes:
        path: the file read.
        first_frame: the number of the first frame as written (CMU trimmed
            takes start above 1).
        n_frames: number of frames.
        angle_unit: ``"deg"`` or ``"rad"`` as used for the values.
        fully_specified: whether the file declares ``:FULLY-SPECIFIED``.
        values: per bone mentioned in the file, ``[T, n_channels]`` values in
            file units (ASF length units, ``angle_unit``), zero where absent.
        present: per bone, ``bool [T]``: the frames that list it.
    """

    path: str
    first_frame: int
    n_frames: int
    angle_unit: str
    fully_specified: bool
    values: Mapping[str, np.ndarray]
    present: Mapping[str, np.ndarray]


# --------------------------------------------------------------------------
# Shared helpers


def _read_bytes(path: PathLike) -> bytes:
    data = read_regular_file(path)  # never blocks on a FIFO or device
    if not data:
        raise MocapFormatError("file is empty", path)
    return data


def _number(tok: str, path: PathLike, line: int, what: str) -> float:
    """A finite float; rejects what Python's float() accepts beyond plain
    decimal numbers (``nan``, ``inf``, digit underscores)."""
    try:
        if "_" in tok:
            raise ValueError
        value = float(tok)
    except ValueError:
        raise MocapFormatError(f"{what}: {tok!r} is not a number", path, line) from None
    if not math.isfinite(value):
        raise MocapFormatError(f"{what}: {tok!r} is not a finite number", path, line)
    return value


def _euler_order(tok: str, path: PathLike, line: int) -> str:
    order = tok.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise MocapFormatError(f"axis order {tok!r} is not a permutation of XYZ", path, line)
    return order


# --------------------------------------------------------------------------
# ASF


_Line = tuple[int, list[str]]


def _asf_lines(path: PathLike) -> list[_Line]:
    """Non-empty lines as ``(line number, tokens)``, comments removed."""
    out: list[_Line] = []
    # bytes: only CR/LF end lines and only ASCII blanks separate tokens
    # (str would also split on Latin-1 NBSP/NEL and shift line numbers)
    for n, raw in enumerate(_read_bytes(path).splitlines(), 1):
        toks = raw.split(b"#", 1)[0].replace(b",", b" ").split()
        if toks:
            out.append((n, [t.decode("latin-1") for t in toks]))
    if not out:
        raise MocapFormatError("file holds only comments or blank lines", path)
    return out


def _section_body(lines: Sequence[_Line], i: int) -> tuple[list[_Line], int]:
    """Lines after the section keyword at ``i`` up to the next keyword."""
    j = i + 1
    while j < len(lines) and not lines[j][1][0].startswith(":"):
        j += 1
    return list(lines[i + 1 : j]), j


class _AsfParser:
    """Reads the sections of one ASF file into raw values (file units)."""

    def __init__(self, path: PathLike, lines: list[_Line]) -> None:
        self.path = path
        self.lines = lines
        self.version = ""
        self.name = ""
        self.units: dict[str, tuple[str, int]] = {}
        self.root: dict[str, tuple[list[str], int]] = {}
        self.bones: dict[str, dict] = {}
        self.hierarchy: dict[str, list[str]] = {}
        self.edge_line: dict[str, int] = {}
        self.seen: dict[str, int] = {}

    def error(self, message: str, line: int | None) -> MocapFormatError:
        return MocapFormatError(message, self.path, line)

    def parse(self) -> None:
        handlers: dict[str, Callable[[int, list[str], list[_Line]], None]] = {
            ":version": self._version,
            ":name": self._name,
            ":units": self._units,
            ":documentation": lambda *_: None,
            ":root": self._root,
            ":bonedata": self._bonedata,
            ":hierarchy": self._hierarchy,
        }
        i = 0
        while i < len(self.lines):
            line, toks = self.lines[i]
            keyword = toks[0].lower()
            if not keyword.startswith(":"):
                raise self.error(f"expected a section keyword such as ':bonedata', got {toks[0]!r}", line)
            handler = handlers.get(keyword)
            if handler is None:
                raise self.error(f"unknown section {toks[0]!r}", line)
            if keyword in self.seen:
                raise self.error(f"section {toks[0]} repeated (first at line {self.seen[keyword]})", line)
            self.seen[keyword] = line
            body, i = _section_body(self.lines, i)
            handler(line, toks[1:], body)
        for required in (":root", ":bonedata", ":hierarchy"):
            if required not in self.seen:
                raise self.error(f"no {required} section", None)

    # --- simple sections -------------------------------------------------

    def _no_body(self, keyword: str, body: list[_Line]) -> None:
        if body:
            raise self.error(f"unexpected line after {keyword}: {' '.join(body[0][1])!r}", body[0][0])

    def _version(self, line: int, args: list[str], body: list[_Line]) -> None:
        if len(args) != 1:
            raise self.error(":version needs one value", line)
        self._no_body(":version", body)
        self.version = args[0]

    def _name(self, line: int, args: list[str], body: list[_Line]) -> None:
        if not args:
            raise self.error(":name needs a value", line)
        self._no_body(":name", body)
        self.name = " ".join(args)

    def _units(self, line: int, args: list[str], body: list[_Line]) -> None:
        items = [(line, args)] + body
        for n, toks in items:
            if len(toks) % 2:
                raise self.error(f"units must be 'name value' pairs, got {' '.join(toks)!r}", n)
            for key, value in zip(toks[::2], toks[1::2]):
                key = key.lower()
                if key not in ("mass", "length", "angle"):
                    raise self.error(f"unknown unit {key!r} (expected mass, length, angle)", n)
                if key in self.units:
                    raise self.error(f"unit {key!r} given twice", n)
                self.units[key] = (value, n)

    def _root(self, line: int, args: list[str], body: list[_Line]) -> None:
        if args:
            raise self.error(f"unexpected {' '.join(args)!r} after :root", line)
        for n, toks in body:
            key = toks[0].lower()
            if key not in ("order", "axis", "position", "orientation"):
                raise self.error(f"unknown :root entry {toks[0]!r}", n)
            if key in self.root:
                raise self.error(f":root {key} given twice", n)
            self.root[key] = (toks[1:], n)

    # --- bonedata ----------------------------------------------------------

    def _bonedata(self, line: int, args: list[str], body: list[_Line]) -> None:
        if args:
            raise self.error(f"unexpected {' '.join(args)!r} after :bonedata", line)
        block: list[_Line] | None = None
        begin = 0
        for n, toks in body:
            word = toks[0].lower()
            if block is None:
                if word != "begin" or len(toks) != 1:
                    raise self.error(f"expected 'begin' of a bone block, got {' '.join(toks)!r}", n)
                block, begin = [], n
            elif word == "begin":
                raise self.error(
                    f"'begin' inside the bone block that starts at line {begin} (missing 'end')", n
                )
            elif word == "end":
                if len(toks) != 1:
                    raise self.error(f"unexpected {' '.join(toks[1:])!r} after 'end'", n)
                self._bone(begin, block)
                block = None
            else:
                block.append((n, toks))
        if block is not None:
            where = body[-1][0]
            raise self.error(f"bone block that starts at line {begin} has no 'end'", where)

    def _bone(self, begin: int, block: list[_Line]) -> None:
        fields: dict[str, tuple[list[str], int]] = {}
        k = 0
        while k < len(block):
            n, toks = block[k]
            key = toks[0].lower()
            k += 1
            if key == "limits":
                # limits continue on following lines that start with '('
                toks = list(toks)
                while k < len(block) and block[k][1][0].startswith("("):
                    toks += block[k][1]
                    k += 1
            elif key not in ("id", "name", "direction", "length", "axis", "dof", "bodymass", "cofmass"):
                raise self.error(f"unknown bone entry {toks[0]!r}", n)
            if key in fields:
                raise self.error(f"bone entry {key!r} given twice", n)
            fields[key] = (toks[1:], n)
        self._store_bone(begin, fields)

    def _store_bone(self, begin: int, fields: dict[str, tuple[list[str], int]]) -> None:
        for required in ("name", "direction", "length"):
            if required not in fields:
                raise self.error(f"bone block has no {required!r}", begin)
        args, n = fields["name"]
        if len(args) != 1:
            raise self.error("bone 'name' needs one value", n)
        name = args[0]
        # 'root' is the root's name, 'begin'/'end' delimit blocks and numbers
        # are frame lines in AMC: none can be told apart from a bone name.
        if name in ("root", "begin", "end") or re.fullmatch("[0-9]+", name):
            raise self.error(f"invalid bone name {name!r}", n)
        if name in self.bones:
            raise self.error(f"bone {name!r} defined twice (first at line {self.bones[name]['line']})", n)
        self.bones[name] = {"name": name, "line": begin, **fields}

    # --- hierarchy ---------------------------------------------------------

    def _hierarchy(self, line: int, args: list[str], body: list[_Line]) -> None:
        if args:
            raise self.error(f"unexpected {' '.join(args)!r} after :hierarchy", line)
        if not body or [t.lower() for t in body[0][1]] != ["begin"]:
            raise self.error("':hierarchy' must start with 'begin'", body[0][0] if body else line)
        end = next((k for k, (_, t) in enumerate(body) if t[0].lower() == "end"), None)
        if end is None:
            raise self.error("':hierarchy' has no 'end'", body[-1][0])
        if len(body[end][1]) != 1:
            raise self.error("unexpected tokens after 'end'", body[end][0])
        if end != len(body) - 1:
            raise self.error(
                f"unexpected line after the end of ':hierarchy': {' '.join(body[end + 1][1])!r}",
                body[end + 1][0],
            )
        for n, toks in body[1:end]:
            self._edges(n, toks)

    def _edges(self, n: int, toks: list[str]) -> None:
        parent, children = toks[0], toks[1:]
        if parent != "root" and parent not in self.bones:
            raise self.error(f"hierarchy names unknown bone {parent!r}", n)
        if not children:
            raise self.error(f"hierarchy line for {parent!r} lists no children", n)
        for child in children:
            if child == "root":
                raise self.error("'root' cannot be a child", n)
            if child not in self.bones:
                raise self.error(f"hierarchy names unknown bone {child!r}", n)
            if child in self.edge_line:
                raise self.error(f"bone {child!r} already has a parent (line {self.edge_line[child]})", n)
            if child == parent:
                raise self.error(f"bone {child!r} is its own parent", n)
            self.edge_line[child] = n
            self.hierarchy.setdefault(parent, []).append(child)


def _parent_map(p: _AsfParser) -> dict[str, str]:
    return {c: par for par, kids in p.hierarchy.items() for c in kids}


def _check_tree(p: _AsfParser) -> None:
    """Every bone hangs below the root; no cycles."""
    parent = _parent_map(p)
    for name, bone in p.bones.items():
        if name not in parent:
            raise p.error(f"bone {name!r} is not attached in :hierarchy", bone["line"])
    reaches_root = {"root"}
    for name in p.bones:
        chain, on_chain = [name], {name}
        while chain[-1] not in reaches_root:
            up = parent[chain[-1]]
            if up in on_chain:
                cycle = chain[chain.index(up) :]
                line = max(p.edge_line[b] for b in cycle)
                raise p.error(f"hierarchy has a cycle: {' -> '.join(cycle + [up])}", line)
            chain.append(up)
            on_chain.add(up)
        reaches_root.update(chain)  # memo keeps the whole check linear


def _angle_unit(p: _AsfParser) -> str:
    value, n = p.units.get("angle", ("deg", None))
    unit = value.lower()
    if unit not in ("deg", "rad"):
        raise p.error(f"angle unit must be deg or rad, got {value!r}", n)
    return unit


def _length_scale(p: _AsfParser) -> float:
    if "length" not in p.units:
        return INCH
    value, n = p.units["length"]
    length = _number(value, p.path, n, "units length")
    if length <= 0:
        raise p.error(f"units length must be positive, got {value}", n)
    return INCH / length


def _vector(p: _AsfParser, args: list[str], n: int, what: str, count: int = 3) -> np.ndarray:
    if len(args) != count:
        raise p.error(f"{what} needs {count} numbers, got {len(args)}", n)
    return np.array([_number(a, p.path, n, what) for a in args])


_LIMIT_TOKEN = re.compile(r"\(|\)|[^\s()]+")


def _limits(p: _AsfParser, args: list[str], n: int, n_dofs: int) -> tuple[tuple[float, float], ...]:
    toks = _LIMIT_TOKEN.findall(" ".join(args))
    pairs = []
    k = 0
    while k < len(toks):
        group = toks[k : k + 4]
        if len(group) < 4 or group[0] != "(" or group[3] != ")":
            raise p.error(f"limits must be '(low high)' pairs, got {' '.join(args)!r}", n)
        lo, hi = (_limit_value(p, t, n) for t in group[1:3])
        if lo > hi:
            raise p.error(f"limit ({group[1]} {group[2]}) has low > high", n)
        pairs.append((lo, hi))
        k += 4
    if len(pairs) != n_dofs:
        raise p.error(f"{len(pairs)} limits for {n_dofs} dofs", n)
    return tuple(pairs)


def _limit_value(p: _AsfParser, tok: str, n: int) -> float:
    # Acclaim allows open limits written as inf / -inf.
    if tok.lower() in ("inf", "+inf", "-inf"):
        return -math.inf if tok.startswith("-") else math.inf
    return _number(tok, p.path, n, "limits")


def _make_bone(p: _AsfParser, raw: dict, scale: float, to_rad: float) -> AsfBone:
    name = raw["name"]
    args, n = raw["direction"]
    direction = _vector(p, args, n, "direction")
    args, n = raw["length"]
    if len(args) != 1:
        raise p.error("bone 'length' needs one value", n)
    length = _number(args[0], p.path, n, "length")
    if length < 0:
        raise p.error(f"bone length is negative: {args[0]}", n)
    norm = float(np.linalg.norm(direction))
    if norm == 0.0 and length > 0.0:
        raise p.error("bone direction is the zero vector", raw["direction"][1])
    # The direction is meant to be a unit vector; the length is authoritative.
    direction = direction / norm if norm > 0.0 else direction
    axis, order = np.zeros(3), "XYZ"
    if "axis" in raw:
        args, n = raw["axis"]
        if len(args) != 4:
            raise p.error("bone 'axis' needs three angles and an order, e.g. '0 0 20 XYZ'", n)
        axis = _vector(p, args[:3], n, "axis") * to_rad
        order = _euler_order(args[3], p.path, n)
    dofs: tuple[str, ...] = ()
    if "dof" in raw:
        args, n = raw["dof"]
        dofs = tuple(a.lower() for a in args)
        bad = [a for a in dofs if a not in _BONE_DOFS]
        if bad or not dofs or len(set(dofs)) != len(dofs):
            raise p.error(
                f"bad dof list {' '.join(args)!r} (channels rx ry rz tx ty tz l, each at most once)", n
            )
    limits: tuple[tuple[float, float], ...] = ()
    if "limits" in raw:
        args, n = raw["limits"]
        if "dof" not in raw or raw["dof"][1] > n:
            raise p.error("'limits' without a preceding 'dof'", n)
        limits = _limits(p, args, n, len(dofs))
    bone_id = None
    if "id" in raw:
        args, n = raw["id"]
        if len(args) != 1 or not re.fullmatch(r"-?[0-9]{1,18}", args[0]):
            raise p.error(f"bone id must be an integer, got {' '.join(args)!r}", n)
        bone_id = int(args[0])
    for key in ("bodymass", "cofmass"):  # optional Acclaim entries, checked then unused
        if key in raw:
            args, n = raw[key]
            if not args:
                raise p.error(f"{key} needs a value", n)
            _vector(p, args, n, key, count=len(args))
    return AsfBone(
        name=name,
        id=bone_id,
        direction=direction,
        length=length * scale,
        axis=axis,
        axis_order=order,
        dofs=dofs,
        limits=limits,
        line=raw["line"],
    )


def _make_root(p: _AsfParser, scale: float, to_rad: float) -> AsfRoot:
    if "order" not in p.root:
        raise p.error(":root has no 'order'", p.seen[":root"])
    args, n = p.root["order"]
    order = tuple(a.lower() for a in args)
    if not order or any(a not in _ROOT_CHANNELS for a in order) or len(set(order)) != len(order):
        raise p.error(f"bad root order {' '.join(args)!r} (channels TX TY TZ RX RY RZ, each at most once)", n)
    axis = "XYZ"
    if "axis" in p.root:
        args, n = p.root["axis"]
        if len(args) != 1:
            raise p.error("root 'axis' needs one order such as XYZ", n)
        axis = _euler_order(args[0], p.path, n)
    position, orientation = np.zeros(3), np.zeros(3)
    if "position" in p.root:
        position = _vector(p, *p.root["position"], "root position")
    if "orientation" in p.root:
        orientation = _vector(p, *p.root["orientation"], "root orientation")
    return AsfRoot(order=order, axis=axis, position=position * scale, orientation=orientation * to_rad)


def _dfs_order(hierarchy: Mapping[str, Sequence[str]]) -> list[tuple[str, str]]:
    """``(bone, parent)`` pairs in depth-first pre-order from the root."""
    out: list[tuple[str, str]] = []
    stack = [(c, "root") for c in reversed(hierarchy.get("root", ()))]
    while stack:
        bone, parent = stack.pop()
        out.append((bone, parent))
        stack.extend((c, bone) for c in reversed(hierarchy.get(bone, ())))
    return out


def _build_skeleton(p: _AsfParser, root: AsfRoot, bones: Mapping[str, AsfBone]) -> Skeleton:
    names, parents, offsets, ends, axes, dofs = (
        ["root"],
        [-1],
        [np.zeros(3)],
        [False],
        [Rotation.from_matrix(root.axis_matrix).as_quat()],
        [root.order],
    )
    index = {"root": 0}
    for bone, parent in _dfs_order(p.hierarchy):
        b = bones[bone]
        index[bone] = len(names)
        names.append(bone)
        parents.append(index[parent])
        offsets.append(np.zeros(3) if parent == "root" else bones[parent].direction * bones[parent].length)
        ends.append(False)
        axes.append(Rotation.from_matrix(b.axis_matrix).as_quat())
        dofs.append(b.dofs)
        if not p.hierarchy.get(bone):
            end = f"{bone}_end"
            if end in bones:
                raise p.error(f"end node name {end!r} clashes with a bone of that name", b.line)
            names.append(end)
            parents.append(index[bone])
            offsets.append(b.direction * b.length)
            ends.append(True)
            axes.append(_IDENTITY)
            dofs.append(())
    return Skeleton(
        names=tuple(names),
        parents=np.array(parents),
        offsets=np.array(offsets),
        rotation_orders=tuple("" if e else "ZXY" for e in ends),
        is_end=np.array(ends),
        name=p.name,
        bone_axes=np.array(axes),
        dofs=tuple(dofs),
    )


def read_asf(path: PathLike) -> AsfSkeleton:
    """Read an Acclaim ASF skeleton.

    Args:
        path: the ``.asf`` file.

    Returns:
        :class:`AsfSkeleton` whose ``skeleton`` has a node per bone start, an
        end node ``<bone>_end`` per leaf bone, offsets in metres.

    Raises:
        MocapFormatError: on any malformed content (file and line named).
    """
    parser = _AsfParser(path, _asf_lines(path))
    parser.parse()
    scale = _length_scale(parser)
    angle_unit = _angle_unit(parser)
    to_rad = math.pi / 180.0 if angle_unit == "deg" else 1.0
    bones = {name: _make_bone(parser, raw, scale, to_rad) for name, raw in parser.bones.items()}
    root = _make_root(parser, scale, to_rad)
    _check_tree(parser)
    mass = 1.0
    if "mass" in parser.units:
        mass = _number(parser.units["mass"][0], path, parser.units["mass"][1], "units mass")
    return AsfSkeleton(
        skeleton=_build_skeleton(parser, root, bones),
        root=root,
        bones=MappingProxyType(bones),
        hierarchy=MappingProxyType({k: tuple(v) for k, v in parser.hierarchy.items()}),
        length_scale=scale,
        angle_unit=angle_unit,
        mass=mass,
        version=parser.version,
        name=parser.name,
        path=str(path),
    )


# --------------------------------------------------------------------------
# AMC


class _AmcScan:
    """State of one pass over an AMC file.

    The hot loop in :func:`_scan_lines` takes well-formed bone lines inline
    and keeps only their tokens; everything else (comments, keywords, frame
    numbers and every error) goes through :meth:`other`.  Values stay bytes
    until :meth:`arrays` converts a whole bone at once.  Line numbers of bone
    rows are not stored; the rare error that needs one re-reads the lines
    (:meth:`line_of`).
    """

    def __init__(self, path: PathLike, lines: list[bytes], counts: Mapping[bytes, int]) -> None:
        self.path = path
        self.lines = lines
        self.counts = counts
        self.angle_unit: str | None = None
        self.fully = False
        self.first = 0
        self.number = -1  # number of the current frame as written
        self.frame = -1  # index of the current frame
        self.frame_line = 0
        self.seen: set[bytes] = set()
        # bones the fast path may take: none before the first frame, then
        # every ASF bone, or the bones of frame 1 in a :FULLY-SPECIFIED file
        self.allowed: Mapping[bytes, int] = {}
        self.union: set[bytes] = set()
        self.frame_sets: list[set[bytes]] = []  # bones of each frame (not fully specified)
        self.rows: dict[bytes, list[list[bytes]]] = {}  # per bone: tokens of its lines

    def error(self, message: str, line: int | None) -> MocapFormatError:
        return MocapFormatError(message, self.path, line)

    # --- line kinds --------------------------------------------------------

    def other(self, toks: list[bytes], line: int) -> None:
        head = toks[0]
        if head[0] == 0x23:  # '#'
            return
        if head.isdigit():
            self.new_frame(toks, line)
        elif head[0] == 0x3A:  # ':'
            self.header(toks, line)
        else:
            self.bone(toks, line)

    def header(self, toks: list[bytes], line: int) -> None:
        if self.frame >= 0:
            raise self.error(f"keyword {_s(toks[0])!r} after the first frame", line)
        if len(toks) != 1:
            raise self.error("unexpected tokens after a keyword", line)
        word = toks[0].upper()
        if word == b":FULLY-SPECIFIED":
            self.fully = True
        elif word in (b":DEGREES", b":RADIANS"):
            unit = "deg" if word == b":DEGREES" else "rad"
            if self.angle_unit not in (None, unit):
                raise self.error("both :DEGREES and :RADIANS given", line)
            self.angle_unit = unit
        else:
            raise self.error(f"unknown keyword {_s(toks[0])!r}", line)

    def new_frame(self, toks: list[bytes], line: int) -> None:
        if len(toks) != 1:
            raise self.error("a frame number line must hold only the frame number", line)
        if len(toks[0]) > 18:  # also keeps int() below Python's digit limit
            raise self.error("frame number too large", line)
        number = int(toks[0])
        if self.frame >= 0:
            self.close_frame(final=False)
            if number != self.number + 1:
                raise self.error(
                    f"frame number {number} follows {self.number} (expected {self.number + 1})", line
                )
        else:
            self.first = number
            self.allowed = self.counts
        self.number = number
        self.frame += 1
        self.frame_line = line
        self.seen = set()

    def close_frame(self, final: bool) -> None:
        seen = self.seen
        if b"root" not in seen:
            raise self.error(f"frame {self.number} has no root line", self.frame_line)
        if self.fully:
            if self.frame == 0:
                self.allowed = {h: self.counts[h] for h in seen}
            elif len(seen) != len(self.allowed):
                self._lacks(set(self.allowed) - seen, "the file is :FULLY-SPECIFIED")
        else:
            if final and not self.union <= seen:
                self._lacks(self.union - seen, "truncated file?")
            self.union |= seen
            self.frame_sets.append(seen)

    def _lacks(self, missing: set[bytes], why: str) -> None:
        names = ", ".join(sorted(_s(m) for m in missing))
        raise self.error(f"frame {self.number} lacks bones {names} ({why})", self.frame_line)

    def bone(self, toks: list[bytes], line: int) -> None:
        """A bone line that the fast path did not take: say what is wrong."""
        head = toks[0]
        name = _s(head)
        if self.frame < 0:
            raise self.error("bone line before the first frame number", line)
        n = self.counts.get(head)
        if n is None:
            raise self.error(f"unknown bone {name!r}", line)
        if len(toks) - 1 != n:
            raise self.error(f"bone {name!r} has {len(toks) - 1} values, expected {n}", line)
        if head in self.seen:
            raise self.error(f"bone {name!r} repeated in frame {self.number}", line)
        raise self.error(f"bone {name!r} is not in the first frame (the file is :FULLY-SPECIFIED)", line)

    # --- values ------------------------------------------------------------

    def line_of(self, head: bytes, row: int) -> int:
        """Line of the ``row``-th line of bone ``head`` (error paths only)."""
        k = 0
        for line, raw in enumerate(self.lines, 1):
            toks = raw.split()
            if toks and toks[0] == head:
                if k == row:
                    return line
                k += 1
        return len(self.lines)  # pragma: no cover - rows come from these lines

    def arrays(self, before: int | None = None) -> dict[bytes, np.ndarray]:
        """``[rows, k]`` floats per bone.

        Raises on the first bad value in file order; with ``before``, only on
        a bad value in a line before it (used when a later structural error
        is pending, so that errors are reported in file order).
        """
        out: dict[bytes, np.ndarray] = {}
        bad: list[tuple[int, bytes]] = []
        for head, rows in self.rows.items():
            arr = _to_float(rows)
            if arr is None:
                line = self.line_of(head, _first_bad_row(rows))
                if before is None or line < before:
                    bad.append((line, head))
            else:
                out[head] = arr
        if bad:
            line, head = min(bad)
            toks = self.lines[line - 1].split()
            for t in toks[1:]:
                _number(_s(t), self.path, line, f"bone {_s(head)!r}")
            # float() accepted what the bulk conversion refused: still refuse
            raise self.error(f"bone {_s(head)!r}: bad value", line)
        return out


def _to_float(rows: list[list[bytes]]) -> np.ndarray | None:
    """Bulk conversion of the value tokens of a bone's lines (``[name, v…]``);
    None when any is not a finite plain number (``float()`` accepts ``nan``,
    ``inf`` and digit underscores: refused)."""
    width = len(rows[0])
    flat = list(chain.from_iterable(rows))
    del flat[::width]  # the bone names
    if b"_" in b"".join(flat):
        return None
    try:
        arr = np.array(list(map(float, flat)), dtype=np.float64).reshape(len(rows), width - 1)
    except ValueError:
        return None
    return arr if bool(np.isfinite(arr).all()) else None


def _first_bad_row(rows: list[list[bytes]]) -> int:
    for k, toks in enumerate(rows):
        if _to_float([toks]) is None:
            return k
    return 0  # pragma: no cover - called only when some row is bad


def _s(b: bytes) -> str:
    return b.decode("latin-1")


def _scan_lines(st: _AmcScan) -> int:
    """The hot loop; returns the number of the last line."""
    seen, allowed, rows = st.seen, st.allowed, st.rows
    line = 0
    for line, raw in enumerate(st.lines, 1):
        toks = raw.split()
        if not toks:
            continue
        head = toks[0]
        n = allowed.get(head)
        # fast path: a well-formed, first-time bone line inside a frame
        if n is not None and len(toks) == n + 1 and head not in seen:
            seen.add(head)
            recs = rows.get(head)
            if recs is None:
                recs = rows[head] = []
            recs.append(toks)
        else:
            st.other(toks, line)
            seen, allowed = st.seen, st.allowed
    return line


def _scan_amc(
    path: PathLike, data: bytes, counts: Mapping[bytes, int]
) -> tuple[_AmcScan, dict[bytes, np.ndarray]]:
    """Validate the whole file; errors are reported in file order."""
    st = _AmcScan(path, data.splitlines(), counts)
    try:
        last = _scan_lines(st)
        if st.frame < 0:
            raise st.error("no frames", last)
        st.close_frame(final=True)
    except MocapFormatError as err:
        st.arrays(before=err.line)  # an earlier bad value wins
        raise
    return st, st.arrays()


def _channel_counts(asf: AsfSkeleton) -> dict[bytes, int]:
    counts = {name.encode("latin-1"): len(b.dofs) for name, b in asf.bones.items()}
    counts[b"root"] = len(asf.root.order)
    return counts


def _reject_unmodelled(st: _AmcScan, asf: AsfSkeleton) -> None:
    """Bones animated through tx/ty/tz/l channels cannot be represented."""
    for head in st.rows:
        name = _s(head)
        if name == "root":
            continue
        extra = [d for d in asf.bones[name].dofs if d not in _ROT_DOFS]
        if extra:
            raise st.error(
                f"bone {name!r} animates channels {' '.join(extra)} (ASF line "
                f"{asf.bones[name].line}); only rotations are supported "
                "below the root",
                st.line_of(head, 0),
            )


def read_amc_frames(path: PathLike, asf: AsfSkeleton) -> AmcFrames:
    """Read and validate an AMC file without converting it to rotations.

    Args:
        path: the ``.amc`` file.
        asf: its skeleton from :func:`read_asf`.

    Raises:
        MocapFormatError: on any malformed content (file and line named).
    """
    st, arrays = _scan_amc(path, _read_bytes(path), _channel_counts(asf))
    _reject_unmodelled(st, asf)
    n_frames = st.frame + 1
    values: dict[str, np.ndarray] = {}
    present: dict[str, np.ndarray] = {}
    for head, arr in arrays.items():
        if st.fully:  # every frame lists the bones of frame 1
            mask = np.ones(n_frames, dtype=bool)
        else:
            mask = np.array([head in fs for fs in st.frame_sets], dtype=bool)
            full = np.zeros((n_frames, arr.shape[1]))  # zero values = identity
            full[mask] = arr
            arr = full
        values[_s(head)] = arr
        present[_s(head)] = mask
    return AmcFrames(
        path=str(path),
        first_frame=st.first,
        n_frames=n_frames,
        angle_unit=st.angle_unit or asf.angle_unit,
        fully_specified=st.fully,
        values=MappingProxyType(values),
        present=MappingProxyType(present),
    )


def _euler_sequence(channels: Sequence[str]) -> tuple[str, list[int]]:
    """The extrinsic 3-axis sequence and value columns of a channel list.

    Rotational channels are applied in the order listed; absent axes are
    appended with angle zero, which leaves the product unchanged (``rx rz``
    is ``xzy`` with y = 0).  This lets bones share one conversion call.
    """
    cols = [k for k, c in enumerate(channels) if c in _ROT_DOFS]
    seq = "".join(channels[k][1] for k in cols)
    return seq + "".join(a for a in "xyz" if a not in seq), cols


def _euler_quaternions(seq: str, angles: np.ndarray) -> np.ndarray:
    """x-first quaternions of extrinsic Euler angles (radians), ``[N, 3]``.

    The same rotations as ``Rotation.from_euler(seq, angles)`` (checked by
    the tests), but about 50 times faster than SciPy 1.17, whose
    ``from_euler`` and ``__mul__`` cost microseconds per rotation: that
    alone would add several seconds to reading HDM05.
    """
    half = 0.5 * angles
    cos, sin = np.cos(half), np.sin(half)
    q = np.zeros((angles.shape[0], 4))
    q[:, 3] = 1.0
    for k, axis in enumerate(seq):
        # left-multiply by the elementary rotation about `axis` (extrinsic)
        a = "xyz".index(axis)
        b, c = (a + 1) % 3, (a + 2) % 3
        w, v = cos[:, k], sin[:, k]
        qa, qb, qc, qw = q[:, a].copy(), q[:, b].copy(), q[:, c].copy(), q[:, 3].copy()
        q[:, 3] = w * qw - v * qa
        q[:, a] = w * qa + v * qw
        q[:, b] = w * qb - v * qc
        q[:, c] = w * qc + v * qb
    return q


def _bone_quaternions(frames: AmcFrames, asf: AsfSkeleton) -> dict[str, np.ndarray]:
    """``[T, 4]`` node rotations ``C · M · C⁻¹`` of every bone in the file,
    vectorised over all frames and over the bones that share an Euler
    sequence."""
    groups: dict[str, list[tuple[str, np.ndarray]]] = {}
    for bone, values in frames.values.items():
        seq, cols = _euler_sequence(asf.channels(bone))
        angles = np.zeros((frames.n_frames, 3))
        angles[:, : len(cols)] = values[:, cols]
        groups.setdefault(seq, []).append((bone, angles))
    out: dict[str, np.ndarray] = {}
    for seq, members in groups.items():
        stacked = np.concatenate([angles for _, angles in members])
        if frames.angle_unit == "deg":
            stacked = np.radians(stacked)
        quats = _euler_quaternions(seq, stacked)
        for k, (bone, _) in enumerate(members):
            out[bone] = _conjugate(
                quats[k * frames.n_frames : (k + 1) * frames.n_frames], _axis_matrix(asf, bone)
            )
    return out


def _axis_matrix(asf: AsfSkeleton, bone: str) -> np.ndarray:
    return asf.root.axis_matrix if bone == "root" else asf.bones[bone].axis_matrix


def _conjugate(q: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``C · q · C⁻¹`` for x-first quaternions and a rotation matrix ``C``:
    the same angle about the axis rotated by ``C`` (vector part rotated,
    scalar part kept)."""
    out = q.copy()
    out[:, :3] = q[:, :3] @ c.T
    return out


def _motion(frames: AmcFrames, asf: AsfSkeleton, fps: float, name: str, source: str) -> Motion:
    skel = asf.skeleton
    t = frames.n_frames
    rotations = np.zeros((t, skel.n_nodes, 4))
    rotations[..., 3] = 1.0
    for bone, quats in _bone_quaternions(frames, asf).items():
        rotations[:, skel.index(bone)] = quats
    translation = np.zeros((t, 3))
    root = frames.values["root"]
    for k, axis in enumerate(("tx", "ty", "tz")):
        if axis in asf.root.order:
            translation[:, k] = root[:, asf.root.order.index(axis)]
    translation = translation * asf.length_scale + asf.root.position
    return Motion(
        skeleton=skel, fps=fps, root_translation=translation, rotations=rotations, name=name, source=source
    )


_RATE_SUFFIX = re.compile(r"_([0-9]+)\Z")
_CMU_STEM = re.compile(r"[0-9]+_[0-9]+\Z")


def fps_from_name(stem: str) -> float | None:
    """Frame rate stated by a file stem such as ``HDM_bd_squat1Reps_001_120``.

    A trailing ``_<digits>`` is the rate, except for CMU stems
    ``<subject>_<trial>`` (e.g. ``02_01``), whose suffix is a trial number.
    Returns None when the stem states no (positive) rate.
    """
    m = _RATE_SUFFIX.search(stem)
    if m is None or _CMU_STEM.match(stem):
        return None
    rate = float(m.group(1))
    return rate if rate > 0 else None


def read_amc(path: PathLike, asf: AsfSkeleton, fps: float | None = None) -> Motion:
    """Read an AMC motion on the skeleton of ``asf``.

    Args:
        path: the ``.amc`` file.
        asf: its skeleton from :func:`read_asf`.
        fps: frame rate; when None, from the file stem (see
            :func:`fps_from_name`), else :data:`DEFAULT_FPS` (120, CMU).

    Returns:
        :class:`Motion` with ``name`` = file stem and ``source`` = path;
        ``performer`` and ``motion_class`` are left empty.

    Raises:
        MocapFormatError: on any malformed content (file and line named),
            or a frame rate outside :data:`~sparsemocap.resample.MIN_FPS` ..
            :data:`~sparsemocap.resample.MAX_FPS`.
    """
    stem = Path(path).stem
    source = "given"
    if fps is None:
        named = fps_from_name(stem)
        fps, source = (named, "from the file name") if named else (DEFAULT_FPS, "default")
    try:
        rate = check_fps(fps, f"frame rate ({source})")
    except SparsemocapError as exc:
        raise MocapFormatError(str(exc), path) from None
    frames = read_amc_frames(path, asf)
    return _motion(frames, asf, rate, stem, str(path))


def read_asf_amc(amc_path: PathLike, asf_path: PathLike, fps: float | None = None) -> Motion:
    """:func:`read_amc` of ``amc_path`` on the skeleton read from ``asf_path``."""
    return read_amc(amc_path, read_asf(asf_path), fps)
