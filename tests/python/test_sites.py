"""Sensor sites: profiles, default placement, site files, sensor lists."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mocap_fixtures import BONES
from scipy.spatial.transform import Rotation

from sparsemocap.errors import SensorError
from sparsemocap.sites import (
    CANONICAL_SITES,
    SensorSite,
    default_sites,
    detect_profile,
    extremity_nodes,
    hip_nodes,
    load_site_file,
    parse_sensor_list,
    resolve_sites,
)
from sparsemocap.skeleton import Skeleton

ASF_UNIT = 0.0254 / 0.45  # metres per ASF length unit at `length 0.45`


def asf_skeleton(scale: float = 1.0) -> Skeleton:
    """The fixtures' HDM05-style skeleton as nodes (rest pose world-aligned)."""
    vec = {}
    for name, _parent, direction, length, _dof in BONES:
        d = np.asarray(direction, float)
        vec[name] = d / np.linalg.norm(d) * length * ASF_UNIT * scale
    parents_of = {name: parent for name, parent, *_ in BONES}
    has_child = set(parents_of.values())
    names, parents, offsets = ["root"], [-1], [np.zeros(3)]
    for name, parent, *_ in BONES:
        names.append(name)
        parents.append(names.index(parent))
        offsets.append(np.zeros(3) if parent == "root" else vec[parent])
        if name not in has_child:
            names.append(name + "_end")
            parents.append(names.index(name))
            offsets.append(vec[name])
    # end nodes were appended right after their bone: still topological
    is_end = [n.endswith("_end") for n in names]
    return Skeleton(
        tuple(names),
        np.array(parents),
        np.array(offsets),
        tuple("" if e else "XYZ" for e in is_end),
        np.array(is_end),
        name="asf-test",
    )


BANDAI_NODES = [  # name, parent, offset (m)
    ("Hips", None, (0, 0, 0)),
    ("Spine", "Hips", (0, 0.16, 0)),
    ("Chest", "Spine", (0, 0.09, 0)),
    ("Neck", "Chest", (0, 0.16, 0)),
    ("Head", "Neck", (0, 0.06, 0)),
    ("Head_end", "Head", (0, 0, 0)),
    ("Shoulder_L", "Chest", (0.05, 0.13, 0)),
    ("UpperArm_L", "Shoulder_L", (0.05, 0, 0)),
    ("LowerArm_L", "UpperArm_L", (0.24, 0, 0)),
    ("Hand_L", "LowerArm_L", (0.22, 0, 0)),
    ("Hand_L_end", "Hand_L", (0, 0, 0)),
    ("Shoulder_R", "Chest", (-0.05, 0.13, 0)),
    ("UpperArm_R", "Shoulder_R", (-0.05, 0, 0)),
    ("LowerArm_R", "UpperArm_R", (-0.24, 0, 0)),
    ("Hand_R", "LowerArm_R", (-0.22, 0, 0)),
    ("Hand_R_end", "Hand_R", (0, 0, 0)),
    ("UpperLeg_L", "Hips", (0.09, -0.02, 0)),
    ("LowerLeg_L", "UpperLeg_L", (0, -0.39, 0)),
    ("Foot_L", "LowerLeg_L", (0, -0.41, 0)),
    ("Toes_L", "Foot_L", (0, -0.05, 0.1)),
    ("Toes_L_end", "Toes_L", (0, 0, 0)),
    ("UpperLeg_R", "Hips", (-0.09, -0.02, 0)),
    ("LowerLeg_R", "UpperLeg_R", (0, -0.39, 0)),
    ("Foot_R", "LowerLeg_R", (0, -0.41, 0)),
    ("Toes_R", "Foot_R", (0, -0.05, 0.1)),
    ("Toes_R_end", "Toes_R", (0, 0, 0)),
]


def bandai_skeleton() -> Skeleton:
    names = [n for n, _, _ in BANDAI_NODES]
    parents = [-1 if p is None else names.index(p) for _, p, _ in BANDAI_NODES]
    is_end = [n.endswith("_end") for n in names]
    return Skeleton(
        tuple(names),
        np.array(parents),
        np.array([o for *_, o in BANDAI_NODES], float),
        tuple("" if e else "ZXY" for e in is_end),
        np.array(is_end),
        name="bandai-test",
    )


def test_detect_profiles() -> None:
    assert detect_profile(asf_skeleton()).name == "asf"
    assert detect_profile(bandai_skeleton()).name == "bandai"


def test_unknown_skeleton_is_refused_with_reason() -> None:
    sk = Skeleton(
        ("root", "a"), np.array([-1, 0]), np.zeros((2, 3)), ("XYZ", ""), np.array([False, True]), name="odd"
    )
    with pytest.raises(SensorError, match="odd.*no supported family.*lradius"):
        detect_profile(sk)
    with pytest.raises(SensorError):
        hip_nodes(sk)


