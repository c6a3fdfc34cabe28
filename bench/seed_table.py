"""Report: Table 1 and Table 2 as the mean (± sd) over several runs of each condition.

    python bench/seed_table.py runs/h2-mstnn-slow runs/h2s1-mstnn-slow runs/h2-cnn-slow ... [--out FILE.md]

One run's eval carries about ±7–10 points a cell (docs/experiments.md, tenth session), so the
paper's comparisons between conditions are read from seeds. Reads each run's `eval.json`
(`vmdnn eval`), groups the runs by the condition recorded there, and prints per condition the
runs' count, the success % per split (mean ± sample sd when there are two or more runs) and the
confusion % of failures, with the paper's figures beside them. Runs evaluated on other trial counts
than the first run of their condition are refused, so a mean never mixes a quick eval with a full one.
`--out` also writes the Markdown table (and `--json` the numbers).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from decimal import ROUND_HALF_UP, Decimal
from pathlib import Path

SPLITS = ("tr", "obj", "sub", "objxsub")
TITLES = {"tr": "TR", "obj": "OBJ", "sub": "SUB", "objxsub": "OBJ×SUB"}
ORDER = ("cnn-fast", "cnn-slow", "mstnn-fast", "mstnn-slow")


def _f(x: float) -> str:
    """One decimal, halves rounded up (89.25 -> 89.3), as the docs' tables write a mean."""
    return str(Decimal(repr(x)).quantize(Decimal("0.1"), rounding=ROUND_HALF_UP))


def _cell(values: list[float]) -> str:
    if not values:
        return "–"
    mean = statistics.fmean(values)
    return f"{_f(mean)} ± {_f(statistics.stdev(values))}" if len(values) > 1 else _f(mean)


def read_runs(runs: list[Path]) -> dict[str, list[dict]]:
    """condition -> the runs' eval.json contents (with "run" added), in the order given."""
    by_condition: dict[str, list[dict]] = {}
    for run in runs:
        path = run / "eval.json"
        try:
            ev = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            sys.exit(f"error: {path}: {e}")
        ev["run"] = str(run)
        group = by_condition.setdefault(ev["condition"], [])
        if group and ev.get("split_sizes") != group[0].get("split_sizes"):
            sys.exit(f"error: {run} was evaluated on {ev.get('split_sizes')} trials, "
                     f"{group[0]['run']} on {group[0].get('split_sizes')}")
        group.append(ev)
    return by_condition


def summarize(by_condition: dict[str, list[dict]]) -> dict[str, dict]:
    out = {}
    for condition in sorted(by_condition, key=lambda c: (ORDER.index(c) if c in ORDER else 9, c)):
        evs = by_condition[condition]
        row = {"runs": [e["run"] for e in evs], "success": {}, "confusion": {}, "paper": {}}
        paper = evs[0].get("paper", {})
        for s in SPLITS:
            got = [e["aggregated"][s] for e in evs if s in e["aggregated"]]
            row["success"][s] = [g["pc_success"] for g in got]
            row["confusion"][s] = [g["pc_confusion"] for g in got if g.get("n_failures")]
            row["paper"][s] = (paper.get("pc_success", {}).get(s), paper.get("pc_confusion", {}).get(s))
        out[condition] = row
    return out


def markdown(summary: dict[str, dict]) -> str:
    def paper(x):
        return "–" if x is None else f"{x:.1f}"

    lines = ["| condition | runs | " + " | ".join(TITLES[s] for s in SPLITS)
             + " | confusion TR | confusion OBJ×SUB |", "|---" * 8 + "|"]
    for c, row in summary.items():
        cells = [f"{_cell(row['success'][s])} ({paper(row['paper'][s][0])})" for s in SPLITS]
        conf = [f"{_cell(row['confusion'][s])} ({paper(row['paper'][s][1])})" for s in ("tr", "objxsub")]
        lines.append(f"| {c} | {len(row['runs'])} | " + " | ".join(cells + conf) + " |")
    lines.append("")
    lines.append("Success % per split and confusion % of failures: mean ± sd over the runs (paper's in brackets).")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--out", type=Path, help="write the Markdown table here")
    ap.add_argument("--json", type=Path, help="write the numbers here")
    a = ap.parse_args()
    summary = summarize(read_runs(a.runs))
    text = markdown(summary)
    print(text, end="")
    if a.out:
        a.out.write_text(text)
    if a.json:
        a.json.write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
