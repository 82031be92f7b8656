"""Evaluation metrics, baselines and protocols (sparsemocap.evaluation)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from mocap_fixtures import write_performer
from scipy.spatial.transform import Rotation
from test_sites import bandai_skeleton

from sparsemocap.database import MotionDatabase, build_database
from sparsemocap.errors import SparsemocapError
from sparsemocap.evaluation import (
    RetargetedPoses,
    check_held_out,
    chordal_mean,
    database_mask,
    evaluate_take,
    evaluated_nodes,
    geodesic_angle,
    heading_frame_positions,
    jitter,
    mean_pose,
    nearest_neighbour,
    oracle_floor,
    prepare_test_take,
    reduced_nodes,
    rms_error,
    rotating_nodes,
    run_baselines,
    split_leave_one_performer_out,
    split_leave_one_take_out,
    summarize,
)
from sparsemocap.mocap_files import MocapFile, discover, load_motion
from sparsemocap.resample import resample
from sparsemocap.skeleton import Motion

SENSORS = ["lwrist", "rwrist", "lankle", "rankle"]

#: Bone ends of the HDM05/CMU ASF skeleton as read by sparsemocap.asf_amc.
HDM05_NODES = [
    2,
    3,
    4,
    5,
    6,
    8,
    9,
    10,
    11,
    12,
    14,
    15,
    16,
    17,
    18,
    19,
    21,
    22,
    23,
    24,
    25,
    26,
    28,
    30,
    31,
    32,
    33,
    34,
    35,
    37,
]
HDM05_REDUCED = [
    "lfemur",
    "ltibia",
    "lfoot",
    "rfemur",
    "rtibia",
    "rfoot",
    "upperback",
    "thorax",
    "lowerneck",
    "upperneck",
    "head",
    "head_end",
    "lhumerus",
    "lradius",
    "lwrist",
    "rhumerus",
    "rradius",
    "rwrist",
]


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Synthetic takes: performer aa (scale 1), bb (scale 1.3, same motion as aa's first take)."""
    root = tmp_path_factory.mktemp("evalcorpus")
    write_performer(root, "aa", "walk", takes=3, n_frames=120)
    write_performer(root, "bb", "walk", takes=1, n_frames=120, scale=1.3)
    write_performer(root, "cc", "jump", takes=2, n_frames=100, scale=0.9)
    return root


@pytest.fixture(scope="module")
def files(corpus: Path) -> list[MocapFile]:
    return discover([corpus])


@pytest.fixture(scope="module")
def db_all(corpus: Path, tmp_path_factory: pytest.TempPathFactory) -> MotionDatabase:
    return build_database([corpus], tmp_path_factory.mktemp("evaldb") / "all")


@pytest.fixture(scope="module")
def db_aa(corpus: Path, tmp_path_factory: pytest.TempPathFactory) -> MotionDatabase:
    return build_database([corpus], tmp_path_factory.mktemp("evaldb") / "aa", exclude_performers=["bb", "cc"])


def _take(files: list[MocapFile], name: str) -> MocapFile:
    return next(f for f in files if f.path.stem == name)


@pytest.fixture(scope="module")
def truth(files: list[MocapFile]) -> Motion:
    """A take at 30 fps on the synthetic skeleton (scale 1)."""
    return resample(load_motion(_take(files, "HDM_aa_walk_002_120")), 30.0)


# --------------------------------------------------------------------------- joint sets


