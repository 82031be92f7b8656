"""The C++ database reader (sparsemocap._core.Database) from Python.

Tiny databases are written here with numpy + json exactly as
docs/database-format.md specifies; one test also reads a database written by
the package's own writer (sparsemocap.database.write_database), so that the
C++ reader and the Python writer are checked against each other.
"""

from __future__ import annotations

import gc
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from sparsemocap import _core
from sparsemocap.errors import DatabaseError, SparsemocapError

SITES = ["lwrist", "rwrist", "lankle", "rankle", "head", "chest", "pelvis"]
N, S, J = 7, 7, 4
CLIPS = [("walk01", "bd", "walk", 0, 4), ("jump02", "mm", "jump", 4, 3)]

SPECS = {
    "accelerations": ("<f4", (N, S, 3)),
    "free_accelerations": ("<f4", (N, S, 3)),
    "site_positions": ("<f4", (N, S, 3)),
    "site_orientations": ("<f4", (N, S, 4)),
    "root_velocity": ("<f4", (N, 3)),
    "root_height": ("<f4", (N,)),
    "root_yaw_rate": ("<f4", (N,)),
    "rotations": ("<f4", (N, J, 4)),
    "joint_positions": ("<f4", (N, J, 3)),
    "clip_index": ("<i4", (N,)),
    "frame_index": ("<i4", (N,)),
}


def sample_arrays() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    out = {}
    for name, (dtype, shape) in SPECS.items():
        out[name] = rng.normal(size=shape).astype(dtype)
    out["clip_index"] = np.array([0, 0, 0, 0, 1, 1, 1], "<i4")
    out["frame_index"] = np.array([0, 1, 2, 3, 0, 1, 2], "<i4")
    return out


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write_db(path: Path, arrays: dict[str, np.ndarray] | None = None, **manifest_changes) -> Path:
    arrays = sample_arrays() if arrays is None else arrays
    path.mkdir(parents=True, exist_ok=True)
    table = {}
    for name, arr in arrays.items():
        file = path / f"{name}.npy"
        np.save(file, arr)
        table[name] = {
            "file": file.name,
            "dtype": arr.dtype.str,
            "shape": list(arr.shape),
            "sha256": sha256(file),
        }
    manifest = {
        "format": "sparsemocap-database",
        "schema_version": 1,
        "package_version": "0.1.0",
        "created": "2026-12-13T04:00:00Z",
        "fps": 30.0,
        "n_frames": N,
        "sensor_step": 1,
        "gravity": [0.0, -9.81, 0.0],
        "skeleton": {
            "name": "tiny",
            "names": ["root", "lfemur", "ltibia", "head"],
            "parents": [-1, 0, 1, 0],
            "offsets": [[0, 0, 0], [0.1, -0.1, 0], [0, -0.4, 0], [0, 0.5, 0]],
            "rotation_orders": ["XYZ"] * J,
            "is_end": [False, False, True, True],
        },
        "sites": [
            {"name": s, "joint": "root", "offset": [0.0, float(i), 0.0], "mount": [0, 0, 0, 1]}
            for i, s in enumerate(SITES)
        ],
        "clips": [
            {
                "name": n,
                "performer": p,
                "motion_class": c,
                "source": f"{n}.amc",
                "source_fps": 120.0,
                "start": st,
                "length": ln,
            }
            for n, p, c, st, ln in CLIPS
        ],
        "arrays": table,
    }
    for key, value in manifest_changes.items():
        manifest[key] = value
    (path / "manifest.json").write_text(json.dumps(manifest, indent=1), encoding="utf-8")
    return path


