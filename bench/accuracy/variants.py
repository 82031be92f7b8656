"""Reconstruction variants scored by ``harness.py`` (issue 10 research).

:class:`Olng` re-implements the Reconstructor's per-frame loop in ``select``
mode (k-NN search, neighbourhood graph, blend of the best paths, causal
rotation filter) on the ``_core`` classes directly, with switches for what
issue 10 asks to try.  With its defaults it is the Reconstructor (checked
against it by ``--variant reference``).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter

from sparsemocap import _core
from sparsemocap.evaluation.experiments import subset_database
from sparsemocap.reconstruction import Reconstructor, make_config
from sparsemocap.rotations import quat_multiply
from sparsemocap.smoothing import CausalRotationFilter
from sparsemocap.virtual_sensors import SensorSignals

SENSORS = ("lwrist", "rwrist", "lankle", "rankle")


def ema(x: np.ndarray, alpha: float) -> np.ndarray:
    """Causal exponential low-pass along axis 0, started at the first sample."""
    zi = (1.0 - alpha) * x[:1]
    y, _ = lfilter([alpha], [1.0, alpha - 1.0], x, axis=0, zi=zi)
    return y


def _blend_quaternions(quats: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted chordal mean per joint of [P, J, 4], signs aligned to the first."""
    if quats.shape[0] == 1:
        return quats[0]
    ref = quats[0]
    signs = np.where(np.einsum("pjk,jk->pj", quats, ref) < 0, -1.0, 1.0)
    mean = np.einsum("p,pj,pjk->jk", weights, signs, quats)
    return mean / np.linalg.norm(mean, axis=1, keepdims=True)


def _root_site(db) -> tuple[int, np.ndarray]:
    """The site on the root without offset and its inverse mount (x-first)."""
    from scipy.spatial.transform import Rotation

    root = db.skeleton.names[0]
    for i, site in enumerate(db.sites):
        if site.joint == root and not np.any(site.offset):
            return i, Rotation.from_quat(np.array(site.mount)).inv().as_quat()
    raise ValueError("no root site")


def _twist_yaw(q: np.ndarray) -> np.ndarray:
    """Angle of the twist about +Y of x-first quaternions [..., 4]."""
    return 2.0 * np.arctan2(q[..., 1], q[..., 3])


def orientation_features(quats: np.ndarray, sites: list[int], ref: list[int]) -> np.ndarray:
    """[T, n_sites, 4] sensor orientations (any common heading) -> [T, 9 * len(sites)]:
    each used sensor's rotation matrix expressed in the heading of the ``ref``
    sensors (circular mean of their twist angles about the vertical), so
    that no global heading and no pelvis sensor is needed."""
    from scipy.spatial.transform import Rotation

    yaw = _twist_yaw(quats[:, ref])
    psi = np.arctan2(np.sin(yaw).sum(axis=1), np.cos(yaw).sum(axis=1))
    t = quats.shape[0]
    inv = Rotation.from_rotvec(np.outer(-psi, [0.0, 1.0, 0.0]))
    out = []
    for s in sites:
        r = inv * Rotation.from_quat(quats[:, s])
        out.append(r.as_matrix().reshape(t, 9))
    return np.concatenate(out, axis=1)


def per_clip(db, x: np.ndarray, fn) -> np.ndarray:
    """``fn`` applied to each clip's rows of ``x`` separately (causal per clip)."""
    out = np.empty_like(x, dtype=np.float64)
    for c in db.clips:
        out[c.start : c.start + c.length] = fn(x[c.start : c.start + c.length])
    return out


