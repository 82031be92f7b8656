"""The motion database: building it from mocap files, writing it atomically,
and opening it memory-mapped with every array checked.

The on-disk layout is specified in ``docs/database-format.md``; the C++
library reads the same directory.  All per-frame data is at the database
frame rate (30 fps by default); accelerations are simulated at each source
file's own rate and then resampled (DESIGN.md 1.2).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import shutil
import time
import types
from collections.abc import Iterable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, TypeVar

import numpy as np
from scipy.spatial.transform import Rotation

from . import __version__, _core
from .atomic import atomic_write_text, file_mode, make_temporary_dir, sweep_temporaries
from .errors import DatabaseError, SparsemocapError
from .forward_kinematics import heading_rotation, motion_positions, to_heading_frame
from .mocap_files import MocapFile, discover, load_motion
from .parallel import Runner
from .progress import ProgressCallback
from .resample import resample, resample_vectors
from .sites import CANONICAL_SITES, SensorSite, default_sites, hip_nodes
from .skeleton import Motion, Skeleton
from .virtual_sensors import GRAVITY as _SIMULATED_GRAVITY
from .virtual_sensors import default_step, free_acceleration, site_kinematics, specific_force

__all__ = [
    "SCHEMA_VERSION",
    "ClipInfo",
    "ClipArrays",
    "MotionDatabase",
    "clip_arrays",
    "ClipShard",
    "TakeFailure",
    "check_output",
    "build_database",
    "write_database",
    "verify_database",
]

SCHEMA_VERSION = 1
T = TypeVar("T")
FORMAT_NAME = "sparsemocap-database"
#: written to the manifest: the gravity the accelerations were simulated with
GRAVITY = tuple(float(g) for g in _SIMULATED_GRAVITY)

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

    pose_src = motion_positions(motion)  # computed once, shared with the sites' kinematics
    pos_src, ori_src = site_kinematics(motion, sites, pose_src)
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
    site_pos, site_ori = site_kinematics(clip, sites, pose)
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


# --------------------------------------------------------------------------- per-take shards

#: Arrays a take's shard holds (``clip_index`` is the clip's position, set by the merge).
_SHARD_ARRAYS = tuple(n for n in ARRAY_SPECS if n != "clip_index")
_SHARD_ALIGN = 64


@dataclass
class ClipShard:
    """One take computed by a worker: its labels and skeleton, and its
    arrays in a shard file (raw little-endian blocks, 64-byte aligned) that
    the parent memory-maps to merge; ``arrays`` maps them on access."""

    info: ClipInfo
    skeleton: Skeleton
    sites: list[SensorSite]
    path: str
    layout: dict[str, tuple[int, tuple[int, ...]]]

    def open(self) -> dict[str, np.ndarray]:
        """The shard's arrays, memory-mapped (one mapping of the file)."""
        size = os.path.getsize(self.path)
        raw = np.memmap(self.path, dtype=np.uint8, mode="r") if size else np.zeros(0, np.uint8)
        out = {}
        for name, (off, shape) in self.layout.items():
            dt = np.dtype(ARRAY_SPECS[name][0])
            count = int(np.prod(shape))
            out[name] = raw[off : off + count * dt.itemsize].view(dt).reshape(shape)
        return out

    @property
    def arrays(self) -> dict[str, np.ndarray]:
        return self.open()


@dataclass(frozen=True)
class TakeFailure:
    """A take that could not be read or simulated: its file and the error."""

    file: str
    error: str


def write_shard(clip: ClipArrays, path: str | Path) -> ClipShard:
    """Write one clip's arrays to a shard file (what a worker sends back
    instead of the arrays themselves: a path and a layout)."""
    layout: dict[str, tuple[int, tuple[int, ...]]] = {}
    offset = 0
    with open(path, "wb") as fh:
        for name in _SHARD_ARRAYS:
            a = np.ascontiguousarray(clip.arrays[name], dtype=ARRAY_SPECS[name][0])
            pad = -offset % _SHARD_ALIGN
            fh.write(b"\0" * pad)
            offset += pad
            layout[name] = (offset, tuple(a.shape))
            fh.write(memoryview(a).cast("B") if a.size else b"")
            offset += a.nbytes
    return ClipShard(clip.info, clip.skeleton, clip.sites, str(path), layout)


