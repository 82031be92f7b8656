"""Calibration: mounting rotation and bias from static poses (sensors/calibration.py)."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from calibration_fixtures import mount, noisy, own_poses, random_mounts, session
from scipy.spatial.transform import Rotation

from sparsemocap.errors import SensorError
from sparsemocap.sensors.calibration import (
    RigCalibration,
    SensorCalibration,
    calibrate,
    estimate_sensor,
    find_still_segments,
    reference_from_orientations,
    standard_poses,
)
from sparsemocap.sites import CANONICAL_SITES
from sparsemocap.virtual_sensors import SensorSignals


def _angle_deg(q1: np.ndarray, q2: np.ndarray) -> float:
    return float(np.degrees((Rotation.from_quat(q1).inv() * Rotation.from_quat(q2)).magnitude()))


# --------------------------------------------------------------------------- synthetic, exact


def _synthetic_poses(n_poses: int) -> np.ndarray:
    up = np.array([0.0, 9.81, 0.0])
    rots = Rotation.from_euler("x", np.array([[0.0], [90.0], [-90.0]])[:n_poses], degrees=True)
    return rots.apply(up)


@pytest.mark.parametrize("seed", range(5))
def test_three_poses_recover_mount_and_bias_exactly(seed: int) -> None:
    rot, bias = random_mounts(1, seed)
    u = _synthetic_poses(3)
    y = rot[0].apply(u) + bias[0]
    cal = estimate_sensor("lwrist", y, u)
    assert cal.observability == "full"
    assert _angle_deg(cal.mount, rot[0].as_quat()) < 1e-6
    np.testing.assert_allclose(cal.bias, bias[0], atol=1e-9)
    assert cal.residual < 1e-9


def test_two_poses_leave_one_degree_of_freedom() -> None:
    """With two poses the bias cannot be separated (module docstring): the
    estimator assumes the given bias and then recovers the rotation exactly."""
    rot, bias = random_mounts(1, 3)
    u = _synthetic_poses(2)
    y = rot[0].apply(u) + bias[0]
    cal = estimate_sensor("head", y, u, bias=bias[0])
    assert cal.observability == "rotation"
    assert _angle_deg(cal.mount, rot[0].as_quat()) < 1e-6
    # without the bias: a family of exact solutions; the assumed zero bias is wrong
    free = estimate_sensor("head", y, u)
    assert free.observability == "rotation"
    assert free.residual > 0.01


def test_one_pose_gives_tilt_only() -> None:
    rot = Rotation.from_euler("zy", [30, 50], degrees=True)
    u = _synthetic_poses(1)
    cal = estimate_sensor("pelvis", rot.apply(u), u)
    assert cal.observability == "tilt"
    # gravity maps exactly, the heading about it is not known
    np.testing.assert_allclose(cal.rotation.apply(u[0]), rot.apply(u[0]), atol=1e-9)


def test_apply_inverts_the_model_and_orientations() -> None:
    rot, bias = random_mounts(2, 9)
    cal = RigCalibration(
        {s: SensorCalibration(s, rot[i].as_quat(), bias[i]) for i, s in enumerate(("lwrist", "head"))}
    )
    a = np.random.default_rng(0).normal(size=(10, 3, 3))
    sites = ("lwrist", "chest", "head")
    y = a.copy()
    y[:, 0] = rot[0].apply(a[:, 0]) + bias[0]
    y[:, 2] = rot[1].apply(a[:, 2]) + bias[1]
    y[3, 1] = np.nan
    out = cal.apply(y, sites)
    assert np.isnan(out[3, 1]).all()
    y[3, 1] = a[3, 1]
    np.testing.assert_allclose(cal.apply(y, sites), a, atol=1e-12)
    # orientations: q_site = q_sensor · R_mount reproduces the site's reading of gravity
    q_site = Rotation.random(1, random_state=1)
    q_sensor = q_site * rot[0].inv()
    back = cal.apply_orientations(q_sensor.as_quat()[:, None], ("lwrist",))
    assert _angle_deg(back[0, 0], q_site.as_quat()[0]) < 1e-6


def test_file_roundtrip_and_errors(tmp_path) -> None:
    rot, bias = random_mounts(1, 4)
    cal = RigCalibration({"rankle": SensorCalibration("rankle", rot[0].as_quat(), bias[0], 0.01, 3)}, ("a",))
    path = cal.save(tmp_path / "cal.json")
    back = RigCalibration.load(path)
    np.testing.assert_allclose(back.sensors["rankle"].mount, rot[0].as_quat())
    np.testing.assert_allclose(back.sensors["rankle"].bias, bias[0])
    assert back.poses == ("a",)
    data = json.loads(path.read_text())
    for mutate, message in (
        (lambda d: d.update(format="other"), "format"),
        (lambda d: d.update(version=99), "version"),
        (lambda d: d["sensors"]["rankle"].pop("bias"), "lacks field 'bias'"),
        (lambda d: d["sensors"]["rankle"].update(mount=[1, 2]), "rankle.mount"),
        (lambda d: d["sensors"]["rankle"].update(bias=["x", 1, 2]), "lists of numbers"),
    ):
        bad = json.loads(json.dumps(data))
        mutate(bad)
        p = tmp_path / "bad.json"
        p.write_text(json.dumps(bad))
        with pytest.raises(SensorError, match=message):
            RigCalibration.load(p)
    (tmp_path / "trunc.json").write_text(path.read_text()[:40])
    with pytest.raises(SensorError, match="trunc.json"):
        RigCalibration.load(tmp_path / "trunc.json")
    with pytest.raises(SensorError, match="cannot read"):
        RigCalibration.load(tmp_path / "missing.json")


def test_still_segments_found_between_moves() -> None:
    fps = 30.0
    rng = np.random.default_rng(0)
    blocks = [np.full((90, 1, 3), 9.81 / np.sqrt(3)), rng.normal(0, 3, (40, 1, 3)), np.full((60, 1, 3), 1.0)]
    values = np.concatenate(blocks) + rng.normal(0, 0.02, (190, 1, 3))
    sig = SensorSignals(np.arange(190) / fps, values, ("head",), fps)
    segs = find_still_segments(sig, min_duration=1.0)
    assert len(segs) == 2
    (a0, b0), (a1, b1) = segs
    assert a0 == 0 and 70 < b0 <= 90 and 130 <= a1 <= 150 and b1 == 190


def test_calibrate_reports_too_few_holds() -> None:
    sig = SensorSignals(
        np.arange(30) / 30.0, np.random.default_rng(0).normal(0, 5, (30, 1, 3)), ("head",), 30
    )
    pose = reference_from_orientations("stand", "", ["head"], np.array([[0, 0, 0, 1.0]]))
    with pytest.raises(SensorError, match="still interval"):
        calibrate(sig, [pose])


# --------------------------------------------------------------------------- real takes


def test_real_session_recovers_random_mounts(hdm05_dir) -> None:
    """Random mounts and ±50 mg biases on a session simulated from real HDM05
    frames with MPU-6050 noise and quantisation: recovered within 2° and
    0.05 m/s² (the issue's criterion)."""
    ideal, holds = session(hdm05_dir)
    poses = own_poses(hdm05_dir)
    worst_deg, worst_bias = 0.0, 0.0
    for seed in range(3):
        rot, bias = random_mounts(len(CANONICAL_SITES), 100 + seed)
        measured = noisy(mount(ideal, rot, bias), seed)
        cal = calibrate(measured, poses)
        found = [tuple(map(int, s)) for s in json.loads(cal.metadata["segments"])]
        for (a, b), (ta, tb) in zip(found, holds):
            # (the lying hold may start early: the real take ends lying still)
            assert ta <= (a + b) / 2 <= tb and b - a >= 0.8 * (tb - ta)
        for i, site in enumerate(CANONICAL_SITES):
            c = cal.sensors[site]
            assert c.observability == "full"
            worst_deg = max(worst_deg, _angle_deg(c.mount, rot[i].as_quat()))
            worst_bias = max(worst_bias, float(np.abs(c.bias - bias[i]).max()))
    print(f"worst rotation error {worst_deg:.3f} deg, worst bias error {worst_bias:.4f} m/s^2")
    assert worst_deg < 2.0
    assert worst_bias < 0.05


def test_standard_poses_from_database(hdm05_db_without_bd, hdm05_dir) -> None:
    """The database's own stand / back / front poses: still, upright / flat,
    and close to the held-out performer's (posture differs by some degrees)."""
    from sparsemocap.database import MotionDatabase

    db = MotionDatabase.open(hdm05_db_without_bd)
    ref = standard_poses(db)
    assert [p.name for p in ref] == ["stand", "back", "front"]
    own = own_poses(hdm05_dir)
    for r, o in zip(ref, own):
        for site in ("pelvis", "chest"):
            cos = r.gravity[site] @ o.gravity[site] / 9.81**2
            assert np.degrees(np.arccos(min(1.0, cos))) < 30, (r.name, site)
    # stand: pelvis up along its +Y; back: along +Z (the body's front faces up)
    assert ref[0].gravity["pelvis"][1] > 9.0
    assert ref[1].gravity["pelvis"][2] > 9.0
    np.testing.assert_allclose(ref[2].gravity["pelvis"][[0, 2]], -ref[1].gravity["pelvis"][[0, 2]], atol=1e-9)


def test_calibration_restores_reconstruction_accuracy(hdm05_db_without_bd, hdm05_dir) -> None:
    """Reconstruction error of held-out bd takes: mounted at random with
    biases and calibrated from a session is within 10 % of perfectly mounted
    sensors (same noise), and far better than uncalibrated."""
    from sparsemocap.database import MotionDatabase
    from sparsemocap.evaluation.metrics import evaluate_take
    from sparsemocap.evaluation.protocols import prepare_test_take
    from sparsemocap.reconstruction import Reconstructor

    db = MotionDatabase.open(hdm05_db_without_bd)
    sensors = ["lwrist", "rwrist", "lankle", "rankle"]
    ideal, _ = session(hdm05_dir, sites=sensors)
    rot, bias = random_mounts(len(sensors), 7)
    cal = calibrate(noisy(mount(ideal, rot, bias), 1), own_poses(hdm05_dir, sensors))
    rec = Reconstructor(db, sensors)
    takes = ["squat1Reps/HDM_bd_squat1Reps_001_120.amc", "grabHighR/HDM_bd_grabHighR_002_120.amc"]
    errors = {"perfect": [], "mounted": [], "calibrated": []}
    for i, take in enumerate(takes):
        truth, sig = prepare_test_take(hdm05_dir / "amc" / take, db, sensors)
        cases = {
            "perfect": noisy(sig, 10 + i),
            "mounted": noisy(mount(sig, rot, bias), 10 + i),
        }
        cases["calibrated"] = cal.apply_signals(cases["mounted"])
        for name, signals in cases.items():
            rec.reset()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                result = rec.run(signals)
            errors[name].append(evaluate_take(truth, result.motion.rotations).rms_cm)
    mean = {k: float(np.mean(v)) for k, v in errors.items()}
    print("mean RMS cm", mean)
    assert mean["calibrated"] <= 1.10 * mean["perfect"]
    assert mean["mounted"] > 1.2 * mean["perfect"]


def test_calibrate_command(hdm05_db_without_bd, hdm05_dir, tmp_path, capsys) -> None:
    """``sparsemocap calibrate`` on a recorded session: every sensor fully
    calibrated against the database's poses, the file loads, and the
    calibrated holds read like those poses."""
    from sparsemocap.cli import main
    from sparsemocap.database import MotionDatabase
    from sparsemocap.recording import read_recording, write_recording

    ideal, holds = session(hdm05_dir)
    rot, bias = random_mounts(len(CANONICAL_SITES), 5)
    rec = write_recording(tmp_path / "calib.csv", noisy(mount(ideal, rot, bias), 0))
    out = tmp_path / "cal.json"
    assert main(["calibrate", "--db", str(hdm05_db_without_bd), "--input", str(rec), "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["poses"] == ["stand", "back", "front"] and len(summary["segments_s"]) == 3
    cal = RigCalibration.load(out)
    assert {c.observability for c in cal.sensors.values()} == {"full"}
    fixed = cal.apply_signals(read_recording(rec))
    ref = standard_poses(MotionDatabase.open(hdm05_db_without_bd))
    for (a, b), pose in zip(holds, ref):
        for i, site in enumerate(CANONICAL_SITES):
            mean = fixed.values[a:b, i].mean(axis=0)
            # the fit's misfit is the posture difference between bd and the database's poses
            assert np.linalg.norm(mean - pose.gravity[site]) < 3 * cal.sensors[site].residual + 0.05
    bad = tmp_path / "still.csv"
    write_recording(bad, SensorSignals(np.arange(90) / 30, np.full((90, 1, 3), 5.66), ("head",), 30))
    assert main(["calibrate", "--db", str(hdm05_db_without_bd), "--input", str(bad), "--out", str(out)]) == 1
    assert "still interval" in capsys.readouterr().err
