"""ASF/AMC reader on hand-written fixtures: geometry computed by hand, every
error case with its line, line endings, and truncation/mutation fuzzing.

Real HDM05 and CMU files are tested in ``test_asf_amc_real.py``.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from sparsemocap.asf_amc import (
    INCH,
    _euler_quaternions,
    fps_from_name,
    read_amc,
    read_amc_frames,
    read_asf,
    read_asf_amc,
)
from sparsemocap.errors import MocapFormatError
from sparsemocap.forward_kinematics import motion_positions
from sparsemocap.skeleton import Motion

# One ASF unit is INCH / length metres: length 0.0254 makes it one metre, so
# the expected positions below are plain numbers.
TINY_ASF = """\
# a two-bone chain: root -> a (up, 1 m) -> b (along +x, 2 m)
:version 1.10
:name tiny
:units
  mass 1.0
  length 0.0254
  angle deg
:documentation
  written by hand for the tests
  over two lines
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name a
     direction 0 1 0
     length 1
     axis 0 0 0 XYZ
    dof rx ry rz
    limits (-180.0 180.0)
           (-180.0 180.0)
           (-180.0 180.0)
  end
  begin
     id 2
     name b
     direction 1 0 0
     length 2
     axis 0 0 90 XYZ
    dof rx
    limits (-180.0 180.0)
  end
:hierarchy
  begin
    root a
    a b
  end
"""

# line numbers are used by the error tests: 4 = first frame number
TINY_AMC_LINES = [
    "#!OML:ASF C:\\f\u00fcr tests\\tiny.asf",  # a Latin-1 byte, as in HDM05
    ":FULLY-SPECIFIED",
    ":DEGREES",
    "1",
    "root 1 2 3 0 0 0",
    "a 0 0 90",
    "b 90",
    "2",
    "root 0 0 0 0 0 0",
    "a 90 0 90",
    "b 0",
]


def write(path: Path, text: str | list[str], newline: str = "\n") -> Path:
    if isinstance(text, list):
        text = "\n".join(text) + "\n"
    path.write_bytes(text.replace("\n", newline).encode("latin-1"))
    return path


def positions(motion: Motion) -> np.ndarray:
    """Global node positions ``[T, J, 3]`` by the package's FK."""
    return motion_positions(motion).positions


@pytest.fixture
def tiny(tmp_path: Path) -> tuple[Path, Path]:
    return write(tmp_path / "tiny.asf", TINY_ASF), write(tmp_path / "tiny.amc", TINY_AMC_LINES)


def amc_error(tmp_path: Path, lines: list[str], asf_text: str = TINY_ASF) -> MocapFormatError:
    asf = read_asf(write(tmp_path / "e.asf", asf_text))
    path = write(tmp_path / "e.amc", lines)
    with pytest.raises(MocapFormatError) as info:
        read_amc(path, asf)
    assert info.value.path == str(path)
    assert str(info.value).startswith(str(path))
    return info.value


def asf_error(tmp_path: Path, text: str) -> MocapFormatError:
    path = write(tmp_path / "e.asf", text)
    with pytest.raises(MocapFormatError) as info:
        read_asf(path)
    assert info.value.path == str(path)
    return info.value


def line_of(text: str, needle: str, nth: int = 0) -> int:
    hits = [k for k, ln in enumerate(text.splitlines(), 1) if ln.strip() == needle]
    return hits[nth]


# --------------------------------------------------------------------------
# geometry by hand


