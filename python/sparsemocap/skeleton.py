"""The skeleton and motion clip: the one internal data model.

Conventions used everywhere in the package:

* Units are metres and seconds.  Readers convert on load.
* World is Y-up (as ASF/AMC and BVH); gravity is ``(0, -9.81, 0)`` m/s².
* Quaternions are **x-first** (``x, y, z, w``), the layout of
  :class:`scipy.spatial.transform.Rotation`, and always unit length.
* A skeleton is a list of *nodes* in topological order (a parent comes before
  its children).  Every node has a rest ``offset`` from its parent, expressed
  in the parent's local frame, and a local rotation per frame.  Nodes that
  carry no rotation (BVH ``End Site``, the distal end of a leaf ASF bone) are
  flagged ``is_end``; their rotation is identity.
* ASF bones become nodes located at the *start* of the bone (the joint); the
  end of bone ``b`` is the position of any of its child nodes, and for leaf
  bones the end node ``<b>_end``.  :meth:`Skeleton.bone_end` maps bones to
  the node at their distal end.
* Global position of the root node in frame ``t`` is ``root_translation[t]``;
  the rest offset of the root is not added (readers fold it in).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from .errors import SparsemocapError

__all__ = ["Skeleton", "Motion"]


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A kinematic tree.

    Attributes:
        names: node names, unique, topologically ordered.
        parents: ``int`` array ``[J]``; ``-1`` for the root (node 0).
        offsets: ``float64`` array ``[J, 3]``, metres, rest offset of each node
            from its parent in the parent's local frame (zero for the root).
        rotation_orders: per node the Euler order of its rotation channels as
            written to BVH (e.g. ``"ZXY"``, intrinsic, BVH channel order);
            ``""`` for end nodes.
        is_end: ``bool`` array ``[J]``; nodes that carry no rotation.
        name: a label (the ASF ``:name``, performer, or file stem).
        bone_axes: for ASF skeletons the bone ``axis`` frame of each node as
            x-first quaternions ``[J, 4]`` (identity for end nodes), else None.
            Informational: rotations in :class:`Motion` already include it.
        dofs: for ASF skeletons the ``dof`` list of each node (tuple of e.g.
            ``"rx"``), else None.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    rotation_orders: tuple[str, ...]
    is_end: np.ndarray
    name: str = ""
    bone_axes: np.ndarray | None = None
    dofs: tuple[tuple[str, ...], ...] | None = None
    _index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        parents = np.asarray(self.parents, dtype=np.int64)
        offsets = np.asarray(self.offsets, dtype=np.float64)
        is_end = np.asarray(self.is_end, dtype=bool)
        n = len(self.names)
        if parents.shape != (n,) or offsets.shape != (n, 3) or is_end.shape != (n,):
            raise SparsemocapError("skeleton arrays do not match the number of nodes")
        if len(self.rotation_orders) != n:
            raise SparsemocapError("skeleton rotation_orders do not match the number of nodes")
        if n == 0 or parents[0] != -1:
            raise SparsemocapError("skeleton node 0 must be the root (parent -1)")
        for j in range(1, n):
            if not 0 <= parents[j] < j:
                raise SparsemocapError(
                    f"skeleton node {self.names[j]!r} has parent {parents[j]}; "
                    "nodes must be topologically ordered"
                )
        index = {nm: j for j, nm in enumerate(self.names)}
        if len(index) != n:
            raise SparsemocapError("skeleton node names are not unique")
        for arr in (parents, offsets, is_end):
            arr.setflags(write=False)
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "is_end", is_end)
        object.__setattr__(self, "_index", index)

    @property
    def n_nodes(self) -> int:
        """Number of nodes (joints plus end nodes)."""
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of the node called ``name``; raises ``KeyError`` naming it."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"skeleton {self.name!r} has no node {name!r}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def children(self, j: int) -> list[int]:
        """Indices of the direct children of node ``j``."""
        return [int(c) for c in np.flatnonzero(self.parents == j)]

    def bone_end(self, j: int) -> int:
        """The node at the distal end of the bone that starts at node ``j``.

        For a node with children this is its first child (all children of an
        ASF bone start at its end); for a leaf it is the node itself.
        """
        kids = self.children(j)
        return kids[0] if kids else j

    def bone_lengths(self) -> np.ndarray:
        """Length in metres of the offset of every node from its parent."""
        return np.linalg.norm(self.offsets, axis=1)

    def with_offsets(self, offsets: np.ndarray) -> Skeleton:
        """A copy with other rest offsets (e.g. another performer's bones)."""
        return replace(self, offsets=np.asarray(offsets, dtype=np.float64))

    def same_topology(self, other: Skeleton) -> bool:
        """True when ``other`` has the same node names and parents."""
        return self.names == other.names and bool(np.array_equal(self.parents, other.parents))

    def to_dict(self) -> dict:
        """A JSON-serialisable description (for database manifests)."""
        d = {
            "name": self.name,
            "names": list(self.names),
            "parents": self.parents.tolist(),
            "offsets": self.offsets.tolist(),
            "rotation_orders": list(self.rotation_orders),
            "is_end": self.is_end.tolist(),
        }
        if self.bone_axes is not None:
            d["bone_axes"] = np.asarray(self.bone_axes).tolist()
        if self.dofs is not None:
            d["dofs"] = [list(x) for x in self.dofs]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Skeleton:
        """Inverse of :meth:`to_dict`."""
        return cls(
            names=tuple(d["names"]),
            parents=np.asarray(d["parents"], dtype=np.int64),
            offsets=np.asarray(d["offsets"], dtype=np.float64),
            rotation_orders=tuple(d["rotation_orders"]),
            is_end=np.asarray(d["is_end"], dtype=bool),
            name=d.get("name", ""),
            bone_axes=None if d.get("bone_axes") is None else np.asarray(d["bone_axes"]),
            dofs=None if d.get("dofs") is None else tuple(tuple(x) for x in d["dofs"]),
        )


@dataclass(eq=False)
class Motion:
    """A motion clip on a skeleton.

    Attributes:
        skeleton: the skeleton the rotations apply to.
        fps: frame rate in frames per second.
        root_translation: ``[T, 3]`` world position of the root node, metres.
        rotations: ``[T, J, 4]`` local node rotations, unit quaternions,
            **x-first** (scipy layout); identity for end nodes.
        name: clip name (file stem by default).
        performer: performer id (e.g. ``"bd"``), or ``""`` when unknown.
        motion_class: motion class label, or ``""`` when unknown.
        source: path of the file it was read from, or ``""``.
    """

    skeleton: Skeleton
    fps: float
    root_translation: np.ndarray
    rotations: np.ndarray
    name: str = ""
    performer: str = ""
    motion_class: str = ""
    source: str = ""

    def __post_init__(self) -> None:
        self.root_translation = np.asarray(self.root_translation, dtype=np.float64)
        self.rotations = np.asarray(self.rotations, dtype=np.float64)
        t = self.root_translation.shape[0] if self.root_translation.ndim == 2 else -1
        if self.root_translation.shape != (t, 3):
            raise SparsemocapError("root_translation must have shape [T, 3]")
        if self.rotations.shape != (t, self.skeleton.n_nodes, 4):
            raise SparsemocapError(
                f"rotations must have shape [T={t}, J={self.skeleton.n_nodes}, 4], got {self.rotations.shape}"
            )
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise SparsemocapError(f"frame rate must be positive, got {self.fps}")

    @property
    def n_frames(self) -> int:
        """Number of frames ``T``."""
        return int(self.root_translation.shape[0])

    @property
    def duration(self) -> float:
        """Duration in seconds, ``(T - 1) / fps``."""
        return max(self.n_frames - 1, 0) / self.fps

    def slice(self, start: int, stop: int) -> Motion:
        """Frames ``start:stop`` as a new clip (arrays are copied)."""
        return replace(
            self,
            root_translation=self.root_translation[start:stop].copy(),
            rotations=self.rotations[start:stop].copy(),
        )

    def with_skeleton(self, skeleton: Skeleton) -> Motion:
        """The same rotations on another skeleton of the same topology."""
        if not self.skeleton.same_topology(skeleton):
            raise SparsemocapError(
                f"skeleton {skeleton.name!r} does not have the topology of {self.skeleton.name!r}"
            )
        return replace(self, skeleton=skeleton)


def identity_rotations(n_frames: int, n_nodes: int) -> np.ndarray:
    """``[T, J, 4]`` x-first identity quaternions."""
    q = np.zeros((n_frames, n_nodes, 4))
    q[..., 3] = 1.0
    return q


def names_tuple(names: Sequence[str]) -> tuple[str, ...]:
    """Names as a tuple of ``str`` (helper for constructors)."""
    return tuple(str(n) for n in names)
