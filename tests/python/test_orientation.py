"""Orientation input (issue 10 item 4): each sensor's orientation in the body
heading frame as search features of the C++ Reconstructor, from the
database's stored site orientations and a recording's orientation columns."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mocap_fixtures import SMALL4_CLASSES, build_two_walkers
from scipy.spatial.transform import Rotation

from sparsemocap import _core
from sparsemocap.cli import main
from sparsemocap.database import MotionDatabase, build_database
from sparsemocap.errors import ReconstructionError, SensorError, SparsemocapError
from sparsemocap.evaluation.experiments import prepare_takes
from sparsemocap.evaluation.metrics import evaluate_take
from sparsemocap.reconstruction import Reconstructor, ReconstructorConfig
from sparsemocap.recording import read_recording
from sparsemocap.virtual_sensors import SensorSignals

SENSORS = ("lwrist", "rwrist", "lankle", "rankle")


def numpy_features(quats: np.ndarray, heading: list[int]) -> np.ndarray:
    """[T, n, 4] sensor orientations -> [T, 9 n]: each rotation matrix in the
    frame of the heading sensors' mean twist about +Y (NumPy / SciPy)."""
    yaw = 2.0 * np.arctan2(quats[:, heading, 1], quats[:, heading, 3])
    psi = np.arctan2(np.sin(yaw).sum(axis=1), np.cos(yaw).sum(axis=1))
    inv = Rotation.from_rotvec(np.outer(-psi, [0.0, 1.0, 0.0]))
    t = quats.shape[0]
    return np.concatenate(
        [(inv * Rotation.from_quat(quats[:, i])).as_matrix().reshape(t, 9) for i in range(quats.shape[1])],
        axis=1,
    )


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> MotionDatabase:
    return build_two_walkers(tmp_path_factory.mktemp("corpus"), tmp_path_factory.mktemp("db") / "db")


def _replay(db: MotionDatabase, clip: int, yaw_deg: float = 0.0) -> SensorSignals:
    """A clip's own readings and site orientations (turned by a world heading)."""
    c = db.clips[clip]
    rows = slice(c.start, c.start + c.length)
    idx = db.site_indices(SENSORS)
    values = np.array(db.accelerations[rows][:, idx], float)
    quats = np.array(db.site_orientations[rows][:, idx], float)
    turn = Rotation.from_euler("y", yaw_deg, degrees=True)
    quats = (turn * Rotation.from_quat(quats.reshape(-1, 4))).as_quat().reshape(quats.shape)
    return SensorSignals(np.arange(c.length) / db.fps, values, SENSORS, db.fps, orientations=quats)


def test_features_match_numpy() -> None:
    """The C++ features equal the NumPy computation, and a common world
    heading of the quaternions does not change them."""
    rng = np.random.default_rng(3)
    quats = Rotation.random(50 * 4, random_state=4).as_quat().reshape(50, 4, 1, 4)
    quats = quats.reshape(50, 4, 4) * rng.uniform(0.5, 2.0, (50, 4, 1))  # any norm
    for heading in ([2, 3], [0], [0, 1, 2, 3]):
        got = _core.orientation_features(quats, heading)
        np.testing.assert_allclose(got, numpy_features(quats, heading), atol=1e-6)
        turned = (
            Rotation.from_euler("y", 73.0, degrees=True) * Rotation.from_quat(quats.reshape(-1, 4))
        ).as_quat()
        np.testing.assert_allclose(
            _core.orientation_features(turned.reshape(50, 4, 4), heading), got, atol=1e-5
        )


def test_replay_with_orientations_follows_the_clip(db: MotionDatabase) -> None:
    """The clip's readings and orientations, in another world heading: the
    orientation features equal the database's, the replay finds its frames."""
    c = db.clips[1]
    rec = Reconstructor(db, SENSORS, k=16, blend=1, smoothing="none")
    out = rec.run(_replay(db, 1, yaw_deg=130.0))
    assert out.orientation
    assert np.array_equal(out.database_frames[8:], np.arange(c.start, c.start + c.length)[8:])
    np.testing.assert_allclose(out.costs[8:], 0.0, atol=2e-3)