def test_reads_metadata_and_arrays(tmp_path):
    arrays = sample_arrays()
    db = _core.Database(write_db(tmp_path / "db", arrays), verify=True)
    assert db.n_frames == len(db) == N
    assert db.fps == 30.0 and db.schema_version == 1 and db.package_version == "0.1.0"
    assert db.sensor_step == 1 and db.gravity == (0.0, -9.81, 0.0)
    assert db.skeleton_name == "tiny" and db.n_nodes == J
    assert db.node_names == ["root", "lfemur", "ltibia", "head"]
    assert db.node_parents == [-1, 0, 1, 0]
    np.testing.assert_allclose(db.node_offsets[2], [0, -0.4, 0])
    assert db.node_is_end == [False, False, True, True]
    assert db.n_sites == S and db.site_names == SITES and db.site_index("head") == 4
    assert db.sites[3].name == "rankle" and db.sites[3].offset == (0.0, 3.0, 0.0)
    assert [(c.name, c.performer, c.motion_class, c.start, c.length) for c in db.clips] == CLIPS
    assert db.clip_of(4) == 1
    assert json.loads(db.manifest_json)["format"] == "sparsemocap-database"
    assert db.array_names == list(SPECS)
    for name, (dtype, shape) in SPECS.items():
        view = getattr(db, name)
        assert view.dtype == np.dtype(dtype) and view.shape == shape
        np.testing.assert_array_equal(view, arrays[name])
        np.testing.assert_array_equal(db.array(name), arrays[name])


def test_arrays_are_read_only_views_that_keep_the_database_alive(tmp_path):
    arrays = sample_arrays()
    db = _core.Database(write_db(tmp_path / "db", arrays))
    acc = db.accelerations
    assert not acc.flags.writeable and not acc.flags.owndata
    with pytest.raises(ValueError):
        acc[0, 0, 0] = 1.0
    # Two views share the memory of the mapping (no copies).
    assert np.shares_memory(acc, db.accelerations)
    del db
    gc.collect()
    np.testing.assert_array_equal(acc, arrays["accelerations"])  # still mapped


def test_features_select_sites_in_order(tmp_path):
    arrays = sample_arrays()
    db = _core.Database(write_db(tmp_path / "db", arrays))
    f = db.features(["head", "lwrist", "rankle"])
    assert f.dtype == np.float32 and f.shape == (N, 9) and f.flags.c_contiguous
    expected = arrays["accelerations"][:, [4, 0, 3], :].reshape(N, 9)
    np.testing.assert_array_equal(f, expected)
    with pytest.raises(ValueError, match='unknown sensor site "knee"'):
        db.features(["knee"])
    with pytest.raises(ValueError, match="twice"):
        db.features(["head", "head"])
    # The features feed a KdTree directly.
    tree = _core.KdTree(f)
    idx, dist = tree.query(f[5], 1)
    assert idx[0] == 5 and dist[0] == 0.0


def test_missing_manifest_and_directory(tmp_path):
    with pytest.raises(DatabaseError, match="does not exist"):
        _core.Database(tmp_path / "nope")
    path = write_db(tmp_path / "db")
    (path / "manifest.json").unlink()
    with pytest.raises(DatabaseError, match=r"manifest\.json: missing"):
        _core.Database(path)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"format": "other"}, "not a sparsemocap database manifest"),
        ({"schema_version": 2}, "unsupported schema version 2"),
        ({"fps": 0}, "fps: must be a positive number"),
        ({"n_frames": 8}, "the clips cover 7 rows, n_frames is 8"),
    ],
)
def test_refuses_bad_manifest(tmp_path, change, message):
    path = write_db(tmp_path / "db", **change)
    with pytest.raises(DatabaseError, match=message) as info:
        _core.Database(path)
    assert isinstance(info.value, SparsemocapError)


def test_refuses_unparsable_manifest(tmp_path):
    path = write_db(tmp_path / "db")
    (path / "manifest.json").write_text('{"format": "sparsemocap-database",}')
    with pytest.raises(DatabaseError, match=r"manifest\.json:1:\d+: trailing comma"):
        _core.Database(path)


def test_refuses_missing_array(tmp_path):
    path = write_db(tmp_path / "db")
    (path / "rotations.npy").unlink()
    with pytest.raises(DatabaseError, match=r"rotations\.npy: cannot open"):
        _core.Database(path)
    manifest = json.loads((path / "manifest.json").read_text())
    del manifest["arrays"]["rotations"]
    (path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatabaseError, match='array "rotations" is not listed'):
        _core.Database(path)


