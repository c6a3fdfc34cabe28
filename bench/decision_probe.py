"""Diagnostic: can the robot's eye tell the two boxes apart, and does a trained network use it?

    python bench/decision_probe.py runs/mstnn-slow [--data data] [--seeds 3] [--perturbed FOLDER]

Two measurements about the attend decision (docs/evaluation.md, "telling tall from long"):

1. *Readable*: a small CNN (three strided convolutions, trained here from scratch) learns from the
   tutor's view at step 55 (the table centre, before the head turns to the target) which side the
   tall box is on. Trained on the TR trials, tested on OBJ and OBJ×SUB (random placements).
   High test accuracy means the 64 × 48 image shows the shapes; it needs no trained run.
2. *Used*: linear probes (logistic regression, trained on TR, tested on OBJ + OBJ×SUB) on the run's
   open-loop activations per layer at steps 55-65: which side the tall box is on (all trials),
   and which side the target is on when the gesture names a shape (tall, long), the decision the
   head must make in attend. From step 56 on the tutor's images show the head turning to the
   target, so late-step accuracy can come from that view, not from a decision.
3. *Held and combined* (TR only, 5-fold cross-validated linear probes, steps 50-80): is the
   gesture (4 classes) still in each layer, which side the tall box is on, and when the target's
   side for a shape gesture reaches it. Tells "does not remember" apart from "remembers but does
   not take the table in". With it, PFC's drive: the spread over TR trials of PFC's input from
   V_S at steps 54-58 (mean over units of the standard deviation), and that divided by tau_PFC,
   the most that input can move PFC's state in one step (eq. 3).
4. *Turned without the view's help*: open loop on the gaze-delayed perturbed executions
   (`--perturbed`, default `<data>/tr-perturbed`, collected with `--gaze-delay`; delay of 6 steps or more: the view stays on the table centre while the
   plan turns), the run's neck error against the plan at steps 56-64, for shape and side gestures,
   and how often its neck yaw moves the plan's way.

Prints both tables and writes `<run>/decision_probe.json`. Not a `vmdnn` command: an analysis of
one failure, kept so that its numbers can be rerun.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

STEPS = (55, 56, 57, 58, 60, 62, 65)
LAYERS = ("V_S", "PFC", "M_S", "M_F")


def tall_on_left(specs) -> np.ndarray:
    out = []
    for s in specs:
        left = max(range(len(s.objects)), key=lambda i: s.objects[i].y)
        out.append(int(s.objects[left].kind == "tall"))
    return np.array(out)


def target_on_left(specs) -> np.ndarray:
    from vmdnn_cli.analysis import target_side

    return np.array([int(target_side(s) == "left") for s in specs])


def names_shape(specs) -> np.ndarray:
    return np.array([s.gesture in ("tall", "long") for s in specs])


def readable(train_images, y_train, test_images, y_test, seed: int, epochs: int = 300) -> tuple[float, float]:
    """Train / test accuracy of a small CNN on uint8 frames (N, 48, 64) -> tall box on the left."""
    from vmdnn_cli.rollout import to_input  # uint8 (N, 48, 64) -> (N, 1, 48, 64) in [-1, 1]

    torch.manual_seed(seed)
    xtr, ytr, xte, yte = (
        to_input(train_images),
        torch.as_tensor(y_train),
        to_input(test_images),
        torch.as_tensor(y_test),
    )
    net = nn.Sequential(
        nn.Conv2d(1, 8, 5, 2, 2), nn.Tanh(), nn.Conv2d(8, 16, 5, 2, 2), nn.Tanh(),
        nn.Conv2d(16, 16, 3, 2, 1), nn.Tanh(), nn.Flatten(), nn.Linear(16 * 6 * 8, 2),
    )  # fmt: skip
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    for _ in range(epochs):
        perm = torch.randperm(len(xtr))
        for i in range(0, len(xtr), 32):
            b = perm[i : i + 32]
            loss = nn.functional.cross_entropy(net(xtr[b]), ytr[b])
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        acc = [float((net(x).argmax(1) == y).float().mean()) for x, y in ((xtr, ytr), (xte, yte))]
    return acc[0], acc[1]


MEMORY_STEPS = (50, 55, 58, 60, 62, 66, 80)


def cv_probe(x, y, folds: int = 5) -> float:
    """Mean 5-fold accuracy of a standardised logistic regression from x (N, D) to labels y (N,)."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.model_selection import cross_val_score
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    model = make_pipeline(StandardScaler(), LogisticRegression(C=1.0, max_iter=3000))
    return float(cross_val_score(model, x, y, cv=folds).mean())