def test_without_orientations_nothing_changes(db: MotionDatabase) -> None:
    """orientation=False, or a recording without them, is today's search exactly."""
    sig = _replay(db, 2)
    plain = SensorSignals(sig.times, sig.values, SENSORS, db.fps)
    rec = Reconstructor(db, SENSORS, k=32)
    a = rec.run(plain)
    rec.reset()
    b = rec.run(sig, orientation=False)
    rec.reset()
    c = rec.run(sig)
    assert not a.orientation and not b.orientation and c.orientation
    np.testing.assert_array_equal(a.motion.rotations, b.motion.rotations)
    np.testing.assert_array_equal(a.costs, b.costs)
    # the exact replay finds its own frames either way
    assert np.array_equal(a.database_frames[8:], c.database_frames[8:])


def test_orientation_weight_scales_the_distance(db: MotionDatabase) -> None:
    """The query's orientation block, turned relative to the clip's, adds
    distance proportional to the weight (the tree's weight is its square)."""
    sig = _replay(db, 1)
    wrong = sig.orientations.copy()
    tilt = Rotation.from_euler("x", 20.0, degrees=True)
    wrong[:, 0] = (Rotation.from_quat(wrong[:, 0]) * tilt).as_quat()  # the left wrist's sensor tilted
    tilted = SensorSignals(sig.times, sig.values, SENSORS, db.fps, orientations=wrong)
    costs = {}
    for w in (1.0, 2.0):
        rec = Reconstructor(
            db, SENSORS, k=1, blend=1, smoothing="none", orientation_weight=w, window=2, orientation_window=0
        )
        costs[w] = rec.run(tilted).costs
    # k = 1, window 2: the cost is the mean of two frames' nearest distances; a
    # 20° tilt is a chordal distance 2·sqrt(2)·sin(10°) ≈ 0.49 per unit weight
    assert np.median(costs[2.0][4:]) > 1.5 * np.median(costs[1.0][4:])


def test_stream_must_keep_its_mode_and_bad_settings(db: MotionDatabase) -> None:
    sig = _replay(db, 1)
    rec = Reconstructor(db, SENSORS, k=16)
    rec.push(sig.values[0], sig.orientations[0])
    with pytest.raises(ReconstructionError, match="started with orientations"):
        rec.push(sig.values[1])
    rec.reset()
    rec.push(sig.values[0])
    with pytest.raises(ReconstructionError, match="started without orientations"):
        rec.push(sig.values[1], sig.orientations[1])
    with pytest.raises(ReconstructionError, match="orientation_weight"):
        Reconstructor(db, SENSORS, orientation_weight=0.0)
    with pytest.raises(ReconstructionError, match="orientation_window"):
        Reconstructor(db, SENSORS, orientation_window=1)
    with pytest.raises(ReconstructionError, match="orientation_window"):
        Reconstructor(db, SENSORS, window=8, min_path=6, orientation_window=4)
    with pytest.raises(ReconstructionError, match="orientation_heading.*'head'"):
        Reconstructor(db, SENSORS, orientation_heading=["head"])
    with pytest.raises(SparsemocapError, match="orientation must have shape"):
        rec.reset()
        rec.push(sig.values[0], sig.orientations[0][:3])
    plain = SensorSignals(sig.times, sig.values, SENSORS, db.fps)
    with pytest.raises(SensorError, match="no sensor orientations"):
        rec.run(plain, orientation=True)
    assert (
        ReconstructorConfig().orientation_weight > 0 and list(ReconstructorConfig().orientation_heading) == []
    )


def test_missing_orientation_is_a_missing_sample(db: MotionDatabase) -> None:
    """A NaN quaternion holds the sensor's last sample like a NaN reading."""
    sig = _replay(db, 1)
    quats = sig.orientations.copy()
    quats[20:23, 1] = np.nan
    rec = Reconstructor(db, SENSORS, k=16, blend=1, smoothing="none")
    out = rec.run(SensorSignals(sig.times, sig.values, SENSORS, db.fps, orientations=quats))
    assert np.all(np.isfinite(out.motion.rotations))
    assert out.sensors == SENSORS


