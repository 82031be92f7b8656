"""Write the seed corpus of every fuzz target, from tiny synthetic mocap.

Usage::

    python tests/fuzz/make_seeds.py OUT_DIR

writes ``OUT_DIR/<target>/seed-*`` for the Python targets (``asf``, ``amc``,
``bvh``, ``recording``) and the C++ ones (``json``, ``npy_header``,
``database``).  Everything is made here from the tests' synthetic skeleton
(``tests/python/mocap_fixtures.py``): no real mocap is read or committed.
The ``database`` seeds use the container format of ``fuzz_database.cpp``.
"""

from __future__ import annotations

import json
import struct
import sys
import tempfile
from pathlib import Path

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE.parent / "python"))

from mocap_fixtures import write_amc, write_asf  # noqa: E402

#: The arrays of a database, in the order of Database::array_names() (C++).
ARRAY_NAMES = (
    "accelerations",
    "free_accelerations",
    "site_positions",
    "site_orientations",
    "root_velocity",
    "root_height",
    "root_yaw_rate",
    "rotations",
    "joint_positions",
    "clip_index",
    "frame_index",
)

HAND_BVH = """\
HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Knee
  {
    OFFSET 0 -40 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 0 10
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
0 100 0 0 0 0 0 0 0
10 100 0 90 0 0 90 0 0
"""


def _container(files: list[tuple[int, bytes]], verify: bool) -> bytes:
    """The input format of fuzz_database.cpp."""
    out = bytearray()
    for which, data in files:
        out += struct.pack("<BI", which, len(data)) + data
    out += bytes([1 if verify else 0])
    return bytes(out)


def write_seeds(out: Path) -> dict[str, int]:
    """Write every target's seeds under ``out``; returns seeds per target."""
    from sparsemocap.asf_amc import read_asf_amc
    from sparsemocap.bvh import write_bvh
    from sparsemocap.database import build_database
    from sparsemocap.recording import write_recording
    from sparsemocap.sites import resolve_sites
    from sparsemocap.virtual_sensors import simulate

    dirs = {t: out / t for t in ("asf", "amc", "bvh", "recording", "json", "npy_header", "database")}
    for d in dirs.values():
        d.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        data = tmp / "data"
        (data / "asf").mkdir(parents=True)
        (data / "amc" / "walk").mkdir(parents=True)
        asf = write_asf(data / "asf" / "HDM_aa.asf")
        amc = write_amc(data / "amc" / "walk" / "HDM_aa_walk_001_120.amc", n_frames=48)
        short_amc = write_amc(tmp / "short.amc", n_frames=3)
        (dirs["asf"] / "seed-tiny.asf").write_bytes(asf.read_bytes())
        (dirs["amc"] / "seed-walk.amc").write_bytes(amc.read_bytes())
        (dirs["amc"] / "seed-short.amc").write_bytes(short_amc.read_bytes())

        motion = read_asf_amc(short_amc, asf)
        write_bvh(motion, dirs["bvh"] / "seed-synthetic.bvh", precision=3)
        (dirs["bvh"] / "seed-hand.bvh").write_text(HAND_BVH, encoding="latin-1")

        sites = resolve_sites(motion.skeleton, ["lwrist", "rankle"])
        signals = simulate(read_asf_amc(amc, asf), sites, fps_out=30.0)
        for suffix, flag in ((".csv", 0), (".npz", 1)):
            rec = write_recording(tmp / f"rec{suffix}", signals)
            (dirs["recording"] / f"seed{suffix}").write_bytes(bytes([flag]) + Path(rec).read_bytes())

        db = tmp / "db"
        build_database([data / "amc"], db)
        manifest = (db / "manifest.json").read_bytes()
        (dirs["json"] / "seed-manifest.json").write_bytes(manifest)
        small = {"a": [1, -2.5e-3, True, None, "x\u00e9\U0001f600"], "b": {"c": []}}
        (dirs["json"] / "seed-small.json").write_text(json.dumps(small, ensure_ascii=True), encoding="utf-8")
        files = json.loads(manifest)["arrays"]
        blobs = [(0, manifest)]
        for k, name in enumerate(ARRAY_NAMES, start=1):
            raw = (db / files[name]["file"]).read_bytes()
            blobs.append((k, raw))
            (dirs["npy_header"] / f"seed-{name}.npy").write_bytes(raw[:256])
        (dirs["database"] / "seed-verify").write_bytes(_container(blobs, verify=True))
        (dirs["database"] / "seed-open").write_bytes(_container(blobs, verify=False))
    return {t: len(list(d.iterdir())) for t, d in dirs.items()}


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(f"usage: {sys.argv[0]} OUT_DIR")
    counts = write_seeds(Path(sys.argv[1]))
    print(" ".join(f"{t}={n}" for t, n in counts.items()))
