"""Benchmark the tutor's planning (arm IK): the optimized kinematics against the straightforward one.

    python bench/bench_plan.py [--pairs 6] [--plans 8]

Random OBJ placements (`splits._Sampler.pair`: IK reachability checks of both boxes, which is what
`vmdnn eval` and `vmdnn collect` spend ~1 s a configuration on before the first rollout) and tutor
plans of the first TR configurations, once with `kinematics.ArmKinematics` as shipped and once with
the reference below: the same damped-least-squares loop written with `np.cross` and one PyBullet
call per joint (the code before the twenty-third session). Both run in this process, one after the
other, from the same seeds; the script checks that placements and plans are bit-identical and
prints seconds per placement and per plan for both and their ratio.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from vmdnn_cli.bullet import p
from vmdnn_cli.kinematics import ArmKinematics
from vmdnn_cli.splits import _Sampler, make_split
from vmdnn_cli.tutor import Tutor


class ReferenceKinematics(ArmKinematics):
    """forward / solve as first written: per-joint calls, np.cross."""

    def forward(self, q_deg):
        for j, v in zip(self.arm, np.radians(q_deg)):
            p.resetJointState(self.robot, j, v, physicsClientId=self.client)
        ls = p.getLinkState(self.robot, self.link, computeForwardKinematics=True, physicsClientId=self.client)
        return np.array(ls[4]), np.array(p.getMatrixFromQuaternion(ls[5])).reshape(3, 3)

    def solve(self, pos, rot, q0_deg, iters=150, z_weight=0.3, x_weight=0.05, damping=0.02):
        q = np.radians(np.asarray(q0_deg, dtype=np.float64)).copy()
        zeros = [0.0] * len(self.movable)
        for _ in range(iters):
            cur_p, cur_R = self.forward(np.degrees(q))
            err = [pos - cur_p]
            if rot is not None:
                err.append(z_weight * np.cross(cur_R[:, 2], rot[:, 2]))
                err.append(x_weight * np.cross(cur_R[:, 0], rot[:, 0]))
            e = np.concatenate(err)
            if np.linalg.norm(e) < 2e-4:
                break
            all_q = [p.getJointState(self.robot, j, physicsClientId=self.client)[0] for j in self.movable]
            lin, ang = p.calculateJacobian(self.robot, self.link, (0, 0, 0), all_q, zeros, zeros,
                                           physicsClientId=self.client)  # fmt: skip
            J = self.base_R @ np.array(lin)[:, self.cols]
            if rot is not None:
                A = self.base_R @ np.array(ang)[:, self.cols]
                J = np.vstack([J, z_weight * A, x_weight * A])
            dq = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(len(e)), e)
            q = np.clip(q + np.clip(dq, -0.2, 0.2), self.lo, self.hi)
        cur_p, cur_R = self.forward(np.degrees(q))
        z_err = x_err = 0.0
        if rot is not None:
            z_err = math.degrees(math.acos(np.clip(cur_R[:, 2] @ rot[:, 2], -1, 1)))
            x_err = math.degrees(math.acos(np.clip(cur_R[:, 0] @ rot[:, 0], -1, 1)))
        return np.degrees(q), float(np.linalg.norm(pos - cur_p)), z_err, x_err


def run(reference: bool, n_pairs: int, n_plans: int) -> tuple[list, list, float, float]:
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
