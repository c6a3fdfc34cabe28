"""Diagnostic: how far off is the network's arm when it fails at the right object?

    python bench/grasp_error.py runs/cnn-fast [--data data/tr] [--trials 48]

Rolls the run out closed loop (one process, batches of 8 scenes) on the first `--trials` TR
configurations whose gesture names a side (left, right: no shape to decide), records them, and
compares the commanded arm joints at the grasp (step 95) with the tutor's plan: per joint, for the
successes and for the failures whose hand closed at the target. The same trials open loop (the
tutor's images) give the fit for comparison. Prints the table and writes `<run>/grasp_error.json`.
Not a `vmdnn` command: an analysis of one failure (docs/evaluation.md), kept so that its numbers
can be rerun.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from pathlib import Path

import numpy as np
import torch

GRASP_STEP = 95


def main() -> None:
    from vmdnn_cli.channels import ARM_JOINTS
    from vmdnn_cli.dataset import load_trials
    from vmdnn_cli.encoding import decode
    from vmdnn_cli.rollout import BATCH_SIZE, rollout_batch
    from vmdnn_cli.scene import VMDNNScene
    from vmdnn_cli.training import load_model, to_float_images

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--data", type=Path, default=Path("data/tr"))
    ap.add_argument("--trials", type=int, default=48)
    a = ap.parse_args()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    model, _ = load_model(a.run / "model.pt")
    model.eval()
    ts = load_trials(a.data)
    idx = [i for i, s in enumerate(ts.specs) if s.gesture in ("left", "right")][: a.trials]
    envs = [VMDNNScene() for _ in range(BATCH_SIZE)]
    results = []
    for k in range(0, len(idx), BATCH_SIZE):
        part = idx[k : k + BATCH_SIZE]
        results += rollout_batch(model, envs, [ts.specs[i] for i in part], record=True)
    for env in envs:
        env.close()
    n = len(ARM_JOINTS)
    plan = ts.commands[idx].numpy()[:, GRASP_STEP - 1, :n]
    closed = np.stack([r.trial.commands[GRASP_STEP - 1, :n] for r in results])
    ok = np.array([r.verdict.success for r in results])
    at_target = np.array([r.verdict.nearest_at_grasp == ts.specs[i].target for i, r in zip(idx, results)])
    miss = ~ok & at_target
    with torch.no_grad():
        open_loop = decode(model(to_float_images(ts.images[idx], "cpu")).exp().double()).numpy()
    open_loop = open_loop[:, GRASP_STEP - 1, :n]

    def med(err):
        return np.round(np.median(np.abs(err), axis=0), 2).tolist() if len(err) else None

    out = {
        "run": str(a.run),
        "trials": len(idx),
        "step": GRASP_STEP,
        "joints": list(ARM_JOINTS),
        "reasons": dict(Counter(r.verdict.reason for r in results)),
        "successes": int(ok.sum()),
        "failures_at_target": int(miss.sum()),
        "median_abs_error_deg": {
            "closed_loop_successes": med(closed[ok] - plan[ok]),
            "closed_loop_failures_at_target": med(closed[miss] - plan[miss]),
            "open_loop_all": med(open_loop - plan),
        },
        "median_worst_joint_deg": {
            "closed_loop_successes": float(np.median(np.abs(closed[ok] - plan[ok]).max(1)))
            if ok.any()
            else None,
            "closed_loop_failures_at_target": float(np.median(np.abs(closed[miss] - plan[miss]).max(1)))
            if miss.any()
            else None,
        },
        "seconds": round(time.perf_counter() - t0, 1),
    }
    print(f"{len(idx)} side-gesture TR trials: {out['successes']} succeeded, {out['failures_at_target']} "
          f"failed with the hand at the target; reasons {out['reasons']}")  # fmt: skip
    print(
        f"{'joint':18} {'ok':>6} {'miss':>6} {'open':>6}   (median |command - plan| at step {GRASP_STEP}, deg)"
    )
    m = out["median_abs_error_deg"]
    for j, name in enumerate(ARM_JOINTS):
        cells = [m[k][j] if m[k] else float("nan") for k in m]
        print(f"{name:18} " + " ".join(f"{c:6.1f}" for c in cells))
    (a.run / "grasp_error.json").write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {a.run / 'grasp_error.json'} in {out['seconds']:.0f} s")


if __name__ == "__main__":
    main()
