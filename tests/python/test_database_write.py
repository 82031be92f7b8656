"""Writing databases safely (issue 13): --force replaces only a database and
never an input, outputs are checked before any work, an in-place rebuild is
atomic for concurrent readers, killed runs' temporaries are swept, and
permissions follow the umask."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from mocap_fixtures import write_performer

import sparsemocap.database as database
from sparsemocap.atomic import atomic_path, atomic_write_text, sweep_temporaries
from sparsemocap.cli import main
from sparsemocap.database import ARRAY_SPECS, MotionDatabase, build_database, verify_database
from sparsemocap.errors import DatabaseError


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("corpus")
    write_performer(root, "aa", "walk", takes=2, n_frames=120)
    write_performer(root, "bb", "jump", takes=1, n_frames=90, scale=1.1)
    return root


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


# --------------------------------------------------------------------------- --force refusals


def test_force_refuses_a_user_folder(corpus: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    user = tmp_path / "u"
    user.mkdir()
    (user / "notes.txt").write_text("x")
    assert main(["build-db", "--force", "-q", str(user), str(corpus)]) != 0
    err = capsys.readouterr().err
    assert "not a sparsemocap database" in err and "Traceback" not in err
    assert (user / "notes.txt").read_text() == "x"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["u"]


def test_force_refuses_a_manifest_of_another_format(corpus: Path, tmp_path: Path) -> None:
    other = tmp_path / "other"
    other.mkdir()
    (other / "manifest.json").write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(DatabaseError, match="not a sparsemocap database"):
        build_database([corpus], other, overwrite=True)
    assert (other / "manifest.json").is_file()


def test_force_never_touches_the_inputs(corpus: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    before = sorted(p.relative_to(corpus) for p in corpus.rglob("*"))
    # the output is the input, inside it, or contains it
    for out, inp in ((corpus, corpus), (corpus / "db", corpus), (corpus.parent, corpus)):
        assert main(["build-db", "--force", "-q", str(out), str(inp)]) != 0
        assert "input" in capsys.readouterr().err
    assert sorted(p.relative_to(corpus) for p in corpus.rglob("*")) == before


def test_force_refuses_a_plain_file_and_leaves_no_old_copy(corpus: Path, tmp_path: Path) -> None:
    afile = tmp_path / "afile"
    afile.write_text("mine")
    with pytest.raises(DatabaseError, match="not a database directory"):
        build_database([corpus], afile, overwrite=True)
    assert afile.read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_output_is_checked_before_any_take_is_computed(
    corpus: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = []
    monkeypatch.setattr(database, "compute_take_shard", lambda *a: calls.append(a))
    (tmp_path / "exists").mkdir()
    with pytest.raises(DatabaseError, match="already exists"):
        build_database([corpus], tmp_path / "exists")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if not os.access(locked, os.W_OK):  # root may write anyway
            with pytest.raises(DatabaseError, match="not writable"):
                build_database([corpus], locked / "db")
    finally:
        locked.chmod(0o700)
    assert calls == []


# --------------------------------------------------------------------------- permissions, leftovers


def test_database_permissions_follow_the_umask(corpus: Path, tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        db = build_database([corpus], tmp_path / "db")
        build_database([corpus], tmp_path / "db", overwrite=True)
    finally:
        os.umask(old)
    assert stat.S_IMODE(db.path.stat().st_mode) == 0o755
    for p in db.path.iterdir():
        assert stat.S_IMODE(p.stat().st_mode) == 0o644, p


def test_atomic_write_one_permission_rule(tmp_path: Path) -> None:
    old = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "a.txt", "hello")
    finally:
        os.umask(old)
    assert (tmp_path / "a.txt").read_text() == "hello"
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o640
    with pytest.raises(RuntimeError), atomic_path(tmp_path / "a.txt") as tmp:
        tmp.write_text("half")
        raise RuntimeError
    assert (tmp_path / "a.txt").read_text() == "hello"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_leftovers_of_dead_runs_are_swept_and_live_ones_kept(corpus: Path, tmp_path: Path) -> None:
    dead = _dead_pid()
    out = tmp_path / "db"
    stale = [
        tmp_path / f".db.tmp-{dead}-0badc0de",
        tmp_path / f".db.shards.tmp-{dead}-0badc0de",
        tmp_path / f".db.old-{dead}",
    ]
    for p in stale:
        p.mkdir()
        (p / "accelerations.npy").write_bytes(b"half")
    live = tmp_path / f".db.tmp-{os.getppid()}-12345678"  # a running process's
    live.mkdir()
    build_database([corpus], out)
    assert not any(p.exists() for p in stale)
    assert live.exists()
    # a stale manifest temporary and a killed rebuild's generation inside the database
    (out / f".manifest.json.tmp-{dead}-0badc0de").write_text("{")
    (out / "rotations.g123abc.npy").write_bytes(b"half")
    (out / "notes.txt").write_text("kept")  # not ours: never removed
    build_database([corpus], out, overwrite=True)
    names = {p.name for p in out.iterdir()}
    assert "notes.txt" in names and "rotations.g123abc.npy" not in names
    assert not any(n.startswith(".manifest.json.tmp-") for n in names)
    assert verify_database(out) == []


def test_sigkill_during_build_then_rerun_cleans_up(corpus: Path, tmp_path: Path) -> None:
    """A real SIGKILL while the database is being written; the next run of the
    same command removes what it left."""
    out = tmp_path / "db"
    code = textwrap.dedent(
        f"""
        import sparsemocap.database as d
        real = d._write_arrays
        def slow(*a, **k):
            import time
            time.sleep(60)
        d._write_arrays = slow
        d.build_database([{str(corpus)!r}], {str(out)!r})
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", code])
    try:
        deadline = time.monotonic() + 120
        while not list(tmp_path.glob(".db.tmp-*")) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert list(tmp_path.glob(".db.tmp-*")), "the build never started writing"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert list(tmp_path.glob(".db*")) and not out.exists()
    build_database([corpus], out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["db"]


# --------------------------------------------------------------------------- in-place rebuild


def test_rebuild_in_place_replaces_the_generation(corpus: Path, tmp_path: Path) -> None:
    out = tmp_path / "db"
    first = build_database([corpus], out, exclude_performers=["bb"])
    old_files = {e["file"] for e in first.manifest["arrays"].values()}
    assert old_files == {f"{n}.npy" for n in ARRAY_SPECS}  # a new database: plain names
    second = build_database([corpus], out, overwrite=True)
    new_files = {e["file"] for e in second.manifest["arrays"].values()}
    assert not new_files & old_files
    assert {p.name for p in out.iterdir()} == new_files | {"manifest.json"}
    assert second.n_frames > first.n_frames and verify_database(out) == []
    # the arrays are the same bytes as a fresh build's
    fresh = build_database([corpus], tmp_path / "fresh")
    for name in ARRAY_SPECS:
        np.testing.assert_array_equal(second.array(name), fresh.array(name))


_READER = textwrap.dedent(
    """
    import json, os, sys, time
    from pathlib import Path
    from sparsemocap import _core
    from sparsemocap.database import MotionDatabase
    path, stop = sys.argv[1], Path(sys.argv[2])
    opens, failures = 0, []
    while not stop.exists():
        try:
            db = MotionDatabase.open(path, verify=True)
            n = db.n_frames
            assert db.clip_index.shape == (n,)
            core = _core.Database(path, True)
            assert core.n_frames > 0
            opens += 2
            if opens == 2:
                (stop.parent / f"ready-{os.getpid()}").write_text("")
        except Exception as exc:  # noqa: BLE001 - every failure counts
            failures.append(f"{type(exc).__name__}: {exc}")
    print(json.dumps({"opens": opens, "failures": failures}))
    """
)


def test_concurrent_readers_never_fail_during_force_rebuilds(corpus: Path, tmp_path: Path) -> None:
    out = tmp_path / "db"
    build_database([corpus], out)
    stop = tmp_path / "stop"
    readers = [
        subprocess.Popen(
            [sys.executable, "-c", _READER, str(out), str(stop)], stdout=subprocess.PIPE, text=True
        )
        for _ in range(2)
    ]
    try:
        deadline = time.monotonic() + 240  # let them start (import) and open once, however loaded the machine
        while len(list(tmp_path.glob("ready-*"))) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert len(list(tmp_path.glob("ready-*"))) == 2, "the readers never opened the database"
        for i in range(4):
            build_database([corpus], out, overwrite=True, exclude_performers=["bb"] if i % 2 == 0 else [])
    finally:
        stop.write_text("")
        results = [json.loads(r.communicate(timeout=120)[0]) for r in readers]
    opens = sum(r["opens"] for r in results)
    failures = [f for r in results for f in r["failures"]]
    assert failures == [], failures[:5]
    assert opens >= 8  # each reader opened during the rebuilds, not only before
    assert MotionDatabase.open(out).n_frames > 0


def test_sweep_temporaries_spares_other_names(tmp_path: Path) -> None:
    dead = _dead_pid()
    keep = [tmp_path / "x", tmp_path / ".x.tmp", tmp_path / f".y.tmp-{dead}-00000000"]
    for p in keep:
        p.write_text("")
    gone = tmp_path / f".x.tmp-{dead}-00000000"
    gone.write_text("")
    assert sweep_temporaries(tmp_path / "x") == [gone]
    assert all(p.exists() for p in keep)
