"""Does the rehearsed grasp mapping reach the gesture trials? Open-loop arm error at the grasp.

The network runs in sequence mode on the tutor's recorded images and its decoded arm command at
the grasp step is compared with the tutor's (as in bench/open_loop_splits.py), on:

- `tr`, `rehearsed`: what the run was trained on (TR, and the rehearsal folder of its fit.json);
- `tr, screen swapped`: the TR trials with their gesture phase's screen replaced by another
  performance of the same gesture (`augment.ScreenDonors`, as `vmdnn train --swap` does): a
  network that keyed its arm plan to which clip played with which layout loses precision here;
- `heldout grasps`: single-object grasps at other random places (the pretrain split of another
  seed: `vmdnn collect --split pretrain --trials 60 --seed 11 --out data/heldout`), screen dark;
- `heldout grasps, screen lit`: the same trials with the gesture phase's screen (steps 1-50, the
  pixels above the table edge that show the dark screen) replaced by a two-object trial's lit
  screen with its subject gesturing (`data/heldout/obj`): the table and the object unchanged;
- `heldout cued`: single-object grasps cued by a gesture (`--split cued --seed 11`);
- `heldout two-object`: two-object trials at random places, training subjects (`--split obj --seed 11`);
- `obj`: the OBJ split itself.

A network whose held-out grasps are good with the screen dark and bad with it lit keeps the
rehearsed mapping apart from the gesture trials' (docs/evaluation.md item 14). Writes
`<run>/rehearsal_probe.json`; sets whose folder is missing are skipped with a line.

    python bench/rehearsal_probe.py runs/jrd-mstnn-slow [--heldout data/heldout]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from open_loop_splits import SLACK_DEG, ImageSet, grasp_errors, worst_joint_summary

from vmdnn_cli.dataset import load_trials
from vmdnn_cli.timeline import PHASES
from vmdnn_cli.train_run import rehearsal_kind, screen_donors
from vmdnn_cli.training import load_model

GESTURE_END = PHASES["gesture"][1]  # steps 1-50: the head still, the screen in view
TABLE_EDGE_ROW = 26  # the table's far edge in the home view (rows above it: the screen)
SCREEN_TOLERANCE = 2  # grey levels: a pixel still showing the dark screen


def lit_screen(grasps, donors) -> ImageSet:
    """The grasps' images with the dark screen of steps 1-50 replaced by the donors' lit screen."""
    images = grasps.images.clone()
    for i in range(len(grasps)):
        donor = donors.images[i % len(donors)]
        screen = grasps.images[i, 0].int()
        for s in range(GESTURE_END):
            mask = ((grasps.images[i, s].int() - screen).abs() <= SCREEN_TOLERANCE) & (screen < 128)
            mask[TABLE_EDGE_ROW:] = False
            images[i, s][mask] = donor[s][mask]
    return ImageSet(images, grasps.commands)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--data", type=Path, default=Path("data"))
    ap.add_argument("--heldout", type=Path, default=Path("data/heldout"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    model, _ = load_model(args.run / "model.pt")
    model.eval()
    fit = json.loads((args.run / "fit.json").read_text()) if (args.run / "fit.json").exists() else {}
    rehearsed = fit.get("rehearse")
    sets = [("tr", args.data / "tr", "trial"), ("tr, screen swapped", args.data / "tr", "swap")]
    if rehearsed:
        sets.append(("rehearsed", Path(rehearsed), rehearsal_kind(rehearsed)))
    sets += [
        ("heldout grasps", args.heldout / "pretrain", "grasp"),
        ("heldout grasps, screen lit", args.heldout / "pretrain", "lit"),
        ("heldout cued", args.heldout / "cued", "cued"),
        ("heldout two-object", args.heldout / "obj", "trial"),
        ("obj", args.data / "obj", "trial"),
    ]
    out = {}
    for name, folder, kind in sets:
        if not folder.is_dir():
            print(f"{name}: {folder} not found, skipped")
            continue
        if kind == "swap":
            tr = load_trials(folder, kind="trial")
            donors, _ = screen_donors(tr, None, args.data / "pretrain")
            rows = torch.arange(len(tr))
            trials = ImageSet(donors.paste(tr.images, rows, 1.0, torch.Generator().manual_seed(0)), tr.commands)
        elif kind == "lit":
            if not (args.heldout / "obj").is_dir():
                print(f"{name}: {args.heldout / 'obj'} (the lit screens) not found, skipped")
                continue
            trials = lit_screen(load_trials(folder, kind="grasp"), load_trials(args.heldout / "obj", kind="trial"))
        else:
            trials = load_trials(folder, kind=kind)
        worst = np.abs(grasp_errors(model, trials)).max(axis=1)
        out[name] = worst_joint_summary(worst)
        print(f"{name:28} n {len(worst):4d}  worst joint {np.median(worst):6.2f}°  "
              f"within {SLACK_DEG}° {100 * (worst < SLACK_DEG).mean():5.1f} %")  # fmt: skip
    path = args.run / "rehearsal_probe.json"
    path.write_text(json.dumps({"slack_deg": SLACK_DEG, "sets": out}, indent=1))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
