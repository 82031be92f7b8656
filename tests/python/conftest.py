"""Shared fixtures.

Real data is read from ``$SPARSEMOCAP_DATA`` (default ``../shared/data``
beside the repository).  Tests that need it use the ``data_dir`` fixture and
are skipped, with the reason shown by ``-ra``, when it is absent.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _data_root() -> Path:
    return Path(os.environ.get("SPARSEMOCAP_DATA", REPO.parent / "shared" / "data")).resolve()


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """Root of the real mocap data (``hdm05/``, ``bandai/``, ``archives/``)."""
    root = _data_root()
    if not (root / "hdm05").is_dir():
        pytest.skip(f"real mocap data not found at {root} (set SPARSEMOCAP_DATA)")
    return root


@pytest.fixture(scope="session")
def hdm05_dir(data_dir: Path) -> Path:
    """The HDM05 folder with ``asf/`` and ``amc/<class>/``."""
    return data_dir / "hdm05"


@pytest.fixture(scope="session")
def bandai1_dir(data_dir: Path) -> Path:
    """The Bandai-Namco dataset-1 folder."""
    path = data_dir / "bandai" / "dataset-1"
    if not path.is_dir():
        pytest.skip(f"Bandai dataset-1 not found at {path}")
    return path


@pytest.fixture(scope="session")
def hdm05_db_without_bd(hdm05_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A database of the HDM05 takes of bk and dg (bd held out), built once per run."""
    from sparsemocap.database import build_database

    path = tmp_path_factory.mktemp("hdm05-db") / "without-bd"
    build_database([hdm05_dir], path, exclude_performers=["bd"], jobs=2)
    return path


@pytest.fixture(scope="session")
def hdm05_small4(hdm05_dir: Path, tmp_path_factory: pytest.TempPathFactory):
    """The small performer-out case, built once per run: a database of bk's and
    dg's takes of four classes (about 3,000 frames) and, per class, bd's first
    take as a test file.  Returns ``(database, test files)`` in class order."""
    from mocap_fixtures import SMALL4_CLASSES

    from sparsemocap.database import build_database

    files = [p for c in SMALL4_CLASSES for p in sorted((hdm05_dir / "amc" / c).glob("HDM_*.amc"))]
    db = build_database(
        [p for p in files if "_bd_" not in p.name], tmp_path_factory.mktemp("hdm05-small4") / "db", jobs=2
    )
    tests = [next(p for p in files if "_bd_" in p.name and c in p.name) for c in SMALL4_CLASSES]
    return db, tests
