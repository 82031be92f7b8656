"""Local linear regression over the blend's candidates (issue 10, docs/accuracy.md (l)).

The Reconstructor's output is a kernel (Nadaraya-Watson) average of its
candidate poses: sum_i w_i pose_i.  Such an average has a first-order bias
wherever the candidates' features are not spread evenly around the query's
(the weighted mean of the candidates' features is not the query's).  A
*local linear* estimate removes it: per frame, over the candidates, fit

    y_i ~ a + B (f_i - f_q)        (weighted ridge regression, weights w_i)

and take the fit at the query, f = f_q.  Here f_i are the candidate row's
search features (the database row of a path's newest node), f_q the query's;
y_i the candidate's local rotations as tangent vectors around the kernel
blend (``log(blend^-1 q_ij)`` per joint, 3 J values).  With centred data
(x_i = f_i - f_q, means x_bar = sum w_i x_i, y_bar likewise) the fit at the
query is ``y_bar - x_bar B``, i.e. the weighted mean moved by the correction
``-x_bar B``; the output is the blend turned by ``exp(-s x_bar B)`` per joint
(``s`` = ``lr_shrink``).  With ``lr_lam`` -> infinity B = 0 and the output
is the kernel blend exactly.

Options (the harness's ``--variant learned`` options, plus):

* ``scorer="locreg"``;
* ``lr_lam``: ridge, relative to the mean eigenvalue of the weighted feature
  covariance (dimensionless: 1 is strong, 0.01 weak);
* ``lr_pcs``: 0 = every selected feature column, n > 0 = the n principal
  directions of the weighted, centred candidate features;
* ``lr_feats``: comma-separated blocks of the search features to regress on:
  ``raw`` (the newest frame's readings), ``lp1`` / ``lp2`` (the two low-pass
  blocks), ``ori`` (orientation block) or ``all``;
* ``lr_parts``: ``off`` (one regression of the whole pose on the selected
  features), ``limbs`` (each limb's joints from its own sensor's columns, the
  trunk from all), ``limbs_only`` (the same, the trunk not corrected);
* ``lr_pool``: the candidates of the regression: ``blend`` (the blended paths'
  newest nodes, the blend's weights), an int N (the best N graph paths, the
  kernel of their cost; needs ``n_paths`` >= N) or ``hits`` (the k-NN hits,
  the kernel of their k-NN distance minus the nearest with width ``lr_hit_sigma``);
* ``lr_sigma``: the kernel width of the regression weights over the path pool
  (default ``sigma``; wider = more candidates in the fit);
* ``lr_shrink``: the factor s on the correction;
* ``lr_out``: ``corr`` (blend turned by the correction; exact blend at B = 0)
  or ``a`` (the intercept: the weighted tangent mean plus the correction);
* ``lr_max``: clamp of the correction's angle per joint, rad (0: none);
* ``lr_smooth``: gain of a causal exponential low-pass of the correction
  (tangent vectors) over the frames, before it turns the blend (1: none);
* ``lr_base``: ``kernel`` (the blend) or ``parts`` (section (i)'s part blend,
  ``part_mix`` / ``part_sigma`` / ``part_blocks``; each part's correction
  from its own weights' feature mean);
* ``ori_noise`` / ``ori_noise_seed``: the test takes' orientations corrupted
  by a fused IMU's errors (see :meth:`LocReg.search`; any scorer).

Session 7 (docs/accuracy.md (n)):

* ``lr_lags``: how many of each path's newest nodes enter its regressors (1:
  the newest only); node l back is compared with the query's features l
  frames back (a path shorter than that: its oldest node and time);
* ``lr_lagmode``: ``stack`` (the older nodes' differences as more columns) or
  ``mean`` (the lagged blocks' differences averaged over the lags: a
  low-pass of the difference along the path);
* ``lr_lag_blocks``: the blocks that get lags (default: every ``lr_feats``
  block); the others stay the newest node's;
* ``lr_irls``: c > 0 refits ``lr_irls_n`` times on the pool reweighted by the
  Cauchy weight 1 / (1 + (r_i / (c median r))^2) of each candidate's residual
  r_i of the fit (a two-pass robust fit);
* ``lr_ypcs``: k > 0 keeps only the correction's part in the k principal
  directions of the weighted candidates' tangent poses;
* ``lr_neff``: c > 0 multiplies the ridge by 1 + c D / n_eff, n_eff =
  (sum w)^2 / sum w^2 the effective number of candidates, D the regressors;
* ``lr_min_neff``: k > 0 scales the correction by min(1, n_eff / (k D))
  (back to the blend when too few candidates carry the fit);
* ``lr_maha``: m > 0 scales the correction by min(1, m / d), d the query's
  Mahalanobis distance from the pool's weighted feature mean under the
  ridged covariance (the fit extrapolates beyond m standard deviations).
"""

