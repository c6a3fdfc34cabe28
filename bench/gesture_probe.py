"""Diagnostic: how well does a pretrained vision pathway read each split's gestures?

    python bench/gesture_probe.py runs/pretrain/mstnn-slow [--data data]
    python bench/gesture_probe.py runs/d4gl0-mstnn-slow     # a run trained with --gesture-loss

Loads `<run>/vision.pt` (`vmdnn pretrain`'s stage (a): V_I -> PFC -> softmax over the gestures,
`model.GestureClassifier`), or, for a run trained with `vmdnn train --gesture-loss W`, its
`model.pt` (the end-to-end vision pathway and the gesture head trained beside it), and runs it
on the gesture phase (steps 1-50) of the recorded trials of data/pretrain (its own clips), tr, sub, obj and objxsub: accuracy at step 50 per gesture, what the
novel subject's gestures are read as, and the accuracy over steps 10-50. The training subjects
are in tr and obj, the novel one in sub and objxsub (docs/training.md, "Image jitter"). Prints a
table and writes `<run>/gesture_probe.json`. Not a `vmdnn` command: a measurement kept so that its
numbers can be rerun.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from vmdnn_cli.dataset import load_gesture_clips, load_trials
from vmdnn_cli.model import VMDNN, GestureClassifier
from vmdnn_cli.model_config import config_from_dict
from vmdnn_cli.spec import GESTURES
from vmdnn_cli.timeline import PHASES
from vmdnn_cli.training import CHECKPOINT, VISION_CHECKPOINT, load_checkpoint, to_float_images

STEPS = PHASES["gesture"][1]


def classifier(run: Path) -> GestureClassifier:
    if (run / VISION_CHECKPOINT).is_file():
        ckpt = load_checkpoint(run / VISION_CHECKPOINT)
        head = ckpt["head"]
    else:  # a trained run: its head exists only with --gesture-loss
        ckpt = load_checkpoint(run / CHECKPOINT)
        if "gesture_head" not in ckpt:
            raise SystemExit(f"error: {run} has neither {VISION_CHECKPOINT} nor a {CHECKPOINT} trained with --gesture-loss")
        head = ckpt["gesture_head"]
    net = GestureClassifier(VMDNN(config_from_dict(ckpt["config"])))
    net.model.load_state_dict(ckpt["model"])
    net.head.load_state_dict(head)
    return net.eval()


def gesture_phase(data: Path, split: str) -> tuple[torch.Tensor, torch.Tensor]:
    if split == "pretrain":
        return load_gesture_clips(data / split)
    ts = load_trials(data / split, kind="trial")
    return ts.images[:, :STEPS], torch.tensor([GESTURES.index(s.gesture) for s in ts.specs])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a pretrain run folder with vision.pt, or a run trained with --gesture-loss")
    ap.add_argument("--data", type=Path, default=Path("data"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    net, result = classifier(args.run), {}
    for split in ("pretrain", "tr", "obj", "sub", "objxsub"):
        if not (args.data / split).is_dir():
            continue
        images, labels = gesture_phase(args.data, split)
        with torch.no_grad():
            pred = torch.cat([net(to_float_images(images[i : i + 50], "cpu")).argmax(-1) for i in range(0, len(images), 50)])
        last = pred[:, -1]
        result[split] = {
            "n": len(labels),
            "accuracy": (last == labels).float().mean().item(),
            "by_gesture": {g: (last[labels == k] == k).float().mean().item() for k, g in enumerate(GESTURES)},
            "read_as": {g: torch.bincount(last[labels == k], minlength=len(GESTURES)).tolist() for k, g in enumerate(GESTURES)},
            "accuracy_by_step": {t: (pred[:, t - 1] == labels).float().mean().item() for t in range(10, STEPS + 1, 5)},
        }
        r = result[split]
        by = " ".join(f"{g} {v:.2f}" for g, v in r["by_gesture"].items())
        print(f"{split:9s} n={r['n']:3d}  accuracy at step {STEPS} {r['accuracy']:.3f}   {by}")
    (args.run / "gesture_probe.json").write_text(json.dumps({"run": str(args.run), "splits": result}, indent=2) + "\n")
    print(f"wrote {args.run / 'gesture_probe.json'}")


if __name__ == "__main__":
    main()
