"""Diagnostic: does TR success fall with the tilt of the tutor's grasp for that configuration?

    python bench/grasp_tilt.py runs/hsc-mstnn-slow runs/h2-mstnn-slow ... [--data data/tr] [--out FILE.md]

The tutor grasps each box with the fingers pitched 0, 15, 30 or 45 degrees below horizontal
(`tutor.tilt_order`: the first the wrist can reach for that place and yaw, 45 tried first at
-30), so the grasp postures of
the 200 TR configurations fall into families, the tilted ones few. For each TR trial in a run's
`eval.json` (`vmdnn eval`) this looks up the tilt of the tutor's plan in the collected trial of
the same index (`<data>/trial_NNNN.mcap`, `info.plan.tilt`; its spec must be the eval's), and
prints the success % per tilt, per run and pooled, with the failures' reasons. Writes `--out`
(Markdown) and `--json` if given. Reads eval.json and the trial logs only: no rollouts.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path


def plan_tilts(data: Path, specs: dict[int, dict]) -> dict[int, float]:
    """index → the tutor plan's tilt (degrees) for every TR index in `specs`, from the trial logs."""
    from vmdnn_cli.trial_log import read_spec

    tilts = {}
    for i, spec in sorted(specs.items()):
        path = data / f"trial_{i:04d}.mcap"
        if not path.exists():
            sys.exit(f"{path}: missing (collect TR with `vmdnn collect --split tr` or give --data)")
        logged, meta = read_spec(path)  # metadata only
        if logged.to_dict()["objects"] != spec["objects"] or logged.to_dict()["target"] != spec["target"]:
            sys.exit(f"{path}: another configuration than the eval's TR trial {i} (collected with another --seed?)")
        tilt = meta.get("info", {}).get("plan", {}).get("tilt")
        if tilt is None:
            sys.exit(f"{path}: no plan tilt in its info (collected before the tutor recorded it?)")
        tilts[i] = float(tilt)
    return tilts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--data", type=Path, default=Path("data/tr"))
    ap.add_argument("--out", type=Path)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    per_run, specs = {}, {}
    for run in a.runs:
        path = run / "eval.json"
        if not path.exists():
            sys.exit(f"{path}: missing (run `vmdnn eval` first)")
        rows = [r for r in json.loads(path.read_text())["per_trial"] if r["split"] == "tr"]
        if not rows:
            sys.exit(f"{path}: no TR trials")
        per_run[str(run)] = rows
        for r in rows:
            specs.setdefault(r["index"], r["spec"])
    tilts = plan_tilts(a.data, specs)
    groups = sorted(set(tilts.values()))
    table = {}
    for name, rows in list(per_run.items()) + [("pooled", [r for run_rows in per_run.values() for r in run_rows])]:
        table[name] = {}
        for g in groups:
            sel = [r for r in rows if tilts[r["index"]] == g]
            ok = sum(r["success"] for r in sel)
            table[name][f"{g:g}"] = {
                "n": len(sel), "success_pct": round(100.0 * ok / len(sel), 1) if sel else None,
                "reasons": dict(collections.Counter(r["reason"] for r in sel if not r["success"])),
            }  # fmt: skip
    head = "| run | " + " | ".join(f"tilt {g:g}° (n)" for g in groups) + " |"
    lines = [head, "|" + "---|" * (len(groups) + 1)]
    for name, row in table.items():
        cells = [f"{row[f'{g:g}']['success_pct']} ({row[f'{g:g}']['n']})" for g in groups]
        lines.append(f"| {'**pooled**' if name == 'pooled' else Path(name).name} | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append("TR success % by the tilt of the tutor's grasp (trials in brackets). Failures pooled:")
    for g in groups:
        lines.append(f"- tilt {g:g}°: {table['pooled'][f'{g:g}']['reasons']}")
    text = "\n".join(lines)
    print(text)
    if a.out:
        a.out.write_text(text + "\n")
    if a.json:
        a.json.write_text(json.dumps({"tilts": {str(k): v for k, v in tilts.items()}, "table": table}, indent=2) + "\n")


if __name__ == "__main__":
    main()
