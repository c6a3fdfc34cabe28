"""`vmdnn dagger`: DAgger rounds on a trained run (the network drives, the tutor's plan teaches).

    vmdnn dagger --condition mstnn-slow               # 3 rounds on runs/mstnn-slow (after `vmdnn train`)
    vmdnn dagger -c mstnn-slow --rounds 5             # two more rounds on a run that had 3
    vmdnn dagger -c mstnn-slow --grasps               # the rehearsed grasps rolled out too

Parses options and calls `dagger.run_dagger`; finished rounds are skipped, so the same command
resumes an interrupted run. Prints one row per round and writes `<run>/dagger.json`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from vmdnn_cli.cli.common import StageBars, console, progress, user_errors
from vmdnn_cli.cli.train import CONDITION_HELP
from vmdnn_cli.train_config import DaggerConfig
from vmdnn_cli.train_run import RUNS

D = DaggerConfig()


def register(app: typer.Typer) -> None:
    @app.command(
        "dagger",
        help="DAgger rounds on a trained run: roll the network out on the TR configurations, keep its "
        "images with the tutor's plan as teaching signal, train on; writes <run>/dagger.json (not in the paper).",
    )
    def dagger_cmd(
        condition: Annotated[str, typer.Option("--condition", "-c", help=CONDITION_HELP, show_default=False)],
        run: Annotated[
            Path | None, typer.Option(help="Trained run (default: runs/<condition>).", show_default=False)
        ] = None,
        data: Annotated[Path, typer.Option(help="The TR trials the run was trained on.")] = Path("data/tr"),
        rounds: Annotated[int, typer.Option(help="Rounds in all (finished ones are skipped).")] = D.rounds,
        epochs_per_round: Annotated[
            int, typer.Option(help="Further epochs after each round.")
        ] = D.epochs_per_round,
        beta_first: Annotated[
            float, typer.Option(help="Round 1 executes beta * tutor's plan + (1 - beta) * network.")
        ] = D.beta_first,
        beta: Annotated[float, typer.Option(help="The same mixture for rounds 2 and on.")] = D.beta_later,
        trials: Annotated[
            int | None,
            typer.Option(help="Only the first N TR configurations (quick checks).", show_default=False),
        ] = None,
        grasps: Annotated[
            bool,
            typer.Option("--grasps/--no-grasps",
                         help="Also roll out the run's rehearsed single-object grasps each round."),
        ] = D.grasps,
        seed: Annotated[int, typer.Option(help="Seed of the trial order in training.")] = 0,
        workers: Annotated[int, typer.Option(help="Worker processes for the rollouts.")] = 2,
    ) -> None:
        from vmdnn_cli.dagger import run_dagger

        with user_errors():
            cfg = DaggerConfig(rounds=rounds, epochs_per_round=epochs_per_round, beta_first=beta_first,
                               beta_later=beta, grasps=grasps)  # fmt: skip
            bar = progress()
            bars = StageBars(bar)
            with bar:
                state = run_dagger(
                    condition, cfg, run_dir=run, data=data, trials=trials, seed=seed, workers=workers,
                    on_progress=lambda stage, d, n, info: bars(d, n, stage, info),
                )  # fmt: skip
        table = Table(title=f"DAgger rounds of {condition} (from epoch {state['base_epoch']})")
        for col in ("round", "beta", "rollout success %", "grasps %", "epoch", "grasp pose err °", "seconds"):
            table.add_column(col, justify="right")
        for r in state["rounds"]:
            ok = r.get("rollout_success")
            g = r.get("grasp_rollout_success")
            table.add_row(str(r["round"]), f"{r['beta']:g}", "-" if ok is None else f"{100 * ok:.1f}",
                          "-" if g is None else f"{100 * g:.1f}", str(r.get("epoch", "-")), f"{r.get('fit', {}).get('grasp_pose_err_deg', float('nan')):.1f}",
                          f"{r.get('rollout_seconds', 0) + r.get('grasp_rollout_seconds', 0) + r.get('train_seconds', 0):.0f}")  # fmt: skip
        console.print(table)
        console.print("rollout success of a round with beta 0 is the closed-loop TR success of the round before; "
                      "`vmdnn eval` measures the last one")  # fmt: skip
        run_dir = run if run is not None else RUNS / condition
        console.print(f"wrote {run_dir / 'dagger.json'}, {run_dir / 'model.pt'}, {run_dir / 'onpolicy'}/",
                      markup=False, highlight=False)  # fmt: skip
