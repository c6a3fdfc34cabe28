"""Open-loop fit of a trained run on every split's tutor trials: reading the scene, or closing the loop?

The network runs in sequence mode on the tutor's recorded images of each split (data/<split>, and
the pretrain split's single-object grasps) and its decoded arm command at the grasp (the grasp
phase's middle step, as in fit.json) is compared with the tutor's: the median |error| per arm
joint, the worst joint's median, and the share of trials whose worst joint is within 3.5° (the
perturbed tutor still succeeds in ~76 % of trials at 3.5–5°, docs/evaluation.md item 8). A held-out
split whose open-loop error is already far above TR's is misread from the tutor's own views; one
that matches TR open loop but fails closed loop drifts off its own views.

With `--blend` each two-object trial's error is split in two: the share `alpha` of the way from
the target's grasp pose to the other object's (the tutor's plan with the target swapped: IK for
every two-object trial, 137 s in all on runs/jr-cnn-slow) — an undecided network blends the two
reaches — and the residual once that share is removed (the pose misread at the right object).
Writes `<run>/open_loop_splits.json`.

    python bench/open_loop_splits.py runs/jrd-mstnn-slow [--data data] [--blend]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from vmdnn_cli.channels import ARM_JOINTS
from vmdnn_cli.dataset import load_trials
from vmdnn_cli.encoding import decode
from vmdnn_cli.spec import TrialSpec
from vmdnn_cli.timeline import PHASES
from vmdnn_cli.train_run import to_float_images
from vmdnn_cli.training import load_model

SETS = (("tr", "trial"), ("pretrain", "grasp"), ("obj", "trial"), ("sub", "trial"), ("objxsub", "trial"))
ARM = ARM_JOINTS
N_ARM = len(ARM)
GRASP_STEP = sum(PHASES["grasp"]) // 2 - 1  # 0-based: the grasp phase's middle step, as in fit.json
SLACK_DEG = 3.5


class ImageSet:
    """Images and commands, as `grasp_errors` reads them (a TrialSet's images edited by a probe)."""

    def __init__(self, images, commands):
        self.images, self.commands = images, commands

    def __len__(self):
        return len(self.images)


def worst_joint_summary(worst: np.ndarray) -> dict:
    """n, the worst arm joint's median |error| and the share within SLACK_DEG, as the JSON files hold them."""
    return {
        "n": len(worst),
        "worst_joint_deg_median": round(float(np.median(worst)), 2),
        "pc_within_slack": round(100 * float((worst < SLACK_DEG).mean()), 1),
    }


def grasp_errors(model, trials, batch_size: int = 20) -> np.ndarray:
    """(N, 7) signed arm-joint error (degrees) of the decoded command at the grasp step."""
    out = []
    with torch.no_grad():
        for i in range(0, len(trials), batch_size):
            log_probs = model(to_float_images(trials.images[i : i + batch_size], "cpu"))
            command = decode(log_probs.exp())[:, GRASP_STEP, :N_ARM]
            out.append(command - trials.commands[i : i + batch_size, GRASP_STEP, :N_ARM])
    return torch.cat(out).numpy()


def blend(errors: np.ndarray, trials, tutor) -> dict:
    """alpha (the share of the way to the other object's grasp pose) and the residual, per trial."""
    alphas, residuals = [], []
    for err, spec, commands in zip(errors, trials.specs, trials.commands.numpy()):
        swapped = TrialSpec(spec.split, spec.index, spec.seed, None, None, spec.objects,
                            notes={"target": 1 - spec.target})  # fmt: skip
        d = tutor.plan(swapped).commands[GRASP_STEP, :N_ARM] - commands[GRASP_STEP, :N_ARM]
        a = float(err @ d / (d @ d))
        alphas.append(a)
        residuals.append(float(np.abs(err - a * d).max()))
    alphas, residuals = np.array(alphas), np.array(residuals)
    return {
        "alpha_quantiles_10_25_50_75_90": [
            round(float(q), 2) for q in np.quantile(alphas, [0.1, 0.25, 0.5, 0.75, 0.9])
        ],
        "pc_went_other": round(100 * float((alphas > 0.5).mean()), 1),
        "pc_blended": round(100 * float(((alphas > 0.15) & (alphas <= 0.5)).mean()), 1),
        "residual_worst_joint_deg_median": round(float(np.median(residuals)), 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--data", type=Path, default=Path("data"))
    ap.add_argument("--blend", action="store_true", help="split the error into blend and residual")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model, _ = load_model(args.run / "model.pt")
    model.eval()
    out = {}
    print(f"{'set':15} {'n':>4} {'worst':>6} {'<3.5°':>6}  " + " ".join(f"{c[2:12]:>10}" for c in ARM))
    tutor = None
    if args.blend:
        from vmdnn_cli.tutor import Tutor

        tutor = Tutor()
    for split, kind in SETS:
        folder = args.data / split
        if not folder.is_dir():
            continue
        t0 = time.perf_counter()
        trials = load_trials(folder, kind=kind)
        err = grasp_errors(model, trials)
        worst = np.abs(err).max(axis=1)
        per_joint = np.median(np.abs(err), axis=0)
        name = f"{split}:{kind}"
        out[name] = {
            **worst_joint_summary(worst),
            "per_joint_deg_median": {c: round(float(v), 2) for c, v in zip(ARM, per_joint)},
            "seconds": round(time.perf_counter() - t0, 1),
        }
        print(
            f"{name:15} {len(err):4d} {np.median(worst):6.2f} {100 * (worst < SLACK_DEG).mean():5.1f}%  "
            + " ".join(f"{v:10.2f}" for v in per_joint)
        )
        if tutor is not None and kind == "trial":
            out[name]["blend"] = b = blend(err, trials, tutor)
            print(f"{'':15} alpha q10/25/50/75/90 {b['alpha_quantiles_10_25_50_75_90']}: went to the other "
                  f"{b['pc_went_other']} %, blended {b['pc_blended']} %; residual {b['residual_worst_joint_deg_median']}°")  # fmt: skip
    if tutor is not None:
        tutor.close()
    path = args.run / "open_loop_splits.json"
    path.write_text(json.dumps({"slack_deg": SLACK_DEG, "sets": out}, indent=1))
    print(f"wrote {path} (|error| in degrees of the arm command at the grasp, median over the trials)")


if __name__ == "__main__":
    main()
