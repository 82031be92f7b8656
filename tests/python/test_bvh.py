"""Tests of the strict BVH reader and writer (:mod:`sparsemocap.bvh`)."""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from sparsemocap.bvh import read_bvh, units_to_metres, write_bvh
from sparsemocap.errors import MocapFormatError, SparsemocapError
from sparsemocap.skeleton import Motion, Skeleton

# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------


def fk(motion: Motion) -> np.ndarray:
    """Reference forward kinematics, ``[T, J, 3]``: the convention of
    skeleton.py (``p_j = p_parent + G_parent · offset_j``), written
    independently of forward_kinematics.py so the reader is checked against
    the documented model, not against another module's code."""
    sk = motion.skeleton
    pos = np.zeros((motion.n_frames, sk.n_nodes, 3))
    glob: list[Rotation] = []
    for j in range(sk.n_nodes):
        local = Rotation.from_quat(motion.rotations[:, j])
        p = sk.parents[j]
        if p < 0:
            glob.append(local)
            pos[:, j] = motion.root_translation
        else:
            glob.append(glob[p] * local)
            pos[:, j] = pos[:, p] + glob[p].apply(np.array(sk.offsets[j]))
    return pos


def write(tmp_path: Path, text: str | bytes, name: str = "clip.bvh") -> Path:
    path = tmp_path / name
    path.write_bytes(text.encode("latin-1") if isinstance(text, str) else text)
    return path


# Line numbers matter: the error tests below edit lines of this fixture.
THREE_JOINTS = """\
HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Knee
  {
    OFFSET 0 -40 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    JOINT Ankle
    {
      OFFSET 0 -40 0
      CHANNELS 3 Zrotation Yrotation Xrotation
      End Site
      {
        OFFSET 0 0 10
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
0 100 0 0 0 0 0 0 0 0 0 0
10 100 0 90 0 0 90 0 0 0 0 0
"""


def edited(text: str, changes: dict[int, str | None]) -> str:
    """``text`` with 1-based lines replaced (``None`` deletes the line)."""
    lines = text.split("\n")
    for k in sorted(changes, reverse=True):
        if changes[k] is None:
            del lines[k - 1]
        else:
            lines[k - 1] = changes[k]
    return "\n".join(lines)


# --------------------------------------------------------------------------
# reading hand-written files
# --------------------------------------------------------------------------


def test_three_joints_fk(tmp_path: Path) -> None:
    m = read_bvh(write(tmp_path, THREE_JOINTS))
    sk = m.skeleton
    assert sk.names == ("Hips", "Knee", "Ankle", "Ankle_end")
    assert sk.parents.tolist() == [-1, 0, 1, 2]
    assert sk.is_end.tolist() == [False, False, False, True]
    assert sk.rotation_orders == ("ZXY", "XYZ", "ZYX", "")
    np.testing.assert_allclose(sk.offsets, [[0, 0, 0], [0, -0.4, 0], [0, -0.4, 0], [0, 0, 0.1]])
    assert m.fps == 1.0 / 0.0333333
    assert m.name == "clip" and m.source == str(tmp_path / "clip.bvh")
    pos = fk(m)
    # frame 0: rest pose, hips at 1 m
    np.testing.assert_allclose(pos[0], [[0, 1, 0], [0, 0.6, 0], [0, 0.2, 0], [0, 0.2, 0.1]], atol=1e-12)
    # frame 1: hips at x=0.1, Rz(90) at the hips, Rx(90) at the knee (worked by hand)
    np.testing.assert_allclose(pos[1], [[0.1, 1, 0], [0.5, 1, 0], [0.5, 1, -0.4], [0.6, 1, -0.4]], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(m.rotations, axis=-1), 1.0)


def test_euler_channels_are_intrinsic_in_file_order(tmp_path: Path) -> None:
    text = edited(THREE_JOINTS, {24: "0 0 0 30 40 50 0 0 0 0 0 0"})
    m = read_bvh(write(tmp_path, text))
    # Zrotation Xrotation Yrotation means R = Rz(30) · Rx(40) · Ry(50)
    expected = (
        Rotation.from_euler("z", 30, degrees=True)
        * Rotation.from_euler("x", 40, degrees=True)
        * Rotation.from_euler("y", 50, degrees=True)
    )
    got = Rotation.from_quat(m.rotations[0, 0])
    assert got.approx_equal(expected, atol=1e-12)


