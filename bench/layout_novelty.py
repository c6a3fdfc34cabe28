"""Diagnostic: does success at new placements fall with how far a layout lies from the training ones?

    python bench/layout_novelty.py runs/h2-mstnn-slow runs/h2s1-mstnn-slow ... [--edges 2 3] [--out FILE.md]
                                   [--also obj:100:200]

OBJ and OBJ×SUB draw both objects' positions and yaws at random (DESIGN.md, splits); TR uses 5 pair
locations × 2 assignments. For each OBJ / OBJ×SUB trial in a run's `eval.json` (`vmdnn eval`) this
measures the layout's distance to the nearest TR layout of the same seed: the larger of the two
objects' centre distances (cm), minimised over TR's layouts and both ways of matching the two
objects (the network sees both; which one is the target is the gesture's business), and also the
target's distance to the nearest TR object position. Trials are binned by the layout distance at
`--edges` (cm) and the success % of each bin is printed per run and pooled over runs, with the
failures' reasons. `--also SPLIT:SEED:N` counts that split's N configurations of seed SEED as
trained layouts too (a run trained on TR and more layouts, docs/training.md: `--also obj:100:200`).
Writes `--out` (Markdown) and `--json` if given. Reads only eval.json files and the split generator:
no rollouts, a second or two.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import sys
from pathlib import Path

from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.splits import make_split

SPLITS = ("obj", "objxsub")


def _xy(o: dict) -> tuple[float, float]:
    return (o["x"], o["y"])


def _d(a: tuple[float, float], b: tuple[float, float]) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def tr_layouts(seed: int) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """The distinct TR layouts (first object's, second object's centre) of split seed `seed`."""
    return sorted({tuple((o.x, o.y) for o in s.objects) for s in make_split("tr", seed)})


def novelty(spec: dict, layouts, positions) -> tuple[float, float]:
    """(layout distance, target distance) in cm of one trial spec to the nearest TR layout / TR object
    position (`positions`: every centre in `layouts`)."""
    a, b = (_xy(o) for o in spec["objects"])
    target = _xy(spec["objects"][spec["target"]])
    layout = min(min(max(_d(a, p), _d(b, q)), max(_d(a, q), _d(b, p))) for p, q in layouts)
    return 100 * layout, 100 * min(_d(target, p) for p in positions)


def bin_label(edges: list[float], k: int) -> str:
    if k == 0:
        return f"< {edges[0]:g} cm"
    if k == len(edges):
        return f">= {edges[-1]:g} cm"
    return f"{edges[k - 1]:g}-{edges[k]:g} cm"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders holding eval.json")
    ap.add_argument("--edges", nargs="+", type=float, default=[2.0, 3.0], help="bin edges of the layout distance, cm")
    ap.add_argument("--out", type=Path, help="write the Markdown table here")
    ap.add_argument("--json", type=Path, help="write the numbers here")
    ap.add_argument("--also", action="append", default=[], metavar="SPLIT:SEED:N",
                    help="more trained layouts: that split's N configurations of seed SEED (repeatable)")
    args = ap.parse_args()
    extra = []
    for item in args.also:
        try:
            split, seed, n = item.split(":")
            extra += sorted({tuple((o.x, o.y) for o in s.objects) for s in make_split(split, int(seed), int(n))})
        except (ValueError, VMDNNError) as e:  # a bad triple or split: one line
            sys.exit(f"error: --also {item}: {e}")
    edges = sorted(args.edges)
    if not edges or edges[0] <= 0:
        sys.exit("error: --edges must be positive distances in cm")
    layouts_of: dict[int, list] = {}
    result: dict[str, dict] = {}
    pooled = {s: [collections.Counter() for _ in range(len(edges) + 1)] for s in SPLITS}
    for run in args.runs:
        path = run / "eval.json"
        try:
            ev = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            sys.exit(f"error: {path}: {e}")
        seed = int(ev.get("seed", 0))
        if seed not in layouts_of:
            layouts = tr_layouts(seed) + extra
            layouts_of[seed] = layouts, {p for pair in layouts for p in pair}
        layouts, positions = layouts_of[seed]
        per_run = {}
        for split in SPLITS:
            bins = [collections.Counter() for _ in range(len(edges) + 1)]
            target_d = {True: [], False: []}
            for t in ev["per_trial"]:
                if t["split"] != split:
                    continue
                layout, target = novelty(t["spec"], layouts, positions)
                k = sum(layout >= e for e in edges)
                for c in (bins[k], pooled[split][k]):
                    c["n"] += 1
                    c["ok"] += bool(t["success"])
                    if not t["success"]:
                        c[t["reason"]] += 1
                target_d[bool(t["success"])].append(target)
            if not sum(c["n"] for c in bins):
                continue
            per_run[split] = {
                "bins": [dict(c) for c in bins],
                "target_cm_mean": {("success" if k else "failure"): (sum(v) / len(v) if v else None)
                                   for k, v in target_d.items()},
            }
        result[str(run)] = per_run
    bins_at = ", ".join(f"{e:g}" for e in edges)
    trained = "TR layout" + (f" (and {', '.join(args.also)})" if args.also else "")
    lines = [f"layout distance to the nearest {trained}, bins at {bins_at} cm: success % (trials)", ""]
    head = [bin_label(edges, k) for k in range(len(edges) + 1)]
    for split in SPLITS:
        lines += [f"**{split}**", "", "| run | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
        rows = [(str(r), result[str(r)].get(split, {}).get("bins")) for r in args.runs]
        rows.append(("pooled", [dict(c) for c in pooled[split]]))
        for name, bins in rows:
            if not bins:
                continue
            cells = [f"{100 * b['ok'] / b['n']:.0f} ({b['n']})" if b.get("n") else "–" for b in bins]
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        reasons = [", ".join(f"{r} {n}" for r, n in sorted(c.items(), key=lambda x: -x[1]) if r not in ("n", "ok"))
                   for c in pooled[split]]
        lines += ["", "pooled failures by bin: " + "; ".join(f"{h}: {r or 'none'}" for h, r in zip(head, reasons)), ""]
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    if args.json:
        args.json.write_text(json.dumps({"edges_cm": edges, "runs": result,
                                         "pooled": {s: [dict(c) for c in pooled[s]] for s in SPLITS}}, indent=1))


if __name__ == "__main__":
    main()
