"""A FIFO, directory, socket or device in place of a database array must not hang a reader.

Issue 13, item 4: ``_core.Database`` opened its arrays with a blocking
``open(2)``, so a FIFO without a writer hung it forever.  Each case runs in a
subprocess with a timeout, so a regression fails instead of hanging pytest.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from mocap_fixtures import write_performer

pytestmark = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs POSIX FIFOs")

_OPEN = """
import sys
from sparsemocap import _core
from sparsemocap.errors import SparsemocapError
try:
    _core.Database(sys.argv[1], verify=sys.argv[2] == "1")
except SparsemocapError as exc:
    print(exc)
    sys.exit(3)
print("opened")
"""


@pytest.fixture(scope="module")
def database(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from sparsemocap.database import build_database

    root = tmp_path_factory.mktemp("special")
    write_performer(root / "data", "aa", "walk", takes=1, n_frames=120)
    build_database([root / "data" / "amc"], root / "db")
    return root / "db"


def _replace(db: Path, tmp_path: Path, kind: str) -> tuple[Path, Path]:
    copy = tmp_path / "db"
    shutil.copytree(db, copy)
    target = copy / "accelerations.npy"
    target.unlink()
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "directory":
        target.mkdir()
    elif kind == "socket":
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.bind(str(target))  # closed by the test's end; the file stays
        sock.close()
    elif kind == "device":
        target.symlink_to("/dev/zero")
    elif kind == "symlink to fifo":
        os.mkfifo(tmp_path / "pipe")
        target.symlink_to(tmp_path / "pipe")
    return copy, target


@pytest.mark.parametrize("verify", [False, True], ids=["open", "verify"])
@pytest.mark.parametrize("kind", ["fifo", "directory", "socket", "device", "symlink to fifo"])
def test_non_regular_array_is_refused_at_once(
    database: Path, tmp_path: Path, kind: str, verify: bool
) -> None:
    copy, target = _replace(database, tmp_path, kind)
    try:
        done = subprocess.run(
            [sys.executable, "-c", _OPEN, str(copy), "1" if verify else "0"],
            capture_output=True,
            text=True,
            timeout=60,
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"opening a database with a {kind} in place of an array hung")
    assert done.returncode == 3, done.stdout + done.stderr
    assert str(target) in done.stdout and "not a regular file" in done.stdout, done.stdout


def test_regular_database_still_opens(database: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-c", _OPEN, str(database), "1"], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0 and done.stdout.strip() == "opened", done.stdout + done.stderr