def test_mixed_channel_order_and_rotation_only_root(tmp_path: Path) -> None:
    text = """HIERARCHY
ROOT A
{
\tOFFSET 1 2 3
\tCHANNELS 3 Yrotation Xrotation Zrotation
\tJOINT B
\t{
\t\tOFFSET 0 10 0
\t\tCHANNELS 6 Zrotation Xposition Yrotation Yposition Xrotation Zposition
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 5 0
\t\t}
\t}
}
MOTION
Frames: 3
Frame Time: 0.01
0 0 0  0 0 0 10 0 0
0 0 0  0 0 0 10 0 0
90 0 0 0 0 0 10 0 0
"""
    m = read_bvh(write(tmp_path, text), collapse_static_root=False)
    assert m.skeleton.rotation_orders == ("YXZ", "ZYX", "")
    # the root without position channels stays at its OFFSET
    np.testing.assert_allclose(m.root_translation, [[0.01, 0.02, 0.03]] * 3)
    # B's position channels (0, 10, 0) replace its OFFSET
    np.testing.assert_allclose(m.skeleton.offsets[1], [0, 0.1, 0])
    pos = fk(m)
    np.testing.assert_allclose(pos[2, 2], [0.01, 0.02 + 0.15, 0.03], atol=1e-12)
    assert m.fps == pytest.approx(100.0)


def test_position_only_joint(tmp_path: Path) -> None:
    text = edited(
        THREE_JOINTS,
        {
            13: "      CHANNELS 3 Xposition Yposition Zposition",
            24: "0 100 0 0 0 0 0 0 0 0 -30 0",
            25: "0 100 0 0 0 0 0 0 0 0 -30 0",
        },
    )
    m = read_bvh(write(tmp_path, text))
    assert m.skeleton.rotation_orders == ("ZXY", "XYZ", "", "")
    np.testing.assert_allclose(m.skeleton.offsets[2], [0, -0.3, 0])
    np.testing.assert_allclose(m.rotations[:, 2], [[0, 0, 0, 1]] * 2)
    # A constant ROOT whose only child translates (position channels) is the
    # Bandai placeholder layout and is collapsed; here Knee has none.
    assert m.skeleton.names[0] == "Hips"


@pytest.mark.parametrize(
    "units, scale", [("m", 1.0), ("cm", 0.01), ("mm", 0.001), ("inch", 0.0254), (0.5, 0.5)]
)
def test_units(tmp_path: Path, units: str | float, scale: float) -> None:
    m = read_bvh(write(tmp_path, THREE_JOINTS), units=units)
    np.testing.assert_allclose(fk(m)[0, 3], np.array([0, 20, 10]) * scale, atol=1e-12)


@pytest.mark.parametrize("units", ["km", "CM", 0.0, -1.0, float("nan")])
def test_bad_units(tmp_path: Path, units: str | float) -> None:
    with pytest.raises(SparsemocapError):
        read_bvh(write(tmp_path, THREE_JOINTS), units=units)
    assert units_to_metres("inch") == 0.0254


def test_end_site_names_are_deduplicated(tmp_path: Path) -> None:
    text = edited(
        THREE_JOINTS,
        {10: "    JOINT Knee_end", 17: "      }\n      End Site\n      {\n        OFFSET 0 0 -10\n      }"},
    )
    m = read_bvh(write(tmp_path, text))
    assert m.skeleton.names == ("Hips", "Knee", "Knee_end", "Knee_end_end", "Knee_end_end_2")
    assert m.skeleton.is_end.tolist() == [False, False, False, True, True]
    text = edited(THREE_JOINTS, {10: "    JOINT Ankle_end"})
    m = read_bvh(write(tmp_path, text))
    assert m.skeleton.names[2:] == ("Ankle_end", "Ankle_end_end")


def test_latin1_crlf_bom_and_names_with_spaces(tmp_path: Path) -> None:
    text = THREE_JOINTS.replace("JOINT Knee", "JOINT Gen\xe9 Knee {").replace(
        "JOINT Gen\xe9 Knee {\n  {", "JOINT Gen\xe9 Knee {"
    )
    raw = b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode("latin-1")
    m = read_bvh(write(tmp_path, raw))
    assert m.skeleton.names[1] == "Gen\xe9 Knee"
    np.testing.assert_allclose(fk(m)[1, 3], [0.6, 1, -0.4], atol=1e-12)


