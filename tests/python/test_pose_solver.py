"""The binding of the pose solver (``_core.PoseSolver``).

Forward kinematics against :func:`sparsemocap.forward_kinematics` and the
database's own heading-frame arrays (a synthetic database and a real HDM05
one); solves on database poses (unit quaternions, monotone energy, the prior
mean without control, the history); shapes, dtypes and error mapping.
"""

from __future__ import annotations

import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sparsemocap import _core
from sparsemocap.database import MotionDatabase, build_database
from sparsemocap.forward_kinematics import forward_kinematics

SENSORS = ("lwrist", "rwrist", "lankle", "rankle")


def make_solver(db: MotionDatabase, sites=None, **config) -> _core.PoseSolver:
    sk = db.skeleton
    chosen = db.sites if sites is None else [db.sites[i] for i in db.site_indices(list(sites))]
    return _core.PoseSolver(
        sk.parents,
        sk.offsets,
        [sk.index(s.joint) for s in chosen],
        np.array([s.offset for s in chosen]),
        np.array([s.mount for s in chosen]),
        None,
        db.fps,
        **config,
    )


def heading_poses(db: MotionDatabase, frames) -> np.ndarray:
    """Database poses with the root rotation in the heading frame (as the
    Reconstructor hands them over)."""
    root = next(i for i, s in enumerate(db.sites) if s.joint == db.skeleton.names[0] and not np.any(s.offset))
    rot = np.array(db.rotations[frames], dtype=np.float64)
    q = Rotation.from_quat(np.array(db.site_orientations[frames, root], dtype=np.float64))
    rot[:, 0] = (q * Rotation.from_quat(np.array(db.sites[root].mount)).inv()).as_quat()
    return rot


@pytest.fixture(scope="module")
def synthetic_db(tmp_path_factory) -> MotionDatabase:
    sys.path.insert(0, str(Path(__file__).parent))
    from mocap_fixtures import write_performer

    root = tmp_path_factory.mktemp("pose_solver")
    write_performer(root / "corpus", "aa", "walk", takes=2, n_frames=240)
    return build_database([root / "corpus"], root / "db")


@pytest.fixture(scope="module")
def hdm05_db(hdm05_dir: Path, tmp_path_factory) -> MotionDatabase:
    takes = sorted(hdm05_dir.glob("amc/*/HDM_bd_*_001_120.amc"))[:2]
    if not takes:
        pytest.skip("no HDM05 takes of performer bd")
    return build_database(takes, tmp_path_factory.mktemp("pose_solver_hdm05") / "db")


def check_fk(db: MotionDatabase, frames) -> None:
    solver = make_solver(db)
    poses = heading_poses(db, frames)
    reference = forward_kinematics(db.skeleton, poses)
    for n, f in enumerate(frames):
        k = solver.forward_kinematics(poses[n])
        np.testing.assert_allclose(k["positions"], reference.positions[n], atol=1e-12)
        dots = np.abs(np.sum(k["orientations"] * reference.orientations[n], axis=-1))
        np.testing.assert_allclose(dots, 1.0, atol=1e-12)
        # The database's heading-frame arrays (float32).
        np.testing.assert_allclose(k["positions"], db.joint_positions[f], atol=2e-6)
        np.testing.assert_allclose(k["site_positions"], db.site_positions[f], atol=2e-6)
        dots = np.abs(np.sum(k["site_orientations"] * db.site_orientations[f], axis=-1))
        np.testing.assert_allclose(dots, 1.0, atol=1e-6)


def test_forward_kinematics_matches_python_and_database(synthetic_db: MotionDatabase) -> None:
    check_fk(synthetic_db, [0, 17, 100, synthetic_db.n_frames - 1])


