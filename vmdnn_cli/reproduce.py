"""`vmdnn reproduce`: the whole study in one resumable chain, ending in a results page.

    collect (all splits) -> pretrain x4 -> train x4 -> eval x4 -> occlude -> analyze -> results page
    (Table 1, Table 2, Fig. 3 beside the paper's numbers, the figures, the machine)

The default chain is the recipe docs/results.md measures. Two stages that are not in the paper and
did not help the current scene and hand are off by default and can be put back: perturbed TR
executions (`perturbed=N`, `vmdnn reproduce --perturbed N`; the eighteenth session, docs/experiments.md)
and DAgger rounds between train and eval (`dagger=DaggerConfig(rounds=K)`, `--dagger-rounds K`;
three seeds of mstnn-slow, the twenty-first session: no split gained, 45 minutes a condition).

Two named plans: `FULL` (the paper's scale; data/, runs/, docs/results.md; hours on a 2-core CPU)
and `QUICK` (the same chain at a small scale in a few minutes; data/quick/, runs/quick/,
runs/quick/results.md). Every stage is skipped when `<runs>/reproduce.json` records it as done with
the same settings (the default training recipe's included); the stages themselves resume too
(collect skips complete files, training continues from its checkpoint), so an interrupted
reproduction goes on where it stopped. A checkpoint trained with other recipe settings (an older
default's) is refused, not continued under the new ones.

    >>> state = reproduce(QUICK, on_progress=print)
    >>> state["stages"]["eval:mstnn-slow"]["seconds"]
"""

from __future__ import annotations

import json
import platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.model_config import CONDITIONS, DEFAULT_UNITS
from vmdnn_cli.provenance import cpu, package_versions
from vmdnn_cli.results_page import write_results_page
from vmdnn_cli.train_config import TRAIN_CONFIGS, DaggerConfig
from vmdnn_cli.train_run import RESUME_FREE
from vmdnn_cli.training import cpu_cores, write_json_atomic

# on_progress(stage, done, total, info): one call per unit of work (trial, epoch, rollout, panel)
OnProgress = Callable[[str, int, int, str], None]
STATE = "reproduce.json"


@dataclass(frozen=True)
class ReproducePlan:
    name: str
    data: Path = Path("data")
    runs: Path = Path("runs")
    results: Path = Path("docs/results.md")
    collect_trials: dict = field(
        default_factory=lambda: {s: None for s in ("tr", "layouts", "pretrain", "obj", "sub", "objxsub")}
    )
    """split -> first N configurations (None: the whole split; pretrain: N grasps and N clips)."""
    perturbed: int = 0
    """Perturbed executions of each TR trial (`vmdnn collect --perturbed`; 0: none, the measured default)."""
    pretrain_epochs: int | None = None  # None: pretraining's defaults
    train_epochs: int | None = None  # None: the default recipe's
    dagger: DaggerConfig = field(default_factory=lambda: DaggerConfig(rounds=0))
    """DAgger rounds on each trained run before it is evaluated (`vmdnn dagger`; rounds=0: none, the
    measured default)."""
    eval_trials: int | None = None  # None: 200 / 60 / 200 / 60
    occlusion_times: tuple[int, ...] = (51, 55, 61, 66, 86)
    occlusion_trials: int | None = None  # None: 80 TR, 60 OBJxSUB
    analyze_trials: int | None = None
    conditions: tuple[str, ...] = tuple(CONDITIONS)
    workers: int = 2
    seed: int = 0

    def key(self) -> dict:
        """The settings a finished stage is checked against (paths and workers do not change results)."""
        d = asdict(self)
        for k in ("name", "workers", "results"):
            d.pop(k)
        # the training recipe the stages run with, so a changed default does not pass for done
        recipe = TRAIN_CONFIGS["default"].to_dict()
        d["train_recipe"] = {k: v for k, v in recipe.items()
                             if k not in RESUME_FREE and not (k in LATER_OFF and v == LATER_OFF[k])}  # fmt: skip
        d["units"] = DEFAULT_UNITS  # the network size pretrain and train build
        return json.loads(json.dumps(d, default=str))


# training settings added after the plan key held the recipe: off, they leave the key as it was, so
# a reproduction written before them still passes for done
LATER_OFF = {"decoupled_decay": 0.0}

