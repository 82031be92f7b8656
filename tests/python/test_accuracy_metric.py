"""bench/accuracy/metric.py's learned feature metric (issue 10, section (j) of docs/accuracy.md)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench" / "accuracy"))
from metric import (
    Pool,
    column_groups,
    column_layout,
    fit,
    make_tasks,
    nearest,
    normalise,
    soft_loss,
)
from scorer import sensor_columns


def _numeric_grad(f, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    eye = np.eye(x.size)
    return np.array([(f(x + h * eye[i]) - f(x - h * eye[i])) / (2 * h) for i in range(x.size)])


def test_soft_loss_gradients():
    rng = np.random.default_rng(1)
    pool = Pool(
        rng.uniform(0, 2, size=(5, 7, 4)), rng.uniform(5, 30, size=(5, 7)), rng.normal(size=(5, 7, 9))
    )
    share = np.array([0.1, 0.2, 0.3, 0.4])
    phi = rng.normal(scale=0.5, size=4)
    for objective in ("expected", "blend"):
        _, grad = soft_loss(phi, pool, share, 0.5, 0.02, objective)
        num = _numeric_grad(lambda p, o=objective: soft_loss(p, pool, share, 0.5, 0.02, o)[0], phi)
        assert np.allclose(grad, num, rtol=1e-5, atol=1e-7), objective


def test_normalisation_keeps_the_mean_distance_and_zero_is_the_current_metric():
    share = np.array([0.5, 0.25, 0.25])
    theta, _ = normalise(np.array([0.3, -1.0, 2.0]), share)
    assert abs(share @ np.exp(theta) - 1.0) < 1e-12
    assert np.allclose(normalise(np.full(3, 0.7), share)[0], 0.0)


def test_layout_matches_the_variants_column_order():
    layout = column_layout(4, 3, True)
    # the sensor of each column agrees with scorer.sensor_columns (the part scorer's view)
    assert [s for _, s, _ in layout] == sensor_columns(len(layout), 4, 36).tolist()
    counts = {m: len(column_groups(layout, m)[1]) for m in ("block", "sensor_block", "axis", "diag")}
    assert counts == {"block": 4, "sensor_block": 16, "axis": 44, "diag": 72}
    group, names = column_groups(layout, "axis")
    # the orientation's vertical row: entries 3..5 of each sensor's 3x3 block
    assert [names[g] for g in group[36 + 3 : 36 + 6]] == ["ori:0:v"] * 3
    assert column_groups(column_layout(4, 3, False), "axis")[0].tolist() == list(range(36))


def test_tasks_never_search_the_query_performer_or_clip_or_the_excluded_performer():
    clip = np.repeat(np.arange(6), 4)  # 6 clips of 4 rows
    perf = np.array(["a", "a", "b", "b", "c", "c"])
    lopo = make_tasks(clip, perf, "lopo", 1, exclude="c")
    assert sorted(lopo) == ["a", "b"]
    m = lopo["a"].allowed(lopo["a"].queries)
    assert not m[:, perf[clip] != "b"].any() and m[:, perf[clip] == "b"].all()
    loto = make_tasks(clip, perf, "clip", 1, exclude="c")
    q = loto["b"].queries
    m = loto["b"].allowed(q)
    assert not m[clip[q][:, None] == clip[None, :]].any()
    assert not m[:, perf[clip] == "c"].any()
    assert m[:, clip == 0].all()


def test_nearest_is_brute_force_under_the_scale():
    rng = np.random.default_rng(2)
    feats = rng.normal(size=(40, 3))
    scale = np.array([1.0, 3.0, 0.2])
    q = np.arange(5)
    got = nearest(
        feats, q, lambda qq: np.ones((qq.size, 40), dtype=bool) & (np.arange(40) != qq[:, None]), 4, scale
    )
    d = (((feats[q][:, None] - feats[None]) * scale) ** 2).sum(-1)
    d[np.arange(5), q] = np.inf
    assert np.array_equal(got, np.argsort(d, axis=1)[:, :4])


def test_fit_turns_down_a_column_that_carries_no_pose():
    # poses follow column 0; column 1 is noise of the same spread: the metric must weight it down
    rng = np.random.default_rng(3)
    n = 600
    x0 = rng.uniform(-1, 1, n)
    feats = np.stack([x0, rng.uniform(-1, 1, n)], axis=1)
    jp = np.stack([x0, 0 * x0, 0 * x0], axis=1)  # one joint
    clip = np.repeat(np.arange(12), n // 12)
    perf = np.array(["a", "b"] * 6)
    tasks = list(make_tasks(clip, perf, "lopo", 2).values())
    theta = fit(feats, jp, tasks, np.array([0, 1]), 2, lam=1e-3, tau=1.0, pool=32, rounds=2)
    assert theta[0] > 0.5 and theta[1] < -0.5, theta
