"""bench/accuracy/limbs.py: a separate k-NN search per limb (issue 10,
section (q) of docs/accuracy.md)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench" / "accuracy"))
from limbs import LIMBS, Limbs, blend_frames, global_orientations, slerp_towards
from locreg import LocReg

# the orientation setting of docs/accuracy.md (l) / (n): W4 and the orientation-block correction
W4O = dict(
    sensor_weights=[1, 1, 2, 2],
    ori_weight=20,
    window=4,
    lr_feats="ori",
    lr_lam=3,
    n_paths=128,
    lr_pool=128,
    lr_sigma=12,
    lr_maha=3,
)


def test_blend_and_slerp_helpers():
    rng = np.random.default_rng(0)
    q = Rotation.random(3 * 5 * 2, random_state=1).as_quat().reshape(3, 5, 2, 4)
    w = rng.random((3, 5))
    w /= w.sum(axis=1, keepdims=True)
    flipped = q.copy()
    flipped[:, 1:3] *= -1.0  # the sign of a quaternion does not matter
    np.testing.assert_allclose(blend_frames(flipped, w), blend_frames(q, w), atol=1e-12)
    one = np.zeros((3, 5))
    one[:, 2] = 1.0
    np.testing.assert_allclose(np.abs(np.sum(blend_frames(q, one) * q[:, 2], axis=-1)), 1.0, atol=1e-12)
    a, b = q[:, 0], q[:, 1]
    np.testing.assert_array_equal(slerp_towards(a, b, 0.0), a)
    np.testing.assert_array_equal(slerp_towards(a, b, 1.0), b)
    half = slerp_towards(a, b, 0.5)
    ang = Rotation.from_quat(a.reshape(-1, 4)).inv() * Rotation.from_quat(half.reshape(-1, 4))
    full = Rotation.from_quat(a.reshape(-1, 4)).inv() * Rotation.from_quat(b.reshape(-1, 4))
    np.testing.assert_allclose(ang.magnitude(), 0.5 * full.magnitude(), atol=1e-9)
    # a chain's global orientation is the product of its local rotations
    loc = Rotation.random(4 * 3, random_state=2).as_quat().reshape(4, 3, 4)
    g = global_orientations(loc, [-1, 0, 1])
    ref = Rotation.from_quat(loc[:, 0]) * Rotation.from_quat(loc[:, 1]) * Rotation.from_quat(loc[:, 2])
    np.testing.assert_allclose(np.abs(np.sum(g[:, 2] * ref.as_quat(), axis=-1)), 1.0, atol=1e-12)


def test_bad_options():
    with pytest.raises(ValueError, match="limb_anchor"):
        Limbs(limb_anchor="world")
    with pytest.raises(ValueError, match="limb_set"):
        Limbs(limb_set="hands")
    with pytest.raises(ValueError, match="limb_lr_blocks"):
        Limbs(limb_lr_blocks="raw")


@pytest.mark.slow
def test_per_limb_search_on_a_real_hdm05_fold(hdm05_small4):
    """bk's and dg's takes of four classes as the database, bd's squat as the
    test take, with orientations: ``limb_mix`` 0 is LocReg's output exactly;
    each limb's hits are the exact nearest rows of the limb's own feature
    columns; ``limb_set=arms`` changes the arms only; with one effective hit
    and ``limb_anchor=heading`` the humerus' orientation in the heading frame
    is the hit's; the per-limb variant runs through the harness's score with
    its oracles and changes the error."""
    import harness

    from sparsemocap.database import clip_arrays
    from sparsemocap.mocap_files import load_motion

    db, tests = hdm05_small4
    files = [p for p in tests if "squat" in p.name][:1]
    takes = harness.prepare_fold_takes(harness.Fold("bd", "lopo", db, []), files)
    take = takes[0]
    arr = clip_arrays(load_motion(take.source), fps=db.fps, step=db.manifest.get("sensor_step"))
    take.orientations = np.asarray(arr.arrays["site_orientations"], dtype=np.float64)
    fold = harness.Fold("bd", "lopo", db, takes)
    assert take.n_frames > 30

    def run(cls, **opts):
        v = cls(**W4O, **opts)
        v.prepare_fold(fold)
        return v, v.run_take(fold, take, None)

    _, base = run(LocReg)
    _, off = run(Limbs, limb_mix=0.0)
    np.testing.assert_allclose(off["rotations"], base["rotations"], rtol=0, atol=1e-12)

    v, arms = run(Limbs, limb_k=64, limb_set="arms", limb_ctx=0.25, limb_sigma=6)
    parts = v.rot_parts
    for p in ("lleg", "rleg", "trunk"):
        np.testing.assert_allclose(v.pre_rot[:, parts[p]], v.body_rot[:, parts[p]], atol=1e-12)
    for p in ("larm", "rarm"):
        assert not np.allclose(v.pre_rot[:, parts[p]], v.body_rot[:, parts[p]], atol=1e-3), p
    # the limb's hits: the nearest rows of its own columns (brute force), at the right distances
    raw, q, _, _ = v.search(fold, take, None)
    q = np.asarray(q, dtype=np.float64)
    for limb in LIMBS:
        feats = v.feats[:, v.limb_cols[limb]].astype(np.float64) * v.limb_scale[limb]
        ql = q[:, v.limb_cols[limb]] * v.limb_scale[limb]
        idx, dist = v.limb_search(limb, q, None)
        for t in (0, take.n_frames // 2, take.n_frames - 1):
            d = np.linalg.norm(feats - ql[t], axis=1)
            np.testing.assert_allclose(np.sort(d)[:64], dist[t], rtol=1e-4, atol=1e-4)
            np.testing.assert_allclose(d[idx[t]], dist[t], rtol=1e-4, atol=1e-4)
    assert v.limb_cols["larm"].size == v.feats.shape[1]  # with context: every column, the others scaled
    v0, _ = run(Limbs, limb_k=16, limb_ctx=0.0, limb_sigma=6)
    # without context the arm's columns are the wrist's own: readings, two low-passes, orientation
    assert v0.limb_cols["larm"].size == 3 * 3 + 9

    # heading anchor, one effective hit: the humerus' heading-frame orientation is the hit's
    v, _ = run(Limbs, limb_k=8, limb_sigma=1e-6, limb_anchor="heading", limb_ctx=0.25)
    g_out = global_orientations(v.pre_rot, v.parents)
    glob = global_orientations(v.rot, v.parents)
    for limb in LIMBS:
        a = v.anchor[limb]
        hit = v.limb_hits[limb][:, 0]
        np.testing.assert_allclose(np.abs(np.sum(g_out[:, a] * glob[hit, a], axis=-1)), 1.0, atol=1e-9)

    # through the harness's score, with the oracles
    res = harness.score(
        Limbs(
            **W4O, limb_k=64, limb_anchor="heading", limb_ctx=0.5, limb_sigma=6, limb_lr=3, track_limbs=True
        ),
        "lopo",
        "full",
        [fold],
        log=lambda *a: None,
    )
    ref = harness.score(LocReg(**W4O), "lopo", "full", [fold], log=lambda *a: None)
    assert np.isfinite(res["rms_cm"]) and abs(res["rms_cm"] - ref["rms_cm"]) > 0.01
    assert 0 < res["limb_own_best_cm"] <= res["limb_est_cm"]
    assert 0 < res["limb_own_fk_cm"] <= res["limb_est_cm"] + 1e-9
    assert res["limb_body_best_cm"] > 0 and res["limb_bodypose_cm"] > 0
    assert res["body_unfiltered_cm"] == pytest.approx(ref["corr_unfiltered_cm"], abs=1e-9)
