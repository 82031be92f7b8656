"""Progress reporting behind a library callback.

Library functions that take long accept ``progress: ProgressCallback | None``
and call it as ``progress(done, total, what)``.  The CLI passes
:func:`tqdm_progress`, which draws a bar on a terminal and nothing otherwise.
"""

from __future__ import annotations

import sys
from typing import Callable

ProgressCallback = Callable[[int, int, str], None]

__all__ = ["ProgressCallback", "tqdm_progress"]


def tqdm_progress(desc: str, quiet: bool = False) -> tuple[ProgressCallback | None, Callable[[], None]]:
    """A ``(callback, close)`` pair drawing a tqdm bar on stderr.

    The bar is off when ``quiet`` is true or stderr is not a terminal; the
    callback is then ``None``.
    """
    if quiet or not sys.stderr.isatty():
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(desc=desc, unit="file", file=sys.stderr, dynamic_ncols=True)

    def update(done: int, total: int, what: str) -> None:
        if bar.total != total:
            bar.total = total
        bar.n = done
        bar.set_postfix_str(what[-40:], refresh=False)
        bar.refresh()

    return update, bar.close
