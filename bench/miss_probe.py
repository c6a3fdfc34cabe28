"""Diagnostic: what a closed-loop miss at the right object looks like in the physics.

    python bench/miss_probe.py runs/js-mstnn-slow [--data data/tr] [--trials 96] [--first-hand]

Rolls the run out closed loop on the first `--trials` TR configurations whose gesture names a side
(as bench/grasp_error.py does), then replays each trial's executed commands, and the tutor's plan,
in a fresh scene and records, at the step the grasp level crosses 5.5 (the judge's "closed"), the
grasp centre in the target box's frame (x along its width, y across its 2.8 cm, z up) and how far
the box had been pushed on the table by then. Prints the medians for the successes and the misses
and one line per miss; writes `<run>/miss_probe.json`. The eleventh session's finding
(docs/evaluation.md, item 17): the misses had pushed the box 3 cm and closed 2.5 cm off across it,
at the same arm-joint error as the successes (`--first-hand`: the hand before that session, 1 cm
narrower a side and pushing with 5 N m; the run's images are then the scene's, not its data's).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    from vmdnn_cli import channels, robot
    from vmdnn_cli.dataset import load_trials
    from vmdnn_cli.judge import judge
    from vmdnn_cli.rollout import BATCH_SIZE, rollout_batch
    from vmdnn_cli.scene import VMDNNScene
    from vmdnn_cli.scene_config import SceneConfig
    from vmdnn_cli.training import load_model

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--data", type=Path, default=Path("data/tr"))
    ap.add_argument("--trials", type=int, default=96)
    ap.add_argument("--first-hand", action="store_true", help="the hand before the eleventh session")
    a = ap.parse_args()
    cfg = SceneConfig()
    if a.first_hand:
        robot.SPREAD, cfg = 0.0, SceneConfig(hand_force=5.0)  # before any scene derives the URDF
    torch.set_num_threads(1)
    model, _ = load_model(a.run / "model.pt")
    model.eval()
    ts = load_trials(a.data)
    idx = [i for i, s in enumerate(ts.specs) if s.gesture in ("left", "right")][: a.trials]
    envs = [VMDNNScene(cfg) for _ in range(BATCH_SIZE)]
    results = []
    for k in range(0, len(idx), BATCH_SIZE):
        results += rollout_batch(model, envs, [ts.specs[i] for i in idx[k : k + BATCH_SIZE]], record=True)
    env = envs[0]

    def replay(spec, commands):
        """Per step: grasp centre in the target's frame (3), target's table position (2), grasp level,
        grasp centre's height, target's height (world, m)."""
        env.reset(options={"spec": spec})
        rows = []
        for c in commands:
            env.step(c)
            o, yaw = env.object_position(spec.target), np.radians(env.object_yaw(spec.target))
            to_box = np.array([[np.cos(yaw), np.sin(yaw), 0], [-np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
            g = env.grasp_centre()
            rows.append([*(to_box @ (g - o)), *o[:2], c[channels.GRASP], g[2], o[2]])
        return np.array(rows), judge(env)

    def lift(rows, close):
        """The grasp centre's rise from the close to step 114, and the first step the box had
        slipped 1.5 cm down the hand since the close (None: it stayed, or the hand never closed)."""
        if rows[close, 5] < 5.5:
            return None, None
        rise = rows[:, 6] - rows[close, 6]
        slip = (rows[:, 6] - rows[:, 7]) - (rows[close, 6] - rows[close, 7])
        lost = [t + 1 for t in range(close, len(rows)) if slip[t] > 0.015]
        return round(float(rise[113] * 100), 2), (lost[0] if lost else None)

    out = []
    for i, r in zip(idx, results):
        net, verdict = replay(ts.specs[i], r.trial.commands)
        tutor, _ = replay(ts.specs[i], ts.commands[i].numpy())
        close, close_tutor = int(np.argmax(net[:, 5] >= 5.5)), int(np.argmax(tutor[:, 5] >= 5.5))
        rise, slipped = lift(net, close)
        out.append({
            "trial": i, "success": bool(r.verdict.success), "replayed_success": bool(verdict.success),
            "reason": r.verdict.reason, "close_step": close + 1, "tutor_close_step": close_tutor + 1,
            "offset_cm": (net[close, :3] * 100).round(2).tolist(),
            "tutor_offset_cm": (tutor[close_tutor, :3] * 100).round(2).tolist(),
            "pushed_cm": round(float(np.linalg.norm(net[close, 3:5] - net[0, 3:5]) * 100), 2),
            "grasp_level_106": round(float(net[105, 5]), 2), "tutor_grasp_level_106": round(float(tutor[105, 5]), 2),
            "rise_cm_114": rise, "tutor_rise_cm_114": lift(tutor, close_tutor)[0], "slipped_step": slipped,
        })  # fmt: skip
    for e in envs:
        e.close()
    summary = {}
    for name, group in (("successes", [o for o in out if o["success"]]), ("misses", [o for o in out if not o["success"]])):
        if group:
            off = np.abs(np.array([o["offset_cm"] for o in group]) - np.array([o["tutor_offset_cm"] for o in group]))
            summary[name] = {
                "n": len(group),
                "median_offset_from_tutor_cm_xyz": np.median(off, 0).round(2).tolist(),
                "median_pushed_cm": float(np.median([o["pushed_cm"] for o in group])),
                "median_rise_cm_114": float(np.median([o["rise_cm_114"] for o in group if o["rise_cm_114"] is not None] or [np.nan])),
                "median_tutor_rise_cm_114": float(np.median([o["tutor_rise_cm_114"] for o in group])),
                "median_grasp_level_106": float(np.median([o["grasp_level_106"] for o in group])),
                "slipped": sum(o["slipped_step"] is not None for o in group),
            }
    agree = sum(o["success"] == o["replayed_success"] for o in out)
    print(f"{len(out)} side-gesture TR trials; the replays agree with the rollouts on {agree}")
    for name, s in summary.items():
        print(f"{name:9} {s['n']:3d}: grasp centre off the tutor's, across the box {s['median_offset_from_tutor_cm_xyz'][1]:.2f} cm, "
              f"along {s['median_offset_from_tutor_cm_xyz'][0]:.2f}, up {s['median_offset_from_tutor_cm_xyz'][2]:.2f}; "
              f"box pushed {s['median_pushed_cm']:.2f} cm before the close; grasp level {s['median_grasp_level_106']:.1f} "
              f"at step 106; hand {s['median_rise_cm_114']:.1f} cm up at step 114 (tutor {s['median_tutor_rise_cm_114']:.1f}); "
              f"box slipped 1.5 cm down the hand in {s['slipped']}")  # fmt: skip
    for o in out:
        if not o["success"]:
            print(f"  trial {o['trial']:3d}: {o['reason']}; offset {o['offset_cm']} cm, pushed {o['pushed_cm']} cm, "
                  f"closed step {o['close_step']} (tutor {o['tutor_close_step']}), up {o['rise_cm_114']} cm at 114 "
                  f"(tutor {o['tutor_rise_cm_114']}), slipped at {o['slipped_step']}")  # fmt: skip
    (a.run / "miss_probe.json").write_text(json.dumps({"summary": summary, "trials": out}, indent=1) + "\n")
    print(f"wrote {a.run / 'miss_probe.json'}")


if __name__ == "__main__":
    main()
