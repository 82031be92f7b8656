"""The ``sparsemocap`` command line.

Each subcommand lives in its own module of this package and exposes
``register(subparsers) -> None``, which adds its parser and sets
``func=handler`` (``handler(args) -> int``).  Modules are discovered here, so
adding a command never touches this file.

Every failure is one line on stderr, ``sparsemocap COMMAND: error: MESSAGE``,
and a non-zero exit status: errors of the package (:class:`SparsemocapError`),
of the operating system (:class:`OSError`: a missing file, a full disk) and
running out of memory; Ctrl-C exits with 130.  ``--traceback`` (or the
environment variable ``SPARSEMOCAP_TRACEBACK=1``) shows the traceback instead,
for debugging.  Any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import pkgutil
import sys
from collections.abc import Sequence

from .. import __version__
from ..errors import SparsemocapError

__all__ = ["main", "build_parser", "error_line"]

#: Environment variable that, set to a non-empty value other than 0, shows tracebacks.
TRACEBACK_ENV = "SPARSEMOCAP_TRACEBACK"


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every discovered subcommand."""
    parser = argparse.ArgumentParser(
        prog="sparsemocap",
        description="Full-body motion capture from sparse body-worn accelerometers: "
        "simulate sensors, build motion databases, reconstruct and evaluate.",
    )
    parser.add_argument("--version", action="version", version=f"sparsemocap {__version__}")
    parser.add_argument(
        "--traceback",
        action="store_true",
        help=f"show the Python traceback of an error instead of one line (also: {TRACEBACK_ENV}=1)",
    )
    sub = parser.add_subparsers(title="commands", dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def _oserror_text(exc: OSError) -> str:
    """``path: reason`` for an OSError (``[Errno 2] ...: 'x'`` is for programmers)."""
    reason = exc.strerror or (errno.errorcode.get(exc.errno, "") if exc.errno else "") or str(exc)
    if exc.filename is not None and exc.filename2 is not None:
        return f"{exc.filename} -> {exc.filename2}: {reason}"
    if exc.filename is not None:
        return f"{exc.filename}: {reason}"
    return str(exc) or type(exc).__name__


def error_line(exc: BaseException) -> str:
    """The one-line message ``main`` prints for an error (newlines folded)."""
    if isinstance(exc, SparsemocapError):
        text = str(exc) or type(exc).__name__
    elif isinstance(exc, OSError):
        text = _oserror_text(exc)
    elif isinstance(exc, MemoryError):
        text = "out of memory" + (f" ({exc})" if str(exc) else "")
    else:
        text = f"{type(exc).__name__}: {exc}"
    return " ".join(text.split())


def _want_traceback(args: argparse.Namespace) -> bool:
    env = os.environ.get(TRACEBACK_ENV, "")
    return bool(getattr(args, "traceback", False)) or (env not in ("", "0"))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``sparsemocap`` script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (SparsemocapError, OSError, MemoryError) as exc:
        if _want_traceback(args):
            raise
        print(f"sparsemocap {args.command}: error: {error_line(exc)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        if _want_traceback(args):
            raise
        print(f"sparsemocap {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