def test_tiny_skeleton(tiny: tuple[Path, Path]) -> None:
    asf = read_asf(tiny[0])
    sk = asf.skeleton
    assert sk.names == ("root", "a", "b", "b_end")
    assert sk.parents.tolist() == [-1, 0, 1, 2]
    # a starts at the root; b at the end of a; b_end at the end of b
    np.testing.assert_allclose(sk.offsets, [[0, 0, 0], [0, 0, 0], [0, 1, 0], [2, 0, 0]], atol=1e-12)
    assert sk.is_end.tolist() == [False, False, False, True]
    assert sk.rotation_orders == ("ZXY", "ZXY", "ZXY", "")
    assert sk.dofs == (("tx", "ty", "tz", "rx", "ry", "rz"), ("rx", "ry", "rz"), ("rx",), ())
    assert sk.name == "tiny"
    np.testing.assert_allclose(
        sk.bone_axes[2], Rotation.from_euler("z", 90, degrees=True).as_quat(), atol=1e-12
    )
    np.testing.assert_allclose(sk.bone_axes[[0, 1, 3]], [[0, 0, 0, 1]] * 3, atol=1e-12)
    assert asf.length_scale == pytest.approx(1.0)
    assert asf.angle_unit == "deg"
    assert asf.version == "1.10"
    assert asf.bones["a"].limits == ((-180.0, 180.0),) * 3
    assert asf.bones["b"].id == 2
    assert asf.channels("root") == ("tx", "ty", "tz", "rx", "ry", "rz")
    assert dict(asf.hierarchy) == {"root": ("a",), "a": ("b",)}


def test_tiny_motion_positions_by_hand(tiny: tuple[Path, Path]) -> None:
    m = read_asf_amc(tiny[1], tiny[0])
    assert m.n_frames == 2 and m.fps == 120.0
    assert m.name == "tiny" and m.source == str(tiny[1])
    assert m.performer == "" and m.motion_class == ""
    np.testing.assert_allclose(np.linalg.norm(m.rotations, axis=2), 1.0)
    p = positions(m)
    # frame 1: root at (1,2,3); a: rz 90 turns the up bone to -x, so b
    # starts at (0,2,3); b: C = Rz90 makes "rx 90" a turn about world y,
    # so b (along +x) becomes Rz90·Ry90·(2,0,0) = (0,0,-2).
    np.testing.assert_allclose(p[0], [[1, 2, 3], [1, 2, 3], [0, 2, 3], [0, 2, 1]], atol=1e-12)
    # frame 2: a has rx 90 then rz 90 (x applied first): up -> +z -> +z;
    # b has no own rotation: (2,0,0) -> Rx90 -> (2,0,0) -> Rz90 -> (0,2,0).
    np.testing.assert_allclose(p[1], [[0, 0, 0], [0, 0, 0], [0, 0, 1], [0, 2, 1]], atol=1e-12)
    # node rotation of b is C·M·C⁻¹ = Ry(90)
    np.testing.assert_allclose(
        Rotation.from_quat(m.rotations[0, 2]).as_matrix(),
        Rotation.from_euler("y", 90, degrees=True).as_matrix(),
        atol=1e-12,
    )


def test_dof_order_is_order_of_application(tmp_path: Path) -> None:
    asf_text = TINY_ASF.replace("dof rx ry rz", "dof rz rx").replace(
        "    limits (-180.0 180.0)\n           (-180.0 180.0)\n           (-180.0 180.0)\n",
        "    limits (-180.0 180.0) (-180.0 180.0)\n",
    )
    asf = read_asf(write(tmp_path / "o.asf", asf_text))
    assert asf.bones["a"].dofs == ("rz", "rx")
    amc = write(tmp_path / "o.amc", ["1", "root 0 0 0 0 0 0", "a 90 90", "b 0"])
    p = positions(read_amc(amc, asf))
    # rz 90 first: up -> -x; then rx 90 leaves -x alone
    np.testing.assert_allclose(p[0, 2], [-1, 0, 0], atol=1e-12)


def test_axis_values_are_xyz_whatever_the_order(tmp_path: Path) -> None:
    asf = read_asf(write(tmp_path / "x.asf", TINY_ASF.replace("axis 0 0 90 XYZ", "axis 0 0 90 ZYX")))
    np.testing.assert_allclose(
        asf.bones["b"].axis_matrix, Rotation.from_euler("z", 90, degrees=True).as_matrix(), atol=1e-12
    )
    asf = read_asf(write(tmp_path / "y.asf", TINY_ASF.replace("axis 0 0 90 XYZ", "axis 90 0 90 ZYX")))
    # Z first, then X (fixed axes): Rx(90)·Rz(90)
    expect = Rotation.from_euler("zyx", [90, 0, 90], degrees=True).as_matrix()
    np.testing.assert_allclose(asf.bones["b"].axis_matrix, expect, atol=1e-12)


