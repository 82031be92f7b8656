"""Opt-in database augmentation (``build_database(augment_speeds=, mirror=)``,
``sparsemocap build-db --augment-speeds --mirror``) on real HDM05 takes of three
performers: the copies, their sources, leave-one-take-out, the Reconstructor on
the result, the plain build unchanged, the option checks and the refusals."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from sparsemocap.augmentation import check_speeds, mirror_permutation, mirror_tables
from sparsemocap.cli import main
from sparsemocap.database import MotionDatabase, build_database, verify_database
from sparsemocap.errors import DatabaseError
from sparsemocap.evaluation import experiments as ex
from sparsemocap.forward_kinematics import forward_kinematics

SPEEDS = (0.8, 1.25)
TAKES = ("HDM_bd_squat1Reps_001_120.amc", "HDM_bk_squat1Reps_020_120.amc", "HDM_dg_squat1Reps_030_120.amc")
SUFFIXES = ("", "~x0.8", "~x1.25", "~mirror", "~mirror~x0.8", "~mirror~x1.25")


@pytest.fixture(scope="module")
def files(hdm05_dir: Path) -> list[Path]:
    out = [next(hdm05_dir.rglob(n), None) for n in TAKES]
    if any(f is None for f in out):
        pytest.skip("the three squat takes are not in the HDM05 data")
    return out  # type: ignore[return-value]


@pytest.fixture(scope="module")
def dbs(files: list[Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, MotionDatabase]:
    root = tmp_path_factory.mktemp("augment")
    return {
        "plain": build_database(files, root / "plain"),
        "explicit": build_database(files, root / "explicit", augment_speeds=(), mirror=False),
        "aug": build_database(files, root / "aug", augment_speeds=SPEEDS, mirror=True),
    }


def _without_created(manifest: dict) -> dict:
    return {k: v for k, v in manifest.items() if k != "created"}


def test_plain_build_unchanged(dbs) -> None:
    """Without the options: no ``augmentation`` field, the same manifest and
    bytes whichever way the options are left off; the augmented database's
    first rows are that database."""
    plain, explicit, aug = dbs["plain"], dbs["explicit"], dbs["aug"]
    assert "augmentation" not in plain.manifest
    assert _without_created(plain.manifest) == _without_created(explicit.manifest)
    for name, entry in plain.manifest["arrays"].items():
        assert (plain.path / entry["file"]).read_bytes() == (explicit.path / entry["file"]).read_bytes(), name
    n = plain.n_frames
    for name in plain.manifest["arrays"]:
        np.testing.assert_array_equal(np.asarray(aug.array(name))[:n], plain.array(name), err_msg=name)
    assert plain.manifest["clips"] == aug.manifest["clips"][: len(plain.clips)]
    assert {k: v for k, v in aug.manifest.items() if k not in ("augmentation", "clips", "arrays", "created",
            "n_frames")} == {k: v for k, v in plain.manifest.items() if k not in ("clips", "arrays", "created",
            "n_frames")}  # fmt: skip


def test_copies(dbs) -> None:
    plain, aug = dbs["plain"], dbs["aug"]
    assert verify_database(aug.path) == []
    reopened = MotionDatabase.open(aug.path, verify=True)
    assert reopened.n_frames == aug.n_frames
    rec = aug.manifest["augmentation"]
    assert rec == {
        "speeds": [0.8, 1.25],
        "mirror": True,
        "copies": ["x0.8", "x1.25", "mirror", "mirror~x0.8", "mirror~x1.25"],
        "real_clips": 3,
        "real_frames": plain.n_frames,
    }
    real = plain.clips
    assert len(aug.clips) == len(real) * len(SUFFIXES)
    expected_len = {
        "": 1.0,
        "~x0.8": 0.8,
        "~x1.25": 1.25,
        "~mirror": 1.0,
        "~mirror~x0.8": 0.8,
        "~mirror~x1.25": 1.25,
    }
    for k, suffix in enumerate(SUFFIXES):
        for i, r in enumerate(real):
            c = aug.clips[k * len(real) + i]
            assert c.name == r.name + suffix
            assert (c.source, c.performer, c.motion_class, c.source_fps) == (
                r.source,
                r.performer,
                r.motion_class,
                r.source_fps,
            )
            s = expected_len[suffix]
            assert c.length == int(np.floor((r.length - 1) / s + 1e-9)) + 1
            rows = slice(c.start, c.start + c.length)
            assert np.all(np.asarray(aug.clip_index[rows]) == k * len(real) + i)
            np.testing.assert_array_equal(aug.frame_index[rows], np.arange(c.length))
    assert aug.n_frames == sum(c.length for c in aug.clips)
    # a slower copy of a squat is longer: 0.8 gives 1.25x the frames
    assert aug.clips[len(real)].length > real[0].length > aug.clips[2 * len(real)].length


def test_same_as_the_measured_harness(dbs) -> None:
    """The build writes exactly the copies docs/accuracy.md (m) measured
    (bench/accuracy/augment.py on the plain database)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench" / "accuracy"))
    from augment import augment_database

    ref, _ = augment_database(dbs["plain"], SPEEDS, True)
    aug = dbs["aug"]
    assert ref.n_frames == aug.n_frames
    for name in aug.manifest["arrays"]:
        np.testing.assert_array_equal(aug.array(name), ref.array(name), err_msg=name)


