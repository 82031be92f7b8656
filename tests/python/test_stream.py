"""``sparsemocap stream``: the live loop on a replayed recording (BVH, UDP,
calibration, duration, Ctrl-C)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from calibration_fixtures import mount, noisy, own_poses, random_mounts, session
from page_fetch import fetch_while_running

from sparsemocap.bvh import read_bvh
from sparsemocap.cli import main
from sparsemocap.database import MotionDatabase
from sparsemocap.evaluation.protocols import prepare_test_take
from sparsemocap.network import FrameMessage, UdpReceiver
from sparsemocap.reconstruction import Reconstructor
from sparsemocap.recording import write_recording
from sparsemocap.sensors.calibration import calibrate

SENSORS = ["lwrist", "rwrist", "lankle", "rankle"]
TAKE = "throwBasketball/HDM_bd_throwBasketball_001_120.amc"


@pytest.fixture(scope="module")
def db(hdm05_db_without_bd: Path) -> MotionDatabase:
    return MotionDatabase.open(hdm05_db_without_bd)


@pytest.fixture(scope="module")
def take(db: MotionDatabase, hdm05_dir: Path):
    _, signals = prepare_test_take(hdm05_dir / "amc" / TAKE, db, SENSORS)
    return noisy(signals, 3)


def _offline(db: MotionDatabase, signals) -> np.ndarray:
    rec = Reconstructor(db, SENSORS)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return rec.run(signals).motion.rotations


def _bvh_rotations(path: Path, db: MotionDatabase) -> np.ndarray:
    return read_bvh(path, units="cm").rotations


def _same_rotations(a: np.ndarray, b: np.ndarray, atol: float) -> None:
    # q and -q are the same rotation
    dots = np.abs(np.sum(a * b, axis=-1))
    assert np.all(dots > 1 - atol), float(1 - dots.min())


def test_replay_matches_offline_reconstruction_and_udp(
    db: MotionDatabase,
    take,
    hdm05_db_without_bd: Path,
    tmp_path: Path,
    capsys,
) -> None:
    rec_path = write_recording(tmp_path / "rec.csv", take)
    out = tmp_path / "live.bvh"
    with UdpReceiver("127.0.0.1", 0) as rx:
        code = main(
            ["stream", "--db", str(hdm05_db_without_bd), "--replay", str(rec_path), "--speed", "0",
             "--out", str(out), "--udp", f"127.0.0.1:{rx.port}"]
        )  # fmt: skip
        assert code == 0
        frames = []
        while (msg := rx.receive(timeout=0.5)) is not None:
            if isinstance(msg, FrameMessage):
                frames.append(msg)
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["frames"] == take.n_frames and summary["udp_errors"] == 0
    assert "fps" in summary and summary["latency_ms_mean"] > 0
    offline = _offline(db, take)
    live = _bvh_rotations(out, db)
    assert live.shape == offline.shape
    # BVH stores Euler angles with 6 decimals
    _same_rotations(live, offline, 1e-8)
    assert [f.counter for f in frames] == list(range(take.n_frames))
    _same_rotations(np.stack([f.rotations for f in frames]).astype(float), offline, 1e-6)  # float32


def test_replay_applies_the_calibration(
    db: MotionDatabase,
    take,
    hdm05_db_without_bd: Path,
    hdm05_dir: Path,
    tmp_path: Path,
) -> None:
    rot, bias = random_mounts(len(SENSORS), 21)
    ideal, _ = session(hdm05_dir, sites=SENSORS)
    cal = calibrate(noisy(mount(ideal, rot, bias), 2), own_poses(hdm05_dir, SENSORS))
    cal_path = cal.save(tmp_path / "calibration.json")
    mounted = mount(take, rot, bias)
    rec_path = write_recording(tmp_path / "mounted.npz", mounted)
    out = tmp_path / "cal.bvh"
    args = ["stream", "--db", str(hdm05_db_without_bd), "--replay", str(rec_path), "--speed", "0", "-q"]
    assert main([*args, "--out", str(out), "--calibration", str(cal_path)]) == 0
    _same_rotations(_bvh_rotations(out, db), _offline(db, cal.apply_signals(mounted)), 1e-8)
    # without the calibration the stream is a different (worse) motion
    assert main([*args, "--out", str(tmp_path / "raw.bvh")]) == 0
    raw = _bvh_rotations(tmp_path / "raw.bvh", db)
    assert np.abs(np.sum(raw * _bvh_rotations(out, db), axis=-1)).min() < 0.99


def test_duration_and_errors(take, hdm05_db_without_bd: Path, tmp_path: Path, capsys) -> None:
    rec_path = write_recording(tmp_path / "rec.csv", take)
    out = tmp_path / "short.bvh"
    base = ["stream", "--db", str(hdm05_db_without_bd), "--replay", str(rec_path), "--speed", "0"]
    assert main([*base, "--duration", "1.0", "--out", str(out), "-q"]) == 0
    assert read_bvh(out).n_frames == 30
    assert main([*base, "--sensors", "head", "-q"]) == 1
    assert "no sensor ['head']" in capsys.readouterr().err
    assert main([*base, "--udp", "nowhere", "-q"]) == 1
    assert "UDP address" in capsys.readouterr().err


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_writes_everything(take, hdm05_db_without_bd: Path, tmp_path: Path, signum: int) -> None:
    """A real-time replay interrupted with SIGINT (Ctrl-C) or SIGTERM exits 0
    with the frames so far in the BVH."""
    rec_path = write_recording(tmp_path / "rec.csv", take)
    out = tmp_path / "interrupted.bvh"
    cmd = [sys.executable, "-m", "sparsemocap", "stream", "--db", str(hdm05_db_without_bd),
           "--replay", str(rec_path), "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ)
    )
    try:
        deadline = time.monotonic() + 60
        line = ""
        while "frames" not in line:  # the first status line: the loop is running
            assert time.monotonic() < deadline and proc.poll() is None, proc.stderr.read()
            line = proc.stderr.readline()
        time.sleep(0.5)
        proc.send_signal(signum)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr
    summary = json.loads(stdout)
    assert summary["interrupted"] is True
    assert 0 < summary["frames"] < take.n_frames
    assert read_bvh(out).n_frames == summary["frames"]


def test_live_view_serves_a_page(take, hdm05_db_without_bd: Path, tmp_path: Path) -> None:
    import socket
    import threading

    pytest.importorskip("viser")
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    rec_path = write_recording(tmp_path / "rec.csv", take)
    out = tmp_path / "view.bvh"
    status: list[int] = []
    args = ["stream", "--db", str(hdm05_db_without_bd), "--replay", str(rec_path), "--out", str(out),
            "--view", "--port", str(port), "--duration", "2", "-q"]  # fmt: skip
    worker = threading.Thread(target=lambda: status.append(main(args)))
    worker.start()
    page = fetch_while_running(worker, port)
    assert not worker.is_alive() and status == [0]
    assert b"<html" in page.lower()
    assert read_bvh(out).n_frames == 60
