"""`vmdnn collect`: the tutor performs a split's trials in the scene; each becomes one MCAP file.

Files are `<out>/<split>/<kind>_NNNN.mcap` (kind: trial, grasp or gesture, see TrialSpec.kind),
written atomically by trial_log; complete files are skipped, so an interrupted run resumes.
Worker processes each own one scene and one tutor. With `perturbed=K` the split's trials are instead
performed K times each with the plan executed a little off (perturb.py), into
`<out>/<split>-perturbed/trial_NNNN_pK.mcap`; the teaching commands stay the clean plan.

    summary = collect(CollectConfig(split="tr", trials=10, workers=2))
    summary.written, summary.tutor_success_rate
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vmdnn_cli import robot
from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.judge import Verdict, judge
from vmdnn_cli.perturb import Perturbation, draw_perturbation
from vmdnn_cli.scene import HOME, VMDNNScene
from vmdnn_cli.scene_config import SceneConfig
from vmdnn_cli.spec import TrialSpec
from vmdnn_cli.splits import check_split, make_split
from vmdnn_cli.timeline import N_STEPS, PHASES
from vmdnn_cli.trial_log import Trial, is_complete, write_trial
from vmdnn_cli.tutor import TILTS

GESTURE_STEPS = PHASES["gesture"][1]  # a pretrain gesture clip: the gesture window only


@dataclass(frozen=True)
class CollectConfig:
    split: str = "tr"
    trials: int | None = None  # the first N configurations; None: the whole split
    out: Path = Path("data")
    seed: int = 0
    workers: int = 2
    perturbed: int = 0  # >0: this many perturbed executions of each trial, in <out>/<split>-perturbed
    gaze_delay: float = 0.0  # with perturbed: chance a perturbation also starts the head's turn late
    tutor_retries: int = 3  # a plan the judge fails is replanned without its grasp tilt this many times


@dataclass
class CollectSummary:
    split: str
    folder: Path
    written: int = 0
    skipped: int = 0
    tutor_ok: int = 0  # among the written
    wall_seconds: float = 0.0
    failures: list[dict] = field(default_factory=list)
    retried: list[dict] = field(default_factory=list)  # {"name", "skipped_tilts"}: replanned after a failed rehearsal

    @property
    def tutor_success_rate(self) -> float:
        return self.tutor_ok / self.written if self.written else float("nan")


def _execute(env: VMDNNScene, spec: TrialSpec, commands: np.ndarray) -> tuple[list, list, Verdict | None]:
    """The commands through `env.step()` from the spec's reset: (frames, states, the judge's verdict)."""
    _, info = env.reset(options={"spec": spec})
    images, states = [], []
    for command in commands:
        images.append(info["frame"])
        states.append(info["state"])
        _, _, _, _, info = env.step(command)
    return images, states, None if spec.kind == "gesture" else judge(env)


def _kept_plan(env: VMDNNScene, tutor, spec: TrialSpec, retries: int) -> tuple:
    """(plan, tilts skipped, its clean execution or None): the tutor's plan; with `retries`, the
    first of the replanned ones (each without the grasp tilts that failed before) that the judge
    passes, else the first plan."""
    plan, skipped = tutor.plan(spec), []
    if not retries:
        return plan, [], None
    first = None
    while True:
        run = _execute(env, spec, plan.commands)
        if run[2].success:
            return plan, skipped, run
        first = first or (plan, [], run)
        if len(skipped) >= min(retries, len(TILTS) - 1):
            return first
        skipped = [*skipped, plan.info["tilt"]]
        plan = tutor.plan(spec, skip_tilts=tuple(skipped))


def run_tutor_trial(
    env: VMDNNScene, tutor, spec: TrialSpec, perturbation: Perturbation | None = None, retries: int = 0
) -> Trial:
    """One tutored trial through `env.step()`, recorded as the network will see it.

    With a `perturbation` the scene executes `perturbation.apply(plan)`; the recorded commands (the
    teaching signal) are still the plan's. With `retries` a plan the judge fails is replanned
    without its grasp tilt, up to that many times (the tutor rehearses in the scene, as its
    privileged state allows); the first plan that succeeds is kept, else the first one. A perturbed
    execution keeps the plan its clean execution would have kept (found by clean executions first)."""
    if spec.kind == "gesture":
        commands = np.tile(HOME, (GESTURE_STEPS, 1))
        phases, plan_info, feasible = ["gesture"] * GESTURE_STEPS, {}, True
        images, states, _ = _execute(env, spec, commands)
        success, verdict = True, {}
    else:
        plan, skipped, run = _kept_plan(env, tutor, spec, retries)
        if run is None or perturbation is not None:
            run = _execute(env, spec, plan.commands if perturbation is None else perturbation.apply(plan.commands))
        images, states, v = run
        commands, phases, feasible = plan.commands, plan.phases, plan.feasible
        plan_info = {**plan.info, **({"skipped_tilts": skipped} if skipped else {})}
        success, verdict = v.success, v.to_dict()
    return Trial(
        spec=spec,
        images=np.stack(images),
        state=np.asarray(states, np.float32),
        commands=np.asarray(commands, np.float32),
        phases=list(phases),
        tutor_success=bool(success),
        step_seconds=env.cfg.step_seconds,
        info={"source": "tutor" if perturbation is None else "tutor-perturbed", "judge": verdict,
              "plan": plan_info, "plan_feasible": bool(feasible), "hand_spread_m": robot.SPREAD,
              **({} if perturbation is None else {"perturbation": perturbation.to_dict()})},
    )  # fmt: skip


# ---------------------------------------------------------------- worker processes
_worker: dict = {}


def _init_worker() -> None:
    from vmdnn_cli.tutor import Tutor

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _worker["env"] = VMDNNScene(SceneConfig())
    _worker["tutor"] = Tutor()


def _do_one(job: tuple[TrialSpec, str, int, float, int]) -> dict:
    spec, path, variant, gaze_delay, retries = job
    t0 = time.perf_counter()
    perturbation = None
    if variant:  # seeded by the trial and the variant: a rerun redraws the same perturbation
        rng = np.random.default_rng([spec.seed, spec.index, variant, 7])
        perturbation = draw_perturbation(rng, N_STEPS, gaze_delay_chance=gaze_delay)
    trial = run_tutor_trial(_worker["env"], _worker["tutor"], spec, perturbation, retries)
    write_trial(path, trial)
    verdict = trial.info["judge"]
    return {"name": Path(path).name, "success": trial.tutor_success, "reason": verdict.get("reason", "ok"),
            "skipped_tilts": trial.info["plan"].get("skipped_tilts", []), "seconds": time.perf_counter() - t0}  # fmt: skip


def _writable(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / ".write_test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise VMDNNError(f"cannot write to {folder}: {e.strerror or e}") from e


def collect(cfg: CollectConfig, on_progress: Callable[[dict, int, int], None] | None = None,
            on_start: Callable[[int, int], None] | None = None) -> CollectSummary:  # fmt: skip
    """Write the split's trials; returns counts, tutor success and wall time.

    on_start(n_todo, n_skipped) is called once, on_progress(result, done, n_todo) per trial.
    """
    check_split(cfg.split)
    if cfg.trials is not None and cfg.trials < 1:
        raise VMDNNError(f"--trials must be a positive number, got {cfg.trials}")
    if cfg.workers < 1:
        raise VMDNNError(f"--workers must be at least 1, got {cfg.workers}")
    if cfg.perturbed < 0:
        raise VMDNNError(f"--perturbed must be 0 or more, got {cfg.perturbed}")
    if not 0 <= cfg.gaze_delay <= 1:
        raise VMDNNError(f"--gaze-delay must be a chance in 0..1, got {cfg.gaze_delay}")
    if cfg.tutor_retries < 0:
        raise VMDNNError(f"--tutor-retries must be 0 or more, got {cfg.tutor_retries}")
    if cfg.gaze_delay and not cfg.perturbed:
        raise VMDNNError("--gaze-delay applies to perturbed executions: give --perturbed K too")
    folder = Path(cfg.out) / (f"{cfg.split}-perturbed" if cfg.perturbed else cfg.split)
    _writable(folder)
    t0 = time.perf_counter()
    specs = make_split(cfg.split, cfg.seed, cfg.trials)
    if cfg.perturbed:
        specs = [s for s in specs if s.kind != "gesture"]  # a clip watched from home has no plan to perturb
        jobs = [
            (s, str(folder / f"{s.name}_p{k}.mcap"), k, cfg.gaze_delay, cfg.tutor_retries)
            for s in specs
            for k in range(1, cfg.perturbed + 1)
        ]
    else:
        jobs = [(s, str(folder / f"{s.name}.mcap"), 0, 0.0, cfg.tutor_retries) for s in specs]
    todo = [j for j in jobs if not is_complete(j[1])]
    summary = CollectSummary(cfg.split, folder, skipped=len(jobs) - len(todo))
    if on_start:
        on_start(len(todo), summary.skipped)
    n_workers = min(cfg.workers, max(1, len(todo)))

    def record(result: dict, done: int) -> None:
        summary.written += 1
        summary.tutor_ok += bool(result["success"])
        if not result["success"]:
            summary.failures.append(result)
        if result["skipped_tilts"]:
            summary.retried.append({"name": result["name"], "skipped_tilts": result["skipped_tilts"]})
        if on_progress:
            on_progress(result, done, len(todo))

    if n_workers == 1:
        _init_worker()
        try:
            for done, job in enumerate(todo, 1):
                record(_do_one(job), done)
        finally:
            _worker["env"].close()
            _worker["tutor"].close()
    elif todo:
        ctx = mp.get_context("spawn")  # PyBullet clients do not survive fork
        with ctx.Pool(n_workers, initializer=_init_worker) as pool:
            for done, result in enumerate(pool.imap_unordered(_do_one, todo), 1):
                record(result, done)
    summary.wall_seconds = time.perf_counter() - t0
    return summary
