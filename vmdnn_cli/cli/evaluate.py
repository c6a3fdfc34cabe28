"""`vmdnn eval`: closed-loop success of one condition on TR/OBJ/SUB/OBJxSUB (paper Table 1, Table 2).

    vmdnn eval --condition mstnn-slow                       # runs/mstnn-slow/model.pt, all four splits
    vmdnn eval -c cnn-fast --split tr,objxsub --trials 10 --workers 2 --record 2

Parses options, calls `evaluate.evaluate`, shows a progress bar and prints our numbers beside the
paper's; eval.json and eval.md go into the run folder.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from vmdnn_cli.cli.common import console, fail, progress, user_errors
from vmdnn_cli.cli.train import CONDITION_HELP, say
from vmdnn_cli.evaluate import (
    CONFUSION_SPLITS,
    EVAL_SPLITS,
    JOURNAL,
    PAPER_CONFUSION,
    PAPER_SUCCESS,
    RUNS,
    SPLIT_TITLES,
    check_checkpoint,
    check_condition,
    check_trials,
    evaluate,
    parse_splits,
)
from vmdnn_cli.rollout import RolloutResult
from vmdnn_cli.rollout_journal import RolloutJournal


def _fmt(x: float | None) -> str:
    return "–" if x is None else f"{x:.1f}"


def say_resuming(path: Path) -> None:
    """Tell the user that an interrupted run's finished rollouts will be reused."""
    if path.is_file():
        say(f"resuming: {len(RolloutJournal(path))} finished rollouts in {path} are not run again "
            "(delete it to start over)")  # fmt: skip


class Bar:
    """on_start / on_progress for a rich bar: rollouts done, running success %, ETA."""

    def __init__(self, bar, label: str):
        self.bar, self.label, self.task, self.ok = bar, label, None, 0

    def start(self, total: int, *_) -> None:
        self.task = self.bar.add_task(self.label, total=total, info="")

    def progress(self, done: int, total: int, result: RolloutResult) -> None:
        self.ok += bool(result.verdict.success)
        self.bar.update(
            self.task, completed=done, info=f"success {self.ok}/{done} ({100 * self.ok / done:.1f}%)"
        )


def result_table(result: dict) -> Table:
    c, agg = result["condition"], result["aggregated"]
    table = Table(title=f"{c}: closed loop, judged from physics")
    for name in ("split", "n", "success % (ours)", "(paper)", "confusion % of failures (ours)", "(paper)"):
        table.add_column(name, justify="left" if name == "split" else "right")
    for s in result["splits"]:
        a = agg[s]
        conf = PAPER_CONFUSION[c].get(s) if s in CONFUSION_SPLITS else None
        table.add_row(SPLIT_TITLES[s], str(a["n"]), _fmt(a["pc_success"]), _fmt(PAPER_SUCCESS[c][s]),
                      f"{_fmt(a['pc_confusion'])} ({a['n_confusion']}/{a['n_failures']})", _fmt(conf))  # fmt: skip
    return table


def register(app: typer.Typer) -> None:
    @app.command(
        "eval",
        help="Closed-loop success on TR/OBJ/SUB/OBJxSUB (paper Table 1) and confusion % of failures "
        "(Table 2) of one trained condition, judged from physics; writes eval.json and eval.md "
        "into the run folder.",
    )
    def evaluate_cmd(
        condition: Annotated[str, typer.Option("--condition", "-c", help=CONDITION_HELP, show_default=False)],
        run: Annotated[
            Path | None,
            typer.Option(
                help="Run folder holding model.pt; results are written there (default: runs/<condition>).",
                show_default=False,
            ),
        ] = None,
        split: Annotated[
            str, typer.Option(help="Comma-separated splits: " + ",".join(EVAL_SPLITS) + ".")
        ] = ",".join(EVAL_SPLITS),
        trials: Annotated[
            int | None,
            typer.Option(
                help="Only the first N configurations of each split (default: the paper's 200/60/200/60).",
                show_default=False,
            ),
        ] = None,
        seed: Annotated[int, typer.Option(help="Seed of the configuration generator (as for collect).")] = 0,
        workers: Annotated[int, typer.Option(help="Worker processes, each stepping 8 scenes together.")] = 2,
        record: Annotated[
            int, typer.Option(help="Write the first N rollouts of each split as MCAP + contact sheet PNG.")
        ] = 0,
    ) -> None:
        with user_errors():
            check_condition(condition)
            splits = parse_splits(split)
            check_trials(trials)
            if workers < 1:
                fail(f"--workers must be at least 1, got {workers}")
            if record < 0:
                fail(f"--record must be >= 0, got {record}")
            run_dir = run if run is not None else RUNS / condition
            check_checkpoint(run_dir, condition)  # before any output
            say_resuming(run_dir / JOURNAL)
            say("preparing the splits' configurations (OBJ / OBJxSUB check reachability, ~1 s each) ...")
            with progress() as bar:
                cb = Bar(bar, f"eval {condition}")
                result = evaluate(run, condition, splits, trials, seed, workers, record,
                                  on_progress=cb.progress, on_start=cb.start)  # fmt: skip
        console.print(result_table(result))
        per = result["aggregated"]["overall"]["seconds_per_trial"]
        say(f"{result['aggregated']['overall']['n']} rollouts in {result['wall_seconds']:.0f} s "
            f"({per} s of rollout per trial, {workers} worker(s))")  # fmt: skip
        n_rec = len(result["recorded"])
        say("wrote " + ", ".join(result["files"][:2]) + (f" and {n_rec} recorded files under "
            f"{Path(result['files'][0]).parent / 'rollouts'}" if n_rec else ""))  # fmt: skip