def test_root_order_and_orientation(tmp_path: Path) -> None:
    text = (
        TINY_ASF.replace("order TX TY TZ RX RY RZ", "order RZ TX RY TY RX TZ")
        .replace("orientation 0 0 0", "orientation 0 90 0")
        .replace("position 0 0 0", "position 10 0 0")
    )
    asf = read_asf(write(tmp_path / "r.asf", text))
    assert asf.root.order == ("rz", "tx", "ry", "ty", "rx", "tz")
    amc = write(tmp_path / "r.amc", ["1", "root 90 1 0 2 0 3", "a 0 0 0", "b 0"])
    m = read_amc(amc, asf)
    # translation = AMC values (TX=1, TY=2, TZ=3) plus the root position
    np.testing.assert_allclose(m.root_translation[0], [11, 2, 3])
    # M = Rz(90) (no other rotation), C = Ry(90): C·M·C⁻¹ = rotation by 90
    # about Ry(90)·z = +x
    np.testing.assert_allclose(
        Rotation.from_quat(m.rotations[0, 0]).as_matrix(),
        Rotation.from_euler("x", 90, degrees=True).as_matrix(),
        atol=1e-12,
    )


def test_radians_and_length_units(tmp_path: Path) -> None:
    text = (
        TINY_ASF.replace("length 0.0254", "length 0.45")
        .replace("angle deg", "angle rad")
        .replace("axis 0 0 90 XYZ", f"axis 0 0 {math.pi / 2!r} XYZ")
    )
    asf = read_asf(write(tmp_path / "u.asf", text))
    assert asf.length_scale == pytest.approx(0.056444, abs=1e-6)
    assert asf.bones["b"].length == pytest.approx(2 * INCH / 0.45)
    lines = [ln.replace("90", repr(math.pi / 2)) for ln in TINY_AMC_LINES if ln != ":DEGREES"]
    m = read_amc(write(tmp_path / "u.amc", lines), asf)  # no :DEGREES: the ASF's rad applies
    expect = read_asf_amc(write(tmp_path / "d.amc", TINY_AMC_LINES), write(tmp_path / "d.asf", TINY_ASF))
    np.testing.assert_allclose(positions(m), positions(expect) * INCH / 0.45, atol=1e-12)
    explicit = [
        ":RADIANS" if ln == ":DEGREES" else ln.replace("90", repr(math.pi / 2)) for ln in TINY_AMC_LINES
    ]
    m2 = read_amc(write(tmp_path / "r.amc", explicit), read_asf(write(tmp_path / "r.asf", TINY_ASF)))
    np.testing.assert_allclose(positions(m2), positions(expect), atol=1e-12)


def test_euler_quaternions_match_scipy() -> None:
    rng = np.random.default_rng(0)
    angles = rng.normal(scale=3.0, size=(500, 3))
    for seq in ("xyz", "xzy", "yxz", "yzx", "zxy", "zyx"):
        ours = _euler_quaternions(seq, angles)
        ref = Rotation.from_euler(seq, angles).as_quat()
        # same rotation (a quaternion and its negation are the same rotation)
        np.testing.assert_allclose(np.abs(np.sum(ours * ref, axis=1)), 1.0, atol=1e-12)


def test_missing_bones_identity_and_partial_frames(tmp_path: Path) -> None:
    asf = read_asf(write(tmp_path / "m.asf", TINY_ASF))
    # b never appears: identity everywhere
    m = read_amc(
        write(tmp_path / "m1.amc", ["1", "root 0 0 0 0 0 0", "a 0 0 90", "2", "root 0 0 0 0 0 0", "a 0 0 0"]),
        asf,
    )
    np.testing.assert_allclose(m.rotations[:, 2], [[0, 0, 0, 1]] * 2)
    # not fully specified: b missing from a middle frame -> identity there
    path = write(
        tmp_path / "m2.amc",
        [
            "1",
            "root 0 0 0 0 0 0",
            "a 0 0 0",
            "b 90",
            "2",
            "root 0 0 0 0 0 0",
            "a 0 0 0",
            "3",
            "root 0 0 0 0 0 0",
            "a 0 0 0",
            "b 90",
        ],
    )
    frames = read_amc_frames(path, asf)
    assert frames.present["b"].tolist() == [True, False, True]
    assert not frames.fully_specified
    m = read_amc(path, asf)
    np.testing.assert_allclose(m.rotations[1, 2], [0, 0, 0, 1])
    assert abs(m.rotations[0, 2, 3]) < 0.99


