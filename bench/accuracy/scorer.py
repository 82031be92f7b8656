"""A learned candidate scorer trained on the database itself (issue 10, item 2).

The Reconstructor blends the poses of its best 64 graph paths with a kernel
of the path cost, exp(-(c - c_min)^2 / sigma^2).  Here the blend weights are
``softmax(X beta)`` instead, X being per-candidate features (cost and its gap
to the best, rank, path length, per-sensor residuals of the raw and
low-passed features, a cost over a longer horizon than the graph's window,
continuity with the previous output, distance to the kernel blend's
consensus) and ``beta`` learned **inside the database** that the test take is
reconstructed against, never on a test take:

* training data: inside the database (without the test performer's takes —
  for LOPO the fold database itself, for LOTO the rows of the other two
  performers, so the test take's clip and its performer never train the
  scorer), each performer in turn is held out; its clips are run through the
  same candidate generation (k-NN search over the remaining performers' rows,
  neighbourhood graph) and every frame's candidates are recorded with the
  truth (the held-out clip's own joint positions);
* objective: the RMS joint-position error of the *blended* pose,
  ``|| sum_i p_i J_i - y ||`` with ``p = softmax(X beta)`` (J: the candidates'
  root-relative heading-frame joint positions), minimised by L-BFGS with an
  analytic gradient from the per-frame Gram matrices; a small ridge term;
  ``beta`` starts at the kernel blend (the feature (c - c_min)^2 / sigma^2
  with weight -1), so the kernel is inside the model class;
* alternatives: ``objective="expected"`` (mean of the candidates' own errors
  under p, a winner-take-all target) and ``objective="ridge"`` (ridge
  regression of each candidate's error, weights softmax(-pred / temp)).

The variant :class:`Learned` runs the Reconstructor's select loop (as
``variants.Olng``) with these weights; with ``scorer="horizon"`` it uses no
model but the kernel of a cost that mixes in the straight-back window cost
over ``horizon`` frames (the path costs over a longer horizon than w).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from variants import Olng, _blend_quaternions

F2 = dict(
    feat="raw+lp",
    lp_weight=2,
    blend=64,
    n_paths=64,
    blend_weights="kernel",
    sensor_weights=[1, 1, 2, 2],
    out_filter="ema2",
    alpha_out=0.5,
    k=512,
    lp2_alpha=0.1,
    lp2_weight=2,
    sigma=3,
)

FEATURES = (
    "dc",  # cost - min cost (m/s^2)
    "dc2",  # (cost - min)^2 / sigma^2: the kernel's exponent
    "rank",  # rank / n
    "logrank",  # log(1 + rank)
    "length",  # path length / w
    "nrec",  # reconstruction edges on the path
    "cont",  # 1 when the newest node continues the previous frame's top candidate
    "d_cons",  # cm from the kernel blend's joint positions
    "d_prev",  # cm from the previous output's joint positions
    "dH",  # straight-back cost over the horizon minus its min
    "dH2",  # its square / sigma^2
    "nn_dist",  # k-NN distance of the newest node minus the min
) + tuple(  # per-sensor residual |q - f| of each feature block (raw, low-pass 1, low-pass 2)
    f"res_{b}_{s}" for b in ("raw", "lp1", "lp2") for s in range(4)
)


# -- part-based blending (issue 10, per-limb candidate weighting) -----------------
PARTS = ("larm", "rarm", "lleg", "rleg", "trunk")
_ARM = ("clavicle", "humerus", "radius", "wrist", "hand", "finger", "thumb")
_LEG = ("hip", "femur", "tibia", "foot", "toe")
# which sensors' path costs weight a part's joints ("trunk": all sensors)
PART_SENSORS = {
    "limbs": {"larm": ("lwrist",), "rarm": ("rwrist",), "lleg": ("lankle",), "rleg": ("rankle",)},
    "pairs": {
        "larm": ("lwrist", "rwrist"),
        "rarm": ("lwrist", "rwrist"),
        "lleg": ("lankle", "rankle"),
        "rleg": ("lankle", "rankle"),
    },
}


def part_of_joint(name: str) -> str:
    """The body part of a skeleton node by its (ASF) name: an arm from the
    clavicle down, a leg from the hip joint down, else the trunk (root, spine,
    neck, head)."""
    n = name.lower()
    if n[:1] in ("l", "r"):
        if any(k in n for k in _ARM):
            return n[0] + "arm"
        if any(k in n for k in _LEG):
            return n[0] + "leg"
    return "trunk"


def rotation_parts(names) -> dict[str, np.ndarray]:
    """Node indices per part of the local rotations (the root rotation: trunk)."""
    parts = [part_of_joint(x) for x in names]
    parts[0] = "trunk"
    return {p: np.array([i for i, q in enumerate(parts) if q == p], dtype=np.int64) for p in PARTS}


def evaluated_parts(skeleton, nodes) -> dict[str, np.ndarray]:
    """Column groups (indices into ``nodes``) per part of evaluated points: a
    point belongs to the part of its parent node, whose rotation places it."""
    out: dict[str, list[int]] = {p: [] for p in PARTS}
    for i, j in enumerate(np.asarray(nodes).tolist()):
        par = skeleton.parents[j]
        out["trunk" if par <= 0 else part_of_joint(skeleton.names[par])].append(i)
    return {p: np.array(v, dtype=np.int64) for p, v in out.items()}


def sensor_columns(n_cols: int, n_sensors: int, ori_cols: int) -> np.ndarray:
    """The sensor of each search-feature column: blocks of 3 per sensor (readings
    and their low-passes), then ``ori_cols`` orientation columns, 9 per sensor."""
    n3 = n_cols - ori_cols
    if n3 % (3 * n_sensors) or ori_cols % (9 * n_sensors):
        raise ValueError(f"feature width {n_cols} does not split into {n_sensors} sensors")
    return np.concatenate([(np.arange(n3) // 3) % n_sensors, (np.arange(ori_cols) // 9) % n_sensors]).astype(
        np.int64
    )


@dataclass
class Records:
    """Training records of many frames: features [N, P, F], Gram [N, P, P],
    cross terms g [N, P], |y|^2 [N], number of joints E (RMS over joints), mask [N, P]."""

    x: np.ndarray
    gram: np.ndarray
    g: np.ndarray
    yy: np.ndarray
    e: int
    mask: np.ndarray

    def candidate_err_cm(self) -> np.ndarray:
        d = np.einsum("npp->np", self.gram) - 2 * self.g + self.yy[:, None]
        return np.sqrt(np.maximum(d, 0) / self.e) * 100.0


def pack(recs: list, e: int) -> Records:
    """Records from per-frame tuples (features [P, F], Gram [P, P], g [P], |y|^2)."""
    p = max(len(r[0]) for r in recs)
    n, nf = len(recs), recs[0][0].shape[1]
    x = np.zeros((n, p, nf))
    gram = np.zeros((n, p, p))
    g = np.zeros((n, p))
    yy = np.zeros(n)
    mask = np.zeros((n, p), dtype=bool)
    for i, (xi, gi, ci, yi) in enumerate(recs):
        m = len(xi)
        x[i, :m], gram[i, :m, :m], g[i, :m], yy[i], mask[i, :m] = xi, gi, ci, yi, True
    return Records(x, gram, g, yy, e, mask)


def concat(parts: list[Records]) -> Records:
    """Records of several sets (same P, F and E) in one."""
    return Records(
        *(np.concatenate([getattr(r, a) for r in parts]) for a in ("x", "gram", "g", "yy")),
        parts[0].e,
        np.concatenate([r.mask for r in parts]),
    )


def softmax_masked(s: np.ndarray, mask: np.ndarray) -> np.ndarray:
    s = np.where(mask, s, -np.inf)
    s = s - s.max(axis=-1, keepdims=True)
    w = np.exp(s)
    return w / w.sum(axis=-1, keepdims=True)


def blend_loss_s(s: np.ndarray, rec: Records, objective: str) -> tuple[float, np.ndarray]:
    """Mean over frames of the blended pose's RMS error (cm) for log-weights
    ``s`` [N, P], and its gradient in ``s``."""
    p = softmax_masked(s, rec.mask)
    if objective in ("blend", "mlp"):
        gp = np.einsum("nij,nj->ni", rec.gram, p)
        sq = np.einsum("ni,ni->n", p, gp) - 2 * np.einsum("ni,ni->n", p, rec.g) + rec.yy
        sq = np.maximum(sq, 1e-12)
        loss_t = np.sqrt(sq / rec.e) * 100.0
        dl_dp = (2 * gp - 2 * rec.g) * (100.0 / (2 * np.sqrt(sq * rec.e)))[:, None]
    else:  # expected candidate error
        err = np.where(rec.mask, rec.candidate_err_cm(), 0.0)
        loss_t = np.einsum("ni,ni->n", p, err)
        dl_dp = err
    ds = p * (dl_dp - np.einsum("ni,ni->n", p, dl_dp)[:, None])
    return float(loss_t.mean()), ds / s.shape[0]


def blend_loss(beta: np.ndarray, rec: Records, lam: float, objective: str) -> tuple[float, np.ndarray]:
    """Loss of the linear scorer s = X beta (+ lam |beta|^2) and its gradient in beta."""
    loss, ds = blend_loss_s(rec.x @ beta, rec, objective)
    grad = np.einsum("ni,nif->f", ds, rec.x) + 2 * lam * beta
    return loss + lam * float(beta @ beta), grad


def mlp_unpack(theta: np.ndarray, f: int, h: int):
    """(beta [F], W [H, F], b [H], v [H]) from the flat parameter vector."""
    beta, rest = theta[:f], theta[f:]
    w = rest[: h * f].reshape(h, f)
    b = rest[h * f : h * f + h]
    v = rest[h * f + h :]
    return beta, w, b, v


def mlp_scores(theta: np.ndarray, z: np.ndarray, h: int):
    """Scores s = z beta + v . tanh(W z + b) of a linear model with one hidden layer."""
    beta, w, b, v = mlp_unpack(theta, z.shape[-1], h)
    hid = np.tanh(z @ w.T + b)
    return z @ beta + hid @ v, hid


def mlp_loss(theta: np.ndarray, rec: Records, lam: float, h: int) -> tuple[float, np.ndarray]:
    """Blend loss of the one-hidden-layer scorer; ridge lam on the hidden layer's weights."""
    z = rec.x
    beta, w, b, v = mlp_unpack(theta, z.shape[-1], h)
    s, hid = mlp_scores(theta, z, h)
    loss, ds = blend_loss_s(s, rec, "mlp")
    dbeta = np.einsum("np,npf->f", ds, z)
    dv = np.einsum("np,nph->h", ds, hid)
    da = ds[..., None] * v * (1 - hid**2)
    dw = np.einsum("nph,npf->hf", da, z) + 2 * lam * w
    db = da.sum(axis=(0, 1))
    dv = dv + 2 * lam * v
    reg = lam * (float(np.sum(w * w)) + float(v @ v))
    return loss + reg, np.concatenate([dbeta, dw.ravel(), db, dv])