def test_refuses_truncated_npy(tmp_path):
    path = write_db(tmp_path / "db")
    file = path / "joint_positions.npy"
    file.write_bytes(file.read_bytes()[:-5])
    with pytest.raises(DatabaseError, match=r"joint_positions\.npy: truncated"):
        _core.Database(path)


def test_refuses_header_that_disagrees(tmp_path):
    path = write_db(tmp_path / "db")
    np.save(path / "root_height.npy", np.zeros((N,), "<f8"))
    with pytest.raises(
        DatabaseError, match=r"root_height\.npy: header says <f8 \(7,\), manifest says <f4 \(7,\)"
    ):
        _core.Database(path)
    path = write_db(tmp_path / "db2")
    np.save(path / "accelerations.npy", np.zeros((N, S * 3), "<f4"))
    with pytest.raises(DatabaseError, match=r"header says <f4 \(7, 21\)"):
        _core.Database(path)
    path = write_db(tmp_path / "db3")
    np.save(path / "rotations.npy", np.asfortranarray(np.zeros((N, J, 4), "<f4")))
    with pytest.raises(DatabaseError, match="Fortran order"):
        _core.Database(path)


def test_checksum_mismatch_only_when_verifying(tmp_path):
    path = write_db(tmp_path / "db")
    file = path / "root_velocity.npy"
    raw = bytearray(file.read_bytes())
    raw[-1] ^= 0x01
    file.write_bytes(bytes(raw))
    _core.Database(path)  # header and size are fine
    with pytest.raises(DatabaseError, match=r"root_velocity\.npy: SHA-256 mismatch"):
        _core.Database(path, verify=True)


def test_refuses_inconsistent_clip_index(tmp_path):
    arrays = sample_arrays()
    arrays["clip_index"] = np.array([0, 0, 0, 1, 1, 1, 1], "<i4")
    with pytest.raises(DatabaseError, match=r"clip_index\.npy: row 3 holds clip 1"):
        _core.Database(write_db(tmp_path / "db", arrays))


def test_reads_what_the_python_writer_writes(tmp_path):
    """The package's writer and the C++ reader agree on the format."""
    database = pytest.importorskip("sparsemocap.database")
    from sparsemocap.sites import SensorSite
    from sparsemocap.skeleton import Skeleton

    skel = Skeleton(
        names=("root", "lfemur", "ltibia", "head"),
        parents=np.array([-1, 0, 1, 0]),
        offsets=np.array([[0, 0, 0], [0.1, -0.1, 0], [0, -0.4, 0], [0, 0.5, 0]], float),
        rotation_orders=("XYZ",) * J,
        is_end=np.array([False, False, True, True]),
        name="tiny",
    )
    sites = [SensorSite(s, "root") for s in SITES]
    full = sample_arrays()
    clips = []
    for name, performer, cls, start, length in CLIPS:
        rows = slice(start, start + length)
        arrays = {k: v[rows] for k, v in full.items()}
        info = database.ClipInfo(name, performer, cls, f"{name}.amc", 120.0, 0, length)
        clips.append(database.ClipArrays(info=info, skeleton=skel, sites=sites, arrays=arrays))
    out = database.write_database(tmp_path / "pydb", clips, fps=30.0, sensor_step=2)
    db = _core.Database(out, verify=True)
    py_db = database.MotionDatabase.open(out, verify=True)
    assert db.n_frames == py_db.n_frames == N
    assert db.site_names == list(py_db.site_names)
    assert [c.start for c in db.clips] == [c.start for c in py_db.clips]
    for name in SPECS:
        np.testing.assert_array_equal(getattr(db, name), py_db.array(name))
    np.testing.assert_array_equal(db.features(["lwrist", "head"]), py_db.features(["lwrist", "head"]))
