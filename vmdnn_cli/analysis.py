"""`vmdnn analyze`: what the layers of a trained VMDNN represent (paper §V-B, Fig. 4-6), in numbers and figures.

The TR trials are replayed open loop through the network (sequence mode, vision from the recorded
images) and every trial's V_F, V_S, PFC, M_S, M_F activations are kept. From them:

- `separability`: per layer and task phase, leave-one-out nearest-centroid accuracy of the
  gesture, the target object (kind and side), its kind, its side, its position (10) and the
  pair location (5), on standardised activations, beside chance (the commonest class's share);
- Fig. 4: t-SNE (PCA to 10 dims, perplexity 30) of each layer at the end of the gesture (step
  50), when the task space comes into view (55) and mid-reach (80), one point per trial;
- Fig. 5: t-SNE (perplexity 50) of the whole trajectories of 8 trials (4 target objects, each
  meant by 2 gestures) in PFC, M_S, M_F;
- Fig. 6: the first three PCs over time of PFC, M_S, M_F in one TR trial rolled out closed loop,
  with vision occluded from t = 66 and not, for cnn-fast and mstnn-slow (skipped when untrained).

    result = analyze("mstnn-slow", trials=40, fig6=False)
    result["separability"]["PFC"]["gesture_end"]["gesture"]     # e.g. 0.95; chance 0.25

Writes `analysis.json`, `analysis.md`, `fig4_tsne.png`, `fig5_trajectories.png`,
`fig6_pca_occlusion.png` into `runs/<condition>/analysis/` (or `out`); analysis_report.py draws and writes them.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from vmdnn_cli.dataset import load_trials
from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.evaluate import RUNS, check_checkpoint, check_condition, check_trials, write_json_atomic
from vmdnn_cli.spec import GESTURES, TrialSpec
from vmdnn_cli.timeline import PHASES
from vmdnn_cli.training import load_model, to_float_images

LAYERS = {"v_f": "V_F", "v_s": "V_S", "pfc": "PFC", "m_s": "M_S", "m_f": "M_F"}  # model -> paper name
# Fig. 4's three task phases, as 1-based steps (timeline.PHASES). The network reads the image of
# step t before acting at t: the image at 51 is the one at 50 (the screen; measured on the TR data,
# mean |difference| 0.0), the head turns over 51-54, so 55 is its first view of the task space.
PHASE_STEPS = {
    "gesture_end": PHASES["gesture"][1],  # 50: the end of the human gesture
    "task_space": PHASES["task_space"][1] + 1,  # 55: the task space in view, before attending the target
    "mid_reach": sum(PHASES["reach"]) // 2,  # 80: the middle of the reach
}
PHASE_TITLES = {"gesture_end": "end of gesture", "task_space": "task space in view", "mid_reach": "mid-reach"}
LABELS = {  # what a trial is labelled with for separability
    "gesture": "the human gesture (left, right, tall, long)",
    "target": "the target object's kind and side (tall/long x left/right)",
    "target_kind": "the target object's kind (tall, long)",
    "target_side": "the target object's side (left, right)",
    "target_position": "the target object's position (10: 2 x pair location + 0 left / 1 right)",
    "location": "the pair location of the two objects (5)",
}
FIG5_LAYERS = ("pfc", "m_s", "m_f")
FIG6_CONDITIONS = ("cnn-fast", "mstnn-slow")  # the paper's two opposite cases (Fig. 6)
OCCLUDE_AT = 66  # Fig. 6: vision occluded at the onset of reaching
PCA_DIMS = 10  # §V-B: "the initial dimensions ... set to 10"
PERPLEXITY_FIG4 = 30.0  # §V-B
PERPLEXITY_FIG5 = 50.0  # §V-B
MIN_TRIALS = 4
BATCH = 20  # trials per forward pass
OnProgress = Callable[[int, int, str], None]  # (done, total, stage), as evaluate's (done, total, result)


# ---------------------------------------------------------------- labels
def target_side(spec: TrialSpec) -> str:
    """'left' when the target is the object further to the robot's left (larger y), else 'right'."""
    others = [o for i, o in enumerate(spec.objects) if i != spec.target]
    return "left" if not others or spec.target_object.y > max(o.y for o in others) else "right"


def target_position(spec: TrialSpec) -> str:
    """The target's position: '0'..'9' on the TR grid (2 x location + side), else its x, y in cm."""
    if spec.location >= 0:
        return str(2 * spec.location + (target_side(spec) == "right"))
    o = spec.target_object
    return f"{100 * o.x:.0f},{100 * o.y:.0f}"


