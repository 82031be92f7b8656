"""ASF/AMC reader on real HDM05 files and the CMU archive.

Geometric checks use the first frame of takes whose performers start
standing; the bounds were measured on the data (feet are the lowest points,
0–5 cm above the floor, heads 1.59–1.79 m above the feet in ``squat1Reps``).
"""

from __future__ import annotations

import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from sparsemocap.asf_amc import INCH, read_amc, read_amc_frames, read_asf
from sparsemocap.errors import MocapFormatError
from sparsemocap.forward_kinematics import motion_positions

CLASSES = [
    "depositFloorR",
    "elbowToKnee1RepsLelbowStart",
    "grabHighR",
    "hopBothLegs1hops",
    "jogLeftCircle4StepsRstart",
    "kickLFront1Reps",
    "lieDownFloor",
    "rotateArmsBothBackward1Reps",
    "sneak2StepsLStart",
    "squat1Reps",
    "throwBasketball",
]
FEET = ("ltoes_end", "rtoes_end", "ltoes", "rtoes", "lfoot", "rfoot")


def frame_lines(data: bytes) -> list[int]:
    """The frame numbers written in an AMC file (counted independently)."""
    return [int(ln) for ln in data.splitlines() if ln.strip().isdigit()]


@pytest.fixture(scope="module")
def asfs(hdm05_dir: Path) -> dict:
    return {p.stem[4:]: read_asf(p) for p in sorted((hdm05_dir / "asf").glob("*.asf"))}


def takes(hdm05_dir: Path, cls: str) -> list[Path]:
    return sorted((hdm05_dir / "amc" / cls).glob("*.amc"))


def first_frame_positions(path: Path, asfs: dict) -> tuple[np.ndarray, object]:
    m = read_amc(path, asfs[path.name[4:6]])
    return motion_positions(m.slice(0, 1)).positions[0], m.skeleton


def test_every_hdm05_asf(asfs: dict) -> None:
    assert sorted(asfs) == ["bd", "bk", "dg"]
    femur = {"bd": (0.40, 0.45), "bk": (0.40, 0.45), "dg": (0.36, 0.40)}  # dg is short-legged
    for who, asf in asfs.items():
        sk = asf.skeleton
        assert sk.n_nodes == 38 and sk.names[0] == "root"
        assert asf.length_scale == pytest.approx(0.056444, abs=1e-6)
        assert asf.angle_unit == "deg" and asf.root.order == ("tx", "ty", "tz", "rx", "ry", "rz")
        for side in "lr":
            # the femur ends where the tibia starts
            length = sk.bone_lengths()[sk.index(f"{side}tibia")]
            assert femur[who][0] < length < femur[who][1], (who, side, length)
            assert length == pytest.approx(asf.bones[f"{side}femur"].length)
        assert {n for n, e in zip(sk.names, sk.is_end) if e} == {
            "ltoes_end",
            "rtoes_end",
            "head_end",
            "lfingers_end",
            "lthumb_end",
            "rfingers_end",
            "rthumb_end",
        }
        assert sk.dofs[sk.index("lhipjoint")] == ()
        assert sk.dofs[sk.index("lfoot")] == ("rx", "rz")
    # HDM_bd's lfemur is 7.34031 ASF units
    bd = asfs["bd"].skeleton
    assert bd.bone_lengths()[bd.index("ltibia")] == pytest.approx(7.34031 * INCH / 0.45)


@pytest.mark.parametrize("cls", CLASSES)
def test_hdm05_takes_of_each_class(hdm05_dir: Path, asfs: dict, cls: str) -> None:
    paths = takes(hdm05_dir, cls)
    assert paths
    for who in ("bd", "bk", "dg"):
        path = next(p for p in paths if p.name.startswith(f"HDM_{who}_"))
        m = read_amc(path, asfs[who])
        numbers = frame_lines(path.read_bytes())
        assert m.n_frames == len(numbers) > 0
        assert read_amc_frames(path, asfs[who]).first_frame == numbers[0] == 1
        assert m.fps == 120.0 and m.name == path.stem and m.source == str(path)
        assert m.performer == "" and m.motion_class == ""
        np.testing.assert_allclose(np.linalg.norm(m.rotations, axis=2), 1.0, atol=1e-12)
        assert np.all(np.isfinite(m.root_translation))


@pytest.mark.parametrize("cls", ["squat1Reps", "hopBothLegs1hops"])
def test_standing_first_frames(hdm05_dir: Path, asfs: dict, cls: str) -> None:
    head_range = (1.5, 1.9) if cls == "squat1Reps" else (1.3, 1.9)  # hops start crouched
    for path in takes(hdm05_dir, cls)[::3]:
        pos, sk = first_frame_positions(path, asfs)
        y = pos[:, 1]
        feet = y[[sk.index(n) for n in FEET]].min()
        assert feet - y.min() < 0.02, path.name  # a foot is the lowest point
        if cls == "squat1Reps":
            assert -0.03 < y.min() < 0.08, path.name  # standing on the floor
        head = y[sk.index("head_end")] - feet
        assert head_range[0] < head < head_range[1], (path.name, head)


