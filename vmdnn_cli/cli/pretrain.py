"""`vmdnn pretrain`: pretrain the vision pathway and grasping for each condition (paper §III-F).

    vmdnn pretrain                                   # data/pretrain -> runs/pretrain/<condition>/, all four
    vmdnn pretrain --condition mstnn-slow --epochs 100

Parses options and calls `pretraining.pretrain` once per condition; `vmdnn train` then starts from
`runs/pretrain/<condition>/model.pt`. Interrupted, the same command resumes; finished stages are skipped.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vmdnn_cli.cli.common import progress, user_errors
from vmdnn_cli.cli.train import check_positive, epoch_bar, say
from vmdnn_cli.model_config import CONDITIONS, get_condition, parse_units
from vmdnn_cli.pretraining import GRASP_EPOCHS, PRETRAIN_DATA, VISION_EPOCHS, pretrain
from vmdnn_cli.train_run import PRETRAIN_RUNS


def register(app: typer.Typer) -> None:
    @app.command(
        "pretrain",
        help="Pretrain the vision pathway on the gesture clips, then grasping without "
        "gestures on the grasp trials (paper §III-F), for each condition; writes "
        "runs/pretrain/<condition>/model.pt, the default --init of `vmdnn train`.",
    )
    def pretrain_cmd(
        data: Annotated[
            Path,
            typer.Option(help="Folder of gesture clips and grasp trials (`vmdnn collect --split pretrain`)."),
        ] = PRETRAIN_DATA,
        out: Annotated[
            Path, typer.Option(help="Output folder; each condition gets a subfolder.")
        ] = PRETRAIN_RUNS,
        epochs: Annotated[
            int | None,
            typer.Option(
                help=f"Epochs of each stage (default: {VISION_EPOCHS} vision, {GRASP_EPOCHS} grasping).",
                show_default=False,
            ),
        ] = None,
        condition: Annotated[
            str, typer.Option("--condition", "-c", help="One of " + ", ".join(CONDITIONS) + ", or all.")
        ] = "all",
        seed: Annotated[int, typer.Option(help="Seed of the initial weights and the trial order.")] = 0,
        jitter: Annotated[
            float | None,
            typer.Option(
                help="Image jitter 0..1 of both stages (see `vmdnn train --jitter`; default: the recipe's).",
                show_default=False,
            ),
        ] = None,
        units: Annotated[
            str | None,
            typer.Option(
                help="Sizes of PFC, M_S and M_F as PFC,M_S,M_F (default: 80,120,200, four times the paper's; "
                "'paper' or 20,30,50: §IV-B's); "
                "train with the same --units and this run's model.pt as --init.",
                show_default=False,
            ),
        ] = None,
    ) -> None:
        check_positive("--epochs", epochs)
        with user_errors():
            names = list(CONDITIONS) if condition == "all" else [get_condition(condition).condition]
            parse_units(units)  # a bad --units: one line, before any stage
            for name in names:
                with progress() as bar:
                    result = pretrain(
                        name, data=data, out=out, epochs=epochs, seed=seed, jitter=jitter, units=units,
                        on_progress=epoch_bar(bar, name),
                    )
                say(f"{name}:")
                for stage in (result.vision, result.grasp):
                    say(f"  {stage.describe()}")
                verb = "up to date:" if result.vision.skipped and result.grasp.skipped else "wrote"
                say(f"  {verb} " + ", ".join(str(p) for p in result.files))
