"""Closed-loop rollouts of a trained VMDNN in the PyBullet scene (eval and occlude share them).

Many scenes step together, one PyBullet client each, so that the network runs one batched
`VMDNN.step` for all of them per model step:

    image of every scene -> (B, 1, 48, 64) in [-1, 1] -> model.step -> decode (expected value of
    each softmax group) -> channels.clip -> env.step(command) in every scene -> next image

`occlude_from=T` gives the network a blank input (zeros, §IV-C) from the 1-based step T to the
end; the scene and its camera go on unchanged. Success and confusion come from `judge.judge`
(physics), never from the network's outputs. `RolloutPool` spreads batches over spawn worker
processes (each loads a checkpoint once and keeps its scenes); with `workers=1` everything runs
in this process.

    with RolloutPool(workers=2) as pool:
        results = pool.run([RolloutTask("runs/mstnn-slow/model.pt", spec) for spec in specs])
    results[0].verdict.success, results[0].seconds

A recorded rollout (`record=True`) keeps a `trial_log.Trial`: the camera images (what the scene
showed; under occlusion the network got zeros instead, see `info["occluded_from"]`), measured
state, executed commands, phases, and every layer's activations (V_F, V_S, PFC, M_S, M_F, M_O).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Self

import numpy as np
import torch

from vmdnn_cli import channels, robot
from vmdnn_cli.encoding import decode
from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.judge import Verdict, judge
from vmdnn_cli.model import VMDNN
from vmdnn_cli.rollout_journal import RolloutJournal
from vmdnn_cli.scene import VMDNNScene
from vmdnn_cli.scene_config import SceneConfig
from vmdnn_cli.spec import TrialSpec
from vmdnn_cli.timeline import N_STEPS, phase_names
from vmdnn_cli.trial_log import Trial

BATCH_SIZE = 8  # scenes stepped together per process; the model always runs on this many rows
LAYERS = {
    "v_f": "V_F",
    "v_s": "V_S",
    "pfc": "PFC",
    "m_s": "M_S",
    "m_f": "M_F",
    "m_o": "M_O",
}  # model -> log name


@dataclass(frozen=True)
class RolloutTask:
    checkpoint: str  # path of a model.pt (vmdnn checkpoint)
    spec: TrialSpec
    occlude_from: int | None = None  # 1-based step from which the network sees zeros; None: never
    record: bool = False  # keep the Trial (images, state, commands, phases, activations)
    guide: np.ndarray | None = None  # (T, 11) commands (the tutor's plan) blended into the network's
    beta: float = 0.0  # the scene executes beta * guide + (1 - beta) * network (DAgger's mixture)


@dataclass
class RolloutResult:
    spec: TrialSpec
    verdict: Verdict
    occlude_from: int | None
    seconds: float  # wall seconds of its batch divided by the batch size
    trial: Trial | None = None  # when recorded


def check_occlusion(t: int | None, n_steps: int = N_STEPS) -> int | None:
    if t is not None and not (isinstance(t, int) and 1 <= t <= n_steps):
        raise VMDNNError(f"occlusion time must be a step in 1..{n_steps}, got {t}")
    return t


def to_input(frames: np.ndarray) -> torch.Tensor:
    """uint8 (B, 48, 64) -> float (B, 1, 48, 64) in [-1, 1], the same op as training's."""
    return torch.from_numpy(frames).float().div_(127.5).sub_(1.0).unsqueeze(1)