def test_deep_hierarchy_is_iterative(tmp_path: Path) -> None:
    def chain(depth: int) -> str:
        head = [
            "HIERARCHY",
            "ROOT j0",
            "{",
            "OFFSET 0 0 0",
            "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",
        ]
        for k in range(1, depth):
            head += [f"JOINT j{k}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
        head += ["}"] * depth
        row = " ".join(["0"] * (6 + 3 * (depth - 1)))
        return "\n".join(head + ["MOTION", "Frames: 1", "Frame Time: 0.1", row, ""])

    m = read_bvh(write(tmp_path, chain(500)), units="m")
    assert m.skeleton.n_nodes == 500
    np.testing.assert_allclose(fk(m)[0, -1], [0, 499, 0])
    with pytest.raises(MocapFormatError, match="deeper than"):
        read_bvh(write(tmp_path, chain(2000)))


# --------------------------------------------------------------------------
# static root collapsing (the Bandai layout)
# --------------------------------------------------------------------------

BANDAI_LIKE = """\
HIERARCHY
ROOT joint_Root
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Hips
  {
    OFFSET 1 93 -400
    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
    JOINT Spine
    {
      OFFSET 15 0 0
      CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 0 0
      }
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
@0 0 90 0 90 0 0 15 0 0 10 0 0
@1 0 92 10 90 0 0 15.00000005 0 0 10 0 0
@2 0 94 20 90 0 0 15 0.00000001 0 10 0 0
"""


def bandai_like(roots: list[str]) -> str:
    """BANDAI_LIKE with the joint_Root channels of the three frames."""
    text = BANDAI_LIKE
    for k, channels in enumerate(roots):
        text = text.replace(f"@{k} ", channels + " ")
    return text


def test_static_root_is_collapsed(tmp_path: Path) -> None:
    static = ["0 0 0 0 0 -0"] * 3
    m = read_bvh(write(tmp_path, bandai_like(static)))
    assert m.skeleton.names == ("Hips", "Spine", "Spine_end")
    assert m.skeleton.parents.tolist() == [-1, 0, 1]
    np.testing.assert_allclose(m.root_translation, [[0, 0.9, 0], [0, 0.92, 0.1], [0, 0.94, 0.2]])
    np.testing.assert_allclose(m.skeleton.offsets[1], [0.15, 0, 0])
    np.testing.assert_allclose(fk(m)[:, 1], [[0, 1.05, 0], [0, 1.07, 0.1], [0, 1.09, 0.2]], atol=1e-9)


def test_constant_root_transform_is_composed(tmp_path: Path) -> None:
    # joint_Root moved by 100 cm in X and turned 90° about Y, constant
    m = read_bvh(write(tmp_path, bandai_like(["100 0 0 0 0 90"] * 3)))
    assert m.skeleton.names[0] == "Hips"
    # Ry(90) maps z -> x: Hips (0, 0.9, 0) .. (0, 0.94, 0.2) -> x = 1 + z
    np.testing.assert_allclose(m.root_translation, [[1, 0.9, 0], [1.1, 0.92, 0], [1.2, 0.94, 0]], atol=1e-12)
    pos = fk(m)
    np.testing.assert_allclose(pos[0, 1], [1, 1.05, 0], atol=1e-9)


def test_moving_root_with_translating_child_is_collapsed(tmp_path: Path) -> None:
    # Four Bandai takes move joint_Root as well as Hips: compose per frame.
    m = read_bvh(write(tmp_path, bandai_like(["0 0 0 0 0 0", "0 0 50 0 0 0", "0 0 100 0 0 90"])))
    np.testing.assert_allclose(
        m.root_translation, [[0, 0.9, 0], [0, 0.92, 0.6], [0.2, 0.94, 1.0]], atol=1e-12
    )
    rot_y = Rotation.from_euler("y", 90, degrees=True)
    hips = Rotation.from_euler("ZXY", [90, 0, 0], degrees=True)
    assert Rotation.from_quat(m.rotations[2, 0]).approx_equal(rot_y * hips, atol=1e-12)


def test_no_collapse_keeps_root_and_rejects_translating_joint(tmp_path: Path) -> None:
    path = write(tmp_path, bandai_like(["0 0 0 0 0 -0"] * 3))
    with pytest.raises(MocapFormatError, match="'Hips'.*per-frame joint translations") as e:
        read_bvh(path, collapse_static_root=False)
    assert e.value.line == 6 and e.value.path == str(path)


def test_root_with_two_children_is_not_collapsed(tmp_path: Path) -> None:
    text = edited(
        THREE_JOINTS,
        {
            19: "  }\n  JOINT Other\n  {\n    OFFSET 1 0 0\n"
            "    CHANNELS 3 Zrotation Xrotation Yrotation\n  }",
            24: "0 100 0 0 0 0 0 0 0 0 0 0 0 0 0",
            25: "0 100 0 0 0 0 0 0 0 0 0 0 0 0 0",
        },
    )
    m = read_bvh(write(tmp_path, text))
    assert m.skeleton.names[0] == "Hips" and "Other" in m.skeleton


def test_non_root_translation_is_rejected(tmp_path: Path) -> None:
    text = bandai_like(["0 0 0 0 0 -0"] * 3).replace("15.00000005 0 0", "17 0 0")
    with pytest.raises(MocapFormatError, match="'Spine'.*not supported") as e:
        read_bvh(write(tmp_path, text))
    assert e.value.line == 10


# --------------------------------------------------------------------------
# errors: every one names file and line
# --------------------------------------------------------------------------

ERROR_CASES = {
    # name: (edits of THREE_JOINTS, expected line, message pattern)
    "no HIERARCHY": ({1: None}, 1, "expected HIERARCHY"),
    "no ROOT": ({2: "JOINT Hips"}, 2, "expected ROOT"),
    "ROOT without name": ({2: "ROOT"}, 2, "without a name"),
    "no brace after ROOT": ({3: "OFFSET 0 0 0"}, 3, "expected '{'"),
    "missing MOTION": ({21: None}, 21, "expected MOTION"),
    "missing close brace": ({19: None}, 20, "unbalanced braces: MOTION"),
    "extra close brace": ({20: "}\n}"}, 21, "unbalanced braces"),
    "unknown keyword": ({8: "    OFSET 0 -40 0"}, 8, "unknown keyword 'OFSET'"),
    "OFFSET too short": ({8: "    OFFSET 0 -40"}, 8, "needs 3 numbers"),
    "OFFSET not a number": ({8: "    OFFSET 0 -4x0 0"}, 8, "not a number"),
    "OFFSET nan": ({8: "    OFFSET 0 nan 0"}, 8, "not a finite number"),
    "OFFSET repeated": ({9: "    OFFSET 0 0 0"}, 9, "repeated OFFSET"),
    "no OFFSET": ({8: None}, 9, "no OFFSET"),
    "no CHANNELS": ({9: None}, 9, "no CHANNELS"),
    "CHANNELS count mismatch": (
        {9: "    CHANNELS 6 Xrotation Yrotation Zrotation"},
        9,
        "says 6 channels but lists 3",
    ),
    "CHANNELS count 2": ({9: "    CHANNELS 2 Xrotation Yrotation"}, 9, "2 channels"),
    "CHANNELS no count": ({9: "    CHANNELS Xrotation Yrotation Zrotation"}, 9, "channel count"),
    "CHANNELS bad name": (
        {9: "    CHANNELS 3 Xrotation Wrotation Zrotation"},
        9,
        "unknown channel 'Wrotation'",
    ),
    "CHANNELS repeated": ({9: "    CHANNELS 3 Xrotation Xrotation Zrotation"}, 9, "repeated"),
    "CHANNELS mixed 3": ({9: "    CHANNELS 3 Xrotation Xposition Zrotation"}, 9, "neither"),
    "End Site CHANNELS": (
        {16: "        CHANNELS 3 Xrotation Yrotation Zrotation"},
        16,
        "cannot have CHANNELS",
    ),
    "End Site child": ({16: "        OFFSET 0 0 10\n JOINT X"}, 17, "cannot have children"),
    "End without Site": ({14: "      End"}, 14, "End Site"),
    "duplicate name": ({10: "    JOINT Knee"}, 10, "duplicate joint name"),
    "two roots": ({20: "}\nROOT Other"}, 21, "several ROOT"),
    "Frames missing": ({22: "Frame Time: 0.1"}, 22, "expected 'Frames:'"),
    "Frames negative": ({22: "Frames: -1"}, 22, "non-negative integer"),
    "Frames fraction": ({22: "Frames: 2.5"}, 22, "non-negative integer"),
    "Frames zero": ({22: "Frames: 0"}, 22, "at least one frame"),
    "Frame Time missing": ({23: None}, 23, "expected 'Frame Time:'"),
    "Frame Time zero": ({23: "Frame Time: 0"}, 23, "must be positive"),
    "Frame Time negative": ({23: "Frame Time: -0.1"}, 23, "must be positive"),
    "Frame Time nan": ({23: "Frame Time: nan"}, 23, "not a finite number"),
    "Frame Time text": ({23: "Frame Time: fast"}, 23, "not a number"),
    # Issue 13, item 2: one header value must not exhaust memory downstream.
    "Frame Time 1e6 s": ({23: "Frame Time: 1000000"}, 23, r"1e-06 Hz; the supported frame rates are 1-10000"),
    "Frame Time 1e12 s": ({23: "Frame Time: 1e12"}, 23, "supported frame rates"),
    "Frame Time 1e-300 s": ({23: "Frame Time: 1e-300"}, 23, "1e\\+300 Hz"),
    "Frame Time denormal": ({23: "Frame Time: 5e-324"}, 23, "unbounded frame rate"),
    "Frame Time 2 s (0.5 Hz)": ({23: "Frame Time: 2"}, 23, "0.5 Hz"),
    "Frame Time 20 kHz": ({23: "Frame Time: 0.00005"}, 23, "20000 Hz"),
    "Frame Time and data": ({23: "Frame Time: 0.1 0 0"}, 23, "exactly one number"),
    "row too short": ({24: "0 100 0 0 0 0 0 0 0 0 0"}, 24, "has 11 numbers, expected 12"),
    "row too long": ({25: "10 100 0 90 0 0 90 0 0 0 0 0 0"}, 25, "has 13 numbers"),
    "row nan": ({25: "10 100 0 90 0 nan 90 0 0 0 0 0"}, 25, "NaN or infinity"),
    "row inf": ({24: "0 100 0 0 0 0 0 0 0 0 0 -inf"}, 24, "NaN or infinity"),
    "row text": ({25: "10 100 0 90 0 0 9O 0 0 0 0 0"}, 25, "'9O' is not a number"),
    "row underscore": ({25: "10 1_00 0 90 0 0 90 0 0 0 0 0"}, 25, "not a number"),
    "too few rows": ({25: None}, 22, "only 1 frame rows"),
    "too many rows": ({26: "0 100 0 0 0 0 0 0 0 0 0 0\n"}, 26, "more frame rows"),
    "truncated in hierarchy": ({k: None for k in range(12, 27)}, 11, "unexpected end of file"),
}


@pytest.mark.parametrize("case", list(ERROR_CASES), ids=list(ERROR_CASES))
def test_errors_name_file_and_line(tmp_path: Path, case: str) -> None:
    changes, line, pattern = ERROR_CASES[case]
    path = write(tmp_path, edited(THREE_JOINTS, changes))
    with pytest.raises(MocapFormatError, match=pattern) as e:
        read_bvh(path)
    assert e.value.path == str(path)
    assert e.value.line == line, str(e.value)
    assert str(e.value).startswith(f"{path}:{line}: ")


@pytest.mark.parametrize("frame_time", ["1", "0.0001", "0.0333333"])
def test_frame_time_limits_are_inclusive(tmp_path: Path, frame_time: str) -> None:
    m = read_bvh(write(tmp_path, edited(THREE_JOINTS, {23: f"Frame Time: {frame_time}"})))
    assert m.fps == 1.0 / float(frame_time)


def test_empty_and_blank_files(tmp_path: Path) -> None:
    with pytest.raises(MocapFormatError, match="empty") as e:
        read_bvh(write(tmp_path, ""))
    assert e.value.line is None and e.value.path == str(tmp_path / "clip.bvh")
    with pytest.raises(MocapFormatError, match="unexpected end of file"):
        read_bvh(write(tmp_path, "\n  \n\t\n"))


def test_trailing_blank_lines_and_no_final_newline(tmp_path: Path) -> None:
    assert read_bvh(write(tmp_path, THREE_JOINTS + "\n\n  \n")).n_frames == 2
    assert read_bvh(write(tmp_path, THREE_JOINTS.rstrip("\n"))).n_frames == 2


@pytest.fixture(scope="module")
def scratch() -> Path:
    with tempfile.TemporaryDirectory() as d:
        yield Path(d)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cut=st.integers(min_value=0, max_value=len(THREE_JOINTS.encode()) - 1))