class OneEuro:
    """One-euro filter (Casiez et al. 2012) on quaternion frames [J, 4], per joint:
    the cut-off rises with the angular speed, so slow motion is smoothed hard
    and fast motion follows with little lag."""

    def __init__(self, fps: float, min_cutoff: float = 1.0, beta: float = 0.5, d_cutoff: float = 1.0):
        self.fps, self.min_cutoff, self.beta, self.d_cutoff = fps, min_cutoff, beta, d_cutoff
        self.q = None
        self.speed = None

    @staticmethod
    def _alpha(cutoff, fps):
        tau = 1.0 / (2 * math.pi * cutoff)
        return 1.0 / (1.0 + tau * fps)

    def __call__(self, quats: np.ndarray) -> np.ndarray:
        quats = quats / np.linalg.norm(quats, axis=-1, keepdims=True)
        if self.q is None:
            self.q = quats.copy()
            self.speed = np.zeros(quats.shape[0])
            return self.q.copy()
        signs = np.where(np.sum(self.q * quats, axis=-1, keepdims=True) < 0, -1.0, 1.0)
        cur = signs * quats
        # angular speed (rad/s) of the raw input relative to the filtered state
        dot = np.clip(np.abs(np.sum(self.q * cur, axis=-1)), 0, 1)
        raw_speed = 2 * np.arccos(dot) * self.fps
        ad = self._alpha(self.d_cutoff, self.fps)
        self.speed = ad * raw_speed + (1 - ad) * self.speed
        cutoff = self.min_cutoff + self.beta * self.speed
        a = 1.0 / (1.0 + self.fps / (2 * math.pi * cutoff))
        mixed = (1 - a[:, None]) * self.q + a[:, None] * cur
        self.q = mixed / np.linalg.norm(mixed, axis=-1, keepdims=True)
        return self.q.copy()


