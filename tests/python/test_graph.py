"""The binding of the neighbourhood graph (``_core.NeighbourhoodGraph``).

A hand-built database (one swinging site on a static root, two clips that
continue each other and a distractor clip) with known answers; the
re-simulated specific force against a numpy implementation of the formula
and against a real database's own accelerations; zero-copy, lifetime and
errors.
"""

from __future__ import annotations

import gc
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sparsemocap import _core

FPS = 30.0
AMP, OMEGA = 0.3, 2 * np.pi * 0.7
C0, CN = 60, 40  # distractor clip: frames 60..99


def swing_kinematics() -> dict[str, np.ndarray]:
    """Frames 0..29 clip 0 and 30..59 clip 1 (one motion, x = A sin(W t)),
    60..99 clip 2 (another motion)."""
    t = np.arange(60) / FPS
    pos = np.zeros((100, 1, 3), np.float32)
    pos[:60, 0, 0] = AMP * np.sin(OMEGA * t)
    pos[:60, 0, 1] = 0.5
    pos[:60, 0, 2] = 0.1
    tc = np.arange(CN) / FPS
    pos[60:, 0, 0] = 0.5 * np.cos(3 * OMEGA * tc)
    pos[60:, 0, 1] = 0.2
    pos[60:, 0, 2] = 0.3 * np.sin(2 * OMEGA * tc)
    ori = np.zeros((100, 1, 4), np.float32)
    ori[..., 3] = 1.0
    return {
        "clip_index": np.repeat(np.array([0, 1, 2], np.int32), [30, 30, 40]),
        "site_positions": pos,
        "site_orientations": ori,
        "root_velocity": np.zeros((100, 3), np.float32),
        "root_height": np.ones(100, np.float32),
        "root_yaw_rate": np.zeros(100, np.float32),
    }


def reading(t: int) -> np.ndarray:
    s = t / FPS
    return np.array([-AMP * OMEGA**2 * np.sin(OMEGA * s), 9.81, 0.0], np.float32)


def column(truth: int, t: int) -> tuple[np.ndarray, np.ndarray]:
    idx = [truth] + [C0 + (7 * t + 13 * d) % CN for d in range(3)]
    return np.array(idx, np.int64), np.array([0.1, 1.0, 1.01, 1.02], np.float32)


def make_graph(kin: dict[str, np.ndarray], **kw: object) -> _core.NeighbourhoodGraph:
    kw.setdefault("threshold", 1.0)
    return _core.NeighbourhoodGraph(**kin, fps=FPS, sites=[0], **kw)


def test_replay_follows_temporal_edges() -> None:
    g = make_graph(swing_kinematics())
    assert (g.window, g.min_path, g.max_step, g.n_paths) == (8, 8, 2, 16)
    assert g.accel_edges and g.trigger == "no_path_reaches_min" and g.stencil == "central"
    for t in range(30):
        paths = g.push(*column(t, t), reading(t))
        best = paths[0]
        n = min(t + 1, 8)
        assert isinstance(best, _core.GraphPath)
        assert best.nodes.dtype == np.int64
        np.testing.assert_array_equal(best.nodes, np.arange(t - n + 1, t + 1))
        assert best.length == n and best.n_temporal == n - 1 and best.n_reconstructed == 0
        assert best.cost == pytest.approx(0.1, abs=1e-6)
        assert best.reaches_min_path == (n == 8)
    s = g.stats
    assert s["frames"] == 30
    assert s["reconstructed_frames"] == 6  # distractors, while the window fills
    assert s["ratio"] == pytest.approx(6 / 30)
    assert s["reconstructed_paths"] == 0
    assert s["frames_reaching_min_path"] == 23
    assert g.size == 8


def test_jump_uses_reconstruction_edge_and_counts_it() -> None:
    g = make_graph(swing_kinematics())
    for t in range(60):
        paths = g.push(*column(t, t), reading(t))
        np.testing.assert_array_equal(paths[0].nodes, np.arange(max(0, t - 7), t + 1))
        if t == 30:
            assert g.last_frame["reconstruction_triggered"]
            assert g.last_frame["reconstructed_edges"] >= 1
            assert paths[0].n_reconstructed == 1 and paths[0].n_temporal == 6
    s = g.stats
    assert s["reconstructed_frames"] == 7
    assert s["reconstructed_paths"] == 7  # frames 30..36 carry the edge 29 -> 30
    assert s["reconstructed_path_edges"] == 7
    assert s["reconstructed_edges"] >= 1
    assert g.reconstruction_distance(29, 30, reading(29)) < 0.05

    base = make_graph(swing_kinematics(), accel_edges=False)
    for t in range(31):
        paths = base.push(*column(t, t), reading(t))
    assert paths[0].length == 1 and not paths[0].reaches_min_path
    assert len(paths) == 4  # no path reaches M: every node, longest first
    assert base.stats["reconstructed_edges"] == 0

    g.reset()
    assert g.stats["frames"] == 0 and g.size == 0