def test_fps_and_name(tmp_path: Path) -> None:
    asf_path = write(tmp_path / "t.asf", TINY_ASF)
    amc = write(tmp_path / "HDM_xx_walk_001_60.amc", TINY_AMC_LINES)
    assert read_asf_amc(amc, asf_path).fps == 60.0
    assert read_asf_amc(amc, asf_path, fps=25).fps == 25.0
    assert read_asf_amc(amc, asf_path).name == "HDM_xx_walk_001_60"
    assert fps_from_name("HDM_bd_squat1Reps_001_120") == 120.0
    assert fps_from_name("HDM_dg_06-03_03_120") == 120.0
    assert fps_from_name("02_01") is None  # CMU subject_trial
    assert fps_from_name("35_30") is None
    assert fps_from_name("lambada") is None
    assert fps_from_name("x_0") is None


@pytest.mark.parametrize(
    ("name", "fps", "pattern"),
    [
        (
            "HDM_xx_walk_001_99999999.amc",
            None,
            r"frame rate \(from the file name\): 99999999.0 Hz is outside",
        ),
        (
            "HDM_xx_walk_001_120.amc",
            1e7,
            r"frame rate \(given\): 10000000.0 Hz is outside the supported 1-10000",
        ),
        ("HDM_xx_walk_001_120.amc", 0.5, "outside the supported"),
        ("HDM_xx_walk_001_120.amc", 0.0, "outside the supported"),
        ("HDM_xx_walk_001_120.amc", -30.0, "outside the supported"),
        ("HDM_xx_walk_001_120.amc", float("nan"), "outside the supported"),
    ],
)
def test_absurd_frame_rate_refused(tmp_path: Path, name: str, fps: float | None, pattern: str) -> None:
    """Issue 13, item 2: an AMC at an absurd rate is refused, naming the file."""
    asf = read_asf(write(tmp_path / "t.asf", TINY_ASF))
    amc = write(tmp_path / name, TINY_AMC_LINES)
    with pytest.raises(MocapFormatError, match=pattern) as info:
        read_amc(amc, asf, fps=fps)
    assert str(info.value).startswith(f"{amc}: ")


def test_first_frame_number_kept(tmp_path: Path) -> None:
    lines = [ln if ln not in ("1", "2") else str(int(ln) + 97) for ln in TINY_AMC_LINES]
    frames = read_amc_frames(write(tmp_path / "f.amc", lines), read_asf(write(tmp_path / "f.asf", TINY_ASF)))
    assert frames.first_frame == 98 and frames.n_frames == 2


@pytest.mark.parametrize("newline", ["\n", "\r\n", "\r"])
def test_line_endings(tmp_path: Path, newline: str) -> None:
    ref = read_asf_amc(write(tmp_path / "a.amc", TINY_AMC_LINES), write(tmp_path / "a.asf", TINY_ASF))
    m = read_asf_amc(
        write(tmp_path / "b.amc", TINY_AMC_LINES, newline), write(tmp_path / "b.asf", TINY_ASF, newline)
    )
    np.testing.assert_array_equal(m.rotations, ref.rotations)
    np.testing.assert_array_equal(m.root_translation, ref.root_translation)


def test_asf_spec_liberties(tmp_path: Path) -> None:
    """Units on one line, trailing comments, commas as blanks, no dof,
    bodymass, translation and length dofs declared."""
    text = (
        TINY_ASF.replace(
            ":units\n  mass 1.0\n  length 0.0254\n  angle deg\n", ":units mass 1.0 length 0.0254 angle deg\n"
        )
        .replace("length 2\n", "length 2   # metres here\n     bodymass 3.5\n")
        .replace("limits (-180.0 180.0)\n  end", "limits (-180.0, 180.0) (-inf inf)\n  end")
        .replace("    dof rx\n", "    dof rx l\n")
    )
    asf = read_asf(write(tmp_path / "l.asf", text))
    assert asf.bones["b"].dofs == ("rx", "l")
    assert asf.bones["b"].limits == ((-180.0, 180.0), (-math.inf, math.inf))
    assert asf.skeleton.bone_lengths()[3] == pytest.approx(2.0)
    # animating the length channel is refused, naming the AMC line
    err = amc_error(tmp_path, ["1", "root 0 0 0 0 0 0", "a 0 0 0", "b 0 1"], text)
    assert err.line == 4 and "only rotations" in err.reason
    # a bone without dof
    asf = read_asf(write(tmp_path / "n.asf", TINY_ASF.replace("    dof rx\n    limits (-180.0 180.0)\n", "")))
    assert asf.bones["b"].dofs == ()
    m = read_amc(write(tmp_path / "n.amc", ["1", "root 0 0 0 0 0 0", "a 0 0 0", "b"]), asf)
    np.testing.assert_allclose(m.rotations[0, 2], [0, 0, 0, 1])


