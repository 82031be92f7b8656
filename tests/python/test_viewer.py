"""The live viser view, headless: serve on a free localhost port, fetch the page, push frames, stop."""

from __future__ import annotations

import os
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from mocap_fixtures import write_performer

pytest.importorskip("viser")

from sparsemocap.errors import SparsemocapError
from sparsemocap.forward_kinematics import motion_positions
from sparsemocap.mocap_files import load_motion
from sparsemocap.viewer import LiveView, free_port


def _get(url: str, deadline: float) -> str:
    """GET ``url``, retrying until it answers or ``deadline`` (monotonic) passes."""
    last: Exception | None = None
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(url, timeout=2) as resp:
                assert resp.status == 200
                return resp.read().decode("utf-8", "replace")
        except (urllib.error.URLError, ConnectionError, OSError) as exc:
            last = exc
            time.sleep(0.2)
    raise AssertionError(f"{url} did not answer in time: {last}")


@pytest.fixture(scope="module")
def take(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_performer(tmp_path_factory.mktemp("v"), "bd", "walk", n_frames=60)[0]


def test_live_view_serves_and_updates(take: Path) -> None:
    motion = load_motion(take)
    pos = motion_positions(motion).positions
    parents = motion.skeleton.parents
    view = LiveView(
        parents,
        labels=["truth", "recon"],
        port=free_port(),
        title="test",
        bounds=(pos.min(axis=(0, 1)), pos.max(axis=(0, 1))),
    )
    try:
        assert view.url.startswith("http://127.0.0.1:")
        page = _get(view.url, time.monotonic() + 15)
        assert "<html" in page.lower()
        for k in range(5):
            sensors = {
                "lwrist": np.array([0.0, 9.81, 0.1 * k]),
                "rwrist": (pos[k, 5], np.array([1.0, 9.0, 0.0])),
            }
            view.update([pos[k], pos[k] + 0.01], sensors=sensors, status=f"frame {k}")
        view.update([pos[5], None])  # one track may stay as it was
        with pytest.raises(SparsemocapError, match="tracks"):
            view.update(pos[0])
        with pytest.raises(SparsemocapError, match="positions"):
            view.update([pos[0, :3], pos[0]])
    finally:
        view.close()


def test_busy_port_moves_and_url_tells() -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        view = LiveView([-1, 0], port=port)  # viser moves to the next free port
        try:
            assert view.port != port and view.url == f"http://127.0.0.1:{view.port}/"
            assert "<html" in _get(view.url, time.monotonic() + 15).lower()
        finally:
            view.close()


def test_cli_view_answers_then_stops(take: Path) -> None:
    port = free_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sparsemocap",
            "view",
            str(take),
            "--compare",
            str(take),
            "--side-by-side",
            "--port",
            str(port),
            "--stop-after",
            "3",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
    )
    try:
        page = _get(f"http://127.0.0.1:{port}/", time.monotonic() + 20)
        assert "<html" in page.lower()
        _, err = proc.communicate(timeout=25)
        assert proc.returncode == 0, err.decode()
        assert f"http://127.0.0.1:{port}/" in err.decode()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
