"""How strong the paper's weight decay is under Adam: the coupled L2 term's shrink against SGD's.

    python bench/adam_decay.py runs/mstnn-slow [runs/other ...]

The paper (eq. 6-8) updates w <- w - eta (dE/dw + 0.0005 w) after every trial with eta = 0.01, so
each kernel and weight shrinks by eta x 0.0005 = 5e-6 a trial, 1e-3 an epoch of 200 trials. The
default recipe adds the same 0.0005 w to the gradient but Adam divides each parameter's gradient
by its running RMS, sqrt(v); the L2 part then moves w by about lr x 0.0005 / sqrt(v) of itself an
update. This reads v from a checkpoint's optimizer state (the last update's) and prints, over the
kernels and weights, that effective decay per unit of learning rate (0.0005 / sqrt(v), quantiles;
for a run trained with `--decoupled-decay D`, D itself), the shrink an epoch it gives at the
checkpoint's learning rate and updates an epoch, and the decoupled decay (`vmdnn train
--decoupled-decay D`) that would shrink as much as the paper an epoch.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from vmdnn_cli.training import load_checkpoint

PAPER_SHRINK_PER_EPOCH = 0.01 * 0.0005 * 200  # eta x decay x updates an epoch (one a trial)


def decay_of(run: Path, updates: int = 30) -> dict:
    ckpt = load_checkpoint(run / "model.pt" if run.is_dir() else run)
    opt, cfg = ckpt["optimizer"], ckpt.get("train_config", {})
    if cfg.get("optimizer", "adam") != "adam":
        raise SystemExit(f"{run}: trained with {cfg.get('optimizer')}, not Adam")
    group = next(g for g in opt["param_groups"] if g.get("name") == "kernels_and_weights")
    beta2, eps, lr = group["betas"][1], group["eps"], group["lr"]
    rms = []
    for i in group["params"]:
        state = opt["state"].get(i)
        if state is None:
            continue
        step = float(state["step"])
        rms.append((state["exp_avg_sq"] / (1 - beta2**step)).sqrt().flatten() + eps)
    rms = torch.cat(rms)
    decoupled = cfg.get("decoupled_decay", 0.0)
    # shrink of w per update, per unit of lr: AdamW's D exactly, or the L2 term through Adam's RMS
    per_lr = torch.full_like(rms, decoupled) if decoupled > 0 else cfg.get("weight_decay", 0.0005) / rms
    q = torch.quantile(per_lr.double(), torch.tensor([0.1, 0.5, 0.9], dtype=torch.float64)).tolist()
    return {
        "epoch": ckpt["epoch"],
        "lr": lr,
        "decoupled": decoupled > 0,
        "decay_per_lr": {"p10": q[0], "median": q[1], "p90": q[2]},
        "shrink_per_epoch_median": lr * q[1] * updates,
        "decoupled_for_paper_at_this_lr": PAPER_SHRINK_PER_EPOCH / (lr * updates),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--updates", type=int, default=30, help="updates an epoch (295 trials / batch 10: 30)")
    args = ap.parse_args()
    for run in args.runs:
        d = decay_of(run, args.updates)
        c = d["decay_per_lr"]
        how = f"decoupled decay {c['median']:g}" if d["decoupled"] else "coupled L2 under Adam"
        print(
            f"{run} (epoch {d['epoch']}, lr {d['lr']:.2e}): {how} shrinks w by lr x "
            f"{c['median']:.2e} an update (p10 {c['p10']:.2e}, p90 {c['p90']:.2e}), "
            f"{d['shrink_per_epoch_median']:.1e} an epoch at {args.updates} updates; the paper's SGD "
            f"{PAPER_SHRINK_PER_EPOCH:.0e} ({PAPER_SHRINK_PER_EPOCH / d['shrink_per_epoch_median']:.0f}x); "
            f"--decoupled-decay {d['decoupled_for_paper_at_this_lr']:.3f} matches it at this lr"
        )


if __name__ == "__main__":
    main()
