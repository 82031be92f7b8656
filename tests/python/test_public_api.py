"""The public API at the top level of the package, and the error when the
compiled module is missing."""

from __future__ import annotations

import subprocess
import sys

import sparsemocap


def test_top_level_names() -> None:
    from sparsemocap import MotionDatabase, Reconstructor, build_database, load_motion, write_bvh
    from sparsemocap.bvh import write_bvh as bvh_write
    from sparsemocap.database import MotionDatabase as Db
    from sparsemocap.database import build_database as build
    from sparsemocap.mocap_files import load_motion as load
    from sparsemocap.reconstruction import Reconstructor as Rec

    assert (Reconstructor, MotionDatabase, build_database, load_motion, write_bvh) == (
        Rec,
        Db,
        build,
        load,
        bvh_write,
    )
    for name in sparsemocap.__all__:
        assert getattr(sparsemocap, name) is not None, name
    assert "Reconstructor" in dir(sparsemocap)


def test_missing_core_gives_a_clear_import_error() -> None:
    code = (
        "import sys; sys.modules['sparsemocap._core'] = None\n"
        "try:\n    import sparsemocap\n"
        "except ImportError as e:\n    print(e)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert "the compiled module sparsemocap._core cannot be imported" in done.stdout
    assert "pip install" in done.stdout
