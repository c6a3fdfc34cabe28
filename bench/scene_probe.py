"""Diagnostic: how a network's closed-loop success, and the tutor's, depend on one scene setting.

    python bench/scene_probe.py runs/mstnn-slow --field object_mass --values 0.05 0.1 0.2
    python bench/scene_probe.py runs/mstnn-slow --field hold_force --values 1.5 3 5 [--no-tutor]
    python bench/scene_probe.py runs/mstnn-slow --field object_friction,finger_friction --values 2,2 0.5,8

Rolls the run out closed loop on the split's first `--trials` configurations (the eval's specs,
seed 0) once per value of the `SceneConfig` field (everything else the default), and executes
the tutor's own plans in the same scenes (the plans are kinematic: the setting does not change
them), then prints success, confusions and the failure reasons per value, and which trials the
later values keep or lose against the first. The same network and trials each time, so the
difference is the setting; several fields (comma-separated) change together, each value then one
number per field. Writes `<run>/scene_probe_<field>.json` (fields joined by "+"). The network was trained in
the default scene; what a value does to its images (none for masses and forces) is not retrained.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch


def _summary(verdicts) -> dict:
    ok = [bool(v.success) for v in verdicts]
    return {
        "success_pct": round(100.0 * sum(ok) / len(ok), 1),
        "confusions": sum(bool(v.confusion) for v in verdicts),
        "reasons": dict(collections.Counter(v.reason for v in verdicts if not v.success)),
        "success": ok,
    }


def _compare(rows: dict, who: str) -> None:
    names = list(rows)
    base = rows[names[0]][who]["success"]
    for name in names[1:]:
        s = rows[name][who]["success"]
        print(f"  {who} {name} vs {names[0]}: kept {sum(x and not y for x, y in zip(s, base))} more, "
              f"lost {sum(y and not x for x, y in zip(s, base))}")  # fmt: skip


def main() -> None:
    from vmdnn_cli.rollout import BATCH_SIZE, rollout_batch
    from vmdnn_cli.scene import VMDNNScene
    from vmdnn_cli.scene_config import SceneConfig
    from vmdnn_cli.splits import make_split
    from vmdnn_cli.training import load_model
    from vmdnn_cli.tutor import Tutor

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--field", required=True, help="SceneConfig field(s), e.g. object_mass, or a,b")
    ap.add_argument("--values", nargs="+", required=True, help="the first is the baseline; a,b for two fields")
    ap.add_argument("--split", default="tr")
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--no-tutor", action="store_true", help="skip the tutor's plans")
    a = ap.parse_args()
    fields, default = a.field.split(","), SceneConfig()
    names = {f.name for f in dataclasses.fields(SceneConfig)}
    for name in fields:
        if name not in names or not isinstance(getattr(default, name), (int, float)):
            ap.error(f"--field {name}: not a numeric SceneConfig field")
    settings = []
    for value in a.values:
        parts = value.split(",")
        if len(parts) != len(fields):
            ap.error(f"--values {value}: {len(fields)} comma-separated numbers expected, one per field")
        try:
            settings.append({f: type(getattr(default, f))(float(v)) for f, v in zip(fields, parts)})
        except ValueError:
            ap.error(f"--values {value}: not numbers")
    torch.set_num_threads(1)
    model, _ = load_model(a.run / "model.pt")
    model.eval()
    specs = make_split(a.split)[: a.trials]
    plans = None
    if not a.no_tutor:
        tutor = Tutor()
        plans = np.stack([tutor.plan(s).commands for s in specs]).astype(np.float32)
        tutor.close()
    out = {"run": str(a.run), "field": a.field, "split": a.split, "trials": len(specs), "values": {}}
    for value, setting in zip(a.values, settings):
        envs = [VMDNNScene(SceneConfig(**setting)) for _ in range(BATCH_SIZE)]
        t0, row = time.perf_counter(), {}
        for who in ("network", "tutor"):
            if who == "tutor" and plans is None:
                continue
            verdicts = []
            for k in range(0, len(specs), BATCH_SIZE):
                chunk = specs[k : k + BATCH_SIZE]
                guides = None if who == "network" else plans[k : k + len(chunk)]
                verdicts += [r.verdict for r in rollout_batch(model, envs, chunk, guides=guides, beta=1.0)]
            row[who] = _summary(verdicts)
        for env in envs:
            env.close()
        row["seconds"] = round(time.perf_counter() - t0, 1)
        out["values"][value] = row
        for who in ("network", "tutor"):
            if who in row:
                r = row[who]
                print(f"{a.field} {value} {who}: {r['success_pct']:.1f} % of {len(r['success'])}, "
                      f"{r['confusions']} confusions, {r['reasons']}", flush=True)  # fmt: skip
        print(f"  ({row['seconds']:.0f} s)", flush=True)
    for who in ("network", "tutor"):
        if all(who in r for r in out["values"].values()) and len(a.values) > 1:
            _compare(out["values"], who)
    path = a.run / f"scene_probe_{a.field.replace(',', '+')}.json"
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
