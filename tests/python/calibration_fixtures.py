"""Simulated calibration sessions from real HDM05 takes (shared by the
calibration tests and ``bench/bench_calibration.py``).

A session holds three still poses of the test performer — standing (a real
standing frame), lying on the back (the last, still frame of a real
``lieDownFloor`` take) and lying face down (that frame rolled 180° about the
body's long axis) — each frozen for a few seconds (a frozen frame has zero
acceleration: the reading is gravity in the site frame, exactly), with real
motion from the takes in between.  The readings go through random mounting
rotations and biases, then the noise, clipping and quantisation of a sensor
model.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from sparsemocap.forward_kinematics import heading_rotation, motion_positions
from sparsemocap.mocap_files import load_motion
from sparsemocap.sensors.calibration import ReferencePose, reference_from_orientations
from sparsemocap.sensors.noise import PRESETS, SensorErrorModel
from sparsemocap.sensors.noise import apply as apply_noise
from sparsemocap.sites import CANONICAL_SITES, default_sites, hip_nodes
from sparsemocap.virtual_sensors import SensorSignals, simulate, site_kinematics

#: the MPU-6050 preset without its own bias, scale and cross-axis errors: the
#: session adds known biases, and scale errors are outside the rigid model
MPU_NOISE: SensorErrorModel = replace(
    PRESETS["mpu6050"], name="mpu6050-noise", bias_mg=(0.0, 0.0, 0.0), scale_error=0.0, cross_axis=0.0
)

STAND_TAKE = "grabHighR/HDM_bd_grabHighR_001_120.amc"
LIE_TAKE = "lieDownFloor/HDM_bd_lieDownFloor_001_120.amc"
MOVE_TAKE = "sneak2StepsLStart/HDM_bd_sneak2StepsLStart_001_120.amc"


def own_poses(hdm05_dir: Path, sites=CANONICAL_SITES) -> list[ReferencePose]:
    """The performer's own stand / back / front poses (the truth of the session)."""
    out = []
    for name, take, frame, roll in (
        ("stand", STAND_TAKE, 0, False),
        ("back", LIE_TAKE, -1, False),
        ("front", LIE_TAKE, -1, True),
    ):
        motion = load_motion(hdm05_dir / "amc" / take)
        pose = motion_positions(motion)
        frame = frame % motion.n_frames
        _, ori = site_kinematics(motion, default_sites(motion.skeleton, sites), pose)
        left, right = hip_nodes(motion.skeleton)
        heading = heading_rotation(
            pose.positions[frame : frame + 1, left], pose.positions[frame : frame + 1, right]
        )
        body = None
        if roll:  # 180° about the heading frame's forward axis, in world coordinates
            body = heading * Rotation.from_rotvec([0.0, 0.0, np.pi]) * heading.inv()
        out.append(reference_from_orientations(name, name, list(sites), ori[frame], body))
    return out


def session(
    hdm05_dir: Path,
    fps: float = 30.0,
    hold: float = 3.0,
    sites=CANONICAL_SITES,
) -> tuple[SensorSignals, list[tuple[int, int]]]:
    """Ideal readings of a calibration session and the frames of its holds."""
    poses = own_poses(hdm05_dir, sites)
    moves = [
        simulate(
            load_motion(hdm05_dir / "amc" / t),
            default_sites(load_motion(hdm05_dir / "amc" / t).skeleton, sites),
            fps,
        )
        for t in (LIE_TAKE, MOVE_TAKE)
    ]
    n = int(round(hold * fps))
    blocks, holds, t = [], [], 0
    for i, pose in enumerate(poses):
        still = np.tile(np.stack([pose.gravity[s] for s in sites])[None], (n, 1, 1))
        blocks.append(still)
        holds.append((t, t + n))
        t += n
        if i < len(moves):
            blocks.append(moves[i].values)
            t += moves[i].n_frames
    values = np.concatenate(blocks)
    times = np.arange(len(values)) / fps
    return SensorSignals(times, values, tuple(sites), fps, source="simulated calibration session"), holds


def random_mounts(n: int, seed: int) -> tuple[Rotation, np.ndarray]:
    """Uniformly random mounting rotations and biases uniform in ±0.5 m/s² (≈ ±50 mg)."""
    rng = np.random.default_rng(seed)
    return Rotation.random(n, random_state=rng), rng.uniform(-0.5, 0.5, size=(n, 3))


def mount(signals: SensorSignals, rotations: Rotation, biases: np.ndarray) -> SensorSignals:
    """``y = R_mount a + b`` per site (no noise)."""
    values = np.empty_like(signals.values)
    for s in range(values.shape[1]):
        values[:, s] = rotations[s].apply(signals.values[:, s]) + biases[s]
    return replace(signals, values=values)


def noisy(signals: SensorSignals, seed: int, model: SensorErrorModel = MPU_NOISE) -> SensorSignals:
    return apply_noise(signals, model, seed=seed)
