"""The Python fuzz targets of ``tests/fuzz`` run without atheris: on the seeds, on
deterministic damage of the seeds, and on every regression input the fuzzers
found (``tests/fuzz/regressions/<target>/``).

A target raises only the reader's documented exceptions; anything else
fails here, so a finding stays fixed.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

FUZZ_DIR = Path(__file__).resolve().parents[1] / "fuzz"
sys.path.insert(0, str(FUZZ_DIR))

from make_seeds import write_seeds  # noqa: E402
from targets import OPEN_FINDINGS, TARGETS  # noqa: E402


@pytest.fixture(scope="module")
def seeds(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("seeds")
    counts = write_seeds(out)
    assert all(n >= 1 for n in counts.values()), counts
    return out


def _damaged(data: bytes, seed: int) -> list[bytes]:
    """Truncations, byte flips, deleted and repeated lines of ``data``."""
    rng = np.random.default_rng(seed)
    out = [data[:k] for k in sorted(set(rng.integers(0, len(data) + 1, 12).tolist()))]
    for _ in range(12):
        b = bytearray(data)
        for pos in rng.integers(0, max(len(b), 1), 3):
            if b:
                b[pos] = int(rng.integers(0, 256))
        out.append(bytes(b))
    lines = data.split(b"\n")
    for _ in range(8):
        k = int(rng.integers(0, len(lines)))
        out.append(b"\n".join(lines[:k] + lines[k + 1 :]))
        out.append(b"\n".join(lines[: k + 1] + lines[k:]))
    return out


@pytest.mark.parametrize("target", sorted(TARGETS))
def test_target_accepts_its_seeds_and_their_damage(seeds: Path, target: str) -> None:
    run = TARGETS[target]
    files = sorted((seeds / target).iterdir())
    assert files
    for k, path in enumerate(files):
        data = path.read_bytes()
        run(data)
        for bad in _damaged(data, seed=k):
            run(bad)


def _regressions() -> list[Path]:
    root = FUZZ_DIR / "regressions"
    return sorted(p for p in root.glob("*/*") if p.is_file() and p.parent.name in TARGETS)


@pytest.mark.parametrize("path", _regressions(), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_regression_inputs_are_refused_cleanly(path: Path) -> None:
    """Strict: only the documented exceptions; an open finding is an expected failure."""
    target = path.parent.name
    try:
        TARGETS[target](path.read_bytes(), strict=True)
    except OPEN_FINDINGS.get(target, ()) as exc:
        pytest.xfail(f"open finding, fixed elsewhere (targets.OPEN_FINDINGS): {type(exc).__name__}: {exc}")


def test_seeds_are_real_inputs(seeds: Path, tmp_path: Path) -> None:
    """The seeds parse: the fuzzers start from valid files, not from noise."""
    from sparsemocap.bvh import read_bvh
    from sparsemocap.recording import read_recording

    for path in (seeds / "bvh").iterdir():
        assert read_bvh(path).n_frames >= 2
    csv = seeds / "recording" / "seed.csv"
    plain = tmp_path / "plain.csv"
    plain.write_bytes(csv.read_bytes()[1:])
    assert read_recording(plain).n_frames >= 2
