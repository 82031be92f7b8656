"""The sensor recording format (version 1), simulated or from real sensors.

CSV (``.csv``)::

    # sparsemocap-recording 1
    # fps: 30
    # kind: specific_force
    # units: m/s^2
    # source: HDM_bd_walk_001_120.amc        (optional)
    # noise: mpu6050                         (optional, any further key: value)
    time,lwrist_x,lwrist_y,lwrist_z,rwrist_x,rwrist_y,rwrist_z
    0,0.12,9.79,-0.3,...

* The first line names the format and its version; then ``# key: value``
  lines (``fps``, ``kind`` and ``units`` required, keys ``[a-z0-9_-]``), then
  one header row ``time`` + ``<site>_x,<site>_y,<site>_z`` per site, then one
  row per sample.  Time is in seconds, strictly increasing (the sample rate
  is nominal: real recorders may jitter or drop samples).
* A missing value is an empty field or ``nan`` and reads as NaN; the time
  column may not be missing.  Blank lines may only end the file.

NPZ (``.npz``): arrays ``times [T]``, ``values [T, S, 3]``, ``sites`` (str),
``fps``, ``kind``, ``units``, ``source``, ``format_version`` (0-d) and
``metadata`` (0-d str, JSON object).

Readers are strict: anything else raises :class:`MocapFormatError` naming the
file (and line, for CSV).  Nothing is read past the end, so a truncated file
fails instead of hanging.
"""

from __future__ import annotations

import io
import json
import math
import re
import zipfile
from collections.abc import Sequence
from os import PathLike
from pathlib import Path

import numpy as np

from .errors import MocapFormatError, SensorError
from .virtual_sensors import KINDS, UNITS, SensorSignals

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "write_recording", "read_recording"]

FORMAT_NAME = "sparsemocap-recording"
FORMAT_VERSION = 1
_AXES = ("x", "y", "z")
_KEY = re.compile(r"^[a-z0-9_-]+$")
_SITE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_REQUIRED = ("fps", "kind", "units")
_NPZ_KEYS = {"times", "values", "sites", "fps", "kind", "units", "source", "format_version", "metadata"}


def _suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".npz"):
        raise SensorError(f"{path}: recordings end in .csv or .npz")
    return suffix


def write_recording(path: str | PathLike[str], signals: SensorSignals) -> Path:
    """Write ``signals`` to ``path`` (format by suffix, ``.csv`` or ``.npz``)."""
    path = Path(path)
    suffix = _suffix(path)
    for name in signals.sites:
        if not _SITE.match(name):
            raise SensorError(f"site name {name!r} cannot be a recording column")
    for key, value in signals.metadata.items():
        if not _KEY.match(key) or key in (*_REQUIRED, "source") or "\n" in str(value):
            raise SensorError(f"metadata entry {key!r} cannot be written to a recording")
    if "\n" in signals.source:
        raise SensorError("the source of a recording must be one line")
    try:
        if suffix == ".csv":
            path.write_text(_csv_text(signals), encoding="utf-8", newline="\n")
        else:
            _write_npz(path, signals)
    except OSError as exc:
        raise SensorError(f"{path}: cannot write recording: {exc.strerror or exc}") from None
    return path


def _fmt(x: float) -> str:
    return "" if math.isnan(x) else repr(float(x))  # repr: shortest exact round trip


def _csv_text(signals: SensorSignals) -> str:
    out = io.StringIO()
    out.write(f"# {FORMAT_NAME} {FORMAT_VERSION}\n")
    fps = str(int(signals.fps)) if signals.fps.is_integer() else repr(signals.fps)  # exact
    out.write(f"# fps: {fps}\n# kind: {signals.kind}\n# units: {UNITS}\n")
    if signals.source:
        out.write(f"# source: {signals.source}\n")
    for key, value in signals.metadata.items():
        out.write(f"# {key}: {value}\n")
    out.write(",".join(["time"] + [f"{s}_{a}" for s in signals.sites for a in _AXES]) + "\n")
    flat = signals.values.reshape(signals.n_frames, -1)
    for t, row in zip(signals.times, flat):
        out.write(",".join([_fmt(t)] + [_fmt(v) for v in row]) + "\n")
    return out.getvalue()


def _write_npz(path: Path, signals: SensorSignals) -> None:
    with path.open("wb") as fh:
        np.savez(
            fh,
            times=signals.times,
            values=signals.values,
            sites=np.array(signals.sites, dtype=str),
            fps=np.float64(signals.fps),
            kind=np.array(signals.kind),
            units=np.array(UNITS),
            source=np.array(signals.source),
            format_version=np.int64(FORMAT_VERSION),
            metadata=np.array(json.dumps(signals.metadata)),
        )