# --------------------------------------------------------------------------
# AMC errors, each with its line


def replaced(k: int, new: str | None) -> list[str]:
    """TINY_AMC_LINES with line ``k`` (1-based) replaced (None: removed)."""
    lines = list(TINY_AMC_LINES)
    if new is None:
        del lines[k - 1]
    else:
        lines[k - 1] = new
    return lines


AMC_CASES = [
    (replaced(6, "a 0 0"), 6, "has 2 values, expected 3"),
    (replaced(7, "b 90 1"), 7, "has 2 values, expected 1"),
    (replaced(10, "a nan 0 90"), 10, "not a finite number"),
    (replaced(10, "a 0 -inf 90"), 10, "not a finite number"),
    (replaced(10, "a 0 1e999 90"), 10, "not a finite number"),
    (replaced(6, "a 0 x 90"), 6, "'x' is not a number"),
    (replaced(6, "a 0 1_0 90"), 6, "is not a number"),
    (replaced(6, "a 0 0x10 90"), 6, "is not a number"),
    (replaced(7, "c 90"), 7, "unknown bone 'c'"),
    (replaced(7, "a 1 2 3"), 7, "repeated in frame 1"),
    (replaced(8, "3"), 8, "frame number 3 follows 1"),
    (replaced(8, "1"), 8, "frame number 1 follows 1"),
    (replaced(8, "2 x"), 8, "only the frame number"),
    (replaced(9, None), 8, "frame 2 has no root line"),
    (replaced(4, "a 0 0 0"), 4, "before the first frame"),
    (replaced(8, ":DEGREES"), 8, "after the first frame"),
    (replaced(2, ":POSITIONS"), 2, "unknown keyword"),
    (replaced(2, ":RADIANS"), 3, "both :DEGREES and :RADIANS"),
    (replaced(2, ":FULLY-SPECIFIED yes"), 2, "unexpected tokens"),
    (TINY_AMC_LINES[:-1], 8, r"frame 2 lacks bones b \(the file is :FULLY-SPECIFIED\)"),
    (TINY_AMC_LINES[:-1] + ["b"], 11, "has 0 values"),
    (TINY_AMC_LINES + ["3"], 12, "frame 3 has no root line"),
    (TINY_AMC_LINES + ["3", "root 0 0 0 0 0 0", "a 0 0 0"], 12, "frame 3 lacks bones b"),
    (TINY_AMC_LINES[:3], 3, "no frames"),
    # a bone frame 1 does not have, in a :FULLY-SPECIFIED file
    (replaced(7, None) + ["b 0"], 10, "not in the first frame"),
    # errors come in file order: the bad number before the frame gap
    (replaced(6, "a nan 0 0")[:7] + ["5"], 6, "not a finite number"),
]


@pytest.mark.parametrize(
    "lines, line, match", AMC_CASES, ids=[f"{k}-{c[2][:30]}" for k, c in enumerate(AMC_CASES)]
)
def test_amc_errors(tmp_path: Path, lines: list[str], line: int, match: str) -> None:
    err = amc_error(tmp_path, lines)
    assert err.line == line, str(err)
    assert re.search(match, err.reason), str(err)
    assert str(err).startswith(f"{err.path}:{line}: ")


def test_amc_truncated_final_frame_not_fully_specified(tmp_path: Path) -> None:
    lines = [ln for ln in TINY_AMC_LINES if ln != ":FULLY-SPECIFIED"]
    err = amc_error(tmp_path, lines[:-1])
    assert err.line == 7 and "lacks bones b (truncated file?)" in err.reason


