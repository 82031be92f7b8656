"""A separate k-NN search per limb (issue 10, docs/accuracy.md (q)).

The whole-body method (``locreg.LocReg``: the Reconstructor's select loop,
with its local linear correction when the options ask for it) gives, per
frame, a pose before the output filter.  Then, per limb (each arm, each
leg: ``scorer.rotation_parts``), the database is searched again with
features dominated by that limb's own sensor -- its columns of the
whole-body search features (the readings and their two low-passes, the
orientation block in the body heading frame), the other sensors' columns
at a small weight ``limb_ctx`` (0: left out) -- and the limb's rotations
are blended over that search's hits.  The limbs are put on the trunk and
root of the whole-body pose, and the output filter runs over the result.
A per-limb search can find a limb that matches its sensor in a row whose
other limbs do not: combinations the database does not hold as whole
poses.  Causal, per frame (the searches are of the current frame's
features; the per-limb graph is the same lazy graph as the body's).

Options (beyond ``LocReg``'s; the body pose is LocReg's, e.g. the W4 + O
settings of (l) / (n) with orientation, ``scorer=kernel`` without):

* ``limb_k``: hits of each limb's search;
* ``limb_ctx``: weight (a factor on the columns) of the other sensors;
* ``limb_acc`` / ``limb_ori``: factors on the own sensor's acceleration
  columns (readings and low-passes, the sensor weight of the body search
  divided out, so arms and legs share a scale) and orientation columns;
* ``limb_sigma``: width of the kernel exp(-(d - d_min)^2 / sigma^2) over the
  hits' distances (``limb_window`` 0) or the limb paths' costs;
* ``limb_window``: 0 = one frame (the hits' own distances); w > 0 = a
  neighbourhood graph per limb (window w, the body's ``max_step``, no
  reconstruction edges), the newest nodes of its best ``limb_paths`` paths
  blended by the kernel of their mean cost;
* ``limb_anchor``: ``local`` (every local rotation of the limb from its
  candidates) or ``heading`` (the humerus' / femur's orientation in the
  heading frame from the candidates, turned onto the body pose's
  clavicle / hip joint; the joints below local; the clavicle and hip joint
  the body's);
* ``limb_mix``: the share of the per-limb estimate (slerp per joint from the
  body's limb, 1: the per-limb estimate);
* ``limb_lr``: > 0 a local linear correction of each limb's estimate over
  its candidates (``locreg.robust_correction``, ridge ``limb_lr``, the
  extrapolation limit ``limb_lr_maha``) on the own sensor's columns
  (``limb_lr_blocks`` ``ori`` or ``own``);
* ``limb_set``: which limbs are replaced: ``all``, ``arms`` or ``legs``;
* ``track_limbs``: report the per-limb oracles (``limb_*`` keys, means over
  the four limbs, cm; see :meth:`Limbs.limb_oracles`), over every
  ``track_every``-th frame of each take.
"""

from __future__ import annotations

import math

import numpy as np
from locreg import LocReg, quat_conj, quat_exp, quat_log, quat_mul, robust_correction
from scorer import PARTS, evaluated_parts

from sparsemocap import _core

LIMBS = PARTS[:-1]  # larm, rarm, lleg, rleg
LIMB_SENSOR = {"larm": "lwrist", "rarm": "rwrist", "lleg": "lankle", "rleg": "rankle"}
ANCHOR = {"larm": "lhumerus", "rarm": "rhumerus", "lleg": "lfemur", "rleg": "rfemur"}
LIMB_SETS = {"all": LIMBS, "arms": ("larm", "rarm"), "legs": ("lleg", "rleg")}


