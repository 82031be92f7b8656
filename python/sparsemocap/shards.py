"""Sharded databases: one database split into several, searched together.

A database larger than one machine's memory is kept as *shards*: ordinary
database directories holding consecutive runs of clips (the takes in input
order), listed by a ``shards.json`` in a folder of their own::

    DB_DIR/
      shards.json            {"format": "sparsemocap-shards", "shards": [{"path": "shard-0000", "n_frames": …}, …]}
      shard-0000/            a database (manifest.json + arrays)
      shard-0001/            …

Row ``r`` of shard ``s`` is global row ``offset[s] + r``, where the offsets
are the running sums of the shards' frame counts, so the global rows are the
rows of the one database built from all the takes.

The nearest-neighbour search runs one k-d tree per shard (in this process,
one shard at a time if memory is short, or on workers, see :func:`search`)
and merges the hits exactly: each shard returns its own ``k`` best in
(distance, row) order, the merge keeps the ``k`` best of all in (distance,
global row) order — the order :class:`~sparsemocap._core.KdTree` uses, ties
going to the lower row — so the merged result equals the single tree's.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .atomic import atomic_write_text, sweep_temporaries, temporary_name
from .database import MotionDatabase, build_database, check_output
from .errors import DatabaseError

__all__ = ["SHARDS_FORMAT", "ShardedDatabase", "build_sharded_database", "merge_hits", "search_shard"]

SHARDS_FORMAT = "sparsemocap-shards"


def merge_hits(parts: Sequence[tuple[np.ndarray, np.ndarray]], k: int) -> tuple[np.ndarray, np.ndarray]:
    """Merge per-shard hits ``(global indices [M, k_s], distances [M, k_s])``
    into the ``k`` best per query, in (distance, index) order."""
    if not parts:
        raise DatabaseError("no shard hits to merge")
    idx = np.concatenate([np.asarray(p[0], np.int64) for p in parts], axis=1)
    dist = np.concatenate([np.asarray(p[1], np.float32) for p in parts], axis=1)
    if idx.shape[1] < k:
        raise DatabaseError(f"k = {k} is more than the {idx.shape[1]} rows of the shards")
    order = np.lexsort((idx, dist), axis=1)[:, :k]  # last key first: distance, then index
    return np.take_along_axis(idx, order, 1), np.take_along_axis(dist, order, 1)


def search_shard(
    path: str,
    offset: int,
    sensors: tuple[str, ...],
    queries: np.ndarray,
    k: int,
    weights: np.ndarray | None = None,
    threads: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``min(k, rows)`` nearest rows of one shard for every query, as
    global rows (a task a worker can run: it opens the shard itself)."""
    from . import _core

    db = MotionDatabase.open(path, verify=False)
    tree = _core.KdTree(db.features(list(sensors)), weights)
    idx, dist = tree.query(np.ascontiguousarray(queries, dtype=np.float32), min(int(k), tree.size), threads)
    return idx + int(offset), dist