def test_amc_empty_and_comment_only(tmp_path: Path) -> None:
    asf = read_asf(write(tmp_path / "t.asf", TINY_ASF))
    (tmp_path / "empty.amc").write_bytes(b"")
    with pytest.raises(MocapFormatError, match="file is empty") as info:
        read_amc(tmp_path / "empty.amc", asf)
    assert info.value.line is None
    (tmp_path / "c.amc").write_bytes(b"# only a comment\n\n")
    with pytest.raises(MocapFormatError, match="no frames"):
        read_amc(tmp_path / "c.amc", asf)


# --------------------------------------------------------------------------
# ASF errors, each with its line


def _drop(text: str, needle: str, nth: int = 0) -> str:
    lines = text.splitlines()
    del lines[line_of(text, needle, nth) - 1]
    return "\n".join(lines) + "\n"


def _sub(text: str, old: str, new: str) -> str:
    assert text.count(old) == 1, old
    return text.replace(old, new)


ASF_CASES = [
    # (mutated text, needle whose line is expected in the original/mutated text, match)
    (_drop(TINY_ASF, "begin", 1), ("id 2", 0), "expected 'begin'"),
    (_drop(TINY_ASF, "end", 0), ("begin", 1), "missing 'end'"),
    (_drop(TINY_ASF, "end", 1), ("limits (-180.0 180.0)", 1), "has no 'end'"),
    (_sub(TINY_ASF, ":documentation", ":notes"), (":notes", 0), "unknown section ':notes'"),
    (TINY_ASF + ":name again\n", (":name again", 0), "repeated"),
    (_sub(TINY_ASF, "     id 2\n", "     id 2\n     colour red\n"), ("colour red", 0), "unknown bone entry"),
    (_sub(TINY_ASF, "    a b\n", "    a c\n"), ("a c", 0), "unknown bone 'c'"),
    (_sub(TINY_ASF, "    root a\n", "    zz a\n"), ("zz a", 0), "unknown bone 'zz'"),
    (_sub(TINY_ASF, "    root a\n    a b\n", "    a b\n    b a\n"), ("b a", 0), "cycle: a -> b -> a"),
    (_sub(TINY_ASF, "    a b\n", "    root b\n    a b\n"), ("a b", 0), "already has a parent"),
    (_sub(TINY_ASF, "    a b\n", ""), ("begin", 1), "'b' is not attached"),
    (_sub(TINY_ASF, "    root a\n", "    root root\n"), ("root root", 0), "cannot be a child"),
    (_sub(TINY_ASF, "dof rx\n", "dof rw\n"), ("dof rw", 0), "bad dof list"),
    (_sub(TINY_ASF, "dof rx\n", "dof rx rx\n"), ("dof rx rx", 0), "bad dof list"),
    (
        _sub(TINY_ASF, "    limits (-180.0 180.0)\n  end", "    limits (-180.0 180.0) (0 1)\n  end"),
        ("limits (-180.0 180.0) (0 1)", 0),
        "2 limits for 1 dofs",
    ),
    (
        _sub(TINY_ASF, "    limits (-180.0 180.0)\n  end", "    limits (-180.0 180.0\n  end"),
        ("limits (-180.0 180.0", 0),
        r"'\(low high\)' pairs",
    ),
    (
        _sub(TINY_ASF, "    limits (-180.0 180.0)\n  end", "    limits (10 -10)\n  end"),
        ("limits (10 -10)", 0),
        "low > high",
    ),
    (_sub(TINY_ASF, "direction 1 0 0", "direction 1 0"), ("direction 1 0", 0), "needs 3 numbers"),
    (_sub(TINY_ASF, "direction 1 0 0", "direction nan 0 0"), ("direction nan 0 0", 0), "not a finite"),
    (_sub(TINY_ASF, "direction 1 0 0", "direction 0 0 0"), ("direction 0 0 0", 0), "zero vector"),
    (_sub(TINY_ASF, "length 2\n", "length -2\n"), ("length -2", 0), "negative"),
    (_sub(TINY_ASF, "length 2\n", "length two\n"), ("length two", 0), "'two' is not a number"),
    (_sub(TINY_ASF, "axis 0 0 90 XYZ", "axis 0 0 90 XXY"), ("axis 0 0 90 XXY", 0), "permutation of XYZ"),
    (_sub(TINY_ASF, "axis 0 0 90 XYZ", "axis 0 0 90"), ("axis 0 0 90", 0), "three angles and an order"),
    (_sub(TINY_ASF, "angle deg", "angle grad"), ("angle grad", 0), "deg or rad"),
    (_sub(TINY_ASF, "length 0.0254", "length 0"), ("length 0", 0), "must be positive"),
    (_sub(TINY_ASF, "  mass 1.0\n", "  mass 1.0\n  time 1\n"), ("time 1", 0), "unknown unit"),
    (
        _sub(TINY_ASF, "order TX TY TZ RX RY RZ", "order TX TY TZ RX RY RW"),
        ("order TX TY TZ RX RY RW", 0),
        "bad root order",
    ),
    (_sub(TINY_ASF, "position 0 0 0", "position 0 0 0 0"), ("position 0 0 0 0", 0), "needs 3 numbers"),
    (_sub(TINY_ASF, "position 0 0 0", "scale 1"), ("scale 1", 0), "unknown :root entry"),
    (_sub(TINY_ASF, "name b\n", "name a\n"), ("name a", 1), "defined twice"),
    (_sub(TINY_ASF, "name b\n", "name end\n"), ("name end", 0), "invalid bone name"),
    (_sub(TINY_ASF, "     id 2\n", ""), ("begin", 2), None),  # no id is fine: checked below
    (_sub(TINY_ASF, "     name b\n", ""), ("begin", 1), "has no 'name'"),
    (
        _sub(TINY_ASF, "    dof rx\n    limits", "    limits"),
        ("limits (-180.0 180.0)", 1),
        "without a preceding 'dof'",
    ),
    (_sub(TINY_ASF, ":hierarchy\n  begin\n", ":hierarchy\n"), ("root a", 0), "must start with 'begin'"),
    (TINY_ASF.rsplit("  end", 1)[0], ("a b", 0), "has no 'end'"),
    (TINY_ASF + "    root b\n", ("root b", 0), "after the end of ':hierarchy'"),
    ("  begin\n" + TINY_ASF, ("begin", 0), "expected a section keyword"),
    (TINY_ASF.split(":hierarchy")[0], (None, 0), "no :hierarchy section"),
]


