"""Diagnostic: when the network goes for the wrong box, what did it read the gesture as?

    python bench/misread.py runs/h2-mstnn-slow runs/h2s1-mstnn-slow ... [--split sub] [--json FILE]

In every two-object layout one box is on the left and one on the right, one tall and one long
(DESIGN.md). A confusion (`vmdnn eval`'s judge: the hand went for the non-target box) on a side
gesture (`left` / `right`) went to a box of the other side, which could mean the other side or that
box's type; so this counts it by the wrong box's type: split about evenly, the network read the
other side; mostly one type, it read that type. On a type gesture (`tall` / `long`) the wrong box is
of the other type, so it is counted by the wrong box's side. Reads each run's `eval.json` and prints,
per gesture of `--split` (default sub), the successes, the failures that were not confusions
("miss") and the confusions by where they went ("->tall", "->right", ...), per run and pooled.
No rollouts, a second or two.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path

from vmdnn_cli.analysis import target_side
from vmdnn_cli.spec import GESTURES, TrialSpec


def wrong_box(spec: TrialSpec) -> str:
    """"->tall" / "->long" (side gestures) or "->left" / "->right" (type gestures): where a confusion went."""
    if spec.gesture in ("left", "right"):
        return "->" + spec.objects[1 - spec.target].kind
    return "->" + ("right" if target_side(spec) == "left" else "left")  # the other box's side


def tally(per_trial: list[dict], split: str) -> dict[str, collections.Counter]:
    out = {g: collections.Counter() for g in GESTURES}
    for t in per_trial:
        if t["split"] != split or t["spec"].get("gesture") not in out:
            continue
        key = "ok" if t["success"] else (wrong_box(TrialSpec.from_dict(t["spec"])) if t["confusion"] else "miss")
        out[t["spec"]["gesture"]][key] += 1
    return out


def _row(c: collections.Counter) -> str:
    n = sum(c.values())
    if not n:
        return "–"
    rest = " ".join(f"{k} {v}" for k, v in sorted(c.items()) if k not in ("ok", "miss"))
    return f"ok {c['ok']}/{n}, miss {c['miss']}" + (f", {rest}" if rest else "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders holding eval.json")
    ap.add_argument("--split", default="sub", choices=("tr", "obj", "sub", "objxsub"))
    ap.add_argument("--json", type=Path, help="write the counts here")
    args = ap.parse_args()
    pooled = {g: collections.Counter() for g in GESTURES}
    result = {}
    for run in args.runs:
        path = run / "eval.json"
        try:
            per_trial = json.loads(path.read_text())["per_trial"]
        except (OSError, ValueError, KeyError) as e:
            sys.exit(f"error: {path}: {e}")
        counts = tally(per_trial, args.split)
        result[str(run)] = {g: dict(c) for g, c in counts.items()}
        print(run)
        for g in GESTURES:
            pooled[g].update(counts[g])
            print(f"  {g:5s}  {_row(counts[g])}")
    print(f"pooled over {len(args.runs)} run(s), split {args.split}")
    for g in GESTURES:
        print(f"  {g:5s}  {_row(pooled[g])}")
    if args.json:
        result["pooled"] = {g: dict(c) for g, c in pooled.items()}
        args.json.write_text(json.dumps({"split": args.split, "runs": result}, indent=1))


if __name__ == "__main__":
    main()