class ShardedDatabase:
    """Several databases of one skeleton, sites and rate, as one set of rows.

    Open a sharded database folder with :meth:`open`, or any list of
    database directories with :meth:`from_paths` (their rows in that order).
    """

    def __init__(self, paths: Sequence[str | os.PathLike[str]]) -> None:
        if not paths:
            raise DatabaseError("a sharded database needs at least one shard")
        self.paths = [Path(p) for p in paths]
        self.shards = [MotionDatabase.open(p, verify=False) for p in self.paths]
        first = self.shards[0]
        for p, db in zip(self.paths[1:], self.shards[1:]):
            if db.fps != first.fps or db.site_names != first.site_names:
                raise DatabaseError(f"{p}: its rate or sensor sites differ from those of {self.paths[0]}")
            if not db.skeleton.same_topology(first.skeleton):
                raise DatabaseError(f"{p}: its skeleton differs from that of {self.paths[0]}")
        sizes = [db.n_frames for db in self.shards]
        self.offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self.fps = first.fps
        self.site_names = first.site_names
        self.skeleton = first.skeleton

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> ShardedDatabase:
        """Open a folder with ``shards.json`` (see the module doc)."""
        path = Path(path)
        spec = path / "shards.json"
        try:
            doc = json.loads(spec.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise DatabaseError(f"{spec}: cannot read the shard list ({exc})") from exc
        if not isinstance(doc, dict) or doc.get("format") != SHARDS_FORMAT or not doc.get("shards"):
            raise DatabaseError(f"{spec}: not a sparsemocap shard list")
        paths = []
        for i, entry in enumerate(doc["shards"]):
            name = entry.get("path") if isinstance(entry, dict) else None
            if not isinstance(name, str) or Path(name).name != name:
                raise DatabaseError(f"{spec}: shards[{i}].path must be a folder name beside shards.json")
            paths.append(path / name)
        db = cls(paths)
        for i, (entry, shard) in enumerate(zip(doc["shards"], db.shards)):
            if entry.get("n_frames") != shard.n_frames:
                raise DatabaseError(
                    f"{spec}: shards[{i}] lists {entry.get('n_frames')} frames, {paths[i]} has {shard.n_frames}"
                )
        return db

    @classmethod
    def from_paths(cls, paths: Sequence[str | os.PathLike[str]]) -> ShardedDatabase:
        return cls(paths)

    @property
    def n_frames(self) -> int:
        return int(self.offsets[-1])

    def __len__(self) -> int:
        return self.n_frames

    def locate(self, row: int) -> tuple[int, int]:
        """``(shard, row in the shard)`` of a global row."""
        if not 0 <= row < self.n_frames:
            raise IndexError(f"row {row} outside 0..{self.n_frames - 1}")
        s = int(np.searchsorted(self.offsets, row, side="right") - 1)
        return s, int(row - self.offsets[s])

    def clip_of(self, row: int):
        """The clip (of its shard) that global row ``row`` belongs to."""
        s, r = self.locate(row)
        return self.shards[s].clip_of(r)

    def search(
        self,
        queries: np.ndarray,
        sensors: Sequence[str],
        k: int,
        weights: np.ndarray | None = None,
        threads: int = 1,
        runner=None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The ``k`` nearest global rows of each query ``[M, 3·len(sensors)]``:
        ``(indices int64 [M, k], distances float32 [M, k])``, equal to a
        single :class:`~sparsemocap._core.KdTree` over all rows.

        Without ``runner`` the shards are searched here one after the other,
        each tree freed before the next is built (memory: one shard); with a
        :class:`~sparsemocap.parallel.Runner` each shard is one task."""
        q = np.atleast_2d(np.ascontiguousarray(queries, dtype=np.float32))
        tasks = [
            (str(p), int(off), tuple(sensors), q, int(k), weights, threads)
            for p, off in zip(self.paths, self.offsets[:-1])
        ]
        if runner is None:
            parts = [search_shard(*t) for t in tasks]
        else:
            got = dict(runner.map(search_shard, tasks))
            parts = [got[i] for i in range(len(tasks))]
        return merge_hits(parts, int(k))


def build_sharded_database(
    inputs: Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    frames_per_shard: int,
    **kwargs: object,
) -> ShardedDatabase:
    """Build a sharded database: the takes (in input order) cut into runs of
    about ``frames_per_shard`` frames, each written as a shard database.
    Keyword arguments are those of :func:`~sparsemocap.database.build_database`.

    Raises:
        DatabaseError: ``out_dir`` exists, or a refusal of the build.
    """
    from .mocap_files import discover

    out = Path(out_dir)
    check_output(out, False, list(inputs))
    if frames_per_shard < 1:
        raise DatabaseError(f"frames per shard must be at least 1, got {frames_per_shard}")
    entries = discover(list(inputs), asf=kwargs.get("asf"), labels=kwargs.get("labels"))
    # one database of everything first, then cut at clip boundaries: the same
    # clips and rows as the unsharded build, whatever the workers
    sweep_temporaries(out)
    staging = temporary_name(out)  # swept by the next run if this one is killed
    whole = build_database([str(e.path) for e in entries], staging, **kwargs)
    try:
        groups: list[list[int]] = [[]]
        frames = 0
        for i, c in enumerate(whole.clips):
            if groups[-1] and frames + c.length > frames_per_shard:
                groups.append([])
                frames = 0
            groups[-1].append(i)
            frames += c.length
        out.mkdir(parents=True)
        listing = []
        for n, group in enumerate(groups):
            name = f"shard-{n:04d}"
            _write_clips_of(whole, group, out / name)
            listing.append({"path": name, "n_frames": sum(whole.clips[i].length for i in group)})
        atomic_write_text(
            out / "shards.json", json.dumps({"format": SHARDS_FORMAT, "shards": listing}, indent=1)
        )
    finally:
        import shutil

        shutil.rmtree(staging, ignore_errors=True)
    return ShardedDatabase.open(out)


def _write_clips_of(db: MotionDatabase, clips: Sequence[int], out: Path) -> None:
    """Write some clips of ``db`` as a database of their own (rows copied as they are)."""
    from .database import ClipArrays, ClipInfo, write_database

    items = []
    for i in clips:
        c = db.clips[i]
        rows = slice(c.start, c.start + c.length)
        arrays = {
            name: np.asarray(db.array(name))[rows] for name in db.manifest["arrays"] if name != "clip_index"
        }
        info = ClipInfo(c.name, c.performer, c.motion_class, c.source, c.source_fps, 0, c.length)
        items.append(ClipArrays(info, db.skeleton, list(db.sites), arrays))
    write_database(out, items, db.fps, sensor_step=db.manifest.get("sensor_step"))
