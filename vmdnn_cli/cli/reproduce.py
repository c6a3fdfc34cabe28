"""`vmdnn reproduce`: the whole study, stage by stage, ending in a results page.

    vmdnn reproduce --quick          # small scale, a few minutes: data/quick, runs/quick/results.md
    vmdnn reproduce                  # the paper's scale: data/, runs/, docs/results.md (hours)
    vmdnn reproduce --dagger-rounds 3 --perturbed 2   # with the two stages off by default

Parses options and calls `reproduce.reproduce`; one progress bar per stage; finished stages are
skipped, so the same command resumes an interrupted reproduction.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vmdnn_cli.cli.common import StageBars, console, progress, user_errors


def register(app: typer.Typer) -> None:
    @app.command(
        "reproduce",
        help="Collect, pretrain, train the four conditions, eval, occlude, analyze and write the results "
        "page; resumable (finished stages are skipped).",
    )
    def reproduce_cmd(
        quick: Annotated[bool, typer.Option("--quick", help="The same chain at a small scale (a few minutes).")] = False,
        data: Annotated[Path | None, typer.Option(help="Data folder (default: data, or data/quick).", show_default=False)] = None,
        runs: Annotated[Path | None, typer.Option(help="Runs folder (default: runs, or runs/quick).", show_default=False)] = None,
        results: Annotated[
            Path | None,
            typer.Option(help="Results page (default: docs/results.md, or runs/quick/results.md).", show_default=False),
        ] = None,
        workers: Annotated[int, typer.Option(help="Worker processes for collection and rollouts.")] = 2,
        dagger_rounds: Annotated[
            int | None,
            typer.Option(help="DAgger rounds on each condition before its eval (default 0: measured not to help).", show_default=False),
        ] = None,
        perturbed: Annotated[
            int | None,
            typer.Option(help="Perturbed executions of each TR trial to train with (default 0: measured not to help).", show_default=False),
        ] = None,
        page_only: Annotated[
            bool, typer.Option("--page-only", help="Only (re)write the results page from the files present.")
        ] = False,
    ) -> None:
        from vmdnn_cli.reproduce import get_plan, reproduce, write_page

        with user_errors():
            plan = get_plan("quick" if quick else "full", data=data, runs=runs, results=results, workers=workers,
                            dagger_rounds=dagger_rounds, perturbed=perturbed)  # fmt: skip
            if page_only:
                console.print("wrote " + ", ".join(str(f) for f in write_page(plan)))
                return
            bar = progress()
            bars = StageBars(bar)

            def on_stage(name: str, what: str) -> None:
                if what == "skip":
                    console.print(f"[dim]{name}: done before, skipped[/]")
                elif what == "done":
                    for label, task in bars.tasks.items():
                        if label.startswith(name):
                            bar.update(task, info="done")

            def on_progress(stage: str, done: int, total: int, info: str) -> None:
                bars(done, total, stage, info)

            with bar:
                state = reproduce(plan, on_progress=on_progress, on_stage=on_stage)
        page = state["stages"]["results"]["files"][0]
        total = sum(s.get("seconds", 0) for s in state["stages"].values())
        console.print(f"reproduction ({plan.name}) complete: {total:.0f} s of stages; results page {page}")
