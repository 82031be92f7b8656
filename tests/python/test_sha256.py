"""The C++ SHA-256 that checks database files equals hashlib's, on both code paths."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from sparsemocap import _core


@pytest.mark.parametrize("portable", [False, True])
def test_equals_hashlib(portable: bool) -> None:
    rng = np.random.default_rng(0)
    for n in (0, 1, 55, 56, 63, 64, 65, 127, 128, 1000, 4096 + 3, 1 << 20):
        data = rng.integers(0, 256, n, dtype=np.uint8)
        assert _core.sha256_hex(data, portable=portable) == hashlib.sha256(data.tobytes()).hexdigest(), n
    assert _core.sha256_hex(b"abc", portable=portable) == (
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    )


def test_refuses_non_contiguous() -> None:
    with pytest.raises(ValueError, match="C-contiguous"):
        _core.sha256_hex(np.zeros(16, np.uint8)[::2])
