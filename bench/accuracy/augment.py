"""Database augmentation for the accuracy harness (docs/accuracy.md, section (m)).

A fold's database gets time-warped and mirrored copies of its clips before
the variant builds its search structures:

    python bench/accuracy/harness.py --variant reference --protocol lopo loto --subset screen \
        --run "aug 0.8/1.25:augment=0.8,1.25;hits=1" --run "mirror:mirror=1;hits=1"

Harness options (taken off before the variant sees its options):

* ``augment`` — the speeds of the time-warped copies (``0.8,1.25``; one
  value or a list); ``mirror`` — 1: a mirrored copy of the real clips and of
  every warped copy as well (mirror x {1, speeds}); ``mirror_fix`` — 0: the
  plain reflection M R M of the joint rotations (a control; see below).
* ``hits`` — 1: also run the research variant's search (``variants.Olng``
  with the Reconstructor's search features, F2 and with ``orientation=1``
  W4's orientation block) on the same database and rows, so that the
  harness reports best-of-k and NN for the reference variant, which does not
  expose its k-NN hits; with a database to search the augmented oracle is
  reported as ``oracle_aug_cm`` (the real rows' floor stays ``oracle_cm``).

The copies are made by :func:`sparsemocap.augmentation.copy_rows`, the code
of ``build-db --augment-speeds --mirror`` (warp: linear / normalised-lerp
resampling, velocities times s, free acceleration times s^2, specific force
recomputed from the copy's own free acceleration and orientation; mirror: the
reflection x -> -x of the heading frame, left and right swapped).  For the
joint rotations of an ASF skeleton the plain reflection M R M is not a
mirror: the HDM05 rest skeleton is not left-right symmetric (e.g. the head's
bone leans 2.4 cm to the left, the humeri differ by 4.4 cm), and FK of the
reflected rotations misses the reflected joint positions by 2.6 cm on average
(6.8 cm at most).  Each node is turned by the rest-frame rotation C_j that
carries its own bone onto the reflection of its mirror node's bone,
R'_j = C_parent^-1 (M R_m(j) M) C_j (:func:`sparsemocap.augmentation.rest_alignments`,
from each clip's own ASF here), which makes every bone of the copy point
along the reflected bone (the bone lengths stay the skeleton's).

LOTO honesty: a copy is excluded from the search wherever its source clip is
(:class:`AugmentedFold`, the clip-index map ``source_clip``).
"""

from __future__ import annotations

import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np

from sparsemocap.augmentation import (
    MirrorTables,
    check_speeds,
    copies_of,
    copy_rows,
    mirror_permutation,
    rest_alignments,
)
from sparsemocap.database import MotionDatabase

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # bench/: augment_db
from harness import Fold, Take  # noqa: E402

from augment_db import CHUNK, warp_samples  # noqa: E402

HARNESS_OPTIONS = ("augment", "mirror", "mirror_fix", "hits")


def parse_speeds(value) -> tuple[float, ...]:
    """``augment`` option -> speeds: a number, a list, or a comma-separated string; 0 / '' none
    (checked as the build checks them, :func:`sparsemocap.augmentation.check_speeds`)."""
    if value is None or value == "" or value == 0:
        return ()
    if isinstance(value, (int, float)):
        return check_speeds([value])
    if isinstance(value, str):
        return check_speeds(x for x in value.split(",") if x.strip())
    return check_speeds(value)


def clip_skeletons(db: MotionDatabase) -> list:
    """Per clip the skeleton its rotations were recorded on: an AMC's own ASF
    (``mocap_files.find_asf``), else the database's skeleton (BVH, or the file
    not found)."""
    from sparsemocap.asf_amc import read_asf
    from sparsemocap.mocap_files import find_asf

    cache: dict = {}
    out = []
    for c in db.clips:
        sk = db.skeleton
        if c.source and c.source.lower().endswith(".amc"):
            try:
                path = find_asf(c.source)
            except Exception:
                path = None
            if path is not None:
                if path not in cache:
                    asf = read_asf(path).skeleton
                    cache[path] = asf if asf.names == db.skeleton.names else db.skeleton
                sk = cache[path]
        out.append(sk)
    return out


