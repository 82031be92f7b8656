"""Render ``results.jsonl`` (the harness's runs) as a markdown table.

    python bench/accuracy/table.py [results.jsonl]
    python bench/accuracy/table.py --jitter [--prefix LABEL_PREFIX] [results.jsonl]

One row per run label, LOPO and LOTO side by side (the last run of each
label, protocol and subset), with the oracle floor, the best-of-k hit and
the variant's own single-frame nearest neighbour next to the error.
``--jitter``: per run label the motion classes whose jitter is above 2x the
truth's (runs with the harness's per-class figures only), LOPO and LOTO.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def _cell(r: dict | None, key: str, fmt: str = "{:.2f}") -> str:
    if r is None or r.get(key) is None:
        return ""
    return fmt.format(r[key])


def _misses(r: dict | None) -> str:
    """The classes of a run above 2x the truth's jitter, "class jitter/limit"."""
    if r is None:
        return ""
    out = [
        f"{c} {v['jitter']:.0f}/{2 * v['jitter_truth']:.0f}"
        for c, v in r["per_class"].items()
        if v["jitter"] > 2 * v["jitter_truth"]
    ]
    return ", ".join(out) or "none"


def jitter_table(path: Path, prefix: str) -> None:
    """Per label and subset: error, jitter, lag and the classes above 2x the truth's jitter."""
    runs: dict[tuple[str, str], dict[str, dict]] = {}
    for line in path.read_text().splitlines():
        r = json.loads(line)
        label = r.get("label") or r.get("variant", "")
        if "per_class" in r and label.startswith(prefix):
            runs.setdefault((label, r["subset"]), {})[r["protocol"]] = r
    print(
        "| variant | subset | LOPO cm | LOTO cm | jitter LOPO / LOTO (2x truth) | lag ms | "
        "classes above 2x LOPO | classes above 2x LOTO |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for (label, subset), by in runs.items():
        p, t = by.get("lopo"), by.get("loto")
        any_r = p or t
        limit = 2 * any_r["jitter_truth"]
        print(
            f"| {label} | {subset} | {_cell(p, 'rms_cm')} | {_cell(t, 'rms_cm')} | "
            f"{_cell(p, 'jitter', '{:.0f}')} / {_cell(t, 'jitter', '{:.0f}')} ({limit:.0f}) | "
            f"{_cell(any_r, 'lag_ms', '{:.0f}')} | {_misses(p)} | {_misses(t)} |"
        )


def main(argv: list[str]) -> int:
    if "--jitter" in argv:
        argv = [a for a in argv if a != "--jitter"]
        prefix = ""
        if "--prefix" in argv:
            i = argv.index("--prefix")
            prefix = argv[i + 1]
            del argv[i : i + 2]
        jitter_table(Path(argv[0]) if argv else Path(__file__).with_name("results.jsonl"), prefix)
        return 0
    path = Path(argv[0]) if argv else Path(__file__).with_name("results.jsonl")
    runs: dict[tuple[str, str], dict[str, dict]] = {}
    order: list[tuple[str, str]] = []
    for line in path.read_text().splitlines():
        r = json.loads(line)
        key = (r.get("label") or r.get("variant", ""), r["subset"])
        if key not in runs:
            runs[key] = {}
            order.append(key)
        runs[key][r["protocol"]] = r
    print(
        "| variant | subset | LOPO cm | LOTO cm | jitter LOPO / LOTO (truth) | lag ms | "
        "oracle LOPO / LOTO | best-of-k LOPO / LOTO | NN LOPO / LOTO |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for key in order:
        p, t = runs[key].get("lopo"), runs[key].get("loto")
        any_r = p or t
        truth = _cell(any_r, "jitter_truth", "{:.0f}")
        print(
            f"| {key[0]} | {key[1]} | {_cell(p, 'rms_cm')} | {_cell(t, 'rms_cm')} | "
            f"{_cell(p, 'jitter', '{:.0f}')} / {_cell(t, 'jitter', '{:.0f}')} ({truth}) | "
            f"{_cell(any_r, 'lag_ms', '{:.0f}')} | {_cell(p, 'oracle_cm')} / {_cell(t, 'oracle_cm')} | "
            f"{_cell(p, 'best_of_k_cm')} / {_cell(t, 'best_of_k_cm')} | {_cell(p, 'nn_cm')} / {_cell(t, 'nn_cm')} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
