"""Shared CLI pieces: option aliases, the user-error wrapper, the progress bar."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    TaskProgressColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text

from vmdnn_cli.errors import VMDNNError

console = Console()
err_console = Console(stderr=True)


def fail(message: str) -> None:
    """Print a one-line error and exit 2 (no traceback)."""
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    raise typer.Exit(2)


@contextlib.contextmanager
def user_errors() -> Iterator[None]:
    """Turn library `VMDNNError`s (and Ctrl-C) into one line and a non-zero exit."""
    try:
        yield
    except VMDNNError as e:
        fail(str(e))
    except KeyboardInterrupt:
        err_console.print("interrupted: complete outputs are kept; run the same command again to resume")
        raise typer.Exit(130)


def not_built(name: str) -> None:
    err_console.print(f"error: `vmdnn {name}` is not built yet (see the project's open issues)")
    sys.exit(2)


class RateColumn(ProgressColumn):
    """Items per second (or seconds per item when slower than one a second)."""

    def render(self, task) -> Text:
        speed = task.finished_speed or task.speed
        if not speed:
            return Text("-- /s", style="progress.data.speed")
        text = f"{speed:.2f}/s" if speed >= 1 else f"{1 / speed:.1f} s/it"
        return Text(text, style="progress.data.speed")


class StageBars:
    """on_progress(done, total, stage, info="") -> one bar per stage in a `progress()` bar."""

    def __init__(self, bar: Progress):
        self.bar, self.tasks = bar, {}

    def __call__(self, done: int, total: int, stage: str, info: str = "") -> None:
        if stage not in self.tasks:
            self.tasks[stage] = self.bar.add_task(stage, total=total, info="")
        self.bar.update(self.tasks[stage], completed=done, total=total, info=info)


def progress() -> Progress:
    """A rich progress bar with count, rate, ETA and elapsed time."""
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TaskProgressColumn(),
        RateColumn(),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
        console=console,
    )
