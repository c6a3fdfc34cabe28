"""Diagnostic: which box does the network take when the figure on the screen makes no gesture?

    python bench/still_figure.py runs/mstnn-slow [--trials 100] [--traits height clothing shoulder+head ...]

TR's configurations rolled out closed loop with the screen's figure standing still through the
gesture phase (its `Subject.amplitude` near 0: the rest pose throughout, the same look, build and
place), so nothing on the screen names a box. Sets: each trial's own training subject still, the
novel subject `n1` still, and (`--traits`) the own subject still with n1's value of one or more
`Subject` fields (join several with `+`). For each set it counts the trials that went to the box on
the robot's right, to the one on its left (a success or a confusion, by the target's side,
`analysis.target_side`) and to neither. A network that reads nothing from a figure at rest splits
about evenly; one whose reading keys on a trait sends a still figure with that trait to one side.
Writes `<run>/still_figure.json`. The sixteenth session's finding is in docs/evaluation.md, item 22.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import time
from pathlib import Path

STILL = 1e-6  # amplitude of a still figure (the Subject needs a positive one)


def main() -> None:
    from vmdnn_cli.analysis import target_side
    from vmdnn_cli.rollout import RolloutPool, RolloutTask
    from vmdnn_cli.splits import make_split
    from vmdnn_cli.subjects import SUBJECTS, Subject, get_subject

    fields = {f.name for f in dataclasses.fields(Subject)} - {"name"}
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--traits", nargs="*", default=[], help="n1's Subject fields given to the still own subject (a+b: together)")
    a = ap.parse_args()
    for t in a.traits:
        bad = [k for k in t.split("+") if k not in fields]
        if bad:
            ap.error(f"unknown Subject field(s) {', '.join(bad)}; expected some of {', '.join(sorted(fields))}")
    checkpoint = str(a.run / "model.pt")
    tr = make_split("tr")[: a.trials]
    n1 = get_subject("n1")

    def still(base: str, keys: tuple[str, ...] = ()) -> str:
        """A still copy of subject `base` with n1's `keys` (registered in-process)."""
        name = f"{base}~still" + "".join(f"~{k}" for k in keys)
        if name not in SUBJECTS:
            SUBJECTS[name] = dataclasses.replace(get_subject(base), name=name, amplitude=STILL,
                                                 **{k: getattr(n1, k) for k in keys})  # fmt: skip
        return name

    sets = [("own still", [dataclasses.replace(s, subject=still(s.subject)) for s in tr]),
            ("n1 still", [dataclasses.replace(s, subject=still("n1")) for s in tr])]  # fmt: skip
    for t in a.traits:
        keys = tuple(t.split("+"))
        sets.append((f"own still, n1's {t}", [dataclasses.replace(s, subject=still(s.subject, keys)) for s in tr]))
    out = {"run": str(a.run), "trials": len(tr), "sets": {}}
    with RolloutPool(1) as pool:  # in-process: the subjects registered above are seen
        for name, specs in sets:
            t0 = time.perf_counter()
            verdicts = [r.verdict for r in pool.run([RolloutTask(checkpoint, s) for s in specs])]
            went = collections.Counter()
            for s, v in zip(specs, verdicts, strict=True):
                side = target_side(s)
                went[side if v.success else ("left" if side == "right" else "right") if v.confusion else "neither"] += 1
            row = {"right": went["right"], "left": went["left"], "neither": went["neither"],
                   "seconds": round(time.perf_counter() - t0, 1)}  # fmt: skip
            out["sets"][name] = row
            print(f"{name:36} to the right {row['right']:3d}  to the left {row['left']:3d}  neither {row['neither']:3d}"
                  f"  of {len(specs)} ({row['seconds']:.0f} s)", flush=True)  # fmt: skip
    path = a.run / "still_figure.json"
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
