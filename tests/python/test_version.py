"""One version source: the C++ header feeds the metadata, the package and _core."""

from __future__ import annotations

import importlib.metadata
import re
import subprocess
import sys
from pathlib import Path

import sparsemocap
from sparsemocap import _core

HEADER = Path(__file__).resolve().parents[2] / "cpp" / "include" / "sparsemocap" / "version.hpp"


def test_versions_agree() -> None:
    match = re.search(r'#define SPARSEMOCAP_VERSION "([^"]+)"', HEADER.read_text())
    assert match, "version macro not found in version.hpp"
    version = match.group(1)
    assert importlib.metadata.version("sparsemocap") == version
    assert sparsemocap.__version__ == version
    assert _core.__version__ == version


def test_cli_version() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "sparsemocap", "--version"], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == f"sparsemocap {sparsemocap.__version__}"