def compute_take_shard(
    index: int, entry: MocapFile, fps: float, step: int | None, units: str | float, staging: str
) -> ClipShard | TakeFailure:
    """Worker task: read and simulate take ``index`` and write its shard
    ``staging/take-INDEX.bin``.  A file that cannot be read gives a
    :class:`TakeFailure` (the other takes go on); a bug still raises."""
    try:
        clip = _load_and_compute(entry, fps, step, units)
    except (SparsemocapError, OSError, ValueError) as exc:
        return TakeFailure(str(entry.path), f"{type(exc).__name__}: {exc}")
    return _stage_shard(clip, Path(staging) / f"take-{index:07d}.bin")


def _stage_shard(clip: ClipArrays, path: Path) -> ClipShard:
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    shard = write_shard(clip, tmp)
    os.replace(tmp, path)  # a retried task (worker lost after writing) overwrites the same name
    shard.path = str(path)
    return shard


def compute_take_shards(
    index: int,
    entry: MocapFile,
    fps: float,
    step: int | None,
    units: str | float,
    staging: str,
    speeds: tuple[float, ...],
    mirror: bool,
) -> list[ClipShard] | TakeFailure:
    """Worker task of an augmented build: take ``index``'s shard, then one shard per
    copy (:func:`sparsemocap.augmentation.augment_clip`, in its order),
    ``staging/take-INDEX.bin``, ``take-INDEX.cK.bin``.  A file that cannot be
    read gives a :class:`TakeFailure`; a skeleton that cannot be mirrored raises
    :class:`DatabaseError` (the whole build stops: no wrong poses are written)."""
    from .augmentation import augment_clip

    try:
        clip = _load_and_compute(entry, fps, step, units)
    except (SparsemocapError, OSError, ValueError) as exc:
        return TakeFailure(str(entry.path), f"{type(exc).__name__}: {exc}")
    copies = augment_clip(clip, speeds, mirror, GRAVITY)
    out = [_stage_shard(clip, Path(staging) / f"take-{index:07d}.bin")]
    for k, c in enumerate(copies):
        out.append(_stage_shard(c, Path(staging) / f"take-{index:07d}.c{k}.bin"))
    return out


# --------------------------------------------------------------------------- output checks


