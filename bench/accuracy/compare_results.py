"""Compare two runs of the paper's experiments row by row (issue 10's
"no experiment gets worse" and "jitter <= 2x the truth's in every table").

    python bench/accuracy/compare_results.py OLD_DIR NEW_DIR [--truth-jitter]

OLD_DIR / NEW_DIR hold ``lopo/results.json`` and ``loto/results.json`` (as
written by ``bench/run_paper_experiments.py``; the committed ones can be
extracted with ``git show REV:results/hdm05/lopo/results.json``).  Prints a
markdown table of every row's error (R, UR; cm) old -> new with the
difference, the rows that got worse, and each row's jitter (R) against
twice the truth's jitter over the same frames.  The truth's jitter per
motion class comes from the test takes themselves (``--truth-jitter``
computes it through the accuracy harness's prepared takes; otherwise only
the all-frames value, measured the same way, is used for every row).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def rows_of(res: dict) -> dict[tuple[str, str], dict[str, float]]:
    """(table, row) -> {"R", "UR", "NN", "jitter_R", "class"} of one protocol's results.json."""
    e = res["experiments"]
    out: dict[tuple[str, str], dict[str, float]] = {}

    def cell(r_with: dict, r_without: dict | None, nn: dict | None, cls: str = "all") -> dict:
        return {
            "R": r_with["mean_rms_cm"],
            "UR": r_without["mean_rms_cm"] if r_without else float("nan"),
            "NN": nn["mean_rms_cm"] if nn else float("nan"),
            "jitter_R": r_with.get("jitter_m_s3", float("nan")),
            "jitter_UR": r_without.get("jitter_m_s3", float("nan")) if r_without else float("nan"),
            "class": cls,
        }

    for n, row in e.get("sensors", {}).get("rows", {}).items():
        out[("1 sensors", n)] = cell(
            row["with_reconstruction"], row["without_reconstruction"], row.get("nearest_neighbour")
        )
    cl = e.get("classes", {})
    if cl:
        for name, g in cl["with_reconstruction"]["groups"].items():
            out[("2 classes", name)] = cell(
                g, cl["without_reconstruction"]["groups"][name], cl["nearest_neighbour"]["groups"][name], name
            )
        out[("2 classes", "all")] = cell(
            cl["with_reconstruction"], cl["without_reconstruction"], cl["nearest_neighbour"]
        )
    pf = e.get("per-frame", {})
    if pf:
        s = pf["series"]
        out[("4 per-frame", pf["take"])] = {
            "R": s["with_reconstruction"]["mean_rms_cm"],
            "UR": s["without_reconstruction"]["mean_rms_cm"],
            "NN": s["nearest_neighbour"]["mean_rms_cm"],
            "jitter_R": float("nan"),
            "jitter_UR": float("nan"),
            "class": "take",
        }
    for name, row in e.get("robustness", {}).get("rows", {}).items():
        out[("5 robustness", name)] = cell(
            row["with_reconstruction"], row["without_reconstruction"], row.get("nearest_neighbour")
        )
    return out


def truth_jitter(protocol: str) -> dict[str, float]:
    """The truth's jitter (m/s^3) per motion class and over all test takes."""
    sys.path.insert(0, str(HERE))
    import harness

    from sparsemocap.evaluation.metrics import evaluate_take, summarize

    metrics, cls = [], []
    for fold in harness.load_folds(protocol):
        for take in fold.takes:
            metrics.append(evaluate_take(take.truth, take.truth.rotations, name=take.name))
            cls.append(take.motion_class)
    out = {"all": summarize(metrics).jitter_truth}
    for c in sorted(set(cls)):
        out[c] = summarize([m for m, k in zip(metrics, cls) if k == c]).jitter_truth
    out["take"] = float("nan")
    return out


def _rs(r: dict) -> str:
    return f"{r['mean_rms_cm']:.2f} ({r['across_folds']['sd']:.2f})"


