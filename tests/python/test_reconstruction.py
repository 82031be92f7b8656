"""The Reconstructor on hand-built databases where the answer is known."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from mocap_fixtures import write_performer
from page_fetch import fetch_while_running

from sparsemocap.database import MotionDatabase, build_database
from sparsemocap.errors import ReconstructionError, SensorError
from sparsemocap.reconstruction import Reconstructor, SensorDroppedWarning
from sparsemocap.virtual_sensors import SensorSignals

SENSORS = ("lwrist", "rwrist", "lankle", "rankle")


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> MotionDatabase:
    root = tmp_path_factory.mktemp("corpus")
    write_performer(root, "aa", "walk", takes=2, n_frames=240)
    write_performer(root, "bb", "walk", takes=2, n_frames=200, scale=1.05)
    return build_database([root], tmp_path_factory.mktemp("db") / "db")


def _replay(db: MotionDatabase, clip: int, sensors=SENSORS) -> SensorSignals:
    c = db.clips[clip]
    idx = db.site_indices(sensors)
    values = np.array(db.accelerations[c.start : c.start + c.length][:, idx], dtype=np.float64)
    return SensorSignals(np.arange(c.length) / db.fps, values, tuple(sensors), db.fps)


def test_replaying_a_clip_returns_its_frames(db: MotionDatabase) -> None:
    c = db.clips[2]
    # blend 1: the best path's own pose (the default kernel blend mixes in its neighbours)
    rec = Reconstructor(db, SENSORS, k=16, blend=1, smoothing="none")
    out = rec.run(_replay(db, 2))
    expected = np.arange(c.start, c.start + c.length)
    # after the window has filled, the best path follows the clip exactly
    assert np.array_equal(out.database_frames[8:], expected[8:])
    np.testing.assert_allclose(out.joint_positions[8:], db.joint_positions[expected[8:]], atol=1e-6)
    assert out.stats["frames"] == c.length
    assert out.motion.n_frames == c.length and out.motion.fps == db.fps
    norms = np.linalg.norm(out.motion.rotations, axis=-1)
    np.testing.assert_allclose(norms, 1.0, atol=1e-6)


def test_switching_reconstruction_off_gives_temporal_edges_only(db: MotionDatabase) -> None:
    rec = Reconstructor(db, SENSORS, k=16, reconstruct_accelerations=False)
    out = rec.run(_replay(db, 1))
    assert out.stats["reconstructed_frames"] == 0
    assert out.stats["ratio"] == 0.0
    assert not out.reconstructed.any()


def test_jump_between_clips_uses_a_reconstruction_edge(db: MotionDatabase) -> None:
    a, b = _replay(db, 0), _replay(db, 3)
    values = np.concatenate([a.values[:30], b.values[10:40]])
    jump = SensorSignals(np.arange(60) / db.fps, values, SENSORS, db.fps)
    with_rec = Reconstructor(db, SENSORS, k=16, smoothing="none").run(jump)
    assert with_rec.stats["reconstructed_frames"] >= 1
    c3 = db.clips[3]
    assert c3.start + 30 <= with_rec.database_frames[-1] < c3.start + c3.length


def test_blend_and_smoothing_give_unit_quaternions(db: MotionDatabase) -> None:
    rec = Reconstructor(db, SENSORS, k=32, blend=4, n_paths=8, smoothing="causal")
    out = rec.run(_replay(db, 1))
    np.testing.assert_allclose(np.linalg.norm(out.motion.rotations, axis=-1), 1.0, atol=1e-6)
    offline = Reconstructor(db, SENSORS, k=32, blend=4).run(_replay(db, 1), smoothing="zero-phase")
    np.testing.assert_allclose(np.linalg.norm(offline.motion.rotations, axis=-1), 1.0, atol=1e-6)


def test_short_gap_is_held(db: MotionDatabase) -> None:
    signals = _replay(db, 2)
    signals.values[20:23, 1] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = Reconstructor(db, SENSORS, k=16, max_gap=5).run(signals)
    assert out.motion.n_frames == signals.n_frames
    assert out.sensors == SENSORS


def test_long_gap_drops_the_sensor_with_a_warning(db: MotionDatabase) -> None:
    signals = _replay(db, 2)
    signals.values[20:, 3] = np.nan
    with pytest.warns(SensorDroppedWarning, match="rankle"):
        out = Reconstructor(db, SENSORS, k=16, max_gap=3).run(signals)
    assert out.motion.n_frames == signals.n_frames
    assert out.sensors == SENSORS[:3]
    assert np.isfinite(out.joint_positions).all()


def test_sensor_comes_back(db: MotionDatabase) -> None:
    signals = _replay(db, 2)
    signals.values[10:20, 0] = np.nan
    rec = Reconstructor(db, SENSORS, k=16, max_gap=2)
    with pytest.warns(SensorDroppedWarning):
        poses = [rec.push(f) for f in signals.values[:30]]
    assert poses[15].sensors == SENSORS[1:]
    assert poses[-1].sensors == SENSORS


def test_other_frame_rate_is_resampled(db: MotionDatabase) -> None:
    sig = _replay(db, 1)
    t = np.arange(0, sig.times[-1] + 1e-9, 1 / 60)
    up = np.stack(
        [np.stack([np.interp(t, sig.times, sig.values[:, s, a]) for a in range(3)], -1) for s in range(4)], 1
    )
    with pytest.warns(UserWarning, match="resampled"):
        out = Reconstructor(db, SENSORS, k=16).run(SensorSignals(t, up, SENSORS, 60.0))
    assert out.motion.n_frames == sig.n_frames


def test_bad_inputs(db: MotionDatabase) -> None:
    sig = _replay(db, 1, sensors=("lwrist", "rwrist"))
    with pytest.raises(SensorError, match="lacks sensor"):
        Reconstructor(db, SENSORS, k=16).run(sig)
    with pytest.raises(ReconstructionError, match="mode"):
        Reconstructor(db, SENSORS, k=16, mode="magic")
    with pytest.raises(ReconstructionError, match="k must be"):
        Reconstructor(db, SENSORS, k=10**9)
    rec = Reconstructor(db, SENSORS, k=16)
    with pytest.raises(SensorError, match="no sensor has delivered"):
        rec.push(np.full((4, 3), np.nan))


def test_reconstruct_cli_writes_bvh(
    db: MotionDatabase, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from sparsemocap.bvh import read_bvh
    from sparsemocap.cli import main
    from sparsemocap.recording import write_recording

    rec_path = write_recording(tmp_path / "rec.csv", _replay(db, 1))
    out = tmp_path / "out.bvh"
    assert (
        main(
            [
                "reconstruct",
                "--db",
                str(db.path),
                "--input",
                str(rec_path),
                "--out",
                str(out),
                "-k",
                "16",
                "--positions",
                str(tmp_path / "pos.npz"),
                "--no-accel-reconstruction",
            ]
        )
        == 0
    )
    assert '"reconstructed_frames": 0' in capsys.readouterr().out
    motion = read_bvh(out)
    assert motion.n_frames == db.clips[1].length
    assert abs(motion.fps - db.fps) < 1e-9
    pos = np.load(tmp_path / "pos.npz")
    assert pos["positions"].shape == (db.clips[1].length, db.skeleton.n_nodes, 3)


def test_quaternion_helpers_match_scipy() -> None:
    from scipy.spatial.transform import Rotation

    from sparsemocap.rotations import quat_multiply, yaw_apply, yaw_quat

    rng = np.random.default_rng(1)
    a, b = Rotation.random(50, random_state=2), Rotation.random(50, random_state=3)
    ours = Rotation.from_quat(quat_multiply(a.as_quat(), b.as_quat()))
    np.testing.assert_allclose((ours * (a * b).inv()).magnitude(), 0.0, atol=1e-7)
    for angle in rng.uniform(-4, 4, 5):
        r = Rotation.from_rotvec([0, angle, 0])
        v = rng.normal(size=3)
        np.testing.assert_allclose(yaw_apply(angle, v), r.apply(v), atol=1e-12)
        np.testing.assert_allclose(Rotation.from_quat(yaw_quat(angle)).apply(v), r.apply(v), atol=1e-12)


def test_optimise_mode_replays_a_clip(db: MotionDatabase) -> None:
    c = db.clips[2]
    out = Reconstructor(db, SENSORS, k=16, mode="optimise", smoothing="none", blend_weighting="inverse").run(
        _replay(db, 2)
    )
    expected = np.arange(c.start, c.start + c.length)
    # on an exact replay the best candidate is the clip's own frame (and, with
    # 1/cost weights, dominates the prior); the solved
    # pose stays near it (the smoothness term lags a moving pose by a little)
    err = np.linalg.norm(out.joint_positions[10:] - db.joint_positions[expected[10:]], axis=-1)
    assert err.mean() < 0.04 and err.max() < 0.1
    np.testing.assert_allclose(np.linalg.norm(out.motion.rotations, axis=-1), 1.0, atol=1e-9)


def test_optimise_mode_survives_a_dropped_sensor(db: MotionDatabase) -> None:
    signals = _replay(db, 1)
    signals.values[15:, 0] = np.nan
    with pytest.warns(SensorDroppedWarning):
        out = Reconstructor(db, SENSORS, k=16, mode="optimise", max_gap=2).run(signals)
    assert out.sensors == SENSORS[1:] and np.isfinite(out.motion.rotations).all()


def test_reconstruct_cli_live_view(db: MotionDatabase, tmp_path: Path) -> None:
    import socket
    import threading

    from sparsemocap.cli import main
    from sparsemocap.recording import write_recording

    pytest.importorskip("viser")
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    rec_path = write_recording(tmp_path / "rec.csv", _replay(db, 3))
    out = tmp_path / "out.bvh"
    status: list[int] = []
    worker = threading.Thread(
        target=lambda: status.append(
            main(
                [
                    "reconstruct",
                    "--db",
                    str(db.path),
                    "--input",
                    str(rec_path),
                    "--out",
                    str(out),
                    "-k",
                    "16",
                    "--view",
                    "--port",
                    str(port),
                    "-q",
                ]
            )
        )
    )
    worker.start()
    page = fetch_while_running(worker, port)
    assert not worker.is_alive() and status == [0]
    assert b"<html" in page.lower()
    assert out.is_file()


def test_one_config_with_the_defaults(db: MotionDatabase) -> None:
    from sparsemocap.reconstruction import ReconstructorConfig, make_config

    cfg = ReconstructorConfig()
    # the defaults measured on the folds (docs/accuracy.md)
    assert (cfg.k, cfg.graph.window, cfg.graph.max_step, cfg.graph.n_paths, cfg.blend) == (1024, 8, 2, 64, 64)
    assert (cfg.mode, cfg.smoothing, cfg.smoothing_alpha, cfg.max_gap) == ("select", "causal", 0.5, 5)
    assert tuple(cfg.sensors) == SENSORS and cfg.graph.accel_edges
    assert repr(cfg).startswith("ReconstructorConfig(sensors=['lwrist'")
    rec = Reconstructor(db, SENSORS, k=16, config=ReconstructorConfig(max_gap=2, blend=4))
    assert (rec.config.k, rec.config.max_gap, rec.config.blend) == (16, 2, 4)
    optimise = Reconstructor(db, SENSORS, k=16, mode="optimise", n_paths=16, blend=16).config
    assert (optimise.graph.n_paths, optimise.blend) == (32, 32)  # raised to the solver's candidates
    off = Reconstructor(db, SENSORS, k=16, reconstruct_accelerations=False).config
    assert not off.graph.accel_edges
    for kwargs, field in [
        ({"smoothing_alpha": 0.0}, "smoothing_alpha"),
        ({"blend": 65}, "blend"),  # more than the 64 paths the graph reports
        ({"window": 1}, r"graph\.window"),
        ({"min_path": 2}, r"graph\.min_path"),
        ({"weights": [1.0, -1.0, 1.0, 1.0]}, "weights"),
        ({"sensors": ["lwrist", "lwrist"]}, "sensors"),
        ({"smoothing": "zero-phase"}, "smoothing"),
    ]:
        with pytest.raises(ReconstructionError, match=field):
            make_config(**kwargs)
    with pytest.raises(ReconstructionError, match="max_gap must be >= 0"):
        make_config(max_gap=-1)
    with pytest.raises(ReconstructionError, match="no sensor site 'nose'"):
        Reconstructor(db, ["lwrist", "nose"], k=16)


def test_concurrent_use_of_one_instance_is_refused(db: MotionDatabase) -> None:
    rec = Reconstructor(db, SENSORS, k=16)
    signals = _replay(db, 1)

    def reenter(t: int, pose: object, reading: np.ndarray) -> None:
        rec.push(reading)  # a second call while run() is in progress

    with pytest.raises(ReconstructionError, match="not thread-safe"):
        rec.run(signals, on_frame=reenter)
    rec.reset()
    assert rec.run(signals).motion.n_frames == signals.n_frames  # still usable


def test_in_memory_subset_database(db: MotionDatabase) -> None:
    from sparsemocap.evaluation.experiments import subset_database

    sub = subset_database(db, [0, 1, 3])
    assert sub.core is None
    # the best path's pose alone (blend 1): an exact replay must give the clip's frames
    out = Reconstructor(sub, SENSORS, k=16, smoothing="none", blend=1).run(_replay(db, 3))
    c = sub.clips[2]  # clip 3 of db
    expected = np.arange(c.start, c.start + c.length)
    assert np.array_equal(out.database_frames[8:], expected[8:])
    np.testing.assert_allclose(out.joint_positions[8:], sub.joint_positions[expected[8:]], atol=1e-6)


def test_database_of_another_gravity_is_refused(db: MotionDatabase) -> None:
    from sparsemocap.evaluation.experiments import subset_database

    sub = subset_database(db, [0, 1])
    sub.manifest = dict(sub.manifest, gravity=[0.0, -9.80665, 0.0])
    with pytest.raises(ReconstructionError, match="gravity"):
        Reconstructor(sub, SENSORS, k=16)


def test_the_default_k_fits_a_small_database(db: MotionDatabase) -> None:
    """The default k (1024) on a database of fewer frames takes every frame;
    a k given explicitly must still fit and is refused naming the field."""
    assert db.n_frames < 1024
    assert Reconstructor(db, SENSORS).config.k == db.n_frames
    assert Reconstructor(db, SENSORS, k=16).config.k == 16
    with pytest.raises(ReconstructionError, match="ReconstructorConfig.k"):
        Reconstructor(db, SENSORS, k=db.n_frames + 1)