def _rigid_residual_cm(a: np.ndarray, b: np.ndarray) -> float:
    """Mean distance (cm) of root-relative joints a [T, J, 3] to b after the best
    proper rotation per frame."""
    out = []
    for x, y in zip(a - a[:, :1], b - b[:, :1], strict=True):
        u, _, vt = np.linalg.svd(x.T @ y)
        d = np.sign(np.linalg.det(vt.T @ u.T))
        r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
        out.append(np.linalg.norm(x @ r.T - y, axis=1).mean())
    return float(np.mean(out)) * 100.0


def test_mirror_poses(dbs, hdm05_dir: Path) -> None:
    """FK of a mirrored copy's rotations on its take's own ASF gives the mirrored
    joint positions (up to the left/right bone-length differences, ~1 cm),
    better than the plain reflection M R M (HDM05's rest skeleton is not
    symmetric)."""
    from sparsemocap.asf_amc import read_asf

    aug, n_real = dbs["aug"], 3
    perm = mirror_permutation(aug.skeleton.names)
    for i in range(n_real):
        real, mir = aug.clips[i], aug.clips[3 * n_real + i]
        assert mir.name == real.name + "~mirror"
        sk = read_asf(next(hdm05_dir.rglob(f"HDM_{real.performer}.asf"))).skeleton
        rr = slice(real.start, real.start + real.length)
        mr = slice(mir.start, mir.start + mir.length)
        jp = np.asarray(aug.joint_positions[mr], np.float64)
        np.testing.assert_allclose(jp, np.asarray(aug.joint_positions[rr])[:, perm] * [-1, 1, 1], atol=1e-5)
        rot = np.asarray(aug.rotations[mr], np.float64)
        fixed = _rigid_residual_cm(forward_kinematics(sk, rot).positions, jp)
        plain_rot = np.asarray(aug.rotations[rr], np.float64)[:, perm] * [1, -1, -1, 1]
        plain = _rigid_residual_cm(forward_kinematics(sk, plain_rot).positions, jp)
        assert fixed < 1.8 and fixed < plain - 0.3, (real.name, fixed, plain)
        assert _rigid_residual_cm(forward_kinematics(sk, np.asarray(aug.rotations[rr])).positions,
                                  np.asarray(aug.joint_positions[rr])) < 0.05  # fmt: skip
        # the sensors: positions reflected and swapped, f = R^T (p'' - g) of the copy
        np.testing.assert_allclose(
            aug.site_positions[mr], np.asarray(aug.site_positions[rr])[:, mirror_permutation(aug.site_names)]
            * [-1, 1, 1], atol=1e-5)  # fmt: skip
        np.testing.assert_allclose(aug.root_yaw_rate[mr], -np.asarray(aug.root_yaw_rate[rr]), atol=1e-5)


def test_leave_one_take_out_drops_the_copies(dbs, files: list[Path]) -> None:
    """experiments.without_take (LOTO, clips matched by source) leaves out the
    take's own clip and every copy of it, and nothing else."""
    aug = dbs["aug"]
    take = ex.prepare_takes([files[1]], aug, ["lwrist", "rwrist", "lankle", "rankle"])[0]
    sub, mask = ex.without_take(aug, take)
    assert mask is not None
    gone = [c.name for c in aug.clips if c.name not in {s.name for s in sub.clips}]
    assert sorted(gone) == sorted(Path(files[1]).stem + s for s in SUFFIXES)
    assert len(sub.clips) == len(aug.clips) - len(SUFFIXES)
    assert mask.sum() == sub.n_frames
    assert not any(c.source == take.source for c in sub.clips)
    # the Reconstructor on the augmented database, the take left out, runs
    r = ex.reconstruct_take(
        sub, take, ["lwrist", "rwrist", "lankle", "rankle"], ex.reconstructor_settings(k=64), True
    )
    assert np.isfinite(r.metrics.rms_cm) and r.stats["frames"] == take.n_frames


def test_reconstructor_on_augmented_database(dbs, files: list[Path]) -> None:
    """A Reconstructor built on the augmented database runs on a real take, and a
    replay of a mirrored copy's own signals finds that copy's rows."""
    from sparsemocap import Reconstructor
    from sparsemocap.virtual_sensors import SensorSignals

    aug = dbs["aug"]
    sensors = ["lwrist", "rwrist", "lankle", "rankle"]
    take = ex.prepare_takes([files[0]], aug, sensors)[0]
    rec = Reconstructor(aug, sensors, k=32)
    out = rec.run(take.signals)
    assert len(out.database_frames) == take.n_frames
    c = aug.clips[3 * 3 + 1]  # bk's mirror
    assert c.name.endswith("~mirror")
    rows = np.arange(c.start, c.start + c.length)
    values = np.asarray(aug.accelerations[rows][:, aug.site_indices(sensors)], np.float64)
    replay = SensorSignals(np.arange(c.length) / aug.fps, values, sensors, aug.fps)
    rec = Reconstructor(aug, sensors, k=16, blend=1, smoothing="none")
    got = np.asarray(rec.run(replay).database_frames)
    assert np.mean(got[8:] == rows[8:]) > 0.9


