"""bench/accuracy/gyro.py: the angular velocity of the harness's gyroscope variant (docs/accuracy.md (k))."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench" / "accuracy"))
from gyro import angular_velocity, causal_lowpass


def test_lowpass_restarts_at_every_clip():
    x = np.array([[0.0], [1.0], [1.0], [5.0], [5.0]])
    clip = np.array([0, 0, 0, 1, 1])
    out = causal_lowpass(x, clip, 0.5)
    np.testing.assert_allclose(out[:, 0], [0.0, 0.5, 0.75, 5.0, 5.0])


def test_first_frame_of_a_clip_takes_the_next_frames_rate():
    # a sensor turning at 2 rad/s about its own x axis, in two clips; no root yaw
    fps, n = 30.0, 6
    angles = 2.0 / fps * np.r_[np.arange(3), 10 + np.arange(3)]
    quats = Rotation.from_rotvec(np.c_[angles, np.zeros(n), np.zeros(n)]).as_quat()[:, None, :]
    w = angular_velocity(quats, np.zeros(n), np.array([0, 0, 0, 1, 1, 1]), fps)
    np.testing.assert_allclose(w[:, 0], np.tile([2.0, 0.0, 0.0], (n, 1)), atol=1e-9)


@pytest.mark.slow
def test_matches_the_world_frame_rate_of_a_turning_take(hdm05_dir: Path):
    """From the database's heading-frame orientations and root yaw rate, the
    rate equals the one differenced from the virtual sensors' world-frame
    orientations of the same take (a jog in a circle: the yaw matters)."""
    from sparsemocap.database import CANONICAL_SITES, clip_arrays
    from sparsemocap.mocap_files import load_motion
    from sparsemocap.sites import default_sites
    from sparsemocap.virtual_sensors import simulate

    take = sorted((hdm05_dir / "amc" / "jogLeftCircle4StepsRstart").glob("HDM_bd_*.amc"))[0]
    motion = load_motion(take)
    arrays = clip_arrays(motion, fps=30.0).arrays
    heading = np.asarray(arrays["site_orientations"], np.float64)
    yaw_rate = np.asarray(arrays["root_yaw_rate"], np.float64)
    world = simulate(motion, default_sites(motion.skeleton, CANONICAL_SITES), fps_out=30.0, orientation=True)
    t_n = min(len(heading), len(world.orientations))
    r = Rotation.from_quat(world.orientations[:t_n].reshape(-1, 4)).as_matrix().reshape(t_n, -1, 3, 3)
    steps = np.einsum("tsji,tsjk->tsik", r[:-1], r[1:]).reshape(-1, 3, 3)
    want = Rotation.from_matrix(steps).as_rotvec().reshape(t_n - 1, -1, 3) * 30.0
    got = angular_velocity(heading[:t_n], yaw_rate[:t_n], np.zeros(t_n, dtype=np.int64), 30.0)[1:]
    err = np.linalg.norm(got - want, axis=-1)
    scale = np.median(np.linalg.norm(want, axis=-1))
    assert scale > 0.5  # the take turns and swings: a real test
    assert np.median(err) < 0.05 * scale, (np.median(err), scale)