def augment_database(
    db: MotionDatabase, speeds=(), mirror: bool = False, fix_mirror: bool = True
) -> tuple[MotionDatabase, np.ndarray]:
    """``db`` with its copies (:func:`copies_of`), in memory: the real rows first,
    unchanged, then each copy's clips; and per clip of the result the index of
    its source clip in ``db`` (``source_clip``).  Copies are named
    ``NAME~orig-x0.8`` / ``NAME~mirror-x1`` and keep the source's ``source``."""
    copies = copies_of(speeds, mirror)
    names = list(db.manifest["arrays"])
    src = {name: db.array(name) for name in names}
    starts = np.array([c.start for c in db.clips], np.int64)
    lengths = np.array([c.length for c in db.clips], np.int64)
    plans = [warp_samples(starts, lengths, s) for _, s in copies]
    n_total = len(db) + sum(int(p[3].sum()) for p in plans)
    out = {name: np.empty((n_total,) + src[name].shape[1:], src[name].dtype) for name in names}
    for name in names:
        out[name][: len(db)] = src[name]
    joint_perm = mirror_permutation(db.skeleton.names)
    parents = np.asarray(db.skeleton.parents)
    gravity = np.asarray(db.gravity, dtype=np.float64)
    row_align = None
    if mirror and fix_mirror:  # each row's rest alignment from its own clip's skeleton
        skeletons = clip_skeletons(db)
        tables = {id(sk): rest_alignments(sk, joint_perm) for sk in skeletons}
        row_align = np.stack([tables[id(sk)] for sk in skeletons])[np.asarray(db.clip_index)]
    clips = [asdict(c) for c in db.clips]
    source_clip = list(range(len(db.clips)))
    row = len(db)
    for (mir, speed), (i0, i1, frac, out_len) in zip(copies, plans, strict=True):
        for lo in range(0, len(i0), CHUNK):
            hi = min(lo + CHUNK, len(i0))
            tables = None
            if mir:
                align = None if row_align is None else row_align[i0[lo:hi]]
                tables = MirrorTables(joint_perm, mirror_permutation(db.site_names), align)
            part = copy_rows(src, i0[lo:hi], i1[lo:hi], frac[lo:hi], speed, tables, parents, gravity)
            for name, a in part.items():
                out[name][row + lo : row + hi] = a
        tag = f"{'mirror' if mir else 'orig'}-x{speed:g}"
        for i, (c, n) in enumerate(zip(db.clips, out_len, strict=True)):
            n = int(n)
            out["clip_index"][row : row + n] = len(clips)
            out["frame_index"][row : row + n] = np.arange(n)
            clips.append(dict(asdict(c), name=f"{c.name}~{tag}", start=row, length=n))
            source_clip.append(i)
            row += n
    assert row == n_total
    for a in out.values():
        a.setflags(write=False)
    manifest = dict(db.manifest, clips=clips, n_frames=n_total, augmented_from=str(db.path))
    return MotionDatabase(db.path, manifest, out), np.array(source_clip, dtype=np.int64)


class AugmentedFold(Fold):
    """A fold whose database holds copies; the held-out take is searched without its
    own clip *and every copy of it* under LOTO."""

    def __init__(self, base: Fold, db: MotionDatabase, source_clip: np.ndarray):
        super().__init__(base.name, base.protocol, db, base.takes)
        self.base = base
        self.source_clip = source_clip

    def rows_for(self, take: Take) -> np.ndarray | None:
        if self.protocol == "lopo":
            return None
        own = [
            i
            for i, c in enumerate(self.base.db.clips)
            if c.name == take.name or (c.source and str(Path(c.source).resolve()) == take.source)
        ]
        own_here = np.flatnonzero(np.isin(self.source_clip, own))
        return np.flatnonzero(~np.isin(np.asarray(self.db.clip_index), own_here))


def augment_fold(fold: Fold, speeds=(), mirror: bool = False, fix_mirror: bool = True) -> Fold:
    """The fold itself when there is nothing to add, else an :class:`AugmentedFold`."""
    if not copies_of(speeds, mirror):
        return fold
    db, source_clip = augment_database(fold.db, speeds, mirror, fix_mirror)
    return AugmentedFold(fold, db, source_clip)


F2 = dict(
    feat="raw+lp",
    lp_weight=2,
    lp2_alpha=0.1,
    lp2_weight=2,
    sensor_weights=[1, 1, 2, 2],
    k=512,
)


class WithHits:
    """A variant wrapped so that its output carries the k-NN hits of the
    Reconstructor's search (F2's features, with ``orientation`` W4's orientation
    block; the same rows), for best-of-k and NN, and ``oracle_aug_cm``, the
    oracle over the (augmented) rows the take may use."""

    def __init__(self, inner, orientation: bool = False, k: int = 512, aug_oracle: bool = False):
        import variants

        self.inner = inner
        opts = dict(F2, k=k)
        if orientation:
            opts.update(ori_weight=20, window=4)
        self.search = variants.Olng(**opts)
        self.aug_oracle = aug_oracle
        if hasattr(inner, "make_filter"):
            self.make_filter = inner.make_filter

    def prepare_fold(self, fold) -> None:
        self.inner.prepare_fold(fold)
        s = self.search
        s.feats = s.db_features(fold)
        key = ("tree", s.feats.ctypes.data, s.feats.shape)
        if key not in fold.cache:
            from sparsemocap import _core

            fold.cache[key] = _core.KdTree(s.feats)
        s.tree = fold.cache[key]

    def run_take(self, fold, take, rows) -> dict:
        out = dict(self.inner.run_take(fold, take, rows))
        _, _, idx, _ = self.search.search(fold, take, rows)
        out["hits"] = idx
        if self.aug_oracle:
            mask = None
            if rows is not None:
                mask = np.zeros(fold.db.n_frames, dtype=bool)
                mask[rows] = True
            _, cm = fold.poses_for(take).query(take.truth, mask)
            out.setdefault("extra", {})["oracle_aug_cm"] = cm  # per frame: pooled
        return out