def test_arms_hang_or_reach_forward(hdm05_dir: Path, asfs: dict) -> None:
    """The bone-axis convention decides where arms point: hanging at rest,
    stretched forward at the start of a squat (the other reading puts them
    behind the back)."""

    def arms(cls: str) -> np.ndarray:
        out = []
        for path in takes(hdm05_dir, cls):
            pos, sk = first_frame_positions(path, asfs)
            lateral = pos[sk.index("lfemur")] - pos[sk.index("rfemur")]
            lateral[1] = 0.0
            forward = np.cross(lateral / np.linalg.norm(lateral), [0.0, 1.0, 0.0])
            for side in "lr":
                arm = pos[sk.index(f"{side}wrist")] - pos[sk.index(f"{side}humerus")]
                out.append((-arm[1], arm @ forward))
        return np.median(out, axis=0)

    for cls in ("depositFloorR", "grabHighR", "sneak2StepsLStart"):
        drop, ahead = arms(cls)
        assert drop > 0.35 and abs(ahead) < 0.15, (cls, drop, ahead)
    drop, ahead = arms("squat1Reps")
    assert ahead > 0.3 and abs(drop) < 0.15, (drop, ahead)


def test_latin1_comment(hdm05_dir: Path, asfs: dict) -> None:
    path = takes(hdm05_dir, "squat1Reps")[0]
    data = path.read_bytes()
    with pytest.raises(UnicodeDecodeError):
        data.decode("utf-8")
    assert read_amc(path, asfs[path.name[4:6]]).n_frames == len(frame_lines(data))


def test_line_endings_of_a_real_file(hdm05_dir: Path, asfs: dict, tmp_path: Path) -> None:
    path = takes(hdm05_dir, "kickLFront1Reps")[0]
    asf = asfs[path.name[4:6]]
    ref = read_amc(path, asf)
    lines = path.read_bytes().splitlines()  # the HDM05 file mixes LF and CRLF
    for name, sep in (("crlf", b"\r\n"), ("lf", b"\n"), ("cr", b"\r")):
        copy = tmp_path / f"{name}.amc"
        copy.write_bytes(sep.join(lines) + sep)
        m = read_amc(copy, asf, fps=120.0)
        np.testing.assert_array_equal(m.rotations, ref.rotations)
        np.testing.assert_array_equal(m.root_translation, ref.root_translation)


def test_real_file_truncated_mid_frame(hdm05_dir: Path, asfs: dict, tmp_path: Path) -> None:
    path = takes(hdm05_dir, "grabHighR")[0]
    lines = path.read_bytes().splitlines()
    cut = tmp_path / "cut.amc"
    cut.write_bytes(b"\n".join(lines[:-5]) + b"\n")
    with pytest.raises(MocapFormatError, match="lacks bones") as info:
        read_amc(cut, asfs[path.name[4:6]])
    last_frame_line = max(k for k, ln in enumerate(lines[:-5], 1) if ln.strip().isdigit())
    assert info.value.line == last_frame_line


@pytest.mark.slow
def test_all_hdm05_quickly(hdm05_dir: Path, asfs: dict) -> None:
    paths = sorted((hdm05_dir / "amc").glob("*/*.amc"))
    assert len(paths) == 189
    start = time.process_time()
    total = sum(read_amc(p, asfs[p.name[4:6]]).n_frames for p in paths)
    cpu = time.process_time() - start
    assert total == 45030  # as stated in SOURCES.md
    assert cpu < 30.0, f"reading HDM05 took {cpu:.1f} s of CPU"


# --------------------------------------------------------------------------
# CMU archive


@pytest.fixture(scope="module")
def cmu_dir(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    archive = data_dir / "archives" / "cmu-asfamc.tar.zst"
    if not archive.is_file():
        pytest.skip(f"{archive} not found")
    if shutil.which("zstd") is None or shutil.which("tar") is None:
        pytest.skip("zstd and tar are needed to unpack the CMU archive")
    out = tmp_path_factory.mktemp("cmu")
    subprocess.run(f"zstd -dc '{archive}' | tar x -C '{out}'", shell=True, check=True)
    return out / "cmu"


def asf_for(amc: Path) -> Path:
    """The ASF beside a CMU take whose stem prefixes the take's
    (``02.asf`` for ``02_01.amc``, ``charleston.asf`` for ``charleston1.amc``)."""
    found = [a for a in amc.parent.glob("*.asf") if amc.stem.startswith(a.stem)]
    assert len(found) == 1, amc
    return found[0]


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_cmu_archive_every_take(cmu_dir: Path) -> None:
    amcs = sorted(cmu_dir.rglob("*.amc"))
    assert len(amcs) == 98
    skeletons = {a: read_asf(a) for a in sorted(cmu_dir.rglob("*.asf"))}
    assert len(skeletons) == 26  # 21 different skeletons, some in two copies
    offsets, crlf = [], 0
    for path in amcs:
        asf = skeletons[asf_for(path)]
        data = path.read_bytes()
        crlf += b"\r\n" in data
        numbers = frame_lines(data)
        m = read_amc(path, asf)
        assert m.n_frames == len(numbers), path
        assert m.fps == 120.0, path  # "35_30" is trial 30, not 30 fps
        if numbers[0] != 1 or len(offsets) % 10 == 0:  # trimmed takes, and some others
            assert read_amc_frames(path, asf).first_frame == numbers[0], path
        offsets.append(numbers[0])
        sk = asf.skeleton
        femur = sk.bone_lengths()[sk.index("ltibia")]
        assert 0.3 < femur < 0.55, (path, femur)
        # the root stays within a few metres of the origin, in metres
        assert np.abs(m.root_translation).max() < 20.0, path
    assert crlf > 0
    assert sum(o != 1 for o in offsets) >= 10  # trimmed takes
    assert max(offsets) == 160