def pfc_drive(model, images, steps=range(54, 59), batch: int = 25) -> dict:
    """How far the view at steps 54-58 can move PFC in a step: PFC's input from V_S (the kernel over
    V_S plus b_pfc, eq. 3), its standard deviation over the trials, averaged over units and steps,
    and that divided by tau_PFC."""
    from vmdnn_cli.training import to_float_images

    parts = []
    with torch.no_grad():
        for start in range(0, len(images), batch):
            _, _, pfc_x = model.vision(to_float_images(images[start : start + batch, : max(steps)], "cpu"))
            parts.append(pfc_x[:, [t - 1 for t in steps]])
    spread = float(torch.cat(parts).std(0).mean())
    return {"steps": [min(steps), max(steps)], "spread": spread, "per_step": spread / model.cfg.tau_pfc}


def linear_probe(x_train, y_train, x_test, y_test) -> float | None:
    from sklearn.linear_model import LogisticRegression

    if len(set(y_train.tolist())) < 2 or len(x_test) == 0:
        return None
    mu, sd = x_train.mean(0), x_train.std(0) + 1e-6
    model = LogisticRegression(C=1.0, max_iter=2000).fit((x_train - mu) / sd, y_train)
    return float(model.score((x_test - mu) / sd, y_test))


def gaze_delayed_fit(model, folder: Path, min_delay: int = 6) -> dict | None:
    """Neck error (deg, |pitch| + |yaw|) against the plan on gaze-delayed executions, open loop."""
    from vmdnn_cli.channels import JOINTS
    from vmdnn_cli.encoding import decode
    from vmdnn_cli.training import to_float_images
    from vmdnn_cli.trial_log import read_trial

    trials = [read_trial(f) for f in sorted(folder.glob("*.mcap"))] if folder.is_dir() else []
    trials = [t for t in trials if t.info.get("perturbation", {}).get("gaze_delay", 0) >= min_delay]
    if not trials:
        print(f"no gaze-delayed executions (delay >= {min_delay}) in {folder}: part 4 skipped")
        return None
    neck = [JOINTS.index("neck_pitch"), JOINTS.index("neck_yaw")]
    x = to_float_images(torch.from_numpy(np.stack([t.images for t in trials])), "cpu")
    with torch.no_grad():
        out = decode(model(x).exp().double()).numpy()
    plan = np.stack([t.commands for t in trials])
    seen = np.stack([t.state for t in trials])
    shape = names_shape([t.spec for t in trials])
    rows = {}
    print(f"open loop on {len(trials)} gaze-delayed executions: neck error (deg) shape / side gestures,"
          " plan's turn since step 54, yaw the plan's way")  # fmt: skip
    for step in (56, 58, 60, 62, 64):
        err = np.abs(out[:, step - 1, neck] - plan[:, step - 1, neck]).sum(1)
        turn = np.abs(plan[:, step - 1, neck] - plan[:, 53, neck]).sum(1)
        way = np.sign(plan[:, step - 1, neck[1]] - plan[:, 53, neck[1]]) == np.sign(
            out[:, step - 1, neck[1]] - seen[:, step - 1, neck[1]]
        )
        rows[str(step)] = {
            "error_shape": float(np.median(err[shape])), "error_side": float(np.median(err[~shape])),
            "plan_turn": float(np.median(turn)),
            "yaw_way_shape": float(way[shape].mean()), "yaw_way_side": float(way[~shape].mean()),
        }  # fmt: skip
        r = rows[str(step)]
        print(f"  step {step}: {r['error_shape']:.1f} / {r['error_side']:.1f} of {r['plan_turn']:.1f}; "
              f"{r['yaw_way_shape']:.2f} / {r['yaw_way_side']:.2f}")  # fmt: skip
    return {"executions": len(trials), "min_delay": min_delay, "steps": rows}


