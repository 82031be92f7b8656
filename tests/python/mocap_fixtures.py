"""Tiny synthetic mocap files written by the tests themselves.

``write_asf`` writes a small HDM05-style skeleton (the bone names the sensor
sites need, ASF ``length 0.45`` units, degrees) and ``write_amc`` a motion on
it whose angles follow slow sinusoids, so that accelerations are smooth and
non-zero.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

# name, parent, direction, length (ASF units), dof
BONES = [
    ("lhipjoint", "root", (1, -1, 0), 1.5, ""),
    ("lfemur", "lhipjoint", (0, -1, 0), 7.5, "rx ry rz"),
    ("ltibia", "lfemur", (0, -1, 0), 7.0, "rx"),
    ("lfoot", "ltibia", (0, 0, 1), 2.5, "rx rz"),
    ("ltoes", "lfoot", (0, 0, 1), 1.0, "rx"),
    ("rhipjoint", "root", (-1, -1, 0), 1.5, ""),
    ("rfemur", "rhipjoint", (0, -1, 0), 7.5, "rx ry rz"),
    ("rtibia", "rfemur", (0, -1, 0), 7.0, "rx"),
    ("rfoot", "rtibia", (0, 0, 1), 2.5, "rx rz"),
    ("rtoes", "rfoot", (0, 0, 1), 1.0, "rx"),
    ("lowerback", "root", (0, 1, 0), 2.0, "rx ry rz"),
    ("upperback", "lowerback", (0, 1, 0), 2.0, "rx ry rz"),
    ("thorax", "upperback", (0, 1, 0), 2.0, "rx ry rz"),
    ("lowerneck", "thorax", (0, 1, 0), 1.5, "rx ry rz"),
    ("upperneck", "lowerneck", (0, 1, 0), 1.5, "rx ry rz"),
    ("head", "upperneck", (0, 1, 0), 1.5, "rx ry rz"),
    ("lclavicle", "thorax", (1, 0, 0), 3.0, "ry rz"),
    ("lhumerus", "lclavicle", (1, 0, 0), 5.0, "rx ry rz"),
    ("lradius", "lhumerus", (1, 0, 0), 4.5, "rx"),
    ("lwrist", "lradius", (1, 0, 0), 1.5, "ry"),
    ("lhand", "lwrist", (1, 0, 0), 1.0, "rx rz"),
    ("lfingers", "lhand", (1, 0, 0), 0.5, "rx"),
    ("lthumb", "lhand", (1, 0, 1), 0.5, "rx rz"),
    ("rclavicle", "thorax", (-1, 0, 0), 3.0, "ry rz"),
    ("rhumerus", "rclavicle", (-1, 0, 0), 5.0, "rx ry rz"),
    ("rradius", "rhumerus", (-1, 0, 0), 4.5, "rx"),
    ("rwrist", "rradius", (-1, 0, 0), 1.5, "ry"),
    ("rhand", "rwrist", (-1, 0, 0), 1.0, "rx rz"),
    ("rfingers", "rhand", (-1, 0, 0), 0.5, "rx"),
    ("rthumb", "rhand", (-1, 0, 1), 0.5, "rx rz"),
]

#: the four classes of the small held-out HDM05 database (conftest's
#: ``hdm05_small4``; docs/accuracy.md (l), (n))
SMALL4_CLASSES = ("jogLeftCircle4StepsRstart", "squat1Reps", "kickLFront1Reps", "grabHighR")


def write_asf(path: Path, scale: float = 1.0) -> Path:
    """Write the skeleton; ``scale`` multiplies every bone length."""
    lines = [
        ":version 1.10",
        ":name TEST",
        ":units",
        "  mass 1.0",
        "  length 0.45",
        "  angle deg",
        ":documentation",
        "  synthetic test skeleton",
        ":root",
        "   order TX TY TZ RX RY RZ",
        "   axis XYZ",
        "   position 0 0 0",
        "   orientation 0 0 0",
        ":bonedata",
    ]
    for i, (name, _parent, direction, length, dof) in enumerate(BONES, 1):
        d = np.asarray(direction, float)
        d /= np.linalg.norm(d)
        lines += [
            "  begin",
            f"     id {i}",
            f"     name {name}",
            f"     direction {d[0]:.6f} {d[1]:.6f} {d[2]:.6f}",
            f"     length {length * scale:.6f}",
            "     axis 0 0 0  XYZ",
        ]
        if dof:
            lines.append(f"    dof {dof}")
            lines.append("    limits " + "\n           ".join("(-180.0 180.0)" for _ in dof.split()))
        lines.append("  end")
    lines += [":hierarchy", "  begin"]
    children: dict[str, list[str]] = {}
    for name, parent, *_ in BONES:
        children.setdefault(parent, []).append(name)
    for parent, kids in children.items():
        lines.append(f"    {parent} {' '.join(kids)}")
    lines += ["  end", ""]
    path.write_text("\n".join(lines), encoding="ascii")
    return path


def amc_values(
    n_frames: int, fps: float = 120.0, walk_speed: float = 0.0, freq: float = 0.8
) -> list[dict[str, list[float]]]:
    """Per-frame dof values (degrees, ASF length units for the root); ``freq`` in Hz."""
    frames = []
    for f in range(n_frames):
        t = f / fps
        s = np.sin(2 * np.pi * freq * t)
        c = np.cos(2 * np.pi * freq * t)
        values = {"root": [0.0, 17.0 + 0.3 * s, walk_speed * t / 0.056444, 2 * s, 10 * t, 1.5 * c]}
        for name, _parent, _d, _l, dof in BONES:
            if not dof:
                continue
            n = len(dof.split())
            amp = 25.0 if name in ("lfemur", "rfemur", "lhumerus", "rhumerus") else 8.0
            phase = 0.0 if name.startswith("l") else np.pi
            values[name] = [amp * np.sin(2 * np.pi * freq * t + phase + k) for k in range(n)]
        frames.append(values)
    return frames


def write_amc(
    path: Path,
    n_frames: int = 240,
    fps: float = 120.0,
    walk_speed: float = 0.0,
    first_frame: int = 1,
    freq: float = 0.8,
) -> Path:
    """Write a motion on the skeleton of :func:`write_asf`."""
    lines = ["#!OML:ASF synthetic", ":FULLY-SPECIFIED", ":DEGREES"]
    for k, values in enumerate(amc_values(n_frames, fps, walk_speed, freq)):
        lines.append(str(first_frame + k))
        for name, vals in values.items():
            lines.append(name + " " + " ".join(f"{v:.6f}" for v in vals))
    lines.append("")
    path.write_text("\n".join(lines), encoding="ascii")
    return path


def write_performer(
    folder: Path, performer: str, motion_class: str, takes: int = 1, n_frames: int = 240, scale: float = 1.0
) -> list[Path]:
    """Write ``HDM_<performer>.asf`` and ``takes`` AMC files in HDM05 naming."""
    (folder / "asf").mkdir(parents=True, exist_ok=True)
    (folder / "amc" / motion_class).mkdir(parents=True, exist_ok=True)
    write_asf(folder / "asf" / f"HDM_{performer}.asf", scale=scale)
    out = []
    for k in range(takes):
        p = folder / "amc" / motion_class / f"HDM_{performer}_{motion_class}_{k + 1:03d}_120.amc"
        # takes differ in tempo, so that their accelerations differ
        out.append(write_amc(p, n_frames=n_frames + 17 * k, walk_speed=0.5 * k, freq=0.8 + 0.35 * k))
    return out


def build_two_walkers(corpus: Path, out: Path):
    """A small database: performers aa and bb (5 % taller), two walking takes each."""
    from sparsemocap.database import build_database

    write_performer(corpus, "aa", "walk", takes=2, n_frames=200)
    write_performer(corpus, "bb", "walk", takes=2, n_frames=160, scale=1.05)
    return build_database([corpus], out)
