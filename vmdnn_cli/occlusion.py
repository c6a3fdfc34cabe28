"""`vmdnn occlude`: success with the network's vision blanked from step T to the end (paper §IV-C, Fig. 3).

For each occlusion time T (default the paper's 51, 55, 61, 66, 86: the onsets of task space,
attend, observe, reach and its second half) and each condition with a checkpoint, the first 80
TR and the 60 OBJxSUB configurations are rolled out closed loop with zeros as the input image
from step T on (rollout.py); the scene itself is unchanged. Success is judged from physics.

    result = occlude(times=(51, 86), conditions="all", trials=5, workers=2)
    result["pc_success"]["mstnn-slow"]["tr"]["51"]

Writes `occlusion.json` (success % per condition, split and T, per-trial verdicts) and
`occlusion.png` (success vs T, one line per condition, TR and OBJxSUB panels) into `runs/` for
`conditions="all"`, or into the run folder for one condition. The no-occlusion point comes from
the run's `eval.json` when that covers the same configurations, or is rolled out with
`baseline=True`. Each finished rollout is journalled (`occlusion.journal.jsonl` beside the
result), so an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.evaluate import (
    RUNS,
    SPLIT_TITLES,
    OnProgress,
    aggregate,
    check_checkpoint,
    check_condition,
    check_trials,
    make_specs,
    seed_everything,
    write_json_atomic,
)
from vmdnn_cli.model_config import CONDITIONS
from vmdnn_cli.rollout import BATCH_SIZE, RolloutPool, RolloutTask
from vmdnn_cli.rollout_journal import RolloutJournal
from vmdnn_cli.spec import TrialSpec
from vmdnn_cli.timeline import N_STEPS, OCCLUSION_TIMES
from vmdnn_cli.training import CHECKPOINT

OCCLUSION_COUNTS = {"tr": 80, "objxsub": 60}  # §IV-C: 80 of the TR and the 60 OBJxSUB trials
COLOURS = {
    "cnn-fast": "tab:red",
    "cnn-slow": "tab:orange",
    "mstnn-fast": "tab:green",
    "mstnn-slow": "tab:blue",
}
NONE = "none"  # the no-occlusion key in the JSON
JOURNAL = "occlusion.journal.jsonl"  # finished rollouts of an unfinished run (rollout_journal.py)


def check_times(times: Iterable[int] | None) -> tuple[int, ...]:
    """Occlusion times as sorted unique steps in 1..120; none given: the paper's five."""
    times = list(times or ())
    if not times:
        return OCCLUSION_TIMES
    bad = [t for t in times if not (isinstance(t, int) and 1 <= t <= N_STEPS)]
    if bad:
        raise VMDNNError(f"--t must be a step in 1..{N_STEPS}, got {', '.join(map(str, bad))}")
    return tuple(sorted(set(times)))


def resolve_conditions(
    conditions: str | Sequence[str], runs_root: Path, run_dir: Path | None
) -> tuple[dict[str, tuple[Path, Path]], dict[str, str], Path]:
    """({condition: (run folder, checkpoint)}, {skipped condition: why}, output folder)."""
    if isinstance(conditions, str):
        names = list(CONDITIONS) if conditions == "all" else [conditions]
        every = conditions == "all"
    else:
        names, every = list(conditions), False
    for name in names:
        check_condition(name)
    if run_dir is not None and len(names) != 1:
        raise VMDNNError("--run names one run folder; give one --condition with it, not 'all'")
    found, skipped = {}, {}
    for name in names:
        folder = run_dir if run_dir is not None else runs_root / name
        if every and not (folder / CHECKPOINT).is_file():
            skipped[name] = f"no {folder / CHECKPOINT}"
            continue
        path, _ = check_checkpoint(folder, name)  # missing or foreign: one-line error
        found[name] = (folder, path)
    if not found:
        raise VMDNNError(f"no checkpoint under {runs_root}/<condition>/{CHECKPOINT}; train a condition first")
    out = runs_root if every else next(iter(found.values()))[0]
    return found, skipped, out


def _same_spec(a: dict, b: TrialSpec) -> bool:
    return a == json.loads(json.dumps(b.to_dict()))