def test_reconstruction_off_needs_only_clips() -> None:
    kin = swing_kinematics()
    g = _core.NeighbourhoodGraph(
        kin["clip_index"], None, None, None, None, None, FPS, [0], accel_edges=False, window=4, max_step=2
    )
    for t in range(10):
        paths = g.push(np.array([2 * t], np.int32), np.array([0.5]))  # converted dtypes
    np.testing.assert_array_equal(paths[0].nodes, [12, 14, 16, 18])
    with pytest.raises(_core.InvalidArgumentError, match="reconstruction is off"):
        g.specific_force(1, 2)


def _reference_force(
    kin: dict[str, np.ndarray], sites: list[int], i: int, j: int, stencil: str
) -> np.ndarray:
    """The re-simulation of accel_reconstruction.hpp, written with numpy/scipy."""
    dt = 1.0 / FPS
    h = dt / 2
    clip, vel, w = kin["clip_index"], kin["root_velocity"].astype(float), kin["root_yaw_rate"]
    hgt, pos, ori = kin["root_height"], kin["site_positions"], kin["site_orientations"]

    def ry(psi: float) -> np.ndarray:
        return Rotation.from_rotvec([0.0, psi, 0.0]).as_matrix()

    flat = np.array([1.0, 0.0, 1.0])
    a = i - 1 if i > 0 and clip[i - 1] == clip[i] else i
    b, c = i, j
    vb = vel[b] * flat
    if a != b:
        psi_a = -h * (float(w[a]) + float(w[b]))
        step = h * (ry(psi_a) @ (vel[a] * flat) + vb)
        root_a = np.array([-step[0], hgt[a], -step[2]])
    else:
        psi_a, root_a = 0.0, np.array([0.0, hgt[b], 0.0])
    root_b = np.array([0.0, hgt[b], 0.0])
    psi_c = h * (float(w[b]) + float(w[c]))
    step_c = h * vb + h * ry(psi_c) @ (vel[c] * flat)
    root_c = np.array([step_c[0], hgt[c], step_c[2]])
    out = []
    for s in sites:
        pa = root_a + ry(psi_a) @ pos[a, s]
        pb = root_b + pos[b, s]
        pc = root_c + ry(psi_c) @ pos[c, s]
        acc = (pa - 2 * pb + pc) / dt**2 - np.array([0.0, -9.81, 0.0])
        if stencil == "central":
            rot = Rotation.from_quat(ori[b, s]).as_matrix()
        else:
            rot = ry(psi_c) @ Rotation.from_quat(ori[c, s]).as_matrix()
        out.append(rot.T @ acc)
    return np.array(out)


@pytest.mark.parametrize("stencil", ["central", "backward"])
def test_specific_force_matches_numpy_reference(stencil: str) -> None:
    rng = np.random.default_rng(3)
    n, s = 80, 7
    kin = {
        "clip_index": np.repeat(np.arange(4, dtype=np.int32), 20),
        "site_positions": rng.uniform(-0.5, 0.5, (n, s, 3)).astype(np.float32),
        "site_orientations": Rotation.random(n * s, random_state=4)
        .as_quat()
        .reshape(n, s, 4)
        .astype(np.float32),
        "root_velocity": rng.uniform(-2, 2, (n, 3)).astype(np.float32),
        "root_height": rng.uniform(0.9, 1.1, n).astype(np.float32),
        "root_yaw_rate": rng.uniform(-2, 2, n).astype(np.float32),
    }
    sites = [5, 0, 3]
    g = _core.NeighbourhoodGraph(**kin, fps=FPS, sites=sites, weights=[1.0, 2.0, 0.5], stencil=stencil)
    for i, j in [(5, 6), (20, 47), (0, 3), (39, 40), (79, 1)]:
        f = g.specific_force(i, j)
        assert f.shape == (3, 3) and f.dtype == np.float32
        ref = _reference_force(kin, sites, i, j, stencil)
        np.testing.assert_allclose(f, ref, rtol=1e-4, atol=1e-2)
        m = rng.uniform(-10, 10, 9).astype(np.float32)
        d = np.sqrt(np.sum(np.array([1.0, 2.0, 0.5]) * np.sum((ref - m.reshape(3, 3)) ** 2, axis=1)))
        assert g.reconstruction_distance(i, j, m) == pytest.approx(d, rel=1e-4)


