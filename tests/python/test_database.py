"""The motion database: build, round trip, refusal of damaged databases."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from mocap_fixtures import write_performer

from sparsemocap.cli import main
from sparsemocap.database import (
    ARRAY_SPECS,
    MotionDatabase,
    build_database,
    clip_arrays,
    verify_database,
    write_database,
)
from sparsemocap.errors import DatabaseError
from sparsemocap.mocap_files import load_motion


def _expected_frames(n_src: int, src_fps: float = 120.0, fps: float = 30.0) -> int:
    return int(np.floor((n_src - 1) / src_fps * fps + 1e-9)) + 1


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("corpus")
    write_performer(root, "aa", "walk", takes=2, n_frames=120)
    write_performer(root, "bb", "walk", takes=1, n_frames=100, scale=1.1)
    write_performer(root, "bb", "jump", takes=1, n_frames=90, scale=1.1)
    return root


@pytest.fixture(scope="module")
def small_db(corpus: Path, tmp_path_factory: pytest.TempPathFactory) -> MotionDatabase:
    return build_database([corpus], tmp_path_factory.mktemp("db") / "db")


def test_build_counts_and_clip_table(small_db: MotionDatabase) -> None:
    lengths = {c.name: c.length for c in small_db.clips}
    assert lengths == {
        "HDM_aa_walk_001_120": _expected_frames(120),
        "HDM_aa_walk_002_120": _expected_frames(137),
        "HDM_bb_jump_001_120": _expected_frames(90),
        "HDM_bb_walk_001_120": _expected_frames(100),
    }
    assert small_db.n_frames == sum(lengths.values())
    assert small_db.performers == ["aa", "bb"]
    assert small_db.motion_classes == ["jump", "walk"]
    assert small_db.fps == 30.0
    assert small_db.site_names == ("lwrist", "rwrist", "lankle", "rankle", "head", "chest", "pelvis")
    # rows of a clip are contiguous and numbered from 0
    for i, c in enumerate(small_db.clips):
        assert np.all(small_db.clip_index[c.start : c.start + c.length] == i)
        assert np.array_equal(small_db.frame_index[c.start : c.start + c.length], np.arange(c.length))


def test_arrays_round_trip(small_db: MotionDatabase) -> None:
    clip = small_db.clips[1]
    direct = clip_arrays(load_motion(clip.source), fps=30.0)
    rows = slice(clip.start, clip.start + clip.length)
    for name in ARRAY_SPECS:
        if name == "clip_index":
            continue
        stored = small_db.array(name)[rows]
        assert stored.dtype == np.dtype(ARRAY_SPECS[name][0])
        np.testing.assert_allclose(stored, direct.arrays[name], rtol=0, atol=1e-6, err_msg=name)
    # zero-copy views of the C++ reader's mapping, read-only
    assert np.shares_memory(small_db.accelerations, small_db.core.accelerations)
    assert not small_db.accelerations.flags.writeable


def test_features_layout(small_db: MotionDatabase) -> None:
    x = small_db.features(["rwrist", "lankle"])
    assert x.shape == (small_db.n_frames, 6) and x.dtype == np.float32 and x.flags.c_contiguous
    np.testing.assert_array_equal(x[:, :3], small_db.accelerations[:, 1])
    np.testing.assert_array_equal(x[:, 3:], small_db.accelerations[:, 2])
    with pytest.raises(DatabaseError, match="no sensor site"):
        small_db.features(["lelbow"])


def test_heading_frame_contents(small_db: MotionDatabase) -> None:
    root = small_db.skeleton.index("root")
    np.testing.assert_allclose(small_db.joint_positions[:, root], 0.0, atol=1e-6)
    # the hip-to-hip axis lies along +X of the heading frame
    lf, rf = small_db.skeleton.index("lfemur"), small_db.skeleton.index("rfemur")
    lateral = small_db.joint_positions[:, lf] - small_db.joint_positions[:, rf]
    np.testing.assert_allclose(lateral[:, 2], 0.0, atol=1e-5)
    assert np.all(lateral[:, 0] > 0)
    q = small_db.site_orientations.reshape(-1, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-5)


def test_exclude_performer(corpus: Path, tmp_path: Path) -> None:
    db = build_database([corpus], tmp_path / "db", exclude_performers=["aa"])
    assert db.performers == ["bb"]
    with pytest.raises(DatabaseError, match="no mocap files"):
        build_database([corpus], tmp_path / "db2", exclude_performers=["aa", "bb"])


def test_existing_output_not_clobbered(corpus: Path, small_db: MotionDatabase) -> None:
    with pytest.raises(DatabaseError, match="already exists"):
        build_database([corpus], small_db.path)
    MotionDatabase.open(small_db.path)


def _copy(db: MotionDatabase, tmp_path: Path) -> Path:
    dst = tmp_path / "copy"
    shutil.copytree(db.path, dst)
    return dst


def test_missing_array_refused(small_db: MotionDatabase, tmp_path: Path) -> None:
    path = _copy(small_db, tmp_path)
    (path / "rotations.npy").unlink()
    with pytest.raises(DatabaseError, match=r"rotations\.npy: cannot open: No such file"):
        MotionDatabase.open(path)


def test_truncated_array_refused(small_db: MotionDatabase, tmp_path: Path) -> None:
    path = _copy(small_db, tmp_path)
    f = path / "joint_positions.npy"
    f.write_bytes(f.read_bytes()[:-100])
    with pytest.raises(DatabaseError, match=r"joint_positions\.npy"):
        MotionDatabase.open(path, verify=False)


def test_altered_array_refused(small_db: MotionDatabase, tmp_path: Path) -> None:
    path = _copy(small_db, tmp_path)
    f = path / "accelerations.npy"
    data = bytearray(f.read_bytes())
    data[-5] ^= 0xFF
    f.write_bytes(bytes(data))
    MotionDatabase.open(path)  # the cheap checks pass: same header, shape and size
    with pytest.raises(DatabaseError, match=r"accelerations\.npy: SHA-256"):
        MotionDatabase.open(path, verify=True)
    assert any("accelerations.npy" in p for p in verify_database(path))


def test_schema_and_format_refused(small_db: MotionDatabase, tmp_path: Path) -> None:
    path = _copy(small_db, tmp_path)
    manifest = json.loads((path / "manifest.json").read_text())
    manifest["schema_version"] = 99
    (path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatabaseError, match="schema version 99"):
        MotionDatabase.open(path)
    (path / "manifest.json").write_text("{not json")
    with pytest.raises(DatabaseError, match="unreadable manifest"):
        MotionDatabase.open(path)
    (path / "manifest.json").unlink()
    with pytest.raises(DatabaseError, match="manifest.json: missing"):
        MotionDatabase.open(path)


def test_skeleton_mismatch_refused(small_db: MotionDatabase) -> None:
    other = small_db.skeleton.__class__(
        names=("root", "a_end"),
        parents=np.array([-1, 0]),
        offsets=np.zeros((2, 3)),
        rotation_orders=("ZXY", ""),
        is_end=np.array([False, True]),
        name="other",
    )
    with pytest.raises(DatabaseError, match="does not match"):
        MotionDatabase.open(small_db.path, expect_skeleton=other)


def test_interrupted_build_leaves_nothing(
    corpus: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sparsemocap.database as database

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(database, "_npy_header", boom)  # interrupted while writing the arrays
    with pytest.raises(KeyboardInterrupt):
        build_database([corpus], tmp_path / "db")
    assert list(tmp_path.iterdir()) == []


def test_mismatched_skeletons_refused(corpus: Path, small_db: MotionDatabase, tmp_path: Path) -> None:
    a = clip_arrays(load_motion(small_db.clips[0].source))
    b = clip_arrays(load_motion(small_db.clips[0].source))
    b.skeleton = b.skeleton.__class__(
        names=b.skeleton.names[:-1] + ("renamed",),
        parents=b.skeleton.parents,
        offsets=b.skeleton.offsets,
        rotation_orders=b.skeleton.rotation_orders,
        is_end=b.skeleton.is_end,
        name="renamed",
    )
    with pytest.raises(DatabaseError, match="one database holds one skeleton"):
        write_database(tmp_path / "db", [a, b], fps=30.0)
    assert not (tmp_path / "db").exists()


def test_cli_build_and_info(corpus: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "db"
    assert main(["build-db", str(out), str(corpus), "--exclude-performer", "bb", "-q"]) == 0
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert (
        "checksums  ok" in text and "aa (" in text and "bb" not in text.split("performers")[1].split("\n")[0]
    )
    f = out / "root_velocity.npy"
    data = bytearray(f.read_bytes())
    data[-1] ^= 0x01
    f.write_bytes(bytes(data))
    assert main(["info", str(out)]) == 1
    assert "root_velocity.npy" in capsys.readouterr().err


def test_cli_build_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["build-db", str(tmp_path / "db"), str(tmp_path / "nothing-here"), "-q"]) == 1
    assert "no such file or folder" in capsys.readouterr().err


def _amc_frame_count(path: Path) -> int:
    text = path.read_bytes().decode("latin-1")
    return len(re.findall(r"^\s*\d+\s*$", text, flags=re.M))


@pytest.mark.slow
def test_build_real_hdm05(hdm05_dir: Path, tmp_path: Path) -> None:
    db = build_database([hdm05_dir], tmp_path / "hdm05", jobs=2)
    amcs = sorted(hdm05_dir.rglob("*.amc"))
    assert len(db.clips) == len(amcs) == 189
    assert db.performers == ["bd", "bk", "dg"]
    assert len(db.motion_classes) == 11
    by_name = {c.name: c for c in db.clips}
    for amc in amcs:
        clip = by_name[amc.stem]
        assert clip.length == _expected_frames(_amc_frame_count(amc)), amc.name
        assert clip.motion_class == amc.parent.name
        assert clip.performer == amc.stem.split("_")[1]
    # every class by every performer
    pairs = {(c.performer, c.motion_class) for c in db.clips}
    assert len(pairs) == 33
    reopened = MotionDatabase.open(db.path, verify=True)
    assert reopened.n_frames == db.n_frames
    np.testing.assert_array_equal(reopened.rotations[::97], db.rotations[::97])
    acc = np.linalg.norm(db.accelerations, axis=-1)
    assert np.isfinite(acc).all() and 8.0 < float(np.median(acc)) < 12.0