def trial_labels(specs: Sequence[TrialSpec]) -> dict[str, list[str]]:
    """{label name: one class name per trial} for every name in LABELS."""
    return {
        "gesture": [s.gesture or "none" for s in specs],
        "target": [f"{s.target_object.kind}-{target_side(s)}" for s in specs],
        "target_kind": [s.target_object.kind for s in specs],
        "target_side": [target_side(s) for s in specs],
        "target_position": [target_position(s) for s in specs],
        "location": [str(s.location) for s in specs],
    }


# ---------------------------------------------------------------- activations
@torch.no_grad()
def collect_activations(
    model, images: torch.Tensor, batch: int = BATCH, on_batch: Callable[[int, int], None] | None = None
) -> dict[str, np.ndarray]:
    """Open-loop activations of uint8 images (N, T, 48, 64): {V_F: (N, T, 660), V_S: (N, T, 120),
    PFC: (N, T, 20), M_S: (N, T, 30), M_F: (N, T, 50)} float32, flattened per step."""
    model.eval()
    device = next(model.parameters()).device
    parts: dict[str, list[np.ndarray]] = {name: [] for name in LAYERS.values()}
    n = len(images)
    for start in range(0, n, batch):
        x = to_float_images(images[start : start + batch], device)  # (b, T, 1, 48, 64)
        _, acts = model(x, return_activations=True)
        for key, name in LAYERS.items():
            a = acts[key]
            parts[name].append(a.reshape(a.shape[0], a.shape[1], -1).float().cpu().numpy())
        if on_batch is not None:
            on_batch(min(start + batch, n), n)
    return {name: np.concatenate(p) for name, p in parts.items()}


# ---------------------------------------------------------------- separability
def standardise(x: np.ndarray) -> np.ndarray:
    """Zero mean, unit variance per feature (constant features stay zero)."""
    x = np.asarray(x, np.float64)
    sd = x.std(0)
    return (x - x.mean(0)) / np.where(sd > 1e-12, sd, 1.0)


def chance_level(y: Sequence) -> float:
    """The share of the commonest class: what always guessing it would score."""
    _, counts = np.unique(np.asarray(y), return_counts=True)
    return float(counts.max() / counts.sum())


def nearest_centroid_accuracy(x: np.ndarray, y: Sequence, standardise_first: bool = True) -> float | None:
    """Leave-one-out accuracy of the nearest class centroid (Euclidean) on rows x (N, D).

    Each sample is classified against the centroids of the other samples: its own class's
    centroid without it, mu_c + (mu_c - x_i) / (n_c - 1), so its squared distance is the full
    one times (n_c / (n_c - 1))^2; a class of one sample has no centroid left (never predicted
    for it). None when fewer than two classes.
    """
    x = standardise(x) if standardise_first else np.asarray(x, np.float64)
    classes, yi, counts = np.unique(np.asarray(y), return_inverse=True, return_counts=True)
    if len(classes) < 2:
        return None
    centroids = np.stack([x[yi == k].mean(0) for k in range(len(classes))])  # (K, D)
    d = ((x[:, None, :] - centroids[None]) ** 2).sum(-1)  # (N, K)
    rows = np.arange(len(x))
    n_own = counts[yi].astype(np.float64)
    alone = n_own < 2
    own = d[rows, yi] * (n_own / np.where(alone, 1.0, n_own - 1)) ** 2
    d[rows, yi] = np.where(alone, np.inf, own)
    return float((d.argmin(1) == yi).mean())


def nearest_neighbour_accuracy(x: np.ndarray, y: Sequence, standardise_first: bool = True) -> float | None:
    """Leave-one-out accuracy of the single nearest other sample's class (Euclidean) on rows x (N, D).

    Unlike the nearest centroid it credits a class made of several tight clusters (a gesture split
    by subject, as t-SNE shows it). None when fewer than two classes."""
    x = standardise(x) if standardise_first else np.asarray(x, np.float64)
    y = np.asarray(y)
    if len(np.unique(y)) < 2:
        return None
    sq = (x * x).sum(1)
    d = sq[:, None] + sq[None] - 2 * x @ x.T
    np.fill_diagonal(d, np.inf)
    return float((y[d.argmin(1)] == y).mean())


