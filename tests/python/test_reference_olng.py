"""bench/reference_olng.py (plain NumPy/SciPy) gives the same paths as the C++ core."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from sparsemocap import _core

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from reference_olng import ReferenceGraph, ReferenceOnline


def small_database(seed: int = 0, clips: int = 6, length: int = 150, sensors: int = 2):
    """Smooth random-walk features of a few clips, and the per-frame arrays the graph needs."""
    rng = np.random.default_rng(seed)
    n = clips * length
    feats = np.cumsum(rng.normal(0, 0.4, size=(n, 3 * sensors)), axis=0).astype(np.float32)
    clip_index = np.repeat(np.arange(clips, dtype=np.int32), length)
    quat = np.zeros((n, sensors, 4), np.float32)
    quat[..., 3] = 1.0
    kin = dict(
        site_positions=np.zeros((n, sensors, 3), np.float32),
        site_orientations=quat,
        root_velocity=np.zeros((n, 3), np.float32),
        root_height=np.ones(n, np.float32),
        root_yaw_rate=np.zeros(n, np.float32),
    )
    return feats, clip_index, kin


def core_graph(clip_index, kin, window, max_step, n_paths):
    return _core.NeighbourhoodGraph(
        clip_index,
        kin["site_positions"],
        kin["site_orientations"],
        kin["root_velocity"],
        kin["root_height"],
        kin["root_yaw_rate"],
        30.0,
        [0, 1],
        window=window,
        max_step=max_step,
        n_paths=n_paths,
        accel_edges=False,
    )


@pytest.mark.parametrize(("window", "max_step", "k"), [(8, 2, 32), (4, 1, 16), (3, 3, 64)])
def test_same_paths_as_core(window, max_step, k):
    feats, clip_index, kin = small_database()
    tree = _core.KdTree(feats)
    ref = ReferenceGraph(clip_index, window=window, max_step=max_step, n_paths=8)
    core = core_graph(clip_index, kin, window, max_step, 8)
    # A query stream: a database clip replayed with noise, then a jump to another clip.
    rng = np.random.default_rng(1)
    stream = np.concatenate([feats[200:260], feats[610:650]]) + rng.normal(
        0, 0.05, size=(100, feats.shape[1])
    )
    checked_long = 0
    for q in stream.astype(np.float32):
        idx, dist = tree.query(q, k)
        a = ref.push(idx, dist)
        b = core.push(idx, dist)
        assert len(a) == len(b)
        for pa, pb in zip(a, b, strict=True):
            np.testing.assert_array_equal(pa.nodes, np.asarray(pb.nodes))
            assert pa.length == pb.length and pa.slot == pb.slot
            assert pa.reaches_min_path == pb.reaches_min_path
            assert pa.cost == pytest.approx(pb.cost, rel=1e-12)
        checked_long += a[0].length == window
    assert checked_long > 50  # the windows did fill: full paths (dropping nodes) were compared


def test_reference_search_is_exact():
    feats, clip_index, _ = small_database(seed=3)
    online = ReferenceOnline(feats, clip_index, k=16, window=4)
    q = feats[300] + 0.01
    paths = online.push(q)
    d, i = online.tree.query(q.astype(np.float64), k=16)
    tree_i, tree_d = _core.KdTree(feats).query(q, 16)
    np.testing.assert_allclose(np.sort(d), tree_d, rtol=1e-5)
    assert set(i.tolist()) == set(tree_i.tolist())
    assert paths and paths[0].length == 1  # the first frame: single-node paths
