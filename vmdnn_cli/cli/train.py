"""`vmdnn train`: train one condition end to end with BPTT (paper §III-F) and report its open-loop fit.

    vmdnn train --condition mstnn-slow                      # data/tr -> runs/mstnn-slow/
    vmdnn train --condition cnn-fast --epochs 50 --out runs/quick
    vmdnn train --condition mstnn-slow --recipe paper       # SGD 0.01, 13,000 epochs, 1 trial/update

Parses options and calls `train_run.prepare_training` / `run_training`; Ctrl-C keeps the last
checkpoint and the same command resumes it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import Progress

from vmdnn_cli.augment import BLIND_FROM
from vmdnn_cli.cli.common import console, fail, progress, user_errors
from vmdnn_cli.model_config import CONDITIONS
from vmdnn_cli.train_config import TRAIN_CONFIGS
from vmdnn_cli.train_run import PRETRAIN_RUNS, TRAIN_DATA, OnProgress, prepare_training, run_training

CONDITION_HELP = "Condition: " + ", ".join(CONDITIONS) + " (paper §IV-B)."


def say(text: str) -> None:
    """Print plain text (no rich markup or highlighting: paths may hold brackets)."""
    console.print(text, markup=False, highlight=False, soft_wrap=True)


def record_info(record: dict | None) -> str:
    """The progress bar's metrics column for one log record."""
    if not record:
        return ""
    if "accuracy" in record:
        return f"loss {record['loss']:.1f}  accuracy {record['accuracy']:.2f}"
    return (
        f"loss {record['loss']:.1f} joint {record['joint_err_deg']:.1f}° "
        f"grasp {record['grasp_err']:.2f} fov {record['foveation_err']:.2f}"
    )


def epoch_bar(bar: Progress, label: str) -> OnProgress:
    """An `on_progress(stage, epoch, epochs, record)` that keeps one bar per stage in `bar`."""
    tasks: dict[str, int] = {}

    def on_progress(stage: str, epoch: int, epochs: int, record: dict | None) -> None:
        if stage not in tasks:
            info = "" if epoch == 0 else ("done" if epoch >= epochs else f"resumed at epoch {epoch}")
            tasks[stage] = bar.add_task(f"{label} {stage}", total=epochs, completed=epoch, info=info)
        if record is not None:
            bar.update(tasks[stage], completed=epoch, info=record_info(record))

    return on_progress


def check_positive(option: str, value: float | None) -> None:
    if value is not None and not value > 0:
        fail(f"{option} must be > 0, got {value}")