def test_joint_set_is_the_bone_ends(truth: Motion) -> None:
    sk = truth.skeleton
    nodes = evaluated_nodes(sk)
    bones = [j for j in range(1, sk.n_nodes) if not sk.is_end[j]]
    assert len(bones) == 30
    assert nodes.tolist() == sorted({sk.bone_end(b) for b in bones})
    assert len(nodes) == 30 and 0 not in nodes
    # same node numbering as HDM05: the fixture has HDM05's bones in HDM05's order
    assert nodes.tolist() == HDM05_NODES
    assert [sk.names[j] for j in reduced_nodes(sk)] == HDM05_REDUCED
    # 28 rotating joints: every bone but lhipjoint/rhipjoint (no dofs), root apart
    rot = rotating_nodes(sk)
    assert len(rot) == 28 and {sk.names[j] for j in range(1, sk.n_nodes) if not sk.is_end[j]} - {
        sk.names[j] for j in rot
    } == {"lhipjoint", "rhipjoint"}
    assert rotating_nodes(sk, include_root=True).tolist() == [0] + rot.tolist()


def test_joint_set_of_a_bvh_skeleton() -> None:
    sk = bandai_skeleton()
    nodes = evaluated_nodes(sk)
    # every non-root node except the zero-length end sites (which coincide with their joint)
    expected = [j for j in range(1, sk.n_nodes) if np.linalg.norm(sk.offsets[j]) > 0]
    assert nodes.tolist() == expected
    assert not {sk.names[j] for j in reduced_nodes(sk)} & {"Hand_L", "Hand_R", "Toes_L", "Toes_R"}


def test_hdm05_joint_sets(hdm05_dir: Path) -> None:
    for performer in ("bd", "bk", "dg"):
        amc = next((hdm05_dir / "amc" / "squat1Reps").glob(f"HDM_{performer}_*.amc"))
        sk = load_motion(amc).skeleton
        nodes = evaluated_nodes(sk)
        assert len(nodes) == 30 and nodes.tolist() == HDM05_NODES
        assert [sk.names[j] for j in reduced_nodes(sk)] == HDM05_REDUCED
        assert len(rotating_nodes(sk)) == 28


# --------------------------------------------------------------------------- main metric


def test_identical_motion_has_zero_error(truth: Motion) -> None:
    m = evaluate_take(truth, truth.rotations.copy())
    assert m.n_frames == truth.n_frames and len(m.per_frame_rms_cm) == truth.n_frames
    assert m.rms_cm == pytest.approx(0.0, abs=1e-10)
    assert m.rms_reduced_cm == pytest.approx(0.0, abs=1e-10)
    assert m.angle_error_deg == pytest.approx(0.0, abs=1e-6)
    assert m.global_angle_error_deg == pytest.approx(0.0, abs=1e-6)
    assert m.jitter_reconstructed == pytest.approx(m.jitter_truth)
    assert m.joint_names[0] == "lfemur" and len(m.per_joint_cm) == 30


@pytest.mark.parametrize("base_pitch", [0.0, 90.0])  # upright, and lying on the back
def test_global_heading_and_position_change_nothing(truth: Motion, base_pitch: float) -> None:
    rng = np.random.default_rng(5)
    rot = truth.rotations.copy()
    rot[:, 0] = (
        Rotation.from_euler("x", -base_pitch, degrees=True) * Rotation.from_quat(rot[:, 0])
    ).as_quat()
    base = replace(truth, rotations=rot)
    # whole body turned about the vertical by a different angle per frame and moved
    yaw = Rotation.from_euler("y", rng.uniform(-180, 180, (truth.n_frames, 1)), degrees=True)
    moved = rot.copy()
    moved[:, 0] = (yaw * Rotation.from_quat(rot[:, 0])).as_quat()
    shifted = replace(base, root_translation=yaw.apply(base.root_translation) + [3.0, 0.5, -7.0])
    assert evaluate_take(base, moved).rms_cm == pytest.approx(0.0, abs=1e-9)
    assert evaluate_take(shifted, rot).rms_cm == pytest.approx(0.0, abs=1e-9)
    p1 = heading_frame_positions(truth.skeleton, rot)
    p2 = heading_frame_positions(truth.skeleton, moved)
    np.testing.assert_allclose(p1, p2, atol=1e-12)
    assert np.allclose(p1[:, 0], 0.0)
    # a tilt is not removed: root pitch and roll are evaluated
    tilt = rot.copy()
    tilt[:, 0] = (Rotation.from_euler("x", 10, degrees=True) * Rotation.from_quat(rot[:, 0])).as_quat()
    assert evaluate_take(base, tilt).rms_cm > 1.0


