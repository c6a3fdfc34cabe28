"""On-policy trials (DAgger, Ross et al. 2011): the trained network drives, the tutor's plan teaches.

A network trained on the tutor's images meets other images once its own commands move the head
and arm: the images of its own mistakes. Here the network drives the scene closed loop (blended
with the tutor's plan: the scene executes beta * plan + (1 - beta) * network) and the images it
produced are saved with the tutor's plan for the same configuration as the teaching signal, so
that a further training of the same run (`vmdnn train`, which picks up `<run>/onpolicy/` as it
picks up `<data>-perturbed/`) learns to give the tutor's commands from the views its own drift creates.

    summary = collect_on_policy("runs/mstnn-slow", data="data/tr", beta=0.5, workers=2)
    summary["written"], summary["network_success"]

Files: `<out>/trial_NNNN_o<K>.mcap` (default out: `<run>/onpolicy/`) (K = `iteration`), the collected trials' contract: images and
state from the rollout, commands = the tutor's plan, `info.source == "network-on-policy"`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from vmdnn_cli.dataset import load_trials
from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.evaluate import check_checkpoint
from vmdnn_cli.rollout import RolloutPool, RolloutResult, RolloutTask
from vmdnn_cli.training import CHECKPOINT, load_checkpoint

ONPOLICY = "onpolicy"  # <run>/onpolicy/: the run's own on-policy trials, picked up by its training
from vmdnn_cli.trial_log import Trial, write_trial


def collect_on_policy(
    run_dir: str | Path,
    data: str | Path = "data/tr",
    out: str | Path | None = None,
    beta: float = 0.5,
    iteration: int = 1,
    trials: int | None = None,
    workers: int = 2,
    on_progress: Callable[[int, int, RolloutResult], None] | None = None,
    kind: str = "trial",
) -> dict:
    """Roll the run's checkpoint out on every trial of `data` (guided by its plan), write the trials.

    `kind` "grasp" rolls out a pretrain folder's single-object grasps (the rehearsed ones, for DAgger
    over the whole training set); their files are `grasp_NNNN_o<K>.mcap` beside the trials'.
    """
    if not 0 <= beta < 1:
        raise VMDNNError(f"--beta must be in [0, 1), got {beta}")
    if iteration < 1:
        raise VMDNNError(f"--iteration must be >= 1, got {iteration}")
    t0 = time.perf_counter()
    run_dir = Path(run_dir)
    condition = load_checkpoint(run_dir / CHECKPOINT).get("condition")  # one-line error if missing
    ckpt, _ = check_checkpoint(run_dir, condition)
    ts = load_trials(data, kind=kind)
    n = len(ts) if trials is None else min(trials, len(ts))
    data = Path(data)
    out = Path(out) if out is not None else run_dir / ONPOLICY
    out.mkdir(parents=True, exist_ok=True)
    tasks = [RolloutTask(str(ckpt), ts.specs[i], record=True, guide=ts.commands[i].double().numpy(), beta=beta)
             for i in range(n)]  # fmt: skip
    with RolloutPool(workers) as pool:
        results = pool.run(tasks, on_progress)
    ok = 0
    for i, r in enumerate(results):
        rec = r.trial
        trial = Trial(
            spec=r.spec,
            images=rec.images,
            state=rec.state,
            commands=ts.commands[i].numpy(),  # the teaching signal: the tutor's plan
            phases=rec.phases,
            tutor_success=bool(r.verdict.success),  # how the blended run ended
            step_seconds=rec.step_seconds,
            info={
                "source": "network-on-policy",
                "checkpoint": str(ckpt),
                "condition": condition,
                "beta": beta,
                "iteration": iteration,
                "judge": r.verdict.to_dict(),
            },
        )
        write_trial(out / f"{ts.names[i]}_o{iteration}.mcap", trial)
        ok += bool(r.verdict.success)
    return {"folder": str(out), "written": n, "network_success": ok / n if n else None, "beta": beta,
            "wall_seconds": round(time.perf_counter() - t0, 1)}  # fmt: skip