def blend_frames(quats: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted chordal mean per frame and joint of [T, P, J, 4] with weights
    [T, P] (rows summing to 1), signs aligned to each frame's first candidate
    (``variants._blend_quaternions`` for many frames at once)."""
    ref = quats[:, :1]
    signs = np.where(np.sum(quats * ref, axis=-1) < 0, -1.0, 1.0)  # [T, P, J]
    mean = np.einsum("tp,tpj,tpjk->tjk", w, signs, quats)
    return mean / np.linalg.norm(mean, axis=-1, keepdims=True)


def slerp_towards(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    """Per joint the rotation ``s`` of the way from ``a`` to ``b`` (x-first)."""
    if s >= 1.0:
        return b
    if s <= 0.0:
        return a
    return quat_mul(a, quat_exp(s * quat_log(quat_mul(quat_conj(a), b))))


def global_orientations(rot: np.ndarray, parents) -> np.ndarray:
    """[N, J, 4] local rotations (root in the heading frame) -> the nodes'
    orientations in that frame (the product of the chain's local rotations)."""
    g = np.empty_like(rot)
    for j, p in enumerate(parents):
        g[:, j] = rot[:, j] if p < 0 else quat_mul(g[:, p], rot[:, j])
    return g


class Limbs(LocReg):
    """LocReg's body pose with each limb from its own k-NN search."""

    def __init__(
        self,
        limb_k=256,
        limb_ctx=0.0,
        limb_acc=1.0,
        limb_ori=1.0,
        limb_sigma=3.0,
        limb_window=0,
        limb_paths=64,
        limb_anchor="local",
        limb_mix=1.0,
        limb_lr=0.0,
        limb_lr_maha=3.0,
        limb_lr_blocks="ori",
        limb_set="all",
        track_limbs=False,
        track_every=1,
        **options,
    ):
        super().__init__(**options)
        self.limb_k, self.limb_ctx = int(limb_k), float(limb_ctx)
        self.limb_acc, self.limb_ori = float(limb_acc), float(limb_ori)
        self.limb_sigma = float(limb_sigma)
        self.limb_window, self.limb_paths = int(limb_window), int(limb_paths)
        if limb_anchor not in ("local", "heading"):
            raise ValueError(f"limb_anchor must be local or heading, got {limb_anchor!r}")
        self.limb_anchor = limb_anchor
        self.limb_mix = float(limb_mix)
        self.limb_lr, self.limb_lr_maha = float(limb_lr), float(limb_lr_maha)
        if limb_lr_blocks not in ("ori", "own"):
            raise ValueError(f"limb_lr_blocks must be ori or own, got {limb_lr_blocks!r}")
        self.limb_lr_blocks = limb_lr_blocks
        if limb_set not in LIMB_SETS:
            raise ValueError(f"limb_set must be one of {sorted(LIMB_SETS)}, got {limb_set!r}")
        self.limb_set = LIMB_SETS[limb_set]
        self.track_limbs = bool(track_limbs)
        self.track_every = int(track_every)
        if self.limb_k < 2 or self.limb_sigma <= 0:
            raise ValueError("limb_k must be >= 2 and limb_sigma > 0")
        self._no_filter = False

    # -- per fold ---------------------------------------------------------------------
    def prepare_fold(self, fold) -> None:
        super().prepare_fold(fold)
        n_cols = self.feats.shape[1]
        blocks = self.block_columns(n_cols)
        sensor_of = np.empty(n_cols, dtype=np.int64)
        is_ori = np.zeros(n_cols, dtype=bool)
        for b, c in blocks.items():
            sensor_of[c] = (np.arange(c.size) // (9 if b == "ori" else 3)) % len(self.sensors)
            is_ori[c] = b == "ori"
        sw = self._sensor_w()
        self.limb_cols, self.limb_scale, self.limb_lr_cols = {}, {}, {}
        for limb in LIMBS:
            s = self.sensors.index(LIMB_SENSOR[limb])
            own = sensor_of == s
            scale = np.where(is_ori, self.limb_ori, self.limb_acc / math.sqrt(sw[s]))
            scale = np.where(own, scale, self.limb_ctx * (is_ori + ~is_ori * 1.0))
            cols = np.flatnonzero(scale > 0)
            if cols.size == 0:
                raise ValueError(f"{limb}: no feature column has a weight")
            self.limb_cols[limb], self.limb_scale[limb] = cols, scale[cols]
            lr = own & (is_ori if self.limb_lr_blocks == "ori" else True)
            self.limb_lr_cols[limb] = np.flatnonzero(lr[cols])  # positions within the limb's columns
            if self.limb_lr > 0 and self.limb_lr_cols[limb].size == 0:
                raise ValueError(f"limb_lr_blocks {self.limb_lr_blocks}: {limb} has no such columns")
            key = ("limb_feats", self.feature_key(), limb, self.limb_ctx, self.limb_acc, self.limb_ori)
            if key not in fold.cache:
                fold.cache[key] = np.ascontiguousarray(
                    self.feats[:, cols] * self.limb_scale[limb], np.float32
                )
            tkey = ("limb_tree",) + key[1:]
            if tkey not in fold.cache:
                fold.cache[tkey] = _core.KdTree(fold.cache[key])
            setattr(self, f"_lf_{limb}", fold.cache[key])
            setattr(self, f"_lt_{limb}", fold.cache[tkey])
        sk = fold.db.skeleton
        self.parents = np.asarray(sk.parents)
        self.anchor = {limb: sk.index(ANCHOR[limb]) for limb in LIMBS}
        if self.limb_anchor == "heading":
            if "glob_hf" not in fold.cache:
                fold.cache["glob_hf"] = global_orientations(self.rot, self.parents)
            self.glob = fold.cache["glob_hf"]
        self.limb_graph = None
        if self.limb_window > 0:
            db = fold.db
            self.limb_graph = {
                limb: _core.NeighbourhoodGraph(
                    db.clip_index,
                    None,
                    None,
                    None,
                    None,
                    None,
                    db.fps,
                    [],
                    None,
                    window=self.limb_window,
                    min_path=None,
                    max_step=self.o["max_step"],
                    n_paths=self.limb_paths,
                    accel_edges=False,
                )
                for limb in LIMBS
            }

    # -- the per-limb searches -----------------------------------------------------------
    def limb_search(self, limb: str, q: np.ndarray, rows):
        """The limb's hits (indices, distances) [T, limb_k] for query features ``q``."""
        feats = getattr(self, f"_lf_{limb}")
        ql = np.ascontiguousarray(q[:, self.limb_cols[limb]] * self.limb_scale[limb], np.float32)
        if rows is None:
            return getattr(self, f"_lt_{limb}").query(ql, self.limb_k)
        idx, dist = _core.KdTree(np.ascontiguousarray(feats[rows])).query(ql, self.limb_k)
        return rows[idx], dist

    def limb_candidates(self, limb: str, q: np.ndarray, rows):
        """Per frame the limb's candidate rows [T, P] and blend weights [T, P]."""
        idx, dist = self.limb_search(limb, q, rows)
        idx, dist = np.asarray(idx, dtype=np.int64), np.asarray(dist, dtype=np.float64)
        if self.limb_graph is None:
            w = np.exp(-((dist - dist[:, :1]) ** 2) / self.limb_sigma**2)
            return idx, w / w.sum(axis=1, keepdims=True), idx
        g = self.limb_graph[limb]
        g.reset()
        t_n, p_n = idx.shape[0], self.limb_paths
        cand = np.empty((t_n, p_n), dtype=np.int64)
        w = np.zeros((t_n, p_n))
        for t in range(t_n):
            paths = g.push(idx[t], dist[t].astype(np.float32))[:p_n]
            fr = np.array([p.nodes[-1] for p in paths], dtype=np.int64)
            c = np.array([p.cost for p in paths])
            ww = np.exp(-((c - c.min()) ** 2) / self.limb_sigma**2)
            cand[t] = fr[0]
            cand[t, : len(fr)] = fr
            w[t, : len(fr)] = ww / ww.sum()
        return cand, w, idx

    def limb_rotations(self, limb: str, body: np.ndarray, cand: np.ndarray) -> np.ndarray:
        """The limb's joints of candidates ``cand`` [T, P] as local rotations on
        the body pose [T, J, 4]: [T, P, Jl, 4] (``limb_anchor``)."""
        joints = self.rot_parts[limb]
        r = self.rot[cand][:, :, joints]  # [T, P, Jl, 4]
        if self.limb_anchor == "local":
            return r
        a = self.anchor[limb]
        par = self.parents[a]
        g_par = global_orientations(body, self.parents)[:, par]  # [T, 4] the body's
        local = quat_mul(quat_conj(g_par)[:, None], self.glob[cand][:, :, a])  # [T, P, 4]
        pos = int(np.flatnonzero(joints == a)[0])
        r = r.copy()
        r[:, :, pos] = local
        above = [i for i, j in enumerate(joints) if self._is_above(j, a)]
        r[:, :, above] = body[:, None, joints[above]]
        return r

    def _is_above(self, j: int, a: int) -> bool:
        """Whether node ``j`` is a strict ancestor of node ``a``."""
        p = self.parents[a]
        while p >= 0:
            if p == j:
                return True
            p = self.parents[p]
        return False

    def limb_correction(self, limb, est, r, w, cand, q, t_rows=None):
        """``est`` [T, Jl, 4] turned by the local linear fit of the candidates'
        rotations ``r`` [T, P, Jl, 4] (weights ``w``) on the limb's own columns."""
        cols = self.limb_cols[limb][self.limb_lr_cols[limb]]
        scale = self.limb_scale[limb][self.limb_lr_cols[limb]]
        out = est.copy()
        fac = []
        for t in range(est.shape[0]):
            keep = w[t] > 1e-12
            if keep.sum() < 3:
                continue
            x = (self.feats[cand[t, keep]][:, cols] - q[t, cols]) * scale
            y = quat_log(quat_mul(quat_conj(est[t])[None], r[t, keep])).reshape(int(keep.sum()), -1)
            ww = w[t, keep] / w[t, keep].sum()
            corr, st = robust_correction(x, y, ww, self.limb_lr, ww @ x, maha=self.limb_lr_maha)
            fac.append(st["factor"])
            out[t] = quat_mul(est[t], quat_exp(corr.reshape(-1, 3)))
        self.stats.setdefault("limb_lr_factor", []).extend(fac)
        return out

    # -- the loop ----------------------------------------------------------------------
    def make_filter(self):
        return None if self._no_filter else super().make_filter()

    def run_take(self, fold, take, rows) -> dict:
        self._rows = rows
        res = super().run_take(fold, take, rows)
        res.setdefault("extra", {}).update(self.run_take_extra(fold, take))
        if self.track_limbs:
            res["extra"].update(self.limb_oracles(fold, take, res["hits"]))
        return res

    def loop(self, q, raw, idx, dist, truth_pos=None):
        self._no_filter = True  # the body pose before the output filter
        try:
            body, recs = super().loop(q, raw, idx, dist, truth_pos)
        finally:
            self._no_filter = False
        if truth_pos is not None:
            return body, recs
        self.body_rot = body
        pose = body.copy()
        self.limb_hits, self.limb_est = {}, {}
        for limb in LIMBS:
            cand, w, hits = self.limb_candidates(limb, q, self._rows)
            r = self.limb_rotations(limb, body, cand)
            est = blend_frames(r, w)
            if self.limb_lr > 0:
                est = self.limb_correction(limb, est, r, w, cand, q)
            self.limb_hits[limb], self.limb_est[limb] = hits, est
            if limb in self.limb_set:
                joints = self.rot_parts[limb]
                pose[:, joints] = slerp_towards(body[:, joints], est, self.limb_mix)
        self.pre_rot = pose
        filt = self.make_filter()
        out = np.stack([filt(p) for p in pose]) if filt is not None else pose
        return out, recs

    def run_take_extra(self, fold, take) -> dict[str, float]:
        from sparsemocap.evaluation.metrics import evaluate_take

        return {
            "body_unfiltered_cm": float(evaluate_take(take.truth, self.body_rot).per_frame_rms_cm.mean()),
            "limbs_unfiltered_cm": float(evaluate_take(take.truth, self.pre_rot).per_frame_rms_cm.mean()),
        }

    # -- oracles -----------------------------------------------------------------------
    def limb_oracles(self, fold, take, body_hits: np.ndarray) -> dict[str, float]:
        """Per limb and frame (means over the four limbs and the frames, cm; a
        limb's error: the RMS over its evaluated points in the metric's frame):

        * ``limb_own_best_cm``: the closest of the limb's own hits, each with its
          own whole pose's points (as section (i)'s ``limb_best_cm``);
        * ``limb_body_best_cm``: the same over the first ``limb_k`` hits of the
          whole-body search;
        * ``limb_own_fk_cm`` / ``limb_body_fk_cm``: the same two sets with the
          limb put on the body pose's trunk (FK, ``limb_anchor``);
        * ``limb_est_cm``: the per-limb estimate on the body's trunk;
          ``limb_bodypose_cm``: the body pose's own limb (both before the filter).
        The best-of choices use the truth: oracles, never an output."""
        from sparsemocap.evaluation.metrics import heading_frame_positions

        poses = fold.poses_for(take)
        groups = evaluated_parts(take.truth.skeleton, poses.nodes)
        sk, nodes = take.truth.skeleton, poses.nodes
        keep = np.arange(0, take.n_frames, self.track_every)
        t_n = keep.size
        truth = take.truth_vectors.reshape(take.n_frames, -1, 3)[keep]
        body_rot = self.body_rot[keep]
        vec = poses.vectors.reshape(poses.vectors.shape[0], -1, 3)
        kk = self.limb_k
        out = {k: [] for k in ("own_best", "body_best", "own_fk", "body_fk", "est", "bodypose")}

        def rms(sq, n):
            return np.sqrt(sq / n) * 100.0

        body_pos = heading_frame_positions(sk, body_rot, nodes)
        for limb in LIMBS:
            cols = groups[limb]
            n = len(cols)
            joints = self.rot_parts[limb]
            sets = (("own", self.limb_hits[limb][keep]), ("body", np.asarray(body_hits)[keep, :kk]))
            for name, hits in sets:
                best = np.empty(t_n)
                fk = np.empty(t_n)
                for t0 in range(0, t_n, 16):
                    sl = slice(t0, min(t0 + 16, t_n))
                    h = np.asarray(hits[sl], dtype=np.int64)
                    d = vec[h][:, :, cols] - truth[sl, None][:, :, cols]
                    best[sl] = rms(np.sum(d * d, axis=(2, 3)).min(axis=1), n)
                    body = body_rot[sl]
                    r = self.limb_rotations(limb, body, h)  # [t, P, Jl, 4]
                    cand = np.repeat(body[:, None], h.shape[1], axis=1)
                    cand[:, :, joints] = r
                    pos = heading_frame_positions(sk, cand.reshape((-1,) + body.shape[1:]), nodes)
                    pos = pos.reshape(h.shape[0], h.shape[1], -1, 3)[:, :, cols]
                    fk[sl] = rms(np.sum((pos - truth[sl, None][:, :, cols]) ** 2, axis=(2, 3)).min(axis=1), n)
                out[f"{name}_best"].append(best.mean())
                out[f"{name}_fk"].append(fk.mean())
            est = body_rot.copy()
            est[:, joints] = self.limb_est[limb][keep]
            pe = heading_frame_positions(sk, est, nodes)[:, cols]
            out["est"].append(rms(np.sum((pe - truth[:, cols]) ** 2, axis=(1, 2)), n).mean())
            pb = body_pos[:, cols]
            out["bodypose"].append(rms(np.sum((pb - truth[:, cols]) ** 2, axis=(1, 2)), n).mean())
        return {f"limb_{k}_cm": float(np.mean(v)) for k, v in out.items()}