def _is_database_dir(path: Path) -> bool:
    """Whether ``path`` is a directory whose manifest says it is a sparsemocap database."""
    try:
        manifest = json.loads((path / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(manifest, dict) and manifest.get("format") == FORMAT_NAME


def check_output(
    out_dir: str | Path, overwrite: bool = False, inputs: Sequence[str | Path] = ()
) -> Path | None:
    """Check that a database can be written to ``out_dir`` *before* any work.

    Refused: an existing ``out_dir`` without ``overwrite``; with it, anything
    but a sparsemocap database directory (its manifest says so) — a folder of
    the user's, a file, a link to a file; an ``out_dir`` that contains, or is
    inside, one of ``inputs``; a parent folder that cannot be written.

    Returns:
        the existing database directory (resolved) to rebuild in place, or
        ``None`` for a new one.

    Raises:
        DatabaseError: naming the path and the reason.
    """
    out = Path(out_dir)
    resolved = out.resolve()
    for inp in inputs:
        p = Path(inp).resolve()
        if p == resolved or resolved in p.parents:
            raise DatabaseError(f"{out}: contains the input {inp}; write the database elsewhere")
        if p in resolved.parents:
            raise DatabaseError(f"{out}: is inside the input folder {inp}; write the database elsewhere")
    if out.exists() or out.is_symlink():
        if not overwrite:
            raise DatabaseError(f"{out}: already exists (use overwrite / --force to replace a database)")
        if not resolved.is_dir():
            raise DatabaseError(f"{out}: exists and is not a database directory; it will not be replaced")
        if not _is_database_dir(resolved):
            raise DatabaseError(
                f"{out}: is not a sparsemocap database (no manifest.json saying so); --force replaces "
                "only a database, so it is left alone"
            )
        if not os.access(resolved, os.W_OK | os.X_OK):
            raise DatabaseError(f"{out}: cannot write in this database directory (permission denied)")
        return resolved
    parent = resolved.parent
    existing = next((a for a in (parent, *parent.parents) if a.exists()), None)
    if existing is None or not existing.is_dir():
        raise DatabaseError(f"{out}: its parent {existing} is not a directory")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise DatabaseError(f"{out}: cannot create it, {existing} is not writable (permission denied)")
    return None


# --------------------------------------------------------------------------- writing

#: Seconds the files of a replaced generation stay after the manifest swap, so
#: that a reader that read the old manifest just before still opens its arrays.
OLD_GENERATION_GRACE = 1.0
_GEN_FILE_RE = re.compile(r"^(?P<name>[a-z_]+)(?:\.(?P<gen>g[0-9a-f]+))?\.npy$")


def _new_generation() -> str:
    return f"g{time.time_ns():x}"


@contextmanager
def _locked(directory: Path) -> Iterator[None]:
    """An exclusive lock on a database directory for one build (flock on the
    directory itself: no lock file, released if the process dies)."""
    fd = os.open(directory, os.O_RDONLY)
    try:
        try:
            import fcntl

            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise DatabaseError(f"{directory}: another build is writing this database") from None
        except ImportError:  # pragma: no cover - not POSIX
            pass
        yield
    finally:
        os.close(fd)


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # pragma: no cover
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - some file systems refuse
        pass
    finally:
        os.close(fd)


def _check_clips(clips: Sequence[ClipArrays | ClipShard]) -> Skeleton:
    reference = clips[0].skeleton
    for c in clips:
        if not c.skeleton.same_topology(reference):
            raise DatabaseError(
                f"clip {c.info.name!r} ({c.info.source}) has skeleton {c.skeleton.name!r} whose "
                f"joints differ from {reference.name!r}; one database holds one skeleton layout"
            )
    return reference


def write_database(
    out_dir: str | Path,
    clips: Sequence[ClipArrays | ClipShard],
    fps: float,
    sensor_step: int | None = None,
    overwrite: bool = False,
    inputs: Sequence[str | Path] = (),
    grace: float | None = None,
    augmentation: dict | None = None,
) -> Path:
    """Write clips (from :func:`clip_arrays`, or shards) as a database directory, atomically.

    A new database is assembled under ``.NAME.tmp-PID-…`` beside ``out_dir``
    and renamed into place.  An existing one (``overwrite``; it must be a
    sparsemocap database, see :func:`check_output`) is rebuilt *in place*:
    the new arrays are written under new file names (``NAME.GEN.npy``) beside
    the old ones and the manifest — which names the files — is replaced by
    one rename, so a reader sees the old database or the new one, never a
    mix; the old generation's files are removed ``grace`` seconds later
    (:data:`OLD_GENERATION_GRACE`).  All clips must share the node names and
    parents of the first clip's skeleton.  ``augmentation`` (an augmented
    build's record, docs/database-format.md) is written to the manifest as
    ``augmentation``; without it the manifest has no such field.

    Raises:
        DatabaseError: no clips, mismatched skeletons, or an output refused by
            :func:`check_output`.
    """
    out_dir = Path(out_dir)
    if not clips:
        raise DatabaseError(f"{out_dir}: no clips to write")
    existing = check_output(out_dir, overwrite, inputs)
    reference = _check_clips(clips)
    if existing is None:
        _write_new(out_dir, clips, fps, sensor_step, reference, augmentation)
    else:
        _rebuild_in_place(existing, clips, fps, sensor_step, reference, grace, augmentation)
    return out_dir


def _manifest(
    clips: Sequence[ClipArrays | ClipShard],
    fps: float,
    sensor_step: int | None,
    skeleton: Skeleton,
    table,
    augmentation: dict | None = None,
) -> dict:
    manifest = {
        "format": FORMAT_NAME,
        "schema_version": SCHEMA_VERSION,
        "package_version": __version__,
        "created": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "fps": float(fps),
        "n_frames": sum(c.info.length for c in clips),
        "sensor_step": sensor_step,
        "gravity": list(GRAVITY),
        "skeleton": skeleton.to_dict(),
        "sites": _sites_json(clips[0].sites),
        "clips": [asdict(c) for c in _clip_table(clips)],
        "arrays": table,
    }
    if augmentation is not None:
        manifest["augmentation"] = augmentation
    return manifest


def _write_new(
    out_dir: Path,
    clips: Sequence,
    fps: float,
    sensor_step: int | None,
    skeleton: Skeleton,
    augmentation: dict | None = None,
) -> None:
    sweep_temporaries(out_dir, also=(".old-",))
    tmp = make_temporary_dir(out_dir)
    try:
        table = _write_arrays(tmp, clips, sum(c.info.length for c in clips), skeleton)
        atomic_write_text(
            tmp / "manifest.json",
            json.dumps(_manifest(clips, fps, sensor_step, skeleton, table, augmentation), indent=1),
        )
        _fsync_dir(tmp)
        try:
            os.rename(tmp, out_dir)
        except OSError as exc:
            raise DatabaseError(f"{out_dir}: appeared while the database was built ({exc.strerror})") from exc
        _fsync_dir(out_dir.parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _generation_files(directory: Path) -> dict[str, list[Path]]:
    """Array files of any generation in a database directory, by array name."""
    found: dict[str, list[Path]] = {}
    for p in directory.iterdir():
        m = _GEN_FILE_RE.match(p.name)
        if m and m["name"] in ARRAY_SPECS:
            found.setdefault(m["name"], []).append(p)
    return found


def _referenced(directory: Path) -> set[str]:
    try:
        manifest = json.loads((directory / "manifest.json").read_text(encoding="utf-8"))
        return {str(a["file"]) for a in manifest["arrays"].values()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return set()


def _remove_unreferenced(directory: Path, keep: set[str]) -> None:
    """Remove array files of other generations (a killed build's, a replaced
    one's) and stale manifest temporaries; only names of this format."""
    sweep_temporaries(directory / "manifest.json")
    for files in _generation_files(directory).values():
        for p in files:
            if p.name not in keep:
                p.unlink(missing_ok=True)


def _rebuild_in_place(
    directory: Path,
    clips: Sequence,
    fps: float,
    sensor_step: int | None,
    skeleton: Skeleton,
    grace: float | None,
    augmentation: dict | None = None,
) -> None:
    with _locked(directory):
        old = _referenced(directory)
        _remove_unreferenced(directory, old)  # a killed build's generation
        gen = _new_generation()
        try:
            table = _write_arrays(directory, clips, sum(c.info.length for c in clips), skeleton, gen)
            manifest = _manifest(clips, fps, sensor_step, skeleton, table, augmentation)
            _fsync_dir(directory)
            atomic_write_text(directory / "manifest.json", json.dumps(manifest, indent=1))  # the swap
            _fsync_dir(directory)
        except BaseException:
            _remove_unreferenced(directory, old)
            raise
        new = {e["file"] for e in table.values()}
        time.sleep(OLD_GENERATION_GRACE if grace is None else grace)
        _remove_unreferenced(directory, new)


def _clip_table(clips: Sequence[ClipArrays | ClipShard]) -> list[ClipInfo]:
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


def _npy_header(dtype: np.dtype, shape: tuple[int, ...]) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False, "shape": shape}
    )
    return buf.getvalue()


def _write_arrays(
    directory: Path,
    clips: Sequence[ClipArrays | ClipShard],
    n_total: int,
    skeleton: Skeleton,
    generation: str | None = None,
) -> dict[str, dict]:
    """Write every array into ``directory`` clip by clip, in clip order (each
    shard mapped once, no concatenated copy in memory), hashing the bytes as
    they are written.  Files are ``NAME.npy``, or ``NAME.GENERATION.npy`` for
    an in-place rebuild."""
    n_sites, n_nodes = len(clips[0].sites), skeleton.n_nodes
    specs = {
        name: (np.dtype(dtype), _trailing(code, n_sites, n_nodes))
        for name, (dtype, code) in ARRAY_SPECS.items()
    }
    names = {n: f"{n}.npy" if generation is None else f"{n}.{generation}.npy" for n in specs}
    digests = {n: hashlib.sha256() for n in specs}
    with ExitStack() as stack:
        files = {n: stack.enter_context(open(directory / names[n], "wb")) for n in specs}

        def put(name: str, data) -> None:
            files[name].write(data)
            digests[name].update(data)

        for n, (dt, trailing) in specs.items():
            put(n, _npy_header(dt, (n_total, *trailing)))
        for index, c in enumerate(clips):
            arrays = c.open() if isinstance(c, ClipShard) else c.arrays
            n = c.info.length
            for name, (dt, trailing) in specs.items():
                if name == "clip_index":
                    block = np.full(n, index, dtype=dt)
                else:
                    block = np.ascontiguousarray(arrays[name], dtype=dt)
                if block.shape != (n, *trailing):
                    raise DatabaseError(
                        f"clip {c.info.name!r}: array {name!r} has shape {list(block.shape)}, "
                        f"expected {[n, *trailing]}"
                    )
                if block.size:
                    put(name, memoryview(block).cast("B"))
            del arrays
        for fh in files.values():
            fh.flush()
            os.fsync(fh.fileno())
    table: dict[str, dict] = {}
    for name, (_dt, trailing) in specs.items():
        os.chmod(directory / names[name], file_mode())
        table[name] = {
            "file": names[name],
            "dtype": ARRAY_SPECS[name][0],
            "shape": [n_total, *trailing],
            "sha256": digests[name].hexdigest(),
        }
    return table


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
    scheduler: str | None = None,
    dask_local: int | None = None,
    skip_errors: bool = False,
    report: dict | None = None,
    runner: Runner | None = None,
    augment_speeds: Iterable[float] = (),
    mirror: bool = False,
) -> MotionDatabase:
    """Build a database from mocap files and folders and open it.

    Takes are computed in parallel (``jobs`` local processes with joblib,
    or Dask workers), each written by its worker to a shard file in a
    staging folder beside ``out_dir``; the shards are merged in the order of
    the inputs, so the arrays are byte-identical whatever the number or kind
    of workers.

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
        jobs: local worker processes for reading and simulating.
        overwrite: replace an existing database (only a database, see
            :func:`check_output`).
        progress: ``progress(done, total, what)`` callback.
        scheduler: address of a Dask scheduler to run the takes on (the
            staging folder beside ``out_dir`` must be shared with the workers).
        dask_local: start a local Dask cluster of this many worker processes.
        skip_errors: build from the readable takes when some cannot be read
            (they are listed in ``report["failed"]``); otherwise every failed
            take is named in the error and nothing is written.
        runner: run the takes with this :class:`~sparsemocap.parallel.Runner`
            (kept open: e.g. one Dask cluster for several builds) instead of
            one made from ``jobs``, ``scheduler`` and ``dask_local``.
        report: a dict that receives ``failed`` (list of ``{file, error}``)
            and ``seconds`` (wall time of ``discover``, ``takes``, ``merge``).
        augment_speeds: opt-in database augmentation
            (:mod:`sparsemocap.augmentation`): for each speed (finite, > 0,
            not 1.0, no duplicates; e.g. ``(0.8, 1.25)``) a time-warped copy
            of every take's clip.
        mirror: opt-in: a left-right mirrored copy of every take's clip and of
            each time-warped copy.  The copies keep their take's performer,
            class and ``source`` (so leave-one-take-out drops them with it),
            are named ``NAME~x0.8`` / ``NAME~mirror`` / ``NAME~mirror~x0.8``
            and follow all the real clips (rows ``0 … real_frames − 1`` are
            the database a build without the options writes); the manifest
            records them under ``augmentation``. docs/accuracy.md (m): mirror
            with 0.8 and 1.25 at ``k = 2048`` gains 1.1 cm for a performer not
            in the database, 0.2 cm for a new take of a known one; the
            database is 6× larger and the search slower.  Without either
            option the build is the plain one, byte for byte.

    Raises:
        DatabaseError: an output refused before any work, no takes, or
            takes that failed (unless ``skip_errors``); invalid speeds
            (before any work); a skeleton that cannot be mirrored
            (:func:`sparsemocap.augmentation.mirror_tables`; nothing written).
    """
    from .augmentation import check_speeds, copies_of, copy_name

    speeds = check_speeds(augment_speeds)
    mirror = bool(mirror)
    check_output(out_dir, overwrite, inputs)
    report = {} if report is None else report
    clock = time.perf_counter()
    excluded = set(exclude_performers)
    entries = [e for e in discover(inputs, asf=asf, labels=labels) if e.performer not in excluded]
    if not entries:
        raise DatabaseError(
            "no mocap files found in the inputs"
            + (" after excluding " + ", ".join(sorted(excluded)) if excluded else "")
        )
    out_dir = Path(out_dir)
    out_dir.resolve().parent.mkdir(parents=True, exist_ok=True)  # as a new database's folder may need
    sweep_temporaries(out_dir, also=(".old-",))
    sweep_temporaries(out_dir.resolve().parent / f"{out_dir.name}.shards")
    staging = make_temporary_dir(out_dir.resolve().parent / f"{out_dir.name}.shards")
    try:
        seconds = report["seconds"] = {"discover": time.perf_counter() - clock}
        clock = time.perf_counter()
        with ExitStack() as stack:
            if runner is None:
                runner = stack.enter_context(Runner(jobs=jobs, scheduler=scheduler, dask_local=dask_local))
            clips, failed = _compute_clips(
                entries, fps, step, units, runner, progress, staging, speeds, mirror
            )
        seconds["takes"] = time.perf_counter() - clock
        report["failed"] = [asdict(f) for f in failed]
        if failed and not skip_errors:
            lines = "\n".join(f"  {f.file}: {f.error}" for f in failed)
            raise DatabaseError(
                f"{len(failed)} of {len(entries)} takes could not be read (nothing written; "
                f"--skip-errors builds from the others):\n{lines}"
            )
        if not clips:
            raise DatabaseError("no take could be read; nothing written")
        clock = time.perf_counter()
        augmentation = None
        copies = copies_of(speeds, mirror)
        if copies:
            real = len(clips) // (1 + len(copies))
            augmentation = {
                "speeds": list(speeds),
                "mirror": mirror,
                "copies": [copy_name("", m, s)[1:] for m, s in copies],
                "real_clips": real,
                "real_frames": sum(c.info.length for c in clips[:real]),
            }
        write_database(
            out_dir,
            clips,
            fps,
            sensor_step=step,
            overwrite=overwrite,
            inputs=inputs,
            augmentation=augmentation,
        )
        seconds["merge"] = time.perf_counter() - clock
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return MotionDatabase.open(out_dir, verify=False)


def _compute_clips(
    entries: Sequence[MocapFile],
    fps: float,
    step: int | None,
    units: str | float,
    runner: Runner,
    progress: ProgressCallback | None,
    staging: Path,
    speeds: tuple[float, ...] = (),
    mirror: bool = False,
) -> tuple[list[ClipShard], list[TakeFailure]]:
    """Every take's shard (in input order) and the takes that failed; with
    augmentation the real clips' shards, then each copy's (copy by copy, each in
    input order)."""
    augmented = bool(speeds) or mirror
    tasks: list[tuple]
    task: Callable[..., object]
    if augmented:
        tasks = [(i, e, fps, step, units, str(staging), speeds, mirror) for i, e in enumerate(entries)]
        task = compute_take_shards
    else:
        tasks = [(i, e, fps, step, units, str(staging)) for i, e in enumerate(entries)]
        task = compute_take_shard
    results: list = [None] * len(tasks)
    for done, (i, result) in enumerate(runner.map(task, tasks), 1):
        results[i] = result
        if progress:
            progress(done, len(tasks), entries[i].path.name)
    failed = [r for r in results if isinstance(r, TakeFailure)]
    if not augmented:
        return [r for r in results if isinstance(r, ClipShard)], failed
    takes = [r for r in results if isinstance(r, list)]
    n_copies = len(takes[0]) if takes else 0
    clips = [t[k] for k in range(n_copies) for t in takes]
    return clips, failed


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


def _manifest_clips(manifest: dict, mpath: Path) -> list[ClipInfo]:
    """The clip table of a manifest dict, each error naming its clip."""
    return [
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


def _core_skeleton(core: _core.Database) -> Skeleton:
    """The skeleton as the C++ reader parsed (and checked) it."""
    dofs = core.node_dofs
    return Skeleton(
        names=tuple(core.node_names),
        parents=np.asarray(core.node_parents, dtype=np.int64),
        offsets=core.node_offsets,
        rotation_orders=tuple(core.rotation_orders),
        is_end=np.asarray(core.node_is_end, dtype=bool),
        name=core.skeleton_name,
        bone_axes=core.bone_axes,
        dofs=None if dofs is None else tuple(tuple(x) for x in dofs),
    )


#: Manifest fields a MotionDatabase keeps as attributes (the C++ reader's names too).
_HEADER_FIELDS = ("fps", "n_frames", "gravity", "schema_version", "package_version")


def _manifest_header(manifest: dict) -> types.SimpleNamespace:
    return types.SimpleNamespace(**{k: manifest.get(k) for k in _HEADER_FIELDS})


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
        manifest: dict | None,
        arrays: dict[str, np.ndarray],
        core: _core.Database | None = None,
    ) -> None:
        """``manifest`` None: the metadata come from ``core``, which has read and
        checked the manifest (what :meth:`open` does); the manifest dict is then
        parsed only when :attr:`manifest` is read. Otherwise (an in-memory
        database) every field is taken, and checked, from ``manifest``."""
        self.path = Path(path)
        self.core = core
        self._arrays = arrays
        self._manifest = manifest
        self._clips: list[ClipInfo] | None = None
        mpath = self.path / "manifest.json"
        if manifest is None:
            if core is None:
                raise ValueError("MotionDatabase: give a manifest or a core Database")
            header = core  # n_frames, gravity, versions as the C++ reader checked them
            self.skeleton = _field(mpath, "skeleton", lambda: _core_skeleton(core))
            site_fields = [(s.name, s.joint, s.offset, s.mount) for s in core.sites]
        else:
            header = _manifest_header(manifest)
            self.skeleton = _field(mpath, "skeleton", lambda: _skeleton(manifest, mpath))
            site_fields = [
                _field(mpath, f"sites[{i}]", lambda d=d: (d["name"], d["joint"], d["offset"], d["mount"]))
                for i, d in enumerate(manifest["sites"])
            ]
            self._clips = _manifest_clips(manifest, mpath)
        self.sites = [
            _field(
                mpath,
                f"sites[{i}]",
                lambda f=f: SensorSite(f[0], f[1], np.asarray(f[2], float), np.asarray(f[3], float)),
            )
            for i, f in enumerate(site_fields)
        ]
        self.site_names = tuple(s.name for s in self.sites)
        self._take_header(header)

    def _take_header(self, header: Any) -> None:
        """fps, n_frames, gravity and the versions, from the C++ reader or a manifest."""
        self.fps = float(header.fps)
        self._n_frames = int(header.n_frames)
        g = header.gravity
        self._gravity = (float(g[0]), float(g[1]), float(g[2]))
        self._versions = (header.schema_version, header.package_version)

    @property
    def manifest(self) -> dict:
        """The manifest as a dict (parsed on first use when the database was opened
        from a directory: the C++ reader has already read and checked it)."""
        if self._manifest is None:
            assert self.core is not None
            try:
                self._manifest = json.loads(self.core.manifest_json)
            except ValueError as exc:  # the C++ parser accepted what Python's does not
                raise DatabaseError(f"{self.path / 'manifest.json'}: unreadable manifest: {exc}") from None
        return self._manifest

    @manifest.setter
    def manifest(self, value: dict) -> None:
        self._manifest = value
        self._take_header(_manifest_header(value))

    @property
    def clips(self) -> list[ClipInfo]:
        """The clip table, in row order (built on first use from the C++ reader's,
        which checked it at open)."""
        if self._clips is None:
            assert self.core is not None
            self._clips = [
                ClipInfo(c.name, c.performer, c.motion_class, c.source, c.source_fps, c.start, c.length)
                for c in self.core.clips
            ]
        return self._clips

    # -- opening -----------------------------------------------------------
    @classmethod
    def open(
        cls, path: str | Path, verify: bool = False, expect_skeleton: Skeleton | None = None
    ) -> MotionDatabase:
        """Open a database; refuse a missing, damaged or mismatched one.

        The C++ reader (``_core.Database``) checks the manifest field by
        field, every array's header and size and the clip table (see
        ``cpp/include/sparsemocap/database.hpp``); the skeleton, sites and
        clips are taken from what it parsed, and the manifest is not parsed
        a second time unless :attr:`manifest` is read.

        Args:
            path: the database directory.
            verify: also check the SHA-256 of every array (reads every
                byte; ``sparsemocap info`` does). Every open checks what is
                cheap — the manifest, each array's header, dtype, shape and
                file size — so a truncated or swapped-shape file is always
                refused; content checksums cost a full read of a database
                that can be hundreds of MB (docs/database-format.md).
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
        arrays = {name: core.array(name) for name in ARRAY_SPECS}
        db = cls(path, None, arrays, core)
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
        return self._n_frames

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
        return self._gravity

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
            "schema_version": self._versions[0],
            "package_version": self._versions[1],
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