FULL = ReproducePlan(name="full")
QUICK = ReproducePlan(
    name="quick",
    data=Path("data/quick"),
    runs=Path("runs/quick"),
    results=Path("runs/quick/results.md"),
    collect_trials={"tr": 16, "layouts": 4, "pretrain": 8, "obj": 4, "sub": 8, "objxsub": 4},
    pretrain_epochs=5,
    train_epochs=20,
    dagger=DaggerConfig(rounds=0, epochs_per_round=5),  # `--dagger-rounds K`: K rounds of 5 epochs
    eval_trials=4,
    occlusion_times=(66, 86),
    occlusion_trials=4,
    analyze_trials=16,
)
PLANS = {"full": FULL, "quick": QUICK}


def get_plan(name: str, dagger_rounds: int | None = None, **overrides) -> ReproducePlan:
    """A named plan with some settings replaced (None: the plan's); `dagger_rounds` replaces the
    number of DAgger rounds only, keeping the plan's epochs per round and betas."""
    if name not in PLANS:
        raise VMDNNError(f"unknown reproduction plan '{name}'; choose one of {', '.join(PLANS)}")
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if "workers" in overrides and overrides["workers"] < 1:
        raise VMDNNError(f"--workers must be at least 1, got {overrides['workers']}")
    if overrides.get("perturbed", 0) < 0:
        raise VMDNNError(f"--perturbed must be 0 or more, got {overrides['perturbed']}")
    if dagger_rounds is not None:
        if dagger_rounds < 0:
            raise VMDNNError(f"--dagger-rounds must be 0 or more, got {dagger_rounds}")
        overrides["dagger"] = replace(PLANS[name].dagger, rounds=dagger_rounds)
    for k in ("data", "runs", "results"):
        if k in overrides:
            overrides[k] = Path(overrides[k])
    return replace(PLANS[name], **overrides)


def stages(plan: ReproducePlan) -> list[str]:
    """The stage names in the order they run."""
    names = [f"collect:{s}" for s in plan.collect_trials] + (
        ["collect:tr-perturbed"] if plan.perturbed else []
    )
    names += [f"pretrain:{c}" for c in plan.conditions]
    names += [f"train:{c}" for c in plan.conditions]
    names += [f"dagger:{c}" for c in plan.conditions] if plan.dagger.rounds else []
    names += [f"eval:{c}" for c in plan.conditions]
    names += ["occlude"]
    analysed = "mstnn-slow" if "mstnn-slow" in plan.conditions else plan.conditions[0]  # Fig. 4/5's condition
    return names + [f"analyze:{analysed}", "results"]


def _load_state(path: Path, plan: ReproducePlan) -> dict:
    if path.exists():
        try:
            state = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise VMDNNError(
                f"{path}: not readable JSON ({e.msg}); delete it to start the stages over"
            ) from None
        if state.get("plan") == plan.key():
            return state
    return {"plan": plan.key(), "name": plan.name, "stages": {}}


def _save_state(state: dict, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(state, path)


def machine() -> dict:
    versions = package_versions()
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_cores": cpu_cores(),
        "python": versions.pop("python"),
        "torch": versions["torch"],
        "versions": versions,  # the packages that decide a result's bits (provenance.PACKAGES)
        "cpu": cpu(),  # and the processor: its model and NumPy's SIMD extensions
    }


