"""DAgger rounds for a trained run: roll the network out, teach it the tutor's plan, train on.

A network trained on the tutor's images meets other images in closed loop, once its own commands
move the head and the arm (the compounding error of behaviour cloning). A round of DAgger (Ross,
Gordon & Bagnell 2011) rolls the current network out on every TR configuration
(`on_policy.collect_on_policy`: `<run>/onpolicy/trial_NNNN_o<K>.mcap`; with `DaggerConfig.grasps`
also on the rehearsed grasps: `grasp_NNNN_o<K>.mcap`), keeps its images with the
tutor's plan as the teaching signal, and trains the same run for more epochs on the trials plus all
executions collected so far (`train_run.prepare_training` picks up `<run>/onpolicy/`).

    state = run_dagger("mstnn-slow", DaggerConfig(rounds=3))    # after `vmdnn train -c mstnn-slow`
    [r["rollout_success"] for r in state["rounds"]]              # how the blended rollouts ended

`<run>/dagger.json` records each round (beta, rollout success, epochs, seconds, fit) as it ends;
a rerun skips finished rounds and resumes an interrupted one (its training continues from the
checkpoint), and more `rounds` extend a finished run.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.evaluate import check_checkpoint
from vmdnn_cli.model_config import get_condition
from vmdnn_cli.on_policy import collect_on_policy
from vmdnn_cli.train_config import DaggerConfig
from vmdnn_cli.train_run import (
    PRETRAIN_RUNS,
    RUNS,
    TRAIN_DATA,
    prepare_training,
    recipe_of,
    rehearsal_kind,
    run_training,
)
from vmdnn_cli.training import write_json_atomic

STATE = "dagger.json"
FIT_KEYS = ("joint_err_deg", "joint_err_deg_p95", "grasp_pose_err_deg", "grasp_err", "foveation_err")
# on_progress(stage, done, total, info): stage is "round K rollouts" or "round K train"
OnProgress = Callable[[str, int, int, str], None]


def _load_state(path: Path, condition: str, cfg: DaggerConfig, base_epoch: int) -> dict:
    if not path.exists():
        return {"condition": condition, "config": cfg.to_dict(), "base_epoch": base_epoch, "rounds": []}
    try:
        state = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise VMDNNError(f"{path}: not readable JSON ({e.msg}); delete it to start the rounds over") from None
    done = state.get("config", {})
    for key in ("epochs_per_round", "beta_first", "beta_later"):
        if done.get(key) != getattr(cfg, key):
            raise VMDNNError(
                f"{path}: its rounds ran with {key} = {done.get(key)}, not {getattr(cfg, key)}; "
                "use the same settings, or train another --run"
            )
    if state.get("condition") != condition:
        raise VMDNNError(f"{path}: rounds of condition '{state.get('condition')}', not '{condition}'")
    state["config"] = cfg.to_dict()
    return state


def run_dagger(
    condition: str,
    cfg: DaggerConfig | None = None,
    run_dir: str | Path | None = None,
    data: str | Path = TRAIN_DATA,
    trials: int | None = None,
    seed: int = 0,
    workers: int = 2,
    pretrain_runs: str | Path = PRETRAIN_RUNS,
    on_progress: OnProgress | None = None,
) -> dict:
    """Run the rounds of `cfg` (default: DaggerConfig()) not yet done on the trained run; returns the
    state of `<run>/dagger.json`."""
    get_condition(condition)  # one-line error for an unknown condition
    cfg = cfg if cfg is not None else DaggerConfig()
    report = on_progress or (lambda *a: None)
    run_dir = Path(run_dir) if run_dir is not None else RUNS / condition
    _, ckpt = check_checkpoint(run_dir, condition)  # one-line error: missing, foreign, not trained
    path = run_dir / STATE
    state = _load_state(path, condition, cfg, int(ckpt.get("epoch", 0)))
    rounds = state["rounds"]
    recipe = recipe_of(run_dir)  # the rounds train on with the run's own recipe (jitter, rehearsal, ...)
    for k in range(1, cfg.rounds + 1):
        rec = rounds[k - 1] if len(rounds) >= k else None
        if rec and rec.get("trained"):
            continue
        if rec is None:  # rollouts of the network as it is now, written to <run>/onpolicy/*_o<k>.mcap
            label = f"round {k} rollouts"
            s = collect_on_policy(
                run_dir, data, beta=cfg.beta(k), iteration=k, trials=trials, workers=workers,
                on_progress=lambda d, n, r, label=label: report(label, d, n, ""),
            )  # fmt: skip
            rec = {"round": k, "beta": cfg.beta(k), "rollouts": s["written"],
                   "rollout_success": s["network_success"], "rollout_seconds": s["wall_seconds"]}  # fmt: skip
            if cfg.grasps and str(recipe.get("rehearse", "none")).lower() != "none":
                label = f"round {k} grasp rollouts"
                g = collect_on_policy(
                    run_dir, recipe["rehearse"], beta=cfg.beta(k), iteration=k, trials=trials,
                    workers=workers, kind=rehearsal_kind(recipe["rehearse"]),
                    on_progress=lambda d, n, r, label=label: report(label, d, n, ""),
                )  # fmt: skip
                rec.update(grasp_rollouts=g["written"], grasp_rollout_success=g["network_success"],
                           grasp_rollout_seconds=g["wall_seconds"])  # fmt: skip
            rounds.append(rec)
            write_json_atomic(state, path)
        target = state["base_epoch"] + k * cfg.epochs_per_round
        t0 = time.perf_counter()
        job = prepare_training(condition, data=data, out=run_dir, epochs=target, seed=seed,
                               pretrain_runs=pretrain_runs, **recipe)  # fmt: skip
        label = f"round {k} train"
        r = run_training(job, on_progress=lambda st, e, n, rec_, label=label: report(label, e, n, ""))
        rec.update(trained=True, epoch=r.train.epoch, train_seconds=round(time.perf_counter() - t0, 1),
                   alternates=int(job.alternates[1].numel()) if job.alternates is not None else 0,
                   fit={**{key: r.fit.get(key) for key in FIT_KEYS},
                        "reach_joint_err_deg": r.fit["joint_err_deg_by_phase"].get("reach")})  # fmt: skip
        write_json_atomic(state, path)
    return state