def test_truncated_anywhere_reads_or_raises(scratch: Path, cut: int) -> None:
    raw = THREE_JOINTS.encode()
    last_token = raw.rstrip().rfind(b" ") + 1
    try:
        read_bvh(write(scratch, raw[:cut]))
    except MocapFormatError:
        return
    # Only a cut inside the very last number can pass unnoticed.
    assert cut > last_token


@settings(max_examples=300, deadline=None)
@given(
    pos=st.integers(min_value=0, max_value=len(THREE_JOINTS.encode()) - 1),
    byte=st.binary(min_size=1, max_size=3),
)
def test_corrupted_byte_reads_or_raises(scratch: Path, pos: int, byte: bytes) -> None:
    raw = THREE_JOINTS.encode()
    try:
        read_bvh(write(scratch, raw[:pos] + byte + raw[pos + 1 :]))
    except MocapFormatError:
        pass


# --------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------


def depth_first(skeleton: Skeleton) -> list[int]:
    """Node order of a depth-first walk with children by index (the file order)."""
    kids = [[] for _ in range(skeleton.n_nodes)]
    for j in range(1, skeleton.n_nodes):
        kids[skeleton.parents[j]].append(j)
    order, stack = [], [0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(kids[j]))
    return order


@st.composite
def motions(draw: st.DrawFn) -> Motion:
    n = draw(st.integers(1, 12))
    parents = [-1] + [draw(st.integers(0, j - 1)) for j in range(1, n)]
    has_kids = {p for p in parents if p >= 0}
    is_end = [j > 0 and j not in has_kids and draw(st.booleans()) for j in range(n)]
    orders = [
        ("" if is_end[j] else draw(st.sampled_from(["", "XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"])))
        for j in range(n)
    ]
    coords = st.floats(-0.5, 0.5, allow_nan=False)
    offsets = np.array([[draw(coords) for _ in range(3)] for _ in range(n)])
    offsets[0] = 0.0
    t = draw(st.integers(1, 6))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    quats = Rotation.random(t * n, random_state=seed).as_quat().reshape(t, n, 4)
    quats[:, np.array(is_end)] = [0, 0, 0, 1]
    names = tuple(f"p{parents[j]}_end{j}" if is_end[j] else f"joint {j}" for j in range(n))
    sk = Skeleton(
        names=names,
        parents=np.array(parents),
        offsets=offsets,
        rotation_orders=tuple(orders),
        is_end=np.array(is_end),
    )
    fps = draw(st.floats(1.0, 480.0))
    return Motion(sk, fps, rng.uniform(-2, 2, (t, 3)), quats, name="random")


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(motion=motions())
def test_write_read_round_trip(scratch: Path, motion: Motion) -> None:
    path = scratch / "round.bvh"
    write_bvh(motion, path)
    back = read_bvh(path)
    order = depth_first(motion.skeleton)
    sk, bk = motion.skeleton, back.skeleton
    assert bk.n_nodes == sk.n_nodes
    assert bk.is_end.tolist() == sk.is_end[order].tolist()
    for k, j in enumerate(order):
        if not sk.is_end[j]:
            assert bk.names[k] == sk.names[j]
            assert bk.rotation_orders[k] == (sk.rotation_orders[j] or "ZXY")
    np.testing.assert_allclose(fk(back), fk(motion)[:, order], atol=1e-6)
    q0, q1 = motion.rotations[:, order], back.rotations
    sign = np.sign(np.sum(q0 * q1, axis=-1, keepdims=True))
    np.testing.assert_allclose(q1 * sign, q0, atol=1e-7)
    assert back.fps == pytest.approx(motion.fps, rel=1e-15)


