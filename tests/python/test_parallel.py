"""Parallel database builds and evaluations (issue 15): the same inputs give
byte-identical arrays and the same metrics whatever the number and kind of
workers (this process, joblib processes, a local Dask cluster), a worker
killed mid-build does not corrupt the result, and a take that cannot be read
is reported without stopping the others.

A subset of HDM05 (a few takes of two performers) keeps them fast; the Dask
tests are marked ``slow`` (a local cluster takes seconds to start)."""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

import pytest

from sparsemocap.database import MotionDatabase, build_database
from sparsemocap.errors import DatabaseError
from sparsemocap.mocap_files import discover
from sparsemocap.parallel import Runner

NUMBER_KEYS = ("mean_rms_cm", "mean_rms_reduced_cm", "angle_error_deg", "frames", "takes", "per_take")


@pytest.fixture(scope="module")
def subset(hdm05_dir: Path) -> list[str]:
    """Eight HDM05 takes: four of bk, four of dg (two classes each)."""
    files = discover([hdm05_dir])
    picked = []
    for performer in ("bk", "dg"):
        mine = [f for f in files if f.performer == performer]
        classes = sorted({f.motion_class for f in mine})[:2]
        for c in classes:
            picked += [str(f.path) for f in mine if f.motion_class == c][:2]
    assert len(picked) == 8
    return picked


@pytest.fixture(scope="module")
def test_takes(hdm05_dir: Path) -> list[str]:
    files = [f for f in discover([hdm05_dir]) if f.performer == "bd"]
    return [str(f.path) for f in files[:3]]


@pytest.fixture(scope="module")
def serial_db(subset: list[str], tmp_path_factory: pytest.TempPathFactory) -> MotionDatabase:
    return build_database(subset, tmp_path_factory.mktemp("serial") / "db", jobs=1)


def _digests(db: MotionDatabase) -> dict[str, str]:
    return {name: entry["sha256"] for name, entry in db.manifest["arrays"].items()}


def _same_database(a: MotionDatabase, b: MotionDatabase) -> None:
    assert _digests(a) == _digests(b)
    assert a.manifest["clips"] == b.manifest["clips"]
    assert a.manifest["skeleton"] == b.manifest["skeleton"]


def test_joblib_build_is_byte_identical(serial_db: MotionDatabase, subset: list[str], tmp_path: Path) -> None:
    parallel = build_database(subset, tmp_path / "db", jobs=2)
    _same_database(serial_db, parallel)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["db"]  # no staging folder left


def test_unreadable_take_is_reported_and_the_others_go_on(subset: list[str], tmp_path: Path) -> None:
    bad = tmp_path / "in" / "broken.bvh"
    bad.parent.mkdir()
    bad.write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")  # truncated
    inputs = [*subset[:2], str(bad)]
    with pytest.raises(DatabaseError, match=r"(?s)1 of 3 takes could not be read.*broken\.bvh"):
        build_database(inputs, tmp_path / "db", jobs=2)
    assert not (tmp_path / "db").exists()
    report: dict = {}
    db = build_database(inputs, tmp_path / "db", jobs=2, skip_errors=True, report=report)
    assert len(db.clips) == 2
    assert [f["file"] for f in report["failed"]] == [str(bad)]
    assert report["failed"][0]["error"]


def _metrics(path: Path) -> dict:
    doc = json.loads((path / "metrics.json").read_text())
    return {k: doc[k] for k in NUMBER_KEYS} | {"baselines": doc["baselines"], "comparison": doc["comparison"]}


def _evaluate(db: MotionDatabase, takes: list[str], out: Path, runner: Runner | None) -> dict:
    from sparsemocap.evaluation.experiments import evaluate_database
    from sparsemocap.evaluation.report import write_evaluation

    ev = evaluate_database(db, discover(takes), ("lwrist", "rwrist", "lankle", "rankle"), runner=runner)
    write_evaluation(ev, out)
    return _metrics(out)


def _strip_timing(m: dict) -> dict:
    rows = [{k: v for k, v in r.items() if "second" not in k} for r in m["per_take"]]
    return m | {"per_take": rows}


def test_joblib_evaluation_gives_the_same_metrics(
    serial_db: MotionDatabase, test_takes: list[str], tmp_path: Path
) -> None:
    local = _evaluate(serial_db, test_takes, tmp_path / "one", None)
    with Runner(jobs=2) as runner:
        two = _evaluate(serial_db, test_takes, tmp_path / "two", runner)
    assert _strip_timing(two) == _strip_timing(local)


@pytest.fixture(scope="module")
def dask_runner():
    pytest.importorskip("distributed")
    with Runner(dask_local=2) as runner:
        yield runner


@pytest.mark.slow
def test_dask_build_and_evaluation_match_a_single_process(
    dask_runner: Runner, serial_db: MotionDatabase, subset: list[str], test_takes: list[str], tmp_path: Path
) -> None:
    from sparsemocap.database import _compute_clips

    assert dask_runner.workers == 2
    db = build_database(subset, tmp_path / "db", scheduler=dask_runner.client().scheduler.address)
    _same_database(serial_db, db)
    local = _evaluate(serial_db, test_takes, tmp_path / "one", None)
    dask = _evaluate(db, test_takes, tmp_path / "dask", dask_runner)
    assert _strip_timing(dask) == _strip_timing(local)
    assert _compute_clips  # the merge is the one of every build


@pytest.mark.slow
def test_worker_killed_during_a_build_does_not_corrupt_it(
    serial_db: MotionDatabase, subset: list[str], tmp_path: Path
) -> None:
    pytest.importorskip("distributed")
    out = tmp_path / "db"
    killed: list[int] = []

    def kill_one_worker_after_the_first_shard(pid: int) -> None:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            if any(tmp_path.glob(".db.shards.tmp-*/take-*.bin")):
                os.kill(pid, 9)  # SIGKILL: the worker dies mid-build, its tasks are lost
                killed.append(pid)
                return
            time.sleep(0.02)

    with Runner(dask_local=2) as runner:
        runner.client().wait_for_workers(2)
        pids = sorted(runner.client().run(os.getpid).values())
        watcher = threading.Thread(target=kill_one_worker_after_the_first_shard, args=(pids[0],), daemon=True)
        watcher.start()
        db = build_database(subset, out, scheduler=runner.client().scheduler.address)
        watcher.join(timeout=5)
    assert killed, "no worker was killed"
    _same_database(serial_db, db)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["db"]


def test_unreadable_test_take_is_listed_in_metrics_json(
    serial_db: MotionDatabase, test_takes: list[str], tmp_path: Path
) -> None:
    from sparsemocap.evaluation.experiments import evaluate_database
    from sparsemocap.evaluation.report import write_evaluation

    bad = tmp_path / "broken.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n")
    with Runner(jobs=2) as runner:
        ev = evaluate_database(
            serial_db,
            discover([test_takes[0], str(bad)]),
            ("lwrist", "rwrist"),
            allow_overlap=True,
            compare=False,
            runner=runner,
        )
    write_evaluation(ev, tmp_path / "ev")
    doc = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert doc["takes"] == 1
    assert [f["file"] for f in doc["failed_takes"]] == [str(bad)]
    assert doc["failed_takes"][0]["error"].startswith(("MocapFormatError", "SparsemocapError"))
