"""`vmdnn eval`: closed-loop success and confusion of one condition on TR/OBJ/SUB/OBJxSUB (Table 1, 2).

In LeRobot's spirit: rollouts (rollout.py) -> per-trial metrics -> per-split aggregates ->
`eval.json` (`per_trial`, `aggregated` with `pc_success`) and `eval.md` (our Table 1 and Table 2
rows beside the paper's), both in the run folder (default `runs/<condition>/`, which holds the
checkpoint `model.pt`). Success and confusion are judged from physics (judge.py).

    result = evaluate(condition="mstnn-slow", splits=("tr",), trials=5, workers=2)
    result["aggregated"]["tr"]["pc_success"]

With `record=N` the first N rollouts of each split are written as MCAP
(`<run>/rollouts/<split>/trial_NNNN.mcap`, the collected trials' contract with
`info["source"] == "network"` and the activations of every layer) and a contact sheet PNG each.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import torch

from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.model_config import CONDITIONS
from vmdnn_cli.rollout import BATCH_SIZE, RolloutPool, RolloutResult, RolloutTask
from vmdnn_cli.rollout_journal import RolloutJournal
from vmdnn_cli.splits import SPLIT_SIZES, make_splits
from vmdnn_cli.training import CHECKPOINT, load_checkpoint, write_json_atomic

EVAL_SPLITS = ("tr", "obj", "sub", "objxsub")
SPLIT_TITLES = {"tr": "TR", "obj": "OBJ", "sub": "SUB", "objxsub": "OBJ×SUB"}
CONFUSION_SPLITS = ("tr", "objxsub")  # the columns of the paper's Table 2
RUNS = Path("runs")
JOURNAL = "eval.journal.jsonl"  # finished rollouts of an unfinished eval (rollout_journal.py)
# Paper Table 1: success % on TR / OBJ / SUB / OBJxSUB
PAPER_SUCCESS = {
    "cnn-fast": {"tr": 47.0, "obj": 41.7, "sub": 44.0, "objxsub": 41.7},
    "cnn-slow": {"tr": 87.5, "obj": 85.0, "sub": 87.5, "objxsub": 80.0},
    "mstnn-fast": {"tr": 92.0, "obj": 60.0, "sub": 86.0, "objxsub": 56.7},
    "mstnn-slow": {"tr": 98.5, "obj": 85.0, "sub": 96.5, "objxsub": 83.3},
}
# Paper Table 2: confusion % of failures on TR / OBJxSUB
PAPER_CONFUSION = {
    "cnn-fast": {"tr": 59.4, "objxsub": 71.4},
    "cnn-slow": {"tr": 44.0, "objxsub": 41.7},
    "mstnn-fast": {"tr": 68.8, "objxsub": 65.4},
    "mstnn-slow": {"tr": 0.0, "objxsub": 20.0},
}
OnProgress = Callable[[int, int, RolloutResult], None]  # (done, total, result)


# ---------------------------------------------------------------- inputs
def check_condition(condition: str) -> str:
    if condition not in CONDITIONS:
        raise VMDNNError(f"unknown condition '{condition}'; choose one of {', '.join(CONDITIONS)}")
    return condition


def parse_splits(splits: str | Iterable[str]) -> tuple[str, ...]:
    """'tr,objxsub' or ['tr', 'objxsub'] -> ('tr', 'objxsub'); unknown names are refused."""
    names = splits.split(",") if isinstance(splits, str) else list(splits)
    names = [n.strip().lower() for n in names if n.strip()]
    bad = [n for n in names if n not in EVAL_SPLITS]
    if bad or not names:
        raise VMDNNError(f"unknown split {', '.join(bad) or '(none)'}; choose from {', '.join(EVAL_SPLITS)}")
    return tuple(dict.fromkeys(names))


def check_trials(trials: int | None) -> int | None:
    if trials is not None and trials < 1:
        raise VMDNNError(f"--trials must be at least 1, got {trials}")
    return trials


def check_checkpoint(run_dir: Path, condition: str) -> tuple[Path, dict]:
    """The run's model.pt and its checkpoint dict, if it is a trained network of `condition`."""
    path = Path(run_dir) / CHECKPOINT
    if not path.is_file():
        raise VMDNNError(f"{path}: no checkpoint there; train it with `vmdnn train --condition {condition}`")
    ckpt = load_checkpoint(path)
    kind = ckpt.get("kind", "vmdnn")
    if kind != "vmdnn":
        raise VMDNNError(f"{path}: a '{kind}' checkpoint, not a trained VMDNN")
    stored = ckpt.get("condition") or (ckpt.get("config") or {}).get("condition")
    if stored != condition:
        raise VMDNNError(
            f"{path}: a checkpoint of condition '{stored}', not '{condition}'; check --condition / --run"
        )
    return path, ckpt