def held_out_probes(a, tr, model, acts_tr, view: int):
    """Sections 1 and 2: the readability CNN and the linear probes tested on OBJ + OBJ×SUB."""
    from vmdnn_cli.analysis import collect_activations
    from vmdnn_cli.dataset import load_trials

    tests = [load_trials(a.data / split) for split in ("obj", "objxsub")]
    te_specs = [s for t in tests for s in t.specs]
    y_tr, y_te = tall_on_left(tr.specs), tall_on_left(te_specs)
    frames_te = np.concatenate([t.images[:, view - 1].numpy() for t in tests])
    cnn = [readable(tr.images[:, view - 1].numpy(), y_tr, frames_te, y_te, s) for s in range(a.seeds)]
    print(f"readable at step {view}: small CNN, TR -> OBJ + OBJxSUB test accuracy "
          + " / ".join(f"{te:.2f}" for _, te in cnn) + f" (train {min(tr_ for tr_, _ in cnn):.2f}+)")  # fmt: skip
    acts_te = [collect_activations(model, t.images) for t in tests]
    shape_tr, shape_te = names_shape(tr.specs), names_shape(te_specs)
    side_tr, side_te = target_on_left(tr.specs), target_on_left(te_specs)
    probes: dict[str, dict[str, dict[str, float | None]]] = {}
    print(f"{'layer':5} {'step':>4}  tall-left  target-side (shape gestures)")
    for layer in LAYERS:
        probes[layer] = {}
        for t in STEPS:
            x_tr = acts_tr[layer][:, t - 1]
            x_te = np.concatenate([b[layer][:, t - 1] for b in acts_te])
            row = {
                "tall_on_left": linear_probe(x_tr, y_tr, x_te, y_te),
                "target_side_shape_gestures": linear_probe(
                    x_tr[shape_tr], side_tr[shape_tr], x_te[shape_te], side_te[shape_te]
                ),
            }
            probes[layer][str(t)] = row
            print(f"{layer:5} {t:4d}  {row['tall_on_left']:9.2f}  {row['target_side_shape_gestures']:9.2f}")
    chance = {
        "tall_on_left": float(max(y_te.mean(), 1 - y_te.mean())),
        "target_side_shape_gestures": float(max(side_te[shape_te].mean(), 1 - side_te[shape_te].mean())),
        "test_trials": len(te_specs),
    }
    return cnn, probes, chance


def main() -> None:
    from vmdnn_cli.analysis import collect_activations
    from vmdnn_cli.dataset import load_trials
    from vmdnn_cli.training import load_model

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--data", type=Path, default=Path("data"))
    ap.add_argument("--seeds", type=int, default=3, help="CNN trainings for the readability figure")
    ap.add_argument(
        "--perturbed", type=Path, default=None, help="gaze-delayed executions (default <data>/tr-perturbed)"
    )
    a = ap.parse_args()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    tr = load_trials(a.data / "tr")
    model, _ = load_model(a.run / "model.pt")
    acts_tr = collect_activations(model, tr.images)
    y_tr, shape_tr, side_tr = tall_on_left(tr.specs), names_shape(tr.specs), target_on_left(tr.specs)
    view = 55  # the table centre: the plan's head starts turning at this step's command
    cnn, probes, chance = None, None, None
    if all((a.data / split).is_dir() for split in ("obj", "objxsub")):
        cnn, probes, chance = held_out_probes(a, tr, model, acts_tr, view)
    else:
        print(f"no {a.data}/obj and {a.data}/objxsub: the readability and held-out probes are skipped")
    gestures = np.array([s.gesture for s in tr.specs])
    memory: dict[str, dict[str, dict[str, float]]] = {}
    print(f"\nTR, 5-fold: {'layer':5} {'step':>4}  gesture  tall-left  target-side (shape gestures)")
    for layer in LAYERS:
        memory[layer] = {}
        for t in MEMORY_STEPS:
            x = acts_tr[layer][:, t - 1].reshape(len(tr), -1)
            row = {
                "gesture": cv_probe(x, gestures),
                "tall_on_left": cv_probe(x, y_tr),
                "target_side_shape_gestures": cv_probe(x[shape_tr], side_tr[shape_tr]),
            }
            memory[layer][str(t)] = row
            print(f"            {layer:5} {t:4d}  {row['gesture']:7.2f}  {row['tall_on_left']:9.2f}"
                  f"  {row['target_side_shape_gestures']:7.2f}")  # fmt: skip
    drive = pfc_drive(model, tr.images)
    print(
        f"PFC's input from V_S over TR trials (sd, steps 54-58): {drive['spread']:.2f}; "
        f"/ tau_PFC {model.cfg.tau_pfc:g} = {drive['per_step']:.3f} a step"
    )
    gaze = gaze_delayed_fit(model, a.perturbed or a.data / "tr-perturbed")
    out = {
        "gaze_delayed_open_loop": gaze,
        "run": str(a.run),
        "data": str(a.data),
        "train_trials": len(tr),
        "readable": {"step": view, "train_test_accuracy": cnn},
        "linear_probes": probes,
        "memory_tr_cv": memory,
        "pfc_drive": drive,
        "chance": chance,
        "seconds": round(time.perf_counter() - t0, 1),
    }  # fmt: skip
    (a.run / "decision_probe.json").write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {a.run / 'decision_probe.json'} in {out['seconds']:.0f} s")


if __name__ == "__main__":
    main()