from __future__ import annotations

import numpy as np
from scorer import PART_SENSORS, Learned
from variants import _blend_quaternions

from sparsemocap.rotations import quat_multiply as quat_mul  # Hamilton product, x-first, broadcasting

BLOCKS = ("raw", "lp1", "lp2", "ori")


def quat_conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vectors [..., 3] of x-first unit quaternions (shortest arc)."""
    q = np.where(q[..., 3:4] < 0, -q, q)
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1)
    ang = 2.0 * np.arctan2(s, q[..., 3])
    scale = np.where(s > 1e-12, ang / np.maximum(s, 1e-300), 2.0)
    return v * scale[..., None]


def quat_exp(r: np.ndarray) -> np.ndarray:
    """x-first unit quaternions of rotation vectors [..., 3]."""
    ang = np.linalg.norm(r, axis=-1)
    half = 0.5 * ang
    k = np.where(ang > 1e-12, np.sin(half) / np.maximum(ang, 1e-300), 0.5)
    return np.concatenate([r * k[..., None], np.cos(half)[..., None]], axis=-1)


def ridge_correction(
    x: np.ndarray,
    y: np.ndarray,
    w: np.ndarray,
    lam: float,
    pcs: int = 0,
    x_at: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted local-linear ridge fit y_i ~ a + B x_i over candidates.

    x [P, D] (features relative to the query, so the query is x = 0), y [P, M],
    w [P] (summing to 1). Returns (B [D, M], correction [M]): the change of the
    fit from ``x_at`` (default the weighted mean of x) to the query, ``-x_at B``.
    ``lam`` is relative to the mean eigenvalue of the weighted covariance;
    ``pcs`` > 0 restricts B to that many principal directions of it."""
    w = w / w.sum()
    xm = w @ x
    ym = w @ y
    xc = x - xm
    yc = y - ym
    xw = xc * w[:, None]
    cov = xc.T @ xw  # [D, D]
    xy = xw.T @ yc  # [D, M]
    d = cov.shape[0]
    if pcs and pcs < d:
        evals, evecs = np.linalg.eigh(cov)
        v = evecs[:, ::-1][:, :pcs]
        ev = np.maximum(evals[::-1][:pcs], 0.0)
        reg = lam * ev.mean() + 1e-12
        bz = (v.T @ xy) / (ev + reg)[:, None]
        b = v @ bz
    else:
        reg = lam * max(np.trace(cov) / d, 0.0) + 1e-12
        b = np.linalg.solve(cov + reg * np.eye(d), xy)
    at = xm if x_at is None else x_at
    return b, -(at @ b)