class Olng:
    """The Reconstructor's select mode with research switches.

    Options (defaults = the Reconstructor's defaults):
        k, window, max_step, n_paths, blend, reconstruct, trigger, rec_weight: search and graph.
        alpha_out: causal rotation filter gain (1 = off); out_filter "ema" | "euro"
            (euro_min_cutoff Hz, euro_beta).
        feat: "raw" | "lp" | "raw+lp"; lp_alpha (the low-pass gain), lp_weight
            (weight of the low-passed block, per feature, squared-distance units).
        sensor_weights: k-NN weight per sensor (4 values).
        blend_weights: "inv" (1/cost) | "kernel" (exp(-cost^2/sigma^2)) | "softmax" (exp(-cost/temp)).
        hysteresis: cost added (m/s^2) to a path whose newest node does not
            continue the previous output's best path (same clip, 1..max_step ahead).
    """

    def __init__(
        self,
        k=256,
        window=8,
        max_step=2,
        n_paths=16,
        blend=16,
        reconstruct=True,
        trigger="no_path_reaches_min",
        rec_weight=0.0,
        alpha_out=0.4,
        out_filter="ema",
        euro_min_cutoff=1.0,
        euro_beta=0.5,
        feat="raw",
        lp_alpha=0.3,
        lp_weight=1.0,
        lp2_alpha=0.05,
        lp2_weight=0.0,
        sensor_weights=None,
        ori_weight=0.0,
        ori_ref="ankles",
        ori_lp_alpha=0.3,
        ori_lp_weight=0.0,
        blend_weights="inv",
        sigma=1.0,
        hysteresis=0.0,
        consensus=0.0,
        consensus_iters=1,
        prev_weight=0.0,
        solver=None,
        w_control=0.03,
        w_smooth=3.0,
        w_prior=1.0,
        solver_k=32,
        root_acc=True,
        sensors=SENSORS,
    ):
        self.o = dict(locals())
        del self.o["self"]
        self.sensors = tuple(sensors.split(",")) if isinstance(sensors, str) else tuple(sensors)
        self.n_paths = max(n_paths, blend)

    # -- features ----------------------------------------------------------------
    def _sensor_w(self) -> np.ndarray:
        w = self.o["sensor_weights"]
        return np.ones(len(self.sensors)) if w is None else np.asarray(w, dtype=float)

    def features(self, raw: np.ndarray, causal_fn, ori: np.ndarray | None = None) -> np.ndarray:
        """[T, S*3] raw readings (per clip / stream) -> search features [T, D] (weights applied)."""
        sw = np.repeat(np.sqrt(self._sensor_w()), 3)
        f = self.o["feat"]
        blocks = []
        if f in ("raw", "raw+lp"):
            blocks.append(raw * sw)
        if f in ("lp", "raw+lp"):
            blocks.append(
                causal_fn(raw, lambda x: ema(x, self.o["lp_alpha"])) * sw * math.sqrt(self.o["lp_weight"])
            )
        if self.o["lp2_weight"] > 0:
            lp2 = causal_fn(raw, lambda x: ema(x, self.o["lp2_alpha"]))
            blocks.append(lp2 * sw * math.sqrt(self.o["lp2_weight"]))
        if self.o["ori_weight"] > 0:
            blocks.append(ori * self.o["ori_weight"])
            if self.o["ori_lp_weight"] > 0:  # the orientations' recent past, low-passed like the readings
                lp = causal_fn(ori, lambda x: ema(x, self.o["ori_lp_alpha"]))
                blocks.append(lp * self.o["ori_weight"] * math.sqrt(self.o["ori_lp_weight"]))
        return np.ascontiguousarray(np.concatenate(blocks, axis=1), dtype=np.float32)

    def feature_key(self) -> tuple:
        """What the database's search features depend on (their cache key)."""
        return (
            "feat",
            self.o["feat"],
            self.o["lp_alpha"],
            self.o["lp_weight"],
            self.o["lp2_alpha"],
            self.o["lp2_weight"],
            tuple(self._sensor_w()),
            self.sensors,
            self.o["ori_weight"],
            self.o["ori_ref"],
            self.o["ori_lp_alpha"],
            self.o["ori_lp_weight"],
        )

    def db_features(self, fold) -> np.ndarray:
        key = self.feature_key()
        if key not in fold.cache:
            raw = fold.db.features(list(self.sensors)).astype(np.float64)
            ori = None
            if self.o["ori_weight"] > 0:
                ori = self.ori_features(fold.db, np.asarray(fold.db.site_orientations, dtype=np.float64))
            fold.cache[key] = self.features(raw, lambda x, fn: per_clip(fold.db, x, fn), ori)
        return fold.cache[key]

    def ori_features(self, db, quats: np.ndarray) -> np.ndarray:
        ref = {"ankles": ["lankle", "rankle"], "pelvis": ["pelvis"], "rankle": ["rankle"]}[self.o["ori_ref"]]
        return orientation_features(quats, db.site_indices(list(self.sensors)), db.site_indices(ref))

    # -- per fold ------------------------------------------------------------------
    def prepare_fold(self, fold) -> None:
        db = fold.db
        self.feats = self.db_features(fold)
        key = ("tree", self.feats.ctypes.data, self.feats.shape)
        if key not in fold.cache:
            fold.cache[key] = _core.KdTree(self.feats)
        self.tree = fold.cache[key]
        sites = db.site_indices(list(self.sensors))
        self.graph = _core.NeighbourhoodGraph(
            db.clip_index,
            db.site_positions,
            db.site_orientations,
            db.root_velocity,
            db.root_height,
            db.root_yaw_rate,
            db.fps,
            sites,
            self._sensor_w().tolist(),
            window=self.o["window"],
            min_path=None,
            max_step=self.o["max_step"],
            n_paths=self.n_paths,
            accel_edges=self.o["reconstruct"],
            threshold=math.inf,
            trigger=self.o["trigger"],
            reconstruction_cost_weight=self.o["rec_weight"],
        )
        if "rot_hf" not in fold.cache:
            root_site, mount_inv = _root_site(db)
            rot = np.asarray(db.rotations, dtype=np.float64).copy()
            rot[:, 0] = quat_multiply(np.asarray(db.site_orientations)[:, root_site], mount_inv)
            fold.cache["rot_hf"] = rot
            fold.cache["clip"] = np.asarray(db.clip_index)
        if "jp" not in fold.cache:
            jp = np.asarray(db.joint_positions, dtype=np.float64)
            fold.cache["jp"] = jp.reshape(jp.shape[0], -1)
        self.jp = fold.cache["jp"]
        self.n_joints = self.rot.shape[1] if "rot_hf" not in fold.cache else fold.cache["rot_hf"].shape[1]
        self.rot = fold.cache["rot_hf"]
        self.clip = fold.cache["clip"]
        self.solver = None
        if self.o["solver"] is not None:
            skel = db.skeleton
            sites_info = [db.sites[i] for i in sites]
            w = self.o["w_control"] if self.o["solver"] != "none" else 0.0
            self.solver = _core.PoseSolver(
                skel.parents,
                skel.offsets,
                [skel.index(x.joint) for x in sites_info],
                np.array([x.offset for x in sites_info]),
                np.array([x.mount for x in sites_info]),
                self._sensor_w().tolist(),
                db.fps,
                w_control=w,
                w_smooth=self.o["w_smooth"],
                w_prior=self.o["w_prior"],
                control="sequence" if self.o["solver"] == "sequence" else "given",
            )
            self.free = np.asarray(db.free_accelerations, dtype=np.float64)
            self.vel = np.asarray(db.root_velocity, dtype=np.float64)
            self.yaw = np.asarray(db.root_yaw_rate, dtype=np.float64)
            self.height = np.asarray(db.root_height, dtype=np.float64)
            self.sites = sites
            self.root_site = next(
                i for i, x in enumerate(db.sites) if x.joint == skel.names[0] and not np.any(x.offset)
            )
        self.fps = db.fps

    def search(self, fold, take, rows):
        """The take's k-NN hits: (raw readings, query features, indices, distances)."""
        raw = take.readings(self.sensors).reshape(take.n_frames, -1)
        ori = None
        if self.o["ori_weight"] > 0:
            if take.orientations is None:
                from harness import attach_orientations

                attach_orientations(fold)
            ori = self.ori_features(fold.db, take.orientations)
        q = self.features(raw, lambda x, fn: fn(x), ori)
        if rows is None:
            idx, dist = self.tree.query(q, self.o["k"])
        else:
            tree = _core.KdTree(np.ascontiguousarray(self.feats[rows]))
            idx, dist = tree.query(q, self.o["k"])
            idx = rows[idx]
        return raw, q, idx, dist

    def make_filter(self):
        a = self.o["alpha_out"]
        if self.o["out_filter"] == "ema2":
            f1, f2 = CausalRotationFilter(a), CausalRotationFilter(a)
            return lambda q: f2(f1(q))
        if self.o["out_filter"] == "euro":
            return OneEuro(self.fps, self.o["euro_min_cutoff"], self.o["euro_beta"])
        return CausalRotationFilter(a) if a < 1.0 else None

    def blend_weights(self, costs: np.ndarray) -> np.ndarray:
        mode = self.o["blend_weights"]
        if mode == "inv":
            w = 1.0 / (costs + 1e-6)
        elif mode == "kernel":
            w = np.exp(-((costs - costs.min()) ** 2) / self.o["sigma"] ** 2)
        elif mode == "softmax":
            w = np.exp(-(costs - costs.min()) / self.o["sigma"])
        else:
            raise ValueError(mode)
        return w / w.sum()

    def run_take(self, fold, take, rows) -> dict:
        raw, _, idx, dist = self.search(fold, take, rows)
        self.graph.reset()
        if self.solver is not None:
            self.solver.reset()
        filt = self.make_filter()
        out = np.empty((take.n_frames,) + self.rot.shape[1:])
        prev_best = None
        prev_pos = None
        ms = self.o["max_step"]
        hyst = self.o["hysteresis"]
        for t in range(take.n_frames):
            paths = self.graph.push(idx[t], dist[t], raw[t].astype(np.float32))
            frames = np.array([p.nodes[-1] for p in paths], dtype=np.int64)
            costs = np.array([p.cost for p in paths])
            if hyst > 0 and prev_best is not None:
                cont = (
                    (self.clip[frames] == self.clip[prev_best])
                    & (frames - prev_best >= 1)
                    & (frames - prev_best <= ms)
                )
                costs = costs + hyst * (~cont)
                order = np.argsort(costs, kind="stable")
                frames, costs = frames[order], costs[order]
            frames, costs = frames[: self.o["blend"]], costs[: self.o["blend"]]
            w = self.blend_weights(costs)
            if self.solver is not None:
                kk = min(self.o["solver_k"], len(frames))
                fr, ww = frames[:kk], w[:kk] / w[:kk].sum()
                root_acc = ww @ self.free[fr, self.root_site] if self.o["root_acc"] else None
                site_acc = np.einsum("p,psc->sc", ww, self.free[fr][:, self.sites])
                pose, _ = self.solver.solve(
                    self.rot[fr],
                    ww,
                    None,
                    ww @ self.vel[fr],
                    float(ww @ self.yaw[fr]),
                    float(ww @ self.height[fr]),
                    raw[t].reshape(-1, 3),
                    root_acc,
                    site_acc,
                )
                out[t] = filt(pose) if filt is not None else pose
                continue
            lam, mu = self.o["consensus"], self.o["prev_weight"]
            if lam > 0 or (mu > 0 and prev_pos is not None):
                pos = self.jp[frames]
                nj = pos.shape[1] / 3
                score = costs.copy()
                for _ in range(self.o["consensus_iters"]):
                    s = score.copy()
                    if lam > 0:
                        d = np.sqrt(np.sum((pos - w @ pos) ** 2, axis=1) / nj) * 100.0
                        s = s + lam * d
                    if mu > 0 and prev_pos is not None:
                        d = np.sqrt(np.sum((pos - prev_pos) ** 2, axis=1) / nj) * 100.0
                        s = s + mu * d
                    w = self.blend_weights(s)
                prev_pos = w @ pos
            else:
                prev_pos = w @ self.jp[frames]
            pose = _blend_quaternions(self.rot[frames], w)
            prev_best = frames[0]
            out[t] = filt(pose) if filt is not None else pose
        return {"rotations": out, "hits": idx}