def test_a_sensor_without_orientation_turns_them_off(db: MotionDatabase) -> None:
    """One sensor's orientation columns empty: auto searches without (with a
    warning), orientation=True refuses naming the sensor."""
    sig = _replay(db, 1)
    quats = sig.orientations.copy()
    quats[:, 2] = np.nan
    partial = SensorSignals(sig.times, sig.values, SENSORS, db.fps, orientations=quats)
    rec = Reconstructor(db, SENSORS, k=16)
    with pytest.warns(UserWarning, match="'lankle'.*no orientation"):
        assert not rec.run(partial).orientation
    rec.reset()
    with pytest.raises(SensorError, match="'lankle'.*no orientation"):
        rec.run(partial, orientation=True)


def test_simulated_orientations_equal_the_database_features(db: MotionDatabase, tmp_path: Path) -> None:
    """`sparsemocap simulate --orientation` of a database take gives the
    orientation features the database stores (another heading frame only)."""
    take = db.clips[0]
    rec_path = tmp_path / "rec.csv"
    assert (
        main(
            ["simulate", take.source, "--out", str(rec_path), "--orientation", "--sensors", ",".join(SENSORS)]
        )
        == 0
    )
    recording = read_recording(rec_path)
    n = min(recording.n_frames, take.length)
    sim = recording.select(SENSORS).orientations[:n]
    stored = np.asarray(db.site_orientations[take.start : take.start + n][:, db.site_indices(SENSORS)], float)
    got = _core.orientation_features(sim, [2, 3])
    want = _core.orientation_features(stored, [2, 3])
    assert np.abs(got - want).max() < 0.02  # float32 storage, resampling slerp


@pytest.mark.slow
def test_orientation_lowers_the_error_on_held_out_hdm05_takes(hdm05_small4) -> None:
    """Performer out on real data (database of bk and dg in four classes,
    four takes of bd): searching with the sensors' orientations lowers the
    error, with the ankles' heading and with a pelvis sensor's."""
    db, tests = hdm05_small4
    five = (*SENSORS, "pelvis")
    takes = prepare_takes(tests, db, five, orientation=True)
    errors = {}
    for label, sensors, use in (("plain", SENSORS, False), ("ankles", SENSORS, True), ("pelvis", five, True)):
        # the orientation feature itself: the local linear corrections off
        rec = Reconstructor(db, sensors, orientation_local_regression=0.0, local_regression=0.0)
        rms = []
        for take in takes:
            rec.reset()
            out = rec.run(take.signals.select(list(sensors)), orientation=use)
            rms.append(evaluate_take(take.truth, out.motion.rotations).rms_cm)
        errors[label] = float(np.mean(rms))
    # measured (the correction off): 15.17 plain, 14.27 ankles' heading, 13.65 pelvis heading (cm)
    assert errors["ankles"] < errors["plain"] - 0.5, errors
    assert errors["pelvis"] < errors["ankles"], errors


