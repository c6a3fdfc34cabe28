"""`vmdnn occlude`: success with the network's vision blanked from step T on (paper §IV-C, Fig. 3).

    vmdnn occlude                                      # the paper's T = 51 55 61 66 86, every trained condition
    vmdnn occlude --t 51 --t 86 --condition mstnn-slow --trials 10
    vmdnn occlude --merge runs/a --merge runs/b --runs runs/ab    # one Fig. 3 from separate runs

Parses options, calls `occlusion.occlude`, shows a progress bar and prints success % per
condition, split and T; occlusion.json and occlusion.png go into runs/ (all) or the run folder.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from vmdnn_cli.cli.common import console, fail, progress, user_errors
from vmdnn_cli.cli.evaluate import Bar, _fmt, say_resuming
from vmdnn_cli.cli.train import say
from vmdnn_cli.evaluate import SPLIT_TITLES, check_condition, check_trials
from vmdnn_cli.model_config import CONDITIONS
from vmdnn_cli.occlusion import JOURNAL, NONE, check_times, merge_results, occlude, resolve_conditions
from vmdnn_cli.timeline import N_STEPS, OCCLUSION_TIMES


def result_table(result: dict) -> Table:
    times = result["times"]
    table = Table(title="success % with vision occluded from step t (judged from physics)")
    table.add_column("condition")
    table.add_column("split")
    for t in times:
        table.add_column(f"t={t}", justify="right")
    table.add_column(NONE, justify="right")
    for c in result["conditions"]:
        for s, n in result["trials"].items():
            cells = result["pc_success"][c][s]
            base = result["no_occlusion"].get(c, {}).get(s)
            table.add_row(c, f"{SPLIT_TITLES[s]} ({n})", *(_fmt(cells.get(str(t))) for t in times),
                          _fmt(base["pc_success"]) if base else "–")  # fmt: skip
    return table


def register(app: typer.Typer) -> None:
    @app.command(
        "occlude",
        help="Success with the network's vision blanked from step T to the end (paper §IV-C, Fig. 3) "
        "on the first 80 TR and the 60 OBJxSUB configurations; writes occlusion.json and occlusion.png.",
    )
    def occlude_cmd(
        t: Annotated[
            list[int] | None,
            typer.Option(
                "--t",
                help=f"Occlusion step in 1..{N_STEPS}; repeat for several "
                f"(default: the paper's {' '.join(map(str, OCCLUSION_TIMES))}).",
                show_default=False,
            ),
        ] = None,
        condition: Annotated[
            str,
            typer.Option(
                "--condition",
                "-c",
                help="One of " + ", ".join(CONDITIONS) + ", or all "
                "(every condition with runs/<condition>/model.pt).",
            ),
        ] = "all",
        run: Annotated[
            Path | None,
            typer.Option(
                help="Run folder of the one --condition (default: runs/<condition>); results go there.",
                show_default=False,
            ),
        ] = None,
        runs: Annotated[
            Path,
            typer.Option(
                help="Folder of the runs (runs/<condition>/model.pt); 'all' and --merge write here."
            ),
        ] = Path("runs"),
        trials: Annotated[
            int | None,
            typer.Option(
                help="Only the first N configurations of TR and OBJxSUB (default: 80 and 60).",
                show_default=False,
            ),
        ] = None,
        seed: Annotated[int, typer.Option(help="Seed of the configuration generator (as for collect).")] = 0,
        workers: Annotated[int, typer.Option(help="Worker processes, each stepping 8 scenes together.")] = 2,
        baseline: Annotated[
            bool,
            typer.Option(help="Also roll out without occlusion when the run's eval.json lacks those trials."),
        ] = False,
        merge: Annotated[
            list[Path] | None,
            typer.Option(
                help="Run folder (or occlusion.json) occluded on its own; repeat to combine their results "
                "into <runs>/occlusion.json and one figure, rolling nothing out (a condition's times may come "
                "from several of them, with the same weights).",
                show_default=False,
            ),
        ] = None,
    ) -> None:
        if merge:
            with user_errors():
                result = merge_results(merge, runs)
            console.print(result_table(result))
            say("wrote " + ", ".join(result["files"]))
            return
        with user_errors():
            times = check_times(t)
            if condition != "all":
                check_condition(condition)
            check_trials(trials)
            if workers < 1:
                fail(f"--workers must be at least 1, got {workers}")
            _, _, out_dir = resolve_conditions(condition, runs, run)  # missing or foreign: before any output
            say_resuming(out_dir / JOURNAL)
            say("preparing the configurations (OBJxSUB checks reachability, ~1 s each) ...")
            with progress() as bar:
                cb = Bar(bar, "occlude")
                result = occlude(times, condition, runs, trials, seed, workers, on_progress=cb.progress,
                                 on_start=cb.start, run_dir=run, baseline=baseline)  # fmt: skip
        for c, why in result["skipped"].items():
            say(f"skipped {c}: {why}")
        console.print(result_table(result))
        say(f"{len(result['per_trial'])} rollouts in {result['wall_seconds']:.0f} s with {workers} worker(s)")
        say("wrote " + ", ".join(result["files"]))
