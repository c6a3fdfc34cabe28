"""`vmdnn collect`: parse options, run the tutor over a split, print and save a summary.

    vmdnn collect --split tr --trials 200 --workers 2
    vmdnn collect --split tr --perturbed 2              # robustness data: data/tr-perturbed/
    vmdnn collect --on-policy runs/mstnn-slow          # the network drives, the plan teaches: runs/mstnn-slow/onpolicy/
    vmdnn collect --sheet data/tr/trial_0000.mcap       # contact sheet PNG of one trial
    vmdnn collect --gestures docs/gestures.png          # contact sheet of all gestures x subjects
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from vmdnn_cli.cli.common import console, progress, user_errors
from vmdnn_cli.provenance import cpu, package_versions


def register(app: typer.Typer) -> None:
    @app.command("collect")
    def collect_cmd(
        split: Annotated[str, typer.Option(help="tr | obj | sub | objxsub | pretrain | cued | virtual | wide | layouts")] = "tr",
        trials: Annotated[int | None, typer.Option(help="only the first N configurations (default: the whole split)")] = None,
        out: Annotated[Path, typer.Option(help="data folder; trials go to OUT/<split>/")] = Path("data"),
        seed: Annotated[int, typer.Option(help="seed of the configuration generator")] = 0,
        workers: Annotated[int, typer.Option(help="parallel worker processes")] = 2,
        perturbed: Annotated[
            int,
            typer.Option(help="instead: K perturbed executions of each trial, into OUT/<split>-perturbed/"),
        ] = 0,
        gaze_delay: Annotated[
            float,
            typer.Option(help="with --perturbed: chance an execution also starts the head's turn to the target 3-10 steps late (an experiment; docs/training.md)"),
        ] = 0.0,
        tutor_retries: Annotated[
            int,
            typer.Option(help="a tutor plan the physics judge fails is replanned without its grasp tilt up to N times (0: the first plan, as before the fortieth session)"),
        ] = 3,
        on_policy: Annotated[Path | None, typer.Option(help="instead: roll out this run's network on the OUT/<split> trials (guided by their plans) into RUN/onpolicy/ (DAgger)")] = None,
        beta: Annotated[float, typer.Option(help="with --on-policy: the scene executes beta * plan + (1 - beta) * network")] = 0.5,
        iteration: Annotated[int, typer.Option(help="with --on-policy: the DAgger iteration, in the file names")] = 1,
        sheet: Annotated[Path | None, typer.Option(help="write a contact sheet PNG (and MP4) of this trial file and exit")] = None,
        gestures: Annotated[Path | None, typer.Option(help="write a contact sheet PNG of all gestures x subjects and exit")] = None,
    ) -> None:
        """Collect tutored trials in the PyBullet scene as MCAP logs (one file per trial)."""
        with user_errors():
            if sheet is not None:
                _sheet(sheet)
                return
            if gestures is not None:
                from vmdnn_cli.gestures import write_gesture_sheet

                console.print(f"wrote {write_gesture_sheet(gestures)}")
                return
            if on_policy is not None:
                _on_policy(on_policy, out / split, trials, workers, beta, iteration)
                return
            _collect(split, trials, out, seed, workers, perturbed, gaze_delay, tutor_retries)


def _on_policy(run: Path, data: Path, trials: int | None, workers: int, beta: float, iteration: int) -> None:
    from vmdnn_cli.on_policy import collect_on_policy

    bar = progress()
    state = {"ok": 0}
    with bar:
        task = bar.add_task(f"on-policy {run.name}", total=None, info="")

        def on_progress(done: int, total: int, result) -> None:
            state["ok"] += bool(result.verdict.success)
            bar.update(task, completed=done, total=total, info=f"blended run ok {state['ok']}/{done}")

        s = collect_on_policy(run, data=data, trials=trials, workers=workers, beta=beta, iteration=iteration,
                              on_progress=on_progress)  # fmt: skip
    console.print(f"wrote {s['written']} on-policy trials to {s['folder']} (beta {beta}; blended runs "
                  f"succeeded {100 * s['network_success']:.1f}%) in {s['wall_seconds']:.0f} s")  # fmt: skip


def _sheet(path: Path) -> None:
    from vmdnn_cli.trial_log import read_trial
    from vmdnn_cli.trial_media import write_contact_sheet, write_video

    trial = read_trial(path)
    png = write_contact_sheet(trial, path.with_suffix(".png"))
    mp4 = write_video(trial, path.with_suffix(".mp4"))
    console.print(f"wrote {png}\nwrote {mp4}")


def _collect(
    split: str, trials: int | None, out: Path, seed: int, workers: int, perturbed: int = 0, gaze_delay: float = 0.0,
    tutor_retries: int = 3,
) -> None:
    from vmdnn_cli.collect import CollectConfig, collect

    cfg = CollectConfig(split=split, trials=trials, out=out, seed=seed, workers=workers, perturbed=perturbed,
                        gaze_delay=gaze_delay, tutor_retries=tutor_retries)  # fmt: skip
    bar = progress()
    state = {}

    def on_start(n_todo: int, n_skipped: int) -> None:
        if n_skipped:
            console.print(f"{n_skipped} complete trial(s) already there: skipped")
        state["task"] = bar.add_task(f"collect {split}", total=n_todo, info="")
        state["ok"] = 0

    def on_progress(result: dict, done: int, total: int) -> None:
        state["ok"] += bool(result["success"])
        bar.update(state["task"], completed=done, info=f"tutor ok {state['ok']}/{done}")

    with bar:
        s = collect(cfg, on_progress=on_progress, on_start=on_start)
    rate = f"{100 * s.tutor_success_rate:.1f}%" if s.written else "n/a"
    console.print(
        f"[bold]{split}[/]: written {s.written}, skipped {s.skipped}, "
        f"tutor success {s.tutor_ok}/{s.written} ({rate}), wall {s.wall_seconds:.1f} s -> {s.folder}"
    )
    for f in s.failures[:10]:
        console.print(f"  tutor failed: {f['name']}: {f['reason']}")
    if s.retried:
        console.print(f"  replanned with another grasp tilt after a failed rehearsal: {len(s.retried)} trial(s)")
    report = {"split": split, "seed": seed, "perturbed": perturbed, "gaze_delay": gaze_delay, "tutor_retries": tutor_retries, "retried": s.retried, "written": s.written, "skipped": s.skipped, "tutor_ok": s.tutor_ok,
              "tutor_success_rate": s.tutor_success_rate if s.written else None,
              "wall_seconds": round(s.wall_seconds, 2), "workers": workers, "failures": s.failures,
              "versions": package_versions(), "cpu": cpu()}  # fmt: skip
    (s.folder / "collect.json").write_text(json.dumps(report, indent=2))