def robust_correction(
    x: np.ndarray,
    y: np.ndarray,
    w: np.ndarray,
    lam: float,
    x_at: np.ndarray,
    neff_c: float = 0.0,
    irls_c: float = 0.0,
    irls_n: int = 1,
    ypcs: int = 0,
    min_neff: float = 0.0,
    maha: float = 0.0,
) -> tuple[np.ndarray, dict[str, float]]:
    """:func:`ridge_correction` (all columns) with the session-7 options (see the
    module: ``lr_neff``, ``lr_irls``, ``lr_ypcs``, ``lr_min_neff``, ``lr_maha``).
    Returns the correction [M] and the fit's diagnostics (n_eff, the shrink
    factor, the Mahalanobis length of the move from ``x_at`` to the query)."""
    w = w / w.sum()
    d = x.shape[1]
    passes = 1 + (max(irls_n, 0) if irls_c > 0 else 0)
    for k in range(passes):
        xm = w @ x
        xc = x - xm
        yc = y - w @ y
        xw = xc * w[:, None]
        cov = xc.T @ xw
        xy = xw.T @ yc
        neff = 1.0 / float(np.sum(w * w))
        reg = lam * max(np.trace(cov) / d, 0.0) * (1.0 + neff_c * d / neff) + 1e-12
        a = cov + reg * np.eye(d)
        b = np.linalg.solve(a, xy)
        if k + 1 < passes:  # Cauchy reweighting by the residuals of this fit
            r = np.sqrt(np.sum((yc - xc @ b) ** 2, axis=1))
            scale = irls_c * np.sqrt(np.sum(w * r * r)) + 1e-12
            w = w / (1.0 + (r / scale) ** 2)
            w = w / w.sum()
    corr = -(x_at @ b)
    factor = 1.0
    if min_neff > 0:
        factor *= min(1.0, neff / (min_neff * d))
    dist = float(np.sqrt(max(x_at @ np.linalg.solve(a, x_at), 0.0)))
    if maha > 0 and dist > maha:
        factor *= maha / dist
    if ypcs > 0 and ypcs < y.shape[1]:
        evecs = np.linalg.eigh(yc.T @ (yc * w[:, None]))[1][:, ::-1][:, :ypcs]
        corr = evecs @ (evecs.T @ corr)
    return factor * corr, {"neff": neff, "factor": factor, "maha": dist}


