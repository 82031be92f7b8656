"""A feature metric learned on the database itself (issue 10, section (j)).

The k-NN search compares feature rows (each sensor's 3-axis reading, its two
causal low-passes, with orientation each sensor's 9 rotation entries in the
body heading frame) with fixed, hand-set weights.  Here the weights of
groups of feature columns are learned **inside the database** the test take
is reconstructed against, never on a test take:

* data: the database's own rows as queries (every ``every``-th frame of the
  held-out part) against the rest: ``train="lopo"``: each performer of the
  database in turn against the other performers' rows; ``train="clip"``:
  each clip against every row but its own (the LOTO situation).  For a LOTO
  test take the database is used without the test performer's rows (as the
  learned scorer of section (h) does), so neither the take nor its performer
  trains the metric;
* objective: the expected joint-position error (cm, RMS over the joints of
  the rows' root-relative heading-frame positions) under soft neighbours,
  ``p_j ∝ exp(-(d_j - d_min) / T)`` over a pool of each query's ``pool``
  nearest rows (NCA-style), plus ``lam · |θ|²``, θ the log-weights relative
  to the current ones (θ = 0: the hand-set metric);
* the log-weights are normalised so that the pool's mean squared distance
  stays that of the current metric (a common scale does not change the
  ranking, and the blend kernel's σ keeps its meaning); L-BFGS with the
  analytic gradient; the pool is re-searched with the new weights for
  ``rounds`` rounds.

Parametrisations (``groups``): ``block`` (raw, lp1, lp2, ori), ``sensor_block``
(each sensor's block), ``axis`` (each sensor's axis of each acceleration block;
the orientation block per sensor in its vertical and horizontal rows),
``diag`` (every column).

Harness variants: ``metric`` (:class:`LearnedMetric`, ``variants.Olng`` on
the scaled features) and ``metric-parts`` (:class:`LearnedMetricParts`, the
same under ``scorer.Learned``'s part blend of section (i)).

    python bench/accuracy/metric.py check                                  # gradients
    python bench/accuracy/metric.py cv $ACCURACY_CACHE/all-* --groups diag --lam 0.01 --ori  # in-database check
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from scorer import Learned
from variants import Olng

from sparsemocap import _core

ACC_BLOCKS = ("raw", "lp1", "lp2")


def column_layout(n_sensors: int, n_acc_blocks: int, ori: bool) -> list[tuple[str, int, int]]:
    """(block, sensor, component) of each feature column, in ``variants.Olng.features`` order."""
    cols = [(ACC_BLOCKS[b], s, a) for b in range(n_acc_blocks) for s in range(n_sensors) for a in range(3)]
    if ori:
        cols += [("ori", s, e) for s in range(n_sensors) for e in range(9)]
    return cols


def column_groups(layout: list[tuple[str, int, int]], mode: str) -> tuple[np.ndarray, list[str]]:
    """Group index of each column and the groups' names for a parametrisation."""
    keys = []
    for block, s, c in layout:
        if mode == "block":
            keys.append(block)
        elif mode == "sensor_block":
            keys.append(f"{block}:{s}")
        elif mode == "axis":
            # the rotation's middle row (entries 3..5) is the sensor axes' vertical components
            part = ("v" if 3 <= c < 6 else "h") if block == "ori" else "xyz"[c]
            keys.append(f"{block}:{s}:{part}")
        elif mode == "diag":
            keys.append(f"{block}:{s}:{c}")
        else:
            raise ValueError(f"metric groups: unknown parametrisation {mode!r}")
    names = list(dict.fromkeys(keys))
    return np.array([names.index(k) for k in keys]), names


@dataclass
class Pool:
    """Each query's nearest candidate rows with per-group squared differences and pose errors."""

    sq: np.ndarray  # [Q, K, G] squared feature differences summed per group (base features)
    err: np.ndarray  # [Q, K] pose error of the candidate, cm
    rel: np.ndarray | None = None  # [Q, K, J*3] candidate minus query joint positions (objective "blend")


def group_sums(x: np.ndarray, group: np.ndarray, n_groups: int) -> np.ndarray:
    """Sum the last axis of ``x`` per column group -> [..., n_groups]."""
    onehot = np.zeros((group.size, n_groups), dtype=x.dtype)
    onehot[np.arange(group.size), group] = 1.0
    return x @ onehot


