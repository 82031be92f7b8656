"""bench/reference_olng.py (plain NumPy/SciPy) gives the same paths as the C++ core."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from sparsemocap import _core

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from reference_olng import AccelModel, Kinematics, ReferenceGraph, ReferenceOnline, lowpass_features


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


def core_graph(clip_index, kin, window, max_step, n_paths, accel_edges=False, **options):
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
        accel_edges=accel_edges,
        **options,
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


def moving_kinematics(seed: int, n: int, sensors: int) -> dict:
    """Non-trivial sensor kinematics: wandering sites, turning sensors, a walking, turning root."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, sensors, 4)).astype(np.float32)
    return dict(
        site_positions=np.cumsum(rng.normal(0, 0.01, size=(n, sensors, 3)), axis=0).astype(np.float32),
        site_orientations=q,  # not unit: both sides normalise
        root_velocity=rng.normal(0, 1.0, size=(n, 3)).astype(np.float32),
        root_height=(1.0 + 0.05 * rng.normal(size=n)).astype(np.float32),
        root_yaw_rate=rng.normal(0, 1.0, size=n).astype(np.float32),
    )


def reference_accel(clip_index, kin, stencil="central", weights=None):
    return AccelModel(Kinematics(fps=30.0, **kin), clip_index, [0, 1], weights, stencil)


@pytest.mark.parametrize("stencil", ["central", "backward"])
def test_accel_model_matches_core(stencil):
    """The direct all-pairs re-simulation gives the core's specific force and distance."""
    _, clip_index, _ = small_database()
    kin = moving_kinematics(5, len(clip_index), 2)
    model = reference_accel(clip_index, kin, stencil, weights=[1.0, 2.0])
    core = core_graph(clip_index, kin, 4, 2, 4, accel_edges=True, stencil=stencil, weights=[1.0, 2.0])
    rng = np.random.default_rng(2)
    i = np.r_[0, 150, rng.integers(0, len(clip_index), 20)]  # clip starts: pred(i) = i
    j = rng.integers(0, len(clip_index), 15)
    f = model.specific_force(i, j)
    measured = rng.normal(0, 5, 6).astype(np.float32)
    d = model.distances(i, j, measured)
    for a, ia in enumerate(i):
        for b, jb in enumerate(j):
            np.testing.assert_allclose(f[a, b], core.specific_force(int(ia), int(jb)), rtol=1e-5, atol=1e-3)
            assert d[a, b] == pytest.approx(
                core.reconstruction_distance(int(ia), int(jb), measured), rel=1e-5
            )


@pytest.mark.parametrize(
    ("window", "max_step", "k", "trigger", "stencil"),
    [
        (8, 2, 32, "no_path_reaches_min", "central"),
        (4, 1, 16, "always", "central"),
        (3, 2, 24, "always", "backward"),
    ],
)
def test_same_paths_and_edges_as_core(window, max_step, k, trigger, stencil):
    """With reconstruction edges: the same edges (slot, predecessor, distance) at
    every frame, and every node's best path (all k reported) the same."""
    feats, clip_index, _ = small_database(seed=4)
    kin = moving_kinematics(6, len(clip_index), 2)
    tree = _core.KdTree(feats)
    ref = ReferenceGraph(
        clip_index,
        window=window,
        max_step=max_step,
        n_paths=k,
        accel=reference_accel(clip_index, kin, stencil),
        trigger=trigger,
    )
    core = core_graph(
        clip_index, kin, window, max_step, k, accel_edges=True, trigger=trigger, stencil=stencil
    )
    rng = np.random.default_rng(7)
    # A replayed clip with noise, a jump to another clip, then noise alone (few temporal edges).
    stream = np.concatenate([feats[200:240], feats[610:640], feats[400:430] + rng.normal(0, 1.0, (30, 6))])
    stream = (stream + rng.normal(0, 0.05, size=stream.shape)).astype(np.float32)
    edges = with_edge_paths = 0
    prev_q = stream[0]
    for q in stream:
        idx, dist = tree.query(q, k)
        a = ref.push(idx, dist, q)
        b = core.push(idx, dist, q)
        info = core.last_frame
        assert ref.last.reconstruction_triggered == info["reconstruction_triggered"]
        assert ref.last.reconstructed_edges == info["reconstructed_edges"]
        assert ref.last.temporal_nodes == info["temporal_nodes"]
        assert len(a) == len(b)
        for pa, pb in zip(a, b, strict=True):
            np.testing.assert_array_equal(pa.nodes, np.asarray(pb.nodes))
            assert (pa.length, pa.slot, pa.n_reconstructed) == (pb.length, pb.slot, pb.n_reconstructed)
            assert pa.reaches_min_path == pb.reaches_min_path
            assert pa.cost == pytest.approx(pb.cost, rel=1e-12)
        # Each reconstruction edge: the core's path into that node comes from the
        # same predecessor, and the core scores that transition the same.
        reading = prev_q if stencil == "central" else q
        by_slot = {pb.slot: pb for pb in b}
        for j, (i, d) in ref.last.edges.items():
            if j not in by_slot:  # not reported: shorter than the paths that reach M nodes
                continue
            nodes = np.asarray(by_slot[j].nodes)
            assert nodes[-2] == i
            assert d == pytest.approx(
                core.reconstruction_distance(int(nodes[-2]), int(nodes[-1]), reading), rel=1e-4
            )
            edges += 1
        with_edge_paths += sum(p.n_reconstructed > 0 for p in a)
        prev_q = q
    assert edges > 50 and with_edge_paths > 50  # reconstruction edges were made and compared


def test_lowpass_features_restart_per_clip():
    raw = np.arange(12, dtype=np.float32).reshape(6, 2) ** 2
    clip = np.array([0, 0, 0, 1, 1, 1], np.int32)
    out = lowpass_features(raw, clip, [0.5])
    expect = np.empty_like(raw, dtype=np.float64)
    for r in range(6):
        start = r == 0 or clip[r] != clip[r - 1]
        expect[r] = raw[r] if start else expect[r - 1] + 0.5 * (raw[r] - expect[r - 1])
    np.testing.assert_allclose(out[:, :2], raw)
    np.testing.assert_allclose(out[:, 2:], expect, rtol=1e-6)