def baseline_from_eval(run_dir: Path, specs: Sequence[TrialSpec]) -> list[dict] | None:
    """The no-occlusion verdicts of `specs` from the run's eval.json, if it holds them all."""
    path = run_dir / "eval.json"
    try:
        per_trial = json.loads(path.read_text())["per_trial"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    by_key = {(r["split"], r["index"]): r for r in per_trial if isinstance(r, dict) and "spec" in r}
    out = []
    for s in specs:
        r = by_key.get((s.split, s.index))
        if r is None or not _same_spec(r["spec"], s):
            return None
        out.append(r)
    return out


def plot_occlusion(result: dict, path: Path) -> Path:
    """Fig. 3 style: success % vs occlusion time, one line per condition; TR and OBJxSUB panels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    times = result["times"]
    x_none = max(times) + max(8, (max(times) - min(times)) // 4)
    splits = list(result["trials"])
    fig, axes = plt.subplots(1, len(splits), figsize=(5.2 * len(splits), 4), sharey=True, squeeze=False)
    for ax, split in zip(axes[0], splits):
        for c in result["conditions"]:
            cells = result["pc_success"][c][split]
            ax.plot(times, [cells[str(t)] for t in times], "o-", color=COLOURS[c], label=c)
            base = result["no_occlusion"].get(c, {}).get(split)
            if base is not None:
                ax.plot(
                    [times[-1], x_none], [cells[str(times[-1])], base["pc_success"]], ":", color=COLOURS[c]
                )
                ax.plot([x_none], [base["pc_success"]], "s", color=COLOURS[c])
        ticks = list(times) + ([x_none] if result["no_occlusion"] else [])
        ax.set_xticks(ticks, [str(t) for t in times] + ([NONE] if result["no_occlusion"] else []))
        ax.set_ylim(-3, 103)
        ax.set_xlabel("vision occluded from step t")
        ax.set_title(f"{SPLIT_TITLES[split]} (n={result['trials'][split]})")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("success %")
    axes[0][-1].legend(loc="best", fontsize=8)
    fig.suptitle("Visual occlusion (cf. paper Fig. 3)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def occlude(
    times: Iterable[int] | None = OCCLUSION_TIMES,
    conditions: str | Sequence[str] = "all",
    runs_root: str | Path = RUNS,
    trials: int | None = None,
    seed: int = 0,
    workers: int = 2,
    on_progress: OnProgress | None = None,
    on_start: Callable[[int, dict], None] | None = None,
    run_dir: str | Path | None = None,
    baseline: bool = False,
    batch_size: int = BATCH_SIZE,
) -> dict:
    """Roll out every (condition, T, split, spec); write occlusion.json and occlusion.png; return the result.

    trials: the first N configurations of TR and OBJxSUB (default 80 and 60). on_start(total,
    skipped) is called once the specs exist; on_progress(done, total, result) after each rollout.
    An interrupted run resumes: its finished rollouts are in `<out>/occlusion.journal.jsonl`.
    """
    t_start = time.perf_counter()
    times = check_times(times)
    check_trials(trials)
    if workers < 1:
        raise VMDNNError(f"--workers must be at least 1, got {workers}")
    runs_root = Path(runs_root)
    found, skipped, out_dir = resolve_conditions(conditions, runs_root, Path(run_dir) if run_dir else None)
    seed_everything(seed)
    specs = make_specs(tuple(OCCLUSION_COUNTS), seed, trials, OCCLUSION_COUNTS)
    no_occlusion: dict[str, dict] = {}
    tasks, meta = [], []
    for c, (folder, ckpt) in found.items():
        for split, split_specs in specs.items():
            cached = baseline_from_eval(folder, split_specs)
            if cached is not None:
                no_occlusion.setdefault(c, {})[split] = {
                    **_summary(cached),
                    "source": str(folder / "eval.json"),
                }
            run_times = list(times) + ([None] if baseline and cached is None else [])
            for t in run_times:
                for s in split_specs:
                    tasks.append(RolloutTask(str(ckpt), s, t))
                    meta.append((c, split, t))
    if on_start is not None:
        on_start(len(tasks), skipped)
    journal = RolloutJournal(out_dir / JOURNAL)
    with RolloutPool(workers, batch_size) as pool:
        results = pool.run(tasks, on_progress, journal)
    per_trial = [
        {"condition": c, "split": split, "index": r.spec.index, "t": t if t is not None else NONE,
         "success": bool(r.verdict.success), "confusion": bool(r.verdict.confusion), "reason": r.verdict.reason}
        for (c, split, t), r in zip(meta, results)
    ]  # fmt: skip
    aggregated: dict = {}
    for c in found:
        aggregated[c] = {}
        for split in specs:
            cells = {}
            for t in [*times, NONE]:
                rows = [r for r in per_trial if r["condition"] == c and r["split"] == split and r["t"] == t]
                if rows:
                    cells[str(t)] = aggregate(rows)
            if NONE in cells:
                no_occlusion.setdefault(c, {})[split] = {**_summary_of(cells.pop(NONE)), "source": "rollouts"}
            aggregated[c][split] = cells
    result = {
        "times": list(times),
        "seed": seed,
        "trials": {s: len(v) for s, v in specs.items()},
        "conditions": list(found),
        "checkpoints": {c: str(p) for c, (_, p) in found.items()},
        "skipped": skipped,
        "workers": workers,
        "pc_success": {
            c: {s: {t: a["pc_success"] for t, a in cells.items()} for s, cells in aggregated[c].items()}
            for c in aggregated
        },
        "no_occlusion": no_occlusion,
        "aggregated": aggregated,
        "per_trial": per_trial,
        "resumed": journal.resumed,
    }
    result["wall_seconds"] = round(time.perf_counter() - t_start, 2)
    json_path = write_json_atomic(result, out_dir / "occlusion.json")
    png_path = plot_occlusion(result, out_dir / "occlusion.png")
    journal.discard()
    result["files"] = [str(json_path), str(png_path)]
    return result


def _summary(records: Sequence[dict]) -> dict:
    return _summary_of(aggregate(records))


def _summary_of(a: dict) -> dict:
    return {"n": a["n"], "n_success": a["n_success"], "pc_success": a["pc_success"]}


# ---------------------------------------------------------------- results of separate runs, merged
MERGED_KEYS = ("seed", "trials")  # what merged results must share (times may be split between files)


def read_result(path: str | Path) -> tuple[Path, dict]:
    """(file, result) of an occlusion.json, given the file or the folder holding it."""
    path = Path(path)
    f = path / "occlusion.json" if path.is_dir() else path
    try:
        result = json.loads(f.read_text())
    except OSError:
        raise VMDNNError(f"{f}: no occlusion result there; run `vmdnn occlude` on that run first") from None
    except ValueError as e:
        raise VMDNNError(f"{f}: not readable JSON ({e}); run `vmdnn occlude` on that run again") from None
    if not isinstance(result, dict) or not all(
        k in result for k in ("times", *MERGED_KEYS, "conditions", "pc_success")
    ):
        raise VMDNNError(f"{f}: not an occlusion result of `vmdnn occlude`")
    return f, result


def _same_model(a: str, b: str) -> bool:
    """Whether two recorded checkpoint paths hold the same weights (a copy counts as the same)."""
    if a == b:
        return True
    try:
        return Path(a).read_bytes() == Path(b).read_bytes()
    except OSError:
        return False


def merge_results(paths: Sequence[str | Path], out_dir: str | Path = RUNS) -> dict:
    """One occlusion.json and Fig. 3 from conditions occluded in separate runs (nothing rolled out).

    Each path is a run folder or an occlusion.json; all must share seed and trials. A condition
    may come from several files (its occlusion times run apart, e.g. 51/55/61 and 66/86 on a copy
    of the checkpoint) when they hold the same weights and no time twice; every condition must end
    up with the same times. Writes `<out_dir>/occlusion.json|png`; returns the merged result.
    """
    if not paths:
        raise VMDNNError("nothing to merge: name the run folders whose occlusion.json to combine")
    read = [read_result(p) for p in paths]
    (f0, first) = read[0]
    times_of: dict[str, dict[int, Path]] = {}  # condition -> occlusion time -> the file that holds it
    parts: dict[str, list[dict]] = {}
    for f, r in read:
        for key in MERGED_KEYS:
            if r[key] != first[key]:
                raise VMDNNError(
                    f"{f}: {key} {r[key]} differs from {first[key]} in {f0}; merge runs of the same settings"
                )
        for c in r["conditions"]:
            held = times_of.setdefault(c, {})
            for t in r["times"]:
                if t in held:
                    raise VMDNNError(
                        f"{f}: condition {c} at t={t} is also in {held[t]}; merge each condition and time once"
                    )
                held[t] = f
            if parts.get(c):
                a, b = parts[c][0]["checkpoints"].get(c, ""), r["checkpoints"].get(c, "")
                if not _same_model(a, b):
                    raise VMDNNError(
                        f"{f}: condition {c} was occluded with {b}, not the weights of {a}; merge one model a condition"
                    )
            parts.setdefault(c, []).append(r)
    times = sorted({t for held in times_of.values() for t in held})
    for c, held in times_of.items():
        if sorted(held) != times:
            lacks = ", ".join(str(t) for t in times if t not in held)
            raise VMDNNError(
                f"condition {c} lacks the occlusion times {lacks}; merge results that cover the same times"
            )
    order = [c for c in CONDITIONS if c in parts] + [c for c in parts if c not in CONDITIONS]
    merged = {"times": times, **{key: first[key] for key in MERGED_KEYS}}
    merged["conditions"] = order
    for key in ("checkpoints", "no_occlusion"):
        merged[key] = {c: r[key][c] for c in order for r in parts[c][:1] if c in r.get(key, {})}
    for key in ("pc_success", "aggregated"):  # {condition: {split: {t: ...}}}, times joined per split
        merged[key] = {}
        for c in order:
            cells = [r[key][c] for r in parts[c] if c in r.get(key, {})]
            if cells:
                merged[key][c] = {s: {k: v for cell in cells for k, v in cell.get(s, {}).items()} for s in cells[0]}
    merged["skipped"] = {}
    merged["per_trial"] = [t for _, r in read for t in r.get("per_trial", [])]
    merged["merged_from"] = [str(f) for f, _ in read]
    merged["wall_seconds"] = round(sum(r.get("wall_seconds", 0.0) for _, r in read), 2)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path = write_json_atomic(merged, out_dir / "occlusion.json")
    png_path = plot_occlusion(merged, out_dir / "occlusion.png")
    merged["files"] = [str(json_path), str(png_path)]
    return merged