@pytest.mark.parametrize(
    "speeds, message",
    [
        ((0.0,), "> 0"),
        ((-0.8,), "> 0"),
        ((float("nan"),), "finite"),
        ((float("inf"),), "finite"),
        ((0.8, 0.8), "twice"),
        ((1.0,), "1.0"),
        (("fast",), "not a number"),
    ],
)
def test_speed_checks(speeds, message, files: list[Path], tmp_path: Path) -> None:
    with pytest.raises(DatabaseError, match=message):
        build_database(files[:1], tmp_path / "db", augment_speeds=speeds)
    assert not (tmp_path / "db").exists()
    with pytest.raises(DatabaseError, match=message):
        check_speeds(speeds)


def test_mirror_refusals(dbs) -> None:
    sk = dbs["plain"].skeleton
    sites = dbs["plain"].sites
    site_names, site_joints = [s.name for s in sites], [s.joint for s in sites]
    mirror_tables(sk, site_names, site_joints)  # HDM05: fine
    unsided = dataclasses.replace(sk, names=tuple(f"node{i}" for i in range(sk.n_nodes)), name="anon")
    with pytest.raises(DatabaseError, match="'anon'.*no left/right joint pairs"):
        mirror_tables(unsided, site_names, site_joints)
    names = list(sk.names)
    parents = np.array(sk.parents)
    j = names.index("rwrist")
    parents[j] = names.index("lradius")  # rwrist hung under the left forearm
    broken = dataclasses.replace(sk, parents=parents)
    with pytest.raises(DatabaseError, match="'lwrist'.*not each other's mirror"):
        mirror_tables(broken, site_names, site_joints)
    bvh = dataclasses.replace(sk, names=tuple("LeftArm" if n == "lhumerus" else n for n in sk.names))
    with pytest.raises(DatabaseError, match="'LeftArm' has no mirror joint 'RightArm'"):
        mirror_tables(bvh, site_names, site_joints)


def test_cli(files: list[Path], tmp_path: Path, capsys) -> None:
    out = tmp_path / "db"
    assert main(["build-db", str(out), *map(str, files[:2]), "--augment-speeds", "0.8,1.25", "--mirror"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["clips"] == 2 * len(SUFFIXES)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["augmentation"]["speeds"] == [0.8, 1.25] and manifest["augmentation"]["mirror"] is True
    assert main(["build-db", str(tmp_path / "x"), str(files[0]), "--augment-speeds", "1,0.8", "-q"]) == 1
    assert "augmentation speed 1.0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["build-db", str(tmp_path / "y"), str(files[0]), "--augment-speeds", "fast"])
    assert "comma-separated numbers" in capsys.readouterr().err
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_workers_give_the_same_database(dbs, files: list[Path], tmp_path: Path) -> None:
    """Two worker processes write the same augmented database as one."""
    two = build_database(files, tmp_path / "two", augment_speeds=SPEEDS, mirror=True, jobs=2)
    aug = dbs["aug"]
    assert _without_created(two.manifest) == _without_created(aug.manifest)


def test_bvh_mirror(bandai1_dir: Path, tmp_path: Path) -> None:
    """A BVH skeleton (Bandai, names ``…_L`` / ``…_R``) is mirrored: positions
    reflected and swapped, FK of the copy's rotations on the skeleton meets them."""
    bvh = sorted(bandai1_dir.rglob("*.bvh"))[:1]
    if not bvh:
        pytest.skip("no Bandai BVH")
    db = build_database(bvh, tmp_path / "bvh", mirror=True)
    real, mir = db.clips
    assert mir.name == real.name + "~mirror" and mir.length == real.length
    perm = mirror_permutation(db.skeleton.names)
    rr, mr = slice(0, real.length), slice(mir.start, mir.start + mir.length)
    jp = np.asarray(db.joint_positions[mr], np.float64)
    np.testing.assert_allclose(jp, np.asarray(db.joint_positions[rr])[:, perm] * [-1, 1, 1], atol=1e-5)
    fk = forward_kinematics(db.skeleton, np.asarray(db.rotations[mr], np.float64)).positions
    assert _rigid_residual_cm(fk, jp) < 0.01  # symmetric bone lengths: exact
    # the plain reflection M R M is far off: the rest frames are turned (the chest's lateral axis is local z)
    plain = np.asarray(db.rotations[rr], np.float64)[:, perm] * [1, -1, -1, 1]
    assert _rigid_residual_cm(forward_kinematics(db.skeleton, plain).positions, jp) > 10.0
