"""Download public motion capture takes (CMU, HDM05) into a verified local cache.

Sources and licences
--------------------
* **CMU Graphics Lab Motion Capture Database**, http://mocap.cs.cmu.edu/ —
  per subject ``subjects/<NN>/<NN>.asf`` (skeleton) and
  ``subjects/<NN>/<NN>_<TT>.amc`` (takes; subject and take numbers written
  with at least two digits).  Terms (from the site's FAQ): free for research;
  the data may be included in commercially sold products, but may not be
  resold directly, even in converted form.  Credit: "The data used in this
  project was obtained from mocap.cs.cmu.edu.  The database was created with
  funding from NSF EIA-0196217."
* **HDM05** (Müller, Röder, Clausen, Eberhardt, Krüger, Weber: "Documentation
  Mocap Database HDM05", Universität Bonn, 2007),
  http://resources.mpi-inf.mpg.de/HDM05/ — skeletons ``asf/HDM_<p>.asf``
  for the performers ``bd bk dg mm tr`` and one AMC archive per scene,
  ``<scene>/HDM_<scene>_amc.zip`` (e.g. ``01-01``).  Licence: Creative
  Commons Attribution-ShareAlike 3.0.  The official site asks users to fill
  in a short form before downloading and may refuse scripted requests; when
  it does, download by hand after the form and point sparsemocap at the
  folder, or give the address you were granted as the base URL.  The CMU
  set is therefore the default demo data.

Verification
------------
Neither site publishes checksums.  A file therefore enters the cache only
after these checks, on a temporary name in the destination folder that is
renamed into place at the end (never a half-written file under the real
name; failed attempts leave nothing behind):

1. the byte count equals the server's ``Content-Length`` (a cut transfer is
   retried);
2. the content is not an HTML page (a form or login page served instead of
   the file) and not smaller than a plausible minimum;
3. where a SHA-256 (and size) is known — pinned in :data:`KNOWN_FILES`
   or pinned in the cache registry with ``update_registry=True`` /
   ``sparsemocap download --update-registry`` — it must match exactly;
4. where none is known, the file must parse with sparsemocap's own strict
   reader (ASF; AMC on its subject's skeleton; every AMC of an HDM05 zip).
   A truncation that happens to end exactly at a frame boundary cannot be
   told from a shorter take this way: pin the checksums once fetched.

:data:`KNOWN_FILES` is empty in this release: the checksums are to be pinned
once the files have been fetched from the official sites (run
``sparsemocap download cmu --update-registry`` and copy the printed entries).

The cache registry ``registry.json`` at the top of the destination records
the size and SHA-256 of every file that entered the cache, how it was
verified and whether the hash is pinned; a cached file whose content no
longer matches its record is downloaded again.

The default destination is ``platformdirs.user_cache_dir("sparsemocap")``
(e.g. ``~/.cache/sparsemocap`` on Linux), overridable with ``dest`` or the
environment variable ``SPARSEMOCAP_CACHE``.  The base URL of every source
is overridable with ``base_url`` or ``SPARSEMOCAP_DOWNLOAD_URL`` (mirrors,
tests against a local server).

Why not pooch: the parse check has to run *before* a file enters the cache,
HDM05 archives are verified member by member, and progress goes through
sparsemocap's own callback.  What pooch would add beyond that — SHA-256 via
:mod:`hashlib`, a temporary name and a rename, retries — is a few lines of
standard library here, so there is no extra dependency.
"""

from __future__ import annotations

import hashlib
import http.client
import json
import os
import re
import socket
import tempfile
import time
import urllib.error
import urllib.parse
import urllib.request
import zipfile
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from .atomic import atomic_write_bytes, atomic_write_text, file_mode
from .errors import MocapFormatError, SparsemocapError
from .progress import ProgressCallback

__all__ = [
    "DownloadError",
    "RemoteFile",
    "FetchResult",
    "Source",
    "SOURCES",
    "KNOWN_FILES",
    "CMU_DEMO_TAKES",
    "HDM05_PERFORMERS",
    "default_cache_dir",
    "base_url_for",
    "cmu_files",
    "hdm05_files",
    "fetch_files",
    "fetch_cmu_subjects",
    "fetch_demo_data",
    "load_registry",
]