def test_heading_frame_axes(truth: Motion) -> None:
    """+X left (the left hip), +Y up, +Z forward, whatever the world heading."""
    sk = truth.skeleton
    rot = np.zeros((4, sk.n_nodes, 4))
    rot[..., 3] = 1.0  # rest pose
    rot[:, 0] = Rotation.from_euler("y", [[0], [90], [180], [270]], degrees=True).as_quat()
    p = heading_frame_positions(sk, rot)
    lfemur, rfemur, head = sk.index("lfemur"), sk.index("rfemur"), sk.index("head_end")
    assert np.all(p[:, lfemur, 0] > 0.05) and np.all(p[:, rfemur, 0] < -0.05)
    assert np.all(p[:, head, 1] > 0.4)
    np.testing.assert_allclose(p, np.broadcast_to(p[:1], p.shape), atol=1e-12)


def test_one_point_displaced_by_3cm(truth: Motion) -> None:
    sk = truth.skeleton
    j = sk.index("lfingers")
    end = sk.index("lfingers_end")
    offset = sk.offsets[end]
    axis = np.cross(offset, [0.0, 0.0, 1.0])
    axis /= np.linalg.norm(axis)
    theta = 2 * np.arcsin(0.03 / (2 * np.linalg.norm(offset)))  # chord of 3 cm
    rot = truth.rotations.copy()
    rot[:, j] = (Rotation.from_quat(rot[:, j]) * Rotation.from_rotvec(theta * axis)).as_quat()
    m = evaluate_take(truth, rot)
    n = len(evaluated_nodes(sk))
    np.testing.assert_allclose(m.per_frame_rms_cm, 3.0 / np.sqrt(n), rtol=1e-9)
    assert m.rms_cm == pytest.approx(3.0 / np.sqrt(30), rel=1e-9)
    expected = np.zeros(n)
    expected[list(m.joint_nodes).index(end)] = 3.0
    np.testing.assert_allclose(m.per_joint_cm, expected, atol=1e-9)
    assert m.rms_reduced_cm == pytest.approx(0.0, abs=1e-9)  # fingers are not in the reduced set
    # the angle metrics see one joint off by theta
    assert m.angle_error_deg == pytest.approx(np.degrees(theta) / 28, rel=1e-7)
    assert m.global_angle_error_deg == pytest.approx(np.degrees(theta) / 29, rel=1e-7)


def test_rms_error_by_hand() -> None:
    a = np.zeros((2, 7, 3))
    b = a.copy()
    b[:, 3] = [0.0, 0.03, 0.0]
    np.testing.assert_allclose(rms_error(a, b), 0.03 / np.sqrt(7))
    b[1, 0] = [0.04, 0.0, 0.0]
    assert rms_error(a, b)[1] == pytest.approx(np.sqrt((0.03**2 + 0.04**2) / 7))
    with pytest.raises(SparsemocapError):
        rms_error(a, b[:, :3])


