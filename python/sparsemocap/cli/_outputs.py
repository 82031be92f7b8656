"""Checks of a command's output paths, made before the command does its work.

A reconstruction or a render can take minutes; finding only then that
``--out`` names a missing folder, a directory or an unwritable place loses
the work.  :func:`check_output_file` and :func:`check_output_dir` refuse such
a path up front with one line naming it; a write that still fails at the end
(disk full) is reported in one line by :func:`sparsemocap.cli.main`.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from ..errors import SparsemocapError

__all__ = ["check_input_file", "check_output_file", "check_output_dir", "describe_path"]


def describe_path(path: Path) -> str:
    """What is at ``path``: ``"a directory"``, ``"a FIFO (named pipe)"``, ... (no symlink followed)."""
    import stat

    try:
        mode = path.lstat().st_mode
    except OSError:
        return "nothing"
    for test, name in (
        (stat.S_ISREG, "a regular file"),
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISLNK, "a symbolic link"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
    ):
        if test(mode):
            return name
    return "not a regular file"  # pragma: no cover - no other kinds on POSIX


def _probe_directory(folder: Path, option: str, target: Path) -> None:
    """Create and remove a file in ``folder``: the only test that also holds for
    root, read-only mounts and ACLs."""
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".sparsemocap-probe-")
    except OSError as exc:
        raise SparsemocapError(f"{option} {target}: cannot write into {folder}: {exc.strerror}") from None
    os.close(fd)
    os.unlink(probe)


def _check_parent(path: Path, option: str) -> Path:
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise SparsemocapError(f"{option} {path}: the folder {parent} does not exist")
    if not parent.is_dir():
        raise SparsemocapError(f"{option} {path}: {parent} is {describe_path(parent)}, not a folder")
    return parent


def check_output_file(path: str | os.PathLike[str], option: str = "--out") -> Path:
    """``path`` as a :class:`Path` if a file can be written there.

    Refused: an existing directory or other non-regular object, a missing or
    non-directory parent, a parent that cannot be written, an existing file
    that cannot be overwritten.  Nothing is left behind.

    Args:
        path: the output file.
        option: the command-line option it came from, for the message.

    Raises:
        SparsemocapError: one line naming the option and the path.
    """
    out = Path(path)
    if out.exists() or out.is_symlink():
        kind = describe_path(out)
        if kind != "a regular file" and not (out.is_symlink() and out.is_file()):
            raise SparsemocapError(f"{option} {out}: is {kind}, not a file that can be written")
        if not os.access(out, os.W_OK):
            raise SparsemocapError(f"{option} {out}: the file cannot be overwritten (permission denied)")
    parent = _check_parent(out, option)
    _probe_directory(parent, option, out)
    return out


def check_output_dir(path: str | os.PathLike[str], option: str = "--out") -> Path:
    """``path`` as a :class:`Path` if it is, or can be made, a writable folder.

    Raises:
        SparsemocapError: one line naming the option and the path.
    """
    out = Path(path)
    if out.exists():
        if not out.is_dir():
            raise SparsemocapError(f"{option} {out}: is {describe_path(out)}, not a folder")
        _probe_directory(out, option, out)
        return out
    # The nearest existing ancestor must be a writable folder (the command
    # creates the rest).
    ancestor = out.parent if str(out.parent) else Path(".")
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise SparsemocapError(f"{option} {out}: {ancestor} is {describe_path(ancestor)}, not a folder")
    _probe_directory(ancestor, option, out)
    return out


def check_input_file(path: str | os.PathLike[str], option: str = "--input") -> Path:
    """``path`` as a :class:`Path` if it is a regular file (or a link to one).

    A FIFO would block the reader, a directory or device make no sense.

    Raises:
        SparsemocapError: one line naming the option, the path and what is there.
    """
    p = Path(path)
    if p.is_file():
        return p
    kind = describe_path(p)
    what = "does not exist" if kind == "nothing" else f"is {kind}, not a file"
    raise SparsemocapError(f"{option} {p}: {what}")
