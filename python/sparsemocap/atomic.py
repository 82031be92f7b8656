"""Atomic file and directory writing, with one permission rule.

Everything the package writes for the user (databases, BVH, GIFs, the
download cache) is written under a temporary name in the destination's own
folder and renamed into place, so a reader sees the old file or the new
one, never half of one.  Temporary names are ``.NAME.tmp-PID-XXXXXXXX``:
the process id lets :func:`sweep_temporaries` remove what a killed run left
behind (on the next run of the same command) without touching the
temporaries of a run still in progress.

Permissions follow the umask, as ``open()`` and ``mkdir`` would give:
``0o666 & ~umask`` for files and ``0o777 & ~umask`` for directories
(``tempfile.mkstemp``/``mkdtemp`` would give 0600/0700, which others on a
shared machine cannot read).
"""

from __future__ import annotations

import os
import re
import secrets
import shutil
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = [
    "umask",
    "file_mode",
    "dir_mode",
    "temporary_name",
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "make_temporary_dir",
    "sweep_temporaries",
]

#: A temporary of an earlier version (no process id in its name) is removed
#: only when it is older than this (seconds).
LEGACY_TEMP_AGE = 600.0


def umask() -> int:
    """The process umask, read without changing it where the system allows
    (``os.umask`` must set it to read it, which races with other threads)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def file_mode() -> int:
    """Mode of a new file: ``0o666`` less the umask."""
    return 0o666 & ~umask()


def dir_mode() -> int:
    """Mode of a new directory: ``0o777`` less the umask."""
    return 0o777 & ~umask()


def temporary_name(path: str | os.PathLike[str]) -> Path:
    """A fresh temporary name beside ``path``: ``.NAME.tmp-PID-RANDOM``."""
    path = Path(path)
    return path.with_name(f".{path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path to write ``path``'s new content to; on normal
    exit it is flushed to disk, given :func:`file_mode` and renamed onto
    ``path``; on an exception it is removed and ``path`` is untouched.

    The parent folder must exist (so that a mistyped output folder is an
    error, not a new directory tree)."""
    path = Path(path)
    tmp = temporary_name(path)
    try:
        yield tmp
        if tmp.exists():
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
            os.chmod(tmp, file_mode())
        else:  # the writer wrote nothing: an empty file, as open(path, "w") would leave
            tmp.touch(mode=file_mode())
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass
        raise


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | os.PathLike[str], text: str, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding=encoding, newline="") as fh:
            fh.write(text)


def make_temporary_dir(path: str | os.PathLike[str]) -> Path:
    """Create an empty directory under a temporary name beside ``path``
    (mode :func:`dir_mode`), to be renamed onto ``path`` when complete."""
    for _ in range(100):
        tmp = temporary_name(path)
        try:
            os.mkdir(tmp, dir_mode())
            os.chmod(tmp, dir_mode())  # mkdir's mode is also filtered by the umask; be exact
            return tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"{path}: could not create a temporary directory beside it")


_TEMP_RE = re.compile(r"\.(?:tmp|old)-(\d+)(?:-[0-9a-f]+)?$")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def sweep_temporaries(path: str | os.PathLike[str], also: tuple[str, ...] = ()) -> list[Path]:
    """Remove the temporaries of ``path`` left by killed runs: every
    ``.NAME.tmp-PID-…`` (or ``.NAME<also>PID``, e.g. ``.old-``) beside it
    whose process is gone (files and folders), and names without a process
    id (earlier versions) older than :data:`LEGACY_TEMP_AGE`.  Returns what was removed."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    removed: list[Path] = []
    try:
        candidates = list(parent.iterdir())
    except OSError:
        return removed
    now = time.time()
    prefixes = (f".{path.name}.tmp-", *(f".{path.name}{a}" for a in also))
    for p in candidates:
        if not p.name.startswith(prefixes):
            continue
        m = _TEMP_RE.search(p.name)
        pid = int(m.group(1)) if m and m.group(1) else None
        try:
            stale = (pid is not None and pid != os.getpid() and not _alive(pid)) or (
                pid is None and now - p.lstat().st_mtime > LEGACY_TEMP_AGE
            )
        except OSError:
            continue
        if not stale:
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            try:
                p.unlink()
            except OSError:
                continue
        removed.append(p)
    return removed
