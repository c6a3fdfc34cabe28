"""Diagnostic: TR and SUB on the configurations the network learned, apart from those the tutor failed.

    python bench/learned_tr.py runs/u4-mstnn-slow runs/u4s1-mstnn-slow ... [--json FILE]

The paper's TR is its learned trials (§IV-C). Ours is the 200 TR configurations, and `vmdnn train`
leaves out the trials the tutor failed (fit.json's `skipped`, e.g. 8 of 200), so `vmdnn eval`'s TR
includes a few configurations the network was never taught; SUB shows the same 200 configurations
with the novel subject's gestures. This splits each run's TR and SUB results (its `eval.json`) into
the configurations it trained on and those left out, and prints success % and the confusions among
the failures for each part, per run and pooled. The run's training data (fit.json's `data`) must be
a TR collection (`vmdnn collect --split tr`), whose trial_NNNN is TR configuration NNNN.
No rollouts, a second or two.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

SPLITS = ("tr", "sub")


def left_out(run: Path) -> set[int]:
    """TR configuration indices the run was not trained on (the tutor failed them)."""
    fit = json.loads((run / "fit.json").read_text())
    data = Path(fit["data"])
    collect = data / "collect.json"
    if not collect.exists() or json.loads(collect.read_text()).get("split") != "tr":
        raise ValueError(f"trained on {data}, not a TR collection (its collect.json); its trials are not TR's configurations")
    found = [re.fullmatch(r"trial_(\d+)", Path(name).stem) for name in fit.get("skipped", [])]
    if not all(found):
        raise ValueError(f"fit.json's skipped names trials other than trial_NNNN: {fit['skipped']}")
    return {int(m.group(1)) for m in found}


def tally(per_trial: list[dict], skipped: set[int]) -> dict:
    """{split: {"learned"|"left out": [n, successes, confusions]}}."""
    out = {s: {"learned": [0, 0, 0], "left out": [0, 0, 0]} for s in SPLITS}
    for t in per_trial:
        if t["split"] not in out:
            continue
        cell = out[t["split"]]["left out" if t["index"] in skipped else "learned"]
        cell[0] += 1
        cell[1] += bool(t["success"])
        cell[2] += bool(t["confusion"]) and not t["success"]
    return out


def _cell(n: int, ok: int, conf: int) -> str:
    if not n:
        return "–"
    return f"{100 * ok / n:5.1f} % of {n:3d}, confusions {conf}/{n - ok}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders holding eval.json and fit.json")
    ap.add_argument("--json", type=Path, help="write the counts here")
    args = ap.parse_args()
    pooled = {s: {"learned": [0, 0, 0], "left out": [0, 0, 0]} for s in SPLITS}
    result = {}
    for run in args.runs:
        try:
            skipped = left_out(run)
            per_trial = json.loads((run / "eval.json").read_text())["per_trial"]
        except (OSError, ValueError, KeyError, IndexError) as e:
            sys.exit(f"error: {run}: {e}")
        counts = tally(per_trial, skipped)
        result[str(run)] = {"left_out": sorted(skipped), **counts}
        print(f"{run} (left out of training: {', '.join(map(str, sorted(skipped))) or 'none'})")
        for s in SPLITS:
            for part in ("learned", "left out"):
                pooled[s][part] = [a + b for a, b in zip(pooled[s][part], counts[s][part])]
                print(f"  {s:3s} {part:8s}  {_cell(*counts[s][part])}")
    print(f"pooled over {len(args.runs)} run(s)")
    for s in SPLITS:
        for part in ("learned", "left out"):
            print(f"  {s:3s} {part:8s}  {_cell(*pooled[s][part])}")
    if args.json:
        result["pooled"] = pooled
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