def tables(new_dir: str, truth: dict[str, dict[str, float]]) -> None:
    """The markdown tables of docs/results.md from NEW_DIR's two results.json,
    with the jitter (R, m/s^3) against the truth's next to every error."""
    res = {
        p: json.loads((Path(new_dir) / p / "results.json").read_text())["experiments"]
        for p in ("lopo", "loto")
    }
    tj = {p: truth.get(p, {}) for p in res}

    print("**4 sensors:**\n")
    print(
        "| protocol | R | UR | R − UR | nearest neighbour | mean pose | *oracle floor* | jitter R / UR (truth) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for p, e in res.items():
        row = e["sensors"]["rows"]["4"]
        w, u = row["with_reconstruction"], row["without_reconstruction"]
        print(
            f"| {p.upper()} | {_rs(w)} | {_rs(u)} | {w['mean_rms_cm'] - u['mean_rms_cm']:+.2f} | "
            f"{row['nearest_neighbour']['mean_rms_cm']:.2f} | {row['mean_pose']['mean_rms_cm']:.2f} | "
            f"*{row['oracle_floor']['mean_rms_cm']:.2f}* | {w['jitter_m_s3']:.0f} / {u['jitter_m_s3']:.0f} "
            f"({tj[p].get('all', float('nan')):.0f}) |"
        )
    print("\n**Experiment 1:**\n")
    print(
        "| sensors | placement | LOPO R | LOPO UR | LOPO NN | LOPO oracle | LOPO jitter R | "
        "LOTO R | LOTO UR | LOTO NN | LOTO oracle | LOTO jitter R |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n, row in res["lopo"]["sensors"]["rows"].items():
        cells = [n, ", ".join(row["sensors"])]
        for p in ("lopo", "loto"):
            r = res[p]["sensors"]["rows"][n]
            cells += [
                _rs(r["with_reconstruction"]),
                _rs(r["without_reconstruction"]),
                f"{r['nearest_neighbour']['mean_rms_cm']:.2f}",
                f"{r['oracle_floor']['mean_rms_cm']:.2f}",
                f"{r['with_reconstruction']['jitter_m_s3']:.0f}",
            ]
        print("| " + " | ".join(cells) + " |")
    print("\n**Experiment 2:**\n")
    print(
        "| class | frames | LOPO R | LOPO UR | LOPO NN | LOPO oracle | LOTO R | LOTO UR | LOTO NN | LOTO oracle | "
        "jitter R LOPO / LOTO (truth) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    classes = list(res["lopo"]["classes"]["with_reconstruction"]["groups"]) + ["all"]
    for c in classes:
        cells = [c if c != "all" else "**all**"]
        jit = []
        for p in ("lopo", "loto"):
            cl = res[p]["classes"]
            g = {
                m: (cl[m] if c == "all" else cl[m]["groups"][c])
                for m in (
                    "with_reconstruction",
                    "without_reconstruction",
                    "nearest_neighbour",
                    "oracle_floor",
                )
            }
            if p == "lopo":
                cells.append(str(g["with_reconstruction"]["frames"]))
            cells += [f"{g[m]['mean_rms_cm']:.2f}" for m in g]
            jit.append(f"{g['with_reconstruction']['jitter_m_s3']:.0f}")
        cells.append(" / ".join(jit) + f" ({tj['lopo'].get(c, float('nan')):.0f})")
        print("| " + " | ".join(cells) + " |")
    print("\n**Experiment 3:**\n")
    print(
        "| class | total frames | reconstructed frames (LOPO) | ratio % | reconstructed paths | path edges | "
        "reconstructed frames (LOTO) | ratio % | reconstructed paths | path edges |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for c in classes:
        cells = [c if c != "all" else "**all**"]
        for p in ("lopo", "loto"):
            st = res[p]["stats"]
            s = st["total"] if c == "all" else st["per_class"][c]
            if p == "lopo":
                cells.append(str(s["frames"]))
            cells += [
                str(s["reconstructed_frames"]),
                f"{100 * s['ratio']:.1f}",
                str(s["reconstructed_paths"]),
                str(s["reconstructed_path_edges"]),
            ]
        print("| " + " | ".join(cells) + " |")
    for p, e in res.items():
        pf = e["per-frame"]
        ser = pf["series"]
        print(
            f"\nExperiment 4 ({p.upper()}), {pf['take']} ({pf['frames']} frames): "
            + ", ".join(f"{k} {v['mean_rms_cm']:.2f}" for k, v in ser.items())
            + f"; reconstructed frames {pf['reconstruction']['reconstructed_frames']}"
        )
        rob = e["robustness"]["rows"]
        print(
            f"Experiment 5 ({p.upper()}), R / UR / NN (jitter R): "
            + "; ".join(
                f"{k} {v['with_reconstruction']['mean_rms_cm']:.2f} / {v['without_reconstruction']['mean_rms_cm']:.2f}"
                f" / {v['nearest_neighbour']['mean_rms_cm']:.2f} ({v['with_reconstruction']['jitter_m_s3']:.0f})"
                for k, v in rob.items()
            )
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old")
    ap.add_argument("new")
    ap.add_argument("--protocols", default="lopo,loto")
    ap.add_argument("--truth-jitter", action="store_true")
    ap.add_argument("--tables", action="store_true", help="also print docs/results.md's tables of NEW")
    ap.add_argument("--tolerance", type=float, default=0.005, help="cm; a smaller increase is not 'worse'")
    args = ap.parse_args(argv)
    truth = {}
    for protocol in args.protocols.split(","):
        old = rows_of(json.loads((Path(args.old) / protocol / "results.json").read_text()))
        new = rows_of(json.loads((Path(args.new) / protocol / "results.json").read_text()))
        tj = truth_jitter(protocol) if args.truth_jitter else {}
        truth[protocol] = tj
        print(f"\n### {protocol.upper()}\n")
        print(
            "| table | row | R old | R new | Δ R | UR old | UR new | Δ UR | jitter R old → new | 2× truth | worse |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        worse = []
        for key in sorted(new):
            n = new[key]
            o = old.get(key)
            if o is None:
                continue
            dr, du = n["R"] - o["R"], n["UR"] - o["UR"]
            lim = 2 * tj.get(n["class"], tj.get("all", float("nan"))) if tj else float("nan")
            flags = []
            if dr > args.tolerance:
                flags.append("R")
            if du > args.tolerance:
                flags.append("UR")
            if n["jitter_R"] == n["jitter_R"] and lim == lim and n["jitter_R"] > lim:
                flags.append("jitter")
            if flags:
                worse.append((key, flags))
            print(
                f"| {key[0]} | {key[1]} | {o['R']:.2f} | {n['R']:.2f} | {dr:+.2f} | {o['UR']:.2f} | "
                f"{n['UR']:.2f} | {du:+.2f} | {o['jitter_R']:.0f} → {n['jitter_R']:.0f} | {lim:.0f} | "
                f"{', '.join(flags)} |"
            )
        print(f"\n{protocol.upper()}: {len(worse)} rows worse or over the jitter limit:")
        for key, flags in worse:
            print(f"  {key[0]} / {key[1]}: {', '.join(flags)}")
    if args.tables:
        tables(args.new, truth)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