def nearest(
    feats: np.ndarray, queries: np.ndarray, allowed, k: int, scale: np.ndarray, chunk: int = 512
) -> np.ndarray:
    """[Q, k] rows nearest to each query row under per-column ``scale``;
    ``allowed(qi)`` -> boolean mask of the rows query ``qi`` may use."""
    y = feats * scale
    yy = np.einsum("nd,nd->n", y, y)
    out = np.empty((queries.size, k), dtype=np.int64)
    for s in range(0, queries.size, chunk):
        q = queries[s : s + chunk]
        x = feats[q] * scale
        d = yy[None, :] - 2.0 * x @ y.T
        d[~allowed(q)] = np.inf
        part = np.argpartition(d, k - 1, axis=1)[:, :k]
        order = np.argsort(np.take_along_axis(d, part, axis=1), axis=1)
        out[s : s + chunk] = np.take_along_axis(part, order, axis=1)
    return out


def pose_err_cm(jp: np.ndarray, q: np.ndarray, cand: np.ndarray) -> np.ndarray:
    """RMS joint-position distance (cm) between rows ``q`` [Q] and ``cand`` [Q, K]; jp [N, J*3]."""
    d = jp[cand] - jp[q][:, None, :]
    return np.sqrt(np.einsum("qkd,qkd->qk", d, d) / (jp.shape[1] // 3)) * 100.0


def build_pool(feats, jp, queries, allowed, group, n_groups, theta, k, rel: bool = False) -> Pool:
    """The ``k`` nearest allowed rows of each query under log-weights ``theta``
    (with ``rel``: also their joint positions relative to the query's)."""
    scale = np.exp(0.5 * theta[group])
    cand = nearest(feats, queries, allowed, k, scale)
    sq = np.empty((queries.size, k, n_groups), dtype=np.float32)
    for s in range(0, queries.size, 256):
        q, c = queries[s : s + 256], cand[s : s + 256]
        diff = feats[c] - feats[q][:, None, :]
        sq[s : s + 256] = group_sums(diff * diff, group, n_groups)
    r = (jp[cand] - jp[queries][:, None, :]).astype(np.float32) if rel else None
    return Pool(sq, pose_err_cm(jp, queries, cand).astype(np.float32), r)


def normalise(phi: np.ndarray, share: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """θ = φ − log Σ share·e^φ (the pool's mean squared distance kept) and π = ∂ log-sum / ∂φ."""
    e = share * np.exp(phi)
    return phi - math.log(e.sum()), e / e.sum()


def soft_loss(
    phi: np.ndarray, pool: Pool, share: np.ndarray, temp: float, lam: float, objective: str = "expected"
):
    """Pose error under soft neighbours + lam |θ|², and its gradient in φ.

    ``expected``: the mean of the candidates' own errors under p (cm);
    ``blend``: the error of the p-weighted mean of the candidates' joint
    positions (cm, RMS over the joints), the blend's situation."""
    theta, pi = normalise(phi, share)
    w = np.exp(theta)
    d = pool.sq @ w  # [Q, K]
    z = -(d - d.min(axis=1, keepdims=True)) / temp
    p = np.exp(z)
    p /= p.sum(axis=1, keepdims=True)
    if objective == "expected":
        lq = np.sum(p * pool.err, axis=1)
        # dL/dd = -(1/T) p (E - L_q) / Q
        gd = -(p * (pool.err - lq[:, None])) / (temp * lq.size)
    elif objective == "blend":
        assert pool.rel is not None
        n_j = pool.rel.shape[2] // 3
        m = np.einsum("qk,qkd->qd", p, pool.rel)  # blended minus true positions
        lq = 100.0 * np.sqrt(np.einsum("qd,qd->q", m, m) / n_j) + 1e-9
        gm = (1e4 / n_j) * m / lq[:, None]  # dL_q / dm
        proj = np.einsum("qkd,qd->qk", pool.rel, gm) - np.einsum("qd,qd->q", m, gm)[:, None]
        gd = -(p * proj) / (temp * lq.size)
    else:
        raise ValueError(f"metric objective: unknown {objective!r}")
    loss = lq.mean() + lam * float(theta @ theta)
    # dd/dθ_g = w_g sq_g
    g_theta = np.einsum("qk,qkg->g", gd, pool.sq) * w + 2.0 * lam * theta
    return loss, g_theta - pi * g_theta.sum()


def nn_err(pool: Pool) -> float:
    """Mean pose error (cm) of each query's nearest pool row (the pool is sorted)."""
    return float(pool.err[:, 0].mean())


@dataclass
class Task:
    """Training queries and the rows each may use."""

    queries: np.ndarray
    allowed: object  # callable [q] -> [len(q), N] bool


def make_tasks(
    clip: np.ndarray, performer_of_clip: np.ndarray, train: str, every: int, exclude: str | None = None
) -> dict[str, Task]:
    """Tasks per held-out performer of the database (without ``exclude``'s rows):
    ``lopo``: its rows against the other performers'; ``clip``: against every
    row but the query's own clip."""
    perf = performer_of_clip[clip]
    usable = perf != exclude
    tasks = {}
    for held in sorted(set(performer_of_clip.tolist()) - {exclude}):
        queries = np.flatnonzero(perf == held)[::every]
        if train == "lopo":
            mask = usable & (perf != held)
            tasks[held] = Task(queries, lambda q, mask=mask: np.broadcast_to(mask, (q.size, mask.size)))
        elif train == "clip":
            tasks[held] = Task(queries, lambda q: usable[None, :] & (clip[None, :] != clip[q][:, None]))
        else:
            raise ValueError(f"metric train: unknown protocol {train!r}")
    return tasks


def fit(
    feats,
    jp,
    tasks: list[Task],
    group,
    n_groups,
    *,
    lam=1e-3,
    tau=0.3,
    pool=128,
    rounds=3,
    objective="expected",
    log=None,
) -> np.ndarray:
    """Log-weights θ per group (0 = the current metric) minimising the soft-neighbour pose error."""
    theta = np.zeros(n_groups)
    for r in range(rounds):
        rel = objective == "blend"
        pools = [
            build_pool(feats, jp, t.queries, t.allowed, group, n_groups, theta, pool, rel) for t in tasks
        ]
        sq = np.concatenate([p.sq for p in pools])
        merged = Pool(
            sq,
            np.concatenate([p.err for p in pools]),
            np.concatenate([p.rel for p in pools]) if rel else None,
        )
        # the base metric's pool scale: shares and temperature from θ = 0 distances
        share = sq.reshape(-1, n_groups).mean(axis=0).astype(np.float64)
        share /= share.sum()
        d0 = merged.sq @ np.ones(n_groups, dtype=np.float32)
        temp = tau * float(np.median(d0[:, min(8, d0.shape[1] - 1)] - d0[:, 0]) + 1e-9)
        phi0 = theta.copy()
        before = soft_loss(phi0, merged, share, temp, lam, objective)[0]
        res = minimize(
            soft_loss,
            phi0,
            args=(merged, share, temp, lam, objective),
            jac=True,
            method="L-BFGS-B",
            options={"maxiter": 200},
        )
        theta, _ = normalise(res.x, share)
        if log:
            log(
                f"    round {r}: soft loss {before:.3f} -> {res.fun:.3f} (nn {nn_err(merged):.2f} cm "
                f"at the round's start, T {temp:.3g}, {res.nit} it)"
            )
    return theta


def evaluate(feats, jp, task: Task, group, n_groups, theta, pool=64) -> float:
    """Mean nearest-neighbour pose error (cm) of the task's queries under θ."""
    return nn_err(build_pool(feats, jp, task.queries, task.allowed, group, n_groups, theta, pool))


def cross_validate(feats, jp, tasks: dict[str, Task], group, n_groups, log=print, names=None, **kw) -> dict:
    """Fit on each held-out performer's task alone, score the NN error on the others'."""
    out = {}
    for name, task in tasks.items():
        theta = fit(feats, jp, [task], group, n_groups, log=log, **kw)
        if names is not None:
            log("  weights x" + " ".join(f"{n}={math.exp(t):.2f}" for n, t in zip(names, theta)))
        for other, vt in tasks.items():
            base = evaluate(feats, jp, vt, group, n_groups, np.zeros(n_groups))
            new = evaluate(feats, jp, vt, group, n_groups, theta)
            out[(name, other)] = (base, new)
            log(
                f"  trained on {name}, NN error on {other}: {base:.2f} -> {new:.2f} cm"
                + (" (in-sample)" if other == name else "")
            )
    return out


class LearnedMetric(Olng):
    """``variants.Olng`` with the search features scaled per column by a metric
    learned in the fold's database (the same scale on the database rows and
    the queries; the neighbourhood graph and the blend are unchanged).

    Options besides Olng's: ``metric_groups`` (parametrisation, see
    :func:`column_groups`), ``metric_lam``, ``metric_tau``, ``metric_pool``,
    ``metric_rounds``, ``metric_every`` (query subsampling),
    ``metric_train`` ("same": "lopo" for LOPO folds, "clip" for LOTO; or
    either explicitly).  LOPO: one metric per fold database; LOTO: one per
    test performer, learned without that performer's rows."""

    def __init__(
        self,
        metric_groups="axis",
        metric_lam=1e-2,
        metric_tau=1.0,
        metric_pool=128,
        metric_rounds=2,
        metric_every=3,
        metric_train="same",
        metric_objective="expected",
        **options,
    ):
        super().__init__(**options)
        self._query_scale: np.ndarray | None = None
        self.m = dict(
            groups=metric_groups,
            lam=metric_lam,
            tau=metric_tau,
            pool=metric_pool,
            rounds=metric_rounds,
            every=metric_every,
            train=metric_train,
            objective=metric_objective,
        )

    def _layout(self) -> list[tuple[str, int, int]]:
        n_acc = {"raw": 1, "lp": 1, "raw+lp": 2}[self.o["feat"]] + (self.o["lp2_weight"] > 0)
        if self.o["ori_lp_weight"] > 0 or self.o["feat"] == "lp":
            raise ValueError("metric: the layout of these feature options is not supported")
        return column_layout(len(self.sensors), n_acc, self.o["ori_weight"] > 0)

    def learned_scale(self, fold, exclude: str | None) -> np.ndarray:
        """Per-column scale (sqrt of the learned weight) of the fold's database without ``exclude``."""
        key = ("metric", exclude, fold.protocol, tuple(sorted(self.m.items())), self.base_key)
        if key not in fold.cache:
            db = fold.db
            group, names = column_groups(self._layout(), self.m["groups"])
            train = self.m["train"]
            if train == "same":
                train = "lopo" if fold.protocol == "lopo" else "clip"
            clip = np.asarray(db.clip_index)
            perf = np.array([c.performer for c in db.clips])
            jp = np.asarray(db.joint_positions, dtype=np.float64).reshape(db.n_frames, -1)
            tasks = make_tasks(clip, perf, train, self.m["every"], exclude)
            theta = fit(
                self.base,
                jp,
                list(tasks.values()),
                group,
                len(names),
                lam=self.m["lam"],
                tau=self.m["tau"],
                pool=self.m["pool"],
                rounds=self.m["rounds"],
                objective=self.m["objective"],
            )
            print(
                f"  metric ({fold.name}, without {exclude}, train {train}): "
                + " ".join(f"{n}={math.exp(t):.2f}" for n, t in zip(names, theta)),
                flush=True,
            )
            fold.cache[key] = np.exp(0.5 * theta[group])
        return fold.cache[key]

    def features(self, raw: np.ndarray, causal_fn, ori: np.ndarray | None = None) -> np.ndarray:
        """Olng's features, times the learned scale once :meth:`_use` chose one
        (so that every query the loop builds, e.g. the part scorer's, is scaled)."""
        f = super().features(raw, causal_fn, ori)
        if self._query_scale is None:
            return f
        return np.ascontiguousarray(f * self._query_scale, dtype=np.float32)

    def prepare_fold(self, fold) -> None:
        self._query_scale = None  # the database's base features are built unscaled
        super().prepare_fold(fold)  # graph, poses; its tree is of the unscaled features
        base = self.db_features(fold)
        self.base_key = (base.ctypes.data, base.shape)
        self.base = np.asarray(base, dtype=np.float64)
        self.scales: dict = {}
        self.feats_of: dict = {}
        if fold.protocol == "lopo":
            self._use(fold, None)
            key = ("metric-tree", self.base_key, tuple(sorted(self.m.items())))
            if key not in fold.cache:
                fold.cache[key] = _core.KdTree(self.feats)
            self.tree = fold.cache[key]

    def _use(self, fold, exclude: str | None) -> None:
        """Scale the database features by the metric learned without ``exclude``."""
        if exclude not in self.feats_of:
            self.scales[exclude] = self.learned_scale(fold, exclude)
            self.feats_of[exclude] = np.ascontiguousarray(self.base * self.scales[exclude], dtype=np.float32)
        self.feats = self.feats_of[exclude]
        self._query_scale = self.scales[exclude]

    def search(self, fold, take, rows):
        # LOTO: the metric learned without the take's performer (LOPO: the fold's own)
        self._use(fold, None if fold.protocol == "lopo" else take.performer)
        return super().search(fold, take, rows)  # features() scales the query (_use)


class LearnedMetricParts(LearnedMetric, Learned):
    """The learned metric under the part-based blend of section (i)
    (``scorer.Learned`` options, e.g. ``scorer=parts;part_blocks=ori``)."""


def _math_check() -> None:
    """Finite-difference check of soft_loss's gradient and of the layouts (``metric.py check``)."""
    rng = np.random.default_rng(0)
    q, k, g = 6, 9, 5
    pool = Pool(rng.uniform(0, 2, size=(q, k, g)), rng.uniform(5, 30, size=(q, k)))
    share = rng.uniform(0.1, 1, size=g)
    share /= share.sum()
    phi = rng.normal(scale=0.5, size=g)
    _, grad = soft_loss(phi, pool, share, 0.7, 0.05)
    eye = np.eye(g)
    num = np.array(
        [
            (
                soft_loss(phi + 1e-6 * eye[i], pool, share, 0.7, 0.05)[0]
                - soft_loss(phi - 1e-6 * eye[i], pool, share, 0.7, 0.05)[0]
            )
            / 2e-6
            for i in range(g)
        ]
    )
    assert np.allclose(grad, num, rtol=1e-5, atol=1e-7), (grad, num)
    pool.rel = rng.normal(size=(q, k, 12))
    _, grad = soft_loss(phi, pool, share, 0.7, 0.05, "blend")
    num = np.array(
        [
            (
                soft_loss(phi + 1e-6 * eye[i], pool, share, 0.7, 0.05, "blend")[0]
                - soft_loss(phi - 1e-6 * eye[i], pool, share, 0.7, 0.05, "blend")[0]
            )
            / 2e-6
            for i in range(g)
        ]
    )
    assert np.allclose(grad, num, rtol=1e-5, atol=1e-7), ("blend", grad, num)
    theta, _ = normalise(phi, share)
    assert abs(float(share @ np.exp(theta)) - 1.0) < 1e-12  # the pool's mean distance is kept
    layout = column_layout(4, 3, True)
    assert len(layout) == 4 * 9 + 4 * 9
    for mode, n in (("block", 4), ("sensor_block", 16), ("axis", 44), ("diag", 72)):
        group, names = column_groups(layout, mode)
        assert len(names) == n and group.max() == n - 1, (mode, len(names))
    print("gradients ok")


def _cli(argv=None) -> int:
    from pathlib import Path
    from types import SimpleNamespace

    from sparsemocap.database import MotionDatabase

    ap = argparse.ArgumentParser(description="in-database cross-validation of the learned metric")
    ap.add_argument("cmd", choices=["cv", "check"])
    ap.add_argument("db", nargs="*", help="fold databases (e.g. $ACCURACY_CACHE/without-bd-*)")
    ap.add_argument("--groups", default="sensor_block")
    ap.add_argument("--train", default="lopo", choices=["lopo", "clip"])
    ap.add_argument("--lam", type=float, default=1e-3)
    ap.add_argument("--tau", type=float, default=0.3)
    ap.add_argument("--every", type=int, default=3)
    ap.add_argument("--pool", type=int, default=128)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--objective", default="expected", choices=["expected", "blend"])
    ap.add_argument("--ori", action="store_true", help="W4 features (orientation weight 20)")
    args = ap.parse_args(argv)
    if args.cmd == "check":
        _math_check()
        return 0
    opts = dict(feat="raw+lp", lp_weight=2, lp2_alpha=0.1, lp2_weight=2, sensor_weights=[1, 1, 2, 2])
    if args.ori:
        opts.update(ori_weight=20)
    pairs = {}
    for path in args.db:
        db = MotionDatabase.open(path, verify=False)
        feats = np.asarray(Olng(**opts).db_features(SimpleNamespace(db=db, cache={})), dtype=np.float64)
        group, names = column_groups(column_layout(4, 3, args.ori), args.groups)
        clip = np.asarray(db.clip_index)
        perf = np.array([c.performer for c in db.clips])
        jp = np.asarray(db.joint_positions, dtype=np.float64).reshape(db.n_frames, -1)
        tasks = make_tasks(clip, perf, args.train, args.every)
        print(f"{Path(path).name}: {feats.shape[0]} rows, {len(names)} groups", flush=True)
        pairs[path] = cross_validate(
            feats,
            jp,
            tasks,
            group,
            len(names),
            lam=args.lam,
            tau=args.tau,
            pool=args.pool,
            rounds=args.rounds,
            names=names,
            objective=args.objective,
        )
    diffs = [new - base for res in pairs.values() for (a, b), (base, new) in res.items() if a != b]
    own = [new - base for res in pairs.values() for (a, b), (base, new) in res.items() if a == b]
    print(f"mean change of the training task's own NN error (in-sample): {np.mean(own):+.3f} cm")
    print(
        f"mean change of the held-out NN error over {len(diffs)} directions: {np.mean(diffs):+.3f} cm "
        f"(range {min(diffs):+.2f} .. {max(diffs):+.2f})"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(_cli())