def test_asf_default_sites_follow_the_bones() -> None:
    sk = asf_skeleton()
    sites = {s.name: s for s in default_sites(sk)}
    assert tuple(sites) == CANONICAL_SITES
    off = sk.offsets
    np.testing.assert_allclose(sites["lwrist"].offset, 0.9 * off[sk.index("lwrist")])
    np.testing.assert_allclose(sites["rankle"].offset, 0.9 * off[sk.index("rfoot")])
    np.testing.assert_allclose(sites["head"].offset, 0.5 * off[sk.index("head_end")])
    np.testing.assert_allclose(sites["chest"].offset, off[sk.index("lowerneck")])
    np.testing.assert_allclose(sites["pelvis"].offset, 0.0)
    assert [sites[n].joint for n in CANONICAL_SITES] == [
        "lradius",
        "rradius",
        "ltibia",
        "rtibia",
        "head",
        "thorax",
        "root",
    ]
    for s in sites.values():
        np.testing.assert_array_equal(s.mount, [0, 0, 0, 1])


def test_offsets_scale_with_the_performer() -> None:
    small, tall = default_sites(asf_skeleton(1.0)), default_sites(asf_skeleton(1.2))
    for a, b in zip(small, tall):
        np.testing.assert_allclose(b.offset, 1.2 * a.offset)


def test_bandai_default_sites() -> None:
    sk = bandai_skeleton()
    sites = {s.name: s for s in default_sites(sk)}
    assert sites["lwrist"].joint == "LowerArm_L"
    np.testing.assert_allclose(sites["lwrist"].offset, [0.198, 0, 0])
    np.testing.assert_allclose(sites["lankle"].offset, [0, -0.369, 0])
    assert sites["head"].joint == "Head" and not sites["head"].offset.any()
    np.testing.assert_allclose(sites["chest"].offset, [0, 0.08, 0])
    assert sites["pelvis"].joint == "Hips"


def test_hips_and_extremities() -> None:
    sk = asf_skeleton()
    left, right = hip_nodes(sk)
    assert (sk.names[left], sk.names[right]) == ("lfemur", "rfemur")
    excluded = {sk.names[j] for j in extremity_nodes(sk)}
    assert excluded == {
        "lhand",
        "lfingers",
        "lfingers_end",
        "lthumb",
        "lthumb_end",
        "ltoes",
        "ltoes_end",
        "rhand",
        "rfingers",
        "rfingers_end",
        "rthumb",
        "rthumb_end",
        "rtoes",
        "rtoes_end",
    }
    b = bandai_skeleton()
    assert [b.names[j] for j in hip_nodes(b)] == ["UpperLeg_L", "UpperLeg_R"]
    assert {b.names[j] for j in extremity_nodes(b)} == {
        "Hand_L",
        "Hand_L_end",
        "Hand_R",
        "Hand_R_end",
        "Toes_L",
        "Toes_L_end",
        "Toes_R",
        "Toes_R_end",
    }
    assert extremity_nodes(b) == sorted(extremity_nodes(b))


def test_sensor_site_validation_and_dict_round_trip() -> None:
    site = SensorSite("lwrist", "lradius", [0.1, 0, 0], [0, 0, 0, 2.0])
    np.testing.assert_allclose(site.mount, [0, 0, 0, 1])  # normalised
    assert SensorSite.from_dict(site.to_dict()) == site
    json.dumps(site.to_dict())
    with pytest.raises(SensorError, match="name"):
        SensorSite("bad name", "lradius")
    with pytest.raises(SensorError, match="offset"):
        SensorSite("a", "lradius", [0, 0])
    with pytest.raises(SensorError, match="mount"):
        SensorSite("a", "lradius", [0, 0, 0], [0, 0, 0, 0])
    with pytest.raises(SensorError, match="joint"):
        SensorSite.from_dict({"name": "a"})


SITE_TOML = """
[site.lwrist]
joint = "lwrist"
offset = [0.05, 0.0, 0.0]
mount_euler_deg = [30, 20, 10]
mount_order = "XYZ"

[site.thigh]
joint = "lfemur"
offset = [0, -0.2, 0.05]
mount_quat = [0, 0, 0.7071067811865476, 0.7071067811865476]
"""


def test_load_site_file_toml(tmp_path: Path) -> None:
    path = tmp_path / "sites.toml"
    path.write_text(SITE_TOML)
    sites = load_site_file(path)
    assert [s.name for s in sites] == ["lwrist", "thigh"]
    np.testing.assert_allclose(sites[0].offset, [0.05, 0, 0])
    expected = Rotation.from_euler("XYZ", [30, 20, 10], degrees=True)
    assert (Rotation.from_quat(sites[0].mount) * expected.inv()).magnitude() < 1e-12
    np.testing.assert_allclose(sites[1].mount, [0, 0, 2**-0.5, 2**-0.5])


def test_load_site_file_json_and_defaults(tmp_path: Path) -> None:
    path = tmp_path / "sites.json"
    path.write_text(json.dumps({"site": {"back": {"joint": "upperback"}}}))
    (site,) = load_site_file(path)
    assert site.joint == "upperback" and not site.offset.any()
    np.testing.assert_array_equal(site.mount, [0, 0, 0, 1])