def read_recording(path: str | PathLike[str]) -> SensorSignals:
    """Read a recording written by :func:`write_recording` or a real recorder.

    Raises:
        MocapFormatError: the file is malformed (message ``file:line: reason``).
        SensorError: the suffix is neither ``.csv`` nor ``.npz``.
    """
    path = Path(path)
    suffix = _suffix(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise MocapFormatError(f"cannot read recording: {exc.strerror or exc}", path) from None
    return _read_csv(path, raw) if suffix == ".csv" else _read_npz(path, raw)


# ------------------------------------------------------------------ CSV reader


def _parse_header(path: Path, lines: list[str]) -> tuple[dict[str, str], int]:
    """Parse the ``#`` lines; returns ``(fields, index of the column row)``."""
    first = lines[0].strip() if lines else ""
    m = re.fullmatch(r"#\s*" + re.escape(FORMAT_NAME) + r"\s+(\S+)", first)
    if not m:
        raise MocapFormatError(
            f"not a sensor recording: the first line must be '# {FORMAT_NAME} {FORMAT_VERSION}'", path, 1
        )
    if m.group(1) != str(FORMAT_VERSION):
        raise MocapFormatError(
            f"unknown recording format version {m.group(1)!r} (this reader knows {FORMAT_VERSION})", path, 1
        )
    fields: dict[str, str] = {}
    i = 1
    while i < len(lines) and lines[i].startswith("#"):
        body = lines[i][1:].strip()
        key, sep, value = body.partition(":")
        key, value = key.strip(), value.strip()
        if not sep or not _KEY.match(key):
            raise MocapFormatError(f"header line must read '# key: value', got {lines[i]!r}", path, i + 1)
        if key in fields:
            raise MocapFormatError(f"header key {key!r} given twice", path, i + 1)
        fields[key] = value
        i += 1
    for key in _REQUIRED:
        if key not in fields:
            raise MocapFormatError(f"header lacks '# {key}: …'", path, i + 1 if i < len(lines) else None)
    return fields, i


def _check_fields(path: Path, fields: dict[str, str]) -> tuple[float, str]:
    try:
        fps = float(fields["fps"])
    except ValueError:
        fps = float("nan")
    if not (math.isfinite(fps) and fps > 0):
        raise MocapFormatError(f"fps must be a positive number, got {fields['fps']!r}", path)
    if fields["kind"] not in KINDS:
        raise MocapFormatError(f"kind must be one of {', '.join(KINDS)}, got {fields['kind']!r}", path)
    if fields["units"] != UNITS:
        raise MocapFormatError(f"units must be {UNITS!r}, got {fields['units']!r}", path)
    return fps, fields["kind"]


def _parse_columns(path: Path, line: str, lineno: int) -> list[str]:
    cols = [c.strip() for c in line.split(",")]
    if not cols or cols[0] != "time" or (len(cols) - 1) % 3 or len(cols) < 4:
        raise MocapFormatError(
            "column row must be 'time' followed by <site>_x,<site>_y,<site>_z for at least one site",
            path,
            lineno,
        )
    sites = []
    for k in range(1, len(cols), 3):
        site = cols[k][:-2]
        expected = [f"{site}_{a}" for a in _AXES]
        if cols[k : k + 3] != expected or not _SITE.match(site):
            raise MocapFormatError(
                f"columns {k + 1}–{k + 3} must be {','.join(expected)}, got {','.join(cols[k : k + 3])}",
                path,
                lineno,
            )
        if site in sites:
            raise MocapFormatError(f"site {site!r} appears twice in the column row", path, lineno)
        sites.append(site)
    return sites


def _value(token: str, path: Path, lineno: int, col: int) -> float:
    token = token.strip()
    if token == "" or token.lower() == "nan":
        return math.nan
    try:
        value = float(token)
    except ValueError:
        raise MocapFormatError(f"column {col}: not a number: {token!r}", path, lineno) from None
    if not math.isfinite(value):
        raise MocapFormatError(
            f"column {col}: value must be finite (or empty for missing), got {token!r}", path, lineno
        )
    return value


def _read_csv(path: Path, raw: bytes) -> SensorSignals:
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MocapFormatError(f"not UTF-8 text (byte {exc.start})", path) from None
    lines = text.splitlines()
    fields, i = _parse_header(path, lines)
    fps, kind = _check_fields(path, fields)
    if i >= len(lines):
        raise MocapFormatError("the column row is missing (file truncated?)", path, i + 1)
    sites = _parse_columns(path, lines[i], i + 1)
    width = 1 + 3 * len(sites)
    end = len(lines)
    while end > i + 1 and not lines[end - 1].strip():
        end -= 1  # trailing blank lines are allowed
    rows = []
    last_time = -math.inf
    for k in range(i + 1, end):
        lineno = k + 1
        line = lines[k]
        if not line.strip():
            raise MocapFormatError("blank line inside the data", path, lineno)
        if line.startswith("#"):
            raise MocapFormatError("comment lines may only precede the column row", path, lineno)
        tokens = line.split(",")
        if len(tokens) != width:
            raise MocapFormatError(f"expected {width} columns, got {len(tokens)}", path, lineno)
        row = [_value(tok, path, lineno, c + 1) for c, tok in enumerate(tokens)]
        if math.isnan(row[0]):
            raise MocapFormatError("the time may not be missing", path, lineno)
        if row[0] <= last_time:
            raise MocapFormatError(
                f"time {row[0]!r} does not increase (previous {last_time!r})", path, lineno
            )
        last_time = row[0]
        rows.append(row)
    if not rows:
        raise MocapFormatError("the recording has no samples", path, i + 2)
    data = np.asarray(rows, dtype=np.float64)
    meta = {k: v for k, v in fields.items() if k not in (*_REQUIRED, "source")}
    return SensorSignals(
        data[:, 0],
        data[:, 1:].reshape(len(rows), len(sites), 3),
        tuple(sites),
        fps,
        kind,
        source=fields.get("source", ""),
        metadata=meta,
    )


# ------------------------------------------------------------------ NPZ reader


def _scalar(path: Path, arrays: dict[str, np.ndarray], key: str, kind: str) -> object:
    arr = arrays[key]
    if arr.shape != () or arr.dtype.kind not in kind:
        raise MocapFormatError(
            f"array {key!r} must be a scalar of kind {kind!r}, got shape {arr.shape} dtype {arr.dtype}", path
        )
    return arr.item()


def _read_npz(path: Path, raw: bytes) -> SensorSignals:
    try:
        with np.load(io.BytesIO(raw), allow_pickle=False) as npz:
            keys = set(npz.files)
            missing = sorted(_NPZ_KEYS - keys)
            if missing:
                raise MocapFormatError(f"NPZ recording lacks array(s) {', '.join(missing)}", path)
            arrays = {k: npz[k] for k in _NPZ_KEYS}
    except MocapFormatError:
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as exc:
        raise MocapFormatError(f"not a readable NPZ recording ({exc})", path) from None
    version = _scalar(path, arrays, "format_version", "iu")
    if version != FORMAT_VERSION:
        raise MocapFormatError(
            f"unknown recording format version {version!r} (this reader knows {FORMAT_VERSION})", path
        )
    fps = float(_scalar(path, arrays, "fps", "fiu"))  # type: ignore[arg-type]
    kind = str(_scalar(path, arrays, "kind", "U"))
    units = str(_scalar(path, arrays, "units", "U"))
    source = str(_scalar(path, arrays, "source", "U"))
    try:
        meta = json.loads(str(_scalar(path, arrays, "metadata", "U")))
    except json.JSONDecodeError:
        meta = None
    if not isinstance(meta, dict) or not all(isinstance(v, str) for v in meta.values()):
        raise MocapFormatError("array 'metadata' must hold a JSON object of strings", path)
    if units != UNITS:
        raise MocapFormatError(f"units must be {UNITS!r}, got {units!r}", path)
    times, values, sites = arrays["times"], arrays["values"], arrays["sites"]
    if times.dtype.kind != "f" or values.dtype.kind != "f" or sites.dtype.kind != "U":
        raise MocapFormatError("times and values must be float arrays and sites a str array", path)
    if sites.ndim != 1 or times.ndim != 1 or values.shape != (times.shape[0], sites.shape[0], 3):
        raise MocapFormatError(
            f"shapes do not agree: times {times.shape}, values {values.shape}, sites {sites.shape}", path
        )
    _check_times(path, times)
    try:
        return SensorSignals(
            times, values, tuple(str(s) for s in sites), fps, kind, source=source, metadata=meta
        )
    except SensorError as exc:
        raise MocapFormatError(str(exc), path) from None


def _check_times(path: Path, times: Sequence[float] | np.ndarray) -> None:
    times = np.asarray(times)
    if times.size == 0:
        raise MocapFormatError("the recording has no samples", path)
    if not np.all(np.isfinite(times)):
        raise MocapFormatError("times must be finite", path)
    bad = np.flatnonzero(np.diff(times) <= 0)
    if bad.size:
        raise MocapFormatError(f"time does not increase at sample {bad[0] + 1}", path)
