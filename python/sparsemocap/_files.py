"""Reading an input file without ever blocking on what the path names.

``Path.read_bytes`` on a FIFO without a writer waits forever, and on a
character device such as ``/dev/zero`` never ends.  The readers of the
package open their input with ``O_NONBLOCK`` and refuse anything that is not
a regular file, naming what it is.
"""

from __future__ import annotations

import os
import stat
from os import PathLike

from .errors import MocapFormatError

__all__ = ["file_kind", "read_regular_file"]

_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISLNK, "a symbolic link"),
)


def file_kind(mode: int) -> str:
    """``"a directory"``, ``"a FIFO (named pipe)"``, ... for an ``st_mode``."""
    if stat.S_ISREG(mode):
        return "a regular file"
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def read_regular_file(path: str | PathLike[str]) -> bytes:
    """The bytes of the regular file at ``path``.

    Raises:
        MocapFormatError: ``path`` is a directory, FIFO, socket or device.
        OSError: it cannot be opened or read (missing, permission).
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        try:
            mode = os.stat(path).st_mode
        except OSError:
            raise exc from None
        if stat.S_ISREG(mode):
            raise
        raise MocapFormatError(f"is {file_kind(mode)}, not a regular file", path) from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise MocapFormatError(f"is {file_kind(mode)}, not a regular file", path)
        with os.fdopen(fd, "rb", closefd=False) as fh:
            return fh.read()
    finally:
        os.close(fd)