def test_resimulation_reproduces_database_accelerations(tmp_path: Path) -> None:
    """Played in their own order, a database's frames re-simulate its stored
    accelerations (same conventions: heading frame, x-first quaternions,
    yaw sign, sensor frame, gravity)."""
    sys.path.insert(0, str(Path(__file__).parent))
    from mocap_fixtures import write_performer

    from sparsemocap.database import build_database

    write_performer(tmp_path / "corpus", "aa", "walk", takes=2, n_frames=240)
    db = build_database([tmp_path / "corpus"], tmp_path / "db")
    acc = np.asarray(db.array("accelerations"))
    clip = np.asarray(db.array("clip_index"))
    g = _core.NeighbourhoodGraph(
        *(
            db.array(k)
            for k in (
                "clip_index",
                "site_positions",
                "site_orientations",
                "root_velocity",
                "root_height",
                "root_yaw_rate",
            )
        ),
        fps=db.fps,
        sites=list(range(acc.shape[1])),
    )
    errors, signal = [], []
    for i in range(1, len(clip) - 1):
        if clip[i - 1] == clip[i] == clip[i + 1]:
            errors.append(g.specific_force(i, i + 1) - acc[i])
            signal.append(acc[i])
    err = np.sqrt(np.mean(np.sum(np.square(errors), axis=-1)))
    sig = np.sqrt(np.mean(np.sum(np.square(signal), axis=-1)))
    assert len(errors) > 50
    assert err < 0.1, (err, sig)
    # A transition to a far frame is far from the stored reading.
    far = np.sqrt(np.mean(np.sum((g.specific_force(10, 40) - acc[10]) ** 2, axis=-1)))
    assert far > 10 * err + 1.0


def test_zero_copy_and_kept_alive() -> None:
    kin = swing_kinematics()
    g = make_graph(kin)
    before = g.specific_force(10, 11).copy()
    kin["site_positions"][11, 0, 0] += 0.01  # seen by the graph: no copy was made
    after = g.specific_force(10, 11)
    assert after[0, 0] == pytest.approx(before[0, 0] + 0.01 * FPS**2, rel=1e-3)
    # Arrays that needed a conversion (float64) are converted once and kept.
    kin64 = {
        k: (v.astype(np.float64) if v.dtype == np.float32 else v.astype(np.int64))
        for k, v in swing_kinematics().items()
    }
    g64 = make_graph(kin64)
    del kin64
    gc.collect()
    np.testing.assert_allclose(g64.specific_force(10, 11), before, atol=1e-4)
    # Memory-mapped-like read-only arrays are fine.
    ro = swing_kinematics()
    for v in ro.values():
        v.setflags(write=False)
    g_ro = make_graph(ro)
    np.testing.assert_allclose(g_ro.specific_force(10, 11), before, atol=1e-4)


def test_errors() -> None:
    kin = swing_kinematics()
    with pytest.raises(_core.InvalidArgumentError, match="window must be >= 2"):
        make_graph(kin, window=1)
    with pytest.raises(ValueError, match="min_path must be in"):
        make_graph(kin, window=8, min_path=2)
    with pytest.raises(ValueError, match="min_path must be in"):
        make_graph(kin, window=8, min_path=9)
    with pytest.raises(ValueError, match="max_step"):
        make_graph(kin, max_step=0)
    with pytest.raises(ValueError, match="trigger"):
        make_graph(kin, trigger="sometimes")
    with pytest.raises(ValueError, match="stencil"):
        make_graph(kin, stencil="forward")
    with pytest.raises(ValueError, match="site index 3 out of range"):
        _core.NeighbourhoodGraph(**kin, fps=FPS, sites=[3])
    with pytest.raises(ValueError, match="weights"):
        _core.NeighbourhoodGraph(**kin, fps=FPS, sites=[0], weights=[1.0, 2.0])
    bad = dict(kin, root_velocity=np.zeros((99, 3), np.float32))
    with pytest.raises(ValueError, match=r"root_velocity must have shape \(100, 3\)"):
        make_graph(bad)
    bad = dict(kin, site_orientations=np.zeros((100, 2, 4), np.float32))
    with pytest.raises(ValueError, match="site_orientations must have shape"):
        make_graph(bad)
    with pytest.raises(ValueError, match="site_positions is not set"):
        make_graph(dict(kin, site_positions=None))

    g = make_graph(kin)
    idx, dist = column(0, 0)
    with pytest.raises(ValueError, match="measured is needed|reading is needed"):
        g.push(idx, dist)
    with pytest.raises(ValueError, match=r"measured must have shape \(3,\)"):
        g.push(idx, dist, np.zeros(6, np.float32))
    with pytest.raises(ValueError, match="indices must be integers"):
        g.push(idx.astype(np.float64), dist, reading(0))
    with pytest.raises(ValueError, match="same length"):
        g.push(idx, dist[:2], reading(0))
    with pytest.raises(ValueError, match="out of range"):
        g.push(np.array([100]), np.array([0.1], np.float32), reading(0))
    with pytest.raises(ValueError, match="distance"):
        g.push(np.array([1]), np.array([np.nan], np.float32), reading(0))
    assert g.stats["frames"] == 0  # nothing was pushed


def test_threads_share_one_graph_safely() -> None:
    g = make_graph(swing_kinematics(), trigger="always")
    errors: list[BaseException] = []

    def work() -> None:
        try:
            for t in range(200):
                g.push(*column(t % 60, t), reading(t % 60))
                _ = g.stats
        except BaseException as e:
            errors.append(e)

    threads = [threading.Thread(target=work) for _ in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors
    assert g.stats["frames"] == 800
    assert g.state_bytes > 0
