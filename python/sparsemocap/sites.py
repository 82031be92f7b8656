"""Sensor sites: where a (virtual or real) accelerometer sits on the skeleton.

A :class:`SensorSite` is a node of the skeleton plus a rest offset in that
node's local frame (metres) and a mounting rotation (sensor-to-node, x-first
quaternion).  The sensor moves rigidly with its node::

    p_sensor = p_node + G_node · offset        R_sensor = G_node · mount

Canonical sites (:data:`CANONICAL_SITES`) are mapped to the nodes of each
supported skeleton family by a :class:`SkeletonProfile`:

=========  ==========================================  =========================
site       ASF (HDM05, CMU)                            Bandai-Namco BVH
=========  ==========================================  =========================
lwrist     ``lradius``, 90 % toward ``lwrist``         ``LowerArm_L``, 90 % toward ``Hand_L``
rwrist     ``rradius``, 90 % toward ``rwrist``         ``LowerArm_R``, 90 % toward ``Hand_R``
lankle     ``ltibia``, 90 % toward ``lfoot``           ``LowerLeg_L``, 90 % toward ``Foot_L``
rankle     ``rtibia``, 90 % toward ``rfoot``           ``LowerLeg_R``, 90 % toward ``Foot_R``
head       ``head``, 50 % toward its end node          ``Head`` (its end site has zero length)
chest      ``thorax``, at its distal end               ``Chest``, 50 % toward ``Neck``
pelvis     ``root``                                    ``Hips``
=========  ==========================================  =========================

Why these numbers: a wrist or ankle strap sits on the forearm or shank just
proximal to the joint, so 90 % along the bone.  A head sensor (headband, cap)
sits around the skull, not on its crown, hence the middle of the head bone.
The ASF thorax ends at the top of the sternum; the Bandai ``Chest`` node sits
at the bottom of the rib cage, so half way to ``Neck`` is mid-sternum.

The default mount is the identity: the sensor axes are the node's local axes.
For ASF skeletons in their rest pose these are world-aligned (+X the body's
left, +Y up, +Z forward), so a sensor on a motionless T-pose reads +9.81 m/s²
on its Y axis.  The Bandai BVH joint frames follow that file's own convention
(bones along local X).  Compare features only between skeletons of one family,
or give explicit mounts in a site file (:func:`load_site_file`).
"""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import SensorError
from .skeleton import Skeleton

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on 3.9/3.10 only
    import tomli as tomllib

__all__ = [
    "CANONICAL_SITES",
    "SensorSite",
    "SiteRule",
    "SkeletonProfile",
    "PROFILES",
    "detect_profile",
    "default_sites",
    "resolve_sites",
    "validate_sites",
    "load_site_file",
    "parse_sensor_list",
    "hip_nodes",
    "extremity_nodes",
]

#: Canonical site names, in the order the database stores them.
CANONICAL_SITES: tuple[str, ...] = ("lwrist", "rwrist", "lankle", "rankle", "head", "chest", "pelvis")

