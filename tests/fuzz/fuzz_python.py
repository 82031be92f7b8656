"""atheris driver of the Python reader targets (``targets.py``).

Usage::

    python tests/fuzz/fuzz_python.py TARGET [libFuzzer options] [CORPUS_DIR ...]

TARGET is one of ``asf``, ``amc``, ``bvh``, ``recording`` or a sensor
decoder (``witmotion``, ``xsens``, ``bno08x``, ``arduino``, ``dualshock4``); the remaining
arguments go to libFuzzer (``-runs=20000``, ``-max_total_time=60``,
``-timeout=10``, a corpus folder written by ``make_seeds.py``).  Only the
package's modules are instrumented for coverage (numpy and scipy are not:
they would slow every run for nothing the readers decide).  A crash, an
exception other than the documented ones, or a run over ``-timeout``
seconds stops the fuzzer with a non-zero status and writes the input
(``crash-*`` / ``timeout-*``) for a regression test.
"""

from __future__ import annotations

import sys
import types

import atheris
from targets import TARGETS

import sparsemocap.asf_amc
import sparsemocap.bvh
import sparsemocap.recording
import sparsemocap.sensors.arduino
import sparsemocap.sensors.bno08x
import sparsemocap.sensors.dualshock4
import sparsemocap.sensors.witmotion
import sparsemocap.sensors.xsens  # noqa: F401


def _instrument_package() -> int:
    """Add coverage instrumentation to every function of the loaded sparsemocap modules.

    ``atheris.instrument_imports`` misses them: the editable install loads
    the package through its own import hook.  Returns the number instrumented.
    """
    done: set[int] = set()

    def one(fn: object) -> None:
        if isinstance(fn, (staticmethod, classmethod)):
            fn = fn.__func__
        if isinstance(fn, property):
            for part in (fn.fget, fn.fset):
                one(part)
            return
        if isinstance(fn, types.FunctionType) and id(fn) not in done:
            if (fn.__module__ or "").startswith("sparsemocap"):
                atheris.instrument_func(fn)
                done.add(id(fn))

    for name, module in list(sys.modules.items()):
        if module is None or not name.startswith("sparsemocap"):
            continue
        for obj in list(vars(module).values()):
            if isinstance(obj, type) and obj.__module__ == name:
                for member in list(vars(obj).values()):
                    one(member)
            else:
                one(obj)
    return len(done)


def main() -> None:
    if len(sys.argv) < 2 or sys.argv[1] not in TARGETS:
        sys.exit(f"usage: {sys.argv[0]} {{{','.join(TARGETS)}}} [libFuzzer options] [corpus ...]")
    target = TARGETS[sys.argv[1]]
    target(b"")  # import what the target reads with, then instrument it
    print(f"instrumented {_instrument_package()} functions of sparsemocap", file=sys.stderr)
    atheris.Setup([sys.argv[0], *sys.argv[2:]], target)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
