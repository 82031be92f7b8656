"""bench/accuracy/prefer_real.py: the augmented copies' k-NN distances penalised
(docs/accuracy.md, section (r)), on a small real HDM05 LOTO fold."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench" / "accuracy"))
import harness
from augment import AugmentedFold, augment_fold
from locreg import LocReg
from prefer_real import PreferReal, copy_rows_mask, penalise_hits

K = 64


def test_penalise_hits_reranks_and_cuts():
    idx = np.array([[0, 5, 1, 6], [6, 7, 2, 3]])
    dist = np.array([[1.0, 1.5, 2.0, 2.1], [0.5, 0.6, 1.0, 3.0]], np.float32)
    is_copy = np.arange(8) >= 4
    i, d = penalise_hits(idx, dist, is_copy, 1.0, 1.0, 3)
    np.testing.assert_array_equal(i, [[0, 1, 5], [2, 6, 7]])
    np.testing.assert_allclose(d, [[1.0, 2.0, 2.5], [1.0, 1.5, 1.6]])
    i, d = penalise_hits(idx, dist, is_copy, 0.0, 2.0, 4)
    np.testing.assert_array_equal(i, [[0, 1, 5, 6], [6, 2, 7, 3]])  # a tie keeps the search order
    np.testing.assert_allclose(d, [[1.0, 2.0, 3.0, 4.2], [1.0, 1.0, 1.2, 3.0]])
    i, d = penalise_hits(idx, dist, is_copy, 0.0, 1.0, 4)  # no penalty: the search's hits
    np.testing.assert_array_equal(i, idx)
    np.testing.assert_array_equal(d, dist)


@pytest.fixture(scope="module")
def loto(hdm05_small4):
    """The small four-class database as a LOTO fold, one of its own takes
    held out, without and with mirrored copies."""
    db, _ = hdm05_small4
    files = [Path(db.clips[0].source)]
    takes = harness._prepare(db, files)
    base = harness.Fold("all", "loto", db, takes)
    fold = augment_fold(base, (), mirror=True)
    assert isinstance(fold, AugmentedFold)
    return base, fold, takes[0]


@pytest.mark.slow
def test_penalty_on_a_real_loto_fold(loto):
    """Copy rows are exactly the rows after the real ones; no penalty = LocReg
    itself; a penalty changes only the copies' distances (same hits) and the
    output; a huge penalty with every row queried leaves only real hits and
    gives the unaugmented fold's output (the real rows' search, graph and blend)."""
    base, fold, take = loto
    n_real = base.db.n_frames
    mask = copy_rows_mask(fold)
    assert mask.shape == (fold.db.n_frames,) and fold.db.n_frames == 2 * n_real
    assert not mask[:n_real].any() and mask[n_real:].all()
    assert not copy_rows_mask(base).any()
    rows = fold.rows_for(take)
    np.testing.assert_array_equal(rows[rows < n_real], base.rows_for(take))

    def run(variant, f):
        variant.prepare_fold(f)
        r = f.rows_for(take)
        raw, q, idx, dist = variant.search(f, take, r)
        out, _ = variant.loop(np.asarray(q, dtype=np.float64), raw, idx, dist)
        return out, idx, dist

    plain, idx0, dist0 = run(LocReg(scorer="kernel", k=K), fold)
    same, idx1, dist1 = run(PreferReal(scorer="kernel", k=K), fold)
    np.testing.assert_array_equal(same, plain)
    assert mask[idx0].mean() > 0.2  # the mirrored copies do take hit slots

    pen, idx2, dist2 = run(PreferReal(scorer="kernel", k=K, copy_cost=2.0), fold)
    np.testing.assert_array_equal(np.sort(idx2, axis=1), np.sort(idx0, axis=1))
    d0 = {(t, int(i)): float(d) for t in range(len(idx0)) for i, d in zip(idx0[t], dist0[t])}
    for t in (0, len(idx2) // 2, len(idx2) - 1):
        for i, d in zip(idx2[t], dist2[t]):
            assert d == pytest.approx(d0[(t, int(i))] + (2.0 if mask[i] else 0.0), abs=1e-5)
        assert np.all(np.diff(dist2[t]) >= 0)
    assert not np.allclose(pen, plain, atol=1e-3)
    assert np.isin(idx2, rows).all()  # the LOTO exclusion holds for the penalised hits

    huge = PreferReal(scorer="kernel", k=K, copy_cost=1e4, copy_query=rows.size)
    real_only, idx3, _ = run(huge, fold)
    assert not mask[idx3].any()
    unaug, idx4, _ = run(LocReg(scorer="kernel", k=K), base)
    np.testing.assert_array_equal(np.sort(idx3, axis=1), np.sort(idx4, axis=1))
    np.testing.assert_allclose(real_only, unaug, rtol=0, atol=1e-9)


def test_options_checked():
    with pytest.raises(ValueError, match="copy_cost"):
        PreferReal(copy_cost=-1)
    with pytest.raises(ValueError, match="copy_scale"):
        PreferReal(copy_scale=0.5)
    with pytest.raises(ValueError, match="copy_query"):
        PreferReal(k=512, copy_query=100)
