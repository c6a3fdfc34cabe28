"""Diagnostic: how well does a trained network do when the tutor decides where to look?

    python bench/oracle_head.py runs/mstnn-slow [--data data/tr] [--workers 2]

Closed loop on the TR trials of `--data`, with the tutor's plan driving the neck and foveation
channels and the network driving the arm and the grasp (the network still reads every image and
runs on its own state). Compared with `vmdnn eval`'s TR row, it separates the decision where to
look from the reach and grasp that follow it (docs/evaluation.md, "telling tall from long").
Prints success and confusion overall and by gesture and writes `<run>/oracle_head.json`.
Not a `vmdnn` command: an analysis of one failure, kept so that its number can be rerun.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

HEAD = [0.0] * 7 + [1.0, 1.0, 0.0, 1.0]  # per channel: 1 = the plan's command (neck, foveation)


def _part(args: tuple[str, str, int, int]) -> list[dict]:
    import torch

    from vmdnn_cli.dataset import load_trials
    from vmdnn_cli.rollout import BATCH_SIZE, rollout_batch
    from vmdnn_cli.scene import VMDNNScene
    from vmdnn_cli.training import load_model

    run, data, part, parts = args
    torch.set_num_threads(1)
    model, _ = load_model(Path(run) / "model.pt")
    ts = load_trials(data)
    idx = list(range(part, len(ts), parts))
    beta = np.array(HEAD)  # rollout_batch takes a beta per channel
    envs = [VMDNNScene() for _ in range(BATCH_SIZE)]
    rows = []
    for i in range(0, len(idx), BATCH_SIZE):
        chunk = idx[i : i + BATCH_SIZE]
        guides = np.stack([ts.commands[j].double().numpy() for j in chunk])
        for j, r in zip(
            chunk, rollout_batch(model, envs, [ts.specs[j] for j in chunk], guides=guides, beta=beta)
        ):
            rows.append({"index": ts.specs[j].index, "gesture": ts.specs[j].gesture,
                         "success": bool(r.verdict.success), "confusion": bool(r.verdict.confusion),
                         "reason": r.verdict.reason})  # fmt: skip
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--data", default="data/tr")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.workers) as pool:
        rows = [r for part in pool.map(_part, [(str(a.run), a.data, k, a.workers) for k in range(a.workers)])
                for r in part]  # fmt: skip
    rows.sort(key=lambda r: r["index"])

    def summary(rs: list[dict]) -> dict:
        ok, conf = sum(r["success"] for r in rs), sum(r["confusion"] for r in rs)
        return {"n": len(rs), "pc_success": round(100 * ok / len(rs), 1),
                "pc_confusion_of_failures": round(100 * conf / (len(rs) - ok), 1) if ok < len(rs) else None}  # fmt: skip

    by = defaultdict(list)
    for r in rows:
        by[r["gesture"]].append(r)
    result = {"run": str(a.run), "data": a.data, "plan_drives": "neck_pitch, neck_yaw, foveation",
              "overall": summary(rows), "by_gesture": {g: summary(rs) for g, rs in sorted(by.items())},
              "wall_seconds": round(time.perf_counter() - t0, 1), "per_trial": rows}  # fmt: skip
    (a.run / "oracle_head.json").write_text(json.dumps(result, indent=2) + "\n")
    print(f"{a.run}: tutor's head, network's arm: {result['overall']} in {result['wall_seconds']} s")
    for g, s in result["by_gesture"].items():
        print(f"  {g:5s} {s}")
    print(f"wrote {a.run / 'oracle_head.json'}")


if __name__ == "__main__":
    main()
