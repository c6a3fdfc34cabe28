"""The results page of a reproduction: Markdown tables and figures read from the files the stages wrote.

Reads `<runs>/<condition>/{fit,eval}.json`, `<runs>/occlusion.json|png`, `<runs>/<condition>/analysis/`
and the stage wall times of `<runs>/reproduce.json`; copies the figures next to the page
(`<page dir>/img/results-<plan>/`, or `img/<page name>/` for a page named otherwise, so another
page leaves the plan page's figures alone) so the page renders wherever it is opened. Missing
pieces are written as "not run" rows, never invented.

    write_results_page(plan, state)   # -> [page path, figure paths...]
"""

from __future__ import annotations

import json
import shutil
from datetime import UTC, datetime
from pathlib import Path

from vmdnn_cli.evaluate import CONFUSION_SPLITS, EVAL_SPLITS, PAPER_CONFUSION, PAPER_SUCCESS, SPLIT_TITLES
from vmdnn_cli.model_config import CONDITIONS


def _read(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _f(x, digits: int = 1) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]


def _eval_tables(runs: Path, conditions) -> list[str]:
    evals = {c: _read(runs / c / "eval.json") for c in conditions}
    rows1, rows2 = [], []
    for c in conditions:
        agg = (evals[c] or {}).get("aggregated", {})
        rows1.append(
            [c] + [f"{_f(agg.get(s, {}).get('pc_success'))} ({_f(PAPER_SUCCESS[c][s])})" for s in EVAL_SPLITS]
        )
        rows2.append(
            [c]
            + [
                f"{_f(agg.get(s, {}).get('pc_confusion'))} ({_f(PAPER_CONFUSION[c][s])})"
                for s in CONFUSION_SPLITS
            ]
        )
    n = {s: a.get("n") for e in evals.values() if e for s, a in e.get("aggregated", {}).items()}
    counts = ", ".join(f"{SPLIT_TITLES[s]} {n[s]}" for s in EVAL_SPLITS if s in n) or "no eval.json found"
    out = ["## Table 1: closed-loop success % (ours (paper))", "",
           f"Judged from physics; trials per split: {counts}.", ""]  # fmt: skip
    out += _table(["condition"] + [SPLIT_TITLES[s] for s in EVAL_SPLITS], rows1)
    out += ["", "## Table 2: confusion % of failures (ours (paper))", ""]
    out += _table(["condition"] + [SPLIT_TITLES[s] for s in CONFUSION_SPLITS], rows2)
    return out


def _fit_table(runs: Path, conditions) -> list[str]:
    rows = []
    for c in conditions:
        fit = _read(runs / c / "fit.json")
        if fit is None:
            rows.append([c, "not run", "", "", "", "", ""])
            continue
        phase = fit.get("joint_err_deg_by_phase", {})
        rows.append([c, str(fit.get("epoch")), _f(fit["joint_err_deg"], 2), _f(fit.get("joint_err_deg_p95"), 1),
                     _f(phase.get("reach"), 2), _f(fit.get("grasp_pose_err_deg"), 1),
                     f"{_f(fit['grasp_err'], 3)} / {_f(fit['foveation_err'], 3)}"])  # fmt: skip
    return ["## Open-loop fit on the training trials", "",
            ("Vision fed from the recorded trials; median |error| of the decoded outputs (the grasp pose: "
             "the largest arm-joint error at step 100, median over the trials)."), ""] + _table(
        ["condition", "epochs", "joints (deg)", "joints p95 (deg)", "reach phase (deg)",
         "grasp pose, worst arm joint (deg)", "grasp / foveation (levels)"],
        rows,
    )  # fmt: skip


def _dagger_table(runs: Path, conditions) -> list[str]:
    rows = []
    for c in conditions:
        d = _read(runs / c / "dagger.json")
        for r in (d or {}).get("rounds", []):
            ok = r.get("rollout_success")
            rows.append([c, str(r["round"]), f"{r['beta']:g}", "–" if ok is None else f"{100 * ok:.1f}",
                         str(r.get("epoch", "–")), _f(r.get("fit", {}).get("grasp_pose_err_deg"), 1),
                         _f((r.get("rollout_seconds") or 0) + (r.get("train_seconds") or 0), 0)])  # fmt: skip
    out = ["## DAgger rounds before the evaluation (not in the paper)", ""]
    if not rows:
        return out + ["Not run (off by default: `vmdnn reproduce --dagger-rounds K`, or `vmdnn dagger` on a run)."]
    return out + [
        ("Each round rolls the network out on the TR configurations (the scene executes beta x the "
         "tutor's plan + (1 - beta) x the network), keeps those images with the tutor's plan as the "
         "teaching signal and trains on; with beta 0 a round's rollout success is the closed-loop TR "
         "success of the network before it."), "",
    ] + _table(["condition", "round", "beta", "rollout success %", "epochs after", "grasp pose (deg)", "seconds"],
               rows)  # fmt: skip