def make_specs(
    splits: Sequence[str], seed: int, trials: int | None, counts: dict[str, int] | None = None, workers: int = 1
) -> dict:
    """{split: specs}: the first `trials` (or counts[split], or the whole split) of each split; OBJ
    and OBJxSUB, when not cached, are drawn side by side on `workers` processes."""
    wanted = {s: trials if trials is not None else (counts or {}).get(s) for s in splits}
    return make_splits(wanted, seed, workers)


def seed_everything(seed: int) -> None:
    """The rollouts are deterministic; seed torch too in case a model ever samples."""
    torch.manual_seed(seed)


# ---------------------------------------------------------------- metrics
def trial_record(r: RolloutResult) -> dict:
    v = r.verdict
    return {
        "split": r.spec.split,
        "index": r.spec.index,
        "spec": r.spec.to_dict(),
        "success": bool(v.success),
        "confusion": bool(v.confusion),
        "reason": v.reason,
        "target_lift_cm": round(100 * v.target_lift, 2) + 0.0,  # + 0.0: no "-0.0"
        "other_lift_cm": round(100 * v.other_lift, 2) + 0.0,
        "target_tilt_deg": round(v.target_tilt, 1) + 0.0,
        "target_shift_cm": round(100 * v.target_shift, 2) + 0.0,
        "nearest_at_grasp": v.nearest_at_grasp,
        "seconds": round(r.seconds, 3),
    }


def pc(k: int, n: int) -> float | None:
    return round(100.0 * k / n, 1) if n else None


def aggregate(records: Sequence[dict], wall_seconds: float | None = None) -> dict:
    """n, n_success, pc_success, n_failures, n_confusion, pc_confusion (of failures), reasons."""
    n = len(records)
    ok = sum(r["success"] for r in records)
    conf = sum(r["confusion"] for r in records)
    reasons: dict[str, int] = {}
    for r in records:
        if not r["success"]:
            reasons[r["reason"]] = reasons.get(r["reason"], 0) + 1
    out = {"n": n, "n_success": ok, "pc_success": pc(ok, n), "n_failures": n - ok, "n_confusion": conf,
           "pc_confusion": pc(conf, n - ok), "failure_reasons": reasons}  # fmt: skip
    by_gesture: dict[str, list[dict]] = {}
    for r in records:  # which gestures fail: left/right name a side, tall/long need the objects' shapes
        by_gesture.setdefault((r.get("spec") or {}).get("gesture") or "none", []).append(r)
    out["by_gesture"] = {
        g: {"n": len(rs), "pc_success": pc(sum(r["success"] for r in rs), len(rs)),
            "pc_confusion": pc(sum(r["confusion"] for r in rs), sum(not r["success"] for r in rs))}
        for g, rs in sorted(by_gesture.items())
    }  # fmt: skip
    if wall_seconds is not None:
        out["wall_seconds"] = round(wall_seconds, 2)
        out["seconds_per_trial"] = round(wall_seconds / n, 3) if n else None
    return out


# ---------------------------------------------------------------- outputs
def _fmt(x: float | None) -> str:
    return "–" if x is None else f"{x:.1f}"


def eval_markdown(result: dict) -> str:
    c, agg = result["condition"], result["aggregated"]
    paper_s, paper_c = PAPER_SUCCESS[c], PAPER_CONFUSION[c]

    def ours(split: str, key: str) -> str:
        a = agg.get(split)
        return (
            "not run"
            if a is None
            else f"{_fmt(a[key])} (n={a['n'] if key == 'pc_success' else a['n_failures']})"
        )

    lines = [
        f"# Closed-loop evaluation: {c}",
        "",
        (
            f"Checkpoint `{result['checkpoint']}` (epoch {result.get('checkpoint_epoch')}), "
            f"seed {result['seed']}, trials per split: {result['trials'] or 'the paper counts'}, "
            "judged from physics (see docs/evaluation.md)."
        ),
        "",
        "## Table 1: success %",
        "",
        "| " + " | ".join(["condition", *(SPLIT_TITLES[s] for s in EVAL_SPLITS)]) + " |",
        "|---|" + "---|" * len(EVAL_SPLITS),
        f"| {c} (ours) | " + " | ".join(ours(s, "pc_success") for s in EVAL_SPLITS) + " |",
        f"| {c} (paper) | " + " | ".join(_fmt(paper_s[s]) for s in EVAL_SPLITS) + " |",
        "",
        "## Table 2: confusion % of failures",
        "",
        "| condition | " + " | ".join(SPLIT_TITLES[s] for s in CONFUSION_SPLITS) + " |",
        "|---|" + "---|" * len(CONFUSION_SPLITS),
        f"| {c} (ours) | " + " | ".join(ours(s, "pc_confusion") for s in CONFUSION_SPLITS) + " |",
        f"| {c} (paper) | " + " | ".join(_fmt(paper_c[s]) for s in CONFUSION_SPLITS) + " |",
        "",
        "n: trials (Table 1) or failures (Table 2) behind each of our numbers.",
        "",
        "## Failures by reason",
        "",
    ]
    for s in result["splits"]:
        reasons = agg[s]["failure_reasons"]
        text = ", ".join(f"{k}: {v}" for k, v in sorted(reasons.items(), key=lambda kv: -kv[1])) or "none"
        lines.append(f"- {SPLIT_TITLES[s]}: {text}")
    gestures = sorted({g for s in result["splits"] for g in agg[s].get("by_gesture", {})})
    if gestures:
        lines += ["", "## Success % by gesture (confusion % of failures)", "",
                  "| split | " + " | ".join(gestures) + " |", "|---|" + "---|" * len(gestures)]  # fmt: skip
        for s in result["splits"]:
            cells = agg[s].get("by_gesture", {})
            lines.append(f"| {SPLIT_TITLES[s]} | " + " | ".join(
                f"{_fmt(cells[g]['pc_success'])} ({_fmt(cells[g]['pc_confusion'])})" if g in cells else "–"
                for g in gestures) + " |")  # fmt: skip
    lines += ["", f"Wall time {result['wall_seconds']:.0f} s with {result['workers']} worker(s)."]
    return "\n".join(lines) + "\n"


