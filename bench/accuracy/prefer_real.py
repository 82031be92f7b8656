"""Prefer real rows over augmented copies (docs/accuracy.md, section (r)).

Section (m) found that mirrored and time-warped copies of the database clips
help a performer who is not in the database (LOPO) but hardly help, or hurt,
under LOTO: there the test performer's own other takes are in the database
and the copies only compete with them.  This variant makes the copies cost
more than the real rows, so that they are used where no real row matches well:

    python bench/accuracy/harness.py --variant prefer-real --protocol lopo loto --subset screen \\
        --set scorer=kernel --run "mirror+speeds k2048 cost 1:mirror=1;augment=0.8,1.25;k=2048;copy_cost=1"

It is :class:`locreg.LocReg` (so the Reconstructor's select loop, F2's search,
and with ``scorer=locreg`` any of the local corrections; ``scorer=kernel``:
the plain kernel blend, the Reconstructor's default without orientations)
with the k-NN distance of every **copy row** (a row of an
:class:`augment.AugmentedFold` after its real rows) changed before the
neighbourhood graph sees it:

    d' = copy_scale * d + copy_cost        (copy rows; real rows keep d)

The graph's node cost is this distance, so the penalty enters every path's
mean cost, hence the kernel blend's weights and the local correction's pool
weights.  Options:

* ``copy_cost``: additive penalty, m/s^2 (the units of the k-NN distance and
  the path cost; the blend kernel's width is 3);
* ``copy_scale``: multiplicative penalty (1: none);
* ``copy_query``: k-NN hits queried before the penalty (0: ``k``); with more
  than ``k`` the hits are re-ranked by the penalised distance and the best
  ``k`` kept, so copies also give up their hit slots to real rows.

On a fold without copies (or with no penalty) it is ``LocReg`` exactly.
"""

from __future__ import annotations

import numpy as np
from locreg import LocReg


def copy_rows_mask(fold) -> np.ndarray:
    """[n_frames] True for the rows of the fold's database that are augmented
    copies (an :class:`augment.AugmentedFold` keeps its real rows first)."""
    n = fold.db.n_frames
    base = getattr(fold, "base", None)
    n_real = n if base is None else base.db.n_frames
    mask = np.arange(n) >= n_real
    if base is not None:  # the copies' clips are named NAME~tag, the real ones are not
        clip = np.asarray(fold.db.clip_index)
        names = [c.name for c in fold.db.clips]
        first_copy = int(clip[n_real]) if n_real < n else len(names)
        assert all("~" not in x for x in names[:first_copy]), "a real clip named like a copy"
        assert all("~" in x for x in names[first_copy:]), "a copy clip without its tag"
    return mask


def penalise_hits(
    idx: np.ndarray, dist: np.ndarray, is_copy: np.ndarray, cost: float, scale: float, k: int
) -> tuple[np.ndarray, np.ndarray]:
    """Hits [T, kq] with the copies' distances penalised (``scale * d + cost``),
    re-sorted by the new distance (stable: ties keep the search's order) and
    cut to the best ``k``."""
    d = np.asarray(dist, dtype=np.float64)
    c = is_copy[idx]
    d = np.where(c, scale * d + cost, d)
    order = np.argsort(d, axis=1, kind="stable")[:, :k]
    return (
        np.take_along_axis(np.asarray(idx), order, axis=1),
        np.take_along_axis(d, order, axis=1).astype(np.float32),
    )


class PreferReal(LocReg):
    """LocReg with the augmented copies' k-NN distances penalised (see the module)."""

    def __init__(self, copy_cost=0.0, copy_scale=1.0, copy_query=0, **options):
        super().__init__(**options)
        self.copy_cost, self.copy_scale = float(copy_cost), float(copy_scale)
        self.copy_query = int(copy_query)
        if self.copy_cost < 0 or self.copy_scale < 1.0:
            raise ValueError(f"copy_cost must be >= 0 and copy_scale >= 1, got {copy_cost!r}, {copy_scale!r}")
        if self.copy_query and self.copy_query < int(self.o["k"]):
            raise ValueError(f"copy_query {self.copy_query} is below k {self.o['k']}")
        self.is_copy = None

    def prepare_fold(self, fold) -> None:
        super().prepare_fold(fold)
        if "is_copy" not in fold.cache:
            fold.cache["is_copy"] = copy_rows_mask(fold)
        self.is_copy = fold.cache["is_copy"]

    @property
    def penalised(self) -> bool:
        return bool(self.is_copy is not None and self.is_copy.any()) and (
            self.copy_cost > 0 or self.copy_scale > 1.0
        )

    def search(self, fold, take, rows):
        if not self.penalised:
            return super().search(fold, take, rows)
        k = int(self.o["k"])
        kq = max(self.copy_query, k)
        self.o["k"] = kq
        try:
            raw, q, idx, dist = super().search(fold, take, rows)
        finally:
            self.o["k"] = k
        idx, dist = penalise_hits(idx, dist, self.is_copy, self.copy_cost, self.copy_scale, k)
        return raw, q, idx, dist

    def run_take(self, fold, take, rows) -> dict:
        res = super().run_take(fold, take, rows)
        if self.is_copy is not None and self.is_copy.any():
            # share of the k-NN hits (after the penalty) that are copies, mean over frames
            res.setdefault("extra", {})["copy_hits"] = float(self.is_copy[res["hits"]].mean())
        return res