class Model:
    """Standardisation and weights of a learned scorer."""

    def __init__(
        self,
        objective: str = "blend",
        lam: float = 1e-3,
        features=FEATURES,
        temp: float = 1.0,
        hidden: int = 16,
    ):
        self.objective, self.lam, self.features, self.temp = objective, lam, tuple(features), temp
        self.hidden = hidden
        self.cols = [FEATURES.index(f) for f in self.features]

    def fit(self, rec: Records, sigma: float) -> dict:
        x = rec.x[..., self.cols]
        m = rec.mask[..., None]
        cnt = m.sum()
        self.mu = (x * m).sum(axis=(0, 1)) / cnt
        self.sd = np.sqrt((((x - self.mu) * m) ** 2).sum(axis=(0, 1)) / cnt) + 1e-9
        z = np.where(m, (x - self.mu) / self.sd, 0.0)
        beta0 = np.zeros(len(self.cols))
        if "dc2" in self.features:
            beta0[self.features.index("dc2")] = -self.sd[self.features.index("dc2")]  # the kernel
        zrec = Records(z, rec.gram, rec.g, rec.yy, rec.e, rec.mask)
        if self.objective == "ridge":
            err = rec.candidate_err_cm()
            zz = z[rec.mask]
            ee = err[rec.mask]
            a = zz.T @ zz + self.lam * len(ee) * np.eye(zz.shape[1])
            coef = np.linalg.solve(a, zz.T @ (ee - ee.mean()))
            self.beta = -coef / self.temp
        else:
            res = minimize(
                blend_loss,
                beta0,
                args=(zrec, self.lam, "blend" if self.objective == "mlp" else self.objective),
                jac=True,
                method="L-BFGS-B",
            )
            self.beta = res.x
        before = blend_loss(beta0, zrec, 0.0, "blend")[0]
        after = blend_loss(self.beta, zrec, 0.0, "blend")[0]
        self.theta = None
        if self.objective == "mlp":
            # start at the linear solution, a small random hidden layer (seeded), v = 0
            rng = np.random.default_rng(0)
            f, h = len(self.cols), self.hidden
            theta0 = np.concatenate([self.beta, 0.3 * rng.normal(size=h * f), np.zeros(h), np.zeros(h)])
            res = minimize(
                mlp_loss,
                theta0,
                args=(zrec, self.lam, h),
                jac=True,
                method="L-BFGS-B",
                options={"maxiter": 300},
            )
            self.theta = res.x
            after = mlp_loss(self.theta, zrec, 0.0, h)[0]
        oracle = float(np.where(rec.mask, rec.candidate_err_cm(), np.inf).min(axis=1).mean())
        return {"kernel_cm": before, "learned_cm": after, "best_candidate_cm": oracle, "frames": len(rec.yy)}

    def score(self, x: np.ndarray) -> np.ndarray:
        """Log-weights of the candidates; for the blend objectives divided by
        ``temp`` (> 1 softens the learned weights: less switching, less jitter)."""
        z = (x[..., self.cols] - self.mu) / self.sd
        if self.theta is not None:
            return mlp_scores(self.theta, z, self.hidden)[0] / self.temp
        s = z @ self.beta
        return s if self.objective == "ridge" else s / self.temp