@pytest.mark.parametrize(
    "text, where, match", ASF_CASES, ids=[f"{k}-{c[2] or 'ok'}" for k, c in enumerate(ASF_CASES)]
)
def test_asf_errors(tmp_path: Path, text: str, where: tuple[str | None, int], match: str | None) -> None:
    if match is None:
        assert read_asf(write(tmp_path / "ok.asf", text)).bones["b"].id is None
        return
    err = asf_error(tmp_path, text)
    assert re.search(match, err.reason), str(err)
    needle, nth = where
    expected = None if needle is None else line_of(text, needle, nth)
    assert err.line == expected, str(err)


def test_asf_empty_and_comment_only(tmp_path: Path) -> None:
    (tmp_path / "e.asf").write_bytes(b"")
    with pytest.raises(MocapFormatError, match="file is empty"):
        read_asf(tmp_path / "e.asf")
    err = asf_error(tmp_path, "# nothing\n\n")
    assert "only comments" in err.reason


def test_asf_end_node_name_clash(tmp_path: Path) -> None:
    text = _sub(TINY_ASF, "    a b\n", "    a b b_end\n")
    text = _sub(
        text, ":hierarchy", "  begin\n     name b_end\n     direction 1 0 0\n     length 1\n  end\n:hierarchy"
    )
    err = asf_error(tmp_path, text)
    assert "clashes" in err.reason


def test_long_chain_is_linear(tmp_path: Path) -> None:
    """A deep hierarchy parses quickly (no recursion, no quadratic walk)."""
    n = 3000
    bones = "".join(
        f"  begin\n    name b{k}\n    direction 0 1 0\n    length 1\n    dof rx\n  end\n" for k in range(n)
    )
    links = "    root b0\n" + "".join(f"    b{k} b{k + 1}\n" for k in range(n - 1))
    text = f":root\n  order TX TY TZ RX RY RZ\n:bonedata\n{bones}:hierarchy\n  begin\n{links}  end\n"
    sk = read_asf(write(tmp_path / "chain.asf", text)).skeleton
    assert sk.n_nodes == n + 2 and sk.names[-1] == f"b{n - 1}_end"