def _record(results: Sequence[RolloutResult], folder: Path) -> list[Path]:
    from vmdnn_cli.trial_log import write_trial
    from vmdnn_cli.trial_media import write_contact_sheet

    files = []
    for r in results:
        if r.trial is not None:
            mcap = write_trial(folder / r.spec.split / f"{r.spec.name}.mcap", r.trial)
            files += [mcap, write_contact_sheet(r.trial, mcap.with_suffix(".png"))]
    return files


# ---------------------------------------------------------------- the evaluation
def evaluate(
    run_dir: str | Path | None = None,
    condition: str = "mstnn-slow",
    splits: str | Iterable[str] = EVAL_SPLITS,
    trials: int | None = None,
    seed: int = 0,
    workers: int = 2,
    record: int = 0,
    on_progress: OnProgress | None = None,
    on_start: Callable[[int], None] | None = None,
    batch_size: int = BATCH_SIZE,
) -> dict:
    """Roll the run's checkpoint out on each split; write eval.json and eval.md; return the result.

    on_start(total) is called once the specs exist (OBJ / OBJxSUB generation takes ~1 s a spec),
    on_progress(done, total, result) after each rollout. An interrupted evaluation resumes: the
    rollouts it finished are in `<run>/eval.journal.jsonl` and are not run again.
    """
    t_start = time.perf_counter()
    check_condition(condition)
    splits = parse_splits(splits)
    check_trials(trials)
    if record < 0:
        raise VMDNNError(f"--record must be >= 0, got {record}")
    if workers < 1:
        raise VMDNNError(f"--workers must be at least 1, got {workers}")
    run_dir = Path(run_dir) if run_dir is not None else RUNS / condition
    ckpt_path, ckpt = check_checkpoint(run_dir, condition)
    seed_everything(seed)
    specs = make_specs(splits, seed, trials, workers=workers)
    total = sum(len(v) for v in specs.values())
    if on_start is not None:
        on_start(total)
    records, wall, files, done = [], {}, [], 0
    journal = RolloutJournal(run_dir / JOURNAL)
    with RolloutPool(workers, batch_size) as pool:
        for split in splits:  # one split after the other, so each gets its own wall time
            tasks = [RolloutTask(str(ckpt_path), s, None, i < record) for i, s in enumerate(specs[split])]
            t0 = time.perf_counter()

            def progress(k: int, n: int, r: RolloutResult, base: int = done) -> None:
                if on_progress is not None:
                    on_progress(base + k, total, r)

            results = pool.run(tasks, progress, journal)
            wall[split] = time.perf_counter() - t0
            done += len(results)
            records += [trial_record(r) for r in results]
            files += _record(results, run_dir / "rollouts")
    per_split = {s: [r for r in records if r["split"] == s] for s in splits}
    result = {
        "condition": condition,
        "checkpoint": str(ckpt_path),
        "checkpoint_epoch": ckpt.get("epoch"),
        "seed": seed,
        "trials": trials,
        "splits": list(splits),
        "split_sizes": {s: len(specs[s]) for s in splits},
        "full_split_sizes": {s: SPLIT_SIZES[s] for s in splits},
        "workers": workers,
        "batch_size": batch_size,
        "aggregated": {s: aggregate(per_split[s], wall[s]) for s in splits},
        "paper": {"pc_success": PAPER_SUCCESS[condition], "pc_confusion": PAPER_CONFUSION[condition]},
        "per_trial": records,
    }
    result["aggregated"]["overall"] = aggregate(records, sum(wall.values()))
    result["recorded"] = [str(f) for f in files]
    result["resumed"] = journal.resumed  # rollouts taken from an interrupted run's journal
    result["wall_seconds"] = round(time.perf_counter() - t_start, 2)
    json_path = write_json_atomic(result, run_dir / "eval.json")
    md_path = run_dir / "eval.md"
    md_path.write_text(eval_markdown(result))
    journal.discard()
    result["files"] = [str(json_path), str(md_path), *map(str, files)]
    return result
