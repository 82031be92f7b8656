"""The motion database: building it from mocap files, writing it atomically,
and opening it memory-mapped with every array checked.

The on-disk layout is specified in ``docs/database-format.md``; the C++
library reads the same directory.  All per-frame data is at the database
frame rate (30 fps by default); accelerations are simulated at each source
file's own rate and then resampled (DESIGN.md 1.2).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable, TypeVar

import numpy as np
from scipy.spatial.transform import Rotation

from . import __version__, _core
from .errors import DatabaseError, SparsemocapError
from .forward_kinematics import heading_rotation, motion_positions, to_heading_frame
from .mocap_files import MocapFile, discover, load_motion
from .progress import ProgressCallback
from .resample import resample, resample_vectors
from .sites import CANONICAL_SITES, SensorSite, default_sites, hip_nodes
from .skeleton import Motion, Skeleton
from .virtual_sensors import default_step, free_acceleration, site_kinematics, specific_force

__all__ = [
    "SCHEMA_VERSION",
    "ClipInfo",
    "ClipArrays",
    "MotionDatabase",
    "clip_arrays",
    "build_database",
    "write_database",
    "verify_database",
]

SCHEMA_VERSION = 1
T = TypeVar("T")
FORMAT_NAME = "sparsemocap-database"
GRAVITY = (0.0, -9.81, 0.0)

#: array name → (dtype, trailing shape given S sites and J nodes)
ARRAY_SPECS: dict[str, tuple[str, str]] = {
    "accelerations": ("<f4", "S3"),
    "free_accelerations": ("<f4", "S3"),
    "site_positions": ("<f4", "S3"),
    "site_orientations": ("<f4", "S4"),
    "root_velocity": ("<f4", "3"),
    "root_height": ("<f4", ""),
    "root_yaw_rate": ("<f4", ""),
    "rotations": ("<f4", "J4"),
    "joint_positions": ("<f4", "J3"),
    "clip_index": ("<i4", ""),
    "frame_index": ("<i4", ""),
}


def _trailing(code: str, n_sites: int, n_nodes: int) -> tuple[int, ...]:
    dims = {"S": n_sites, "J": n_nodes}
    return tuple(dims[c] if c in dims else int(c) for c in code)


@dataclass(frozen=True)
class ClipInfo:
    """One clip of the database: rows ``start … start + length − 1``."""

    name: str
    performer: str
    motion_class: str
    source: str
    source_fps: float
    start: int
    length: int


@dataclass
class ClipArrays:
    """The per-frame arrays of one clip at the database rate (see the format doc)."""

    info: ClipInfo
    skeleton: Skeleton
    sites: list[SensorSite]
    arrays: dict[str, np.ndarray]


def _yaw_angle(heading: Rotation) -> np.ndarray:
    """Unwrapped heading angle about +Y (radians) per frame."""
    return np.unwrap(heading.as_rotvec()[:, 1])


def clip_arrays(motion: Motion, fps: float = 30.0, step: int | None = None) -> ClipArrays:
    """Compute every database array of one clip.

    Accelerations are simulated at the clip's own rate (smoothed central
    difference with ``step`` source frames, :func:`default_step` when None)
    and resampled to ``fps``; poses are resampled with slerp.
    """
    sites = default_sites(motion.skeleton, CANONICAL_SITES)
    step = default_step(motion.fps) if step is None else step
    left, right = hip_nodes(motion.skeleton)

    pos_src, ori_src = site_kinematics(motion, sites)
    pose_src = motion_positions(motion)
    heading_src = heading_rotation(pose_src.positions[:, left], pose_src.positions[:, right])
    acc_src = specific_force(pos_src, ori_src, motion.fps, step)
    free_src = free_acceleration(pos_src, heading_src, motion.fps, step)

    clip = resample(motion, fps)
    n = clip.n_frames
    acc = resample_vectors(acc_src, motion.fps, fps, n_out=n)
    free = resample_vectors(free_src, motion.fps, fps, n_out=n)

    pose = motion_positions(clip)
    root = clip.root_translation
    heading = heading_rotation(pose.positions[:, left], pose.positions[:, right])
    site_pos, site_ori = site_kinematics(clip, sites)
    inv_heading = heading.inv()
    site_ori_h = np.stack(
        [(inv_heading * Rotation.from_quat(site_ori[:, s])).as_quat() for s in range(len(sites))], axis=1
    )
    velocity = np.gradient(root, 1.0 / fps, axis=0) if n > 1 else np.zeros_like(root)
    yaw = _yaw_angle(heading)
    yaw_rate = np.gradient(yaw, 1.0 / fps) if n > 1 else np.zeros(n)

    arrays = {
        "accelerations": acc,
        "free_accelerations": free,
        "site_positions": to_heading_frame(site_pos, root, heading),
        "site_orientations": site_ori_h,
        "root_velocity": inv_heading.apply(velocity),
        "root_height": root[:, 1],
        "root_yaw_rate": yaw_rate,
        "rotations": clip.rotations,
        "joint_positions": to_heading_frame(pose.positions, root, heading),
        "frame_index": np.arange(n),
    }
    arrays = {k: np.ascontiguousarray(v, dtype=ARRAY_SPECS[k][0]) for k, v in arrays.items()}
    info = ClipInfo(
        motion.name, motion.performer, motion.motion_class, motion.source, float(motion.fps), 0, n
    )
    return ClipArrays(info, motion.skeleton, sites, arrays)


def _load_and_compute(entry: MocapFile, fps: float, step: int | None, units: str | float) -> ClipArrays:
    return clip_arrays(load_motion(entry, units=units), fps=fps, step=step)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _sites_json(sites: Sequence[SensorSite]) -> list[dict]:
    return [
        {
            "name": s.name,
            "joint": s.joint,
            "offset": np.asarray(s.offset).tolist(),
            "mount": np.asarray(s.mount).tolist(),
        }
        for s in sites
    ]


def write_database(
    out_dir: str | Path,
    clips: Sequence[ClipArrays],
    fps: float,
    sensor_step: int | None = None,
    overwrite: bool = False,
) -> Path:
    """Write clips (from :func:`clip_arrays`) as a database directory, atomically.

    The directory is assembled under a temporary name beside ``out_dir`` and
    renamed into place; the manifest is written last.  All clips must share
    the node names and parents of the first clip's skeleton.

    Raises:
        DatabaseError: no clips, mismatched skeletons, or ``out_dir`` exists
            and ``overwrite`` is false.
    """
    out_dir = Path(out_dir)
    if not clips:
        raise DatabaseError(f"{out_dir}: no clips to write")
    if out_dir.exists() and not overwrite:
        raise DatabaseError(f"{out_dir}: already exists (use overwrite / --force)")
    reference = clips[0].skeleton
    for c in clips:
        if not c.skeleton.same_topology(reference):
            raise DatabaseError(
                f"clip {c.info.name!r} ({c.info.source}) has skeleton {c.skeleton.name!r} whose "
                f"joints differ from {reference.name!r}; one database holds one skeleton layout"
            )
    n_total = sum(c.info.length for c in clips)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-", dir=out_dir.parent))
    try:
        table = _write_arrays(tmp, clips, n_total, reference)
        manifest = {
            "format": FORMAT_NAME,
            "schema_version": SCHEMA_VERSION,
            "package_version": __version__,
            "created": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "fps": float(fps),
            "n_frames": n_total,
            "sensor_step": sensor_step,
            "gravity": list(GRAVITY),
            "skeleton": reference.to_dict(),
            "sites": _sites_json(clips[0].sites),
            "clips": [asdict(c) for c in _clip_table(clips)],
            "arrays": table,
        }
        with (tmp / "manifest.json").open("w", encoding="utf-8") as fh:
            json.dump(manifest, fh, indent=1)
            fh.flush()
            os.fsync(fh.fileno())
        _replace_dir(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir


def _clip_table(clips: Sequence[ClipArrays]) -> list[ClipInfo]:
    table, start = [], 0
    for c in clips:
        info = c.info
        table.append(
            ClipInfo(
                info.name, info.performer, info.motion_class, info.source, info.source_fps, start, info.length
            )
        )
        start += info.length
    return table


def _write_arrays(
    tmp: Path, clips: Sequence[ClipArrays], n_total: int, skeleton: Skeleton
) -> dict[str, dict]:
    """Write every array into ``tmp`` clip by clip (no concatenated copy in memory)."""
    n_sites, n_nodes = len(clips[0].sites), skeleton.n_nodes
    table: dict[str, dict] = {}
    for name, (dtype, code) in ARRAY_SPECS.items():
        shape = (n_total, *_trailing(code, n_sites, n_nodes))
        path = tmp / f"{name}.npy"
        out = np.lib.format.open_memmap(path, mode="w+", dtype=np.dtype(dtype), shape=shape)
        row = 0
        for index, c in enumerate(clips):
            n = c.info.length
            if name == "clip_index":
                out[row : row + n] = index
            else:
                out[row : row + n] = c.arrays[name]
            row += n
        out.flush()
        del out
        table[name] = {"file": path.name, "dtype": dtype, "shape": list(shape), "sha256": _sha256(path)}
    return table


def _replace_dir(tmp: Path, out_dir: Path) -> None:
    """Rename ``tmp`` to ``out_dir``; an existing ``out_dir`` is removed only after."""
    if out_dir.exists():
        old = out_dir.with_name(f".{out_dir.name}.old-{os.getpid()}")
        os.replace(out_dir, old)
        os.replace(tmp, out_dir)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, out_dir)


def build_database(
    inputs: Sequence[str | Path],
    out_dir: str | Path,
    fps: float = 30.0,
    exclude_performers: Iterable[str] = (),
    asf: str | Path | None = None,
    labels: str | Path | None = None,
    step: int | None = None,
    units: str | float = "cm",
    jobs: int = 1,
    overwrite: bool = False,
    progress: ProgressCallback | None = None,
) -> MotionDatabase:
    """Build a database from mocap files and folders and open it.

    Args:
        inputs: ``.amc``/``.bvh`` files or folders searched recursively.
        out_dir: the database directory to create.
        fps: database frame rate.
        exclude_performers: performers left out (leave-one-performer-out).
        asf: one skeleton for every AMC (else found by naming convention).
        labels: a labels CSV overriding performer/class from file names.
        step: central-difference half-width in source frames (default
            :func:`default_step` of each file's rate).
        units: length unit of BVH files (ASF states its own).
        jobs: worker processes for reading and simulating.
        overwrite: replace an existing database.
        progress: ``progress(done, total, what)`` callback.
    """
    excluded = set(exclude_performers)
    entries = [e for e in discover(inputs, asf=asf, labels=labels) if e.performer not in excluded]
    if not entries:
        raise DatabaseError(
            "no mocap files found in the inputs"
            + (" after excluding " + ", ".join(sorted(excluded)) if excluded else "")
        )
    clips = _compute_clips(entries, fps, step, units, jobs, progress)
    write_database(out_dir, clips, fps, sensor_step=step, overwrite=overwrite)
    return MotionDatabase.open(out_dir, verify=False)


def _compute_clips(
    entries: Sequence[MocapFile],
    fps: float,
    step: int | None,
    units: str | float,
    jobs: int,
    progress: ProgressCallback | None,
) -> list[ClipArrays]:
    total = len(entries)
    if jobs <= 1:
        clips = []
        for done, entry in enumerate(entries, 1):
            clips.append(_load_and_compute(entry, fps, step, units))
            if progress:
                progress(done, total, entry.path.name)
        return clips
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(_load_and_compute, e, fps, step, units) for e in entries]
        clips = []
        for done, (entry, fut) in enumerate(zip(entries, futures), 1):
            clips.append(fut.result())
            if progress:
                progress(done, total, entry.path.name)
        return clips


def _field(mpath: Path, field: str, make: Callable[[], T]) -> T:
    """``make()``, its errors turned into DatabaseError naming the manifest field."""
    try:
        return make()
    except DatabaseError:
        raise
    except (SparsemocapError, KeyError, TypeError, ValueError, OverflowError) as exc:
        reason = f"field {exc.args[0]!r} missing" if isinstance(exc, KeyError) else str(exc)
        raise DatabaseError(f"{mpath}: {field}: {reason}") from None


def _skeleton(manifest: dict, mpath: Path) -> Skeleton:
    """The manifest's skeleton; the optional fields that the C++ reader does
    not check (``name``, ``bone_axes``, ``dofs``) are checked here."""
    d = manifest["skeleton"]
    n = len(d["names"])
    name = d.get("name", "")
    if not isinstance(name, str):
        raise DatabaseError(f"{mpath}: skeleton.name: expected a string, found {type(name).__name__}")
    axes = d.get("bone_axes")
    if axes is not None:
        try:
            ok = np.asarray(axes, dtype=np.float64).shape == (n, 4)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise DatabaseError(
                f"{mpath}: skeleton.bone_axes: expected null or {n} quaternions (rows of 4 numbers)"
            )
    dofs = d.get("dofs")
    if dofs is not None and not (
        isinstance(dofs, list)
        and len(dofs) == n
        and all(isinstance(x, list) and all(isinstance(c, str) for c in x) for x in dofs)
    ):
        raise DatabaseError(f"{mpath}: skeleton.dofs: expected null or {n} lists of channel names")
    return Skeleton.from_dict(d)


class MotionDatabase:
    """A database directory opened read-only by the C++ reader.

    Open it with :meth:`open`.  Arrays are read-only zero-copy numpy views of
    the memory-mapped files (``db.accelerations``, …, named as in the format
    doc); :attr:`core` is the :class:`sparsemocap._core.Database` they come
    from, which the C++ pipeline reads.  An in-memory database (e.g. a subset
    of another's clips) has ``core = None``.
    """

    def __init__(
        self,
        path: Path,
        manifest: dict,
        arrays: dict[str, np.ndarray],
        core: _core.Database | None = None,
    ) -> None:
        self.path = Path(path)
        self.manifest = manifest
        self.core = core
        self._arrays = arrays
        mpath = self.path / "manifest.json"
        self.fps = float(manifest["fps"])
        self.skeleton = _field(mpath, "skeleton", lambda: _skeleton(manifest, mpath))
        self.sites = [
            _field(
                mpath,
                f"sites[{i}]",
                lambda d=d: SensorSite(
                    d["name"], d["joint"], np.asarray(d["offset"], float), np.asarray(d["mount"], float)
                ),
            )
            for i, d in enumerate(manifest["sites"])
        ]
        self.site_names = tuple(s.name for s in self.sites)
        self.clips = [
            _field(
                mpath,
                f"clips[{i}]",
                lambda c=c: ClipInfo(
                    name=str(c["name"]),
                    performer=str(c["performer"]),
                    motion_class=str(c["motion_class"]),
                    source=str(c.get("source", "")),
                    source_fps=float(c.get("source_fps", 0.0)),
                    start=int(c["start"]),
                    length=int(c["length"]),
                ),
            )
            for i, c in enumerate(manifest["clips"])
        ]

    # -- opening -----------------------------------------------------------
    @classmethod
    def open(
        cls, path: str | Path, verify: bool = True, expect_skeleton: Skeleton | None = None
    ) -> MotionDatabase:
        """Open a database; refuse a missing, damaged or mismatched one.

        The C++ reader (``_core.Database``) checks the manifest field by
        field, every array's header and size and the clip table (see
        ``cpp/include/sparsemocap/database.hpp``); nothing is read twice.

        Args:
            path: the database directory.
            verify: check the SHA-256 of every array (reads every byte).
            expect_skeleton: refuse unless the database's skeleton has the
                same node names and parents.

        Raises:
            DatabaseError: naming the file, the field and the reason.
        """
        path = Path(path)
        try:
            core = _core.Database(path, verify)
        except DatabaseError:
            raise
        except SparsemocapError as exc:  # a malformed file the reader did not attribute
            raise DatabaseError(f"{path}: {exc}") from None
        try:
            manifest = json.loads(core.manifest_json)
        except ValueError as exc:  # the C++ parser accepted what Python's does not
            raise DatabaseError(f"{path / 'manifest.json'}: unreadable manifest: {exc}") from None
        arrays = {name: core.array(name) for name in ARRAY_SPECS}
        db = cls(path, manifest, arrays, core)
        if expect_skeleton is not None and not db.skeleton.same_topology(expect_skeleton):
            raise DatabaseError(
                f"{path}: database skeleton {db.skeleton.name!r} does not match "
                f"skeleton {expect_skeleton.name!r} (different joints)"
            )
        return db

    # -- contents ----------------------------------------------------------
    @property
    def n_frames(self) -> int:
        """Number of frames ``N``."""
        return int(self.manifest["n_frames"])

    def __len__(self) -> int:
        return self.n_frames

    def __getattr__(self, name: str) -> np.ndarray:
        arrays = self.__dict__.get("_arrays", {})
        if name in arrays:
            return arrays[name]
        raise AttributeError(name)

    def array(self, name: str) -> np.ndarray:
        """The memory-mapped array ``name`` (see ``ARRAY_SPECS``)."""
        return self._arrays[name]

    @property
    def gravity(self) -> tuple[float, float, float]:
        """Gravity of the database's accelerations (the manifest's), m/s², world Y-up."""
        return tuple(float(g) for g in self.manifest["gravity"])

    @property
    def performers(self) -> list[str]:
        """Sorted distinct performers of the clips."""
        return sorted({c.performer for c in self.clips})

    @property
    def motion_classes(self) -> list[str]:
        """Sorted distinct motion classes of the clips."""
        return sorted({c.motion_class for c in self.clips})

    def site_indices(self, sensors: Sequence[str]) -> list[int]:
        """Indices of the named sites in the database's site order."""
        try:
            return [self.site_names.index(s) for s in sensors]
        except ValueError:
            missing = [s for s in sensors if s not in self.site_names]
            raise DatabaseError(
                f"{self.path}: database has no sensor site(s) {missing}; it has {list(self.site_names)}"
            ) from None

    def features(self, sensors: Sequence[str]) -> np.ndarray:
        """Search features ``[N, 3·len(sensors)]`` float32, C-contiguous (a copy)."""
        idx = self.site_indices(sensors)
        return np.ascontiguousarray(self.accelerations[:, idx, :].reshape(self.n_frames, -1))

    def clip_of(self, frame: int) -> ClipInfo:
        """The clip that database row ``frame`` belongs to."""
        return self.clips[int(self.clip_index[frame])]

    def size_bytes(self) -> int:
        """Bytes on disk of the manifest and all arrays."""
        return sum(p.stat().st_size for p in self.path.iterdir() if p.is_file())

    def summary(self) -> dict:
        """A JSON-serialisable summary (what ``sparsemocap info`` prints)."""
        return {
            "path": str(self.path),
            "frames": self.n_frames,
            "clips": len(self.clips),
            "performers": self.performers,
            "classes": self.motion_classes,
            "fps": self.fps,
            "sensors": list(self.site_names),
            "skeleton": self.skeleton.name,
            "nodes": self.skeleton.n_nodes,
            "size_bytes": self.size_bytes(),
            "schema_version": self.manifest["schema_version"],
            "package_version": self.manifest["package_version"],
            "duration_s": self.n_frames / self.fps,
        }


def verify_database(path: str | Path) -> list[str]:
    """Check a database completely; returns a list of problems (empty = sound).

    The structure (manifest fields, array headers and sizes, clip table) is
    checked by the C++ reader; then the SHA-256 of every array is compared
    with the manifest without stopping at the first mismatch, so that all
    altered files are named.
    """
    path = Path(path)
    try:
        core = _core.Database(path, False)
    except SparsemocapError as exc:
        return [str(exc)]
    manifest = json.loads(core.manifest_json)
    problems = []
    for name in ARRAY_SPECS:
        entry = manifest["arrays"][name]
        apath = path / entry["file"]
        if _sha256(apath) != entry.get("sha256"):
            problems.append(f"{apath}: SHA-256 checksum mismatch (the file was altered or damaged)")
    return problems