class Learned(Olng):
    """Olng's select loop (F2 defaults) with a learned or horizon scorer.

    Options beyond Olng's:
        scorer: "learned" | "horizon" | "kernel" (F2 itself, through this loop) |
            "modeseek" (the kernel weights restricted to the top candidate's pose
            mode, mode_bandwidth cm, mode_iters mean-shift steps) |
            "parts" (each body part's local rotations blended with its own kernel
            weights: a limb by part_mix a of its own sensor's path cost plus
            1 - a of the whole cost, kernel width part_sigma (default sigma);
            the trunk and root by the whole cost; part_split "limbs" (each limb
            its own sensor) or "pairs" (arms both wrists, legs both ankles));
            part_pool: the limbs are blended over the best part_pool graph paths
            (0: the same ``blend`` paths as the trunk; needs n_paths >= part_pool);
            part_scale False: the own-sensor cost unscaled (see _part_costs);
            part_cost "path" (the own sensors' distance averaged over the path)
            or "node" (the newest node's only); part_blocks "all" | "ori" | "acc":
            the own-sensor cost over all its feature columns or, with orientation
            features, only its orientation / acceleration columns.
        track_parts: report the per-part oracles of the blended paths
            (``part_oracles``).
        horizon: frames of the straight-back cost; horizon_mix gamma: the
            "horizon" scorer's cost (1 - gamma) c + gamma c_H.
        objective ("blend" | "expected" | "ridge" | "mlp": one hidden tanh layer
            of ``hidden`` units beside the linear term), lam, features
            (comma-separated names), temp: the model.
        train_every: every n-th clip of each held-out performer is run for training
            (frame_every: every n-th frame of it recorded).
        train_protocol: "lopo" | "loto" | "same" (the fold's): how the training
            clips are searched inside the database (see training_records).
        track_paths: also report best_of_paths_cm, the best of the blended
            paths' newest nodes per frame (mean over takes).
    """

    def __init__(
        self,
        scorer="learned",
        horizon=24,
        horizon_mix=0.5,
        objective="blend",
        lam=1e-3,
        features=None,
        temp=1.0,
        hidden=16,
        train_every=2,
        frame_every=2,
        train_protocol="same",
        track_paths=False,
        mode_bandwidth=15.0,
        mode_iters=3,
        part_mix=0.5,
        part_sigma=None,
        part_split="limbs",
        part_pool=0,
        part_scale=True,
        part_cost="path",
        part_blocks="all",
        track_parts=False,
        **options,
    ):
        opts = dict(F2)
        opts.update(options)
        super().__init__(**opts)
        self.scorer, self.horizon, self.horizon_mix = scorer, int(horizon), float(horizon_mix)
        self.objective, self.lam, self.temp, self.hidden = objective, float(lam), float(temp), int(hidden)
        if isinstance(features, str):
            features = [features]
        self.feature_names = tuple(features) if features else FEATURES
        self.train_every, self.frame_every = int(train_every), int(frame_every)
        self.train_protocol = train_protocol
        self.track_paths = bool(track_paths)
        self.mode_bandwidth, self.mode_iters = float(mode_bandwidth), int(mode_iters)
        self.part_mix = float(part_mix)
        self.part_sigma = float(self.o["sigma"] if part_sigma is None else part_sigma)
        if part_split not in PART_SENSORS:
            raise ValueError(f"part_split must be one of {sorted(PART_SENSORS)}, got {part_split!r}")
        self.part_split = part_split
        self.part_pool, self.part_scale = int(part_pool), bool(part_scale)
        if part_cost not in ("path", "node"):
            raise ValueError(f"part_cost must be 'path' or 'node', got {part_cost!r}")
        self.part_cost = part_cost
        if part_blocks not in ("all", "ori", "acc"):
            raise ValueError(f"part_blocks must be 'all', 'ori' or 'acc', got {part_blocks!r}")
        self.part_blocks = part_blocks
        if self.part_pool and self.part_pool > self.n_paths:
            raise ValueError(f"part_pool {self.part_pool} exceeds n_paths {self.n_paths}")
        self.track_parts = bool(track_parts)
        self.model: Model | None = None
        self.models: dict[tuple, Model] = {}  # per (protocol, fold, test performer)

    # -- helpers -----------------------------------------------------------------
    def prepare_fold(self, fold) -> None:
        super().prepare_fold(fold)
        if "clip_start" not in fold.cache:
            fold.cache["clip_start"] = np.array([c.start for c in fold.db.clips])
            fold.cache["performer"] = np.array([c.performer for c in fold.db.clips])
        self.clip_start = fold.cache["clip_start"]
        self.performer = fold.cache["performer"]
        self.fold = fold
        self.rot_parts = rotation_parts(fold.db.skeleton.names)
        ori_cols = 9 * len(self.sensors) if self.o["ori_weight"] > 0 else 0
        if self.o["ori_lp_weight"] > 0 and ori_cols:
            ori_cols *= 2
        col = sensor_columns(self.feats.shape[1], len(self.sensors), ori_cols)
        self.sensor_onehot = (col[:, None] == np.arange(len(self.sensors))[None, :]).astype(np.float64)
        # part_blocks: the own-sensor cost over the orientation or the acceleration columns only
        if self.part_blocks != "all":
            if not ori_cols:
                raise ValueError("part_blocks needs orientation features (ori_weight > 0)")
            is_ori = np.arange(len(col)) >= len(col) - ori_cols
            self.sensor_onehot[is_ori if self.part_blocks == "acc" else ~is_ori] = 0.0

    def _horizon_cost(self, q: np.ndarray, t: int, paths, frames: np.ndarray) -> np.ndarray:
        """Mean distance over the last ``horizon`` frames between the query
        features and the database frames straight back from each candidate
        (the path's mean step per frame, clamped at its clip's start)."""
        h = np.arange(min(self.horizon, t + 1))
        steps = np.array(
            [(p.nodes[-1] - p.nodes[0]) / (p.length - 1) if p.length > 1 else 1.0 for p in paths]
        )
        # a path across a reconstruction edge has no meaningful mean step
        steps = np.clip(steps, 0.5, self.o["max_step"])
        dbf = frames[:, None] - np.rint(steps[:, None] * h[None, :]).astype(np.int64)
        dbf = np.maximum(dbf, self.clip_start[self.clip[frames]][:, None])
        d = self.feats[dbf] - q[t - h][None, :, :]
        return np.sqrt(np.einsum("phd,phd->ph", d, d)).mean(axis=1)

    def candidate_features(self, q, t, paths, frames, costs, dist_of, prev_pos, prev_best) -> np.ndarray:
        n = len(frames)
        sig2 = float(self.o["sigma"]) ** 2
        dc = costs - costs.min()
        w0 = np.exp(-(dc**2) / sig2)
        w0 /= w0.sum()
        pos = self.jp[frames]
        nj = pos.shape[1] / 3
        cons = w0 @ pos
        d_cons = np.sqrt(np.sum((pos - cons) ** 2, axis=1) / nj) * 100.0
        d_prev = (
            np.zeros(n) if prev_pos is None else np.sqrt(np.sum((pos - prev_pos) ** 2, axis=1) / nj) * 100.0
        )
        ms = self.o["max_step"]
        if prev_best is None:
            cont = np.zeros(n)
        else:
            step = frames - prev_best
            cont = ((self.clip[frames] == self.clip[prev_best]) & (step >= 1) & (step <= ms)).astype(float)
        hc = self._horizon_cost(q, t, paths, frames)
        dh = hc - hc.min()
        rank = np.arange(n, dtype=float)
        lengths = np.array([p.length for p in paths], dtype=float) / self.o["window"]
        nrec = np.array([p.n_reconstructed for p in paths], dtype=float)
        nn = dist_of(frames)
        nn = nn - nn.min()
        cols = [
            dc,
            dc**2 / sig2,
            rank / 64.0,
            np.log1p(rank),
            lengths,
            nrec,
            cont,
            d_cons,
            d_prev,
            dh,
            dh**2 / sig2,
            nn,
        ]
        d = (self.feats[frames] - q[t]).reshape(n, -1, 3)
        res = np.sqrt(np.einsum("pbc,pbc->pb", d, d))  # [P, blocks * sensors]
        return np.concatenate([np.stack(cols, axis=1), res], axis=1)

    def _part_costs(
        self, q: np.ndarray, t: int, paths, costs: np.ndarray, mix: float | None = None
    ) -> dict[str, np.ndarray]:
        """Path cost per limb: ``mix`` (default ``part_mix``) a of the path's mean feature distance
        over the part's own sensors (scaled by sqrt(sum of all sensor weights /
        the part's), so that a candidate fitting every sensor alike gets the
        whole cost) plus (1 - a) of the whole path cost. The trunk: the whole cost."""
        lens = np.array([p.length for p in paths], dtype=np.int64)
        nodes = np.concatenate([np.asarray(p.nodes, dtype=np.int64) for p in paths])
        times = np.concatenate([np.arange(t - n + 1, t + 1) for n in lens])
        d = self.feats[nodes].astype(np.float64) - q[times]
        d2 = (d * d) @ self.sensor_onehot  # [nodes, S] squared distance per sensor
        starts = np.concatenate([[0], np.cumsum(lens)[:-1]])
        sw = self._sensor_w()
        out = {"trunk": costs}
        for part, names in PART_SENSORS[self.part_split].items():
            cols = [self.sensors.index(x) for x in names]
            scale = np.sqrt(sw.sum() / sw[cols].sum()) if self.part_scale else 1.0
            dn = np.sqrt(d2[:, cols].sum(axis=1)) * scale
            if self.part_cost == "node":  # the newest node's residual only
                own = dn[starts + lens - 1]
            else:
                own = np.add.reduceat(dn, starts) / lens
            a = self.part_mix if mix is None else mix
            out[part] = a * own + (1.0 - a) * costs
        return out

    def _part_pose(
        self, frames: np.ndarray, costs: np.ndarray, pool: np.ndarray, pcost: dict[str, np.ndarray]
    ) -> np.ndarray:
        """The trunk's local rotations (root included) blended over the ``blend``
        paths ``frames`` with the whole cost and ``sigma`` (the kernel blend);
        each limb's over the ``pool`` paths with its own cost ``pcost`` and
        ``part_sigma``."""
        pose = np.empty(self.rot.shape[1:])
        for part, joints in self.rot_parts.items():
            trunk = part == "trunk"
            c = costs if trunk else pcost[part]
            sig = self.o["sigma"] if trunk else self.part_sigma
            w = np.exp(-((c - c.min()) ** 2) / float(sig) ** 2)
            cand = self.rot[frames if trunk else pool][:, joints]
            pose[joints] = _blend_quaternions(cand, w / w.sum())
        return pose

    def _mode_seek(self, pos: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Kernel weights restricted to the mode of the candidates' poses that
        holds the best-weighted one: mean-shift in joint-position space
        (Gaussian of bandwidth ``mode_bandwidth`` cm RMS per joint) started
        at the top candidate, the final weights w_i exp(-d_i^2 / h^2)."""
        nj = pos.shape[1] / 3
        centre = pos[int(np.argmax(w))]
        h2 = (self.mode_bandwidth / 100.0) ** 2
        for _ in range(self.mode_iters):
            d2 = np.sum((pos - centre) ** 2, axis=1) / nj
            wm = w * np.exp(-d2 / h2)
            wm /= wm.sum()
            centre = wm @ pos
        return wm

    # -- the loop ----------------------------------------------------------------
    def loop(self, q, raw, idx, dist, truth_pos=None):
        """Run the select loop over one stream. Returns the output rotations
        and, when ``truth_pos`` [T, 3J] is given, the training records."""
        self.graph.reset()
        filt = self.make_filter()
        t_n = q.shape[0]
        out = np.empty((t_n,) + self.rot.shape[1:])
        prev_pos, prev_best = None, None
        recs = []
        if self.track_paths or self.track_parts:
            self.path_frames = np.empty((t_n, int(self.o["blend"])), dtype=np.int64)
            self.blend_rot = np.empty_like(out)  # the blended poses before the output filter
            # per frame the paths' whole cost and each limb's own-sensor cost (padded like path_frames)
            self.path_costs = np.empty(self.path_frames.shape)
            self.own_costs = {p: np.empty(self.path_frames.shape) for p in PARTS[:-1]}
        sig2 = float(self.o["sigma"]) ** 2
        for t in range(t_n):
            all_paths = self.graph.push(idx[t], dist[t], raw[t].astype(np.float32))
            paths = all_paths[: self.o["blend"]]
            frames = np.array([p.nodes[-1] for p in paths], dtype=np.int64)
            costs = np.array([p.cost for p in paths])
            lookup = dict(zip(idx[t].tolist(), dist[t].tolist()))
            big = float(dist[t].max())

            def dist_of(fr, lookup=lookup, big=big):
                return np.array([lookup.get(int(f), big) for f in fr])

            need_x = truth_pos is not None or self.scorer == "learned"
            x = (
                self.candidate_features(q, t, paths, frames, costs, dist_of, prev_pos, prev_best)
                if need_x
                else None
            )
            if self.scorer == "learned" and self.model is not None and truth_pos is None:
                s = self.model.score(x)
                w = np.exp(s - s.max())
            elif self.scorer == "horizon":
                hc = self._horizon_cost(q, t, paths, frames)
                c = (1 - self.horizon_mix) * costs + self.horizon_mix * hc
                w = np.exp(-((c - c.min()) ** 2) / sig2)
            else:
                w = np.exp(-((costs - costs.min()) ** 2) / sig2)
            w = w / w.sum()
            pos = self.jp[frames]
            if self.scorer == "modeseek":
                w = self._mode_seek(pos, w)
            if truth_pos is not None and t % self.frame_every == 0:
                y = truth_pos[t]
                recs.append((x, pos @ pos.T, pos @ y, float(y @ y)))
            prev_pos = w @ pos
            prev_best = frames[int(np.argmax(w))]
            if self.track_paths or self.track_parts:
                self.path_frames[t] = frames[0]
                self.path_frames[t, : len(frames)] = frames
            if self.track_parts:
                self.path_costs[t] = costs[0]
                self.path_costs[t, : len(costs)] = costs
                for part, c in self._part_costs(q, t, paths, costs, mix=1.0).items():
                    if part != "trunk":
                        self.own_costs[part][t] = c[0]
                        self.own_costs[part][t, : len(c)] = c
            if self.scorer == "parts":
                pool = all_paths[: self.part_pool] if self.part_pool else paths
                pool_costs = np.array([p.cost for p in pool])
                pose = self._part_pose(
                    frames,
                    costs,
                    np.array([p.nodes[-1] for p in pool], dtype=np.int64),
                    self._part_costs(q, t, pool, pool_costs),
                )
            else:
                pose = _blend_quaternions(self.rot[frames], w)
            if self.track_paths or self.track_parts:
                self.blend_rot[t] = pose
            out[t] = filt(pose) if filt is not None else pose
        return out, recs

    # -- training inside the database -----------------------------------------------
    def training_records(
        self, fold, exclude_performer: str | None, protocol: str = "lopo"
    ) -> dict[str, Records]:
        """Records per held-out performer: every ``train_every``-th clip of
        each performer of the database (other than ``exclude_performer``),
        run against the rows of the remaining performers (``protocol``
        "lopo") or against every row but the clip's own ("loto": leave one
        take out inside the database, the test protocol's situation); never
        against ``exclude_performer``'s rows."""
        from sparsemocap import _core

        db = fold.db
        perf_rows = self.performer[self.clip]
        performers = sorted(set(self.performer.tolist()) - {exclude_performer})
        raw_all = db.features(list(self.sensors)).astype(np.float64)
        out = {}
        for held in performers:
            rows = np.flatnonzero((perf_rows != held) & (perf_rows != exclude_performer))
            tree = _core.KdTree(np.ascontiguousarray(self.feats[rows]))
            clips = [i for i, c in enumerate(db.clips) if c.performer == held][:: self.train_every]
            recs = []
            for ci in clips:
                c = db.clips[ci]
                sl = slice(c.start, c.start + c.length)
                q = np.asarray(self.feats[sl], dtype=np.float64)
                if protocol == "loto":
                    rows = np.flatnonzero((perf_rows != exclude_performer) & (self.clip != ci))
                    tree = _core.KdTree(np.ascontiguousarray(self.feats[rows]))
                idx, dist = tree.query(self.feats[sl], self.o["k"])
                idx = rows[idx]
                _, r = self.loop(q, raw_all[sl], idx, dist, truth_pos=self.jp[sl])
                recs += r
            out[held] = pack(recs, self.jp.shape[1] // 3)
        return out

    def model_for(self, fold, performer: str) -> Model:
        """The scorer of a test performer, trained on the fold's database
        without that performer's rows (cached per fold)."""
        excl = performer if performer in set(self.performer.tolist()) else None
        proto = fold.protocol if self.train_protocol == "same" else self.train_protocol
        key = (
            "records",
            excl,
            proto,
            self.train_every,
            self.frame_every,
            tuple(sorted(self.o.items(), key=str).__repr__()),
        )
        if key not in fold.cache:
            fold.cache[key] = self.training_records(fold, excl, proto)
        model = Model(self.objective, self.lam, self.feature_names, self.temp, self.hidden)
        info = model.fit(concat(list(fold.cache[key].values())), float(self.o["sigma"]))
        print(
            f"  scorer for {performer} (database without {excl}): {info} beta "
            + " ".join(f"{f}={b:+.3f}" for f, b in zip(model.features, model.beta)),
            flush=True,
        )
        return model

    def run_take(self, fold, take, rows) -> dict:
        raw, q, idx, dist = self.search(fold, take, rows)
        q = np.asarray(q, dtype=np.float64)  # the loop's query features, as searched
        if self.scorer == "learned":
            key = (fold.protocol, fold.name, take.performer)
            if key not in self.models:
                self.models[key] = self.model_for(fold, take.performer)
            self.model = self.models[key]
        out, _ = self.loop(q, raw, idx, dist)
        res = {"rotations": out, "hits": idx}
        if self.track_paths:
            from harness import best_of_k_cm

            # per frame the closest to the truth of the blended paths' newest
            # nodes: what any reweighting of the blend could reach at best
            # (mean over the take's frames; the harness averages over takes)
            res["extra"] = {"best_of_paths_cm": float(best_of_k_cm(fold, take, self.path_frames).mean())}
        if self.track_parts:
            res.setdefault("extra", {}).update(self.part_oracles(fold, take))
        return res

    def part_oracles(self, fold, take) -> dict[str, float]:
        """Per frame, over the blended paths' newest nodes (mean over the take's frames):
        * ``best_of_paths_cm``: the closest whole pose (as ``track_paths``);
        * ``part_oracle_cm``: each part's evaluated points from its own closest
          candidate (the squared errors of the parts' points summed, then the
          metric's RMS): what choosing per part can reach in joint positions;
        * ``part_assembled_cm``: the local rotations of each part taken from
          that part's closest candidate and put through the metric (FK on the
          truth's skeleton): the same choice as one pose;
        * ``part_fk_oracle_cm``: the trunk as in ``part_assembled_cm``, each limb
          the best on that trunk (``_part_fk_oracle``);
        * ``part_fk_limbs_cm``: the variant's own blended trunk (before the output
          filter), each limb the best on it: what a per-limb choice alone can reach;
        * ``blend_unfiltered_cm``: the variant's blended pose before the output filter;
        * ``limb_*``: how the whole and the own-sensor costs rank each limb's
          candidates (``_limb_cost_agreement``).
        The choice of each part uses the truth: an oracle, never an output."""
        from sparsemocap.evaluation.metrics import evaluate_take

        poses = fold.poses_for(take)
        e = poses.nodes.size
        groups = evaluated_parts(take.truth.skeleton, poses.nodes)
        t_n, n_p = self.path_frames.shape
        whole = np.zeros((t_n, n_p))
        part_min = np.zeros(t_n)
        best = {}
        limb_err = {p: np.empty((t_n, n_p)) for p in PARTS[:-1]}
        for t0 in range(0, t_n, 256):  # chunks: [T, P, 3E] at once is large
            sl = slice(t0, min(t0 + 256, t_n))
            d = poses.vectors[self.path_frames[sl]] - take.truth_vectors[sl, None, :]
            d2 = (d * d).reshape(d.shape[0], n_p, e, 3).sum(axis=3)  # [t, P, E]
            whole[sl] = d2.sum(axis=2)
            for part, cols in groups.items():
                pe = d2[:, :, cols].sum(axis=2)
                if part != "trunk":
                    limb_err[part][sl] = pe
                part_min[sl] += pe.min(axis=1)
                best.setdefault(part, []).append(np.argmin(pe, axis=1))
        rot = np.empty((t_n,) + self.rot.shape[1:])
        ar = np.arange(t_n)
        for part, joints in self.rot_parts.items():
            fr = self.path_frames[ar, np.concatenate(best[part])]
            rot[:, joints] = self.rot[fr][:, joints]
        assembled = evaluate_take(take.truth, rot).per_frame_rms_cm
        return {
            "best_of_paths_cm": float((np.sqrt(whole.min(axis=1) / e) * 100.0).mean()),
            "part_oracle_cm": float((np.sqrt(part_min / e) * 100.0).mean()),
            "part_assembled_cm": float(assembled.mean()),
            "part_fk_oracle_cm": self._part_fk_oracle(take, poses.nodes, groups, rot),
            "part_fk_limbs_cm": self._part_fk_oracle(take, poses.nodes, groups, self.blend_rot),
            "blend_unfiltered_cm": float(evaluate_take(take.truth, self.blend_rot).per_frame_rms_cm.mean()),
            **self._limb_cost_agreement(limb_err, groups),
        }

    def _limb_cost_agreement(self, limb_err: dict, groups: dict) -> dict[str, float]:
        """How well each cost ranks a limb's candidates (means over the four
        limbs and the frames): the rank correlation of the whole path cost and
        of the limb's own-sensor cost with the limb's point error over the
        paths; the limb's RMS error (cm) of the candidate each cost ranks
        first, and of the closest (the per-limb oracle)."""

        def ranks(x: np.ndarray) -> np.ndarray:
            return np.argsort(np.argsort(x, axis=1), axis=1).astype(np.float64)

        def corr(a: np.ndarray, b: np.ndarray) -> float:
            a = a - a.mean(axis=1, keepdims=True)
            b = b - b.mean(axis=1, keepdims=True)
            den = np.sqrt((a * a).sum(axis=1) * (b * b).sum(axis=1))
            return float(np.mean(np.where(den > 0, (a * b).sum(axis=1) / np.maximum(den, 1e-30), 0.0)))

        ar = np.arange(self.path_frames.shape[0])
        out = {
            k: []
            for k in ("limb_corr_all", "limb_corr_own", "limb_top_all_cm", "limb_top_own_cm", "limb_best_cm")
        }
        for part, err in limb_err.items():
            n = len(groups[part])
            cm = np.sqrt(err / n) * 100.0
            re = ranks(err)
            own = self.own_costs[part]
            out["limb_corr_all"].append(corr(ranks(self.path_costs), re))
            out["limb_corr_own"].append(corr(ranks(own), re))
            out["limb_top_all_cm"].append(float(cm[ar, np.argmin(self.path_costs, axis=1)].mean()))
            out["limb_top_own_cm"].append(float(cm[ar, np.argmin(own, axis=1)].mean()))
            out["limb_best_cm"].append(float(cm.min(axis=1).mean()))
        return {k: float(np.mean(v)) for k, v in out.items()}

    def _part_fk_oracle(self, take, nodes, groups, rot: np.ndarray) -> float:
        """The trunk (and root) of ``rot`` (e.g. the candidate closest in the
        trunk's points), then each limb's local rotations from the
        candidate whose limb, put on that trunk, is closest in the limb's
        points (exact given the trunk: a limb's points depend only on the
        trunk's and its own rotations, and the metric's heading only on the
        root's, the hip joints having no degrees of freedom on HDM05). Mean
        over frames of the metric's RMS."""
        from sparsemocap.evaluation.metrics import heading_frame_positions

        t_n, n_p = self.path_frames.shape
        sk = take.truth.skeleton
        truth = take.truth_vectors.reshape(t_n, -1, 3)
        sq = np.zeros(t_n)
        tc = groups["trunk"]
        trunk = heading_frame_positions(sk, rot, nodes)
        sq += np.sum((trunk[:, tc] - truth[:, tc]) ** 2, axis=(1, 2))
        for part in PARTS[:-1]:
            joints, cols = self.rot_parts[part], groups[part]
            cand = np.repeat(rot[None], n_p, axis=0)  # [P, T, J, 4]
            cand[:, :, joints] = np.transpose(self.rot[self.path_frames][:, :, joints], (1, 0, 2, 3))
            pos = heading_frame_positions(sk, cand.reshape((-1,) + rot.shape[1:]), nodes)
            pos = pos.reshape(n_p, t_n, -1, 3)[:, :, cols]
            sq += np.sum((pos - truth[None, :, cols]) ** 2, axis=(2, 3)).min(axis=0)
        return float((np.sqrt(sq / len(nodes)) * 100.0).mean())


def _math_check() -> None:
    """Finite-difference check of blend_loss's gradient (run: python scorer.py)."""
    rng = np.random.default_rng(0)
    n, p, f, e = 5, 7, 4, 6
    j = rng.normal(size=(n, p, e))
    y = rng.normal(size=(n, e))
    mask = np.ones((n, p), dtype=bool)
    mask[0, 5:] = False
    rec = Records(
        rng.normal(size=(n, p, f)),
        np.einsum("npe,nqe->npq", j, j),
        np.einsum("npe,ne->np", j, y),
        np.einsum("ne,ne->n", y, y),
        e,
        mask,
    )
    for obj in ("blend", "expected"):
        b = rng.normal(size=f)
        _, gr = blend_loss(b, rec, 0.01, obj)
        num = np.array(
            [
                (
                    blend_loss(b + 1e-6 * np.eye(f)[i], rec, 0.01, obj)[0]
                    - blend_loss(b - 1e-6 * np.eye(f)[i], rec, 0.01, obj)[0]
                )
                / 2e-6
                for i in range(f)
            ]
        )
        assert np.allclose(gr, num, rtol=1e-4, atol=1e-6), (obj, gr, num)
    h = 3
    theta = rng.normal(size=f + h * f + 2 * h)
    _, gr = mlp_loss(theta, rec, 0.01, h)
    eye = np.eye(theta.size)
    num = np.array(
        [
            (
                mlp_loss(theta + 1e-6 * eye[i], rec, 0.01, h)[0]
                - mlp_loss(theta - 1e-6 * eye[i], rec, 0.01, h)[0]
            )
            / 2e-6
            for i in range(theta.size)
        ]
    )
    assert np.allclose(gr, num, rtol=1e-4, atol=1e-6), ("mlp", gr, num)
    print("gradients ok")


CV_MODELS = {
    "kernel features (dc, dc2)": dict(features=("dc", "dc2")),
    "+ nn_dist": dict(features=("dc", "dc2", "nn_dist")),
    "+ horizon": dict(features=("dc", "dc2", "dH", "dH2")),
    "+ residuals": dict(features=("dc", "dc2", "nn_dist") + FEATURES[12:]),
    "+ poses (d_cons, d_prev, cont)": dict(features=("dc", "dc2", "nn_dist", "d_cons", "d_prev", "cont")),
    "all, blend, lam 1e-3": dict(),
    "all, blend, lam 1e-2": dict(lam=1e-2),
    "all, expected error": dict(objective="expected"),
    "all, MLP 16 hidden, lam 1e-2": dict(objective="mlp", lam=1e-2),
    "all, MLP 16 hidden, lam 1e-1": dict(objective="mlp", lam=1e-1),
}


def cross_validate(protocol: str = "lopo", train_every: int = 2) -> None:
    """Inside each fold's database, train on one held-out performer's records
    and validate on the other's (and the reverse): the blended pose's error
    in the database's joint-position space, kernel blend against each model.
    Records are cached as pickles next to the harness cache."""
    import pickle
    from pathlib import Path

    import harness

    for fold in harness.load_folds(protocol):
        v = Learned(train_every=train_every)
        v.prepare_fold(fold)
        pkl = Path(harness.CACHE) / f"records-{fold.name}-{Path(fold.db.path).name}-e{train_every}.pkl"
        if pkl.is_file():
            with open(pkl, "rb") as fh:
                recs = pickle.load(fh)
        else:
            recs = v.training_records(fold, fold.name if protocol == "lopo" else None)
            with open(pkl, "wb") as fh:
                pickle.dump(recs, fh)
        for r in recs.values():
            r.e = v.jp.shape[1] // 3  # joints (pickles of the first version held 3 J)
        names = sorted(recs)
        for label, opts in CV_MODELS.items():
            cells = []
            for a, b in ((names[0], names[1]), (names[1], names[0])):
                m = Model(**opts)
                info = m.fit(recs[a], float(v.o["sigma"]))
                zb = Records(
                    np.where(recs[b].mask[..., None], (recs[b].x[..., m.cols] - m.mu) / m.sd, 0.0),
                    recs[b].gram,
                    recs[b].g,
                    recs[b].yy,
                    recs[b].e,
                    recs[b].mask,
                )
                beta0 = np.zeros(len(m.cols))
                beta0[m.features.index("dc2")] = -m.sd[m.features.index("dc2")]
                k = blend_loss(beta0, zb, 0.0, "blend")[0]
                lv = blend_loss_s(m.score(recs[b].x) * m.temp, zb, "blend")[0]
                cells.append(
                    f"{a}->{b}: train {info['kernel_cm']:.2f}->{info['learned_cm']:.2f}, "
                    f"val {k:.2f}->{lv:.2f}"
                )
            print(f"{fold.name} | {label} | " + " | ".join(cells), flush=True)


if __name__ == "__main__":
    import sys

    if sys.argv[1:2] == ["cv"]:
        cross_validate()
    else:
        _math_check()
