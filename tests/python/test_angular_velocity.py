"""Angular velocity input (a gyroscope; issue 10, docs/accuracy.md (k)):
each sensor's rate in its own frame as search features of the C++
Reconstructor, the database's from its stored site orientations."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest
from mocap_fixtures import build_two_walkers
from scipy.spatial.transform import Rotation

from sparsemocap import _core
from sparsemocap.cli import main
from sparsemocap.database import MotionDatabase, build_database
from sparsemocap.errors import ReconstructionError, SensorError, SparsemocapError
from sparsemocap.evaluation.experiments import prepare_takes
from sparsemocap.evaluation.metrics import evaluate_take
from sparsemocap.reconstruction import Reconstructor, ReconstructorConfig
from sparsemocap.virtual_sensors import SensorSignals

SENSORS = ("lwrist", "rwrist", "lankle", "rankle")


def numpy_rates(quats: np.ndarray, yaw_rate: np.ndarray, fps: float) -> np.ndarray:
    """[T, n, 4] sensor -> heading-frame rotations of one clip and its [T]
    root yaw rate -> [T, n, 3] rates in each sensor's frame (SciPy): the
    world rotation is R_y(psi) R with psi the integrated yaw rate, and the
    central difference of the world rotations, one-sided at the ends."""
    t_n, n, _ = quats.shape
    psi = np.concatenate([[0.0], np.cumsum(0.5 * (yaw_rate[1:] + yaw_rate[:-1]) / fps)])
    world = [
        Rotation.from_rotvec(np.outer(psi, [0.0, 1.0, 0.0])) * Rotation.from_quat(quats[:, i])
        for i in range(n)
    ]
    out = np.zeros((t_n, n, 3))
    for t in range(t_n):
        a, b = max(t - 1, 0), min(t + 1, t_n - 1)
        for i in range(n):
            out[t, i] = (world[i][a].inv() * world[i][b]).as_rotvec() * fps / (b - a)
    return out


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> MotionDatabase:
    return build_two_walkers(tmp_path_factory.mktemp("corpus"), tmp_path_factory.mktemp("db") / "db")


def _rates(db: MotionDatabase, clip: int) -> np.ndarray:
    """The database's own angular velocities of a clip's SENSORS, [T, 4, 3]."""
    c = db.clips[clip]
    rows = slice(c.start, c.start + c.length)
    got = _core.angular_velocity_features(
        db.site_orientations[rows],
        db.root_yaw_rate[rows],
        np.zeros(c.length, np.int32),
        db.site_indices(SENSORS),
        db.fps,
    )
    return got.reshape(c.length, len(SENSORS), 3).astype(np.float64)


def _replay(db: MotionDatabase, clip: int) -> SensorSignals:
    c = db.clips[clip]
    rows = slice(c.start, c.start + c.length)
    values = np.array(db.accelerations[rows][:, db.site_indices(SENSORS)], float)
    return SensorSignals(
        np.arange(c.length) / db.fps, values, SENSORS, db.fps, angular_velocities=_rates(db, clip)
    )


def test_database_rates_match_numpy(db: MotionDatabase) -> None:
    """The C++ rates of every clip equal the SciPy central difference of the
    world rotations; the whole database at once restarts at each clip."""
    idx = db.site_indices(SENSORS)
    whole = _core.angular_velocity_features(
        db.site_orientations, db.root_yaw_rate, db.clip_index, idx, db.fps
    ).reshape(-1, len(SENSORS), 3)
    for i, c in enumerate(db.clips):
        rows = slice(c.start, c.start + c.length)
        want = numpy_rates(
            np.asarray(db.site_orientations[rows][:, idx], float),
            np.asarray(db.root_yaw_rate[rows], float),
            db.fps,
        )
        np.testing.assert_allclose(_rates(db, i), want, atol=2e-3)
        np.testing.assert_allclose(whole[rows], want, atol=2e-3)
    assert np.abs(whole).max() > 1.0  # walkers' limbs swing: real rates


def test_replay_with_angular_velocities_follows_the_clip(db: MotionDatabase) -> None:
    c = db.clips[1]
    rec = Reconstructor(db, SENSORS, k=16, blend=1, smoothing="none")
    out = rec.run(_replay(db, 1))
    assert out.angular_velocity and not out.orientation
    assert np.array_equal(out.database_frames[8:], np.arange(c.start, c.start + c.length)[8:])
    np.testing.assert_allclose(out.costs[8:], 0.0, atol=2e-3)


def test_without_angular_velocities_nothing_changes(db: MotionDatabase) -> None:
    sig = _replay(db, 2)
    plain = SensorSignals(sig.times, sig.values, SENSORS, db.fps)
    rec = Reconstructor(db, SENSORS, k=32)
    a = rec.run(plain)
    rec.reset()
    b = rec.run(sig, angular_velocity=False)
    assert not a.angular_velocity and not b.angular_velocity
    np.testing.assert_array_equal(a.motion.rotations, b.motion.rotations)
    np.testing.assert_array_equal(a.costs, b.costs)


def test_weight_scales_the_distance_and_wrong_rates_cost(db: MotionDatabase) -> None:
    """Rates off by 1 rad/s on one sensor add distance in proportion to the
    weight (the tree's weight is its square); push equals run."""
    sig = _replay(db, 1)
    off = sig.angular_velocities.copy()
    off[:, 0, 0] += 1.0
    shifted = SensorSignals(sig.times, sig.values, SENSORS, db.fps, angular_velocities=off)
    costs = {}
    for w in (1.0, 2.0):
        rec = Reconstructor(db, SENSORS, k=1, blend=1, smoothing="none", window=2, angular_velocity_weight=w)
        costs[w] = rec.run(shifted).costs
        rec.reset()
        pushed = [rec.push(shifted.values[t], angular_velocity=off[t]).cost for t in range(sig.n_frames)]
        np.testing.assert_allclose(pushed, costs[w])
    assert np.median(costs[2.0][4:]) > 1.5 * np.median(costs[1.0][4:])


def test_stream_mode_bad_settings_and_missing_rates(db: MotionDatabase) -> None:
    sig = _replay(db, 1)
    rec = Reconstructor(db, SENSORS, k=16)
    rec.push(sig.values[0], angular_velocity=sig.angular_velocities[0])
    with pytest.raises(ReconstructionError, match="started with angular velocities"):
        rec.push(sig.values[1])
    rec.reset()
    rec.push(sig.values[0])
    with pytest.raises(ReconstructionError, match="started without angular velocities"):
        rec.push(sig.values[1], angular_velocity=sig.angular_velocities[1])
    with pytest.raises(SparsemocapError, match="angular_velocity must have shape"):
        rec.reset()
        rec.push(sig.values[0], angular_velocity=sig.angular_velocities[0][:3])
    with pytest.raises(ReconstructionError, match="angular_velocity_weight"):
        Reconstructor(db, SENSORS, angular_velocity_weight=-1.0)
    with pytest.raises(ReconstructionError, match="angular_velocity_lowpass"):
        Reconstructor(db, SENSORS, angular_velocity_lowpass=0.0)
    plain = SensorSignals(sig.times, sig.values, SENSORS, db.fps)
    with pytest.raises(SensorError, match="no angular velocities"):
        rec.run(plain, angular_velocity=True)
    cfg = ReconstructorConfig()
    assert cfg.angular_velocity_weight == 4.0 and cfg.angular_velocity_lowpass == 0.5
    # a NaN rate holds the sensor's last sample like a NaN reading
    rates = sig.angular_velocities.copy()
    rates[20:23, 1] = np.nan
    rec = Reconstructor(db, SENSORS, k=16, blend=1, smoothing="none")
    out = rec.run(SensorSignals(sig.times, sig.values, SENSORS, db.fps, angular_velocities=rates))
    assert np.all(np.isfinite(out.motion.rotations)) and out.sensors == SENSORS
    # a sensor with no rates at all: auto searches without (warning), True refuses
    rates[:, 2] = np.nan
    partial = SensorSignals(sig.times, sig.values, SENSORS, db.fps, angular_velocities=rates)
    rec.reset()
    with pytest.warns(UserWarning, match="'lankle'.*no angular velocity"):
        assert not rec.run(partial).angular_velocity
    rec.reset()
    with pytest.raises(SensorError, match="'lankle'.*no angular velocity"):
        rec.run(partial, angular_velocity=True)


def test_with_orientations_too(db: MotionDatabase) -> None:
    """Both optional inputs at once (a fused 9-axis IMU): the replay with the
    clip's orientations and rates finds its own frames."""
    c = db.clips[0]
    sig = _replay(db, 0)
    rows = slice(c.start, c.start + c.length)
    quats = np.array(db.site_orientations[rows][:, db.site_indices(SENSORS)], float)
    both = SensorSignals(
        sig.times, sig.values, SENSORS, db.fps, orientations=quats, angular_velocities=sig.angular_velocities
    )
    rec = Reconstructor(db, SENSORS, k=16, blend=1, smoothing="none")
    out = rec.run(both)
    assert out.orientation and out.angular_velocity
    assert np.array_equal(out.database_frames[8:], np.arange(c.start, c.start + c.length)[8:])


@pytest.mark.slow
def test_angular_velocity_lowers_the_error_on_held_out_hdm05_takes(hdm05_small4) -> None:
    """Performer out on real data (database of bk and dg in four classes,
    four takes of bd, their virtual gyroscopes simulated from the source
    rate): searching with the angular velocities lowers the error; with
    orientations too, it stays about orientation's."""
    db, tests = hdm05_small4
    takes = prepare_takes(tests, db, SENSORS, orientation=True, angular_velocity=True)
    errors = {}
    for label, ori, gyro in (
        ("plain", False, False),
        ("gyro", False, True),
        ("ori", True, False),
        ("both", True, True),
    ):
        rec = Reconstructor(db, SENSORS)
        rms = []
        for take in takes:
            rec.reset()
            out = rec.run(take.signals, orientation=ori, angular_velocity=gyro)
            assert out.angular_velocity is gyro and out.orientation is ori
            rms.append(evaluate_take(take.truth, out.motion.rotations).rms_cm)
        errors[label] = float(np.mean(rms))
    # measured: 15.17 plain, 14.72 gyroscope, 14.27 orientation, 14.43 both (cm); on
    # the full folds both is 0.2 cm better than orientation alone, on four takes not
    assert errors["gyro"] < errors["plain"] - 0.3, errors
    assert errors["both"] < errors["plain"] - 0.5 and errors["both"] < errors["ori"] + 0.3, errors


@pytest.mark.slow
def test_simulate_evaluate_and_reconstruct_cli_with_angular_velocity(hdm05_dir: Path, tmp_path: Path) -> None:
    """`evaluate --angular-velocity` records the setting and searches with the
    simulated rates; `reconstruct` searches with a recording's gyroscope columns
    (written by `simulate --angular-velocity`) and says so."""
    classes = ("squat1Reps", "kickLFront1Reps")
    files = [p for c in classes for p in sorted((hdm05_dir / "amc" / c).glob("HDM_*.amc"))]
    db = build_database([p for p in files if "_bd_" not in p.name], tmp_path / "db", jobs=2)
    tests = [str(next(p for p in files if "_bd_" in p.name and c in p.name)) for c in classes]
    docs = {}
    for label, extra in (("plain", []), ("gyro", ["--angular-velocity"])):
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
    assert docs["gyro"]["settings"]["angular_velocity"] is True
    assert docs["plain"]["settings"]["angular_velocity"] is False
    # the rates reach the search (on two takes of a two-class database the
    # error is not lower: 18.71 against 18.35 cm; the held-out test above and
    # docs/accuracy.md (k) measure the gain)
    assert abs(docs["gyro"]["mean_rms_cm"] - docs["plain"]["mean_rms_cm"]) > 0.05

    rec_path = tmp_path / "rec.csv"
    argv = [
        "simulate",
        tests[0],
        "--out",
        str(rec_path),
        "--angular-velocity",
        "--sensors",
        ",".join(SENSORS),
    ]
    assert main(argv) == 0
    summaries = {}
    for extra in ([], ["--no-angular-velocity"]):
        buf, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(err):
            code = main(
                [
                    "reconstruct",
                    "--db",
                    str(db.path),
                    "--input",
                    str(rec_path),
                    "--out",
                    str(tmp_path / "o.bvh"),
                    *extra,
                ]
            )
        assert code == 0
        summaries[bool(extra)] = (json.loads(buf.getvalue()), err.getvalue())
    assert summaries[False][0]["angular_velocity"] is True
    assert "searching with the recording's angular velocities" in summaries[False][1]
    assert summaries[True][0]["angular_velocity"] is False


def test_reconstruct_cli_turns_off_an_input_a_sensor_lacks(db: MotionDatabase, tmp_path: Path) -> None:
    """A recording whose lankle has no orientation and no rate at all: the
    command warns and searches without them (it used to refuse the
    orientations), and gives the poses of --no-orientation --no-angular-velocity."""
    from dataclasses import replace

    from sparsemocap.bvh import read_bvh
    from sparsemocap.recording import write_recording

    sig = _replay(db, 1)
    c = db.clips[1]
    rows = slice(c.start, c.start + c.length)
    quats = np.array(db.site_orientations[rows][:, db.site_indices(SENSORS)], float)
    quats[:, 2] = np.nan
    rates = sig.angular_velocities.copy()
    rates[:, 2] = np.nan
    path = write_recording(tmp_path / "rec.csv", replace(sig, orientations=quats, angular_velocities=rates))
    base = ["reconstruct", "--db", str(db.path), "--input", str(path), "-k", "16"]
    buf, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(err):
        assert main([*base, "--out", str(tmp_path / "auto.bvh")]) == 0
    summary = json.loads(buf.getvalue())
    assert summary["orientation"] is False and summary["angular_velocity"] is False
    assert "'lankle'] have no orientation" in err.getvalue()
    assert "'lankle'] have no angular velocity" in err.getvalue()
    off = [*base, "--out", str(tmp_path / "off.bvh"), "--no-orientation", "--no-angular-velocity", "-q"]
    assert main(off) == 0
    np.testing.assert_array_equal(
        read_bvh(tmp_path / "auto.bvh").rotations, read_bvh(tmp_path / "off.bvh").rotations
    )
