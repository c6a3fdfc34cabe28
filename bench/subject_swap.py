"""Diagnostic: which of the novel subject's traits cost SUB closed loop? n1 with one group of traits given back.

    python bench/subject_swap.py runs/mstnn-slow [--trials 200] [--groups body look timing motion] [--traits hand ...] [--others]

SUB is TR's 200 configurations with the novel subject `n1` on the screen (DESIGN.md, splits), so
SUB trial i and TR trial i differ only in who gestures. This rolls the run out closed loop on the
SUB configurations (the eval's specs, seed 0) once as they are and once per `--groups` entry with n1
given the traits of that group from TR trial i's own training subject (the groups of
bench/subject_probe.py: `look` clothing, skin, hair, wall, sleeve; `body` height, shoulders, arms,
head, x offset; `timing` warp, peak, hold, end, start offset; `motion` amplitude, jitter, hand);
`--traits` gives back single `Subject` fields one at a time instead (written to subject_swap_traits.json
when no `--groups` are named).
The same network and layouts each time, so the difference is that group of n1's traits. With
`--others` also TR itself, TR with another take of each trial's own subject (the spec's seed moved
by one: the take's pace, amplitude and jitter drawn anew) and TR with another training subject (the
next of s1..s7): does any performance the network was not trained on cost what n1 costs? Prints
success, confusions (of all trials) and failure reasons per set, and per gesture; writes
`<run>/subject_swap.json`. The fourteenth session's finding is in docs/evaluation.md, item 20.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from subject_probe import GROUPS


def main() -> None:
    from vmdnn_cli.rollout import RolloutPool, RolloutTask
    from vmdnn_cli.splits import make_split
    from vmdnn_cli.subjects import SUBJECTS, TRAINING_SUBJECTS, Subject, get_subject

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--groups", nargs="*", default=list(GROUPS), choices=list(GROUPS))
    ap.add_argument("--traits", nargs="*", default=[], choices=[f.name for f in dataclasses.fields(Subject)
                                                              if f.name != "name"],
                    help="also n1 given back one single trait at a time (a Subject field)")
    ap.add_argument("--others", action="store_true", help="also TR, TR with another take, TR with another training subject")
    a = ap.parse_args()
    checkpoint = str(a.run / "model.pt")
    sub, tr = make_split("sub")[: a.trials], make_split("tr")[: a.trials]
    n1 = get_subject("n1")

    def with_own(group: str, keys: tuple[str, ...] | None = None):
        """SUB's specs with n1 given TR trial i's subject's traits of `group` (or the fields `keys`;
        registered in-process)."""
        keys = GROUPS[group] if keys is None else keys
        specs = []
        for s, t in zip(sub, tr, strict=True):
            name = f"n1~{t.subject}~{group}"
            if name not in SUBJECTS:
                own = get_subject(t.subject)
                SUBJECTS[name] = dataclasses.replace(n1, name=name, **{k: getattr(own, k) for k in keys})
            specs.append(dataclasses.replace(s, subject=name))
        return specs

    sets = [("n1", sub)] + [(f"n1 with own {g}", with_own(g)) for g in a.groups]
    sets += [(f"n1 with own {k}", with_own(f"trait-{k}", (k,))) for k in a.traits]
    if a.others:
        nxt = {s: TRAINING_SUBJECTS[(k + 1) % len(TRAINING_SUBJECTS)] for k, s in enumerate(TRAINING_SUBJECTS)}
        sets += [
            ("TR", tr),
            ("TR, another take", [dataclasses.replace(t, seed=t.seed + 1) for t in tr]),
            ("TR, another subject", [dataclasses.replace(t, subject=nxt[t.subject]) for t in tr]),
        ]
    out = {"run": str(a.run), "trials": len(sub), "sets": {}}
    with RolloutPool(1) as pool:  # in-process: the subjects registered above are seen
        for name, specs in sets:
            t0 = time.perf_counter()
            verdicts = [r.verdict for r in pool.run([RolloutTask(checkpoint, s) for s in specs])]
            ok = [v.success for v in verdicts]
            by = collections.defaultdict(list)
            for s, v in zip(specs, verdicts):
                by[s.gesture].append(v)
            row = {
                "success_pct": round(100.0 * sum(ok) / len(ok), 1),
                "confusions": sum(v.confusion for v in verdicts),
                "reasons": dict(collections.Counter(v.reason for v in verdicts if not v.success)),
                "by_gesture": {
                    g: {"success_pct": round(100.0 * sum(v.success for v in vs) / len(vs), 1), "confusions": sum(v.confusion for v in vs)}
                    for g, vs in sorted(by.items())
                },
                "success": ok,
                "seconds": round(time.perf_counter() - t0, 1),
            }
            out["sets"][name] = row
            gestures = " ".join(f"{g} {r['success_pct']:.0f}/{r['confusions']}" for g, r in row["by_gesture"].items())
            print(f"{name:20} {row['success_pct']:5.1f} % of {len(ok)}, {row['confusions']:3d} confusions "
                  f"(by gesture success/confusions: {gestures}) ({row['seconds']:.0f} s)", flush=True)  # fmt: skip
    path = a.run / ("subject_swap_others.json" if a.others and not a.groups
                    else "subject_swap_traits.json" if a.traits and not a.groups else "subject_swap.json")
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