ENV_URL = "SPARSEMOCAP_DOWNLOAD_URL"
ENV_CACHE = "SPARSEMOCAP_CACHE"
REGISTRY_NAME = "registry.json"
_TMP_PREFIX = ".download-"
_MIN_SIZE = {"asf": 512, "amc": 512, "zip": 22}
_USER_AGENT = "sparsemocap-download (+https://pypi.org/project/sparsemocap/)"


class DownloadError(SparsemocapError):
    """A file could not be downloaded or failed verification (nothing was cached)."""


@dataclass(frozen=True)
class Source:
    """A public mocap database: where it lives and under what terms."""

    name: str
    title: str
    base_url: str
    licence: str
    credit: str
    note: str = ""


SOURCES: dict[str, Source] = {
    "cmu": Source(
        name="cmu",
        title="CMU Graphics Lab Motion Capture Database",
        base_url="http://mocap.cs.cmu.edu/",
        licence="Free for research; may be included in commercially sold products, "
        "but not resold directly, even in converted form (mocap.cs.cmu.edu FAQ).",
        credit="The data used in this project was obtained from mocap.cs.cmu.edu. "
        "The database was created with funding from NSF EIA-0196217.",
    ),
    "hdm05": Source(
        name="hdm05",
        title="HDM05 Motion Capture Database (Universität Bonn / MPI Informatik)",
        base_url="http://resources.mpi-inf.mpg.de/HDM05/",
        licence="Creative Commons Attribution-ShareAlike 3.0 Unported (CC BY-SA 3.0).",
        credit="M. Müller, T. Röder, M. Clausen, B. Eberhardt, B. Krüger, A. Weber: "
        "Documentation Mocap Database HDM05. Tech. report CG-2007-2, Universität Bonn, 2007.",
        note="The official site asks for a short form before downloading and may refuse "
        "scripted requests; if so, download by hand and pass the folder to sparsemocap, "
        f"or give the granted address with --url / {ENV_URL}.",
    ),
}

#: The fixed demo set: CMU subjects 02, 07 and 09 (three performers, so one
#: can be left out of the database): ``(take, description)``.
CMU_DEMO_TAKES: tuple[tuple[str, str], ...] = (
    ("02_01", "walk"),
    ("02_02", "walk"),
    ("02_03", "run/jog"),
    ("07_01", "walk"),
    ("07_02", "walk"),
    ("09_01", "run"),
)

HDM05_PERFORMERS = ("bd", "bk", "dg", "mm", "tr")

#: Pinned ``relpath -> (sha256, size)`` of files whose checksums are known.
#: Empty: no checksums are published; pin them once fetched (see module doc).
KNOWN_FILES: dict[str, tuple[str, int]] = {}


@dataclass(frozen=True)
class RemoteFile:
    """One file to fetch.

    Attributes:
        relpath: path inside the cache (``/``-separated), e.g. ``cmu/02/02_01.amc``.
        url_path: path relative to the source's base URL, e.g. ``subjects/02/02_01.amc``.
        kind: ``"asf"``, ``"amc"`` or ``"zip"`` (an HDM05 AMC archive).
        source: key of :data:`SOURCES`.
        sha256: expected SHA-256 (hex), or None when unknown.
        size: expected size in bytes, or None when unknown.
        skeleton: relpath of the ASF an AMC is parsed with (fetch it first).
        extract_to: for a zip, the relpath of the folder its AMCs go to.
        description: what the take shows.
    """

    relpath: str
    url_path: str
    kind: str
    source: str
    sha256: str | None = None
    size: int | None = None
    skeleton: str | None = None
    extract_to: str | None = None
    description: str = ""