class LocReg(Learned):
    """Learned's select loop with the kernel blend corrected by a local linear fit."""

    def __init__(
        self,
        lr_lam=1.0,
        lr_pcs=0,
        lr_feats="all",
        lr_parts="off",
        lr_pool="blend",
        lr_sigma=None,
        lr_hit_sigma=3.0,
        lr_shrink=1.0,
        lr_out="corr",
        lr_max=0.0,
        lr_smooth=1.0,
        ori_noise=None,
        ori_noise_seed=0,
        lr_base="kernel",
        lr_lags=1,
        lr_lagmode="stack",
        lr_lag_blocks=None,
        lr_irls=0.0,
        lr_irls_n=1,
        lr_ypcs=0,
        lr_neff=0.0,
        lr_min_neff=0.0,
        lr_maha=0.0,
        **options,
    ):
        options.setdefault("scorer", "locreg")
        super().__init__(**options)
        self.lr_lam, self.lr_pcs = float(lr_lam), int(lr_pcs)
        feats = lr_feats if isinstance(lr_feats, list) else str(lr_feats).split(",")
        self.lr_feats = BLOCKS if feats == ["all"] else tuple(feats)
        if set(self.lr_feats) - set(BLOCKS):
            raise ValueError(f"lr_feats: blocks of {BLOCKS} or 'all', got {lr_feats!r}")
        if lr_parts not in ("off", "limbs", "limbs_only"):
            raise ValueError(f"lr_parts must be off, limbs or limbs_only, got {lr_parts!r}")
        self.lr_parts = lr_parts
        self.lr_pool = lr_pool
        if not (lr_pool in ("blend", "hits") or isinstance(lr_pool, int)):
            raise ValueError(f"lr_pool must be 'blend', 'hits' or an int, got {lr_pool!r}")
        if isinstance(lr_pool, int) and lr_pool > self.n_paths:
            raise ValueError(f"lr_pool {lr_pool} exceeds n_paths {self.n_paths}")
        self.lr_sigma = float(self.o["sigma"] if lr_sigma is None else lr_sigma)
        self.lr_hit_sigma = float(lr_hit_sigma)
        self.lr_shrink = float(lr_shrink)
        if lr_out not in ("corr", "a"):
            raise ValueError(f"lr_out must be corr or a, got {lr_out!r}")
        self.lr_out = lr_out
        self.lr_max = float(lr_max)
        self.lr_smooth = float(lr_smooth)
        self.delta_state: np.ndarray | None = None
        self.ori_noise, self.ori_noise_seed = ori_noise, int(ori_noise_seed)
        self._noisy: dict = {}
        if lr_base not in ("kernel", "parts") or (lr_base == "parts" and lr_parts != "off"):
            raise ValueError(f"lr_base must be kernel or parts (parts with lr_parts off), got {lr_base!r}")
        self.lr_base = lr_base
        self.corr_norm: list[float] = []
        self.lr_lags = int(lr_lags)
        if self.lr_lags < 1:
            raise ValueError(f"lr_lags must be >= 1, got {lr_lags!r}")
        if lr_lagmode not in ("stack", "mean"):
            raise ValueError(f"lr_lagmode must be stack or mean, got {lr_lagmode!r}")
        self.lr_lagmode = lr_lagmode
        if lr_lag_blocks is None:
            self.lr_lag_blocks = self.lr_feats
        else:
            lb = lr_lag_blocks if isinstance(lr_lag_blocks, list) else str(lr_lag_blocks).split(",")
            self.lr_lag_blocks = BLOCKS if lb == ["all"] else tuple(lb)
        if set(self.lr_lag_blocks) - set(self.lr_feats):
            raise ValueError(f"lr_lag_blocks {lr_lag_blocks!r} must be among lr_feats {self.lr_feats}")
        if self.lr_lags > 1 and (lr_pool == "hits" or lr_parts != "off" or lr_base != "kernel"):
            raise ValueError("lr_lags > 1 needs a path pool, lr_parts off and lr_base kernel")
        self.lr_irls, self.lr_irls_n = float(lr_irls), int(lr_irls_n)
        self.lr_ypcs = int(lr_ypcs)
        self.lr_neff, self.lr_min_neff, self.lr_maha = float(lr_neff), float(lr_min_neff), float(lr_maha)
        robust = (
            self.lr_irls > 0
            or self.lr_ypcs > 0
            or self.lr_neff > 0
            or self.lr_min_neff > 0
            or self.lr_maha > 0
        )
        if robust and (lr_parts != "off" or lr_base != "kernel" or lr_out != "corr" or self.lr_pcs):
            raise ValueError(
                "lr_irls / lr_ypcs / lr_neff / lr_min_neff / lr_maha need lr_parts off, "
                "lr_base kernel, lr_out corr and lr_pcs 0"
            )
        if robust and lr_pool == "hits":
            raise ValueError("the robust options need a path pool (lr_pool blend or an int)")
        self.robust = robust
        self.stats: dict[str, list[float]] = {}

    # -- columns ---------------------------------------------------------------------
    def block_columns(self, n_cols: int) -> dict[str, np.ndarray]:
        """Column indices of each feature block present in the search features."""
        s = len(self.sensors)
        names = ["raw"] if self.o["feat"] in ("raw", "raw+lp") else []
        if self.o["feat"] in ("lp", "raw+lp"):
            names.append("lp1")
        if self.o["lp2_weight"] > 0:
            names.append("lp2")
        out, c = {}, 0
        for b in names:
            out[b] = np.arange(c, c + 3 * s)
            c += 3 * s
        if self.o["ori_weight"] > 0:
            out["ori"] = np.arange(c, c + 9 * s)
            c += 9 * s
            if self.o["ori_lp_weight"] > 0:
                out["ori"] = np.arange(out["ori"][0], c + 9 * s)
                c += 9 * s
        if c != n_cols:
            raise ValueError(f"feature layout {names} gives {c} columns, the features have {n_cols}")
        return out

    def prepare_fold(self, fold) -> None:
        super().prepare_fold(fold)
        self.setup_columns(self.feats.shape[1])

    def setup_columns(self, n_cols: int) -> None:
        blocks = self.block_columns(n_cols)
        cols = np.concatenate([blocks[b] for b in self.lr_feats if b in blocks])
        if cols.size == 0:
            raise ValueError(f"none of the blocks {self.lr_feats} is in the features ({sorted(blocks)})")
        self.lr_cols = np.sort(cols)
        lag = [blocks[b] for b in self.lr_lag_blocks if b in blocks]
        self.lag_cols = np.sort(np.concatenate(lag)) if lag else np.zeros(0, dtype=np.int64)
        # positions of the lagged columns within lr_cols
        self.lag_pos = np.flatnonzero(np.isin(self.lr_cols, self.lag_cols))
        # sensor of each column (blocks of 3 per sensor; orientation 9 per sensor)
        s = len(self.sensors)
        sensor_of = np.empty(n_cols, dtype=np.int64)
        for b, c in blocks.items():
            per = 9 if b == "ori" else 3
            sensor_of[c] = (np.arange(c.size) // per) % s
        self.lr_sensor_cols = {
            part: np.array(
                [c for c in self.lr_cols if sensor_of[c] in [self.sensors.index(x) for x in names]],
                dtype=np.int64,
            )
            for part, names in PART_SENSORS["limbs"].items()
        }

    # -- the correction ----------------------------------------------------------------
    def correct(self, pose: np.ndarray, q_t: np.ndarray, frames, w, pool, wp, part_w=None) -> np.ndarray:
        """The blended pose ``pose`` [J, 4] (from ``frames`` with weights ``w``)
        corrected by the local linear fit over ``pool`` (weights ``wp``).
        ``part_w`` (part -> weights over ``frames``): the pose is a part blend,
        each part's correction starts from its own weights' feature mean."""
        x_all = self.feats[pool].astype(np.float64) - q_t  # [P, D]
        xf = self.feats[frames].astype(np.float64) - q_t
        x_at = (w / w.sum()) @ xf
        rel = quat_mul(quat_conj(pose)[None], self.rot[pool])  # [P, J, 4]
        y = quat_log(rel)  # [P, J, 3]
        j_n = pose.shape[0]
        delta = np.zeros((j_n, 3))
        groups = (
            [(np.arange(j_n), self.lr_cols)]
            if self.lr_parts == "off"
            else [(self.rot_parts[p], c) for p, c in self.lr_sensor_cols.items()]
            + ([] if self.lr_parts == "limbs_only" else [(self.rot_parts["trunk"], self.lr_cols)])
        )
        for joints, cols in groups:
            if cols.size == 0 or joints.size == 0:
                continue
            yy = y[:, joints].reshape(len(pool), -1)
            b, c = ridge_correction(x_all[:, cols], yy, wp, self.lr_lam, self.lr_pcs, x_at[cols])
            d = self.lr_shrink * c.reshape(-1, 3)
            if part_w is not None:  # lr_parts "off" (checked): joints are all nodes
                for part, pj in self.rot_parts.items():
                    at = (part_w[part] / part_w[part].sum()) @ xf[:, cols]
                    jc = (3 * pj[:, None] + np.arange(3)[None, :]).ravel()
                    d[pj] = -self.lr_shrink * (at @ b[:, jc]).reshape(-1, 3)
            if self.lr_out == "a":  # the intercept: the weighted tangent mean plus the correction
                d = d + np.einsum("p,pjc->jc", wp / wp.sum(), y[:, joints])
            delta[joints] = d
        if self.lr_max > 0:
            ang = np.linalg.norm(delta, axis=1, keepdims=True)
            delta = delta * np.minimum(1.0, self.lr_max / np.maximum(ang, 1e-12))
        if self.lr_smooth < 1.0:  # causal low-pass of the correction itself
            if self.delta_state is not None:
                delta = self.delta_state + self.lr_smooth * (delta - self.delta_state)
            self.delta_state = delta
        self.corr_norm.append(float(np.sqrt(np.mean(np.sum(delta**2, axis=1)))))
        return quat_mul(pose, quat_exp(delta))

    def design(self, paths, q: np.ndarray, t: int) -> np.ndarray:
        """Each path's regressors [P, D]: the newest node's ``lr_cols`` relative to
        the query; with ``lr_lags`` > 1 the lagged blocks of the older nodes
        (node l back against the query l frames back) stacked or averaged."""
        newest = np.array([p.nodes[-1] for p in paths], dtype=np.int64)
        x = self.feats[newest][:, self.lr_cols].astype(np.float64) - q[t][self.lr_cols]
        if self.lr_lags == 1 or self.lag_cols.size == 0:
            return x
        lens = np.array([p.length for p in paths], dtype=np.int64)
        lagged = []
        for lag in range(1, self.lr_lags):
            back = np.minimum(lag, lens - 1)
            rows = np.array([p.nodes[-1 - b] for p, b in zip(paths, back)], dtype=np.int64)
            lagged.append(
                self.feats[rows][:, self.lag_cols].astype(np.float64) - q[t - back][:, self.lag_cols]
            )
        if self.lr_lagmode == "stack":
            return np.concatenate([x, *lagged], axis=1)
        x = x.copy()
        x[:, self.lag_pos] = (x[:, self.lag_pos] + sum(lagged)) / self.lr_lags
        return x

    def correct_paths(self, pose, q, t, paths, w, pool_paths, wp) -> np.ndarray:
        """:meth:`correct` over graph paths (``lr_lags``, the robust options)."""
        n = max(len(paths), len(pool_paths))
        both = paths if len(paths) >= len(pool_paths) else pool_paths
        x = self.design(both[:n], q, t)
        x_at = (w / w.sum()) @ x[: len(paths)]
        pool = np.array([p.nodes[-1] for p in pool_paths], dtype=np.int64)
        y = quat_log(quat_mul(quat_conj(pose)[None], self.rot[pool])).reshape(len(pool), -1)
        corr, st = robust_correction(
            x[: len(pool_paths)], y, wp, self.lr_lam, x_at, self.lr_neff, self.lr_irls, self.lr_irls_n,
            self.lr_ypcs, self.lr_min_neff, self.lr_maha,
        )  # fmt: skip
        for key, value in st.items():
            self.stats.setdefault(key, []).append(value)
        delta = self.lr_shrink * corr.reshape(-1, 3)
        if self.lr_max > 0:
            ang = np.linalg.norm(delta, axis=1, keepdims=True)
            delta = delta * np.minimum(1.0, self.lr_max / np.maximum(ang, 1e-12))
        if self.lr_smooth < 1.0:
            if self.delta_state is not None:
                delta = self.delta_state + self.lr_smooth * (delta - self.delta_state)
            self.delta_state = delta
        self.corr_norm.append(float(np.sqrt(np.mean(np.sum(delta**2, axis=1)))))
        return quat_mul(pose, quat_exp(delta))

    def pool_paths(self, all_paths, paths, w):
        """The path pool and its weights (``lr_pool`` blend or an int)."""
        pp = all_paths[: self.lr_pool] if isinstance(self.lr_pool, int) else paths
        if self.lr_pool == "blend" and self.lr_sigma == float(self.o["sigma"]):
            return pp, w
        c = np.array([p.cost for p in pp])
        wp = np.exp(-((c - c.min()) ** 2) / self.lr_sigma**2)
        return pp, wp / wp.sum()

    def pool_of(self, all_paths, frames, w, idx_t, dist_t):
        """The regression's candidates and weights (see the module's lr_pool)."""
        if self.lr_pool == "hits":
            d = np.asarray(dist_t, dtype=np.float64)
            wp = np.exp(-((d - d.min()) ** 2) / self.lr_hit_sigma**2)
            return np.asarray(idx_t, dtype=np.int64), wp / wp.sum()
        paths = all_paths[: self.lr_pool] if isinstance(self.lr_pool, int) else all_paths[: len(frames)]
        pool = np.array([p.nodes[-1] for p in paths], dtype=np.int64)
        c = np.array([p.cost for p in paths])
        if self.lr_pool == "blend" and self.lr_sigma == float(self.o["sigma"]):
            return pool, w
        wp = np.exp(-((c - c.min()) ** 2) / self.lr_sigma**2)
        return pool, wp / wp.sum()

    # -- orientation errors of a fused IMU (docs/accuracy.md (g) continued) -------------
    def search(self, fold, take, rows):
        """Olng's search; with ``ori_noise`` (a preset of ``sparsemocap.sensors.noise``,
        e.g. ``bno085``) the take's orientations get that model's fusion errors
        (heading offset, drift, walk, tilt noise; per take its own seed from
        ``ori_noise_seed`` and the take's name), only its orientation terms."""
        if not self.ori_noise or self.o["ori_weight"] <= 0:
            return super().search(fold, take, rows)
        import zlib

        from sparsemocap.sensors.noise import _corrupt_orientations, get_preset

        if take.orientations is None:
            from harness import attach_orientations

            attach_orientations(fold)
        key = (take.name, self.ori_noise, self.ori_noise_seed)
        if key not in self._noisy:
            rng = np.random.default_rng([self.ori_noise_seed, zlib.crc32(take.name.encode())])
            model = get_preset(self.ori_noise)
            self._noisy[key] = _corrupt_orientations(take.orientations, model, fold.db.fps, rng)
        clean = take.orientations
        take.orientations = self._noisy[key]
        try:
            return super().search(fold, take, rows)
        finally:
            take.orientations = clean

    # -- the loop ----------------------------------------------------------------------
    def loop(self, q, raw, idx, dist, truth_pos=None):
        if self.scorer != "locreg":
            return super().loop(q, raw, idx, dist, truth_pos)
        self.graph.reset()
        self.delta_state = None
        filt = self.make_filter()
        t_n = q.shape[0]
        out = np.empty((t_n,) + self.rot.shape[1:])
        self.blend_rot = np.empty_like(out)  # the kernel blend, before the output filter
        self.corr_rot = np.empty_like(out)  # the corrected blend, before the output filter
        sig2 = float(self.o["sigma"]) ** 2
        for t in range(t_n):
            all_paths = self.graph.push(idx[t], dist[t], raw[t].astype(np.float32))
            paths = all_paths[: self.o["blend"]]
            frames = np.array([p.nodes[-1] for p in paths], dtype=np.int64)
            costs = np.array([p.cost for p in paths])
            w = np.exp(-((costs - costs.min()) ** 2) / sig2)
            w = w / w.sum()
            part_w = None
            if self.lr_base == "parts":  # section (i)'s part blend as the base
                pc = self._part_costs(q, t, paths, costs)
                pose = self._part_pose(frames, costs, frames, pc)
                part_w = {
                    p: w
                    if p == "trunk"
                    else np.exp(-((pc[p] - pc[p].min()) ** 2) / float(self.part_sigma) ** 2)
                    for p in self.rot_parts
                }
            else:
                pose = _blend_quaternions(self.rot[frames], w)
            self.blend_rot[t] = pose
            if len(frames) > 1 and (self.lr_lags > 1 or self.robust):
                pp, wp = self.pool_paths(all_paths, paths, w)
                pose = self.correct_paths(pose, q, t, paths, w, pp, wp)
            elif len(frames) > 1:
                pool, wp = self.pool_of(all_paths, frames, w, idx[t], dist[t])
                pose = self.correct(pose, q[t], frames, w, pool, wp, part_w)
            self.corr_rot[t] = pose
            out[t] = filt(pose) if filt is not None else pose
        return out, []

    def run_take(self, fold, take, rows) -> dict:
        self.corr_norm = []
        self.stats = {}
        res = super().run_take(fold, take, rows)
        if self.scorer == "locreg":
            for key, values in self.stats.items():  # the robust fit's diagnostics, mean over frames
                res.setdefault("extra", {})[f"lr_{key}"] = float(np.mean(values))
            from sparsemocap.evaluation.metrics import evaluate_take

            res.setdefault("extra", {}).update(
                {
                    # RMS over joints of the correction's angle, degrees (mean over frames)
                    "corr_deg": float(np.degrees(np.mean(self.corr_norm))) if self.corr_norm else 0.0,
                    # the kernel blend (no correction) and the corrected pose, both before the filter
                    "blend_unfiltered_cm": float(
                        evaluate_take(take.truth, self.blend_rot).per_frame_rms_cm.mean()
                    ),
                    "corr_unfiltered_cm": float(
                        evaluate_take(take.truth, self.corr_rot).per_frame_rms_cm.mean()
                    ),
                }
            )
        return res


def _metric_variant():
    """LocReg over the search features of section (j)'s learned metric
    (``metric.LearnedMetric``: the database rows and the queries scaled per
    column; the regression then runs in the scaled features)."""
    from metric import LearnedMetric

    class LocRegMetric(LearnedMetric, LocReg):
        pass

    return LocRegMetric
