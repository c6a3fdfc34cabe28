"""Pretraining of one condition (paper §III-F, §IV-B): (a) the vision pathway, (b) grasping.

    >>> from vmdnn_cli.pretraining import pretrain
    >>> result = pretrain("mstnn-slow", data="data/pretrain", out="runs/pretrain")
    >>> result.grasp.checkpoint          # runs/pretrain/mstnn-slow/model.pt: `vmdnn train`'s default --init

(a) The visual pathway V_I -> PFC with a softmax head on PFC (PFC recurrence and MTRNN links
    removed: `model.GestureClassifier`) learns the four gestures from the gesture clips
    (`gesture_NNNN.mcap`) -> `<out>/<condition>/vision.pt`, `vision_log.jsonl`.
(b) The whole network, its vision pathway taken from (a), learns to grasp the single object of the
    gesture-free grasp trials (`grasp_NNNN.mcap`) with the end-to-end loss -> `model.pt`,
    `config.json`, `log.jsonl`. The paper uses these parameters to initialise end-to-end training.

Both stages use the default recipe (`train_config`: Adam, lr 2e-3 cosine to 2e-4, batches of 10).
The paper gives no pretraining epochs; VISION_EPOCHS and GRASP_EPOCHS are this project's choice
(`epochs` sets both). Each stage resumes from its own checkpoint; a finished stage (its checkpoint
has >= its epochs) is skipped without loading its data. `pretrain.json` sums both stages up.
The model is seeded once per condition, so a condition's result does not depend on the others.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from vmdnn_cli.dataset import collected_hand, load_gesture_clips, load_trials
from vmdnn_cli.model import VMDNN, load_vision
from vmdnn_cli.model_config import get_condition, parse_units
from vmdnn_cli.train_config import TrainConfig, get_train_config
from vmdnn_cli.train_run import (
    PRETRAIN_RUNS,
    PRETRAIN_SUMMARY,
    OnProgress,
    checkpoint_epoch,
    seed_everything,
    write_json_atomic,
)
from vmdnn_cli.training import (
    CHECKPOINT,
    LOG,
    VISION_CHECKPOINT,
    VISION_LOG,
    TrainResult,
    load_checkpoint,
    pretrain_vision,
    train,
)

PRETRAIN_DATA = Path("data/pretrain")  # `vmdnn collect --split pretrain`
VISION_EPOCHS = 200  # (a); not in the paper
GRASP_EPOCHS = 500  # (b); not in the paper
STAGES = ("vision", "grasp")


@dataclass
class StageResult:
    stage: str  # "vision" (a) or "grasp" (b)
    checkpoint: Path
    log: Path
    epoch: int  # epochs done in total
    epochs: int  # epochs asked for
    skipped: bool  # finished before this call: not run, data not loaded
    resumed_from: int | None = None
    n_trials: int | None = None  # clips / trials trained on (None when skipped)
    metrics: dict = field(default_factory=dict)  # the last log record: loss, accuracy or errors

    def describe(self) -> str:
        m, nan = self.metrics, float("nan")
        if self.stage == "vision":
            what = f"loss {m.get('loss', nan):.1f}, accuracy {m.get('accuracy', nan):.2f}"
        else:
            what = f"loss {m.get('loss', nan):.1f}, joint error {m.get('joint_err_deg', nan):.2f} deg"
        status = (
            "already done, skipped"
            if self.skipped
            else (f"resumed from epoch {self.resumed_from}" if self.resumed_from else "trained")
        )
        data = (
            f" on {self.n_trials} {'clips' if self.stage == 'vision' else 'trials'}" if self.n_trials else ""
        )
        return f"{self.stage}: epoch {self.epoch}/{self.epochs}{data} ({status}); {what}"


@dataclass
class PretrainResult:
    condition: str
    out: Path  # <out>/<condition>
    vision: StageResult
    grasp: StageResult

    @property
    def files(self) -> list[Path]:
        return [
            self.vision.checkpoint,
            self.vision.log,
            self.grasp.checkpoint,
            self.out / "config.json",
            self.grasp.log,
            self.out / PRETRAIN_SUMMARY,
        ]


def _last_record(log: Path) -> dict:
    try:
        lines = [ln for ln in log.read_text().splitlines() if ln.strip()]
        return json.loads(lines[-1]) if lines else {}
    except (OSError, ValueError):
        return {}


def _stage(
    stage: str, ckpt: Path, log: Path, cfg: TrainConfig, run: TrainResult | None, n: int | None, done: int
) -> StageResult:
    if run is None:
        return StageResult(stage, ckpt, log, done, cfg.epochs, True, metrics=_last_record(log))
    metrics = run.history[-1] if run.history else _last_record(log)
    return StageResult(stage, ckpt, log, run.epoch, cfg.epochs, False, run.resumed_from, n, metrics)


def pretrain(
    condition: str,
    data: str | Path = PRETRAIN_DATA,
    out: str | Path = PRETRAIN_RUNS,
    epochs: int | None = None,
    seed: int = 0,
    on_progress: OnProgress | None = None,
    jitter: float | None = None,
    units: str | None = None,
) -> PretrainResult:
    """Pretrain `condition`: (a) vision on the gesture clips, then (b) grasping on the grasp trials.

    Writes into `<out>/<condition>/`; `epochs` (default VISION_EPOCHS / GRASP_EPOCHS) sets both stages.
    `jitter` is TrainConfig.jitter of both stages (None: the default recipe's, 0: off).
    `on_progress(stage, epoch, epochs, record)` gets ("vision" | "grasp", ...) as in `train_run`.
    `units`: "PFC,M_S,M_F" sizes (model_config.parse_units; None: DEFAULT_UNITS, 80,120,200).
    """
    model_cfg = get_condition(condition, **parse_units(units))
    out_c = Path(out) / condition
    extra = {} if jitter is None else {"jitter": jitter}
    vision_cfg = get_train_config("default", epochs=epochs or VISION_EPOCHS, seed=seed, **extra)
    grasp_cfg = get_train_config("default", epochs=epochs or GRASP_EPOCHS, seed=seed, **extra)
    vision_ckpt, grasp_ckpt = out_c / VISION_CHECKPOINT, out_c / CHECKPOINT
    vision_done = checkpoint_epoch(vision_ckpt, model_cfg)
    grasp_done = checkpoint_epoch(grasp_ckpt, model_cfg)

    def progress(stage: str):
        def on_epoch(record: dict) -> None:
            if on_progress is not None:
                on_progress(stage, record["epoch"], cfg[stage].epochs, record)

        return on_epoch

    cfg = {"vision": vision_cfg, "grasp": grasp_cfg}
    seed_everything(seed)
    model = VMDNN(model_cfg)

    # (a) the vision pathway as a gesture classifier
    if on_progress is not None:
        on_progress("vision", min(vision_done, vision_cfg.epochs), vision_cfg.epochs, None)
    vision_run, n_clips = None, None
    if vision_done < vision_cfg.epochs:
        clips, labels = load_gesture_clips(data)
        n_clips = len(labels)
        vision_run = pretrain_vision(model, clips, labels, vision_cfg, out_c, on_epoch=progress("vision"))
        del clips
    vision = _stage("vision", vision_ckpt, out_c / VISION_LOG, vision_cfg, vision_run, n_clips, vision_done)

    # (b) grasping without gestures, from (a)'s vision pathway (a resumed run loads its own checkpoint)
    if on_progress is not None:
        on_progress("grasp", min(grasp_done, grasp_cfg.epochs), grasp_cfg.epochs, None)
    grasp_run, n_trials = None, None
    if grasp_done < grasp_cfg.epochs:
        trials = load_trials(data, kind="grasp")
        n_trials = len(trials)
        if vision_run is None and grasp_done == 0:  # (a) ran in an earlier call: take its weights
            load_vision(model, load_checkpoint(vision_ckpt)["model"])
        grasp_run = train(model, trials.images, trials.targets, grasp_cfg, out_c, on_epoch=progress("grasp"))
        del trials
    grasp = _stage("grasp", grasp_ckpt, out_c / LOG, grasp_cfg, grasp_run, n_trials, grasp_done)

    summary = {
        "condition": condition,
        "seed": seed,
        "data": str(data),
        "hand_spread_m": collected_hand(data),  # the hand its grasps were recorded with (train_run.init_hand_notes)
        **{
            s.stage: {"epoch": s.epoch, "epochs": s.epochs, "checkpoint": str(s.checkpoint), **s.metrics}
            for s in (vision, grasp)
        },
        "train_config": {"vision": vision_cfg.to_dict(), "grasp": grasp_cfg.to_dict()},
    }
    write_json_atomic(summary, out_c / PRETRAIN_SUMMARY)
    return PretrainResult(condition, out_c, vision, grasp)