@dataclass
class FetchResult:
    """What happened to one :class:`RemoteFile`.

    ``status`` is ``"downloaded"``, ``"cached"`` (already present and
    matching its record) or ``"failed"``; ``verified`` says how
    (``"sha256"`` or ``"size+parse"``); ``paths`` are the files in the cache
    (several for an extracted zip); ``error`` is the reason of a failure.
    """

    file: RemoteFile
    status: str
    verified: str = ""
    paths: list[Path] = field(default_factory=list)
    sha256: str = ""
    size: int = 0
    attempts: int = 0
    error: str = ""


# --------------------------------------------------------------------------- locations


def default_cache_dir() -> Path:
    """``$SPARSEMOCAP_CACHE``, else ``platformdirs.user_cache_dir("sparsemocap")``."""
    env = os.environ.get(ENV_CACHE)
    if env:
        return Path(env).expanduser()
    try:
        from platformdirs import user_cache_dir
    except ImportError:  # pragma: no cover - platformdirs is a dependency
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        return Path(base) / "sparsemocap"
    return Path(user_cache_dir("sparsemocap", appauthor=False))


def base_url_for(source: str, base_url: str | None = None) -> str:
    """The base URL of ``source``: ``base_url``, else ``$SPARSEMOCAP_DOWNLOAD_URL``, else official."""
    url = base_url or os.environ.get(ENV_URL) or SOURCES[source].base_url
    if not re.match(r"^https?://", url):
        raise DownloadError(f"base URL must start with http:// or https://, not {url!r}")
    return url if url.endswith("/") else url + "/"


# --------------------------------------------------------------------------- file lists


def _cmu_id(text: str, what: str) -> str:
    if not re.fullmatch(r"\d{1,3}", text) or int(text) == 0:
        raise SparsemocapError(f"CMU {what} must be a number such as 02 or 143, not {text!r}")
    return f"{int(text):02d}"


def _known(relpath: str) -> tuple[str | None, int | None]:
    sha, size = KNOWN_FILES.get(relpath, (None, None))
    return sha, size


def _cmu_asf(subject: str) -> RemoteFile:
    rel = f"cmu/{subject}/{subject}.asf"
    sha, size = _known(rel)
    return RemoteFile(
        rel,
        f"subjects/{subject}/{subject}.asf",
        "asf",
        "cmu",
        sha,
        size,
        description=f"CMU subject {subject} skeleton",
    )


def _cmu_amc(subject: str, take: str, description: str = "") -> RemoteFile:
    rel = f"cmu/{subject}/{subject}_{take}.amc"
    sha, size = _known(rel)
    return RemoteFile(
        rel,
        f"subjects/{subject}/{subject}_{take}.amc",
        "amc",
        "cmu",
        sha,
        size,
        skeleton=f"cmu/{subject}/{subject}.asf",
        description=description,
    )


def cmu_files(takes: Sequence[str] | None = None) -> list[RemoteFile]:
    """The CMU files for ``takes`` (``"NN_TT"``; default :data:`CMU_DEMO_TAKES`), skeletons first."""
    described = dict(CMU_DEMO_TAKES)
    chosen = list(takes) if takes is not None else [t for t, _ in CMU_DEMO_TAKES]
    asfs: dict[str, RemoteFile] = {}
    amcs = []
    for take in chosen:
        m = re.fullmatch(r"(\d+)_(\d+)", take)
        if not m:
            raise SparsemocapError(f"CMU take must look like 02_01 (subject_take), not {take!r}")
        subject, trial = _cmu_id(m[1], "subject"), _cmu_id(m[2], "take")
        asfs.setdefault(subject, _cmu_asf(subject))
        amcs.append(_cmu_amc(subject, trial, described.get(f"{subject}_{trial}", "")))
    return list(asfs.values()) + amcs


