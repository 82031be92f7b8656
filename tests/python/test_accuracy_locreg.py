"""bench/accuracy/locreg.py: local linear regression over the blend's candidates
(issue 10, section (l) of docs/accuracy.md)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench" / "accuracy"))
from locreg import LocReg, quat_exp, quat_log, quat_mul, ridge_correction, robust_correction


def test_quaternion_log_and_exp_against_scipy():
    rng = np.random.default_rng(0)
    r = Rotation.random(200, random_state=1)
    q = r.as_quat()
    q[::2] *= -1.0  # either sign of the same rotation
    np.testing.assert_allclose(quat_log(q), r.as_rotvec(), atol=1e-10)
    v = rng.normal(0, 0.8, size=(50, 3))
    np.testing.assert_allclose(quat_exp(v), Rotation.from_rotvec(v).as_quat(), atol=1e-12)
    a, b = Rotation.random(20, random_state=2), Rotation.random(20, random_state=3)
    np.testing.assert_allclose(
        np.abs(np.sum(quat_mul(a.as_quat(), b.as_quat()) * (a * b).as_quat(), axis=1)), 1.0, atol=1e-12
    )
    np.testing.assert_array_equal(quat_exp(np.zeros((2, 3))), [[0, 0, 0, 1.0]] * 2)


def test_ridge_recovers_a_known_linear_map():
    """Candidates whose outputs are an exact linear function of their features:
    the fit's slope is the map and its value at the query (x = 0) is the
    intercept, which the weighted mean misses by x_bar B (the averaging bias)."""
    rng = np.random.default_rng(4)
    p, d, m = 64, 6, 9
    b_true = rng.normal(size=(d, m))
    a_true = rng.normal(size=m)
    x = rng.normal(0.5, 1.0, size=(p, d))  # the candidates lie off the query on one side
    y = a_true + x @ b_true
    w = rng.random(p) ** 2
    w /= w.sum()
    b, corr = ridge_correction(x, y, w, lam=1e-9)
    np.testing.assert_allclose(b, b_true, atol=1e-6)
    ybar = w @ y
    assert np.linalg.norm(ybar - a_true) > 1.0  # the kernel average is biased here
    np.testing.assert_allclose(ybar + corr, a_true, atol=1e-6)
    # every principal direction kept: the same fit
    b2, corr2 = ridge_correction(x, y, w, lam=1e-9, pcs=d)
    np.testing.assert_allclose(b2, b_true, atol=1e-6)
    # fewer directions: a map that only acts along the first principal direction is still recovered
    xc = x - w @ x
    evecs = np.linalg.eigh(xc.T @ (xc * w[:, None]))[1]
    top = evecs[:, -1]
    y1 = a_true + np.outer(x @ top, rng.normal(size=m))
    b1, c1 = ridge_correction(x, y1, w, lam=1e-9, pcs=1)
    np.testing.assert_allclose(w @ y1 + c1, a_true, atol=1e-6)
    # strong ridge: no correction
    _, c3 = ridge_correction(x, y, w, lam=1e12)
    assert np.abs(c3).max() < 1e-8
    # a correction evaluated from another point: minus that point times B
    at = rng.normal(size=d)
    np.testing.assert_allclose(ridge_correction(x, y, w, lam=1e-9, x_at=at)[1], -at @ b_true, atol=1e-6)


def test_robust_correction_options():
    """Session 7's fit: with its options off it is ridge_correction; the
    sample-size ridge and the fallbacks shrink the correction; the Cauchy
    refit ignores a gross outlier that pulls the plain fit; all output
    principal directions keep the correction, one keeps its projection."""
    rng = np.random.default_rng(5)
    p, d, m = 80, 5, 7
    b_true = rng.normal(size=(d, m))
    x = rng.normal(0.4, 1.0, size=(p, d))
    y = 0.3 + x @ b_true + rng.normal(0, 0.01, size=(p, m))
    w = rng.random(p) + 0.5
    w /= w.sum()
    at = w @ x
    ref = ridge_correction(x, y, w, lam=0.01, x_at=at)[1]
    corr, st = robust_correction(x, y, w, 0.01, at)
    np.testing.assert_allclose(corr, ref, atol=1e-12)
    assert st["factor"] == 1.0 and abs(st["neff"] - 1.0 / np.sum(w * w)) < 1e-9 and st["maha"] > 0
    # the ridge grows with D / n_eff: a smaller correction
    c_neff = robust_correction(x, y, w, 0.01, at, neff_c=2000.0)[0]
    assert np.linalg.norm(c_neff) < 0.9 * np.linalg.norm(ref)
    # too few effective candidates for the dimension: scaled back towards the blend
    c_min, st = robust_correction(x, y, w, 0.01, at, min_neff=4 * p / d)
    assert st["factor"] < 0.3 and np.allclose(c_min, st["factor"] * ref)
    c_maha, st = robust_correction(x, y, w, 0.01, at, maha=0.5 * st["maha"])
    assert abs(st["factor"] - 0.5) < 1e-12 and np.allclose(c_maha, 0.5 * ref)
    # a gross outlier with a large weight
    y_out = y.copy()
    y_out[0] += 40.0
    w_out = w.copy()
    w_out[0] = 0.2
    w_out /= w_out.sum()
    plain = robust_correction(x, y_out, w_out, 1e-6, at)[0]
    irls = robust_correction(x, y_out, w_out, 1e-6, at, irls_c=1.0, irls_n=3)[0]
    truth = -at @ b_true
    assert np.linalg.norm(irls - truth) < 0.2 * np.linalg.norm(plain - truth)
    np.testing.assert_allclose(robust_correction(x, y, w, 0.01, at, ypcs=m)[0], ref, atol=1e-12)
    one = robust_correction(x, y, w, 0.01, at, ypcs=1)[0]
    assert np.linalg.norm(one) < np.linalg.norm(ref) + 1e-12


@pytest.mark.slow
def test_strong_ridge_is_the_kernel_blend_on_a_real_fold_take(hdm05_db_without_bd: Path, hdm05_dir: Path):
    """On the LOPO fold without bd and one of bd's takes: with lr_lam -> infinity the
    variant's output is the kernel blend (scorer=kernel, the Reconstructor's
    defaults) to 1e-9; with a finite ridge it is not, and the correction is
    a few degrees; the per-limb and principal-direction settings run."""
    import harness

    from sparsemocap.database import MotionDatabase

    db = MotionDatabase.open(hdm05_db_without_bd, verify=False)
    files = sorted((hdm05_dir / "amc" / "kickLFront1Reps").glob("HDM_bd_*.amc"))[:1]
    takes = harness._prepare(db, files)
    fold = harness.Fold("bd", "lopo", db, takes)
    take = takes[0]
    outs = {}
    for name, opts in {
        "kernel": dict(scorer="kernel"),
        "inf": dict(lr_lam=1e12),
        "lam3": dict(lr_lam=3.0),
        "limbs": dict(lr_lam=3.0, lr_parts="limbs", lr_pcs=4),
        # session 7: the general path with its options neutral, the older path nodes, the robust fit
        "neutral": dict(lr_lam=3.0, lr_neff=1e-15),
        "lags": dict(lr_lam=3.0, lr_lags=4, lr_lagmode="stack"),
        "lagmean": dict(lr_lam=3.0, lr_lags=8, lr_lagmode="mean", lr_lag_blocks="raw"),
        "robust": dict(
            lr_lam=3.0, n_paths=128, lr_pool=128, lr_sigma=12, lr_irls=1.0, lr_neff=1.0, lr_maha=3.0
        ),
    }.items():
        v = LocReg(**opts)
        v.prepare_fold(fold)
        raw, q, idx, dist = v.search(fold, take, None)
        outs[name], _ = v.loop(np.asarray(q, dtype=np.float64), raw, idx, dist)
        if name == "lam3":
            corr_deg = np.degrees(np.mean(v.corr_norm))
    assert take.n_frames > 30
    np.testing.assert_allclose(outs["inf"], outs["kernel"], rtol=0, atol=1e-9)
    diff = np.degrees(
        np.linalg.norm(quat_log(quat_mul(outs["kernel"] * [-1, -1, -1, 1.0], outs["lam3"])), axis=-1)
    )
    assert diff.mean() > 0.5, diff.mean()
    assert 0.5 < corr_deg < 30.0, corr_deg
    assert np.all(np.isfinite(outs["limbs"]))
    assert not np.allclose(outs["limbs"], outs["kernel"], atol=1e-3)
    np.testing.assert_allclose(outs["neutral"], outs["lam3"], rtol=0, atol=1e-9)
    for name in ("lags", "lagmean", "robust"):
        assert np.all(np.isfinite(outs[name])), name
        assert not np.allclose(outs[name], outs["lam3"], atol=1e-3), name