@pytest.mark.slow
def test_evaluate_and_reconstruct_cli_with_orientation(hdm05_dir: Path, tmp_path: Path) -> None:
    """`evaluate --orientation` records the setting and searches with the
    orientations (the squat take, whose error they lower, scores below the
    plain search's; measured, k 1024: squat 12.99 against 13.41 cm without
    the correction and 13.47 with it, while the kick take is 22.67 against
    22.28 / 21.51 — on these two short takes the mean is a coin toss, so the
    error of orientations is tested on four takes above);
    `evaluate --local-regression 0` records its setting; `reconstruct`
    searches with a recording's orientations and says so."""
    classes = ("squat1Reps", "kickLFront1Reps")
    files = [p for c in classes for p in sorted((hdm05_dir / "amc" / c).glob("HDM_*.amc"))]
    db = build_database([p for p in files if "_bd_" not in p.name], tmp_path / "db", jobs=2)
    tests = [str(next(p for p in files if "_bd_" in p.name and c in p.name)) for c in classes]
    docs = {}
    for label, extra in (("plain", ["--local-regression", "0"]), ("ori", ["--orientation"])):
        out = tmp_path / label
        argv = [
            "evaluate",
            "--db",
            str(db.path),
            "--out",
            str(out),
            "--quiet",
            "--no-compare",
            *extra,
            *tests,
        ]
        assert main(argv) == 0
        docs[label] = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert (
        docs["ori"]["settings"]["orientation"] is True and docs["plain"]["settings"]["orientation"] is False
    )
    assert docs["plain"]["settings"]["local_regression"] == 0.0
    assert docs["ori"]["settings"]["local_regression"] == 3.0
    take = {label: {t["class"]: t["mean_rms_cm"] for t in d["per_take"]} for label, d in docs.items()}
    assert take["ori"]["squat1Reps"] < take["plain"]["squat1Reps"] - 0.2, take

    rec_path = tmp_path / "rec.npz"
    assert (
        main(["simulate", tests[0], "--out", str(rec_path), "--orientation", "--sensors", ",".join(SENSORS)])
        == 0
    )
    for extra, used in (([], True), (["--no-orientation"], False)):
        bvh = tmp_path / f"out{used}.bvh"
        code = main(
            ["reconstruct", "--db", str(db.path), "--input", str(rec_path), "--out", str(bvh), "-q", *extra]
        )
        assert code == 0 and bvh.is_file()
    # the summary says which
    import contextlib
    import io

    buf, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(err):
        main(
            ["reconstruct", "--db", str(db.path), "--input", str(rec_path), "--out", str(tmp_path / "s.bvh")]
        )
    assert json.loads(buf.getvalue())["orientation"] is True
    assert "searching with the recording's sensor orientations" in err.getvalue()


def test_experiments_accept_orientation(tmp_path: Path) -> None:
    """``evaluate --experiment … --orientation`` runs (synthetic folds; the
    real-data comparison is in test_experiments.py) and records the setting."""
    from mocap_fixtures import write_performer

    for performer, scale in (("aa", 1.0), ("bb", 1.1)):
        write_performer(tmp_path / "data", performer, "wave", takes=2, n_frames=130, scale=scale)
    argv = ["evaluate", "--experiment", "stats", "--data", str(tmp_path / "data"), "--cache", str(tmp_path / "c"),
            "--jobs", "1", "-k", "16", "--out", str(tmp_path / "o"), "-q", "--orientation"]  # fmt: skip
    assert main(argv) == 0
    doc = json.loads((tmp_path / "o" / "results.json").read_text(encoding="utf-8"))
    assert doc["settings"]["orientation"] is True
    assert doc["experiments"]["stats"]["total"]["frames"] > 0


