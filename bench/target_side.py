"""Diagnostic: success by the side of the target box, from runs' eval.json (no rollouts).

    python bench/target_side.py runs/h2-mstnn-slow runs/h2-cnn-fast ... [--split tr] [--out FILE.md]

Every configuration puts two boxes side by side across the table; the right hand starts on the
robot's right (home), so the left box is the far one. For each run's `eval.json` (`vmdnn eval`)
this counts the split's trials by whether the target was the left or the right box, and prints
the success % of each, per run and pooled per condition, with the failures' reasons. The
twentieth session's finding (docs/evaluation.md, item 26): TR's misses fall on the left box in
every run, the hand drifting towards the right one (`bench/grasp_offset.py`).
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path


def side(spec: dict) -> str:
    """'left' when the target is the box further to the robot's left (larger y), else 'right'."""
    target, other = spec["objects"][spec["target"]], spec["objects"][1 - spec["target"]]
    return "left" if target["y"] > other["y"] else "right"


def tally(per_trial: list[dict], split: str) -> dict[str, dict]:
    """side -> {"trials", "success", "reasons"} over the split's trials."""
    out = {s: {"trials": 0, "success": 0, "reasons": collections.Counter()} for s in ("left", "right")}
    for t in per_trial:
        if t["spec"]["split"] != split:
            continue
        row = out[side(t["spec"])]
        row["trials"] += 1
        row["success"] += bool(t["success"])
        if not t["success"]:
            row["reasons"][t.get("reason", "?")] += 1
    return out


def _pct(row: dict) -> str:
    return f"{100.0 * row['success'] / row['trials']:.1f} ({row['success']}/{row['trials']})" if row["trials"] else "–"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--split", default="tr")
    ap.add_argument("--out", type=Path, default=None, help="also write the table as Markdown")
    a = ap.parse_args()
    lines = ["| run | condition | target left | target right | left box's failures |", "|---|---|---|---|---|"]
    pooled: dict[str, list[dict]] = {}  # condition -> its runs' trials
    for run in a.runs:
        path = run / "eval.json"
        if not path.exists():
            sys.exit(f"{path}: missing (run `vmdnn eval` first)")
        d = json.loads(path.read_text())
        rows = tally(d.get("per_trial", []), a.split)
        if not rows["left"]["trials"] + rows["right"]["trials"]:
            sys.exit(f"{path}: no {a.split} trials")
        cond = d.get("condition", "?")
        pooled.setdefault(cond, []).extend(d.get("per_trial", []))
        why = ", ".join(f"{k} {n}" for k, n in rows["left"]["reasons"].most_common())
        lines.append(f"| `{run.name}` | {cond} | {_pct(rows['left'])} | {_pct(rows['right'])} | {why} |")
    for cond, trials in pooled.items():
        rows = tally(trials, a.split)
        lines.append(f"| **pooled** | {cond} | {_pct(rows['left'])} | {_pct(rows['right'])} | |")
    text = "\n".join(lines)
    print(text)
    if a.out:
        a.out.write_text(text + "\n")
        print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