def register(app: typer.Typer) -> None:
    @app.command(
        "train",
        help="Train one condition end to end with BPTT (paper §III-F); "
        "writes model.pt, config.json, log.jsonl and fit.json to runs/<condition>/.",
    )
    def train_cmd(
        condition: Annotated[str, typer.Option("--condition", "-c", help=CONDITION_HELP, show_default=False)],
        data: Annotated[
            Path, typer.Option(help="Folder of TR trials (`vmdnn collect --split tr`).")
        ] = TRAIN_DATA,
        init: Annotated[
            str | None,
            typer.Option(
                help=f"Checkpoint to start from (a model.pt, or a vision.pt for the vision pathway only); "
                f"default {PRETRAIN_RUNS}/<condition>/model.pt if it exists, else from scratch; "
                "'none': from scratch. Ignored when --out holds a checkpoint to resume.",
                show_default=False,
            ),
        ] = None,
        out: Annotated[
            Path | None, typer.Option(help="Output folder (default: runs/<condition>).", show_default=False)
        ] = None,
        epochs: Annotated[
            int | None,
            typer.Option(
                help="Total epochs (a resumed run continues up to it) (default: the recipe's: "
                f"{TRAIN_CONFIGS['default'].epochs:,} for default, {TRAIN_CONFIGS['paper'].epochs:,} for paper).",
                show_default=False,
            ),
        ] = None,
        seed: Annotated[int, typer.Option(help="Seed of the initial weights and the trial order.")] = 0,
        recipe: Annotated[
            str,
            typer.Option(
                help=f"Training recipe: {' | '.join(TRAIN_CONFIGS)} (paper: SGD 0.01, 13,000 epochs, "
                "one trial per update; see docs/training.md)."
            ),
        ] = "default",
        batch_size: Annotated[
            int | None, typer.Option(help="Trials per update (default: the recipe's).", show_default=False)
        ] = None,
        lr: Annotated[
            float | None, typer.Option(help="Learning rate (default: the recipe's).", show_default=False)
        ] = None,
        perturbed: Annotated[
            str | None,
            typer.Option(
                help="Folder of perturbed executions of the trials (`vmdnn collect --perturbed`); "
                "default <data>-perturbed if it exists; 'none': the trials alone.",
                show_default=False,
            ),
        ] = None,
        augment: Annotated[
            float | None,
            typer.Option(
                help="Chance a drawn trial uses a perturbed execution (default: the recipe's).",
                show_default=False,
            ),
        ] = None,
        attend_weight: Annotated[
            float | None,
            typer.Option(
                help="Weight of the neck's loss at steps 55-65, where the head turns to the target "
                "(default: the recipe's; 1 = the paper).",
                show_default=False,
            ),
        ] = None,
        jitter: Annotated[
            float | None,
            typer.Option(
                help="Image jitter 0..1: each drawn trial's gesture re-timed and re-lit (default: the recipe's).",
                show_default=False,
            ),
        ] = None,
        warp: Annotated[
            float | None,
            typer.Option(
                help="Time warp 0..1: each drawn trial's gesture phase bent in time by an exponent in "
                "1/(1+W)..1+W (default: the recipe's, 0 = off).",
                show_default=False,
            ),
        ] = None,
        swap: Annotated[
            float | None,
            typer.Option(
                help="Chance 0..1 that a drawn trial's screen shows another subject's or take's "
                "performance of its gesture during the gesture phase (default: the recipe's).",
                show_default=False,
            ),
        ] = None,
        stretch: Annotated[
            float | None,
            typer.Option(
                help="Largest relative change 0..0.5 of the screen picture's width and height during "
                "the gesture phase, drawn apart per drawn trial (default: the recipe's).",
                show_default=False,
            ),
        ] = None,
        scale: Annotated[
            float | None,
            typer.Option(
                help="Largest relative change 0..0.5 of the screen picture's size during the gesture "
                "phase, one factor for width and height (a taller or shorter person) drawn per drawn "
                f"trial (default: the recipe's, {TRAIN_CONFIGS['default'].scale:g} for default; 0 = off).",
                show_default=False,
            ),
        ] = None,
        scale_chance: Annotated[
            float | None,
            typer.Option(
                help="Chance 0..1 that a drawn trial's screen is scaled (--scale); the others keep their "
                f"size (default: the recipe's, {TRAIN_CONFIGS['default'].scale_chance:g} for default; 1 = every drawn trial).",
                show_default=False,
            ),
        ] = None,
        tilted_repeat: Annotated[
            int | None,
            typer.Option(
                help="Draw each trial whose tutor grasp tilted the fingers 30 deg or more this many "
                "times an epoch (the tilted grasps are few; default: the recipe's, 1 = once).",
                show_default=False,
            ),
        ] = None,
        layouts_draw: Annotated[
            int | None,
            typer.Option(
                help="How many of the layouts trials (--layouts) an epoch draws, a fresh random subset "
                "each epoch (default: the recipe's, 0 = all of them).",
                show_default=False,
            ),
        ] = None,
        rehearse_draw: Annotated[
            int | None,
            typer.Option(
                help="How many of the rehearsed trials (--rehearse) an epoch draws, a fresh random subset "
                "each epoch (default: the recipe's, 0 = all of them).",
                show_default=False,
            ),
        ] = None,
        gesture_loss: Annotated[
            float | None,
            typer.Option(
                help="Weight of pretraining's gesture-reading loss kept on beside the trials' "
                "(the gesture phases of the trials and the pretrain clips; default: the recipe's, 0 = off).",
                show_default=False,
            ),
        ] = None,
        decoupled_decay: Annotated[
            float | None,
            typer.Option(
                help="Decoupled weight decay (AdamW) on kernels and weights in place of the L2 gradient "
                "term: each update shrinks them by lr x D (e.g. 0.03; default: the recipe's, 0 = off).",
                show_default=False,
            ),
        ] = None,
        grad_clip: Annotated[
            float | None,
            typer.Option(
                help="Clip the gradient's global norm to this before each update (log.jsonl's grad_norm "
                "shows the norms; default: the recipe's, 0 = off as in the paper).",
                show_default=False,
            ),
        ] = None,
        blind: Annotated[
            float | None,
            typer.Option(
                help="Chance 0..1 that a drawn trial's input is blanked (zeros, as `vmdnn occlude` does) from "
                f"a step in {BLIND_FROM[0]}..{BLIND_FROM[1]} to its end, the teaching kept (default: the recipe's, 0 = off).",
                show_default=False,
            ),
        ] = None,
        pfc_noise: Annotated[
            float | None,
            typer.Option(
                help="Std of Gaussian noise added to PFC's internal state at every training step "
                "(never in rollouts; e.g. 0.03; default: the recipe's, 0 = off).",
                show_default=False,
            ),
        ] = None,
        ema: Annotated[
            float | None,
            typer.Option(
                help="Decay 0..1 per update of a moving average of the weights, written as the "
                "run's model (e.g. 0.999; default: the recipe's, 0 = off).",
                show_default=False,
            ),
        ] = None,
        rehearse: Annotated[
            str | None,
            typer.Option(
                help="Pretrain folder whose grasp trials are trained beside the trials "
                "(`vmdnn collect --split pretrain`; a cued folder's cued grasps, `--split cued`, "
                "likewise); default <data>/../pretrain if it exists "
                "(the paper recipe: none); 'none': the trials alone.",
                show_default=False,
            ),
        ] = None,
        layouts: Annotated[
            str | None,
            typer.Option(
                help="Folder of more two-object trials trained beside the trials (`vmdnn collect --split "
                "layouts`: random layouts, training subjects; not in the paper); default <data>/../layouts "
                "if it holds trials (the paper recipe: none); 'none': the trials alone.",
                show_default=False,
            ),
        ] = None,
        donors: Annotated[
            str | None,
            typer.Option(
                help="More gesture-clip folders (comma-separated) whose clips join the screen swap's "
                "donors, e.g. data/virtual or data/wide (`vmdnn collect --split virtual|wide`; default: none).",
                show_default=False,
            ),
        ] = None,
        freeze_vision: Annotated[
            bool | None,
            typer.Option(
                "--freeze-vision/--train-vision",
                help="Keep V_F and V_S at their pretrained weights (default: the recipe's, trained).",
                show_default=False,
            ),
        ] = None,
        units: Annotated[
            str | None,
            typer.Option(
                help="Sizes of PFC, M_S and M_F as PFC,M_S,M_F (default: 80,120,200, four times the paper's; "
                "'paper' or 20,30,50: §IV-B's); "
                "another size needs an --init from `vmdnn pretrain --units` with the same sizes.",
                show_default=False,
            ),
        ] = None,
        threads: Annotated[
            int | None,
            typer.Option(
                help="torch CPU threads, 1 to 16 (default: half the cores, 1 to 4, for a job beside "
                "another; a run alone on 2 cores: 2). A resumed run may change it.",
                show_default=False,
            ),
        ] = None,
    ) -> None:
        if threads is not None and not 1 <= threads <= 16:
            fail(f"--threads must be 1 to 16, got {threads}")
        for option, value in (("--epochs", epochs), ("--batch-size", batch_size), ("--lr", lr),
                              ("--attend-weight", attend_weight)):
            check_positive(option, value)
        with user_errors():
            job = prepare_training(
                condition,
                data=data,
                init=init,
                out=out,
                recipe=recipe,
                epochs=epochs,
                batch_size=batch_size,
                lr=lr,
                seed=seed,
                perturbed=perturbed,
                augment=augment,
                attend_weight=attend_weight,
                jitter=jitter,
                swap=swap,
                stretch=stretch,
                scale=scale,
                scale_chance=scale_chance,
                tilted_repeat=tilted_repeat,
                rehearse_draw=rehearse_draw,
                layouts_draw=layouts_draw,
                ema=ema,
                gesture_loss=gesture_loss,
                pfc_noise=pfc_noise,
                decoupled_decay=decoupled_decay,
                grad_clip=grad_clip,
                blind=blind,
                rehearse=rehearse,
                layouts=layouts,
                freeze_vision=freeze_vision,
                donors=donors,
                warp=warp,
                num_threads=threads,
                units=units,
            )
            for note in job.notes:
                say(note)
            with progress() as bar:
                result = run_training(job, on_progress=epoch_bar(bar, condition))
        run, fit = result.train, result.fit
        resumed = f", resumed from epoch {run.resumed_from}" if run.resumed_from else ""
        if run.history:
            say(
                f"trained {condition}: epoch {run.epoch}/{job.cfg.epochs}{resumed}; last epoch loss {run.loss:.2f}"
            )
        else:
            say(f"{condition}: the checkpoint is at epoch {run.epoch}; no epoch to train")
        say(
            f"open-loop fit on {fit['n_trials']} training trials (median |error|): "
            f"joints {fit['joint_err_deg']:.2f} deg, grasp {fit['grasp_err']:.2f}, "
            f"foveation {fit['foveation_err']:.2f} levels"
        )
        say("wrote " + ", ".join(str(p) for p in result.files))