class Reference:
    """The project's Reconstructor itself (to check that Olng reproduces it).

    Options: ``sensors`` (default the four), ``orientation`` (1: the takes'
    simulated sensor orientations are searched with, ``harness.attach_orientations``),
    ``angular_velocity`` (1: the takes' angular velocities, computed from the
    same orientations and the take's root yaw rate exactly as the database's
    rows are, ``_core.angular_velocity_features``), and any
    :class:`Reconstructor` keyword (e.g. ``orientation_weight``)."""

    def __init__(self, sensors=SENSORS, orientation=False, angular_velocity=False, **settings):
        self.sensors = tuple(sensors.split(",")) if isinstance(sensors, str) else tuple(sensors)
        self.orientation = bool(orientation)
        self.angular_velocity = bool(angular_velocity)
        self.settings = settings

    def prepare_fold(self, fold):
        if self.angular_velocity:
            from gyro import take_yaw_rates
            from harness import attach_orientations

            attach_orientations(fold)
            fold.gyro_yaw = take_yaw_rates(fold)
        if self.orientation:
            from harness import attach_orientations

            attach_orientations(fold)
        self.rec = (
            Reconstructor(fold.db, list(self.sensors), **self.settings) if fold.protocol == "lopo" else None
        )

    def make_filter(self):
        """The Reconstructor's output filter at its fixed gain (``smoothing_alpha``,
        ``smoothing_stages``; for the harness's lag). With ``smoothing_spread``
        the live gain is this or lower, so its lag is this or longer."""
        cfg = make_config(
            sensors=list(self.sensors),
            **{k: v for k, v in self.settings.items() if k in ("smoothing_alpha", "smoothing_stages")},
        )
        if cfg.smoothing_alpha >= 1.0:
            return None
        stages = [CausalRotationFilter(cfg.smoothing_alpha) for _ in range(cfg.smoothing_stages)]

        def run(q):
            for f in stages:
                q = f(q)
            return q

        return run

    def run_take(self, fold, take, rows):
        db = fold.db
        rec = self.rec
        if rows is not None:
            own = sorted(set(range(len(db.clips))) - set(np.unique(np.asarray(db.clip_index)[rows]).tolist()))
            sub = subset_database(db, [i for i in range(len(db.clips)) if i not in own])
            rec = Reconstructor(sub, list(self.sensors), **self.settings)
        rec.reset()
        quats = None
        if self.orientation:
            quats = take.orientations[:, db.site_indices(list(self.sensors))]
        rates = None
        if self.angular_velocity:
            yaw = fold.gyro_yaw[take.name]
            rates = _core.angular_velocity_features(
                take.orientations,
                yaw,
                np.zeros(len(yaw), np.int32),
                db.site_indices(list(self.sensors)),
                db.fps,
            ).reshape(take.n_frames, len(self.sensors), 3)
        sig = SensorSignals(
            np.arange(take.n_frames) / db.fps,
            take.readings(self.sensors),
            self.sensors,
            db.fps,
            orientations=quats,
            angular_velocities=rates,
        )
        result = rec.run(sig, orientation=self.orientation, angular_velocity=self.angular_velocity)
        return {"rotations": result.motion.rotations}


VARIANTS = {"default": Olng, "reference": Reference}
