"""SHA-256 throughput: the C++ SHA-256 that checks database files against hashlib.

    python bench/bench_sha256.py DB_DIR [--repeat 3]

Hashes every array file of the database (in the page cache after the first
pass), round robin in one process: ``_core.sha256_hex`` (the CPU's SHA
extensions when present), ``_core.sha256_hex(portable=True)`` (the portable
C++ code, what every CPU without them runs) and ``hashlib.sha256``; every
digest is compared with the manifest's. Also times ``_core.Database(dir,
verify=True)`` against ``verify=False`` (the difference is the checksums).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import mmap
import statistics
import time
from pathlib import Path

import numpy as np

from sparsemocap import _core


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("db")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    root = Path(args.db)
    manifest = json.loads((root / "manifest.json").read_text())
    files = [(root / e["file"], e["sha256"]) for e in manifest["arrays"].values()]
    maps = []
    for path, _ in files:
        with open(path, "rb") as f:
            maps.append(np.frombuffer(mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ), np.uint8))
    total = sum(m.nbytes for m in maps)
    hashers = {
        "C++ `_core.sha256_hex`"
        + (" (SHA extensions)" if _core.SHA256_HARDWARE else " (portable)"): lambda b: _core.sha256_hex(b),
        "C++ `_core.sha256_hex(portable=True)`": lambda b: _core.sha256_hex(b, portable=True),
        "`hashlib.sha256`": lambda b: hashlib.sha256(b).hexdigest(),
    }
    times: dict[str, list[float]] = {k: [] for k in hashers}
    for m in maps:
        np.add.reduce(m[::4096])  # touch every page once (page cache -> mapping)
    for _ in range(args.repeat):
        for label, fn in hashers.items():
            t0 = time.perf_counter()
            digests = [fn(m) for m in maps]
            times[label].append(time.perf_counter() - t0)
            bad = [str(p) for (p, want), got in zip(files, digests, strict=True) if got != want]
            if bad:
                raise SystemExit(f"{label}: digest differs from the manifest for {bad}")
    open_t = {True: [], False: []}
    for _ in range(args.repeat):
        for verify in (False, True):
            t0 = time.perf_counter()
            _core.Database(args.db, verify)
            open_t[verify].append(time.perf_counter() - t0)
    print(
        f"{len(files)} files, {total / 1e6:.0f} MB; median of {args.repeat}; all digests equal the manifest's"
    )
    print("| SHA-256 | s | MB/s |")
    print("|---|---|---|")
    for label, t in times.items():
        s = statistics.median(t)
        print(f"| {label} | {s:.3f} | {total / 1e6 / s:.0f} |")
    checks = statistics.median(open_t[True]) - statistics.median(open_t[False])
    print(
        f"| `_core.Database(dir, verify=True)` − `verify=False` | {checks:.3f} | {total / 1e6 / checks:.0f} |"
    )


if __name__ == "__main__":
    main()