def test_written_layout(tmp_path: Path) -> None:
    m = read_bvh(write(tmp_path, THREE_JOINTS))
    out = tmp_path / "out.bvh"
    write_bvh(m, out, precision=3, units="m")
    text = out.read_text()
    assert text.startswith(
        "HIERARCHY\nROOT Hips\n{\n  OFFSET 0.000 0.000 0.000\n"
        "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
    )
    assert "    CHANNELS 3 Xrotation Yrotation Zrotation\n" in text
    assert "      End Site\n      {\n        OFFSET 0.000 0.000 0.100\n      }\n" in text
    assert f"Frame Time: {1 / m.fps!r}\n" in text and "Frames: 2\n" in text
    assert "-0.000" not in text
    assert not list(tmp_path.glob("*.tmp"))  # the temporary file was renamed
    assert (
        text.splitlines()[-1] == "0.100 1.000 0.000 90.000 0.000 0.000 90.000 0.000 0.000 0.000 0.000 0.000"
    )


def test_write_full_precision_frame_time(tmp_path: Path) -> None:
    m = read_bvh(write(tmp_path, THREE_JOINTS))
    m.fps = 120.0
    write_bvh(m, tmp_path / "o.bvh")
    assert "Frame Time: 0.008333333333333333\n" in (tmp_path / "o.bvh").read_text()
    assert read_bvh(tmp_path / "o.bvh").fps == 120.0