def rollout_batch(
    model: VMDNN,
    envs: Sequence[VMDNNScene],
    specs: Sequence[TrialSpec],
    occlude_from: int | None = None,
    record: bool = False,
    info: dict | None = None,
    width: int = BATCH_SIZE,
    guides: np.ndarray | None = None,
    beta: float | np.ndarray = 0.0,
) -> list[RolloutResult]:
    """Run len(specs) trials closed loop, scene b playing specs[b]; one batched model step per step.

    With `guides` (B, T, 11) the scene executes beta * guides + (1 - beta) * the network's command
    (the network still runs on its own state); a recorded trial's commands are what was executed.
    `beta` is one number or one per channel (11,), e.g. 1 on the neck only.

    The model always runs on max(width, B) rows (unused rows get zero images): torch's CPU matmuls
    round a row differently for different batch sizes (~1e-7), but not for different companions
    or positions in a batch of the same size, so a trial's result does not depend on how trials
    were batched or spread over workers.
    """
    B = len(specs)
    if not 1 <= B <= len(envs):
        raise ValueError(f"need 1..{len(envs)} specs for {len(envs)} scenes, got {B}")
    envs = list(envs)[:B]
    n = envs[0].cfg.n_steps
    check_occlusion(occlude_from, n)
    t0 = time.perf_counter()
    infos = [env.reset(options={"spec": s})[1] for env, s in zip(envs, specs)]
    rows = max(width, B)
    state = model.init_state(rows)
    x = torch.zeros(rows, 1, *infos[0]["frame"].shape)  # (rows, 1, 48, 64)
    images = np.zeros((B, n, *infos[0]["frame"].shape), np.uint8) if record else None
    states = np.zeros((B, n, channels.N_CHANNELS), np.float32)
    commands = np.zeros((B, n, channels.N_CHANNELS), np.float32)
    acts: dict[str, list[np.ndarray]] = {name: [] for name in LAYERS}
    with torch.no_grad():
        for t in range(1, n + 1):  # 1-based step of the image the network reads now
            frames = np.stack([i["frame"] for i in infos])  # (B, 48, 64) uint8
            assert all(i["step"] == t for i in infos), "scenes out of step"
            if occlude_from is not None and t >= occlude_from:
                x.zero_()  # vision blanked; the scene is unchanged
            else:
                x[:B] = to_input(frames)
            log_probs, state, layer = model.step(x, state)  # (rows, 11, 10)
            command = channels.clip(decode(log_probs.exp()).double().numpy())[:B]  # (B, 11)
            if guides is not None and np.any(np.asarray(beta) > 0):
                command = channels.clip(beta * guides[:, t - 1] + (1 - beta) * command)
            if record:
                images[:, t - 1] = frames
                for name in LAYERS:
                    acts[name].append(layer[name][:B].numpy().copy())
            states[:, t - 1] = np.stack([i["state"] for i in infos])
            commands[:, t - 1] = command
            infos = [env.step(c)[4] for env, c in zip(envs, command)]
    verdicts = [judge(env) for env in envs]
    seconds = (time.perf_counter() - t0) / B
    results = []
    for b, (spec, v) in enumerate(zip(specs, verdicts)):
        trial = None
        if record:
            trial = Trial(
                spec=spec,
                images=images[b],
                state=states[b],
                commands=commands[b],
                phases=phase_names(n),
                tutor_success=bool(v.success),  # the log's success flag; here the network's
                step_seconds=envs[b].cfg.step_seconds,
                info={
                    "source": "network",
                    "hand_spread_m": robot.SPREAD,
                    **(info or {}),
                    "occluded_from": occlude_from,
                    "judge": v.to_dict(),
                },
                activations={LAYERS[k]: np.stack([a[b] for a in acts[k]]) for k in LAYERS},
            )
        results.append(RolloutResult(spec, v, occlude_from, seconds, trial))
    return results


# ---------------------------------------------------------------- per-process state
_worker: dict = {"models": {}, "envs": [], "threads": None}


def _init_worker(in_process: bool = False) -> None:
    if not in_process:
        os.environ.setdefault("OMP_NUM_THREADS", "1")
    _worker["threads"] = torch.get_num_threads()
    torch.set_num_threads(1)  # scenes dominate; torch threads would fight the other workers


def _model(checkpoint: str) -> VMDNN:
    if checkpoint not in _worker["models"]:
        from vmdnn_cli.training import load_model

        model, _ = load_model(checkpoint)
        _worker["models"][checkpoint] = model.eval()
    return _worker["models"][checkpoint]


def _envs(n: int) -> list[VMDNNScene]:
    while len(_worker["envs"]) < n:
        _worker["envs"].append(VMDNNScene(SceneConfig()))
    return _worker["envs"][:n]


def _close_worker() -> None:
    for env in _worker["envs"]:
        env.close()
    _worker["envs"].clear()
    _worker["models"].clear()
    if _worker["threads"] is not None:
        torch.set_num_threads(_worker["threads"])


def _do_batch(job: tuple[list[int], list[RolloutTask], int]) -> tuple[list[int], list[RolloutResult]]:
    idx, tasks, width = job
    first = tasks[0]
    record = any(t.record for t in tasks)
    model = _model(first.checkpoint)
    info = {"condition": model.cfg.condition, "checkpoint": first.checkpoint}
    guides = None
    if first.guide is not None:
        guides = np.stack([t.guide for t in tasks])
        info["beta"] = first.beta
    results = rollout_batch(model, _envs(len(tasks)), [t.spec for t in tasks],
                            first.occlude_from, record, info, width, guides, first.beta)  # fmt: skip
    for task, r in zip(tasks, results):
        if not task.record:
            r.trial = None
    return idx, results


