"""bench/accuracy/augment.py: time-warped and mirrored copies of a fold database
for the accuracy harness (docs/accuracy.md, section (m)), on real HDM05 takes."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench" / "accuracy"))
import harness
from augment import AugmentedFold, augment_database, clip_skeletons, parse_speeds

from sparsemocap.augmentation import copies_of, mirror_permutation
from sparsemocap.augmentation import rest_alignments as bone_alignments
from sparsemocap.database import MotionDatabase, build_database
from sparsemocap.evaluation.metrics import heading_frame_positions
from sparsemocap.forward_kinematics import forward_kinematics

M = np.array([-1.0, 1.0, 1.0])
G = np.array([0.0, -9.81, 0.0])


@pytest.fixture(scope="module")
def db(hdm05_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> MotionDatabase:
    """Six real takes of three performers (squats and kicks)."""
    files = []
    for cls in ("squat1Reps", "kickLFront1Reps"):
        for perf in ("bd", "bk", "dg"):
            files += sorted((hdm05_dir / "amc" / cls).glob(f"HDM_{perf}_*.amc"))[:1]
    path = tmp_path_factory.mktemp("augment") / "db"
    return build_database(files, path, jobs=1)


def test_options():
    assert parse_speeds("0.8,1.25") == (0.8, 1.25)
    assert parse_speeds([0.9, 1.1]) == (0.9, 1.1)
    assert parse_speeds(1.1) == (1.1,)
    assert parse_speeds(None) == () and parse_speeds(0) == ()
    assert copies_of((0.8, 1.25), False) == [(False, 0.8), (False, 1.25)]
    assert copies_of((0.8,), True) == [(False, 0.8), (True, 1.0), (True, 0.8)]
    assert copies_of((), False) == []


def test_warped_copies_on_hdm05(db: MotionDatabase):
    """Real rows first and unchanged; each copy's clips as long as the warp says;
    velocities times s, free accelerations times s^2 where the copy samples a
    source frame exactly; the specific force R^T (a - g) of the copy's own orientation."""
    aug, source_clip = augment_database(db, (0.8, 1.25))
    n, nc = len(db), len(db.clips)
    for name in db.manifest["arrays"]:
        np.testing.assert_array_equal(aug.array(name)[:n], db.array(name), err_msg=name)
    assert len(aug.clips) == 3 * nc
    np.testing.assert_array_equal(source_clip, np.tile(np.arange(nc), 3))
    for k, s in enumerate((0.8, 1.25), start=1):
        for i, c in enumerate(db.clips):
            copy = aug.clips[k * nc + i]
            assert copy.source == c.source and copy.name == f"{c.name}~orig-x{s:g}"
            assert copy.length == int(np.floor((c.length - 1) / s + 1e-9)) + 1
            # copy frame t' samples source frame s t': whole source frames at t' = 4 m (0.8 -> 3.2 no; 1.25 -> 5)
            step = 5 if s == 0.8 else 4  # 0.8 * 5 = 4, 1.25 * 4 = 5
            tp = np.arange(0, copy.length, step)
            ts = np.rint(tp * s).astype(int)
            a_copy = aug.free_accelerations[copy.start + tp].astype(np.float64)
            a_src = db.free_accelerations[c.start + ts].astype(np.float64)
            np.testing.assert_allclose(a_copy, s * s * a_src, rtol=1e-4, atol=1e-4)
            v_copy = aug.root_velocity[copy.start + tp].astype(np.float64)
            np.testing.assert_allclose(v_copy, s * db.root_velocity[c.start + ts], rtol=1e-4, atol=1e-5)
        rows = slice(
            aug.clips[k * nc].start, aug.clips[k * nc + nc - 1].start + aug.clips[k * nc + nc - 1].length
        )
        q = aug.site_orientations[rows].astype(np.float64)
        f = aug.free_accelerations[rows].astype(np.float64) - G
        u, w = -q[..., :3], q[..., 3:4]
        t = 2.0 * np.cross(u, f)
        np.testing.assert_allclose(aug.accelerations[rows], f + w * t + np.cross(u, t), atol=2e-3)
    # a fast copy really is faster: its largest free accelerations are s^2 times larger
    big = np.percentile(np.abs(db.free_accelerations), 99)
    fast = aug.free_accelerations[aug.clips[2 * nc].start :]
    assert np.percentile(np.abs(fast), 99) > 1.4 * big


