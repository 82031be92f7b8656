"""Exception hierarchy of sparsemocap.

Every error the package raises on bad input derives from
:class:`SparsemocapError`, so callers can catch one type.  Parse errors carry
the file and line they refer to.
"""

from __future__ import annotations

from os import PathLike

__all__ = [
    "SparsemocapError",
    "MocapFormatError",
    "DatabaseError",
    "SensorError",
    "ReconstructionError",
]


class SparsemocapError(Exception):
    """Base class of every error raised by sparsemocap."""


class MocapFormatError(SparsemocapError, ValueError):
    """A mocap file (ASF, AMC, BVH) or sensor recording is malformed.

    The message always starts with ``file:line:`` when a line is known, or
    ``file:`` otherwise, so that editors and terminals can jump to it.
    """

    def __init__(
        self, message: str, path: str | PathLike[str] | None = None, line: int | None = None
    ) -> None:
        self.path = None if path is None else str(path)
        self.line = line
        self.reason = message
        where = ""
        if self.path is not None:
            where = self.path + (f":{line}" if line is not None else "") + ": "
        elif line is not None:
            where = f"line {line}: "
        super().__init__(where + message)


class DatabaseError(SparsemocapError):
    """A motion database is missing, damaged or does not fit the request."""


class SensorError(SparsemocapError):
    """A sensor site, sensor stream or sensor device is invalid or failed."""


class ReconstructionError(SparsemocapError):
    """Reconstruction cannot proceed with the given inputs."""
