"""The report of `vmdnn analyze`: Fig. 4, 5, 6 (matplotlib, Agg backend), §V-B's claims against the
numbers, and analysis.md; analysis.py computes what they show.

Each figure takes what analysis.py computed and a path, and returns the path of the PNG:

    plot_fig4(embeddings, labels, "fig4_tsne.png")       # {(layer, phase): (N, 2)}, trial_labels(specs)
    plot_fig5(trajectories, specs, "fig5_trajectories.png")   # {layer: (8, T, 2)}
    plot_fig6(pcs, fig6_info, spec, "fig6_pca_occlusion.png") # {condition: {layer: {case: (T, 3)}}}
    check_claims(separability, chance)                        # [{panel, claim, ..., accuracy, reading}]
    Path("analysis.md").write_text(analysis_markdown(result))  # result: the content of analysis.json
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vmdnn_cli.analysis import LABELS, PHASE_STEPS, PHASE_TITLES, target_position, target_side
from vmdnn_cli.spec import GESTURES, TrialSpec
from vmdnn_cli.timeline import PHASES

# §V-B's claims about Fig. 4 panels: (panel, claim, layer, phase, label)
CLAIMS = (
    ("b", "V_F with the task space in view clusters by pair location", "V_F", "task_space", "location"),
    ("e", "V_S with the task space in view: pair location ...", "V_S", "task_space", "location"),
    ("e", "... with the target's kind separated within", "V_S", "task_space", "target_kind"),
    ("c", "V_F at mid-reach: the target's position", "V_F", "mid_reach", "target_position"),
    ("f", "V_S at mid-reach: the target's position", "V_S", "mid_reach", "target_position"),
    ("f", "V_S at mid-reach: the target's kind", "V_S", "mid_reach", "target_kind"),
    ("g", "PFC after the gesture: four gesture clusters", "PFC", "gesture_end", "gesture"),
    ("i", "PFC at mid-reach: clusters of specific target objects", "PFC", "mid_reach", "target_position"),
    ("i", "PFC at mid-reach: target kind and side", "PFC", "mid_reach", "target"),
    ("i", "PFC at mid-reach: target side", "PFC", "mid_reach", "target_side"),
    ("j", "M_S at the end of the gesture: four gesture clusters", "M_S", "gesture_end", "gesture"),
    ("k", "M_S with the task space in view: four gesture clusters", "M_S", "task_space", "gesture"),
    ("l", "M_S at mid-reach: the target's kind", "M_S", "mid_reach", "target_kind"),
    ("l", "M_S at mid-reach: the target's position (less clear than PFC)", "M_S", "mid_reach", "target_position"),
    ("o", "M_F at mid-reach: the target's position (less clear than PFC, M_S)", "M_F", "mid_reach", "target_position"),
)  # fmt: skip

GESTURE_COLOURS = dict(zip(GESTURES, ("tab:blue", "tab:orange", "tab:green", "tab:red")))
KIND_MARKERS = {"tall": "^", "long": "s"}
PHASE_MARKERS = dict(zip(PHASES, ("o", "s", "D", "v", "^", "P", "*")))
PC_COLOURS = ("tab:blue", "tab:orange", "tab:green")


def reading(acc: float | None, chance: float) -> str:
    """A word for an accuracy: clear (>= 0.9), partial (half-way from chance to 1), weak (+0.1), none."""
    if acc is None:
        return "n/a"
    if acc >= 0.9:
        return "clear"
    if acc >= chance + 0.5 * (1 - chance):
        return "partial"
    return "weak" if acc >= chance + 0.1 else "none"


def check_claims(sep: dict, chance: dict[str, float]) -> list[dict]:
    """One row per CLAIMS entry: the accuracy that tests it, chance and a reading."""
    rows = []
    for panel, claim, layer, phase, label in CLAIMS:
        acc = sep[layer][phase][label]
        rows.append({"panel": panel, "claim": claim, "layer": layer, "phase": phase, "label": label,
                     "accuracy": acc, "chance": round(chance[label], 3),
                     "reading": reading(acc, chance[label])})  # fmt: skip
    return rows


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _bare(ax) -> None:
    """The paper drops the t-SNE axes: only relations between points matter."""
    ax.set_xticks([])
    ax.set_yticks([])


def _gesture_legend(fig, plt, kinds: bool = True, phases: bool = False) -> None:
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], color=c, marker="o", ls="", label=f"gesture {g}") for g, c in GESTURE_COLOURS.items()
    ]
    if kinds:
        handles += [
            Line2D([], [], color="grey", marker=m, ls="", label=f"target {k}")
            for k, m in KIND_MARKERS.items()
        ]
    if phases:
        handles += [Line2D([], [], color="k", marker=m, ls="", mfc="none", label=f"{p} starts")
                    for p, m in PHASE_MARKERS.items()]  # fmt: skip
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 8), fontsize=8, frameon=False)


def _uncrowded(y: np.ndarray, cells: int = 45) -> list[int]:
    """The points whose number fits: one per cell of a cells x cells grid over the panel (as the
    paper, numbers that would overlap are left out)."""
    lo, span = y.min(0), np.ptp(y, 0) + 1e-12
    taken, keep = set(), []
    for i, (a, b) in enumerate(((y - lo) / span * (cells - 1)).round().astype(int)):
        if (a, b) not in taken:
            taken.add((a, b))
            keep.append(i)
    return keep


def plot_fig4(embeddings: dict, labels: dict[str, list[str]], path: Path, condition: str = "") -> Path:
    """Rows = phases, columns = layers; one point per trial: colour = gesture, marker = target
    kind, number = target position (analysis.target_position), where it does not overlap."""
    plt = _plt()
    layers = list(dict.fromkeys(layer for layer, _ in embeddings))
    phases = list(dict.fromkeys(phase for _, phase in embeddings))
    fig, axes = plt.subplots(len(phases), len(layers), figsize=(3.0 * len(layers), 3.0 * len(phases) + 0.6),
                             squeeze=False)  # fmt: skip
    gestures, kinds, positions = labels["gesture"], labels["target_kind"], labels["target_position"]
    for r, phase in enumerate(phases):
        for c, layer in enumerate(layers):
            ax, y = axes[r][c], embeddings[layer, phase]
            for kind, marker in KIND_MARKERS.items():
                for g, colour in GESTURE_COLOURS.items():
                    m = [i for i in range(len(y)) if gestures[i] == g and kinds[i] == kind]
                    if m:
                        ax.scatter(y[m, 0], y[m, 1], c=colour, marker=marker, s=14, alpha=0.8, linewidths=0)
            for i in _uncrowded(y):
                ax.annotate(
                    positions[i], y[i], fontsize=5, alpha=0.7, xytext=(2, 2), textcoords="offset points"
                )
            _bare(ax)
            if r == 0:
                ax.set_title(layer)
            if c == 0:
                ax.set_ylabel(f"{PHASE_TITLES[phase]} (t={PHASE_STEPS[phase]})")
    _gesture_legend(fig, plt)
    fig.suptitle(f"{condition}: t-SNE of each layer at three task phases (cf. paper Fig. 4); "
                 "number = target position", fontsize=10)  # fmt: skip
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return Path(path)


def plot_fig5(
    trajectories: dict[str, np.ndarray], specs: Sequence[TrialSpec], path: Path, condition: str = ""
) -> Path:
    """One panel per layer; one line per trial (colour = gesture), markers where each phase
    starts, an arrow at the end and the target object written beside it."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(trajectories), figsize=(5.0 * len(trajectories), 5.4), squeeze=False)
    styles = ("-", "--", ":", "-.")
    targets = list(dict.fromkeys((s.target_object.kind, target_position(s)) for s in specs))
    for ax, (layer, traj) in zip(axes[0], trajectories.items()):
        drawn: set[tuple] = set()
        for s, y in zip(specs, traj):
            colour = GESTURE_COLOURS.get(s.gesture, "k")
            target = (s.target_object.kind, target_position(s))
            ls = styles[targets.index(target) % len(styles)]
            ax.plot(y[:, 0], y[:, 1], ls, color=colour, lw=1.0, alpha=0.8)
            for phase, (first, _) in PHASES.items():
                if first <= len(y):
                    ax.plot(*y[first - 1], PHASE_MARKERS[phase], color=colour, mfc="none", ms=6)
            ax.annotate("", y[-1], y[-2], arrowprops={"arrowstyle": "->", "color": colour})
            if target not in drawn:  # the target written once, at the end of its first trial
                drawn.add(target)
                ax.annotate(f"{s.target_object.kind} {target_side(s)} p{target_position(s)}", y[-1], fontsize=7,
                            xytext=(3, 3), textcoords="offset points")  # fmt: skip
        _bare(ax)
        ax.set_title(layer)
    _gesture_legend(fig, plt, kinds=False, phases=True)
    fig.suptitle(f"{condition}: t-SNE trajectories of {len(specs)} trials, {len(targets)} target objects "
                 "x 2 gestures (line style = target; cf. paper Fig. 5)", fontsize=10)  # fmt: skip
    fig.tight_layout(rect=(0, 0.07, 1, 0.96))
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return Path(path)


