"""Mutated manifests: MotionDatabase.open either opens the database or raises
DatabaseError naming the field (never TypeError, KeyError, ZeroDivisionError…).

Every field of a small database's manifest (top level, and the first
element of each list) is deleted or replaced by null, 0, -1, "", [], {} and
1e308 in turn.
"""

from __future__ import annotations

import copy
import json
import re
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
from mocap_fixtures import write_performer

from sparsemocap.database import MotionDatabase, build_database
from sparsemocap.errors import DatabaseError

DELETE = object()
MUTATIONS = [DELETE, None, 0, -1, "", [], {}, 1e308]


@pytest.fixture(scope="module")
def db_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("corpus")
    write_performer(root, "aa", "walk", takes=2, n_frames=60)
    return build_database([root], tmp_path_factory.mktemp("db") / "db").path


def _paths(value: object, prefix: tuple = ()) -> Iterator[tuple]:
    """Paths of every field (dict keys; index 0 of lists), parents first."""
    if isinstance(value, dict):
        for key, child in value.items():
            yield (*prefix, key)
            yield from _paths(child, (*prefix, key))
    elif isinstance(value, list) and value:
        yield (*prefix, 0)
        yield from _paths(value[0], (*prefix, 0))


def _mutated(manifest: dict, path: tuple, new: object) -> dict:
    out = copy.deepcopy(manifest)
    parent = out
    for key in path[:-1]:
        parent = parent[key]
    if new is DELETE:
        del parent[path[-1]]
    else:
        parent[path[-1]] = new
    return out


def _named(message: str, path: tuple) -> bool:
    """The message names the field: one of the path's keys.  Removing or
    replacing a list element (a site, a clip, a node) may instead break the
    agreement with another field, which the message then names."""
    if any(str(k) in message for k in path if isinstance(k, str)):
        return True
    return isinstance(path[-1], int) and re.search(r"manifest\.json: [\w.\[\]]+: ", message) is not None


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # 1e308 overflows while normalising a mount
def test_every_mutated_field_gives_database_error_naming_it(db_dir: Path, tmp_path: Path) -> None:
    work = tmp_path / "db"
    shutil.copytree(db_dir, work)
    manifest = json.loads((db_dir / "manifest.json").read_text())
    tried = refused = 0
    unnamed = []
    for path in _paths(manifest):
        for new in MUTATIONS:
            (work / "manifest.json").write_text(json.dumps(_mutated(manifest, path, new)))
            tried += 1
            try:
                db = MotionDatabase.open(work, verify=False)
            except DatabaseError as exc:
                refused += 1
                if not _named(str(exc), path):
                    unnamed.append((path, new, str(exc)))
                continue
            # accepted: the database must then be usable without surprises
            db.summary()
            db.features(list(db.site_names[:1]))
    assert not unnamed, unnamed[:5]
    assert tried > 300 and refused > tried // 2


def _write(db_dir: Path, tmp_path: Path, edit) -> Path:
    work = tmp_path / "db"
    shutil.copytree(db_dir, work)
    manifest = json.loads((db_dir / "manifest.json").read_text())
    edit(manifest)
    (work / "manifest.json").write_text(json.dumps(manifest))
    return work


def test_negative_fps_refused(db_dir: Path, tmp_path: Path) -> None:
    work = _write(db_dir, tmp_path, lambda m: m.update(fps=-30))
    with pytest.raises(DatabaseError, match=r"fps: must be a positive number"):
        MotionDatabase.open(work, verify=False)


def test_negative_clip_length_says_so(db_dir: Path, tmp_path: Path) -> None:
    def edit(m: dict) -> None:
        m["clips"][0]["length"] = -5

    work = _write(db_dir, tmp_path, edit)
    with pytest.raises(DatabaseError, match=r"clips\[0\]\.length: negative clip length"):
        MotionDatabase.open(work, verify=False)


def test_open_takes_the_readers_fields_as_the_manifest_gives_them(db_dir: Path) -> None:
    """open() builds skeleton, sites and clips from the C++ reader's parse; an
    in-memory database built from the parsed manifest dict gives the same."""
    import numpy as np

    from sparsemocap import _core

    db = MotionDatabase.open(db_dir)
    assert db._manifest is None  # not parsed a second time by open()
    core = _core.Database(db_dir, False)
    manifest = json.loads(core.manifest_json)
    old = MotionDatabase(db_dir, manifest, {n: core.array(n) for n in core.array_names})
    assert db.skeleton.bone_axes is not None and db.skeleton.dofs is not None  # an ASF skeleton
    for f in ("names", "rotation_orders", "name", "dofs"):
        assert getattr(db.skeleton, f) == getattr(old.skeleton, f), f
    for f in ("parents", "offsets", "is_end", "bone_axes"):
        np.testing.assert_array_equal(getattr(db.skeleton, f), getattr(old.skeleton, f), err_msg=f)
    assert db.skeleton.bone_axes.dtype == np.float64
    assert db.site_names == old.site_names
    for a, b in zip(db.sites, old.sites, strict=True):
        assert (a.name, a.joint) == (b.name, b.joint)
        np.testing.assert_array_equal(a.offset, b.offset)
        np.testing.assert_array_equal(a.mount, b.mount)
    assert db.clips == old.clips
    assert (db.fps, db.n_frames, db.gravity) == (old.fps, old.n_frames, old.gravity)
    assert db.summary() == old.summary()
    assert db.manifest == manifest  # parsed on demand


@pytest.mark.parametrize(
    ("field", "value"),
    [("bone_axes", [[0, 0, 0, 1]]), ("bone_axes", "x"), ("dofs", [["rx"]]), ("dofs", "rx")],
)
def test_bad_optional_skeleton_fields_named_by_the_reader(db_dir: Path, tmp_path: Path, field, value) -> None:
    from sparsemocap import _core

    work = _write(db_dir, tmp_path, lambda m: m["skeleton"].update({field: value}))
    with pytest.raises(DatabaseError, match=rf"manifest\.json: skeleton\.{field}"):
        _core.Database(work, False)
    with pytest.raises(DatabaseError, match=rf"skeleton\.{field}"):
        MotionDatabase.open(work)
