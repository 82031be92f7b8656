"""bench/augment_db.py: the mirrored and time-warped copies of the scaling benchmark."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from mocap_fixtures import write_performer

from sparsemocap.database import MotionDatabase, build_database

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from augment_db import COPIES, augmented, first_rows
from sparsemocap.augmentation import mirror_permutation


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> MotionDatabase:
    root = tmp_path_factory.mktemp("corpus")
    write_performer(root, "aa", "walk", takes=2, n_frames=90)
    return MotionDatabase.open(build_database([root], tmp_path_factory.mktemp("db") / "db").path)


def test_mirror_permutation_swaps_sides():
    names = [
        "lwrist",
        "rwrist",
        "head",
        "Hand_L",
        "Hand_R_end",
        "Hand_L_end",
        "Hips",
        "lhipjoint",
        "rhipjoint",
    ]
    perm = mirror_permutation(names)
    assert [names[i] for i in perm] == [
        "rwrist", "lwrist", "head", "Hand_L", "Hand_L_end", "Hand_R_end", "Hips", "rhipjoint", "lhipjoint"
    ]  # fmt: skip
    assert (perm[perm] == np.arange(len(names))).all()


def test_copies_rows_and_clip_table(db: MotionDatabase):
    n = len(db)
    big = augmented(db, 4 * n)
    assert len(big) == 4 * n
    for name in db.manifest["arrays"]:  # the real frames come first, unchanged
        np.testing.assert_array_equal(big.array(name)[:n], db.array(name), err_msg=name)
    starts = [c.start for c in big.clips]
    assert starts[0] == 0 and sum(c.length for c in big.clips) == 4 * n
    assert all(a.start + a.length == b.start for a, b in zip(big.clips, big.clips[1:]))
    for i, c in enumerate(big.clips):
        assert (big.clip_index[c.start : c.start + c.length] == i).all()
        np.testing.assert_array_equal(big.frame_index[c.start : c.start + c.length], np.arange(c.length))
    # the slow copy (0.8x) is longer than the source clip by 1 / 0.8
    slow = [c for c in big.clips if c.name.endswith("orig-x0.8")]
    assert slow and slow[0].length == int(np.floor((db.clips[0].length - 1) / 0.8 + 1e-9)) + 1
    sub = first_rows(big, n + 10)
    assert len(sub) == n + 10 and sum(c.length for c in sub.clips) == n + 10


def test_mirror_and_warp_physics(db: MotionDatabase):
    """The mirrored copy reflects x and swaps sides; the warped copies scale
    velocities by s and free accelerations by s^2; the specific force stays
    R^T (a - g) with the copy's own orientation."""
    n = len(db)
    big = augmented(db, 10 * n)
    lengths = {}
    for c in big.clips:
        tag = c.name.rsplit("~", 1)[-1]
        lengths.setdefault(tag, []).append(c)
    assert set(lengths) == {f"{'mirror' if m else 'orig'}-x{s:g}" for m, s in COPIES}
    first = lengths["mirror-x1"][0]
    rows = slice(first.start, first.start + first.length)
    src = slice(db.clips[0].start, db.clips[0].start + db.clips[0].length)
    perm = mirror_permutation(db.site_names)
    pos = db.site_positions[src][:, perm]
    np.testing.assert_allclose(big.site_positions[rows][..., 0], -pos[..., 0], atol=1e-6)
    np.testing.assert_allclose(big.site_positions[rows][..., 1:], pos[..., 1:], atol=1e-6)
    np.testing.assert_allclose(big.root_yaw_rate[rows], -db.root_yaw_rate[src], atol=1e-6)
    # specific force = R^T (free + (0, 9.81, 0)) holds in the source, so it must hold in every copy
    for tag, clips in lengths.items():
        c = clips[0]
        r = slice(c.start, c.start + c.length)
        q = big.site_orientations[r].astype(np.float64)
        free = big.free_accelerations[r].astype(np.float64) + np.array([0.0, 9.81, 0.0])
        u, w = -q[..., :3], q[..., 3:4]
        t = 2.0 * np.cross(u, free)
        expect = free + w * t + np.cross(u, t)
        q0 = db.site_orientations[src].astype(np.float64)
        f0 = db.free_accelerations[src].astype(np.float64) + np.array([0.0, 9.81, 0.0])
        u0, w0 = -q0[..., :3], q0[..., 3:4]
        t0 = 2.0 * np.cross(u0, f0)
        src_err = np.abs(db.accelerations[src] - (f0 + w0 * t0 + np.cross(u0, t0))).max()
        err = np.abs(big.accelerations[r] - expect).max()
        assert err <= 3 * src_err + 1e-3, tag