def test_forward_kinematics_on_real_hdm05(hdm05_db: MotionDatabase) -> None:
    check_fk(hdm05_db, [0, hdm05_db.n_frames // 2, hdm05_db.n_frames - 1])


def stream(db: MotionDatabase, solver: _core.PoseSolver, frames, k: int = 8, seed: int = 0, **extra):
    """Solve frames t with candidates around t (real database poses)."""
    rng = np.random.default_rng(seed)
    acc = np.asarray(db.accelerations[:, db.site_indices(list(SENSORS))], float)
    out = []
    for t in frames:
        cand_frames = np.clip(t + rng.integers(-6, 7, size=k), 0, db.n_frames - 1)
        w = rng.uniform(0.5, 1.0, size=k)
        w /= w.sum()
        vel = w @ np.asarray(db.root_velocity[cand_frames], float)
        yaw = float(w @ np.asarray(db.root_yaw_rate[cand_frames], float))
        h = float(w @ np.asarray(db.root_height[cand_frames], float))
        out.append(solver.solve(heading_poses(db, cand_frames), w, None, vel, yaw, h, acc[t], **extra))
    return out


def test_solve_on_real_poses(hdm05_db: MotionDatabase) -> None:
    db = hdm05_db
    solver = make_solver(db, SENSORS, control="sequence", w_control=1e-3, iterations=10)
    results = stream(db, solver, range(20, 32))
    for n, (pose, info) in enumerate(results):
        assert pose.shape == (db.skeleton.n_nodes, 4) and pose.dtype == np.float64
        np.testing.assert_allclose(np.linalg.norm(pose, axis=1), 1.0, atol=1e-12)
        assert info["control_active"] == (n >= 2)
        assert info["smooth_active"] == (n >= 1)
        hist = [info["energy_before"], *info["energy_history"]]
        assert all(b <= a for a, b in zip(hist, hist[1:]))
        assert info["energy_after"] <= info["energy_before"]
        assert info["n_parameters"] % 3 == 0 and info["n_parameters"] > 0
    assert any(info["accepted"] > 0 for _, info in results[2:])
    assert solver.history_length == 2
    solver.reset()
    assert solver.history_length == 0
    # The default control term: the candidates' site accelerations, active
    # from the first frame; it lowers the control distance.
    free = np.asarray(db.free_accelerations[:, db.site_indices(list(SENSORS))], float)
    given = make_solver(db, SENSORS)
    for t in range(20, 26):
        frames = np.array([t, t + 1, t - 1, t + 3])
        w = np.full(4, 0.25)
        sacc = np.einsum("k,ksc->sc", w, free[frames])
        pose, info = given.solve(
            heading_poses(db, frames),
            w,
            None,
            np.zeros(3),
            0.0,
            1.0,
            db.accelerations[t, db.site_indices(list(SENSORS))],
            site_accelerations=sacc,
        )
        assert info["control_active"]
        assert info["after"]["control_distance"] <= info["before"]["control_distance"] + 1e-9
        assert info["energy_after"] <= info["energy_before"]


def test_without_control_the_pose_is_the_candidate_mean(synthetic_db: MotionDatabase) -> None:
    db = synthetic_db
    solver = make_solver(db, SENSORS, w_control=0.0, w_smooth=0.0)
    frames = np.array([30, 31, 33, 36])
    w = np.array([0.4, 0.3, 0.2, 0.1])
    cand = heading_poses(db, frames)
    cand /= np.linalg.norm(cand, axis=-1, keepdims=True)  # float32 storage: |q| = 1 +- 1e-7
    pose, info = solver.solve(cand, w, None, np.zeros(3), 0.0, 1.0, np.zeros((4, 3)))
    assert info["energy_after"] == pytest.approx(0.0, abs=1e-20)
    # The weighted Karcher mean: close to the normalised sign-aligned sum.
    signs = np.where(np.einsum("kjc,jc->kj", cand, cand[0]) < 0, -1.0, 1.0)
    chordal = np.einsum("k,kj,kjc->jc", w, signs, cand)
    chordal /= np.linalg.norm(chordal, axis=1, keepdims=True)
    angle = 2 * np.arccos(np.clip(np.abs(np.sum(pose * chordal, axis=1)), 0, 1))
    assert np.max(angle) < 1e-3
    # One candidate: its own pose, whatever the weights.
    one, _ = make_solver(db, SENSORS).solve(cand[:1], None, None, np.zeros(3), 0.0, 1.0, np.zeros(12))
    angle = 2 * np.arccos(np.clip(np.abs(np.sum(one * cand[0], axis=1)), 0, 1))
    assert np.max(angle) < 1e-6


def test_float32_inputs_previous_and_options(synthetic_db: MotionDatabase) -> None:
    db = synthetic_db
    cand = heading_poses(db, [50, 51, 52]).astype(np.float32)
    prev = heading_poses(db, [48, 49])
    for config in (
        {},
        {"stencil": "backward"},
        {"smooth_order": 2},
        {"pca_components": 1},
        {"control": "given"},
    ):
        solver = make_solver(db, SENSORS, **config)
        assert solver.config["stencil"] == config.get("stencil", "central")
        for _ in range(3):
            pose, info = solver.solve(
                cand,
                None,
                prev,
                np.array([0.0, 0.0, 1.0]),
                0.1,
                0.9,
                np.full((4, 3), 3.0),
                root_acceleration=np.zeros(3),
                site_accelerations=np.zeros((4, 3)),
            )
            assert np.all(np.isfinite(pose))
        assert info["control_active"] and info["smooth_active"]
    # A single pose [J, 4] is one candidate.
    pose, _ = make_solver(db, SENSORS).solve(cand[0], None, None, np.zeros(3), 0.0, 1.0, np.zeros((4, 3)))
    np.testing.assert_allclose(np.abs(np.sum(pose * cand[0], axis=1)), 1.0, atol=1e-6)


def test_errors(synthetic_db: MotionDatabase) -> None:
    db = synthetic_db
    sk = db.skeleton
    j = sk.n_nodes
    solver = make_solver(db, SENSORS)
    cand = heading_poses(db, [5, 6])
    ok = (np.zeros(3), 0.0, 1.0, np.zeros((4, 3)))
    with pytest.raises(_core.InvalidArgumentError, match="candidates"):
        solver.solve(np.zeros((2, j + 1, 4)), None, None, *ok)
    with pytest.raises(ValueError, match="candidate_weights"):
        solver.solve(cand, np.ones(3), None, *ok)
    with pytest.raises(ValueError, match="sum to 0"):
        solver.solve(cand, np.zeros(2), None, *ok)
    with pytest.raises(ValueError, match="previous"):
        solver.solve(cand, None, cand[:1], *ok)
    with pytest.raises(ValueError, match="measured"):
        solver.solve(cand, None, None, np.zeros(3), 0.0, 1.0, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="root_velocity"):
        solver.solve(cand, None, None, np.zeros(2), 0.0, 1.0, np.zeros((4, 3)))
    bad = cand.copy()
    bad[1, 3, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        solver.solve(bad, None, None, *ok)
    with pytest.raises(ValueError, match="no candidate"):
        solver.solve(np.zeros((0, j, 4)), None, None, *ok)
    assert solver.history_length == 0
    for config in (
        {"w_control": -1.0},
        {"damping": 0.0},
        {"prior_epsilon": 0.0},
        {"smooth_order": 3},
        {"stencil": "forward"},
        {"control": "x"},
        {"iterations": -1},
    ):
        with pytest.raises(ValueError):
            make_solver(db, SENSORS, **config)
    with pytest.raises(ValueError, match="parent"):
        _core.PoseSolver([0, 0], np.zeros((2, 3)), [1], np.zeros((1, 3)), [[0, 0, 0, 1]])
    with pytest.raises(ValueError, match="offsets"):
        _core.PoseSolver([-1, 0], np.zeros((3, 3)), [1], np.zeros((1, 3)), [[0, 0, 0, 1]])
    with pytest.raises(ValueError, match="site"):
        _core.PoseSolver([-1, 0], np.zeros((2, 3)), [2], np.zeros((1, 3)), [[0, 0, 0, 1]])
    with pytest.raises(ValueError, match="no sensor"):
        _core.PoseSolver([-1, 0], np.zeros((2, 3)), [], np.zeros((0, 3)), np.zeros((0, 4)))


def test_threads_share_one_solver(synthetic_db: MotionDatabase) -> None:
    db = synthetic_db
    solver = make_solver(db, SENSORS)
    errors: list[BaseException] = []

    def work(seed: int) -> None:
        try:
            stream(db, solver, range(40, 60), seed=seed)
        except BaseException as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=work, args=(s,)) for s in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert solver.history_length == 2
