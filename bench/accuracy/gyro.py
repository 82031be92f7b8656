"""Research variant: the sensors' angular velocity (a gyroscope) as a search feature.

Every IMU that delivers an orientation also has a gyroscope (and so do the
cheapest 6-axis boards without fusion). A wrist's specific force mixes the
whole chain's motion with gravity; its angular velocity is its own segment's
rotation rate, in its own frame, so it says more about the limb. This
variant adds, per used sensor, the angular velocity in the sensor frame
(rad/s, the backward difference of consecutive orientations: causal), times
``gyro_weight``, after the orientation features. The orientations of the
database and of the simulated test takes are given in each frame's hip
heading frame, so the root's heading change between the frames
(``root_yaw_rate``, trapezoid as docs/database-format.md integrates it) is
put back before differencing: the increment is
``R_h(t-1)^T R_y(dpsi) R_h(t)``, as a rotation vector times the frame rate.
The first frame of a clip (or of a take) gets the second frame's value
(no earlier frame: the database's rows and a stream's first frame alike).

    python bench/accuracy/harness.py --variant gyro --protocol lopo loto --subset screen \\
        --run "W4 + gyro 1:gyro_weight=1;sensor_weights=1,1,2,2;ori_weight=20;window=4"

With ``gyro_only=True`` the orientation block is left out and only the
angular velocities are added (a 6-axis IMU without fusion); ``ori_weight``
must still be > 0 there, and only scales nothing. Only ``scorer=kernel``
(the Reconstructor's blend; the default) is supported: the per-part scorer
assumes 9 orientation columns per sensor.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import scorer
from scipy.spatial.transform import Rotation

GYRO_CACHE = Path("/tmp/gyro-accuracy-cache")


def angular_velocity(quats: np.ndarray, yaw_rate: np.ndarray, clip: np.ndarray, fps: float) -> np.ndarray:
    """[T, S, 4] sensor->heading-frame quaternions (x y z w), the root's [T] yaw
    rate and [T] clip ids -> [T, S, 3] angular velocity in each sensor's frame."""
    t_n, s_n, _ = quats.shape
    dt = 1.0 / fps
    rot = Rotation.from_quat(quats.reshape(-1, 4))
    mats = rot.as_matrix().reshape(t_n, s_n, 3, 3)
    dpsi = 0.5 * dt * (yaw_rate[:-1] + yaw_rate[1:])
    ry = Rotation.from_rotvec(np.stack([np.zeros_like(dpsi), dpsi, np.zeros_like(dpsi)], axis=1)).as_matrix()
    # R_h(t-1)^T R_y(dpsi_t) R_h(t) for t = 1..T-1
    inc = np.einsum("tsji,tjk,tskl->tsil", mats[:-1], ry, mats[1:])
    w = Rotation.from_matrix(inc.reshape(-1, 3, 3)).as_rotvec().reshape(t_n - 1, s_n, 3) * fps
    out = np.empty((t_n, s_n, 3))
    out[1:] = w
    first = np.r_[True, clip[1:] != clip[:-1]]
    # a clip's first frame has no predecessor: the next frame's value (if in the clip)
    nxt = np.minimum(np.arange(t_n) + 1, t_n - 1)
    out[first] = out[nxt[first]]
    return out


def causal_lowpass(x: np.ndarray, clip: np.ndarray, alpha: float) -> np.ndarray:
    """s_t = s_{t-1} + alpha (x_t - s_{t-1}) along axis 0, restarted at x at every clip's first frame."""
    out = np.empty_like(x)
    s = x[0].copy()
    for t in range(len(x)):
        if t == 0 or clip[t] != clip[t - 1]:
            s = x[t].copy()
        else:
            s += alpha * (x[t] - s)
        out[t] = s
    return out


def take_yaw_rates(fold, cache: Path = GYRO_CACHE) -> dict[str, np.ndarray]:
    """Root yaw rate [T] of every test take of ``fold``, as the database computes it."""
    from sparsemocap.database import clip_arrays
    from sparsemocap.mocap_files import load_motion

    cache.mkdir(parents=True, exist_ok=True)
    pkl = cache / f"yaw-{fold.protocol}-{fold.name}-{Path(fold.db.path).name}.pkl"
    if pkl.is_file():
        with open(pkl, "rb") as fh:
            return pickle.load(fh)
    table = {}
    for take in fold.takes:
        arr = clip_arrays(load_motion(take.source), fps=fold.db.fps, step=fold.db.manifest.get("sensor_step"))
        table[take.name] = np.asarray(arr.arrays["root_yaw_rate"], dtype=np.float64)
    with open(pkl, "wb") as fh:
        pickle.dump(table, fh)
    return table


class Gyro(scorer.Learned):
    """``scorer.Learned`` (defaults = the Reconstructor's) with angular-velocity features."""

    def __init__(self, gyro_weight: float = 1.0, gyro_only: bool = False, gyro_alpha: float = 1.0, **opts):
        opts.setdefault("scorer", "kernel")
        super().__init__(**opts)
        if self.scorer != "kernel":
            raise ValueError("the gyro variant supports scorer=kernel only")
        if self.o["ori_weight"] <= 0:
            raise ValueError("the gyro variant needs ori_weight > 0 (the block it extends)")
        self.gyro_weight = float(gyro_weight)
        self.gyro_only = bool(gyro_only)
        self.gyro_alpha = float(gyro_alpha)  # causal low-pass gain of the angular velocity (1 = none)
        self._take = None  # (yaw rate, clip ids) of the take being searched, else the database's

    def ori_features(self, db, quats: np.ndarray) -> np.ndarray:
        rot = super().ori_features(db, quats)
        if self._take is None:
            yaw, clip = np.asarray(db.root_yaw_rate, np.float64), np.asarray(db.clip_index)
        else:
            yaw, clip = self._take
        sites = db.site_indices(list(self.sensors))
        w = angular_velocity(quats[:, sites], yaw, clip, db.fps).reshape(len(quats), -1)
        if self.gyro_alpha < 1.0:
            w = causal_lowpass(w, clip, self.gyro_alpha)
        # features() multiplies this block by ori_weight
        gyro = w * (self.gyro_weight / self.o["ori_weight"])
        return gyro if self.gyro_only else np.concatenate([rot, gyro], axis=1)

    def feature_key(self) -> tuple:
        return (*super().feature_key(), "gyro", self.gyro_weight, self.gyro_alpha, self.gyro_only)

    def db_features(self, fold) -> np.ndarray:
        self._take = None  # the database's own yaw rates and clips
        return super().db_features(fold)

    def _with_take(self, fold, take):
        if not hasattr(fold, "gyro_yaw"):
            fold.gyro_yaw = take_yaw_rates(fold)
        yaw = fold.gyro_yaw[take.name]
        self._take = (yaw, np.zeros(len(yaw), dtype=np.int64))

    def run_take(self, fold, take, rows) -> dict:
        self._with_take(fold, take)
        try:
            return super().run_take(fold, take, rows)
        finally:
            self._take = None