def hdm05_files(performers: Sequence[str] | None = None, scenes: Sequence[str] = ()) -> list[RemoteFile]:
    """HDM05 skeletons of ``performers`` (default all five) and AMC archives of ``scenes``.

    A scene archive holds the takes of every performer for that scene
    (e.g. ``01-01``), so all five skeletons are fetched when scenes are given.
    """
    perf = list(performers) if performers else list(HDM05_PERFORMERS)
    if scenes:
        perf = list(HDM05_PERFORMERS)
    for p in perf:
        if p not in HDM05_PERFORMERS:
            raise SparsemocapError(f"HDM05 performer must be one of {', '.join(HDM05_PERFORMERS)}, not {p!r}")
    out = []
    for p in perf:
        rel = f"hdm05/asf/HDM_{p}.asf"
        sha, size = _known(rel)
        out.append(
            RemoteFile(
                rel,
                f"asf/HDM_{p}.asf",
                "asf",
                "hdm05",
                sha,
                size,
                description=f"HDM05 performer {p} skeleton",
            )
        )
    for s in scenes:
        if not re.fullmatch(r"\d\d-\d\d", s):
            raise SparsemocapError(f"HDM05 scene must look like 01-01, not {s!r}")
        rel = f"hdm05/zip/HDM_{s}_amc.zip"
        sha, size = _known(rel)
        out.append(
            RemoteFile(
                rel,
                f"{s}/HDM_{s}_amc.zip",
                "zip",
                "hdm05",
                sha,
                size,
                extract_to=f"hdm05/amc/{s}",
                description=f"HDM05 scene {s} takes",
            )
        )
    return out


# --------------------------------------------------------------------------- registry


def load_registry(dest: str | os.PathLike[str]) -> dict:
    """The cache registry of ``dest`` (``{"version": 1, "files": {relpath: record}}``)."""
    path = Path(dest) / REGISTRY_NAME
    if not path.is_file():
        return {"version": 1, "files": {}}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(data, dict) or not isinstance(data.get("files"), dict):
            raise ValueError("no 'files' table")
        return data
    except (ValueError, OSError) as exc:
        raise DownloadError(f"{path}: damaged cache registry ({exc}); delete it to start afresh") from exc


def _save_registry(dest: Path, registry: dict) -> None:
    dest.mkdir(parents=True, exist_ok=True)
    atomic_write_text(dest / REGISTRY_NAME, json.dumps(registry, indent=1, sort_keys=True) + "\n")


def _publish(tmp: str | Path, target: Path) -> None:
    """Rename a finished temporary file into place with the usual permissions
    (``mkstemp`` creates files readable by their owner only)."""
    os.chmod(tmp, file_mode())
    os.replace(tmp, target)


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# --------------------------------------------------------------------------- fetching


class _Transient(Exception):
    """A failure worth another attempt."""


def _download(url: str, tmp: Path, timeout: float) -> tuple[int, str]:
    """Stream ``url`` into ``tmp``; return (size, sha256).  Raises _Transient or DownloadError."""
    req = urllib.request.Request(url, headers={"User-Agent": _USER_AGENT})
    h = hashlib.sha256()
    n = 0
    try:
        with urllib.request.urlopen(req, timeout=timeout) as resp, tmp.open("wb") as out:
            length = resp.headers.get("Content-Length")
            expected = int(length) if length and length.isdigit() else None
            while True:
                chunk = resp.read(1 << 16)
                if not chunk:
                    break
                out.write(chunk)
                h.update(chunk)
                n += len(chunk)
            if expected is not None and n != expected:
                raise _Transient(f"transfer cut short: got {n} of {expected} bytes")
    except urllib.error.HTTPError as exc:
        if exc.code in (408, 425, 429) or exc.code >= 500:
            raise _Transient(f"HTTP {exc.code} {exc.reason}") from exc
        hint = " (the site may require its download form first)" if exc.code in (401, 403) else ""
        raise DownloadError(f"HTTP {exc.code} {exc.reason}{hint}") from exc
    except (urllib.error.URLError, http.client.HTTPException, socket.timeout, ConnectionError) as exc:
        reason = getattr(exc, "reason", exc)
        raise _Transient(f"{type(exc).__name__}: {reason}") from exc
    return n, h.hexdigest()


def _looks_like_html(path: Path) -> bool:
    with path.open("rb") as fh:
        head = fh.read(512).lstrip().lower()
    return head.startswith((b"<!doctype html", b"<html", b"<head", b"<?xml"))