def test_rotations_are_applied_to_the_test_skeleton(files: list[MocapFile], db_aa: MotionDatabase) -> None:
    """aa and bb perform the same motion on bodies of different size."""
    small = resample(load_motion(_take(files, "HDM_aa_walk_001_120")), 30.0)
    big = resample(load_motion(_take(files, "HDM_bb_walk_001_120")), 30.0)
    np.testing.assert_allclose(small.rotations, big.rotations, atol=1e-12)
    assert not np.allclose(small.skeleton.offsets, big.skeleton.offsets)
    # aa's rotations on bb's own skeleton: no error, although the bodies differ ...
    assert evaluate_take(big, small.rotations).rms_cm == pytest.approx(0.0, abs=1e-9)
    # ... while comparing positions of the two bodies would show the size difference
    nodes = evaluated_nodes(big.skeleton)
    size_gap = (
        rms_error(
            heading_frame_positions(small.skeleton, small.rotations, nodes),
            heading_frame_positions(big.skeleton, big.rotations, nodes),
        ).mean()
        * 100
    )
    assert size_gap > 5.0
    # the oracle retargets the database (aa only) onto bb: its floor is ~0 (float32 rotations)
    rot, rows, rms = oracle_floor(db_aa, big, return_index=True)
    assert rms.max() < 1e-3
    assert evaluate_take(big, rot).rms_cm < 1e-3
    assert {db_aa.clip_of(r).name for r in rows} == {"HDM_aa_walk_001_120"}


def test_input_checks(truth: Motion) -> None:
    with pytest.raises(SparsemocapError, match="frames"):
        evaluate_take(truth, truth.rotations[:-1])
    with pytest.raises(SparsemocapError, match="shape"):
        evaluate_take(truth, truth.rotations[:, :-1])
    bad = truth.rotations.copy()
    bad[3, 4] = np.nan
    with pytest.raises(SparsemocapError, match="NaN"):
        evaluate_take(truth, bad)
    bad[3, 4] = 0.0
    with pytest.raises(SparsemocapError, match="zero"):
        evaluate_take(truth, bad)
    # a Motion is accepted, non-unit quaternions are normalised
    assert evaluate_take(truth, truth).rms_cm == pytest.approx(0.0, abs=1e-10)
    assert evaluate_take(truth, 2.0 * truth.rotations).rms_cm == pytest.approx(0.0, abs=1e-10)


# --------------------------------------------------------------------------- other metrics


