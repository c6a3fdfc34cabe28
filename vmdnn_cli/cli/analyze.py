"""`vmdnn analyze`: what the layers represent (paper §V-B): separability numbers and Fig. 4-6.

    vmdnn analyze                                    # mstnn-slow on data/tr -> runs/mstnn-slow/analysis/
    vmdnn analyze -c cnn-fast --trials 40 --no-fig6  # a quick look without closed-loop rollouts

Parses options, calls `analysis.analyze`, shows a progress bar and prints the separability table;
analysis.json, analysis.md and the three PNGs go into the output folder.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from vmdnn_cli.analysis import FIG6_CONDITIONS, LABELS, OCCLUDE_AT, PHASE_STEPS, PHASE_TITLES, analyze
from vmdnn_cli.cli.common import StageBars, console, progress, user_errors
from vmdnn_cli.cli.train import CONDITION_HELP, say
from vmdnn_cli.evaluate import RUNS, check_checkpoint, check_condition, check_trials

SHORT = {"gesture": "gesture", "target": "target", "target_kind": "kind", "target_side": "side",
         "target_position": "position", "location": "location"}  # fmt: skip


def separability_table(result: dict) -> Table:
    steps = ", ".join(f"{PHASE_STEPS[p]} = {PHASE_TITLES[p]}" for p in PHASE_STEPS)
    table = Table(title=f"{result['condition']}: leave-one-out nearest-centroid accuracy "
                  f"({result['n_trials']} TR trials, open loop)", caption=f"step t: {steps}")  # fmt: skip
    for name in ("layer", "t", *(SHORT[k] for k in LABELS)):
        table.add_column(name, justify="left" if name == "layer" else "right", no_wrap=True)
    for layer, phases in result["separability"].items():
        for phase, accs in phases.items():
            cells = ("–" if accs[k] is None else f"{accs[k]:.2f}" for k in LABELS)
            table.add_row(layer, str(PHASE_STEPS[phase]), *cells)
        table.add_section()
    table.add_row("chance", "", *(f"{result['chance'][k]:.2f}" for k in LABELS))
    return table


def register(app: typer.Typer) -> None:
    @app.command(
        "analyze",
        help="What the layers represent (paper §V-B): separability of gesture and target per layer and "
        "phase, t-SNE of the TR trials (Fig. 4) and of 8 trajectories (Fig. 5), and PCs over time "
        f"with vision occluded from t={OCCLUDE_AT} for {' and '.join(FIG6_CONDITIONS)} (Fig. 6); "
        "writes analysis.json, analysis.md and three PNGs.",
    )
    def analyze_cmd(
        condition: Annotated[
            str,
            typer.Option(
                "--condition", "-c", help=CONDITION_HELP + " Fig. 4 and 5 of the paper show mstnn-slow."
            ),
        ] = "mstnn-slow",
        run: Annotated[
            Path | None,
            typer.Option(
                help="Run folder holding model.pt (default: <runs>/<condition>).", show_default=False
            ),
        ] = None,
        runs: Annotated[
            Path, typer.Option(help="Folder of the runs; Fig. 6 reads <runs>/cnn-fast and <runs>/mstnn-slow.")
        ] = RUNS,
        data: Annotated[Path, typer.Option(help="Folder of the recorded TR trials.")] = Path("data/tr"),
        out: Annotated[
            Path | None,
            typer.Option(help="Output folder (default: <run>/analysis).", show_default=False),
        ] = None,
        trials: Annotated[
            int | None,
            typer.Option(help="Only the first N TR trials (default: all).", show_default=False),
        ] = None,
        seed: Annotated[int, typer.Option(help="Random state of PCA and t-SNE.")] = 0,
        fig6: Annotated[
            bool, typer.Option(help="Roll out one trial closed loop for Fig. 6 (4 rollouts, a few seconds).")
        ] = True,
        fig6_trial: Annotated[
            int | None,
            typer.Option(
                help="Which of the loaded TR trials Fig. 6 rolls out (0-based; default: the first that "
                "mstnn-slow solved in its eval.json, preferring one cnn-fast solved too; else 0).",
                show_default=False,
            ),
        ] = None,
    ) -> None:
        with user_errors():
            check_condition(condition)
            check_trials(trials)
            run_dir = run if run is not None else runs / condition
            check_checkpoint(run_dir, condition)  # before any output
            with progress() as bar:
                result = analyze(condition, data, runs, out, trials, seed, run_dir=run_dir, fig6=fig6,
                                 fig6_trial=fig6_trial, on_progress=StageBars(bar))  # fmt: skip
        console.print(separability_table(result))
        if result["fig6"]["conditions"]:
            say(f"fig 6 trial {result['fig6']['trial']}: {result['fig6']['why']}")
        for c, d in result["fig6"]["conditions"].items():
            div = ", ".join(f"{k} {v:.2f}" for k, v in d["divergence"].items())
            say(f"fig 6 {c}: vision on {'success' if d['open']['success'] else 'failure'}, occluded from "
                f"t={OCCLUDE_AT} {'success' if d['occluded']['success'] else 'failure'}; divergence {div}")  # fmt: skip
        for c, why in result["fig6"]["skipped"].items():
            say(f"fig 6 skipped {c}: {why}")
        for note in result["notes"]:
            say(f"note: {note}")
        say(f"analysed {result['n_trials']} trials in {result['wall_seconds']:.0f} s")
        say("wrote " + ", ".join(result["files"]))
