"""How much arm error a grasp forgives: the tutor's recorded TR plans executed with the arm off.

    python bench/grasp_slack.py [--spread 0.013] [--hand-force F] [--hold-force H] [--lift-speed K]
                                [--table-friction T] [--scene FIELD=V ...] [--grasp-height KIND=H ...] [--data data/tr]
                                [--trials 48] [--offsets 0 2 3 4 5]

Each trial's plan is executed in the scene with a constant offset added to the seven arm joints
from the start of the reach (step 66, ramped in over 10 steps): every joint drawn uniformly in
±m degrees, the same draws for every hand. Success is the judge's. Run once with the hand as built
(`robot.SPREAD`) and once with `--spread S` (the fingers and thumb S metres further apart a side),
it shows how much of the closed-loop misses a wider hand would forgive (docs/evaluation.md,
item 17). `--hold-force` squeezes harder once the hand has closed on a box, `--lift-speed K`
plays the lift K times faster (the network lifts faster than the tutor, item 17), `--table-friction`
sets the table's lateral friction (a box pushed by the first pad to touch it slides instead of
tipping over; docs/scene.md), `--scene FIELD=V` sets any numeric `SceneConfig` field (e.g.
`object_friction=0.5 finger_friction=8`: the same grip, a box that slides on the table), `--grasp-height tall=0.03` has the tutor plan every trial again with
the grasp centre that high above the table for that kind (`tutor.GRASP_HEIGHT`; a plan the tutor
marks infeasible counts as a failure; with the default heights the replans are the recorded plans).
Prints a table with the failures' reasons and writes
`bench/grasp_slack.json` (or `--out`), with every execution's verdict and its target's kind and
orientation (`per_trial`).
"""

from __future__ import annotations

import argparse
import collections
import json
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spread", type=float, nargs="+", default=None, help="hands to compare (m a side)")
    # (the scene's finger force applies to every hand compared in one run)
    ap.add_argument("--hand-force", type=float, default=None, help="N m per finger joint (default: SceneConfig's)")
    ap.add_argument("--hold-force", type=float, default=None, help="N m per finger joint once closed on a box (default: SceneConfig's)")
    ap.add_argument("--table-friction", type=float, default=None, help="the table's lateral friction (default: SceneConfig's)")
    ap.add_argument("--scene", nargs="+", default=[], metavar="FIELD=V", help="SceneConfig fields to set")
    ap.add_argument("--grasp-height", nargs="+", default=[], metavar="KIND=H",
                    help="replan with the grasp centre H m above the table for KIND (tall, long)")
    ap.add_argument("--lift-speed", type=float, default=1.0, help="the lift (steps 106-120) played this many times faster, then held")
    ap.add_argument("--data", type=Path, default=Path("data/tr"))
    ap.add_argument("--trials", type=int, default=48)
    ap.add_argument("--offsets", type=float, nargs="+", default=[0.0, 2.0, 3.0, 4.0, 5.0])
    ap.add_argument("--out", type=Path, default=Path("bench/grasp_slack.json"))
    a = ap.parse_args()
    from vmdnn_cli import robot
    from vmdnn_cli.channels import ARM_JOINTS
    from vmdnn_cli.dataset import load_trials
    from vmdnn_cli.judge import judge
    from vmdnn_cli.scene import VMDNNScene
    from vmdnn_cli.scene_config import SceneConfig

    spreads = a.spread if a.spread is not None else [robot.SPREAD]

    ts = load_trials(a.data)
    idx = list(range(min(a.trials, len(ts.specs))))
    rng = np.random.default_rng(0)
    dirs = rng.uniform(-1.0, 1.0, (len(idx), len(ARM_JOINTS)))
    ramp = np.clip((np.arange(120) - 65 + 1) / 10.0, 0.0, 1.0)[:, None]  # 0 before step 66, 1 from 75
    lift = np.minimum(105 + np.ceil((np.arange(106, 121) - 105) * a.lift_speed), 120).astype(int) - 1  # rows
    plans = [ts.commands[i].numpy().astype(np.float64) for i in idx]
    heights = {k: float(h) for k, h in (g.split("=", 1) for g in a.grasp_height)}
    if heights:  # the tutor plans again with the changed grasp heights
        from vmdnn_cli import tutor as tutor_mod

        unknown = set(heights) - set(tutor_mod.GRASP_HEIGHT)
        if unknown:
            ap.error(f"--grasp-height: unknown kind {', '.join(sorted(unknown))} (tall, long)")
        tutor_mod.GRASP_HEIGHT.update(heights)
        tutor = tutor_mod.Tutor()
        made = [tutor.plan(ts.specs[i]) for i in idx]
        tutor.close()
        plans = [p.commands.astype(np.float64) for p in made]
        infeasible = {k for k, p in enumerate(made) if not p.feasible}
        changed = sum(not np.allclose(p, ts.commands[i].numpy(), atol=1e-3) for p, i in zip(plans, idx))
        print(f"replanned with grasp heights {heights}: {len(infeasible)} infeasible, {changed} of {len(idx)} changed")
    else:
        infeasible = set()
    out = {"trials": len(idx), "offsets_deg": a.offsets, "hand_force": a.hand_force, "hold_force": a.hold_force,
           "table_friction": a.table_friction, "scene": a.scene, "lift_speed": a.lift_speed, "grasp_height": heights,
           "infeasible": len(infeasible), "hands": {}}
    settings = {k: v for k, v in (("hand_force", a.hand_force), ("hold_force", a.hold_force),
                                  ("table_friction", a.table_friction)) if v is not None}  # fmt: skip
    default = SceneConfig()
    for item in a.scene:
        name, _, value = item.partition("=")
        if not isinstance(getattr(default, name, None), (int, float)) or not value:
            ap.error(f"--scene {item}: not FIELD=V with a numeric SceneConfig field")
        settings[name] = type(getattr(default, name))(float(value))
    cfg = SceneConfig(**settings)  # the same scene settings for every hand compared
    for spread in spreads:
        robot.SPREAD = spread  # before the scene derives the URDF (the cache key includes it)
        env = VMDNNScene(cfg)
        t0 = time.perf_counter()
        rates, reasons, per_trial = [], [], []
        for m in a.offsets:
            ok, why = 0, collections.Counter()
            for k, i in enumerate(idx):
                if k in infeasible:
                    why["the tutor found no plan"] += 1
                    continue
                cmds = plans[k].copy()
                cmds[105:] = cmds[lift]
                cmds[:, : len(ARM_JOINTS)] += ramp * dirs[k] * m
                env.reset(options={"spec": ts.specs[i]})
                for c in cmds:
                    env.step(c)
                verdict = judge(env)
                ok += verdict.success
                target = ts.specs[i].objects[ts.specs[i].target]
                per_trial.append({"index": i, "offset_deg": m, "success": bool(verdict.success), "reason": verdict.reason,
                                  "kind": target.kind, "orientation": target.orientation})  # fmt: skip
                if not verdict.success:
                    why[verdict.reason] += 1
            rates.append(100.0 * ok / len(idx))
            reasons.append(dict(why.most_common()))
            failed = ", ".join(f"{k} {n}" for k, n in reasons[-1].items()) or "none"
            print(f"spread {spread * 100:.1f} cm, arm off by up to {m:.1f} deg: {rates[-1]:.1f} % of {len(idx)}"
                  f" (failed: {failed})", flush=True)  # fmt: skip
        env.close()
        out["hands"][str(spread)] = {"success_pct": rates, "failures": reasons, "seconds": round(time.perf_counter() - t0, 1),
                                     "per_trial": per_trial}  # fmt: skip
    a.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