def test_geodesic_angle_of_known_rotations() -> None:
    rng = np.random.default_rng(1)
    q = Rotation.random(50, random_state=rng)
    for deg in (0.0, 1e-4, 30.0, 179.0, 180.0):
        axis = rng.normal(size=(50, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        r = q * Rotation.from_rotvec(np.radians(deg) * axis)
        np.testing.assert_allclose(np.degrees(geodesic_angle(q.as_quat(), r.as_quat())), deg, atol=1e-7)
        # q and -q are the same rotation
        np.testing.assert_allclose(np.degrees(geodesic_angle(q.as_quat(), -r.as_quat())), deg, atol=1e-7)


def test_angle_error_of_one_joint(truth: Motion) -> None:
    rot = truth.rotations.copy()
    j = truth.skeleton.index("ltibia")
    rot[:, j] = (Rotation.from_quat(rot[:, j]) * Rotation.from_euler("x", 30, degrees=True)).as_quat()
    m = evaluate_take(truth, rot)
    k = list(m.angle_nodes).index(j)
    assert m.per_joint_angle_deg[k] == pytest.approx(30.0, abs=1e-9)
    assert np.delete(m.per_joint_angle_deg, k) == pytest.approx(0.0, abs=1e-6)
    assert m.angle_error_deg == pytest.approx(30.0 / 28, rel=1e-9)
    # globally, the shin and every node below it turn by 30 degrees
    below = {j} | {n for n in range(truth.skeleton.n_nodes) if truth.skeleton.parents[n] in (j, j + 1, j + 2)}
    g = dict(zip(m.global_angle_nodes.tolist(), m.per_joint_global_angle_deg))
    assert {n for n, v in g.items() if v > 1.0} == below & set(g)
    assert all(v == pytest.approx(30.0, abs=1e-6) for n, v in g.items() if n in below)


def test_jitter_of_a_cubic() -> None:
    fps = 30.0
    t = np.arange(25) / fps
    a = np.array([[0.5, -2.0, 1.0], [0.0, 3.0, 0.0]])  # per joint, m/s^3 / 6
    p = a[None] * t[:, None, None] ** 3 + 0.7 * t[:, None, None] ** 2 - 1.5 * t[:, None, None] + 0.2
    expected = np.mean(np.linalg.norm(6 * a, axis=1))
    assert jitter(p, fps) == pytest.approx(expected, rel=1e-6)
    assert jitter(np.ones((10, 3, 3)), fps) == pytest.approx(0.0, abs=1e-9)
    assert np.isnan(jitter(p[:3], fps))


def test_summarize_weights_frames(truth: Motion) -> None:
    rot = truth.rotations.copy()
    rot[:, truth.skeleton.index("ltibia")] = [0, 0, 0, 1]
    short = truth.slice(0, 10)
    a = evaluate_take(short, rot[:10])  # errors
    b = evaluate_take(truth, truth.rotations)  # exact, longer
    s = summarize([a, b])
    assert s.n_frames == 10 + truth.n_frames and s.n_takes == 2
    assert s.rms_cm == pytest.approx(a.rms_cm * 10 / s.n_frames)
    np.testing.assert_allclose(s.per_joint_cm, a.per_joint_cm * 10 / s.n_frames)
    assert set(s.to_dict()) >= {"rms_cm", "rms_reduced_cm", "per_joint_cm", "jitter_truth"}
    with pytest.raises(SparsemocapError):
        summarize([])


# --------------------------------------------------------------------------- baselines


def test_chordal_mean() -> None:
    rng = np.random.default_rng(2)
    center = Rotation.from_euler("xyz", [20, -40, 70], degrees=True)
    axes = rng.normal(size=(20, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    spread = Rotation.from_rotvec(np.concatenate([0.3 * axes, -0.3 * axes]))
    q = (center * spread).as_quat()
    q[::3] *= -1  # signs do not matter
    mean = chordal_mean(q)
    assert np.degrees(geodesic_angle(mean, center.as_quat())) < 1e-9
    assert mean[3] >= 0


def test_mean_pose(db_all: MotionDatabase, truth: Motion) -> None:
    pose = mean_pose(db_all, 5)
    sk = db_all.skeleton
    assert pose.shape == (5, sk.n_nodes, 4)
    np.testing.assert_allclose(np.linalg.norm(pose, axis=-1), 1.0)
    assert np.all(pose[:, sk.is_end] == [0, 0, 0, 1])
    np.testing.assert_array_equal(pose[0], pose[4])
    # each non-root joint is the chordal mean of the database's rotations
    j = sk.index("lfemur")
    assert np.degrees(geodesic_angle(pose[0, j], chordal_mean(db_all.rotations[:, j]))) < 1e-6
    # the root's heading is removed before averaging: the lateral hip axis is +X
    p = heading_frame_positions(sk, pose[:1])
    hip = p[0, sk.index("lfemur")] - p[0, sk.index("rfemur")]
    assert hip[0] > 0 and abs(hip[2]) < 1e-9
    m = evaluate_take(truth, mean_pose(db_all, truth.n_frames))
    assert m.rms_cm > 0


def test_nearest_neighbour_finds_exact_features(db_all: MotionDatabase) -> None:
    rows = np.array([0, 17, 50, db_all.n_frames - 1])
    feats = db_all.features(SENSORS)[rows]
    rot, found, dist = nearest_neighbour(db_all, feats, SENSORS, return_index=True)
    np.testing.assert_allclose(dist, 0.0, atol=1e-6)
    np.testing.assert_allclose(db_all.features(SENSORS)[found], feats)
    np.testing.assert_allclose(np.abs(np.sum(rot * db_all.rotations[found], axis=-1)), 1.0, atol=1e-6)
    assert rot.shape == (4, db_all.skeleton.n_nodes, 4)
    # [T, S, 3] works too; a mask keeps the search off the masked rows
    mask = np.ones(db_all.n_frames, dtype=bool)
    mask[rows] = False
    _, found2, _ = nearest_neighbour(db_all, feats.reshape(4, 4, 3), SENSORS, mask=mask, return_index=True)
    assert not set(found2) & set(rows.tolist())
    # weights: a zero weight ignores a sensor
    noisy = feats.copy()
    noisy[:, :3] += 100.0
    _, found3, _ = nearest_neighbour(db_all, noisy, SENSORS, weights=[0, 1, 1, 1], return_index=True)
    np.testing.assert_allclose(db_all.features(SENSORS)[found3][:, 3:], feats[:, 3:])


def test_nearest_neighbour_refuses_wrong_signals(db_all: MotionDatabase, files: list[MocapFile]) -> None:
    _, signals = prepare_test_take(_take(files, "HDM_aa_walk_001_120"), db_all, SENSORS)
    assert signals.fps == db_all.fps and signals.sites == tuple(SENSORS)
    with pytest.raises(SparsemocapError, match="Hz"):
        nearest_neighbour(db_all, replace(signals, fps=60.0), SENSORS)
    with pytest.raises(SparsemocapError, match="specific force"):
        nearest_neighbour(db_all, replace(signals, kind="free"), SENSORS)
    gap = signals.values.copy()
    gap[3, 0, 0] = np.nan
    with pytest.raises(SparsemocapError, match="NaN"):
        nearest_neighbour(db_all, replace(signals, values=gap), SENSORS)
    with pytest.raises(SparsemocapError, match="sensor names"):
        nearest_neighbour(db_all, signals.values)


def test_test_take_signals_match_the_database(db_all: MotionDatabase, files: list[MocapFile]) -> None:
    """Simulated input of a take equals the database's features of that take."""
    truth, signals = prepare_test_take(_take(files, "HDM_cc_jump_002_120"), db_all, SENSORS)
    clip = next(c for c in db_all.clips if c.name == truth.name)
    feats = db_all.features(SENSORS)[clip.start : clip.start + clip.length]
    assert truth.n_frames == clip.length == signals.n_frames
    np.testing.assert_allclose(signals.features(), feats, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(
        truth.rotations, db_all.rotations[clip.start : clip.start + clip.length], atol=1e-6
    )


def test_oracle_is_the_exact_minimum(db_aa: MotionDatabase, files: list[MocapFile]) -> None:
    truth = resample(load_motion(_take(files, "HDM_cc_jump_001_120")), 30.0)
    rot, rows, rms = oracle_floor(db_aa, truth, return_index=True)
    # brute force: every database frame retargeted and scored with the metric itself
    nodes = evaluated_nodes(truth.skeleton)
    p_db = heading_frame_positions(truth.skeleton, db_aa.rotations, nodes)
    p_true = heading_frame_positions(truth.skeleton, truth.rotations, nodes)
    full = np.sqrt(np.mean(np.sum((p_true[:, None] - p_db[None]) ** 2, axis=-1), axis=-1)) * 100
    np.testing.assert_allclose(rms, full.min(axis=1), rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(rows, np.argmin(full, axis=1))
    m = evaluate_take(truth, rot)
    np.testing.assert_allclose(m.per_frame_rms_cm, rms, rtol=1e-9, atol=1e-9)
    # no database pose does better: nearest neighbour and the mean pose
    _, signals = prepare_test_take(truth, db_aa, SENSORS)
    nn = evaluate_take(truth, nearest_neighbour(db_aa, signals, SENSORS))
    assert np.all(m.per_frame_rms_cm <= nn.per_frame_rms_cm + 1e-9)
    assert m.rms_cm <= evaluate_take(truth, mean_pose(db_aa, truth.n_frames)).rms_cm
    # poses built once serve several calls, and the reduced set is its own minimum
    poses = RetargetedPoses(db_aa, truth.skeleton)
    np.testing.assert_array_equal(oracle_floor(db_aa, truth, poses=poses), rot)
    red = evaluate_take(truth, oracle_floor(db_aa, truth, joint_set="reduced"))
    assert red.rms_reduced_cm <= m.rms_reduced_cm + 1e-9
    with pytest.raises(SparsemocapError, match="joint set"):
        oracle_floor(db_aa, truth, joint_set="reduced", poses=poses)


def test_oracle_with_a_mask_on_whole_database_poses(db_all: MotionDatabase, files: list[MocapFile]) -> None:
    entry = _take(files, "HDM_aa_walk_002_120")
    truth = resample(load_motion(entry), 30.0)
    folds = {f.name: f for f in split_leave_one_take_out(files)}
    mask = database_mask(db_all, folds[truth.name].database)
    poses = RetargetedPoses(db_all, truth.skeleton)  # every row, the test take's included
    rot, rows, rms = oracle_floor(
        db_all, truth, mask=mask, poses=poses, allow_overlap=True, return_index=True
    )
    assert np.all(mask[rows]) and rms.min() > 0
    ref = oracle_floor(db_all, truth, mask=mask, allow_overlap=True)
    np.testing.assert_array_equal(rot, ref)


# --------------------------------------------------------------------------- protocols


def test_performer_folds(files: list[MocapFile]) -> None:
    folds = split_leave_one_performer_out(files)
    assert [f.name for f in folds] == ["aa", "bb", "cc"]
    for f in folds:
        assert f.protocol == "performer"
        assert {t.performer for t in f.test} == {f.name}
        assert f.name not in {t.performer for t in f.database}
        assert len(f.test) + len(f.database) == len(files)
    with pytest.raises(SparsemocapError, match="performer label"):
        split_leave_one_performer_out(files + [MocapFile(Path("x.bvh"), None, "", "walk")])
    with pytest.raises(SparsemocapError, match="two performers"):
        split_leave_one_performer_out([f for f in files if f.performer == "aa"])


def test_take_folds(files: list[MocapFile]) -> None:
    folds = split_leave_one_take_out(files)
    assert len(folds) == len(files)
    for f, entry in zip(folds, files):
        assert f.test == (entry,) and entry not in f.database and len(f.database) == len(files) - 1
        assert f.name == entry.path.stem and f.protocol == "take"
    twin = MocapFile(Path("/elsewhere") / files[0].path.name, None, "zz", "walk")
    with pytest.raises(SparsemocapError, match="share a name"):
        split_leave_one_take_out(files + [twin])


def test_database_mask(db_all: MotionDatabase, files: list[MocapFile]) -> None:
    fold = split_leave_one_performer_out(files)[0]
    mask = database_mask(db_all, fold.database)
    assert mask.sum() == sum(c.length for c in db_all.clips if c.performer != "aa")
    assert {db_all.clip_of(r).performer for r in np.flatnonzero(mask)} == {"bb", "cc"}
    with pytest.raises(SparsemocapError, match="not in the database"):
        database_mask(db_all, [Path("/nowhere/HDM_zz_walk_001_120.amc")])


def test_held_out_check(db_all: MotionDatabase, db_aa: MotionDatabase, files: list[MocapFile]) -> None:
    entry = _take(files, "HDM_bb_walk_001_120")
    truth = resample(load_motion(entry), 30.0)
    check_held_out(db_aa, [truth, entry, entry.path])  # bb is not in db_aa
    as_aa = replace(truth, performer="aa")  # a new take of a database performer
    with pytest.raises(SparsemocapError, match="performer 'aa'"):
        check_held_out(db_aa, as_aa)
    check_held_out(db_aa, as_aa, allow_overlap=True)
    # a database take given as the test take: refused as the take itself
    with pytest.raises(SparsemocapError, match="itself in the database"):
        check_held_out(db_aa, _take(files, "HDM_aa_walk_002_120"), allow_overlap=True)
    # the take itself is refused even with allow_overlap, by path and by name
    with pytest.raises(SparsemocapError, match="itself in the database"):
        check_held_out(db_all, truth, allow_overlap=True)
    with pytest.raises(SparsemocapError, match="itself in the database"):
        check_held_out(db_all, replace(truth, source=""), allow_overlap=True)
    with pytest.raises(SparsemocapError, match="itself in the database"):
        check_held_out(db_all, replace(truth, name="renamed"), allow_overlap=True)
    # masking the take out makes it a leave-one-take-out fold; the performer still counts
    aa2 = _take(files, "HDM_aa_walk_002_120")
    mask = database_mask(db_all, [f for f in files if f != aa2])
    check_held_out(db_all, aa2, mask=mask, allow_overlap=True)
    with pytest.raises(SparsemocapError, match="performer 'aa'"):
        check_held_out(db_all, aa2, mask=mask)
    check_held_out(db_all, aa2, mask=database_mask(db_all, [f for f in files if f.performer != "aa"]))
    with pytest.raises(SparsemocapError, match="no performer label"):
        check_held_out(db_aa, replace(truth, performer=""))
    # the baselines refuse as well
    with pytest.raises(SparsemocapError, match="performer 'aa'"):
        oracle_floor(db_aa, as_aa)
    with pytest.raises(SparsemocapError, match="performer 'aa'"):
        run_baselines(db_aa, [as_aa], SENSORS)
    assert oracle_floor(db_aa, as_aa, allow_overlap=True).shape == truth.rotations.shape


def test_run_baselines_on_synthetic_folds(db_all: MotionDatabase, files: list[MocapFile]) -> None:
    fold = split_leave_one_performer_out(files)[2]  # cc out
    res = run_baselines(db_all, fold.test, SENSORS, mask=database_mask(db_all, fold.database))
    assert set(res) == {"oracle", "nearest_neighbour", "mean_pose"}
    assert res["oracle"].n_frames == sum(c.length for c in db_all.clips if c.performer == "cc")
    assert res["oracle"].rms_cm <= res["nearest_neighbour"].rms_cm
    assert res["oracle"].rms_cm <= res["mean_pose"].rms_cm


# --------------------------------------------------------------------------- real data


@pytest.mark.slow
def test_baselines_on_hdm05_leave_one_performer_out(hdm05_dir: Path, tmp_path: Path) -> None:
    """One fold (bd out) on every third take: oracle ≤ nearest neighbour ≤ mean pose.

    The full three folds (bench/bench_baselines.py) give about 11 cm for the
    oracle and 24 cm for the nearest neighbour; see docs/evaluation.md.
    """
    db = build_database([hdm05_dir], tmp_path / "without_bd", exclude_performers=["bd"], jobs=2)
    assert db.performers == ["bk", "dg"]
    tests = [f for f in discover([hdm05_dir]) if f.performer == "bd"][::3]
    # a database that holds bd (one class of every performer) is refused
    with_bd = build_database([hdm05_dir / "amc" / "squat1Reps"], tmp_path / "squats")
    with pytest.raises(SparsemocapError, match="performer 'bd'"):
        run_baselines(with_bd, tests[:1], SENSORS)
    res = run_baselines(db, tests, SENSORS)
    oracle, nn, mean = res["oracle"], res["nearest_neighbour"], res["mean_pose"]
    for t_or, t_nn in zip(oracle.takes, nn.takes):
        assert np.all(t_or.per_frame_rms_cm <= t_nn.per_frame_rms_cm + 1e-9)
    assert oracle.rms_cm < nn.rms_cm < mean.rms_cm
    assert oracle.rms_reduced_cm < nn.rms_reduced_cm
    assert 7.0 < oracle.rms_cm < 14.0, oracle.rms_cm
    assert 18.0 < nn.rms_cm < 32.0, nn.rms_cm
    assert len(oracle.joint_names) == 30