def make_batches(tasks: Sequence[RolloutTask], workers: int, batch_size: int) -> list[tuple]:
    """Group tasks by (checkpoint, occlusion, guidance) in order and cut each group into batches.

    Full batches go first; what is left over a whole round of `workers` full batches is cut into
    `workers` near-equal batches, so that the last round keeps every worker busy (520 trials on 2
    workers: 64 batches of 8, then 4 + 4 rather than one of 8 with the other worker idle). Results
    do not depend on the cut: every batch runs the model on `batch_size` rows (rollout_batch).
    """
    groups: dict[tuple, list[int]] = {}
    for i, t in enumerate(tasks):
        groups.setdefault((t.checkpoint, t.occlude_from, t.guide is not None, t.beta), []).append(i)
    jobs = []
    for idx in groups.values():
        rounds = len(idx) // (workers * batch_size)
        rest = len(idx) - rounds * workers * batch_size
        parts = min(workers, rest)
        sizes = [batch_size] * (rounds * workers) + [rest // parts + int(j < rest % parts) for j in range(parts)]
        k = 0
        for size in sizes:
            chunk = idx[k : k + size]
            jobs.append((chunk, [tasks[i] for i in chunk], batch_size))
            k += size
    return jobs


class RolloutPool:
    """Worker processes (spawn) that keep their scenes and loaded models across `run` calls."""

    def __init__(self, workers: int = 1, batch_size: int = BATCH_SIZE):
        if workers < 1:
            raise VMDNNError(f"--workers must be at least 1, got {workers}")
        if batch_size < 1:
            raise VMDNNError(f"batch size must be at least 1, got {batch_size}")
        self.workers, self.batch_size = workers, batch_size
        self._pool = None

    def __enter__(self) -> Self:
        if self.workers == 1:
            _init_worker(in_process=True)
        else:  # PyBullet clients do not survive fork
            self._pool = mp.get_context("spawn").Pool(self.workers, initializer=_init_worker)
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            if exc[0] is None:
                self._pool.close()
            else:
                self._pool.terminate()
            self._pool.join()
            self._pool = None
        else:
            _close_worker()

    def run(
        self,
        tasks: Sequence[RolloutTask],
        on_progress: Callable[[int, int, RolloutResult], None] | None = None,
        journal: RolloutJournal | None = None,
    ) -> list[RolloutResult]:
        """All tasks' results in task order; on_progress(done, total, result) as batches finish.

        With a journal (rollout_journal.py) a task it holds is not rolled out again (reported
        first, with seconds 0) and every fresh result is appended to it; recorded and guided
        tasks are always rolled out.
        """
        for t in tasks:
            check_occlusion(t.occlude_from)
            if not Path(t.checkpoint).is_file():
                raise VMDNNError(f"{t.checkpoint}: no checkpoint there")
        out: list[RolloutResult | None] = [None] * len(tasks)
        done = 0
        todo = list(range(len(tasks)))
        if journal is not None:
            todo = []
            for i, t in enumerate(tasks):
                v = (
                    None
                    if t.record or t.guide is not None
                    else journal.get(t.checkpoint, t.occlude_from, t.spec)
                )
                if v is None:
                    todo.append(i)
                    continue
                out[i] = RolloutResult(t.spec, v, t.occlude_from, 0.0)
                done += 1
                if on_progress is not None:
                    on_progress(done, len(tasks), out[i])
        jobs = [  # batch indices point into `todo`: map them back to the task order
            ([todo[k] for k in idx], batch, width)
            for idx, batch, width in make_batches([tasks[i] for i in todo], self.workers, self.batch_size)
        ]
        stream = (
            self._pool.imap_unordered(_do_batch, jobs) if self._pool is not None else map(_do_batch, jobs)
        )
        for idx, results in stream:
            for i, r in zip(idx, results):
                out[i] = r
                done += 1
                if journal is not None and tasks[i].guide is None:
                    journal.add(tasks[i].checkpoint, r.occlude_from, r.spec, r.verdict)
                if on_progress is not None:
                    on_progress(done, len(tasks), r)
        return out  # type: ignore[return-value]


def rollout(
    checkpoint: str | Path,
    specs: Sequence[TrialSpec],
    occlude_from: int | None = None,
    record: bool = False,
    workers: int = 1,
    batch_size: int = BATCH_SIZE,
) -> list[RolloutResult]:
    """Convenience: roll out `specs` with one checkpoint in a fresh pool."""
    tasks = [RolloutTask(str(checkpoint), s, occlude_from, record) for s in specs]
    with RolloutPool(workers, batch_size) as pool:
        return pool.run(tasks)