def test_local_regression_turns_the_blend_and_keeps_positions_consistent(db: MotionDatabase) -> None:
    """A stream with orientations gets the local linear correction by
    default (orientation_local_regression): its rotations differ from the
    plain blend's (0 = off), a huge ridge gives the blend back, and the joint
    positions are the forward kinematics of the corrected rotations."""
    from sparsemocap.forward_kinematics import motion_positions
    from sparsemocap.skeleton import Motion

    sig = _replay(db, 2, yaw_deg=40.0)
    noisy = SensorSignals(sig.times, sig.values + 0.3, SENSORS, db.fps, orientations=sig.orientations)
    kw = dict(k=64, smoothing="none")
    cfg = Reconstructor(db, SENSORS, k=16).config
    assert cfg.orientation_local_regression == 3.0 and cfg.local_regression_orientation_block
    assert cfg.local_regression_paths == 128 and cfg.local_regression_sigma == 12.0
    assert cfg.local_regression_max_distance == 3.0
    corrected = Reconstructor(db, SENSORS, **kw).run(noisy)
    plain = Reconstructor(db, SENSORS, orientation_local_regression=0.0, **kw).run(noisy)
    huge = Reconstructor(db, SENSORS, orientation_local_regression=1e12, **kw).run(noisy)
    moved = np.abs(np.sum(corrected.motion.rotations * plain.motion.rotations, axis=-1))
    assert moved.min() < 1 - 1e-6  # the correction turns joints
    back = np.abs(np.sum(huge.motion.rotations * plain.motion.rotations, axis=-1))
    assert back.min() > 1 - 1e-9

    # positions: FK of the corrected rotations, not the blended paths' mean
    # positions (a rotation about the root, the integrated heading, apart:
    # compare each joint's distance from the root)
    def fk_norms(result) -> np.ndarray:
        rot = result.motion.rotations
        pos = motion_positions(Motion(db.skeleton, db.fps, np.zeros((len(rot), 3)), rot)).positions
        return np.linalg.norm(pos - pos[:, :1], axis=-1)

    np.testing.assert_allclose(
        np.linalg.norm(corrected.joint_positions, axis=-1), fk_norms(corrected), atol=1e-6
    )
    assert np.abs(np.linalg.norm(plain.joint_positions, axis=-1) - fk_norms(plain)).max() > 1e-4
    # streams without orientations have their own correction (local_regression,
    # default 3 since session 8): 0 turns it off, and its ridge matters
    without = SensorSignals(sig.times, sig.values + 0.3, SENSORS, db.fps)
    a = Reconstructor(db, SENSORS, **kw).run(without).motion.rotations
    b = Reconstructor(db, SENSORS, local_regression=3.0, **kw).run(without).motion.rotations
    off = Reconstructor(db, SENSORS, local_regression=0.0, **kw).run(without).motion.rotations
    c = Reconstructor(db, SENSORS, local_regression=30.0, **kw).run(without).motion.rotations
    np.testing.assert_array_equal(a, b)
    assert np.abs(np.sum(a * off, axis=-1)).min() < 1 - 1e-6
    assert np.abs(np.sum(a * c, axis=-1)).min() < 1 - 1e-6
    with pytest.raises(ReconstructionError, match="orientation_local_regression"):
        Reconstructor(db, SENSORS, orientation_local_regression=-1.0)
    with pytest.raises(ReconstructionError, match="local_regression_sigma"):
        Reconstructor(db, SENSORS, local_regression_sigma=float("nan"))
    with pytest.raises(ReconstructionError, match="local_regression_max_distance"):
        Reconstructor(db, SENSORS, local_regression_max_distance=-1.0)


@pytest.mark.slow
def test_local_regression_is_robust_on_a_small_database(hdm05_small4) -> None:
    """The default correction with orientations (the orientation block,
    ridge 3, 128 paths, sigma 12, its extrapolation limited to 3 standard
    deviations) on the 3,000-frame, four-class database of the test above:
    better than no correction, also on the squat take, whose query lies
    about ten standard deviations outside its candidates' orientations;
    without the limit the same fit makes that take 3.8 cm worse
    (docs/accuracy.md (n); measured: off 14.27 cm mean, squat 13.17;
    default 13.60, squat 12.38; no limit 14.77, squat 16.92)."""
    db, tests = hdm05_small4
    takes = prepare_takes(tests, db, SENSORS, orientation=True)
    errors = {}
    for label, settings in (
        ("off", dict(orientation_local_regression=0.0)),
        ("default", {}),
        ("unlimited", dict(local_regression_max_distance=0.0)),
    ):
        rec = Reconstructor(db, SENSORS, **settings)
        rms = []
        for take in takes:
            rec.reset()
            out = rec.run(take.signals, orientation=True)
            rms.append(evaluate_take(take.truth, out.motion.rotations).rms_cm)
        errors[label] = np.array(rms)
    squat = SMALL4_CLASSES.index("squat1Reps")
    assert errors["unlimited"][squat] > errors["off"][squat] + 2.0, errors
    assert errors["default"][squat] < errors["off"][squat], errors
    assert errors["default"].mean() < errors["off"].mean() - 0.4, errors
    assert errors["default"].mean() < errors["unlimited"].mean() - 0.8, errors


