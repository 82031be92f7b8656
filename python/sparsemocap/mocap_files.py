"""Finding mocap files, pairing AMC with ASF, and reading labels from names.

File-name conventions understood:

* HDM05: ``HDM_<performer>_<class>_<take>_<fps>.amc`` with the skeleton
  ``HDM_<performer>.asf``; e.g. ``HDM_bd_squat1Reps_001_120.amc`` →
  performer ``bd``, class ``squat1Reps``.
* CMU: ``<subject>_<take>.amc`` with ``<subject>.asf``; e.g. ``07_05.amc`` →
  performer ``07`` (the subject), class unknown (``""``).
* Bandai-Namco: ``dataset-<n>_<content>_<style>_<take>.bvh`` → class
  ``<content>``; the performer is not in the name (``""``).

The ASF of an AMC is looked for in the AMC's folder and in an ``asf/``
folder beside it or beside any of its ancestors (the HDM05 layout
``hdm05/amc/<class>/*.amc`` + ``hdm05/asf/*.asf``), unless given explicitly.
A labels CSV (``file,performer,class``; ``file`` is a stem or a path) overrides
what the names say.
"""

from __future__ import annotations

import csv
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from ._files import file_kind
from .errors import MocapFormatError, SparsemocapError
from .skeleton import Motion

__all__ = ["MocapFile", "discover", "find_asf", "labels_from_name", "read_labels", "load_motion"]

MOCAP_SUFFIXES = (".amc", ".bvh")
_HDM05 = re.compile(r"^HDM_(?P<performer>[A-Za-z]+)_(?P<cls>.+)_(?P<take>\d+)_(?P<fps>\d+)$")
_CMU = re.compile(r"^(?P<subject>\d+)_(?P<take>\d+)$")
_BANDAI = re.compile(r"^dataset-\d+_(?P<content>[^_]+)_(?P<style>[^_]+)_(?P<take>\d+)$")
_ASF_SEARCH_DEPTH = 4  # how many ancestor folders may hold the asf/ folder


@dataclass(frozen=True)
class MocapFile:
    """One mocap take found on disk, with its labels.

    Attributes:
        path: the ``.amc`` or ``.bvh`` file.
        asf: the skeleton file of an AMC (``None`` for BVH).
        performer: performer id, ``""`` when unknown.
        motion_class: motion class, ``""`` when unknown.
    """

    path: Path
    asf: Path | None
    performer: str
    motion_class: str

    @property
    def kind(self) -> str:
        """``"amc"`` or ``"bvh"``."""
        return self.path.suffix.lower().lstrip(".")


def labels_from_name(path: str | Path) -> tuple[str, str]:
    """``(performer, motion_class)`` from the HDM05, CMU or Bandai name of ``path``."""
    stem = Path(path).stem
    if m := _HDM05.match(stem):
        return m["performer"], m["cls"]
    if m := _CMU.match(stem):
        return m["subject"], ""
    if m := _BANDAI.match(stem):
        return "", m["content"]
    return "", ""


def _asf_names(amc: Path) -> list[str]:
    stem = amc.stem
    if m := _HDM05.match(stem):
        return [f"HDM_{m['performer']}.asf"]
    if m := _CMU.match(stem):
        return [f"{m['subject']}.asf", f"{int(m['subject']):02d}.asf"]
    return []


def find_asf(amc: str | Path) -> Path:
    """The skeleton file of an AMC by the HDM05/CMU naming conventions.

    Raises:
        MocapFormatError: no convention applies or no such file exists.
    """
    amc = Path(amc)
    names = _asf_names(amc)
    if not names:
        raise MocapFormatError(
            "cannot tell which ASF belongs to this AMC (name is neither HDM_<performer>_… "
            "nor <subject>_<take>); give it with --asf",
            amc,
        )
    folders = [amc.parent]
    for ancestor in [amc.parent, *amc.parent.parents][:_ASF_SEARCH_DEPTH]:
        folders.append(ancestor / "asf")
    for folder in folders:
        for name in names:
            candidate = folder / name
            if candidate.is_file():
                return candidate
    raise MocapFormatError(
        f"skeleton {names[0]} not found in {amc.parent} or an asf/ folder beside it or "
        "its parents; give it with --asf",
        amc,
    )