def separability(acts: dict[str, np.ndarray], labels: dict[str, list[str]], measure=None) -> dict:
    """{layer: {phase: {label: LOO accuracy}}} at PHASE_STEPS; measure: nearest_centroid_accuracy
    (default) or nearest_neighbour_accuracy."""
    measure = measure or nearest_centroid_accuracy
    out: dict = {}
    for layer, a in acts.items():
        out[layer] = {}
        for phase, step in PHASE_STEPS.items():
            x = a[:, step - 1]
            out[layer][phase] = {k: _round(measure(x, y)) for k, y in labels.items()}
    return out


def _round(v: float | None) -> float | None:
    return None if v is None else round(v, 3)


# ---------------------------------------------------------------- embeddings
def fit_perplexity(perplexity: float, n: int, what: str, notes: list[str]) -> float:
    """t-SNE needs perplexity < n; lower it to (n - 1) / 3 with a note when there are too few points."""
    if n < MIN_TRIALS:
        raise VMDNNError(f"{what}: t-SNE needs at least {MIN_TRIALS} points, got {n}; use more --trials")
    if perplexity < n:
        return perplexity
    lowered = max(1.0, (n - 1) / 3)
    notes.append(f"{what}: perplexity lowered from {perplexity:g} to {lowered:.1f} ({n} points)")
    return lowered


def tsne(x: np.ndarray, perplexity: float, seed: int) -> np.ndarray:
    """(N, D) -> (N, 2): PCA to PCA_DIMS dims first, then t-SNE (paper §V-B)."""
    from sklearn.decomposition import PCA
    from sklearn.manifold import TSNE

    x = np.asarray(x, np.float64)
    dims = min(PCA_DIMS, x.shape[0], x.shape[1])
    z = PCA(n_components=dims, random_state=seed).fit_transform(x)
    return TSNE(n_components=2, perplexity=perplexity, init="pca", learning_rate="auto",
                random_state=seed).fit_transform(z)  # fmt: skip


def pick_fig5_trials(specs: Sequence[TrialSpec], n_targets: int = 4) -> list[int]:
    """Indices of 2 x n_targets trials: n_targets target objects (same kind, position and yaw), each
    meant by two different gestures; first in spec order, one per (kind, side) when possible. Too
    few such pairs: filled with the first other trials."""
    groups: dict[tuple, dict[str, int]] = {}
    for i, s in enumerate(specs):
        o = s.target_object
        key = (o.kind, target_side(s), round(o.x, 3), round(o.y, 3), round(o.yaw, 1))
        groups.setdefault(key, {}).setdefault(s.gesture, i)
    paired = [(k, g) for k, g in groups.items() if len(g) >= 2]
    chosen, kinds = [], set()
    for k, g in paired:  # one per (kind, side) first
        if k[:2] not in kinds and len(chosen) < n_targets:
            chosen.append(g)
            kinds.add(k[:2])
    for k, g in paired:
        if g not in chosen and len(chosen) < n_targets:
            chosen.append(g)
    picked = [
        i for g in chosen for i in sorted(g.values(), key=lambda i: GESTURES.index(specs[i].gesture))[:2]
    ]
    picked += [i for i in range(len(specs)) if i not in picked][: 2 * n_targets - len(picked)]
    return picked


def pca_over_time(runs: dict[str, np.ndarray], n: int = 3) -> dict[str, np.ndarray]:
    """{case: (T, D)} -> {case: (T, n)}: the first n PCs of all cases' steps together (shared axes)."""
    from sklearn.decomposition import PCA

    stacked = np.concatenate(list(runs.values()))
    pca = PCA(n_components=min(n, *stacked.shape)).fit(stacked)
    return {case: pca.transform(a) for case, a in runs.items()}


def divergence(open_loop: np.ndarray, occluded: np.ndarray, start: int = OCCLUDE_AT) -> float:
    """RMS difference of two (T, D) activation runs from step `start` on, over the RMS spread of
    the non-occluded run about its mean there (0: the same path; ~1.4: unrelated)."""
    a, b = open_loop[start - 1 :], occluded[start - 1 :]
    spread = np.sqrt(((a - a.mean(0)) ** 2).sum(1).mean())
    return float(np.sqrt(((a - b) ** 2).sum(1).mean()) / max(spread, 1e-12))


# ---------------------------------------------------------------- Fig. 6 rollouts
def _solved(run_dir: Path) -> set[str]:
    """The specs (as sorted JSON) that a run's eval.json records as successes; empty without one."""
    try:
        per_trial = json.loads((run_dir / "eval.json").read_text())["per_trial"]
    except (OSError, ValueError, KeyError, TypeError):
        return set()
    return {
        json.dumps(r["spec"], sort_keys=True) for r in per_trial if isinstance(r, dict) and r.get("success")
    }


