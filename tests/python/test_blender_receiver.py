"""The Blender receiver (examples/blender/sparsemocap_receiver.py) in the real
Blender, headless, against a sender on 127.0.0.1.

Skipped when ``blender`` is not installed (Debian: ``apt-get install
blender``; about 650 MB installed, not part of CI)."""

from __future__ import annotations

import json
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sparsemocap.forward_kinematics import motion_positions
from sparsemocap.mocap_files import load_motion
from sparsemocap.network import UdpReceiver, UdpSender

SCRIPT = Path(__file__).resolve().parents[2] / "examples" / "blender" / "sparsemocap_receiver.py"
BLENDER = shutil.which("blender")
pytestmark = pytest.mark.skipif(BLENDER is None, reason="blender is not installed (apt-get install blender)")

FRAMES = 40


def test_blender_armature_follows_the_stream(hdm05_dir: Path, tmp_path: Path) -> None:
    motion = load_motion(hdm05_dir / "amc" / "throwBasketball" / "HDM_bd_throwBasketball_001_120.amc")
    motion = motion.slice(0, FRAMES * 3)
    with UdpReceiver() as probe:
        port = probe.port
    report, ready = tmp_path / "pose.json", tmp_path / "ready"
    cmd = [
        BLENDER, "-b", "--factory-startup", "--python", str(SCRIPT), "--",
        "--port", str(port), "--frames", str(FRAMES), "--timeout", "20",
        "--record", "--report", str(report), "--ready", str(ready), "--save", str(tmp_path / "out.blend"),
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 60
        while not ready.exists():
            assert proc.poll() is None, proc.stdout.read()
            assert time.monotonic() < deadline, "blender did not start listening within 60 s"
            time.sleep(0.1)
        with UdpSender("127.0.0.1", port, motion.skeleton, 30.0) as tx:
            for t in range(0, FRAMES * 3, 3):
                tx.send_frame(motion.rotations[t], motion.root_translation[t], timestamp=t / 120)
                time.sleep(1 / 120)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, out
    data = json.loads(report.read_text())
    assert data["frames"] == FRAMES and data["dropped"] == 0, out
    last = (FRAMES - 1) * 3
    np.testing.assert_allclose(data["last"]["rotations"], motion.rotations[last], atol=1e-6)
    np.testing.assert_allclose(data["last"]["root"], motion.root_translation[last], atol=1e-5)
    # Blender's own evaluation of the armature reproduces our forward kinematics
    pose = motion_positions(motion.slice(last, last + 1))
    applied = data["last"]["applied"]
    assert len(applied) == int((~motion.skeleton.is_end).sum())
    worst_deg = worst_cm = 0.0
    for name, bone in applied.items():
        j = motion.skeleton.index(name)
        rel = Rotation.from_quat(bone["global_rotation"]).inv() * Rotation.from_quat(pose.orientations[0, j])
        worst_deg = max(worst_deg, float(np.degrees(rel.magnitude())))
        worst_cm = max(worst_cm, 100 * float(np.linalg.norm(np.array(bone["head"]) - pose.positions[0, j])))
    print(f"bones {len(applied)}: worst rotation {worst_deg:.2e} deg, worst head {worst_cm:.2e} cm")
    assert worst_deg < 0.01 and worst_cm < 0.01, (worst_deg, worst_cm)
    assert (tmp_path / "out.blend").stat().st_size > 0
