"""Reference implementation of the online search in plain NumPy/SciPy.

The same algorithm as the C++ core (cpp/include/sparsemocap/graph.hpp and
accel_reconstruction.hpp), written for clarity, to check the core against and
to measure its speed-up:

* k-NN search with ``scipy.spatial.cKDTree`` (exact, Euclidean; the sensor
  weights folded into the feature columns as their square roots);
* the online lazy neighbourhood graph with temporal edges: node i of column
  t-1 -> node j of column t when both frames lie in one clip and
  1 <= j - i <= max_step; each node keeps the best path ending at it (longest,
  capped at w, then lowest summed cost, then lowest database index); a
  w-node path drops its oldest node (and the edge into the next) when
  extended; the cost of a path is (sum of node distances + lambda * sum of
  reconstruction distances of its edges) / nodes;
* the acceleration-reconstruction edges (Cui et al. 2017): when, after
  temporal linking, no path ending in the new column has M nodes (or at
  every frame with ``trigger="always"``), every node j without a temporal
  edge is joined to the node i of column t-1 (any clip) whose transition
  pred(i) -> i -> j re-simulates the accelerations closest to the readings,
  if that distance is below ``threshold``. The re-simulation is the direct
  formula of accel_reconstruction.hpp evaluated for all (i, j) pairs at once
  in float64 (root integrated with the trapezoid rule in i's heading,
  central second difference of the site positions, gravity removed, rotated
  into the sensor frame, weighted Euclidean distance to the reading);
* the frame's result is the best ``n_paths`` paths with at least M nodes by
  cost (ties: lower hit slot), or the longest paths when none has M nodes.

    cd bench && python reference_olng.py DB_DIR [--frames 300] [--only LABEL ...]

runs both on the held-out out-of-class takes of bench/search_data.py, side
by side in one process, in three settings (``settings()``: the
Reconstructor's defaults, the same at k = 256, and the temporal-only graph
on raw readings), and prints the end-to-end time per frame (search + graph)
and the speed-up.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import lfilter
from scipy.spatial import cKDTree

GRAVITY_Y = -9.81
NO_EDGE, TEMPORAL, RECONSTRUCTED = 0, 1, 2


@dataclass
class RefPath:
    nodes: np.ndarray  # database frames, oldest first
    cost: float
    length: int
    slot: int
    reaches_min_path: bool
    n_reconstructed: int = 0  # reconstruction edges on the path (inside the window)


@dataclass
class RefFrame:
    """What a push did (the core's ``NeighbourhoodGraph.last_frame``)."""

    reconstruction_triggered: bool = False
    reconstructed_edges: int = 0
    temporal_nodes: int = 0
    any_reaches_min_path: bool = False
    # Slot j of the new column -> (database frame of its predecessor, distance) of its reconstruction edge.
    edges: dict[int, tuple[int, float]] = field(default_factory=dict)


@dataclass
class Kinematics:
    """The per-frame arrays the re-simulation reads (docs/database-format.md)."""

    site_positions: np.ndarray  # [N, S, 3] site minus root, heading frame
    site_orientations: np.ndarray  # [N, S, 4] sensor -> heading frame, x y z w
    root_velocity: np.ndarray  # [N, 3] heading frame
    root_height: np.ndarray  # [N]
    root_yaw_rate: np.ndarray  # [N] rad/s about +Y
    fps: float

    @classmethod
    def of(cls, db) -> Kinematics:
        """The arrays of a MotionDatabase (or anything with the same attributes)."""
        return cls(
            db.site_positions,
            db.site_orientations,
            db.root_velocity,
            db.root_height,
            db.root_yaw_rate,
            db.fps,
        )


def yaw_rotate(psi: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R_y(psi) v for v [..., 3] and psi broadcastable to v[..., 0] (x' = c x + s z, z' = -s x + c z)."""
    c, s = np.cos(psi), np.sin(psi)
    x, y, z = np.broadcast_arrays(v[..., 0], v[..., 1], v[..., 2], c)[:3]
    return np.stack([c * x + s * z, y, -s * x + c * z], axis=-1)


def unit_quats(q: np.ndarray) -> np.ndarray:
    """Normalised quaternions x y z w (a zero or non-finite one becomes the identity)."""
    q = np.asarray(q, np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    good = np.isfinite(n) & (n > 0)
    out = np.where(good, q / np.where(good, n, 1.0), 0.0)
    out[..., 3] = np.where(good[..., 0], out[..., 3], 1.0)
    return out


def quat_rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """q* v q: a heading-frame vector v [..., 3] into the sensor frame of unit q [..., 4]."""
    u, w = -q[..., :3], q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


class AccelModel:
    """Re-simulated accelerations of transitions pred(i) -> i -> j, for all pairs at once."""

    def __init__(
        self,
        kin: Kinematics,
        clip_index: np.ndarray,
        sites: list[int],
        weights: list[float] | None = None,
        stencil: str = "central",
    ) -> None:
        if stencil not in ("central", "backward"):
            raise ValueError(f"stencil must be 'central' or 'backward', got {stencil!r}")
        self.kin = kin
        self.clip = np.asarray(clip_index)
        self.sites = list(sites)
        self.weights = np.ones(len(self.sites)) if weights is None else np.asarray(weights, np.float64)
        self.stencil = stencil

    def predecessor(self, i: np.ndarray) -> np.ndarray:
        """i - 1 when it lies in the clip of i, else i."""
        i = np.asarray(i, np.int64)
        prev = np.maximum(i - 1, 0)
        return np.where((i > 0) & (self.clip[prev] == self.clip[i]), prev, i)

    def specific_force(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """[len(i), len(j), S, 3]: what the used sensors would read for the frames (pred(i), i, j)."""
        k = self.kin
        dt = 1.0 / float(k.fps)
        h = 0.5 * dt
        b = np.asarray(i, np.int64)
        a = self.predecessor(b)
        c = np.asarray(j, np.int64)
        sites = self.sites
        w = np.asarray(k.root_yaw_rate, np.float64)
        vel = np.asarray(k.root_velocity, np.float64) * np.array([1.0, 0.0, 1.0])  # horizontal part
        height = np.asarray(k.root_height, np.float64)
        pos = np.asarray(k.site_positions, np.float64)
        # Frames a and b, in b's heading (yaw 0, root above the origin).
        moved = a != b
        psi_a = np.where(moved, -h * (w[a] + w[b]), 0.0)  # [I]
        step_a = h * (yaw_rotate(psi_a, vel[a]) + vel[b])
        root_a = np.where(moved[:, None], -step_a, 0.0)
        root_a[:, 1] = height[a]
        root_b = np.zeros((len(b), 3))
        root_b[:, 1] = height[b]
        p_a = root_a[:, None] + yaw_rotate(psi_a[:, None], pos[a][:, sites])  # [I, S, 3]
        p_b = root_b[:, None] + pos[b][:, sites]
        # Frame c after the trapezoid step b -> c: depends on both.
        psi_c = h * (w[b][:, None] + w[c][None, :])  # [I, J]
        root_c = h * (vel[b][:, None] + yaw_rotate(psi_c, vel[c][None, :]))  # [I, J, 3]
        root_c[..., 1] = height[c][None, :]
        p_c = root_c[:, :, None] + yaw_rotate(psi_c[..., None], pos[c][:, sites][None])  # [I, J, S, 3]
        acc = (p_a[:, None] - 2.0 * p_b[:, None] + p_c) / (dt * dt)
        acc[..., 1] -= GRAVITY_Y
        quat = np.asarray(k.site_orientations)
        if self.stencil == "central":
            q = unit_quats(quat[b][:, sites])[:, None]  # [I, 1, S, 4]
            return quat_rotate_inverse(q, acc)
        q = unit_quats(quat[c][:, sites])[None]  # [1, J, S, 4]
        return quat_rotate_inverse(q, yaw_rotate(-psi_c[..., None], acc))

    def distances(self, i: np.ndarray, j: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """[len(i), len(j)] weighted distance of each re-simulated reading to ``measured`` [3 S]."""
        f = self.specific_force(i, j)
        r = f - np.asarray(measured, np.float64).reshape(len(self.sites), 3)
        return np.sqrt(np.einsum("ijsc,ijsc,s->ij", r, r, self.weights))


class ReferenceGraph:
    """The neighbourhood graph with temporal and reconstruction edges, in NumPy."""

    def __init__(
        self,
        clip_index: np.ndarray,
        window: int = 8,
        min_path: int | None = None,
        max_step: int = 2,
        n_paths: int = 16,
        accel: AccelModel | None = None,
        threshold: float = np.inf,
        trigger: str = "no_path_reaches_min",
        reconstruction_cost_weight: float = 0.0,
    ) -> None:
        if trigger not in ("no_path_reaches_min", "always"):
            raise ValueError(f"trigger must be 'no_path_reaches_min' or 'always', got {trigger!r}")
        self.clip = np.asarray(clip_index)
        self.w = int(window)
        self.min_path = int(min_path) if min_path else self.w
        self.max_step = int(max_step)
        self.n_paths = int(n_paths)
        self.accel = accel
        self.threshold = float(threshold)
        self.trigger = trigger
        self.lam = float(reconstruction_cost_weight)
        self.prev: dict | None = None  # column t-1
        self.last = RefFrame()

    def reset(self) -> None:
        self.prev = None
        self.last = RefFrame()

    def _extension(self, p: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per predecessor node: the length, summed cost before the new node, and
        reconstruction-edge count of its path extended by one node (a full path
        drops its oldest node and the edge into the next)."""
        w = self.w
        full = p["len"] >= w
        # Same operation order as the core, so that equal sums tie exactly.
        dropped = p["sum"] - p["dists"][:, 0] - self.lam * p["rec"][:, 1]
        base = np.where(full, dropped, p["sum"])
        return np.minimum(p["len"] + 1, w), base, full

    def push(
        self, indices: np.ndarray, distances: np.ndarray, measured: np.ndarray | None = None
    ) -> list[RefPath]:
        idx = np.asarray(indices, np.int64)
        dist = np.asarray(distances, np.float32).astype(np.float64)  # the core keeps float distances
        k, w = len(idx), self.w
        cur = {
            "idx": idx,
            "len": np.ones(k, np.int64),
            "sum": dist.copy(),
            "frames": np.full((k, w), -1, np.int64),  # the path's frames, newest last
            "dists": np.zeros((k, w)),  # their node distances
            "kind": np.zeros((k, w), np.int8),  # the edge into each node
            "rec": np.zeros((k, w)),  # its reconstruction distance
            "measured": None if measured is None else np.asarray(measured, np.float32),
        }
        cur["frames"][:, -1] = idx
        cur["dists"][:, -1] = dist
        frame = RefFrame()
        p = self.prev
        if p is not None and len(p["idx"]) > 0:
            self._temporal(cur, p, dist, frame)
        reach = cur["len"] >= self.min_path
        if (
            self.accel is not None
            and p is not None
            and len(p["idx"]) > 0
            and (self.trigger == "always" or not reach.any())
        ):
            self._reconstruct(cur, p, dist, frame)
            reach = cur["len"] >= self.min_path
        frame.any_reaches_min_path = bool(reach.any())
        self.prev = cur
        self.last = frame
        return self._result(cur, reach)

    def _link(self, cur: dict, p: dict, j: np.ndarray, i: np.ndarray, kind: int, rec: np.ndarray) -> None:
        """Node j of the new column takes predecessor i's path, shifted by one."""
        cur["frames"][j, :-1] = p["frames"][i, 1:]
        cur["dists"][j, :-1] = p["dists"][i, 1:]
        cur["kind"][j, :-1] = p["kind"][i, 1:]
        cur["rec"][j, :-1] = p["rec"][i, 1:]
        cur["kind"][j, -1] = kind
        cur["rec"][j, -1] = rec

    def _temporal(self, cur: dict, p: dict, dist: np.ndarray, frame: RefFrame) -> None:
        idx, p_idx = cur["idx"], p["idx"]
        step = idx[:, None] - p_idx[None, :]  # [k_new, k_prev]
        ok = (step >= 1) & (step <= self.max_step) & (self.clip[idx][:, None] == self.clip[p_idx][None, :])
        ext_len, base, _ = self._extension(p)
        ext_sum = base[None, :] + dist[:, None]
        cand_len = np.where(ok, ext_len[None, :], -1)
        best_len = cand_len.max(axis=1)
        tie = ok & (cand_len == best_len[:, None])
        cand_sum = np.where(tie, ext_sum, np.inf)
        best_sum = cand_sum.min(axis=1)
        tie &= cand_sum == best_sum[:, None]
        # Remaining ties: the lower database index, then the lower slot.
        order = np.lexsort((np.arange(len(p_idx)), p_idx))
        rank = np.empty(len(p_idx), np.int64)
        rank[order] = np.arange(len(p_idx))
        pick = np.where(tie, rank[None, :], np.iinfo(np.int64).max).argmin(axis=1)
        j = np.flatnonzero(tie.any(axis=1))
        i = pick[j]
        cur["len"][j] = ext_len[i]
        cur["sum"][j] = ext_sum[j, i]
        self._link(cur, p, j, i, TEMPORAL, np.zeros(len(j)))
        frame.temporal_nodes = len(j)

    def _reconstruct(self, cur: dict, p: dict, dist: np.ndarray, frame: RefFrame) -> None:
        j = np.flatnonzero(cur["kind"][:, -1] == NO_EDGE)
        if len(j) == 0:
            return
        frame.reconstruction_triggered = True
        reading = p["measured"] if self.accel.stencil == "central" else cur["measured"]
        if reading is None:
            raise ValueError("the reading is needed when reconstruction is on")
        d = self.accel.distances(p["idx"], cur["idx"][j], reading)  # [k_prev, len(j)]
        i = d.argmin(axis=0)  # ties: the lower slot
        best = d[i, np.arange(len(j))].astype(np.float32).astype(np.float64)
        take = best < self.threshold
        j, i, best = j[take], i[take], best[take]
        ext_len, base, _ = self._extension(p)
        cur["len"][j] = ext_len[i]
        cur["sum"][j] = base[i] + (dist[j] + self.lam * best)
        self._link(cur, p, j, i, RECONSTRUCTED, best)
        frame.reconstructed_edges = len(j)
        frame.edges = {int(a): (int(b), float(c)) for a, b, c in zip(j, p["idx"][i], best, strict=True)}

    def _result(self, cur: dict, reach: np.ndarray) -> list[RefPath]:
        length, w = cur["len"], self.w
        cost = cur["sum"] / length
        slots = np.arange(len(length))
        if reach.any():
            cand = slots[reach]
            order = cand[np.lexsort((cand, cost[cand]))]
        else:
            order = np.lexsort((slots, cost, -length))
        out = []
        for j in order[: self.n_paths]:
            n = int(length[j])
            n_rec = int(np.count_nonzero(cur["kind"][j, w - n + 1 :] == RECONSTRUCTED))
            nodes = cur["frames"][j, w - n :].copy()
            out.append(RefPath(nodes, float(cost[j]), n, int(j), bool(reach[j]), n_rec))
        return out


def lowpass_features(raw: np.ndarray, clip_index: np.ndarray, gains: list[float]) -> np.ndarray:
    """[N, D (1 + G)]: the readings and, per gain a, l_t = a s_t + (1 - a) l_{t-1}, l_0 = s_0,
    restarted at every clip (the search features of the Reconstructor)."""
    raw = np.asarray(raw, np.float64)
    blocks = [raw]
    starts = np.flatnonzero(np.r_[True, np.diff(clip_index) != 0, True])
    for a in gains:
        out = np.empty_like(raw)
        for lo, hi in zip(starts[:-1], starts[1:], strict=True):
            x = raw[lo:hi]
            out[lo:hi], _ = lfilter([a], [1.0, a - 1.0], x, axis=0, zi=(1.0 - a) * x[:1])
        blocks.append(out)
    return np.concatenate(blocks, axis=1).astype(np.float32)


class ReferenceOnline:
    """cKDTree search + ReferenceGraph, one frame at a time. ``weights``: one per
    feature column (folded into the tree's copy of the rows as square roots)."""

    def __init__(
        self,
        features: np.ndarray,
        clip_index: np.ndarray,
        k: int = 256,
        weights: np.ndarray | None = None,
        n_measured: int | None = None,
        **graph,
    ) -> None:
        feats = np.asarray(features, np.float64)
        self.scale = np.ones(feats.shape[1]) if weights is None else np.sqrt(np.asarray(weights, np.float64))
        self.tree = cKDTree(feats * self.scale)
        self.k = k
        self.n_measured = feats.shape[1] if n_measured is None else n_measured
        self.graph = ReferenceGraph(clip_index, **graph)

    def push(self, query: np.ndarray) -> list[RefPath]:
        q = np.asarray(query, np.float64)
        d, i = self.tree.query(q * self.scale, k=self.k)
        return self.graph.push(i, d, query[: self.n_measured])


# The Reconstructor's defaults (cpp/include/sparsemocap/reconstructor.hpp):
# k, window, n_paths, reconstruction edges on (threshold +inf, trigger
# no_path_reaches_min, central stencil), the readings searched with two
# causal low-passes of weight 2, ankles weighted 2.
DEFAULT_K, DEFAULT_WINDOW, DEFAULT_N_PATHS = 512, 8, 64
DEFAULT_LOWPASS, DEFAULT_LOWPASS_WEIGHT = [0.3, 0.1], 2.0
SENSOR_WEIGHTS = {"lankle": 2.0, "rankle": 2.0}


@dataclass
class Setting:
    label: str
    k: int
    window: int
    n_paths: int
    accel_edges: bool
    lowpass: list[float]


def settings(args) -> list[Setting]:
    """The configurations compared: the Reconstructor's defaults, the issue's k / w
    with those defaults, and the last session's temporal-only graph on the raw readings."""
    full = dict(n_paths=DEFAULT_N_PATHS, accel_edges=True, lowpass=DEFAULT_LOWPASS)
    out = [
        Setting("defaults", DEFAULT_K, DEFAULT_WINDOW, **full),
        Setting("defaults, k = 256", 256, 8, **full),
        Setting("temporal edges only, raw readings, k = 256", 256, 8, 16, False, []),
    ]
    return [s for s in out if args.only is None or s.label in args.only]


def query_streams(db, sensors: list[str], frames: int) -> list[np.ndarray]:
    """The held-out out-of-class takes as raw reading streams, ``frames`` in all."""
    try:
        from search_data import heldout_queries
    except ImportError:
        from bench.search_data import heldout_queries
    streams, total = [], 0
    for q in heldout_queries("heldout-out", sensors, db.fps, limit=frames):
        q = q[: frames - total]
        streams.append(np.ascontiguousarray(q, np.float32))
        total += len(q)
    return streams


def compare(db, sensors: list[str], streams: list[np.ndarray], st: Setting) -> dict:
    """Reference and core side by side, frame by frame, on the same queries."""
    from sparsemocap import _core

    wf = [SENSOR_WEIGHTS.get(s, 1.0) for s in sensors]
    block_w = wf + [w * DEFAULT_LOWPASS_WEIGHT for _ in st.lowpass for w in wf]
    raw = np.ascontiguousarray(db.features(sensors), np.float32)
    feats = lowpass_features(raw, db.clip_index, st.lowpass) if st.lowpass else raw
    sites = db.site_indices(sensors)
    accel = AccelModel(Kinematics.of(db), db.clip_index, sites, wf) if st.accel_edges else None
    ref = ReferenceOnline(
        feats,
        db.clip_index,
        k=st.k,
        weights=np.repeat(block_w, 3),
        n_measured=raw.shape[1],
        window=st.window,
        n_paths=st.n_paths,
        accel=accel,
    )
    tree = _core.KdTree(feats, weights=np.asarray(block_w, np.float32))
    graph = _core.NeighbourhoodGraph(
        db.clip_index,
        db.site_positions,
        db.site_orientations,
        db.root_velocity,
        db.root_height,
        db.root_yaw_rate,
        db.fps,
        sites,
        weights=wf,
        window=st.window,
        n_paths=st.n_paths,
        accel_edges=st.accel_edges,
    )
    t_ref = t_core = 0.0
    same = n = triggered = 0
    for raw_q in streams:
        Q = lowpass_features(raw_q, np.zeros(len(raw_q), np.int32), st.lowpass) if st.lowpass else raw_q
        ref.graph.reset()
        graph.reset()
        for q in Q:
            t0 = time.perf_counter()
            a = ref.push(q)
            t1 = time.perf_counter()
            i, d = tree.query(q, st.k)
            b = graph.push(i, d, q[: raw.shape[1]])
            t2 = time.perf_counter()
            t_ref += t1 - t0
            t_core += t2 - t1
            same += bool(a) and np.array_equal(a[0].nodes, np.asarray(b[0].nodes))
            triggered += graph.last_frame["reconstruction_triggered"]
            n += 1
    return dict(ref_ms=1e3 * t_ref / n, core_ms=1e3 * t_core / n, same=same, n=n, triggered=triggered)


def main() -> None:
    from sparsemocap.database import MotionDatabase

    try:
        from search_data import SENSORS4
    except ImportError:
        from bench.search_data import SENSORS4

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("db")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--only", nargs="*", help="labels of the settings to run (default: all)")
    args = ap.parse_args()
    db = MotionDatabase.open(args.db, verify=False)
    streams = query_streams(db, SENSORS4, args.frames)
    print(
        f"{sum(map(len, streams))} out-of-class frames in {len(streams)} takes, {db.n_frames} database frames"
    )
    print(
        "| setting | k | w | reference ms/frame | core ms/frame | speed-up | best path identical | frames with reconstruction |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for st in settings(args):
        r = compare(db, SENSORS4, streams, st)
        print(
            f"| {st.label} | {st.k} | {st.window} | {r['ref_ms']:.2f} | {r['core_ms']:.3f} | "
            f"**{r['ref_ms'] / r['core_ms']:.1f}x** | {r['same']}/{r['n']} | {r['triggered']}/{r['n']} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