def _parse_check(f: RemoteFile, tmp: Path, dest: Path) -> None:
    """Parse the downloaded file with our strict readers; raise MocapFormatError."""
    from .asf_amc import read_amc, read_asf

    if f.kind == "asf":
        read_asf(tmp)
    elif f.kind == "amc":
        if f.skeleton is None:
            raise DownloadError(f"{f.relpath}: no skeleton to check the AMC with")
        skel = dest / f.skeleton
        if not skel.is_file():
            raise DownloadError(f"{f.relpath}: its skeleton {f.skeleton} is not in the cache")
        read_amc(tmp, read_asf(skel), fps=120.0)
    elif f.kind == "zip":
        _check_zip(tmp, dest)


def _hdm05_asf_of(member: str) -> str | None:
    m = re.match(r"^HDM_([a-z]+)_", Path(member).name)
    return m[1] if m else None


def _check_zip(path: Path, dest: Path) -> list[str]:
    """Test an HDM05 AMC archive: CRCs, safe names, every AMC parses on its performer's skeleton."""
    from .asf_amc import read_amc, read_asf

    try:
        with zipfile.ZipFile(path) as zf:
            bad = zf.testzip()
            if bad is not None:
                raise _Transient(f"archive member {bad} fails its CRC")
            members = [i for i in zf.infolist() if not i.is_dir() and i.filename.lower().endswith(".amc")]
            if not members:
                raise DownloadError("archive holds no .amc file")
            skeletons: dict[str, object] = {}
            with tempfile.TemporaryDirectory(prefix=_TMP_PREFIX, dir=path.parent) as td:
                for info in members:
                    name = Path(info.filename).name
                    performer = _hdm05_asf_of(name)
                    if performer is None or performer not in HDM05_PERFORMERS:
                        raise DownloadError(f"archive member {info.filename}: not an HDM_<performer>_… take")
                    asf_path = dest / "hdm05" / "asf" / f"HDM_{performer}.asf"
                    if performer not in skeletons:
                        if not asf_path.is_file():
                            raise DownloadError(f"skeleton HDM_{performer}.asf is not in the cache")
                        skeletons[performer] = read_asf(asf_path)
                    member = Path(td) / name
                    member.write_bytes(zf.read(info))
                    read_amc(member, skeletons[performer])  # type: ignore[arg-type]
                    member.unlink()
            return [m.filename for m in members]
    except (zipfile.BadZipFile, zlib.error, EOFError) as exc:
        raise _Transient(f"not a valid zip archive ({exc})") from exc


def _extract_zip(path: Path, f: RemoteFile, dest: Path) -> list[Path]:
    """Move the AMCs of a verified archive into ``extract_to`` (each via a temporary name)."""
    folder = dest / (f.extract_to or "")
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    with zipfile.ZipFile(path) as zf:
        for info in zf.infolist():
            if info.is_dir() or not info.filename.lower().endswith(".amc"):
                continue
            target = folder / Path(info.filename).name  # flat: no path from the archive is trusted
            atomic_write_bytes(target, zf.read(info))
            out.append(target)
    return out


def _sweep_stale(folder: Path, age: float = 3600.0) -> None:
    """Remove temporary files of interrupted earlier runs (older than ``age`` seconds)."""
    if not folder.is_dir():
        return
    now = time.time()
    for p in folder.glob(_TMP_PREFIX + "*"):
        try:
            if now - p.stat().st_mtime > age and p.is_file():
                p.unlink()
        except OSError:
            pass


def _cached_ok(f: RemoteFile, dest: Path, registry: dict) -> FetchResult | None:
    """A result for a file already in the cache and matching its record, else None."""
    path = dest / f.relpath
    record = registry["files"].get(f.relpath)
    if not path.is_file() or record is None:
        return None
    if record.get("size") != path.stat().st_size or _sha256_file(path) != record.get("sha256"):
        return None
    if f.sha256 is not None and record["sha256"] != f.sha256:
        return None
    paths = [dest / p for p in record.get("extracted", [])] or [path]
    if not all(p.is_file() for p in paths):
        return None
    return FetchResult(f, "cached", record.get("verified", ""), paths, record["sha256"], record["size"])