@pytest.mark.parametrize(
    "body, match",
    [
        ("[site.a]\noffset = [0, 0, 0]\n", r"site\.a\.joint"),
        ('[site.a]\njoint = "x"\noffset = [0, 0]\n', r"site\.a\.offset"),
        ('[site.a]\njoint = "x"\noffset = [0, "1", 0]\n', r"site\.a\.offset"),
        ('[site.a]\njoint = "x"\noffset = [true, 0, 0]\n', r"site\.a\.offset"),
        ('[site.a]\njoint = "x"\ncolour = "red"\n', r"site\.a: unknown field.*colour"),
        ('[site.a]\njoint = "x"\nmount_quat = [0, 0, 0, 1]\nmount_euler_deg = [0, 0, 0]\n', "not both"),
        ('[site.a]\njoint = "x"\nmount_quat = [0, 0, 0, 0]\n', r"site\.a\.mount_quat"),
        ('[site.a]\njoint = "x"\nmount_euler_deg = [0, 0, 0]\nmount_order = "XXY"\n', "mount_order"),
        ('[site.a]\njoint = "x"\nmount_order = "XYZ"\n', "needs mount_euler_deg"),
        ('[site."bad name"]\njoint = "x"\n', "invalid site name"),
        ('[sites.a]\njoint = "x"\n', "only a 'site' table"),
        ('title = "x"\n', "only a 'site' table"),
        ("[site]\n", "no \\[site.NAME\\]"),
        ('[site.a\njoint = "x"\n', "TOML syntax error"),
    ],
)
def test_site_file_errors_name_file_and_field(tmp_path: Path, body: str, match: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(body)
    with pytest.raises(SensorError, match=match) as info:
        load_site_file(path)
    assert str(path) in str(info.value)


def test_site_file_json_syntax_error_has_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.json"
    path.write_text('{"site": {\n  "a": {"joint": }\n}}')
    with pytest.raises(SensorError, match=r"bad\.json:2: JSON syntax"):
        load_site_file(path)


def test_site_file_suffix_and_missing(tmp_path: Path) -> None:
    with pytest.raises(SensorError, match=r"\.toml or \.json"):
        load_site_file(tmp_path / "sites.yaml")
    with pytest.raises(SensorError, match="cannot read"):
        load_site_file(tmp_path / "absent.toml")


def test_resolve_sites_overrides_and_adds(tmp_path: Path) -> None:
    path = tmp_path / "sites.toml"
    path.write_text(SITE_TOML)
    sk = asf_skeleton()
    sites = resolve_sites(sk, ["lwrist", "rwrist", "thigh"], load_site_file(path))
    assert [s.joint for s in sites] == ["lwrist", "rradius", "lfemur"]
    bad = [SensorSite("lwrist", "nosuchbone")]
    with pytest.raises(SensorError, match="no node 'nosuchbone'"):
        resolve_sites(sk, ["lwrist"], bad)
    with pytest.raises(SensorError, match="no rule for site 'thigh'"):
        resolve_sites(sk, ["thigh"])


def test_resolve_sites_on_unknown_skeleton_needs_a_site_file() -> None:
    sk = Skeleton(
        ("root", "a"), np.array([-1, 0]), np.zeros((2, 3)), ("XYZ", ""), np.array([False, True]), name="odd"
    )
    (site,) = resolve_sites(sk, ["x"], [SensorSite("x", "a")])
    assert site.joint == "a"
    with pytest.raises(SensorError, match="no supported family"):
        resolve_sites(sk, ["lwrist"])


def test_parse_sensor_list() -> None:
    assert parse_sensor_list("lwrist, rwrist ,lankle") == ["lwrist", "rwrist", "lankle"]
    assert parse_sensor_list("thigh", known=["thigh"]) == ["thigh"]
    for text, match in [
        ("", "empty"),
        ("lwrist,,rwrist", "empty name"),
        ("lwrist,elbow", "unknown sensor site 'elbow'"),
        ("lwrist,lwrist", "listed twice"),
    ]:
        with pytest.raises(SensorError, match=match):
            parse_sensor_list(text)


def test_real_skeletons(hdm05_dir: Path, bandai1_dir: Path) -> None:
    from sparsemocap.asf_amc import read_asf
    from sparsemocap.bvh import read_bvh

    sk = read_asf(hdm05_dir / "asf" / "HDM_bd.asf").skeleton
    sites = {s.name: s for s in default_sites(sk)}
    # the HDM_bd radius is 3.00391 ASF units long
    assert np.linalg.norm(sites["lwrist"].offset) == pytest.approx(0.9 * 3.00391 * ASF_UNIT, rel=1e-4)
    bvh = sorted((bandai1_dir / "data").glob("*.bvh"))[0]
    b = read_bvh(bvh, units="cm").skeleton
    assert detect_profile(b).name == "bandai"
    assert {s.joint for s in default_sites(b)} == {
        "LowerArm_L",
        "LowerArm_R",
        "LowerLeg_L",
        "LowerLeg_R",
        "Head",
        "Chest",
        "Hips",
    }
