"""What about the novel subject costs the arm plan? Open-loop arm error with n1's traits one group at a time.

SUB is TR's 200 configurations with the novel subject `n1` (DESIGN.md, splits), so the tutor's
commands are TR's and only the gesture-phase screen differs. This probe re-renders the screen of
TR trials (steps 1-50, robot at home: the scene is reset to the trial's spec and the frame is
rendered with another subject's clip on the screen; the rest of the trial is the recorded one)
for:

- `own`: each trial's own subject (a check: the re-rendered frames should equal the recorded ones);
- `n1`: the novel subject (what SUB shows);
- `n1 with s<k>'s <group>`: n1 with one group of traits taken from the trial's own training
  subject — `look` (clothing, skin, hair, wall, sleeve), `body` (height, shoulder, arm, head,
  x offset), `timing` (warp, peak, hold, end, offset), `motion` (amplitude, noise, hand).

- `own with n1's <group>` (with `--read`): the trial's own subject with n1's traits of one group.

The group whose swap closes most of the gap between `own` and `n1` is what the network reads
wrongly. Output: the worst arm joint's median |error| at the grasp (as bench/open_loop_splits.py)
and the share within 3.5°; with `--read` also how often PFC's state at the gesture phase's end
(step 50) lies nearest its own gesture's centroid, the centroids taken from the recorded trials
(the decision the reach follows; closed-loop confusions are misreads of this kind). Printed and
written to `<run>/subject_probe.json`.

    python bench/subject_probe.py runs/js-mstnn-slow [--trials 100] [--read]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from open_loop_splits import SLACK_DEG, ImageSet, grasp_errors, worst_joint_summary

from vmdnn_cli.dataset import load_trials
from vmdnn_cli.gestures import screen_frames
from vmdnn_cli.scene import VMDNNScene
from vmdnn_cli.subjects import get_subject
from vmdnn_cli.timeline import PHASES
from vmdnn_cli.training import load_model, to_float_images

GESTURE_END = PHASES["gesture"][1]  # steps 1-50
GROUPS = {
    "look": ("clothing", "skin", "hair", "background", "sleeve"),
    "body": ("height", "shoulder", "arm", "head", "x_offset"),
    "timing": ("warp", "peak", "hold", "end", "offset"),
    "motion": ("amplitude", "noise", "hand"),
}


def variant(own: str, group: str | None):
    """The subject shown: `own` itself (group 'own'), n1, n1 with `own`'s traits of `group`, or
    (group "n1:<g>") `own` with n1's traits of group g."""
    if group == "own":
        return get_subject(own)
    n1 = get_subject("n1")
    if group is None:
        return n1
    if group.startswith("n1:"):
        keys = GROUPS[group[3:]]
        return dataclasses.replace(get_subject(own), **{k: getattr(n1, k) for k in keys})
    src = get_subject(own)
    return dataclasses.replace(n1, **{k: getattr(src, k) for k in GROUPS[group]})


def pfc_at_gesture_end(model, images: torch.Tensor, batch_size: int = 20) -> np.ndarray:
    """(N, 20) PFC's activation at step 50 of each trial, open loop."""
    out = []
    with torch.no_grad():
        for i in range(0, len(images), batch_size):
            _, acts = model(to_float_images(images[i : i + batch_size, :GESTURE_END], "cpu"), return_activations=True)
            out.append(acts["pfc"][:, GESTURE_END - 1])
    return torch.cat(out).numpy()


def read_share(x: np.ndarray, gestures: list[str], centroids: dict[str, np.ndarray]) -> tuple[float, dict]:
    """Share of trials whose state lies nearest their own gesture's centroid, overall and by gesture."""
    names = list(centroids)
    c = np.stack([centroids[g] for g in names])
    read = [names[int(np.argmin(((c - v) ** 2).sum(axis=1)))] for v in x]
    ok = np.array([r == g for r, g in zip(read, gestures)])
    by = {g: round(100 * float(ok[[k == g for k in gestures]].mean()), 1) for g in names}
    return round(100 * float(ok.mean()), 1), by


def rerender(scene: VMDNNScene, trials, group: str | None) -> torch.Tensor:
    """The trials' images with steps 1-50 rendered with `variant(subject, group)` on the screen."""
    images = trials.images.clone()
    for i, spec in enumerate(trials.specs):
        scene.reset(options={"spec": spec})
        frames = screen_frames(spec.gesture, variant(spec.subject, group), seed=spec.seed * 1000 + spec.index)
        for t in range(1, GESTURE_END + 1):
            scene.screen_image = frames[min(t, len(frames)) - 1]
            images[i, t - 1] = torch.from_numpy(scene.render_frame())
    return images


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--data", type=Path, default=Path("data/tr"))
    ap.add_argument("--trials", type=int, default=100, help="first N TR trials (default 100)")
    ap.add_argument("--read", action="store_true", help="also PFC's gesture reading at step 50, and own with n1's traits")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model, _ = load_model(args.run / "model.pt")
    model.eval()
    tr = load_trials(args.data, kind="trial")
    keep = list(range(min(args.trials, len(tr))))
    tr.images, tr.commands, tr.specs = tr.images[keep], tr.commands[keep], [tr.specs[i] for i in keep]
    scene = VMDNNScene()
    out, reads, centroids = {}, {}, None
    gestures = [s.gesture for s in tr.specs]
    sets = [("recorded", "recorded"), ("own", "own"), ("n1", None)] + [(f"n1 with own {g}", g) for g in GROUPS]
    if args.read:
        sets += [(f"own with n1's {g}", f"n1:{g}") for g in GROUPS]
    try:
        for name, group in sets:
            t0 = time.perf_counter()
            images = tr.images if group == "recorded" else rerender(scene, tr, group)
            if group == "own":
                diff = (images.int() - tr.images.int()).abs()[:, :GESTURE_END]
                print(f"  re-rendered vs recorded, steps 1-50: max |diff| {int(diff.max())}, "
                      f"mean {float(diff.float().mean()):.3f} grey levels")  # fmt: skip
            worst = np.abs(grasp_errors(model, ImageSet(images, tr.commands))).max(axis=1)
            out[name] = worst_joint_summary(worst)
            read = ""
            if args.read:
                x = pfc_at_gesture_end(model, images)
                if centroids is None:  # the recorded trials come first
                    centroids = {g: x[[k == g for k in gestures]].mean(axis=0) for g in sorted(set(gestures))}
                share, by = read_share(x, gestures, centroids)
                reads[name] = {"pc_read": share, "by_gesture": by}
                read = f"  read {share:5.1f} % " + " ".join(f"{g} {v:.0f}" for g, v in by.items())
            print(f"{name:22} worst joint {np.median(worst):6.2f}°  within {SLACK_DEG}° "
                  f"{100 * (worst < SLACK_DEG).mean():5.1f} %{read}  ({time.perf_counter() - t0:.0f} s)")  # fmt: skip
    finally:
        scene.close()
    path = args.run / "subject_probe.json"
    result = {"slack_deg": SLACK_DEG, "trials": len(keep), "sets": out}
    if args.read:
        result["pfc_read_step50"] = reads
    path.write_text(json.dumps(result, indent=1))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
