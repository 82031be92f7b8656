"""Properties (hypothesis) across modules: round trips and brute-force references.

* BVH write -> read over the accepted frame-rate range and every length unit;
* resampling: exact on linear signals at any pair of accepted rates, and
  integer up- then down-sampling is the identity;
* the k-d tree equals a brute-force search on database-like features
  (clustered rows, duplicates, per-sensor weights);
* the neighbourhood graph's reported paths equal a brute-force search over
  every temporal path on small cases;
* database write -> open (Python and C++ readers) gives the arrays written,
  bit for bit, on tiny synthetic mocap.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from mocap_fixtures import write_amc, write_asf
from scipy.spatial.transform import Rotation

from sparsemocap import _core
from sparsemocap.bvh import UNITS, read_bvh, write_bvh
from sparsemocap.resample import MAX_FPS, MIN_FPS, resample, resample_vectors, resampled_length
from sparsemocap.skeleton import Motion, Skeleton

SCRATCH = settings(suppress_health_check=[HealthCheck.function_scoped_fixture], deadline=None)

# --------------------------------------------------------------- BVH


def _chain(n: int) -> Skeleton:
    offsets = np.zeros((n + 1, 3))
    offsets[1:, 1] = -0.2
    return Skeleton(
        names=tuple(f"j{k}" for k in range(n)) + (f"j{n - 1}_end",),
        parents=np.arange(-1, n),
        offsets=offsets,
        rotation_orders=tuple("ZXY" if k % 2 else "XYZ" for k in range(n)) + ("",),
        is_end=np.arange(n + 1) == n,
    )


@st.composite
def bvh_motions(draw: st.DrawFn) -> tuple[Motion, str]:
    n_joints, n_frames = draw(st.integers(1, 5)), draw(st.integers(1, 12))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    # Angles away from gimbal lock, so Euler angles are unique.
    angles = rng.uniform(-80, 80, (n_frames, n_joints, 3))
    quats = np.empty((n_frames, n_joints + 1, 4))
    sk = _chain(n_joints)
    for j in range(n_joints):
        quats[:, j] = Rotation.from_euler(sk.rotation_orders[j], angles[:, j], degrees=True).as_quat()
    quats[:, n_joints] = [0, 0, 0, 1]
    fps = draw(st.floats(MIN_FPS, MAX_FPS))
    units = draw(st.sampled_from(sorted(UNITS)))
    return Motion(sk, fps, rng.uniform(-3, 3, (n_frames, 3)), quats, name="p"), units


def _same_rotation(a: np.ndarray, b: np.ndarray, atol: float) -> None:
    dots = np.abs(np.sum(a * b, axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=atol)


@SCRATCH
@given(case=bvh_motions())
def test_bvh_round_trip_any_rate_and_unit(tmp_path: Path, case: tuple[Motion, str]) -> None:
    motion, units = case
    path = tmp_path / "p.bvh"
    write_bvh(motion, path, precision=9, units=units)
    back = read_bvh(path, units=units)
    assert back.skeleton.names == motion.skeleton.names
    # Frame Time is repr(1 / fps), exact; 1 / (1 / fps) may differ from fps in the last bit.
    assert back.fps == pytest.approx(motion.fps, rel=4e-16)
    np.testing.assert_allclose(
        back.root_translation, motion.root_translation, atol=2e-9 * UNITS[units] / 0.01
    )
    np.testing.assert_allclose(back.skeleton.offsets, motion.skeleton.offsets, atol=1e-9)
    _same_rotation(back.rotations, motion.rotations, atol=1e-12)


# --------------------------------------------------------------- resampling


@settings(max_examples=150, deadline=None)
@given(
    n=st.integers(2, 60),
    src=st.floats(MIN_FPS, 2000.0),
    dst=st.floats(MIN_FPS, 2000.0),
    slope=st.floats(-5, 5),
)
def test_resample_vectors_exact_on_linear_signals(n: int, src: float, dst: float, slope: float) -> None:
    t = np.arange(n) / src
    values = np.stack([slope * t, 1.0 - t], axis=1)
    out = resample_vectors(values, src, dst)
    assert len(out) == resampled_length(n, src, dst)
    step = 1.0 if abs(src / dst - 1) <= 1e-5 else src / dst  # equal rates keep every frame
    tk = np.minimum(np.arange(len(out)) * step, n - 1) / src
    np.testing.assert_allclose(out, np.stack([slope * tk, 1.0 - tk], axis=1), atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(2, 30), factor=st.integers(2, 6), fps=st.floats(MIN_FPS, 500.0), seed=st.integers(0, 999)
)
def test_resample_up_then_down_is_identity(n: int, factor: int, fps: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    quats = Rotation.random(n * 2, random_state=seed).as_quat().reshape(n, 2, 4)
    quats[:, 1] = [0, 0, 0, 1]
    m = Motion(_chain(1), fps, rng.normal(size=(n, 3)), quats, name="r")
    back = resample(resample(m, fps * factor), fps)
    assert back.n_frames == n
    np.testing.assert_array_equal(back.rotations, m.rotations)  # source frames are copied
    np.testing.assert_array_equal(back.root_translation, m.root_translation)


# --------------------------------------------------------------- k-d tree


def _brute_knn(rows: np.ndarray, w: np.ndarray, q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    d = np.sqrt((((rows[None].astype(np.float64) - q[:, None]) ** 2) * w).sum(-1))
    order = np.lexsort((np.broadcast_to(np.arange(len(rows)), d.shape), d), axis=-1)[:, :k]
    return order, np.take_along_axis(d, order, axis=1)


@settings(max_examples=80, deadline=None)
@given(
    sensors=st.integers(1, 4),
    clusters=st.integers(1, 6),
    per=st.integers(1, 40),
    dup=st.integers(0, 5),
    seed=st.integers(0, 2**32 - 1),
)
def test_kdtree_equals_brute_force_on_clustered_features(
    sensors: int, clusters: int, per: int, dup: int, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    dim = 3 * sensors
    centres = rng.normal(0, 5, (clusters, dim))
    rows = (
        centres[rng.integers(0, clusters, clusters * per)] + rng.normal(0, 0.3, (clusters * per, dim))
    ).astype(np.float32)
    if dup:
        rows = np.concatenate([rows, rows[rng.integers(0, len(rows), dup)]])  # exact duplicates
    weights = rng.uniform(0.2, 3.0, sensors).astype(np.float32)
    k = int(rng.integers(1, len(rows) + 1))
    q = (centres[rng.integers(0, clusters, 4)] + rng.normal(0, 1.0, (4, dim))).astype(np.float32)
    tree = _core.KdTree(rows, weights, leaf_size=int(rng.integers(1, 20)))
    idx, dist = tree.query(q, k)
    ref_idx, ref_dist = _brute_knn(rows, np.repeat(weights, 3).astype(np.float64), q.astype(np.float64), k)
    np.testing.assert_allclose(dist, ref_dist, rtol=1e-4, atol=1e-4)
    # Indices agree wherever the distance is not (nearly) tied with a neighbour.
    gaps = np.diff(ref_dist, axis=1)
    clear = np.ones_like(ref_dist, dtype=bool)
    clear[:, 1:] &= gaps > 1e-3
    clear[:, :-1] &= gaps > 1e-3
    np.testing.assert_array_equal(idx[clear], ref_idx[clear])


# --------------------------------------------------------------- graph


def _graph_case(draw: st.DrawFn) -> dict:
    n_db = draw(st.integers(8, 30))
    cuts = sorted(draw(st.sets(st.integers(1, n_db - 1), max_size=3)))
    clip = np.zeros(n_db, np.int32)
    for c in cuts:
        clip[c:] += 1
    window = draw(st.integers(3, 6))
    return {
        "clip": clip,
        "window": window,
        "min_path": draw(st.integers(3, window)),
        "max_step": draw(st.integers(1, 3)),
        "k": draw(st.integers(1, 4)),
        "n_paths": draw(st.integers(1, 6)),
        "frames": draw(st.integers(1, window)),  # no node leaves the window: DP == brute force
        "seed": draw(st.integers(0, 2**32 - 1)),
    }


def _columns(case: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    """k distinct hits per frame around a moving frame (many temporal edges), random distances."""
    rng = np.random.default_rng(case["seed"])
    n_db, k = len(case["clip"]), case["k"]
    start = int(rng.integers(0, n_db))
    cols = []
    for t in range(case["frames"]):
        near = np.arange(start + t - 3, start + t + 4) % n_db
        pool = np.unique(np.concatenate([near, rng.integers(0, n_db, 4)]))
        idx = rng.choice(pool, size=min(k, len(pool)), replace=False).astype(np.int64)
        cols.append((idx, rng.uniform(0.01, 2.0, len(idx)).astype(np.float32)))
    return cols


def _brute_best(case: dict, cols: list[tuple[np.ndarray, np.ndarray]]) -> list[tuple[int, float]]:
    """(length, cost) of the best path ending at each node of the last column, by
    enumerating every chain of temporal edges."""
    clip, max_step = case["clip"], case["max_step"]

    def linked(i: int, j: int) -> bool:
        return clip[i] == clip[j] and 1 <= j - i <= max_step

    best = []
    last = len(cols) - 1
    for j_slot, j in enumerate(cols[last][0]):
        options = []
        # every chain ending at (last, j): choose a start column, then one node per column
        for s in range(last + 1):
            for chain in itertools.product(*[range(len(cols[c][0])) for c in range(s, last)]):
                nodes = [int(cols[c][0][slot]) for c, slot in zip(range(s, last), chain)] + [int(j)]
                if all(linked(a, b) for a, b in zip(nodes, nodes[1:])):
                    d = [float(cols[c][1][slot]) for c, slot in zip(range(s, last), chain)]
                    d.append(float(cols[last][1][j_slot]))
                    options.append((len(nodes), sum(d) / len(nodes)))
        length = max(o[0] for o in options)
        best.append((length, min(o[1] for o in options if o[0] == length)))
    return best


@settings(max_examples=150, deadline=None)
@given(case=st.composite(_graph_case)())
def test_graph_paths_equal_brute_force(case: dict) -> None:
    cols = _columns(case)
    g = _core.NeighbourhoodGraph(
        case["clip"],
        None,
        None,
        None,
        None,
        None,
        30.0,
        [0],
        reconstruct=False,
        window=case["window"],
        min_path=case["min_path"],
        max_step=case["max_step"],
        n_paths=case["n_paths"],
    )
    for idx, dist in cols:
        paths = g.push(idx, dist)
    per_node = _brute_best(case, cols)
    reaching = sorted(c for ln, c in per_node if ln >= case["min_path"])
    if reaching:
        want = [(None, c) for c in reaching[: case["n_paths"]]]
        assert all(p.reaches_min_path for p in paths)
    else:
        ranked = sorted(per_node, key=lambda lc: (-lc[0], lc[1]))
        want = ranked[: case["n_paths"]]
        assert not any(p.reaches_min_path for p in paths)
    assert len(paths) == len(want)
    for p, (length, cost) in zip(paths, want):
        if length is not None:
            assert p.length == length
        assert p.cost == pytest.approx(cost, rel=1e-6, abs=1e-7)
        # The reported nodes are a real chain whose mean distance is the cost.
        nodes = [int(n) for n in p.nodes]
        assert all(
            case["clip"][a] == case["clip"][b] and 1 <= b - a <= case["max_step"]
            for a, b in zip(nodes, nodes[1:])
        )
        lookup = [dict(zip(i.tolist(), d.tolist())) for i, d in cols[len(cols) - len(nodes) :]]
        assert np.mean([lk[n] for lk, n in zip(lookup, nodes)]) == pytest.approx(p.cost, rel=1e-6)


# --------------------------------------------------------------- database


@settings(SCRATCH, max_examples=8)
@given(
    takes=st.lists(
        st.tuples(st.integers(12, 60), st.floats(0.0, 1.5), st.floats(0.3, 2.0), st.sampled_from([60, 120])),
        min_size=1,
        max_size=3,
    ),
    fps=st.sampled_from([20.0, 30.0]),
)
def test_database_write_open_gives_the_arrays_written(
    tmp_path_factory: pytest.TempPathFactory, takes: list[tuple[int, float, float, int]], fps: float
) -> None:
    from sparsemocap.database import MotionDatabase, clip_arrays, write_database
    from sparsemocap.mocap_files import load_motion

    tmp = tmp_path_factory.mktemp("dbprop")
    asf = write_asf(tmp / "HDM_pp.asf")
    clips = []
    for k, (n, speed, freq, rate) in enumerate(takes):
        amc = write_amc(
            tmp / f"HDM_pp_walk_{k + 1:03d}_{rate}.amc", n_frames=n, fps=rate, walk_speed=speed, freq=freq
        )
        clips.append(clip_arrays(load_motion(amc, asf=asf), fps=fps))
    assume(all(c.info.length >= 2 for c in clips))
    out = write_database(tmp / "db", clips, fps=fps)
    db = MotionDatabase.open(out)
    core = _core.Database(out, verify=True)
    for name, first in clips[0].arrays.items():
        written = np.concatenate([c.arrays[name] for c in clips]).astype(first.dtype, copy=False)
        np.testing.assert_array_equal(np.asarray(getattr(db, name)), written, err_msg=name)
        np.testing.assert_array_equal(np.asarray(core.array(name)), written, err_msg=name)
    assert [(c.start, c.length) for c in db.clips] == [(c.start, c.length) for c in core.clips]
    assert sum(c.info.length for c in clips) == db.n_frames == core.n_frames