def _run_stage(name: str, plan: ReproducePlan, report: OnProgress, state: dict) -> dict:
    """Run one stage; returns what the state file records about it (besides the wall time)."""
    kind, _, arg = name.partition(":")
    data, runs = plan.data, plan.runs
    if kind == "collect":
        from vmdnn_cli.collect import CollectConfig, collect

        split, perturbed = (
            (arg.removesuffix("-perturbed"), plan.perturbed) if arg.endswith("-perturbed") else (arg, 0)
        )
        trials = plan.collect_trials.get(split)
        cfg = CollectConfig(split=split, trials=trials, out=data, seed=plan.seed, workers=plan.workers,
                            perturbed=perturbed)  # fmt: skip
        s = collect(cfg, on_progress=lambda r, done, total: report(name, done, total, r["name"]))
        return {"written": s.written, "skipped": s.skipped, "tutor_ok": s.tutor_ok,
                "tutor_success_rate": s.tutor_success_rate if s.written else None}  # fmt: skip
    if kind == "pretrain":
        from vmdnn_cli.pretraining import pretrain

        r = pretrain(arg, data=data / "pretrain", out=runs / "pretrain", epochs=plan.pretrain_epochs,
                     seed=plan.seed, on_progress=lambda st, e, n, rec: report(f"{name} {st}", e, n, ""))  # fmt: skip
        return {"checkpoint": str(r.grasp.checkpoint)}
    if kind == "train":
        from vmdnn_cli.train_run import prepare_training, run_training

        job = prepare_training(arg, data=data / "tr", out=runs / arg, epochs=plan.train_epochs, seed=plan.seed,
                               pretrain_runs=runs / "pretrain")  # fmt: skip
        if job.changed:  # a run left by another recipe (an older default, a hand-run option) is not resumed
            raise VMDNNError(
                f"{job.out / 'model.pt'} was trained with {job.changed}: not this reproduction's recipe; "
                f"move {job.out} away (or give --runs DIR) to train it afresh"
            )
        r = run_training(job, on_progress=lambda st, e, n, rec: report(name, e, n, ""))
        return {
            "fit": {k: r.fit[k] for k in ("joint_err_deg", "joint_err_deg_p95", "grasp_err", "foveation_err")}
        }
    if kind == "dagger":
        from vmdnn_cli.dagger import run_dagger

        r = run_dagger(arg, plan.dagger, run_dir=runs / arg, data=data / "tr", seed=plan.seed, workers=plan.workers,
                       pretrain_runs=runs / "pretrain", on_progress=lambda st, d, n, i: report(f"{name} {st}", d, n, i))  # fmt: skip
        return {"rounds": [{k: x.get(k) for k in ("round", "beta", "rollout_success", "epoch")} for x in r["rounds"]]}
    if kind == "eval":
        from vmdnn_cli.evaluate import evaluate

        r = evaluate(run_dir=runs / arg, condition=arg, trials=plan.eval_trials, seed=plan.seed,
                     workers=plan.workers, on_progress=lambda d, n, res: report(name, d, n, ""))  # fmt: skip
        return {"pc_success": {s: a["pc_success"] for s, a in r["aggregated"].items()}}
    if kind == "occlude":
        from vmdnn_cli.occlusion import occlude

        r = occlude(times=plan.occlusion_times, conditions="all", runs_root=runs,
                    trials=plan.occlusion_trials, seed=plan.seed, workers=plan.workers,
                    on_progress=lambda d, n, res: report(name, d, n, ""))  # fmt: skip
        return {"files": r["files"]}
    if kind == "analyze":
        from vmdnn_cli.analysis import analyze

        r = analyze(arg, data=data / "tr", runs=runs, trials=plan.analyze_trials, seed=plan.seed,
                    on_progress=lambda d, n, what: report(name, d, n, what))  # fmt: skip
        return {"files": [str(f) for f in r.get("files", [])]}
    if kind == "results":
        return {"files": [str(f) for f in write_results_page(plan, state)]}
    raise VMDNNError(f"unknown stage '{name}'")


def write_page(plan: ReproducePlan) -> list[Path]:
    """Only the results page, from whatever the stages have written so far (missing parts say so)."""
    state = _load_state(plan.runs / STATE, plan)
    state["machine"] = machine()
    return write_results_page(plan, state, page_only=True)


def reproduce(
    plan: ReproducePlan,
    on_progress: OnProgress | None = None,
    on_stage: Callable[[str, str], None] | None = None,
) -> dict:
    """Run every stage of `plan` not yet done; returns the state (stages with wall seconds and results).

    on_stage(name, "skip" | "start" | "done") frames each stage; on_progress reports within one.
    """
    report = on_progress or (lambda *a: None)
    state_path = plan.runs / STATE
    state = _load_state(state_path, plan)
    state["machine"] = machine()
    t_all = time.perf_counter()
    for name in stages(plan):
        done = state["stages"].get(name)
        if done and done.get("done") and name != "results":
            if on_stage:
                on_stage(name, "skip")
            continue
        if on_stage:
            on_stage(name, "start")
        t0 = time.perf_counter()
        record = _run_stage(name, plan, report, state)
        state["stages"][name] = {"done": True, "seconds": round(time.perf_counter() - t0, 1), **record}
        _save_state(state, state_path)
        if on_stage:
            on_stage(name, "done")
    state["wall_seconds_this_run"] = round(time.perf_counter() - t_all, 1)
    _save_state(state, state_path)
    return state