# --------------------------------------------------------------------------
# fuzzing: truncation and byte mutation never give anything but a Motion or
# a MocapFormatError


def _long_amc(frames: int = 12) -> bytes:
    lines = TINY_AMC_LINES[:3]
    for f in range(frames):
        lines += [str(f + 1), f"root {f} {f * 0.5} -1.25e-1 {f} 2 3", f"a {f} -{f} 10.5", f"b {f * 3}"]
    return ("\r\n".join(lines) + "\r\n").encode("latin-1")


FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _try_amc(path: Path, data: bytes, asf) -> None:
    path.write_bytes(data)
    try:
        m = read_amc(path, asf)
    except MocapFormatError as err:
        assert err.path == str(path)
        assert err.line is None or 1 <= err.line <= data.count(b"\n") + data.count(b"\r") + 1
        return
    assert np.all(np.isfinite(m.rotations))


def _try_asf(path: Path, data: bytes) -> None:
    path.write_bytes(data)
    try:
        read_asf(path)
    except MocapFormatError as err:
        assert err.path == str(path)


def _fuzz_dir(factory: pytest.TempPathFactory, name: str) -> Path:
    # one directory for all examples (hypothesis runs many per test call)
    d = factory.getbasetemp() / name
    d.mkdir(exist_ok=True)
    return d


def _frame_starts(data: bytes) -> dict[int, int]:
    """Byte offset of each frame-number line -> that frame number."""
    out, pos = {}, 0
    for ln in data.split(b"\r\n"):
        if ln.isdigit():
            out[pos] = int(ln)
        pos += len(ln) + 2
    return out


@FUZZ
@given(cut=st.integers(min_value=0, max_value=len(_long_amc())))
def test_fuzz_truncated_amc(tmp_path_factory: pytest.TempPathFactory, cut: int) -> None:
    d = _fuzz_dir(tmp_path_factory, "fuzz_cut")
    asf = read_asf(write(d / "t.asf", TINY_ASF))
    data = _long_amc()
    _try_amc(d / "t.amc", data[:cut], asf)
    # cut just before a frame number: the complete frames before it parse
    frame = _frame_starts(data).get(cut)
    if frame is not None and frame > 1:
        assert read_amc(d / "t.amc", asf).n_frames == frame - 1


def test_cut_between_frames_parses(tmp_path: Path) -> None:
    asf = read_asf(write(tmp_path / "t.asf", TINY_ASF))
    data = _long_amc()
    for pos, frame in _frame_starts(data).items():
        (tmp_path / "c.amc").write_bytes(data[:pos])
        if frame == 1:
            with pytest.raises(MocapFormatError, match="no frames"):
                read_amc(tmp_path / "c.amc", asf)
        else:
            assert read_amc(tmp_path / "c.amc", asf).n_frames == frame - 1


_BYTES = st.sampled_from(list(b"0123456789.-+e ab:#\r\n\t\x00\xff_()"))


@FUZZ
@given(data=st.data())
def test_fuzz_mutated_amc_and_asf(tmp_path_factory: pytest.TempPathFactory, data: st.DataObject) -> None:
    d = _fuzz_dir(tmp_path_factory, "fuzz_mut")
    asf = read_asf(write(d / "t.asf", TINY_ASF))
    amc = bytearray(_long_amc(4))
    asf_bytes = bytearray(TINY_ASF.encode())
    for _ in range(data.draw(st.integers(1, 4))):
        amc[data.draw(st.integers(0, len(amc) - 1))] = data.draw(_BYTES)
        asf_bytes[data.draw(st.integers(0, len(asf_bytes) - 1))] = data.draw(_BYTES)
    _try_amc(d / "m.amc", bytes(amc), asf)
    _try_asf(d / "m.asf", bytes(asf_bytes))
    _try_asf(d / "c.asf", bytes(asf_bytes[: data.draw(st.integers(0, len(asf_bytes)))]))