def pick_fig6_trial(specs: Sequence[TrialSpec], run_dirs: dict[str, Path]) -> tuple[int, str]:
    """(index, why): the first trial that mstnn-slow solved in its eval.json, preferring one that
    cnn-fast solved too (the paper's Fig. 6 shows such a case); else the first trial."""
    solved = {c: _solved(run_dirs[c]) for c in ("mstnn-slow", "cnn-fast")}
    keys = [json.dumps(json.loads(json.dumps(s.to_dict())), sort_keys=True) for s in specs]
    scores = [tuple(k in solved[c] for c in solved) for k in keys]
    best = max(range(len(specs)), key=scores.__getitem__)  # the first of the best
    by = [c for c, ok in zip(solved, scores[best]) if ok]
    why = (
        f"solved without occlusion by {' and '.join(by)} (eval.json)"
        if by
        else "no eval.json success: the first"
    )
    return best, why


def fig6_rollouts(
    runs_root: Path, spec: TrialSpec, on_progress: OnProgress | None = None, run_dirs: dict | None = None
) -> tuple[dict, dict[str, str]]:
    """Closed-loop rollouts of `spec`, vision occluded from OCCLUDE_AT and not, for FIG6_CONDITIONS:
    ({condition: {"open": RolloutResult, "occluded": RolloutResult}}, {skipped condition: why})."""
    from vmdnn_cli.rollout import RolloutPool, RolloutTask

    found, skipped = {}, {}
    for c in FIG6_CONDITIONS:
        folder = (run_dirs or {}).get(c, runs_root / c)
        try:
            found[c] = str(check_checkpoint(folder, c)[0])
        except VMDNNError as e:
            skipped[c] = str(e)
    tasks = [RolloutTask(path, spec, t, record=True) for path in found.values() for t in (None, OCCLUDE_AT)]
    if not tasks:
        return {}, skipped

    def progress(done: int, total: int, _) -> None:
        if on_progress is not None:
            on_progress(done, total, "fig 6 rollouts")

    with RolloutPool(workers=1) as pool:
        results = pool.run(tasks, progress)
    return {c: {"open": results[2 * k], "occluded": results[2 * k + 1]} for k, c in enumerate(found)}, skipped