@pytest.mark.slow
def test_local_regression_without_orientations_on_a_small_database(hdm05_small4) -> None:
    """The correction without orientations of docs/accuracy.md (n), the
    default since session 8 ((s): the newest readings' block, each path's
    differences averaged over its last 4 nodes, the correction low-passed
    0.5) on the 3,000-frame database: the mean error of the four bd takes
    drops against local_regression=0 (measured with the defaults, k 1024
    and limit 3: 14.92 -> 14.65 cm, two of the four takes better, jog -0.61
    and kick -1.38, squat +0.83; in session 7, k 512 and limit 2: 15.17 ->
    14.63, three better); pushing frame by frame gives run()'s
    output (the lag history and the low-pass state are the stream's), and
    lags 1 without the low-pass is another output."""
    db, tests = hdm05_small4
    takes = prepare_takes(tests, db, SENSORS)
    errors = {}
    for label, settings in (("off", dict(local_regression=0.0)), ("on", {})):
        rec = Reconstructor(db, SENSORS, **settings)
        rms = []
        for take in takes:
            rec.reset()
            out = rec.run(take.signals)
            rms.append(evaluate_take(take.truth, out.motion.rotations).rms_cm)
        errors[label] = np.array(rms)
    assert errors["on"].mean() < errors["off"].mean() - 0.15, errors
    assert (errors["on"] < errors["off"]).sum() >= 2, errors
    rec = Reconstructor(db, SENSORS)
    cfg = rec.config
    assert (cfg.local_regression, cfg.local_regression_readings_block) == (3.0, True)
    assert (cfg.local_regression_lags, cfg.local_regression_smoothing) == (4, 0.5)
    sig = takes[2].signals
    whole = rec.run(sig).motion.rotations
    rec.reset()
    pushed = np.stack([np.asarray(rec.push(sig.values[t]).rotations) for t in range(sig.values.shape[0])])
    np.testing.assert_allclose(pushed.reshape(whole.shape), whole, atol=1e-6)
    other = (
        Reconstructor(db, SENSORS, local_regression_lags=1, local_regression_smoothing=1.0)
        .run(sig)
        .motion.rotations
    )
    assert np.abs(np.sum(other * whole, axis=-1)).min() < 1 - 1e-6


@pytest.mark.slow
def test_local_regression_lowers_the_error_of_held_out_takes(
    hdm05_dir: Path, hdm05_db_without_bd: Path
) -> None:
    """The local linear correction (on by default with orientations) on six
    bd takes of six classes against the database of bk and dg: the mean
    error drops (measured with the session-7 default 14.93 -> 13.74 cm,
    five of six takes better, kick +0.4; the session-6 default 14.02, every
    take better; on the 3,000-frame database of the test above 14.27 ->
    13.60, session 6 13.74)."""
    db = MotionDatabase.open(hdm05_db_without_bd)
    classes = ("jogLeftCircle4StepsRstart", "squat1Reps", "kickLFront1Reps", "grabHighR", "throwBasketball",
               "depositFloorR")  # fmt: skip
    tests = [sorted((hdm05_dir / "amc" / c).glob("HDM_bd_*.amc"))[0] for c in classes]
    takes = prepare_takes(tests, db, SENSORS, orientation=True)
    errors = {}
    for label, ridge in (("off", 0.0), ("on", None)):
        rec = Reconstructor(db, SENSORS, orientation_local_regression=ridge)
        rms = []
        for take in takes:
            rec.reset()
            out = rec.run(take.signals, orientation=True)
            rms.append(evaluate_take(take.truth, out.motion.rotations).rms_cm)
        errors[label] = np.array(rms)
    assert errors["on"].mean() < errors["off"].mean() - 0.5, errors
    assert (errors["on"] < errors["off"]).sum() >= 4, errors