def test_write_unwraps_angles(tmp_path: Path) -> None:
    # A continuous spin about Y: Euler angles must not jump by 360°.
    t = 100
    angle = np.linspace(0, 4 * np.pi, t)
    sk = Skeleton(
        names=("r", "r_end"),
        parents=np.array([-1, 0]),
        offsets=np.array([[0, 0, 0], [0.1, 0, 0]]),
        rotation_orders=("ZXY", ""),
        is_end=np.array([False, True]),
    )
    rots = np.zeros((t, 2, 4))
    rots[:, 0] = Rotation.from_rotvec(np.outer(angle, [0, 1, 0])).as_quat()
    rots[:, 1, 3] = 1
    m = Motion(sk, 30.0, np.zeros((t, 3)), rots)
    write_bvh(m, tmp_path / "spin.bvh")
    rows = (tmp_path / "spin.bvh").read_text().splitlines()[-t:]
    yrot = np.array([float(r.split()[5]) for r in rows])
    assert np.max(np.abs(np.diff(yrot))) < 10
    assert yrot[-1] == pytest.approx(720.0, abs=1e-4)
    np.testing.assert_allclose(fk(read_bvh(tmp_path / "spin.bvh")), fk(m), atol=1e-6)


def test_write_several_end_sites_and_end_with_children(tmp_path: Path) -> None:
    sk = Skeleton(
        names=("a", "b", "e1", "e2", "mid", "leaf"),
        parents=np.array([-1, 0, 1, 1, 0, 4]),
        offsets=np.array([[0, 0, 0], [0, 0.1, 0], [0.1, 0, 0], [-0.1, 0, 0], [0, 0, 0.2], [0, 0, 0.1]]),
        rotation_orders=("XYZ", "", "", "", "", ""),
        is_end=np.array([False, False, True, True, True, False]),
    )
    rng = np.random.default_rng(3)
    rots = Rotation.random(4 * 6, random_state=4).as_quat().reshape(4, 6, 4)
    rots[:, [2, 3, 4]] = [0, 0, 0, 1]
    m = Motion(sk, 60.0, rng.normal(size=(4, 3)), rots)
    write_bvh(m, tmp_path / "ends.bvh")
    text = (tmp_path / "ends.bvh").read_text()
    assert text.count("End Site") == 2  # "mid" has a child: written as a JOINT
    back = read_bvh(tmp_path / "ends.bvh")
    assert back.skeleton.names == ("a", "b", "b_end", "b_end_2", "mid", "leaf")
    np.testing.assert_allclose(fk(back), fk(m), atol=1e-6)