def read_labels(path: str | Path) -> dict[str, tuple[str, str]]:
    """Read a labels CSV with columns ``file,performer,class``.

    Returns a mapping from file stem (and from the ``file`` value as written)
    to ``(performer, motion_class)``.
    """
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            missing = {"file", "performer", "class"} - set(reader.fieldnames or [])
            if missing:
                raise MocapFormatError(f"labels CSV lacks column(s) {sorted(missing)}", path, 1)
            out: dict[str, tuple[str, str]] = {}
            for row in reader:
                if not row["file"]:
                    raise MocapFormatError("empty 'file' field", path, reader.line_num)
                value = (row["performer"] or "", row["class"] or "")
                out[row["file"]] = value
                out[Path(row["file"]).stem] = value
            return out
    except OSError as exc:
        raise MocapFormatError(f"cannot read labels: {exc.strerror}", path) from exc


def _iter_mocap_paths(inputs: Iterable[str | Path]) -> Iterable[Path]:
    for item in inputs:
        item = Path(item)
        if item.is_dir():
            yield from sorted(
                p for p in item.rglob("*") if p.suffix.lower() in MOCAP_SUFFIXES and p.is_file()
            )
        elif item.is_file():
            if item.suffix.lower() not in MOCAP_SUFFIXES:
                raise SparsemocapError(f"{item}: not a mocap file (expected .amc or .bvh)")
            yield item
        else:
            raise SparsemocapError(f"{item}: no such file or folder")


def discover(
    inputs: Sequence[str | Path], asf: str | Path | None = None, labels: str | Path | None = None
) -> list[MocapFile]:
    """Find every ``.amc`` and ``.bvh`` under ``inputs`` (files or folders, recursive).

    Args:
        inputs: files and folders.
        asf: one skeleton to use for every AMC (otherwise found by name).
        labels: optional labels CSV overriding performer/class from names.

    Returns:
        The takes in a stable order (inputs in order, each folder sorted).

    Raises:
        SparsemocapError: an input that does not exist or is not a mocap
            file, or no mocap file at all (the message names the inputs).
    """
    table = read_labels(labels) if labels is not None else {}
    found: list[MocapFile] = []
    seen: set[Path] = set()
    for path in _iter_mocap_paths(inputs):
        key = path.resolve()
        if key in seen:
            continue
        seen.add(key)
        performer, cls = table.get(str(path), table.get(path.stem, labels_from_name(path)))
        skel = None
        if path.suffix.lower() == ".amc":
            skel = Path(asf) if asf is not None else find_asf(path)
        found.append(MocapFile(path, skel, performer, cls))
    if not found:
        names = ", ".join(str(p) for p in inputs) or "(no inputs)"
        raise SparsemocapError(f"{names}: no mocap files (.amc, .bvh) found")
    return found


def load_motion(
    path: str | Path | MocapFile,
    asf: str | Path | None = None,
    units: str | float = "cm",
    fps: float | None = None,
) -> Motion:
    """Read any supported mocap file into a :class:`Motion` with its labels.

    Args:
        path: an ``.amc`` or ``.bvh`` file, or a :class:`MocapFile`.
        asf: the skeleton of an AMC; found by naming convention when omitted.
        units: length unit of a BVH file (``"cm"``, ``"m"``, ``"mm"``,
            ``"inch"`` or metres per unit); ASF states its own.
        fps: frame rate of an AMC (which does not store it); from the
            ``_<fps>`` name suffix, else 120.
    """
    if isinstance(path, MocapFile):
        entry = path
    else:
        p = Path(path)
        if not p.is_file():
            what = "no such file" if not p.exists() else f"is {file_kind(p.stat().st_mode)}, not a mocap file"
            raise SparsemocapError(f"{p}: {what}")
        performer, cls = labels_from_name(p)
        skel = None
        if p.suffix.lower() == ".amc":
            skel = Path(asf) if asf is not None else find_asf(p)
        elif p.suffix.lower() != ".bvh":
            raise SparsemocapError(f"{p}: not a mocap file (expected .amc or .bvh)")
        entry = MocapFile(p, skel, performer, cls)
    if entry.kind == "amc":
        from .asf_amc import read_amc, read_asf

        motion = read_amc(entry.path, _cached_asf(entry.asf, read_asf), fps=fps)
    else:
        from .bvh import read_bvh

        motion = read_bvh(entry.path, units=units)
    return replace(
        motion,
        performer=entry.performer or motion.performer,
        motion_class=entry.motion_class or motion.motion_class,
    )


_ASF_CACHE: dict[tuple[Path, float], object] = {}


def _cached_asf(path: Path | None, reader):
    """Parse each ASF once per process (189 HDM05 takes share 3 skeletons)."""
    if path is None:
        raise SparsemocapError("an AMC file needs its ASF skeleton")
    key = (path.resolve(), path.stat().st_mtime)
    if key not in _ASF_CACHE:
        _ASF_CACHE[key] = reader(path)
    return _ASF_CACHE[key]
