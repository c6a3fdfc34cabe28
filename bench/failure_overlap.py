"""Diagnostic: are the trials several runs lose the same ones, and who sends the hand to the other box?

    python bench/failure_overlap.py runs/a-mstnn-slow runs/b-mstnn-slow ... [--hard K] [--json FILE]

Every run must have been evaluated on the same specs (`vmdnn eval` with the same `--seed` and trial
counts; refused otherwise). For each split this counts how many trials are lost by 0, 1, ... N of
the N runs, beside what N independent draws would give if each run lost any trial with its own
failure rate (a Poisson binomial): a split whose lost trials pile up beyond that has configurations
the recipe cannot do, one that matches it has borderline trials that a network's small differences
tip either way. It lists the trials lost by `--hard` runs or more (default: more than half), and
splits every split's failures and wrong-box failures (the judge's confusion) by gesture family:
"kind" ("tall", "long": find the box of that kind) and "side" ("left", "right").
No rollouts, a second or two (docs/experiments.md, fiftieth session).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from vmdnn_cli.spec import OBJECT_KINDS

SPLITS = ("tr", "obj", "sub", "objxsub")


def family(gesture: str) -> str:
    """The kind gestures name an OBJECT_KINDS box; "left" and "right" are the side gestures."""
    return "kind" if gesture in OBJECT_KINDS else "side"


def independent(rates: list[float]) -> list[float]:
    """P(a trial is lost by exactly k of the runs), k = 0..N, each run losing with its own rate."""
    dist = [1.0]
    for p in rates:
        dist = [(dist[k] if k < len(dist) else 0.0) * (1 - p) + (dist[k - 1] * p if k else 0.0) for k in range(len(dist) + 1)]
    return dist


def overlap(runs: list[list[dict]], hard: int | None = None) -> dict[str, dict]:
    """The counts of each split present in every run; raises ValueError where the runs' specs differ."""
    n = len(runs)
    hard = n // 2 + 1 if hard is None else hard
    out: dict[str, dict] = {}
    for split in SPLITS:
        trials = [sorted((t for t in run if t["split"] == split), key=lambda t: t["index"]) for run in runs]
        if not all(trials):
            continue
        first = trials[0]
        for other in trials[1:]:
            if [t["spec"] for t in other] != [t["spec"] for t in first]:
                raise ValueError(f"{split}: the runs were evaluated on different trials (same --seed and --trials?)")
        lost = [sum(not run[i]["success"] for run in trials) for i in range(len(first))]
        rates = [sum(not t["success"] for t in run) / len(run) for run in trials]
        expected = [len(first) * p for p in independent(rates)]
        by_family: dict[str, dict[str, int]] = {}
        for run in trials:
            for t in run:
                f = by_family.setdefault(family(t["spec"]["gesture"]), {"trials": 0, "lost": 0, "wrong_box": 0})
                f["trials"] += 1
                f["lost"] += not t["success"]
                f["wrong_box"] += (not t["success"]) and bool(t["confusion"])
        out[split] = {
            "trials": len(first),
            "lost_by": [lost.count(k) for k in range(n + 1)],
            "independent": [round(e, 2) for e in expected],
            "hard": [
                {"index": first[i]["index"], "gesture": first[i]["spec"]["gesture"], "lost_by": lost[i],
                 "wrong_box": sum(bool(run[i]["confusion"]) and not run[i]["success"] for run in trials)}
                for i in range(len(first)) if lost[i] >= hard
            ],
            "by_family": by_family,
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders holding eval.json (two or more)")
    ap.add_argument("--hard", type=int, default=None, help="list trials lost by this many runs or more (default: more than half)")
    ap.add_argument("--json", type=Path, help="write the counts here")
    args = ap.parse_args()
    if len(args.runs) < 2:
        sys.exit("error: give two or more runs")
    if args.hard is not None and not 1 <= args.hard <= len(args.runs):
        sys.exit(f"error: --hard must be in 1..{len(args.runs)}, got {args.hard}")
    runs = []
    for run in args.runs:
        path = run / "eval.json"
        try:
            runs.append(json.loads(path.read_text())["per_trial"])
        except (OSError, ValueError, KeyError) as e:
            sys.exit(f"error: {path}: {e}")
    try:
        result = overlap(runs, args.hard)
    except (ValueError, KeyError) as e:
        sys.exit(f"error: {e}")
    n = len(runs)
    print(f"{n} runs; trials lost by k of them (independent draws at each run's rate in brackets)")
    print("| split | " + " | ".join(f"k = {k}" for k in range(n + 1)) + " | kind gestures: lost / wrong box | side gestures: lost / wrong box |")
    print("|---|" + "---|" * (n + 3))
    for split, c in result.items():
        fam = {f: f"{v['lost']} / {v['wrong_box']} of {v['trials']}" for f, v in c["by_family"].items()}
        cells = " | ".join(f"{a} ({e:.1f})" for a, e in zip(c["lost_by"], c["independent"]))
        print(f"| {split} | {cells} | {fam.get('kind', '–')} | {fam.get('side', '–')} |")
    for split, c in result.items():
        if c["hard"]:
            print(f"{split}, lost by {args.hard or n // 2 + 1}+ runs: "
                  + ", ".join(f"{h['index']} ({h['gesture']}, {h['lost_by']} lost, {h['wrong_box']} at the other box)" for h in c["hard"]))
    if args.json:
        args.json.write_text(json.dumps({"runs": [str(r) for r in args.runs], "splits": result}, indent=1))


if __name__ == "__main__":
    main()