def test_write_rejects_unwritable(tmp_path: Path) -> None:
    m = read_bvh(write(tmp_path, THREE_JOINTS))
    bad = Skeleton(
        names=("Hips", "Knee\nX", "Ankle", "Ankle_end"),
        parents=m.skeleton.parents,
        offsets=m.skeleton.offsets,
        rotation_orders=m.skeleton.rotation_orders,
        is_end=m.skeleton.is_end,
    )
    with pytest.raises(SparsemocapError, match="cannot be written"):
        write_bvh(Motion(bad, m.fps, m.root_translation, m.rotations), tmp_path / "x.bvh")
    assert not (tmp_path / "x.bvh").exists()
    with pytest.raises(SparsemocapError):
        write_bvh(m.slice(0, 0), tmp_path / "x.bvh")


def test_failed_write_keeps_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    m = read_bvh(write(tmp_path, THREE_JOINTS))
    out = tmp_path / "keep.bvh"
    out.write_text("old")

    def boom(*args: object, **kwargs: object) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(np, "savetxt", boom)
    with pytest.raises(OSError, match="disk full"):
        write_bvh(m, out)
    assert out.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clip.bvh", "keep.bvh"]


# --------------------------------------------------------------------------
# real data: Bandai-Namco dataset-1 (and a sample of dataset-2)
# --------------------------------------------------------------------------


def declared_frames(path: Path) -> int:
    match = re.search(rb"^Frames:\s*(\d+)", path.read_bytes(), re.MULTILINE)
    assert match is not None
    return int(match.group(1))


@pytest.fixture(scope="module")
def bandai1(bandai1_dir: Path) -> tuple[list[Path], list[Motion]]:
    files = sorted((bandai1_dir / "data").glob("*.bvh"))
    motions = [read_bvh(f) for f in files]
    return files, motions


def test_bandai1_all_files_read(bandai1: tuple[list[Path], list[Motion]]) -> None:
    # (how fast they read is bench/'s business: no timed assertions in tests)
    files, motions = bandai1
    assert len(files) == 174
    first = motions[0].skeleton
    for f, m in zip(files, motions):
        assert m.n_frames == declared_frames(f), f
        assert m.skeleton.same_topology(first)
        assert m.fps == pytest.approx(30.0, rel=1e-5)
        assert np.isfinite(m.rotations).all() and np.isfinite(m.root_translation).all()
    # 22 joints in the file (joint_Root + 21); joint_Root is collapsed away
    joints_in_file = len(re.findall(rb"^\s*(?:ROOT|JOINT) ", files[0].read_bytes(), re.MULTILINE))
    assert joints_in_file == 22
    assert first.names[0] == "Hips" and "joint_Root" not in first
    assert int((~first.is_end).sum()) == 21 and int(first.is_end.sum()) == 5
    assert set(first.rotation_orders) == {"ZXY", ""}


def test_bandai1_body_is_plausible(bandai1: tuple[list[Path], list[Motion]]) -> None:
    _, motions = bandai1
    for m in motions:
        sk = m.skeleton
        pos = fk(m.slice(0, 1))[0]
        # Head_end sits on the Head joint (OFFSET 0 0 0), so the top of the
        # skeleton is below the top of the head: about 1.35 m standing.
        extent = pos[:, 1].max() - pos[:, 1].min()
        assert 1.0 < extent < 2.0, m.name
        lengths = sk.bone_lengths()
        chain = 0.0
        for start in ("Head_end", "Foot_L"):
            j = sk.index(start)
            while j > 0:
                chain += lengths[j]
                j = sk.parents[j]
        assert 1.3 < chain < 2.0, m.name
        feet = [sk.index(n) for n in ("Foot_L", "Foot_R", "Toes_L", "Toes_R", "Toes_L_end", "Toes_R_end")]
        assert -0.05 < pos[feet, 1].min() < 0.10, m.name
        assert pos[sk.index("Head"), 1] > pos[0, 1] > pos[feet, 1].min()