def _occlusion(runs: Path, img: Path, rel: Path) -> tuple[list[str], list[Path]]:
    occ = _read(runs / "occlusion.json")
    out = ["## Fig. 3: success % with vision blanked from step T", ""]
    if occ is None:
        return out + ["Not run (`vmdnn occlude`)."], []
    times = [str(t) for t in occ["times"]]
    rows = []
    for c in occ["conditions"]:
        for s, cells in occ["pc_success"][c].items():
            base = occ.get("no_occlusion", {}).get(c, {}).get(s, {}).get("pc_success")
            rows.append([c, SPLIT_TITLES.get(s, s)] + [_f(cells.get(t)) for t in times] + [_f(base)])
    trials = ", ".join(f"{SPLIT_TITLES.get(s, s)} {n}" for s, n in occ["trials"].items())
    out += [f"Trials: {trials}. The paper gives Fig. 3 as a plot only (no table).", ""]
    out += _table(["condition", "split"] + [f"T={t}" for t in times] + ["no occlusion"], rows)
    files = []
    png = runs / "occlusion.png"
    if png.exists():
        files.append(Path(shutil.copy(png, img / "occlusion.png")))
        out += ["", f"![Fig. 3]({(rel / 'occlusion.png').as_posix()})"]
    return out, files


def _analysis(runs: Path, conditions, img: Path, rel: Path) -> tuple[list[str], list[Path]]:
    out, files = ["## Fig. 4-6: internal representations (§V-B)", ""], []
    found = False
    for c in conditions:
        folder = runs / c / "analysis"
        if not folder.is_dir():
            continue
        found = True
        out += [f"### {c}", ""]
        md = folder / "analysis.md"
        if md.exists():
            body = md.read_text().strip().splitlines()
            out += [("###" + ln) if ln.startswith("#") else ln for ln in body] + [""]  # below "### <condition>"
        for png in sorted(folder.glob("*.png")):
            name = f"{c}_{png.name}"
            files.append(Path(shutil.copy(png, img / name)))
            out += [f"![{c} {png.stem}]({(rel / name).as_posix()})", ""]
    if not found:
        out.append("Not run (`vmdnn analyze`).")
    return out, files


def write_results_page(plan, state: dict, page_only: bool = False) -> list[Path]:
    """Write plan.results (Markdown) and copy its figures beside it; returns the files written."""
    runs, page = Path(plan.runs), Path(plan.results)
    page.parent.mkdir(parents=True, exist_ok=True)
    # the plan's own page keeps img/results-<plan>/; another page (--results) gets img/<its stem>/,
    # so writing it leaves the plan page's figures alone
    rel = Path("img") / (f"results-{plan.name}" if page.stem == "results" else page.stem)
    img = page.parent / rel
    img.mkdir(parents=True, exist_ok=True)
    conditions = [c for c in CONDITIONS if c in plan.conditions]
    m = state.get("machine", {})
    packages = "".join(f", {k} {v}" for k, v in m.get("versions", {}).items() if k != "torch" and v)
    processor = f"{m['cpu']['model']}, " if m.get("cpu", {}).get("model") else ""
    lines = [
        f"# VMDNN reproduction: results ({plan.name} plan)",
        "",
        (
            f"Written by `vmdnn reproduce{' --quick' if plan.name == 'quick' else ''}"
            f"{' --page-only' if page_only else ''}` on "
            f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC. Machine: {m.get('platform', '?')}, "
            f"{processor}{m.get('cpu_cores', '?')} CPU cores, Python {m.get('python', '?')}, torch {m.get('torch', '?')}{packages}. "
            f"Data in `{plan.data}`, runs in `{runs}`."
        ),
        "",
    ]
    if plan.name != "full":
        lines += [
            (
                "**A small-scale run** (few trials, few epochs): it checks that the chain works, its "
                "numbers are not the reproduction. `vmdnn reproduce` runs the full scale."
            ),
            "",
        ]
    lines += _eval_tables(runs, conditions) + [""]
    lines += _fit_table(runs, conditions) + [""]
    lines += _dagger_table(runs, conditions) + [""]
    occ_lines, files = _occlusion(runs, img, rel)
    lines += occ_lines + [""]
    ana_lines, ana_files = _analysis(runs, conditions, img, rel)
    lines += ana_lines + [""]
    files += ana_files
    rows = [[name, _f(s.get("seconds"), 1)] for name, s in state.get("stages", {}).items()]
    total = sum(s.get("seconds", 0) for s in state.get("stages", {}).values())
    lines += ["## Wall times", ""]
    if rows:
        lines += _table(["stage", "seconds"], rows + [["total", _f(total, 1)]]) + [""]
    else:
        why = (
            f"Not recorded: no stage of `{runs / 'reproduce.json'}` ran through `vmdnn reproduce` (the "
            "outputs above come from the stage commands run one by one; their times are in the run "
            "folders' logs and in docs/training.md, docs/experiments.md)."
        )
        lines += [why, ""]
    page.write_text("\n".join(lines))
    return [page, *files]
