"""Diagnostic: SUB against TR on the same layouts — does the novel subject cost the reading or the reach?

    python bench/paired_misses.py runs/sw-s0-mstnn-slow runs/sw-s1-mstnn-slow ... [--json FILE]

SUB is TR's 200 configurations with the novel subject on the screen (DESIGN.md, splits), so trial i
of one split and trial i of the other differ only in who performed the gesture. From each run's
`eval.json` (`per_trial`) this counts, per run: TR's and SUB's failures split into misses (at the
right box: knocked over, pushed away, not in the hand, ...) and confusions (at the other box,
`vmdnn eval`'s judge), the SUB misses on layouts where TR succeeded (what n1's screen costs the
reach), the TR misses where SUB succeeded (the spread of a closed loop), and how often each split
knocked the target over. No rollouts, a second or two.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

KNOCKED = "knocked the target over"


def _miss(trial: dict) -> bool:
    """A failure at the right box (not a confusion)."""
    return not trial["success"] and not trial["confusion"]


def paired(per_trial: list[dict]) -> dict[str, int]:
    """The counts of one run; raises KeyError where eval.json lacks TR's or SUB's trial of an index."""
    by = {(t["split"], t["index"]): t for t in per_trial if t["split"] in ("tr", "sub")}
    indices = sorted(i for s, i in by if s == "tr")
    if not indices or any(("sub", i) not in by for i in indices):
        raise KeyError("needs TR and SUB over the same configurations (run `vmdnn eval` with both splits)")
    out = dict.fromkeys(("trials", "tr_miss", "tr_confusion", "sub_miss", "sub_confusion", "sub_miss_where_tr_ok",
                         "tr_miss_where_sub_ok", "tr_knocked", "sub_knocked"), 0)
    out["trials"] = len(indices)
    for i in indices:
        tr, sub = by[("tr", i)], by[("sub", i)]
        for name, t in (("tr", tr), ("sub", sub)):
            if not t["success"]:
                out[f"{name}_{'confusion' if t['confusion'] else 'miss'}"] += 1
            out[f"{name}_knocked"] += t["reason"] == KNOCKED
        out["sub_miss_where_tr_ok"] += _miss(sub) and tr["success"]
        out["tr_miss_where_sub_ok"] += _miss(tr) and sub["success"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders holding eval.json")
    ap.add_argument("--json", type=Path, help="write the counts here")
    args = ap.parse_args()
    result = {}
    for run in args.runs:
        path = run / "eval.json"
        try:
            result[str(run)] = paired(json.loads(path.read_text())["per_trial"])
        except (OSError, ValueError, KeyError) as e:
            sys.exit(f"error: {path}: {e}")
    print("| run | trials | TR misses / confusions | SUB misses / confusions | SUB misses where TR succeeded "
          "| TR misses where SUB succeeded | knocked over TR / SUB |")
    print("|---|---|---|---|---|---|---|")
    for run, c in result.items():
        print(f"| {run} | {c['trials']} | {c['tr_miss']} / {c['tr_confusion']} | {c['sub_miss']} / {c['sub_confusion']} "
              f"| {c['sub_miss_where_tr_ok']} | {c['tr_miss_where_sub_ok']} | {c['tr_knocked']} / {c['sub_knocked']} |")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
