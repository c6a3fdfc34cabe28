"""Experiment: pretrain the visual pathway to tell the table's layout as well as the gesture.

    python bench/layout_pretrain.py mstnn-slow --data data/tr --out runs/laypre-mstnn-slow [--epochs 400]
    vmdnn train -c mstnn-slow --init runs/laypre-mstnn-slow/model.pt --out runs/lay-mstnn-slow

Starts from the condition's pretrained checkpoint (`runs/pretrain/<condition>/model.pt`, both
stages of `vmdnn pretrain`) and goes on training its visual pathway (V_F, V_S, PFC's kernel, as
in pretraining stage (a): PFC without recurrence, `model.GestureClassifier`) on two softmax heads
on PFC at once: the gesture of the pretrain clips (the paper's stage (a)), and which side the tall
box is on, from the TR trials' table view at steps 54-60. The second head is not in the paper;
it asks whether a PFC with tau 150 can be taught to take the table in within the few steps before
the head must turn (docs/evaluation.md, item 10). Writes `<out>/model.pt` (a checkpoint for
`vmdnn train --init`) and `<out>/layout_pretrain.json` (accuracy per 50 epochs, seconds).
Not a `vmdnn` command: measured no closed-loop gain, kept so that its figures can be rerun.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).parent))
from decision_probe import tall_on_left

LAYOUT_STEPS = slice(53, 60)  # 0-based rows of steps 54..60: the table in view, before the turn ends


def main() -> None:
    from vmdnn_cli.dataset import load_gesture_clips, load_trials
    from vmdnn_cli.model import GestureClassifier
    from vmdnn_cli.training import load_checkpoint, load_model, to_float_images

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("condition")
    ap.add_argument("--data", type=Path, default=Path("data/tr"), help="TR trials (the layout's frames)")
    ap.add_argument("--pretrain-data", type=Path, default=Path("data/pretrain"), help="gesture clips")
    ap.add_argument("--pretrained", type=Path, default=None, help="default runs/pretrain/<condition>")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--epochs", type=int, default=400)
    ap.add_argument("--batch", type=int, default=10)
    a = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    t0 = time.perf_counter()
    src = a.pretrained or Path("runs/pretrain") / a.condition
    model, ckpt = load_model(src / "model.pt")
    gestures = GestureClassifier(model)
    vision = load_checkpoint(src / "vision.pt")
    gestures.head.load_state_dict(vision["head"])
    clips, labels = load_gesture_clips(a.pretrain_data)
    tr = load_trials(a.data)
    layout = torch.tensor(tall_on_left(tr.specs)).long()
    frames = tr.images[:, : LAYOUT_STEPS.stop]
    head = torch.nn.Linear(model.cfg.pfc_units, 2)
    opt = torch.optim.Adam([*gestures.vision_parameters(), *head.parameters()], lr=2e-3)

    def pfc(images):
        return gestures.pfc(to_float_images(images, "cpu"))  # (B, T, 20), no recurrence (stage (a))

    n_steps = LAYOUT_STEPS.stop - LAYOUT_STEPS.start
    curve = []
    for epoch in range(1, a.epochs + 1):
        order, clip_order = torch.randperm(len(layout)), torch.randperm(len(labels))
        for k, b in enumerate(range(0, len(order), a.batch)):
            ix = order[b : b + a.batch]
            logits = head(pfc(frames[ix]))[:, LAYOUT_STEPS].reshape(-1, 2)
            loss = F.cross_entropy(logits, layout[ix].repeat_interleave(n_steps), reduction="sum") / len(ix)
            start = (k * a.batch) % len(labels)
            j = clip_order[start : start + a.batch]
            g = gestures(to_float_images(clips[j], "cpu"))  # (B, T, 4)
            B, T = g.shape[:2]
            loss = (
                loss
                + F.cross_entropy(g.reshape(B * T, -1), labels[j].repeat_interleave(T), reduction="sum") / B
            )
            opt.zero_grad()
            loss.backward()
            opt.step()
        if epoch == 1 or epoch % 50 == 0:
            with torch.no_grad():
                out = head(pfc(frames))
                acc = {
                    t: float((out[:, t - 1].argmax(-1) == layout).float().mean()) for t in (55, 56, 58, 60)
                }
                g_acc = float(
                    (gestures(to_float_images(clips, "cpu"))[:, -1].argmax(-1) == labels).float().mean()
                )
            curve.append({"epoch": epoch, "layout_accuracy": acc, "gesture_accuracy": g_acc})
            print(f"epoch {epoch:4d}  layout (TR) at 55/56/58/60: "
                  + " / ".join(f"{v:.2f}" for v in acc.values()) + f"  gesture {g_acc:.2f}", flush=True)  # fmt: skip
    a.out.mkdir(parents=True, exist_ok=True)
    ckpt["model"] = model.state_dict()
    torch.save(ckpt, a.out / "model.pt")
    summary = {"condition": a.condition, "data": str(a.data), "epochs": a.epochs, "curve": curve,
               "seconds": round(time.perf_counter() - t0, 1)}  # fmt: skip
    (a.out / "layout_pretrain.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"wrote {a.out / 'model.pt'} and layout_pretrain.json in {summary['seconds']:.0f} s")


if __name__ == "__main__":
    main()