_SITE_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_IDENTITY_QUAT = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True, eq=False)
class SensorSite:
    """One sensor rigidly attached to a skeleton node.

    Attributes:
        name: site name (``lwrist`` …); letters, digits and ``_``.
        joint: name of the node the sensor is attached to.
        offset: ``[3]`` position of the sensor in the node's local frame, metres.
        mount: ``[4]`` x-first unit quaternion, sensor frame to node frame.
    """

    name: str
    joint: str
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    mount: np.ndarray = field(default_factory=lambda: np.array(_IDENTITY_QUAT))

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _SITE_NAME.match(self.name):
            raise SensorError(
                f"invalid sensor site name {self.name!r} "
                "(use letters, digits and '_', starting with a letter)"
            )
        if not isinstance(self.joint, str) or not self.joint:
            raise SensorError(f"sensor site {self.name!r}: joint must be a node name")
        offset = np.array(self.offset, dtype=np.float64)
        mount = np.array(self.mount, dtype=np.float64)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise SensorError(f"sensor site {self.name!r}: offset must be 3 finite numbers")
        norm = float(np.linalg.norm(mount)) if mount.shape == (4,) else 0.0
        if mount.shape != (4,) or not np.isfinite(norm) or norm < 1e-9:
            raise SensorError(f"sensor site {self.name!r}: mount must be a non-zero x-first quaternion")
        mount = mount / norm
        for arr in (offset, mount):
            arr.setflags(write=False)
        object.__setattr__(self, "offset", offset)
        object.__setattr__(self, "mount", mount)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SensorSite):
            return NotImplemented
        return (
            self.name == other.name
            and self.joint == other.joint
            and bool(np.array_equal(self.offset, other.offset))
            and bool(np.array_equal(self.mount, other.mount))
        )

    __hash__ = None  # type: ignore[assignment]  # mutable-looking arrays: not hashable

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form, as stored in database manifests."""
        return {
            "name": self.name,
            "joint": self.joint,
            "offset": self.offset.tolist(),
            "mount": self.mount.tolist(),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SensorSite:
        """Inverse of :meth:`to_dict`."""
        try:
            return cls(
                name=d["name"],
                joint=d["joint"],
                offset=d.get("offset", (0.0, 0.0, 0.0)),
                mount=d.get("mount", _IDENTITY_QUAT),
            )
        except KeyError as exc:
            raise SensorError(f"sensor site description lacks {exc.args[0]!r}") from None


@dataclass(frozen=True)
class SiteRule:
    """How a skeleton family places one canonical site.

    The site sits on node ``joint`` at ``fraction`` of the way from the node to
    the node ``toward`` (the bone's distal end); ``toward=None`` means the
    skeleton's :meth:`~Skeleton.bone_end` of ``joint``.  The offset is
    ``fraction * offsets[toward]``, valid because ``toward`` is a child of
    ``joint`` and child offsets are expressed in the parent's frame.
    """

    joint: str
    fraction: float = 0.0
    toward: str | None = None


@dataclass(frozen=True)
class SkeletonProfile:
    """Everything sparsemocap needs to know about one skeleton family.

    Attributes:
        name: short label (``"asf"``, ``"bandai"``).
        description: human readable.
        rules: canonical site name to :class:`SiteRule`.
        left_hip, right_hip: nodes whose left-minus-right axis gives the heading.
        extremities: nodes excluded from the reduced joint set, together with
            all their descendants (end nodes included).
    """

    name: str
    description: str
    rules: Mapping[str, SiteRule]
    left_hip: str
    right_hip: str
    extremities: tuple[str, ...]

    def required_nodes(self) -> list[str]:
        """Node names a skeleton must have to use this profile."""
        names = []
        for rule in self.rules.values():
            names.append(rule.joint)
            if rule.toward is not None:
                names.append(rule.toward)
        names += [self.left_hip, self.right_hip, *self.extremities]
        return list(dict.fromkeys(names))

    def missing_nodes(self, skeleton: Skeleton) -> list[str]:
        """Required nodes that ``skeleton`` lacks (empty when it matches)."""
        return [n for n in self.required_nodes() if n not in skeleton]


ASF_PROFILE = SkeletonProfile(
    name="asf",
    description="ASF/AMC skeletons with HDM05/CMU bone names",
    rules={
        "lwrist": SiteRule("lradius", 0.9, "lwrist"),
        "rwrist": SiteRule("rradius", 0.9, "rwrist"),
        "lankle": SiteRule("ltibia", 0.9, "lfoot"),
        "rankle": SiteRule("rtibia", 0.9, "rfoot"),
        "head": SiteRule("head", 0.5, None),  # None: the bone's end node (head_end)
        "chest": SiteRule("thorax", 1.0, "lowerneck"),
        "pelvis": SiteRule("root"),
    },
    left_hip="lfemur",
    right_hip="rfemur",
    extremities=("lhand", "lfingers", "lthumb", "ltoes", "rhand", "rfingers", "rthumb", "rtoes"),
)

BANDAI_PROFILE = SkeletonProfile(
    name="bandai",
    description="Bandai-Namco research motion BVH (joint_Root collapsed)",
    rules={
        "lwrist": SiteRule("LowerArm_L", 0.9, "Hand_L"),
        "rwrist": SiteRule("LowerArm_R", 0.9, "Hand_R"),
        "lankle": SiteRule("LowerLeg_L", 0.9, "Foot_L"),
        "rankle": SiteRule("LowerLeg_R", 0.9, "Foot_R"),
        "head": SiteRule("Head"),
        "chest": SiteRule("Chest", 0.5, "Neck"),
        "pelvis": SiteRule("Hips"),
    },
    left_hip="UpperLeg_L",
    right_hip="UpperLeg_R",
    extremities=("Hand_L", "Hand_R", "Toes_L", "Toes_R"),
)

#: Supported skeleton families, tried in this order by :func:`detect_profile`.
PROFILES: tuple[SkeletonProfile, ...] = (ASF_PROFILE, BANDAI_PROFILE)


def detect_profile(skeleton: Skeleton) -> SkeletonProfile:
    """The :class:`SkeletonProfile` whose node names ``skeleton`` has.

    Raises:
        SensorError: no profile matches; the message lists what each lacks.
    """
    reasons = []
    for profile in PROFILES:
        missing = profile.missing_nodes(skeleton)
        if not missing:
            return profile
        shown = ", ".join(missing[:6]) + (", …" if len(missing) > 6 else "")
        total = len(profile.required_nodes())
        reasons.append(
            f"{profile.name} ({profile.description}) lacks {len(missing)} of its {total} nodes: {shown}"
        )
    raise SensorError(
        f"skeleton {skeleton.name!r} is of no supported family: "
        + "; ".join(reasons)
        + ". Define its sensor sites in a site file (--sites)."
    )


def default_sites(
    skeleton: Skeleton, names: Sequence[str] = CANONICAL_SITES, profile: SkeletonProfile | None = None
) -> list[SensorSite]:
    """Canonical sites placed on ``skeleton`` by its profile's rules.

    Offsets are computed from this skeleton's own bone offsets, so a site
    sits at the same relative place on every performer.  Mounts are identity.
    """
    profile = profile or detect_profile(skeleton)
    sites = []
    for name in names:
        rule = profile.rules.get(name)
        if rule is None:
            raise SensorError(
                f"profile {profile.name!r} has no rule for site {name!r}; "
                f"known sites: {', '.join(profile.rules)}"
            )
        j = skeleton.index(rule.joint)
        end = skeleton.bone_end(j) if rule.toward is None else skeleton.index(rule.toward)
        offset = rule.fraction * skeleton.offsets[end] if end != j else np.zeros(3)
        sites.append(SensorSite(name, rule.joint, offset))
    return sites


def validate_sites(skeleton: Skeleton, sites: Iterable[SensorSite]) -> None:
    """Raise :class:`SensorError` if a site's joint is missing or names repeat."""
    seen: set[str] = set()
    for site in sites:
        if site.name in seen:
            raise SensorError(f"sensor site {site.name!r} is defined twice")
        seen.add(site.name)
        if site.joint not in skeleton:
            raise SensorError(
                f"sensor site {site.name!r}: skeleton {skeleton.name!r} has no node {site.joint!r}"
            )


def resolve_sites(
    skeleton: Skeleton, names: Sequence[str] = CANONICAL_SITES, extra: Sequence[SensorSite] = ()
) -> list[SensorSite]:
    """The sites ``names`` for ``skeleton``: ``extra`` sites (e.g. from
    :func:`load_site_file`) override or add to the profile's defaults.

    A skeleton of no known family works when ``extra`` defines every name.
    """
    by_name = {s.name: s for s in extra}
    need_defaults = [n for n in names if n not in by_name]
    if need_defaults:
        for site in default_sites(skeleton, need_defaults):
            by_name[site.name] = site
    sites = [by_name[n] for n in names]
    validate_sites(skeleton, sites)
    return sites


def parse_sensor_list(text: str, known: Iterable[str] = CANONICAL_SITES) -> list[str]:
    """Parse ``"lwrist,rwrist"`` into site names, checked against ``known``.

    Raises:
        SensorError: empty list, empty item, duplicate or unknown name.
    """
    known = list(known)
    names = [part.strip() for part in str(text).split(",")]
    if names == [""]:
        raise SensorError("the sensor list is empty")
    for name in names:
        if not name:
            raise SensorError(f"empty name in sensor list {text!r}")
        if name not in known:
            raise SensorError(f"unknown sensor site {name!r}; known: {', '.join(known)}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise SensorError(f"sensor site listed twice: {', '.join(dup)}")
    return names


def hip_nodes(skeleton: Skeleton) -> tuple[int, int]:
    """Indices of the (left, right) hip nodes that define the heading."""
    profile = detect_profile(skeleton)
    return skeleton.index(profile.left_hip), skeleton.index(profile.right_hip)


def extremity_nodes(skeleton: Skeleton) -> list[int]:
    """Sorted indices of the nodes excluded from the reduced joint set:
    the profile's hands, fingers, thumbs and toes and all their descendants."""
    profile = detect_profile(skeleton)
    excluded = {skeleton.index(n) for n in profile.extremities}
    for j in range(skeleton.n_nodes):  # topological order: parents come first
        if skeleton.parents[j] in excluded:
            excluded.add(j)
    return sorted(excluded)


# --------------------------------------------------------------------------- site files

_SITE_KEYS = {"joint", "offset", "mount_euler_deg", "mount_order", "mount_quat"}


def load_site_file(path: str | PathLike[str]) -> list[SensorSite]:
    """Read sensor sites from a TOML (``.toml``) or JSON (``.json``) file.

    Schema (TOML shown; JSON has the same nesting ``{"site": {NAME: {...}}}``)::

        [site.lwrist]
        joint = "lradius"            # node name (required)
        offset = [0.15, 0.0, 0.0]    # metres, node's local frame (default 0)
        mount_euler_deg = [0, 90, 0] # sensor-to-node rotation as Euler angles …
        mount_order = "XYZ"          # … scipy order: upper case intrinsic, lower extrinsic
        # or: mount_quat = [x, y, z, w]

    Raises:
        SensorError: unreadable file, syntax error, unknown key, wrong type;
            the message names the file and the field.
    """
    path = Path(path)
    data = _read_structured(path)
    if not isinstance(data, dict) or set(data) - {"site"}:
        extra = sorted(set(data) - {"site"}) if isinstance(data, dict) else []
        raise SensorError(
            f"{path}: the top level must hold only a 'site' table"
            + (f" (unknown: {', '.join(extra)})" if extra else "")
        )
    table = data.get("site")
    if not isinstance(table, dict) or not table:
        raise SensorError(f"{path}: no [site.NAME] tables found")
    return [_parse_site(path, name, spec) for name, spec in table.items()]


def _read_structured(path: Path) -> Any:
    suffix = path.suffix.lower()
    if suffix not in (".toml", ".json"):
        raise SensorError(f"{path}: site files must end in .toml or .json")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise SensorError(f"{path}: cannot read site file: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
        return tomllib.loads(text) if suffix == ".toml" else json.loads(text)
    except UnicodeDecodeError as exc:
        raise SensorError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise SensorError(f"{path}:{exc.lineno}: JSON syntax error: {exc.msg}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SensorError(f"{path}: TOML syntax error: {exc}") from None


def _numbers(path: Path, where: str, value: Any, n: int) -> np.ndarray:
    ok = (
        isinstance(value, list)
        and len(value) == n
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    )
    arr = np.asarray(value, dtype=np.float64) if ok else None
    if arr is None or not np.all(np.isfinite(arr)):
        raise SensorError(f"{path}: {where} must be a list of {n} finite numbers, got {value!r}")
    return arr


def _parse_site(path: Path, name: Any, spec: Any) -> SensorSite:
    where = f"site.{name}"
    if not isinstance(name, str) or not _SITE_NAME.match(name):
        raise SensorError(f"{path}: {where}: invalid site name (letters, digits, '_')")
    if not isinstance(spec, dict):
        raise SensorError(f"{path}: {where} must be a table")
    unknown = sorted(set(spec) - _SITE_KEYS)
    if unknown:
        raise SensorError(
            f"{path}: {where}: unknown field(s) {', '.join(unknown)}; "
            f"allowed: {', '.join(sorted(_SITE_KEYS))}"
        )
    joint = spec.get("joint")
    if not isinstance(joint, str) or not joint:
        raise SensorError(f"{path}: {where}.joint is required and must be a node name")
    offset = _numbers(path, f"{where}.offset", spec["offset"], 3) if "offset" in spec else np.zeros(3)
    return SensorSite(name, joint, offset, _parse_mount(path, where, spec))


def _parse_mount(path: Path, where: str, spec: Mapping[str, Any]) -> np.ndarray:
    if "mount_quat" in spec and ("mount_euler_deg" in spec or "mount_order" in spec):
        raise SensorError(f"{path}: {where}: give mount_quat or mount_euler_deg, not both")
    if "mount_quat" in spec:
        q = _numbers(path, f"{where}.mount_quat", spec["mount_quat"], 4)
        if np.linalg.norm(q) < 1e-9:
            raise SensorError(f"{path}: {where}.mount_quat must not be zero")
        return q / np.linalg.norm(q)
    if "mount_order" in spec and "mount_euler_deg" not in spec:
        raise SensorError(f"{path}: {where}.mount_order needs mount_euler_deg")
    if "mount_euler_deg" not in spec:
        return np.array(_IDENTITY_QUAT)
    angles = _numbers(path, f"{where}.mount_euler_deg", spec["mount_euler_deg"], 3)
    order = spec.get("mount_order", "XYZ")
    if not (
        isinstance(order, str)
        and re.fullmatch(r"[XYZ]{3}|[xyz]{3}", order)
        and all(a != b for a, b in zip(order, order[1:]))
    ):
        raise SensorError(
            f"{path}: {where}.mount_order must be three axes like 'XYZ' "
            f"(intrinsic) or 'xyz' (extrinsic), got {order!r}"
        )
    return Rotation.from_euler(order, angles, degrees=True).as_quat()