def test_bandai1_without_collapse_names_hips(bandai1_dir: Path) -> None:
    path = sorted((bandai1_dir / "data").glob("*.bvh"))[0]
    with pytest.raises(MocapFormatError, match="'Hips'") as e:
        read_bvh(path, collapse_static_root=False)
    assert e.value.line == 6


def test_bandai1_write_read_within_1mm(tmp_path: Path, bandai1: tuple[list[Path], list[Motion]]) -> None:
    _, motions = bandai1
    for m in motions[::17] + [m for m in motions if m.name.endswith("walk_normal_002")]:
        write_bvh(m, tmp_path / "o.bvh")
        back = read_bvh(tmp_path / "o.bvh")
        assert back.skeleton.names == m.skeleton.names
        assert np.max(np.abs(fk(back) - fk(m))) < 1e-3, m.name
        assert back.fps == m.fps


@pytest.fixture(scope="module")
def smallest_bandai1(bandai1_dir: Path) -> bytes:
    return min((f.read_bytes() for f in (bandai1_dir / "data").glob("*.bvh")), key=len)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_bandai1_truncated_reads_or_raises(
    scratch: Path, smallest_bandai1: bytes, data: st.DataObject
) -> None:
    raw = smallest_bandai1
    cut = data.draw(st.integers(0, len(raw) - 1))
    try:
        read_bvh(write(scratch, raw[:cut]))
    except MocapFormatError:
        return
    assert cut > raw.rstrip().rfind(b" ")


@pytest.mark.slow
def test_bandai2_sample() -> None:
    root = Path("/tmp/bandai2/Bandai-Namco-Research-Motiondataset-2/data")
    if not root.is_dir():
        pytest.skip(f"unpack bandai-dataset-2.tar.zst to {root.parent.parent} to run")
    files = sorted(root.glob("*.bvh"))
    assert len(files) == 2902
    names = None
    for f in files[::58]:
        m = read_bvh(f)
        assert m.n_frames == declared_frames(f)
        names = names or m.skeleton.names
        assert m.skeleton.names == names and names[0] == "Hips"


def test_units_given_as_a_number_string() -> None:
    from sparsemocap.bvh import units_to_metres

    assert units_to_metres("0.01") == units_to_metres("cm") == 0.01
    with pytest.raises(SparsemocapError, match="unknown length unit"):
        units_to_metres("furlong")
    with pytest.raises(SparsemocapError, match="positive"):
        units_to_metres("-1")


def test_many_end_sites_are_named_in_linear_time(tmp_path: Path) -> None:
    """Issue 13, item 9: 8,000 End Sites of one joint (208 KB) took 10.5 s (O(n²) naming).

    The names are those of the quadratic rule: ``<parent>_end``, then
    ``_end_2``, ``_end_3``, ... skipping names a joint already has.
    """
    n = 8000
    sites = "".join("  End Site\n  {\n    OFFSET 0 0 1\n  }\n" for _ in range(n))
    joint = "  JOINT Hips_end_3\n  {\n    OFFSET 0 1 0\n    CHANNELS 3 Zrotation Xrotation Yrotation\n"
    joint += "    End Site\n    {\n      OFFSET 0 1 0\n    }\n  }\n"
    text = (
        "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n"
        "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
        f"{joint}{sites}}}\nMOTION\nFrames: 1\nFrame Time: 0.01\n" + " ".join(["0"] * 9) + "\n"
    )
    names = read_bvh(write(tmp_path, text)).skeleton.names
    ends = [nm for nm in names if nm.startswith("Hips_end") and nm not in ("Hips_end_3", "Hips_end_3_end")]
    expected = ["Hips_end", "Hips_end_2"] + [f"Hips_end_{k}" for k in range(4, n + 2)]
    assert ends[: len(expected)] == expected
    assert "Hips_end_3_end" in names and len(set(names)) == len(names) == n + 3


@pytest.mark.timeout(30)
def test_fifo_directory_and_device_are_refused_without_blocking(tmp_path: Path) -> None:
    """``Path.read_bytes`` on a FIFO waits forever for a writer; the readers must not."""
    from sparsemocap.asf_amc import read_asf

    fifo = tmp_path / "pipe.bvh"
    os.mkfifo(fifo)
    for reader in (read_bvh, read_asf):
        with pytest.raises(MocapFormatError, match=r"pipe.bvh: is a FIFO \(named pipe\), not a regular file"):
            reader(fifo)
    with pytest.raises(MocapFormatError, match="is a directory, not a regular file"):
        read_bvh(tmp_path)
    with pytest.raises(MocapFormatError, match="is a character device, not a regular file"):
        read_bvh("/dev/zero")
    with pytest.raises(FileNotFoundError):
        read_bvh(tmp_path / "absent.bvh")
