"""Sharded databases (issue 15): one k-d tree per shard, hits merged exactly —
the merged result equals the single tree's, ties included."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mocap_fixtures import write_performer

from sparsemocap import _core
from sparsemocap.database import build_database
from sparsemocap.errors import DatabaseError
from sparsemocap.parallel import Runner
from sparsemocap.shards import ShardedDatabase, build_sharded_database, merge_hits

SENSORS = ("lwrist", "rwrist", "lankle", "rankle")


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("corpus")
    write_performer(root, "aa", "walk", takes=3, n_frames=150)
    write_performer(root, "bb", "jump", takes=3, n_frames=120, scale=1.1)
    return root


@pytest.fixture(scope="module")
def whole_and_sharded(corpus: Path, tmp_path_factory: pytest.TempPathFactory):
    root = tmp_path_factory.mktemp("dbs")
    whole = build_database([corpus], root / "whole")
    sharded = build_sharded_database([corpus], root / "sharded", frames_per_shard=60)
    return whole, sharded


def _queries(features: np.ndarray, n: int = 40) -> np.ndarray:
    rng = np.random.default_rng(3)
    rows = features[rng.choice(len(features), n)]
    return np.vstack([rows, rows + rng.normal(0, 0.5, rows.shape)]).astype(np.float32)


def test_shards_hold_the_rows_of_the_single_database(whole_and_sharded) -> None:
    whole, sharded = whole_and_sharded
    assert len(sharded.shards) >= 3
    assert sharded.n_frames == whole.n_frames
    np.testing.assert_array_equal(
        np.vstack([s.features(list(SENSORS)) for s in sharded.shards]), whole.features(list(SENSORS))
    )
    for row in (0, whole.n_frames // 2, whole.n_frames - 1):
        assert sharded.clip_of(row).name == whole.clip_of(row).name
    spec = json.loads((sharded.paths[0].parent / "shards.json").read_text())
    assert [s["n_frames"] for s in spec["shards"]] == [s.n_frames for s in sharded.shards]


@pytest.mark.parametrize("k", [1, 5, 16])
def test_merged_search_equals_the_single_tree(whole_and_sharded, k: int) -> None:
    whole, sharded = whole_and_sharded
    features = whole.features(list(SENSORS))
    weights = np.array([1.0, 2.0, 0.5, 1.0], np.float32)
    q = _queries(features)
    want = _core.KdTree(features, weights).query(q, k)
    got = sharded.search(q, SENSORS, k, weights)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


def test_ties_across_shards_go_to_the_lower_global_row(whole_and_sharded) -> None:
    whole, _ = whole_and_sharded
    twice = ShardedDatabase.from_paths([whole.path, whole.path])  # every row twice: exact ties
    features = whole.features(list(SENSORS))
    q = _queries(features, 10)
    want = _core.KdTree(np.vstack([features, features])).query(q, 6)
    got = twice.search(q, SENSORS, 6)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])
    assert np.all(got[0][:10, 0] < whole.n_frames) and np.all(got[0][:10, 1] >= whole.n_frames)


def test_search_on_worker_processes(whole_and_sharded) -> None:
    whole, sharded = whole_and_sharded
    q = _queries(whole.features(list(SENSORS)), 8)
    with Runner(jobs=2) as runner:
        got = sharded.search(q, SENSORS, 4, runner=runner)
    want = sharded.search(q, SENSORS, 4)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


def test_merge_and_open_refusals(tmp_path: Path) -> None:
    with pytest.raises(DatabaseError, match="more than"):
        merge_hits([(np.zeros((1, 2), np.int64), np.zeros((1, 2), np.float32))], 3)
    (tmp_path / "shards.json").write_text(
        json.dumps({"format": "sparsemocap-shards", "shards": [{"path": "../x"}]})
    )
    with pytest.raises(DatabaseError, match="folder name"):
        ShardedDatabase.open(tmp_path)