def plot_fig6(pcs: dict, info: dict, spec: TrialSpec, path: Path) -> Path:
    """Rows = PFC, M_S, M_F; columns = conditions; PC1-3 over time, solid = vision on, dashed =
    occluded from info["occlude_from"] (PCs fitted on both runs together)."""
    plt = _plt()
    conditions = list(pcs)
    layers = list(next(iter(pcs.values())))
    fig, axes = plt.subplots(len(layers), len(conditions), figsize=(max(7.0, 6.0 * len(conditions)), 2.4 * len(layers) + 1.2),
                             squeeze=False, sharex=True)  # fmt: skip
    t0 = info["occlude_from"]
    for c, cond in enumerate(conditions):
        res = info["conditions"][cond]
        ok = {case: "success" if res[case]["success"] else "failure" for case in ("open", "occluded")}
        for r, layer in enumerate(layers):
            ax = axes[r][c]
            for case, ls in (("open", "-"), ("occluded", "--")):
                y = pcs[cond][layer][case]
                steps = np.arange(1, len(y) + 1)
                for k in range(y.shape[1]):
                    ax.plot(steps, y[:, k], ls, color=PC_COLOURS[k], lw=1.1)
            ax.axvline(t0, color="k", lw=0.7, alpha=0.6)
            for first, _ in list(PHASES.values())[1:]:
                ax.axvline(first, color="grey", lw=0.4, alpha=0.4)
            ax.set_ylabel(f"{layer} PCs")
            if r == 0:
                ax.set_title(f"{cond}: vision on {ok['open']}, occluded {ok['occluded']}", fontsize=10)
            ax.text(0.01, 0.03, f"divergence after t={t0}: {res['divergence'][layer]:.2f}",
                    transform=ax.transAxes, fontsize=7)  # fmt: skip
        axes[-1][c].set_xlabel("step")
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=c, label=f"PC{k + 1}") for k, c in enumerate(PC_COLOURS)]
    handles += [
        Line2D([], [], color="k", label="vision on"),
        Line2D([], [], color="k", ls="--", label=f"occluded from t={t0}"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=8, frameon=False)
    fig.suptitle(f"{info['trial']} ({spec.gesture} -> {spec.target_object.kind} {target_side(spec)}), closed loop:\n"
                 f"first three PCs, vision occluded from t={t0} (dashed) or not (cf. paper Fig. 6)", fontsize=10)  # fmt: skip
    fig.tight_layout(rect=(0, 0.04, 1, 0.95))
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return Path(path)


def analysis_markdown(result: dict) -> str:
    labels, chance = list(LABELS), result["chance"]
    lines = [
        f"# Internal representations: {result['condition']}",
        "",
        (
            f"Checkpoint `{result['checkpoint']}` (epoch {result['checkpoint_epoch']}), {result['n_trials']} "
            f"TR trials from `{result['data']}`, open loop (vision from the recorded images), seed {result['seed']}."
        ),
        "",
        "## Separability (leave-one-out nearest-centroid accuracy, standardised activations)",
        "",
        "| layer | phase (step) | " + " | ".join(labels) + " |",
        "|---|---|" + "---|" * len(labels),
    ]
    for layer, phases in result["separability"].items():
        for phase, accs in phases.items():
            cells = ["–" if accs[k] is None else f"{accs[k]:.2f}" for k in labels]
            lines.append(
                f"| {layer} | {PHASE_TITLES[phase]} ({PHASE_STEPS[phase]}) | " + " | ".join(cells) + " |"
            )
    lines.append("| chance | | " + " | ".join(f"{chance[k]:.2f}" for k in labels) + " |")
    if "separability_1nn" in result:
        lines += ["", "## Separability (leave-one-out nearest neighbour: credits classes made of several clusters)",
                  "", "| layer | phase (step) | " + " | ".join(labels) + " |", "|---|---|" + "---|" * len(labels)]  # fmt: skip
        for layer, phases in result["separability_1nn"].items():
            for phase, accs in phases.items():
                cells = ["–" if accs[k] is None else f"{accs[k]:.2f}" for k in labels]
                lines.append(f"| {layer} | {PHASE_TITLES[phase]} ({PHASE_STEPS[phase]}) | " + " | ".join(cells) + " |")
    lines += ["", "Classes: " + "; ".join(f"{k}: {v}" for k, v in LABELS.items()) + ".", "",
              ("Chance is the commonest class's share. Well below chance means not represented: TR is balanced "
               "(each object configuration comes with every gesture), so a trial left out is missing from its own "
               "class only, and its near-twins in the other classes win."), "",
              "## §V-B's claims (Fig. 4 panels) against these numbers", "",
              "| panel | claim | layer, phase | label | accuracy | chance | reading |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for c in result["claims"]:
        acc = "–" if c["accuracy"] is None else f"{c['accuracy']:.2f}"
        lines.append(f"| ({c['panel']}) | {c['claim']} | {c['layer']}, {PHASE_TITLES[c['phase']]} | "
                     f"{c['label']} | {acc} | {c['chance']:.2f} | {c['reading']} |")  # fmt: skip
    lines += ["", "Reading: clear >= 0.90; partial: at least half-way from chance to 1; weak: chance + 0.10; else none.", ""]  # fmt: skip
    f6 = result["fig6"]
    if f6.get("conditions"):
        lines += [f"## Fig. 6: {f6['trial']} closed loop, vision occluded from t = {f6['occlude_from']}", "",
                  "| condition | success (not occluded) | success (occluded) | "
                  + " | ".join(f"divergence {k}" for k in ("PFC", "M_S", "M_F")) + " |", "|---|---|---|---|---|---|"]  # fmt: skip
        for c, d in f6["conditions"].items():
            div = " | ".join(f"{d['divergence'][k]:.2f}" for k in ("PFC", "M_S", "M_F"))
            lines.append(f"| {c} | {d['open']['success']} | {d['occluded']['success']} | {div} |")
        lines += ["", (f"Divergence: RMS distance of the occluded from the non-occluded activations from "
                       f"t = {f6['occlude_from']} on, over the non-occluded run's RMS spread (0: same path)."), ""]  # fmt: skip
    for c, why in f6.get("skipped", {}).items():
        lines.append(f"- Fig. 6 skipped {c}: {why}")
    lines += [f"- {n}" for n in result["notes"]]
    return "\n".join(lines).rstrip() + "\n"