def test_mirror_matches_reflected_joint_positions_on_hdm05(db: MotionDatabase):
    """FK of a mirrored copy's rotations on the clip's own ASF skeleton points
    every bone along the reflection of the source's mirror bone; the plain
    reflection M R M does not on HDM05 (its rest skeleton is not symmetric)."""
    aug, _ = augment_database(db, (), mirror=True)
    plain, _ = augment_database(db, (), mirror=True, fix_mirror=False)
    n = len(db)
    perm = mirror_permutation(db.skeleton.names)
    skeletons = clip_skeletons(db)
    assert len({sk.offsets.tobytes() for sk in skeletons}) == 3  # bd, bk, dg: each clip its own ASF
    worst_fixed, worst_plain, mean_fixed, mean_plain = 0.0, 0.0, [], []
    for c, sk in zip(db.clips, skeletons, strict=True):
        rows = np.arange(c.start, c.start + c.length)
        src = forward_kinematics(sk, np.asarray(db.rotations[rows], np.float64)).positions
        want = src[:, perm] * M  # the reflected pose, node j at the mirror node's reflected place
        parents = np.asarray(sk.parents)
        bones = [j for j in range(1, len(parents)) if np.linalg.norm(sk.offsets[j]) > 1e-6]
        for arr, kind in ((aug, "fixed"), (plain, "plain")):
            got = forward_kinematics(sk, np.asarray(arr.rotations[n + rows], np.float64)).positions
            # root rotations: M R M with world heading -> reflected about the world's x
            b_got = got[:, bones] - got[:, parents[bones]]
            b_want = want[:, bones] - want[:, parents[bones]]
            cos = (
                np.sum(b_got * b_want, -1) / np.linalg.norm(b_got, axis=-1) / np.linalg.norm(b_want, axis=-1)
            )
            deg = np.degrees(np.arccos(np.clip(cos, -1, 1))).max()
            hf_got = heading_frame_positions(sk, np.asarray(arr.rotations[n + rows], np.float64))
            hf_want = heading_frame_positions(sk, np.asarray(db.rotations[rows], np.float64))[:, perm] * M
            err = np.linalg.norm(hf_got - hf_want, axis=-1).mean()
            if kind == "fixed":
                worst_fixed = max(worst_fixed, deg)
                mean_fixed.append(err)
            else:
                worst_plain = max(worst_plain, deg)
                mean_plain.append(err)
    assert worst_fixed < 0.05, worst_fixed
    assert worst_plain > 10.0, worst_plain  # the neck's rest bone leans by ~14-29 degrees
    assert np.mean(mean_fixed) < 0.75 * np.mean(mean_plain)
    # the four used sensors' bones (radius, tibia) need (almost) no turn: their orientations stay right
    for sk in skeletons:
        align = bone_alignments(sk, perm)
        for j in ("lradius", "rradius", "ltibia", "rtibia"):
            w = abs(align[db.skeleton.names.index(j), 3])
            assert np.degrees(2 * np.arccos(min(1.0, w))) < 0.5, j
        assert np.degrees(2 * np.arccos(np.abs(align[:, 3]).min())) > 5  # not symmetric: some bone turns
    # the mirrored site arrays: x negated, sides swapped
    sp = mirror_permutation(db.site_names)
    np.testing.assert_allclose(aug.site_positions[n:], db.site_positions[:][:, sp] * M, atol=1e-6)


def test_loto_exclusion_removes_every_copy(db: MotionDatabase):
    """Under LOTO the take's own clip and every copy made from it leave the search;
    nothing else does.  LOPO: every row."""
    aug, source_clip = augment_database(db, (0.8, 1.25), mirror=True)
    assert len(aug.clips) == 6 * len(db.clips)
    base = harness.Fold("all", "loto", db, [])
    fold = AugmentedFold(base, aug, source_clip)
    clip_index = np.asarray(aug.clip_index)
    for i, c in enumerate(db.clips):
        take = SimpleNamespace(name=c.name, source=str(Path(c.source).resolve()))
        rows = fold.rows_for(take)
        gone = np.setdiff1d(np.arange(len(aug)), rows)
        own = np.flatnonzero(source_clip == i)
        assert own.size == 6
        np.testing.assert_array_equal(np.unique(clip_index[gone]), own)
        assert gone.size == sum(aug.clips[j].length for j in own)
        # the real fold leaves out only the real clip
        assert np.setdiff1d(np.arange(len(db)), base.rows_for(take)).size == c.length
    assert AugmentedFold(harness.Fold("x", "lopo", db, []), aug, source_clip).rows_for(take) is None
