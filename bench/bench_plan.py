"""Benchmark the tutor's planning (arm IK): the optimized kinematics against the straightforward one.

    python bench/bench_plan.py [--pairs 6] [--plans 8]

Random OBJ placements (`splits._Sampler.pair`: IK reachability checks of both boxes, which is what
`vmdnn eval` and `vmdnn collect` spend ~1 s a configuration on before the first rollout) and tutor
plans of the first TR configurations, once with `kinematics.ArmKinematics` as shipped and once with
the reference below: the same damped-least-squares loop on the primitives it had before the
twenty-third session, `np.cross` and one PyBullet call per joint. Both run in this process, one after the
other, from the same seeds; the script checks that placements and plans are bit-identical and
prints seconds per placement and per plan for both and their ratio.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from vmdnn_cli import kinematics
from vmdnn_cli.bullet import p
from vmdnn_cli.kinematics import ArmKinematics, _cross
from vmdnn_cli.splits import _Sampler, make_split
from vmdnn_cli.tutor import Tutor


class ReferenceKinematics(ArmKinematics):
    """The shipped IK loop on the first primitives: one PyBullet call per joint (np.cross: `run`)."""

    def forward(self, q_deg):
        for j, v in zip(self.arm, np.radians(q_deg)):
            p.resetJointState(self.robot, j, v, physicsClientId=self.client)
        ls = p.getLinkState(self.robot, self.link, computeForwardKinematics=True, physicsClientId=self.client)
        return np.array(ls[4]), np.array(p.getMatrixFromQuaternion(ls[5])).reshape(3, 3)

    def movable_positions(self):
        return [p.getJointState(self.robot, j, physicsClientId=self.client)[0] for j in self.movable]


def run(reference: bool, n_pairs: int, n_plans: int) -> tuple[list, list, float, float]:
    kinematics._cross = np.cross if reference else _cross  # solve() looks the cross product up per call
    sampler = _Sampler(0, "obj")
    if reference:
        sampler.tutor.ik.__class__ = ReferenceKinematics
    t0 = time.perf_counter()
    pairs = [sampler.pair() for _ in range(n_pairs)]
    t_pairs = (time.perf_counter() - t0) / n_pairs
    sampler.close()
    tutor = Tutor()
    if reference:
        tutor.ik.__class__ = ReferenceKinematics
    specs = make_split("tr")[:n_plans]
    t0 = time.perf_counter()
    plans = [tutor.plan(s) for s in specs]
    t_plans = (time.perf_counter() - t0) / n_plans
    tutor.close()
    return pairs, plans, t_pairs, t_plans


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=6, help="random OBJ placements to draw")
    ap.add_argument("--plans", type=int, default=8, help="tutor plans of the first TR configurations")
    args = ap.parse_args()
    ref = run(True, args.pairs, args.plans)
    ours = run(False, args.pairs, args.plans)
    same_pairs = ref[0] == ours[0]
    same_plans = all(
        np.array_equal(a.commands, b.commands) and a.feasible == b.feasible and a.info == b.info
        for a, b in zip(ref[1], ours[1])
    )
    print(f"{args.pairs} OBJ placements, {args.plans} TR plans, one process")
    print(f"check: placements identical {same_pairs}, plans identical {same_plans}")
    for name, r in (("reference (per joint, np.cross)", ref), ("optimized (vmdnn)", ours)):
        print(f"{name:32s} {r[2]:6.2f} s/placement  {r[3]:6.2f} s/plan")
    print(f"speed-up: placements {ref[2] / ours[2]:.2f}x, plans {ref[3] / ours[3]:.2f}x")
    if not (same_pairs and same_plans):
        raise SystemExit("the optimized kinematics changed the placements or the plans")


if __name__ == "__main__":
    main()