# ---------------------------------------------------------------- the analysis
def analyze(
    condition: str = "mstnn-slow",
    data: str | Path = "data/tr",
    runs: str | Path = RUNS,
    out: str | Path | None = None,
    trials: int | None = None,
    seed: int = 0,
    run_dir: str | Path | None = None,
    fig6: bool = True,
    fig6_trial: int | None = None,
    on_progress: OnProgress | None = None,
) -> dict:
    """Replay the TR trials through runs/<condition>/model.pt, measure separability, draw Fig. 4-6.

    Returns the content of analysis.json plus "files". on_progress(done, total, stage) after each
    forward batch, t-SNE panel and rollout.
    """
    from vmdnn_cli import analysis_report as report

    t0 = time.perf_counter()
    check_condition(condition)
    check_trials(trials)
    runs = Path(runs)
    run_dir = Path(run_dir) if run_dir is not None else runs / condition
    ckpt_path, _ = check_checkpoint(run_dir, condition)
    ts = load_trials(data)
    n = len(ts) if trials is None else min(trials, len(ts))
    notes = [] if trials is None or trials <= len(ts) else [f"--trials {trials}: {data} holds only {len(ts)}"]
    if n < MIN_TRIALS:
        raise VMDNNError(f"{data}: {n} trials; the analysis needs at least {MIN_TRIALS}")
    if fig6_trial is not None and not 0 <= fig6_trial < n:
        raise VMDNNError(f"--fig6-trial must be in 0..{n - 1}, got {fig6_trial}")
    specs = ts.specs[:n]
    out = Path(out) if out is not None else run_dir / "analysis"
    out.mkdir(parents=True, exist_ok=True)
    model, ckpt = load_model(ckpt_path)

    def tick(stage: str, done: int, total: int) -> None:
        if on_progress is not None:
            on_progress(done, total, stage)

    acts = collect_activations(model, ts.images[:n], on_batch=lambda d, t: tick("activations", d, t))
    labels = trial_labels(specs)
    sep = separability(acts, labels)
    sep_nn = separability(acts, labels, nearest_neighbour_accuracy)
    chance = {k: chance_level(y) for k, y in labels.items()}

    # Fig. 4: one t-SNE per layer x phase
    p4 = fit_perplexity(PERPLEXITY_FIG4, n, "fig 4", notes)
    emb4, k = {}, 0
    for layer, a in acts.items():
        for phase, step in PHASE_STEPS.items():
            emb4[layer, phase] = tsne(a[:, step - 1], p4, seed)
            k += 1
            tick("fig 4 t-SNE", k, len(acts) * len(PHASE_STEPS))
    files = [report.plot_fig4(emb4, labels, out / "fig4_tsne.png", condition)]

    # Fig. 5: whole trajectories of 8 trials, all steps embedded together
    picked = pick_fig5_trials(specs)
    T = acts["PFC"].shape[1]
    p5 = fit_perplexity(PERPLEXITY_FIG5, len(picked) * T, "fig 5", notes)
    emb5 = {}
    for j, key in enumerate(FIG5_LAYERS):
        layer = LAYERS[key]
        a = acts[layer][picked]  # (8, T, D)
        emb5[layer] = tsne(a.reshape(-1, a.shape[-1]), p5, seed).reshape(len(picked), T, 2)
        tick("fig 5 t-SNE", j + 1, len(FIG5_LAYERS))
    files.append(report.plot_fig5(emb5, [specs[i] for i in picked], out / "fig5_trajectories.png", condition))

    # Fig. 6: closed loop, occluded from t = 66 and not
    run_dirs = {c: run_dir if c == condition else runs / c for c in FIG6_CONDITIONS}
    why = "chosen with --fig6-trial"
    if fig6_trial is None:
        fig6_trial, why = pick_fig6_trial(specs, run_dirs)
    f6: dict = {
        "trial": ts.names[fig6_trial],
        "why": why,
        "occlude_from": OCCLUDE_AT,
        "conditions": {},
        "skipped": {},
    }
    if fig6:
        rolled, f6["skipped"] = fig6_rollouts(runs, specs[fig6_trial], on_progress, run_dirs)
        pcs: dict = {}
        for c, pair in rolled.items():
            per = {case: pair[case].trial.activations for case in ("open", "occluded")}
            pcs[c] = {layer: pca_over_time({case: per[case][layer].reshape(T, -1) for case in per})
                      for layer in ("PFC", "M_S", "M_F")}  # fmt: skip
            f6["conditions"][c] = {
                **{case: {"success": bool(r.verdict.success), "reason": r.verdict.reason} for case, r in pair.items()},
                "divergence": {layer: round(divergence(per["open"][layer].reshape(T, -1),
                                                       per["occluded"][layer].reshape(T, -1)), 3)
                               for layer in ("PFC", "M_S", "M_F")},
            }  # fmt: skip
        if pcs:
            files.append(report.plot_fig6(pcs, f6, specs[fig6_trial], out / "fig6_pca_occlusion.png"))
        else:
            notes.append("fig 6 not drawn: no cnn-fast or mstnn-slow checkpoint")
    else:
        notes.append("fig 6 not drawn (switched off)")

    result = {
        "condition": condition,
        "checkpoint": str(ckpt_path),
        "checkpoint_epoch": ckpt.get("epoch"),
        "data": str(data),
        "n_trials": n,
        "trials": ts.names[:n],
        "seed": seed,
        "method": "leave-one-out nearest class centroid (Euclidean) on standardised activations, one "
        "point per trial at each phase step; open loop on the recorded TR images; separability_1nn: "
        "leave-one-out nearest neighbour, which credits classes made of several clusters",
        "phases": PHASE_STEPS,
        "layers": list(LAYERS.values()),
        "labels": LABELS,
        "n_classes": {k: len(set(y)) for k, y in labels.items()},
        "chance": {k: round(v, 3) for k, v in chance.items()},
        "separability": sep,
        "separability_1nn": sep_nn,
        "claims": report.check_claims(sep, chance),
        "tsne": {"pca_dims": PCA_DIMS, "perplexity_fig4": p4, "perplexity_fig5": p5, "random_state": seed},
        "fig5_trials": [ts.names[i] for i in picked],
        "fig6": f6,
        "notes": notes,
    }
    result["wall_seconds"] = round(time.perf_counter() - t0, 1)
    json_path = out / "analysis.json"
    md_path = out / "analysis.md"
    md_path.write_text(report.analysis_markdown(result))
    result["files"] = [str(json_path), str(md_path), *map(str, files)]
    write_json_atomic(result, json_path)
    return result