def _fetch_one(
    f: RemoteFile,
    dest: Path,
    base: str,
    registry: dict,
    *,
    retries: int,
    timeout: float,
    backoff: float,
    update_registry: bool,
) -> FetchResult:
    cached = _cached_ok(f, dest, registry)
    if cached is not None:
        if update_registry and not registry["files"][f.relpath].get("pinned"):
            registry["files"][f.relpath]["pinned"] = True
        return cached
    record = registry["files"].get(f.relpath, {})
    want_sha = f.sha256 or (record.get("sha256") if record.get("pinned") else None)
    want_size = f.size if f.sha256 else (record.get("size") if record.get("pinned") else f.size)
    url = urllib.parse.urljoin(base, f.url_path)
    target = dest / f.relpath
    target.parent.mkdir(parents=True, exist_ok=True)
    _sweep_stale(target.parent)
    error = ""
    for attempt in range(1, retries + 2):
        fd, tmp_name = tempfile.mkstemp(prefix=_TMP_PREFIX, suffix="-" + target.name, dir=target.parent)
        os.close(fd)
        tmp = Path(tmp_name)
        try:
            size, sha = _download(url, tmp, timeout)
            if want_size is not None and size != want_size:
                raise _Transient(f"size mismatch: expected {want_size} bytes, got {size}")
            if want_sha is not None:
                if sha != want_sha:
                    raise _Transient(f"SHA-256 mismatch: expected {want_sha}, got {sha}")
                verified = "sha256"
            else:
                if size < _MIN_SIZE.get(f.kind, 1):
                    raise _Transient(f"only {size} bytes: too small for a .{f.kind} file")
                if _looks_like_html(tmp):
                    raise DownloadError(
                        "the server sent a web page instead of the file (a download form or an error page?)"
                    )
                try:
                    _parse_check(f, tmp, dest)
                except MocapFormatError as exc:
                    raise _Transient(f"parse check failed: {exc}") from exc
                verified = "size+parse"
            if f.kind == "zip":
                if verified == "sha256":  # pinned, but the members must still be usable
                    try:
                        _check_zip(tmp, dest)
                    except MocapFormatError as exc:
                        raise DownloadError(f"archive member does not parse: {exc}") from exc
                paths = _extract_zip(tmp, f, dest)
                _publish(tmp, target)
                extracted = [p.relative_to(dest).as_posix() for p in paths]
            else:
                _publish(tmp, target)
                paths, extracted = [target], []
            registry["files"][f.relpath] = {
                "sha256": sha,
                "size": size,
                "url": url,
                "verified": verified,
                "pinned": bool(want_sha is not None or update_registry),
                "fetched": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                **({"extracted": extracted} if extracted else {}),
            }
            return FetchResult(f, "downloaded", verified, paths, sha, size, attempt)
        except _Transient as exc:
            error = str(exc)
            if attempt <= retries and backoff > 0:
                time.sleep(backoff * 2 ** (attempt - 1))
        except DownloadError as exc:
            error = str(exc)
            return FetchResult(f, "failed", attempts=attempt, error=f"{url}: {error}")
        finally:
            tmp.unlink(missing_ok=True)
    return FetchResult(
        f, "failed", attempts=retries + 1, error=f"{url}: {error} (after {retries + 1} attempts)"
    )


