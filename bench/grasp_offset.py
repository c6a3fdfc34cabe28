"""Diagnostic: where the network's hand is when it closes, against the tutor's plan (TR, closed loop).

    python bench/grasp_offset.py runs/h2-mstnn-slow [--trials 200] [--step 100] [--out FILE.json]

Rolls the run out closed loop on TR's first `--trials` configurations (the eval's specs, seed 0)
and, at `--step` (the hand closing, 96-105), puts the network's commanded arm posture and the
tutor's planned one through the arm's forward kinematics. For each trial it reports the grasp
centre's offset from the tutor's in the tutor's palm frame (cm along the fingers, across them,
along the closing axis: the pads open 2.2 cm beyond a 2.8 cm box a side), the angle between the
two closing axes, the worst joint's difference, and how far the hand has gone towards the other
box (0 at the target, 1 at the other). Prints the medians for the trials won and lost and every
lost one with the judge's reason; writes `<run>/grasp_offset.json` (or `--out`).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

COLUMNS = ("fingers_cm", "across_cm", "closing_cm", "axis_deg", "worst_joint_deg", "towards_other")


def offsets(ik, grasp_point, spec, net_q, tutor_q) -> dict:
    """The network's grasp (arm posture, degrees) against the tutor's, as COLUMNS."""
    pn, rn = ik.forward(net_q)
    pt, rt = ik.forward(tutor_q)
    cn, ct = pn + rn @ grasp_point, pt + rt @ grasp_point
    d = (cn - ct) @ rt * 100  # in the tutor's palm frame: fingers, across, closing
    axis = float(np.degrees(np.arccos(np.clip(rn[:, 2] @ rt[:, 2], -1.0, 1.0))))
    tgt, other = spec.objects[spec.target], spec.objects[1 - spec.target]
    to = np.array([other.x - tgt.x, other.y - tgt.y])
    towards = float((cn[:2] - ct[:2]) @ to / (to @ to))
    values = (*d, axis, float(np.abs(net_q - tutor_q).max()), towards)
    return {k: round(float(v), 3) for k, v in zip(COLUMNS, values)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--step", type=int, default=100, help="the step compared, 1..120 (default 100: the hand closing)")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    from vmdnn_cli.robot import GRASP_POINT
    from vmdnn_cli.rollout import BATCH_SIZE, rollout_batch
    from vmdnn_cli.scene import VMDNNScene
    from vmdnn_cli.splits import make_split
    from vmdnn_cli.training import load_model
    from vmdnn_cli.tutor import Tutor

    if not 1 <= a.step <= 120:
        raise SystemExit(f"--step {a.step}: outside 1..120")
    torch.set_num_threads(1)
    model, _ = load_model(a.run / "model.pt")
    model.eval()
    specs = make_split("tr")[: a.trials]
    envs = [VMDNNScene() for _ in range(BATCH_SIZE)]
    tutor = Tutor()
    t0, rows = time.perf_counter(), []
    for k in range(0, len(specs), BATCH_SIZE):
        for r in rollout_batch(model, envs, specs[k : k + BATCH_SIZE], record=True):
            plan = tutor.plan(r.spec)
            row = offsets(tutor.ik, np.array(GRASP_POINT), r.spec, r.trial.commands[a.step - 1, :7],
                          plan.commands[a.step - 1, :7])  # fmt: skip
            rows.append({"index": r.spec.index, "gesture": r.spec.gesture, "success": bool(r.verdict.success),
                         "reason": r.verdict.reason, "tilt": plan.info.get("tilt"), **row})  # fmt: skip
        print(f"{len(rows)} / {len(specs)} trials", flush=True)
    for env in envs:
        env.close()
    tutor.close()
    summary = {}
    for name, won in (("won", True), ("lost", False)):
        sel = [r for r in rows if r["success"] == won]
        if sel:
            summary[name] = {"trials": len(sel), **{c: round(float(np.median([abs(r[c]) for r in sel])), 2) for c in COLUMNS}}
            print(f"{name} ({len(sel)}), median |offset|: " + ", ".join(f"{c} {summary[name][c]}" for c in COLUMNS))
    for r in rows:
        if not r["success"]:
            print(f"  TR {r['index']:3d} {r['gesture']:>5} tilt {r['tilt']:4.0f}: " + " ".join(f"{r[c]:6.2f}" for c in COLUMNS) + f"  {r['reason']}")
    out = a.out or a.run / "grasp_offset.json"
    out.write_text(json.dumps({"run": str(a.run), "step": a.step, "columns": COLUMNS, "summary": summary, "trials": rows,
                               "seconds": round(time.perf_counter() - t0, 1)}, indent=1) + "\n")  # fmt: skip
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
