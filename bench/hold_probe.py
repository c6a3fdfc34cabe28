"""Diagnostic: would a firmer hold once the hand has closed keep the boxes a network drops?

    python bench/hold_probe.py runs/mstnn-slow [--split tr] [--trials 200] [--hold 1.5 3 5]

Rolls the run out closed loop on the split's first `--trials` configurations (the eval's specs,
seed 0) once per `--hold` force (`SceneConfig.hold_force`, N m for thumb, index and middle once the
hand has closed on a box; 1.5 = the soft default, off) and prints success, confusions and the
failure reasons per force; the same network and trials each time, so the difference is the grip.
Writes `<run>/hold_probe.json`. The twelfth session's finding is in docs/evaluation.md, item 18.
"""

from __future__ import annotations

import argparse
import collections
import json
import time
from pathlib import Path

import torch


def main() -> None:
    from vmdnn_cli.rollout import BATCH_SIZE, rollout_batch
    from vmdnn_cli.scene import VMDNNScene
    from vmdnn_cli.scene_config import SceneConfig
    from vmdnn_cli.splits import make_split
    from vmdnn_cli.training import load_model

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--split", default="tr")
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--hold", type=float, nargs="+", default=[1.5, 3.0, 5.0])
    a = ap.parse_args()
    torch.set_num_threads(1)
    model, _ = load_model(a.run / "model.pt")
    model.eval()
    specs = make_split(a.split)[: a.trials]
    out = {"run": str(a.run), "split": a.split, "trials": len(specs), "holds": {}}
    for hold in a.hold:
        envs = [VMDNNScene(SceneConfig(hold_force=hold)) for _ in range(BATCH_SIZE)]
        t0, verdicts = time.perf_counter(), []
        for k in range(0, len(specs), BATCH_SIZE):
            verdicts += [r.verdict for r in rollout_batch(model, envs, specs[k : k + BATCH_SIZE])]
        for env in envs:
            env.close()
        ok = [v.success for v in verdicts]
        reasons = collections.Counter(v.reason for v in verdicts if not v.success)
        row = {
            "success_pct": round(100.0 * sum(ok) / len(ok), 1),
            "confusions": sum(v.confusion for v in verdicts),
            "reasons": dict(reasons),
            "success": ok,
            "seconds": round(time.perf_counter() - t0, 1),
        }
        out["holds"][str(hold)] = row
        print(f"hold {hold:.1f} N m: {row['success_pct']:.1f} % of {len(ok)}, {row['confusions']} confusions, "
              f"{dict(reasons)} ({row['seconds']:.0f} s)", flush=True)  # fmt: skip
    base = out["holds"][str(a.hold[0])]["success"]
    for hold in a.hold[1:]:
        s = out["holds"][str(hold)]["success"]
        print(f"hold {hold:.1f} vs {a.hold[0]:.1f}: kept {sum(x and not y for x, y in zip(s, base))} more, "
              f"lost {sum(y and not x for x, y in zip(s, base))}")  # fmt: skip
    path = a.run / "hold_probe.json"
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