def fetch_files(
    files: Sequence[RemoteFile],
    dest: str | os.PathLike[str] | None = None,
    *,
    base_url: str | None = None,
    retries: int = 2,
    timeout: float = 60.0,
    backoff: float = 1.0,
    update_registry: bool = False,
    progress: ProgressCallback | None = None,
    raise_on_error: bool = True,
) -> list[FetchResult]:
    """Fetch ``files`` into the cache ``dest``, verifying each (see the module doc).

    Args:
        files: what to fetch; skeletons must come before the AMCs parsed with them.
        dest: cache folder (default :func:`default_cache_dir`).
        base_url: base URL for every source (default ``$SPARSEMOCAP_DOWNLOAD_URL``,
            else each source's official address).
        retries: further attempts after a failed one (cut transfer, network
            error, server error, checksum or parse failure).
        timeout: seconds per network operation.
        backoff: seconds before the first retry, doubling each time.
        update_registry: pin the SHA-256 of every verified file in the cache
            registry, so that later downloads must match it exactly.
        progress: called as ``progress(done, total, relpath)`` per file.
        raise_on_error: raise :class:`DownloadError` naming every failed file
            (after trying all of them); otherwise return the failures too.

    Returns:
        One :class:`FetchResult` per file, in order.
    """
    dest = Path(dest) if dest is not None else default_cache_dir()
    dest.mkdir(parents=True, exist_ok=True)
    registry = load_registry(dest)
    results = []
    try:
        failed_rel: set[str] = set()
        for i, f in enumerate(files):
            base = base_url_for(f.source, base_url)
            if f.skeleton is not None and f.skeleton in failed_rel:
                result = FetchResult(
                    f, "failed", error=f"{f.relpath}: not fetched, its skeleton {f.skeleton} failed"
                )
            else:
                result = _fetch_one(
                    f,
                    dest,
                    base,
                    registry,
                    retries=retries,
                    timeout=timeout,
                    backoff=backoff,
                    update_registry=update_registry,
                )
            if result.status == "failed":
                failed_rel.add(f.relpath)
            results.append(result)
            if progress is not None:
                progress(i + 1, len(files), f.relpath)
    finally:
        _save_registry(dest, registry)
    failed = [r for r in results if r.status == "failed"]
    if failed and raise_on_error:
        lines = "\n  ".join(r.error for r in failed)
        raise DownloadError(
            f"{len(failed)} of {len(files)} file(s) failed, nothing of them was kept:\n  {lines}"
        )
    return results


def fetch_cmu_subjects(
    subjects: Iterable[str], dest: str | os.PathLike[str] | None = None, *, max_takes: int = 99, **options
) -> list[FetchResult]:
    """Fetch every take of each CMU subject: takes 01, 02, … until the first one the
    server does not have (HTTP 404), at most ``max_takes``.  Options as :func:`fetch_files`."""
    raise_on_error = options.pop("raise_on_error", True)
    progress = options.pop("progress", None)
    results: list[FetchResult] = []
    subjects = [_cmu_id(s, "subject") for s in subjects]
    for si, subject in enumerate(subjects):
        (asf,) = fetch_files([_cmu_asf(subject)], dest, raise_on_error=False, **options)
        results.append(asf)
        if asf.status == "failed":
            continue
        for t in range(1, max_takes + 1):
            (r,) = fetch_files([_cmu_amc(subject, f"{t:02d}")], dest, raise_on_error=False, **options)
            if r.status == "failed" and "HTTP 404" in r.error:
                if t == 1:
                    results.append(r)
                break
            results.append(r)
            if progress is not None:
                progress(si, len(subjects), r.file.relpath)
        if progress is not None:
            progress(si + 1, len(subjects), f"subject {subject}")
    failed = [r for r in results if r.status == "failed"]
    if failed and raise_on_error:
        lines = "\n  ".join(r.error for r in failed)
        raise DownloadError(f"{len(failed)} file(s) failed, nothing of them was kept:\n  {lines}")
    return results


def fetch_demo_data(dest: str | os.PathLike[str] | None = None, **options) -> Path:
    """Fetch the fixed CMU demo set (:data:`CMU_DEMO_TAKES`) and return the folder holding it
    (``<cache>/cmu``, one sub-folder per subject with its ASF and AMCs).
    Options as :func:`fetch_files`."""
    dest = Path(dest) if dest is not None else default_cache_dir()
    fetch_files(cmu_files(), dest, **options)
    return dest / "cmu"
