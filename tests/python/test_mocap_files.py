"""File discovery, ASF pairing and labels from file names or a labels CSV."""

from __future__ import annotations

from pathlib import Path

import pytest
from mocap_fixtures import write_amc, write_asf

from sparsemocap.errors import MocapFormatError, SparsemocapError
from sparsemocap.mocap_files import discover, find_asf, labels_from_name, load_motion, read_labels


@pytest.mark.parametrize(
    "name, expected",
    [
        ("HDM_bd_squat1Reps_001_120.amc", ("bd", "squat1Reps")),
        ("HDM_dg_06-03_03_120.amc", ("dg", "06-03")),
        ("07_05.amc", ("07", "")),
        ("dataset-2_walk-turn-left_feminine_023.bvh", ("", "walk-turn-left")),
        ("something.bvh", ("", "")),
    ],
)
def test_labels_from_name(name: str, expected: tuple[str, str]) -> None:
    assert labels_from_name(name) == expected


def test_cmu_layout_asf_in_the_same_folder(tmp_path: Path) -> None:
    subject = tmp_path / "subjects" / "07"
    subject.mkdir(parents=True)
    write_asf(subject / "07.asf")
    amc = write_amc(subject / "07_05.amc", n_frames=20)
    assert find_asf(amc) == subject / "07.asf"
    motion = load_motion(amc)
    assert motion.performer == "07" and motion.fps == 120.0 and motion.n_frames == 20


def test_hdm05_layout_asf_beside_an_ancestor(tmp_path: Path) -> None:
    (tmp_path / "asf").mkdir()
    (tmp_path / "amc" / "walk").mkdir(parents=True)
    write_asf(tmp_path / "asf" / "HDM_xy.asf")
    amc = write_amc(tmp_path / "amc" / "walk" / "HDM_xy_walk_001_120.amc", n_frames=10)
    assert find_asf(amc) == tmp_path / "asf" / "HDM_xy.asf"
    (entry,) = discover([tmp_path])
    assert (entry.performer, entry.motion_class, entry.kind) == ("xy", "walk", "amc")


def test_missing_or_unnamed_asf_is_reported(tmp_path: Path) -> None:
    lonely = write_amc(tmp_path / "HDM_zz_walk_001_120.amc", n_frames=5)
    with pytest.raises(MocapFormatError, match="HDM_zz.asf not found"):
        find_asf(lonely)
    odd = write_amc(tmp_path / "take.amc", n_frames=5)
    with pytest.raises(MocapFormatError, match="give it with --asf"):
        find_asf(odd)
    write_asf(tmp_path / "any.asf")
    assert load_motion(odd, asf=tmp_path / "any.asf").n_frames == 5


def test_labels_csv_overrides_names(tmp_path: Path) -> None:
    write_asf(tmp_path / "07.asf")
    write_amc(tmp_path / "07_05.amc", n_frames=5)
    labels = tmp_path / "labels.csv"
    labels.write_text("file,performer,class\n07_05,alice,walk\n", encoding="utf-8")
    (entry,) = discover([tmp_path], labels=labels)
    assert (entry.performer, entry.motion_class) == ("alice", "walk")
    labels.write_text("file,who\n07_05,alice\n", encoding="utf-8")
    with pytest.raises(MocapFormatError, match="lacks column"):
        read_labels(labels)


def test_bad_inputs(tmp_path: Path) -> None:
    with pytest.raises(SparsemocapError, match="no such file or folder"):
        discover([tmp_path / "absent"])
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(SparsemocapError, match="not a mocap file"):
        discover([tmp_path / "notes.txt"])
