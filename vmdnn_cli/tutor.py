"""The scripted tutor: the teacher whose trials the network learns from (paper §IV-C tutoring).

With privileged state (the spec's object poses, the arm's kinematics) the tutor plans the whole
120-step command sequence of DESIGN.md's trial table: head at the screen during the gesture,
head to the table centre, to the target, foveation rising, a minimum-jerk reach to a pre-grasp
pose fitted to the target's type and yaw, onto the object, hand closing, lift. It then acts
only through the scene's `step()`, like the network will.

    tutor = Tutor()
    plan = tutor.plan(spec)               # commands (120, 11), phases, feasibility
    trial = vmdnn_cli.collect.run_tutor_trial(env, tutor, spec)   # acts through env.step()
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from vmdnn_cli import channels
from vmdnn_cli.kinematics import ArmKinematics
from vmdnn_cli.robot import GRASP_POINT, derive_urdf
from vmdnn_cli.scene import HOME
from vmdnn_cli.scene_config import OBJECT_SIZES, SceneConfig, world_yaw
from vmdnn_cli.spec import ObjectSpec, TrialSpec
from vmdnn_cli.timeline import N_STEPS, PHASES, phase_names

# Grasp geometry per object type (DESIGN.md: "a pre-grasp pose fitted to the object's type and yaw").
GRASP_HEIGHT = {"tall": 0.05, "long": 0.03}  # grasp centre above the table (m)
GRASP_SETBACK = {"tall": 0.0, "long": 0.015}  # grasp centre moved towards the near end (m)
TILTS = (0.0, 15.0, 30.0, 45.0)  # finger pitch below horizontal tried by the planner (deg)
# (lowest, highest orientation in deg, kinds, tilt): for such an object the planner tries `tilt` first,
# the others after it in TILTS order. At -30 the wrist cannot keep the fingers level: the first tilt
# it reached was 15 for a tall box, 30 or 45 for a long one (two wrist families at one orientation);
# 45 is reached for both kinds and sides (docs/evaluation.md, item 56). Only TR's and SUB's class
# -30 itself: bands (45 first from -22.5 to -30 for both kinds and from 22.5 to 30 for a tall box,
# so that layouts and OBJ targets near -30 take the same wrist) were collected, pretrained and
# trained on two seeds and lost on every split (item 57).
FIRST_TILT = ((-30.0, -30.0, ("tall", "long"), 45.0),)
# Approach directions tried, as the angle from vertical towards the robot in the fingers' vertical
# plane (deg), with the approach length (m): from above the object top, diagonal, from behind.
APPROACHES = ((0.0, None),)
CLEARANCE = 0.015  # the fingers start this far above the object top in a vertical approach (m)
FINGER_SPAN = 0.021  # half the vertical extent of the finger column (m)
LIFT = 0.06  # lift height (m)
READY_UP = 0.05  # the ready pose above the pre-grasp, reached in joint space (m)
HIGH_UPS = (0.08, 0.14, 0.2)  # the transit from home passes this much above the ready pose (m)
MIN_CLEARANCE = 0.01  # the arm keeps this far from the objects on its way to the pre-grasp (m)
FOVEA = {"observe": 3.0, "reach": 7.0}  # foveation level at the end of those phases
MAX_POS_ERR, MAX_AXIS_ERR = 0.006, 12.0  # a feasible grasp pose: metres, degrees
MAX_LIFT_ERR = 0.02  # the lift may fall short by this much (m)
# Head timing inside the task-space and attend phases (DESIGN.md fixes only the phases' bounds):
# the head turns to the table centre in the first TABLE_TURN steps of task space (51-54), dwells
# there for the first ATTEND_HOLD steps of attend (55-60), then turns to the target by step 60.
# 2 and 3 (six still frames of the table, 53-58, before the turn) were measured and did not help
# (docs/evaluation.md, item 9), so the default is the whole phase for each turn.
TABLE_TURN = 4
ATTEND_HOLD = 0


def min_jerk(n: int) -> np.ndarray:
    """n samples in (0, 1] of the minimum-jerk profile 10s^3 - 15s^4 + 6s^5."""
    s = np.arange(1, n + 1) / n
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def tilt_order(orientation: float, kind: str) -> tuple[float, ...]:
    """The grasp tilts the planner tries for an object of this orientation (deg) and kind, first to last."""
    for low, high, kinds, first in FIRST_TILT:
        if kind in kinds and low - 1e-9 <= orientation <= high + 1e-9:
            return (first, *(t for t in TILTS if t != first))
    return TILTS


def grasp_frame(obj: ObjectSpec, table_height: float, tilt_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Target grasp point and palm rotation (columns: fingers, across, closing) for an object."""
    yaw, a = math.radians(obj.yaw), math.radians(tilt_deg)
    width_axis = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    thin_axis = np.array([-math.sin(yaw), math.cos(yaw), 0.0])  # the 2.8 cm direction
    if width_axis[0] < 0:  # fingers always point away from the robot
        width_axis = -width_axis
    fingers = math.cos(a) * width_axis + math.sin(a) * np.array([0.0, 0.0, -1.0])
    closing = np.cross(fingers, np.cross(thin_axis, fingers))
    closing /= np.linalg.norm(closing)
    if closing[1] < 0:  # palm faces the robot's left (the natural right-hand pinch)
        closing = -closing
    rot = np.stack([fingers, np.cross(closing, fingers), closing], axis=1)
    point = np.array([obj.x, obj.y, table_height + GRASP_HEIGHT[obj.kind]]) - GRASP_SETBACK[obj.kind] * width_axis
    return point, rot


def _candidate(solved: tuple, point: np.ndarray, rot: np.ndarray, tilt: float, **extra) -> tuple:
    """An IK solution (q, position, z-axis and x-axis errors) as a grasp candidate:
    (cost, q deg, grasp point, palm rotation, errors)."""
    q, pos_err, z_err, x_err = solved
    cost = pos_err * 100 + z_err * 0.2 + x_err * 0.01
    return cost, q, point, rot, {"pos_err": pos_err, "axis_err": z_err, "tilt": tilt, **extra}


@dataclass
class Plan:
    commands: np.ndarray  # (T, 11) analog commands, channels.CHANNELS order
    phases: list[str]
    feasible: bool
    info: dict = field(default_factory=dict)


class Tutor:
    def __init__(self, config: SceneConfig | None = None, n_seeds: int = 4000):
        self.cfg = config or SceneConfig()
        self.ik = ArmKinematics()
        self.seeds_q, self.seeds_centre, self.seeds_rot = self._seed_table(n_seeds)
        self._anchors: dict[tuple[str, float], np.ndarray] = {}

    def close(self) -> None:
        self.ik.close()

    def _seed_table(self, n: int):
        """Random arm postures with their grasp centres: starting points for IK (cached)."""
        path = derive_urdf().parent / f"arm_seeds_{n}.npz"
        if path.exists():
            d = np.load(path)
            return d["q"], d["centre"], d["rot"]
        q = np.random.default_rng(0).uniform(channels.LOW[:7], channels.HIGH[:7], size=(n, 7))
        rots, centres = [], []
        for qi in q:
            pos, rot = self.ik.forward(qi)
            rots.append(rot)
            centres.append(pos + rot @ np.array(GRASP_POINT))
        centre, rot = np.array(centres), np.array(rots)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")  # processes deriving side by side
        np.savez(tmp, q=q, centre=centre, rot=rot)
        tmp.replace(path)
        return q, centre, rot

    def anchor(self, kind: str, tilt: float) -> np.ndarray:
        """The grasp posture of a `kind` object at the workspace centre, orientation 0 (cached)."""
        key = (kind, tilt)
        if key not in self._anchors:
            x, y = (sum(self.cfg.workspace_x) / 2, sum(self.cfg.workspace_y) / 2)
            centre = ObjectSpec(kind, x, y, world_yaw(0.0, y), 0.0)
            best = min(self._seeded_candidates(centre, (tilt,)), key=lambda c: c[0])
            self._anchors[key] = best[1]
        return self._anchors[key]

    def continued_candidates(self, obj: ObjectSpec, steps: int = 8, tilts: tuple[float, ...] = TILTS) -> Iterator[tuple]:
        """Grasp postures found by continuation from each tilt's anchor, in TILTS order: the object
        is moved from the workspace centre to its place and turned to its yaw in `steps`, each IK
        solve seeded by the last, so the posture is a smooth function of position and yaw (a network
        can learn it). Yields (cost, q deg, grasp point, palm rotation, errors), lazily."""
        x0, y0 = (sum(self.cfg.workspace_x) / 2, sum(self.cfg.workspace_y) / 2)
        yaw0 = world_yaw(0.0, y0)
        for tilt in tilts:
            q = self.anchor(obj.kind, tilt)
            for s in np.linspace(0, 1, steps + 1)[1:]:
                o = ObjectSpec(obj.kind, x0 + s * (obj.x - x0), y0 + s * (obj.y - y0), yaw0 + s * (obj.yaw - yaw0))
                point, rot = grasp_frame(o, self.cfg.table_height, tilt)
                q, *_ = self.ik.solve(point - rot @ np.array(GRASP_POINT), rot, q, iters=60)
            solved = self.ik.solve(point - rot @ np.array(GRASP_POINT), rot, q, iters=100)
            yield _candidate(solved, point, rot, tilt, continued=True)

    def grasp_candidates(self, obj: ObjectSpec, skip_tilts: tuple[float, ...] = ()) -> Iterator[tuple]:
        """Arm postures for grasping `obj`, preferred first, computed as they are asked for: the
        continued ones in `tilt_order` (smooth in the object's pose), then those seeded from the
        random postures, best cost first; none of a tilt in `skip_tilts`."""
        keep = tuple(t for t in tilt_order(obj.orientation, obj.kind) if t not in skip_tilts)
        yield from self.continued_candidates(obj, tilts=keep)
        yield from sorted(self._seeded_candidates(obj, keep), key=lambda c: c[0])

    def _seeded_candidates(self, obj: ObjectSpec, tilts) -> list[tuple[float, np.ndarray, np.ndarray, np.ndarray, dict]]:
        out = []
        for tilt in tilts:
            point, rot = grasp_frame(obj, self.cfg.table_height, tilt)
            palm = point - rot @ np.array(GRASP_POINT)
            score = np.linalg.norm(self.seeds_centre - point, axis=1) * 100 + (1 - self.seeds_rot[:, :, 2] @ rot[:, 2]) * 20
            for i in np.argsort(score)[:2]:
                out.append(_candidate(self.ik.solve(palm, rot, self.seeds_q[i], iters=100), point, rot, tilt))
        return out

    def line(self, q0, start, end, rot, n, z_weight=0.3, x_weight=0.05) -> tuple[np.ndarray, float]:
        """Arm postures (n, 7) moving the grasp centre along a straight line, minimum-jerk timed,
        each IK solve seeded by the previous one; also the largest position error (m)."""
        out, q, worst = [], q0, 0.0
        offset = rot @ np.array(GRASP_POINT)
        for s in min_jerk(n):
            q, pos_err, *_ = self.ik.solve(start + s * (end - start) - offset, rot, q, iters=40,
                                           z_weight=z_weight, x_weight=x_weight)  # fmt: skip
            out.append(q)
            worst = max(worst, pos_err)
        return np.array(out), worst

    def lift_line(self, q_grasp, point, rot) -> tuple[np.ndarray, float]:
        """Postures lifting the grasp centre LIFT straight up; the hand may turn while lifting."""
        return self.line(q_grasp, point, point + np.array([0, 0, LIFT]), rot, 10, z_weight=0.0, x_weight=0.0)

    def pre_grasp(self, obj: ObjectSpec, point, rot, beta: float, length: float | None) -> np.ndarray:
        """Where the approach starts: `beta` degrees from vertical, tilted back towards the robot."""
        back = -rot[:, 0] * np.array([1.0, 1.0, 0.0])
        back /= np.linalg.norm(back)
        d = math.cos(math.radians(beta)) * np.array([0, 0, 1.0]) + math.sin(math.radians(beta)) * back
        if length is None:  # vertical: lift the finger column clear of the object's top
            length = self.cfg.table_height + OBJECT_SIZES[obj.kind][2] + CLEARANCE + FINGER_SPAN - point[2]
        return point + length * d

    def _moves(self, obj: ObjectSpec, candidate, check: bool = True) -> tuple | None:
        """(the grasp, approach and lift of one candidate, whether the approach is on its line), or
        None when its pose or lift is off (`check=False`: never None)."""
        _, q_grasp, point, rot, err = candidate
        if check and (err["pos_err"] > MAX_POS_ERR or err["axis_err"] > MAX_AXIS_ERR):
            return None
        lift, lift_err = self.lift_line(q_grasp, point, rot)
        if check and lift_err > MAX_LIFT_ERR:
            return None
        beta, length = APPROACHES[0]
        pre = self.pre_grasp(obj, point, rot, beta, length)
        back, approach_err = self.line(q_grasp, point, pre, rot, 10)  # planned from the grasp outwards
        info = {**err, "approach": beta, "approach_err": approach_err, "lift_err": lift_err}
        return (q_grasp, point, rot, pre, back, lift, info), approach_err < MAX_POS_ERR

    def _transit(self, spec: TrialSpec, moves: tuple) -> tuple:
        """Home -> high -> ready -> pre-grasp postures through the lowest transit that clears both
        objects: (q_high, q_ready, q_pre, approach, smallest clearance m, high_up m)."""
        q_grasp, _, rot, pre, back, lift, _ = moves
        approach = np.vstack([back[::-1][1:], q_grasp])
        q_pre = back[-1]
        q_ready, *_ = self.ik.solve(pre + np.array([0, 0, READY_UP]) - rot @ np.array(GRASP_POINT), rot, q_pre,
                                    iters=60, z_weight=0.1, x_weight=0.02)  # fmt: skip
        other = [i for i in range(len(spec.objects)) if i != spec.target]
        for high_up in HIGH_UPS:  # the lowest transit that clears both objects
            q_high, *_ = self.ik.solve(pre + np.array([0, 0, READY_UP + high_up]) - rot @ np.array(GRASP_POINT),
                                       rot, q_ready, iters=60, z_weight=0.02, x_weight=0.0)  # fmt: skip
            transit = np.vstack([HOME[:7] + np.outer(min_jerk(6), q_high - HOME[:7]),
                                 q_high + np.outer(min_jerk(4), q_ready - q_high),
                                 q_ready + np.outer(min_jerk(10), q_pre - q_ready)])  # fmt: skip
            gaps = [self.ik.clearance(transit, i) for i in range(len(spec.objects))]
            gaps += [self.ik.clearance(np.vstack([approach, lift]), i) for i in other]
            if min(gaps) > MIN_CLEARANCE:
                break
        return q_high, q_ready, q_pre, approach, min(gaps), high_up

    def plan(self, spec: TrialSpec, skip_tilts: tuple[float, ...] = ()) -> Plan:
        """The trial's 120 commands; `skip_tilts`: grasp tilts not to use (a collection's retry of
        a plan the physics judged failed, collect.run_tutor_trial)."""
        if not set(TILTS) - set(skip_tilts):
            raise ValueError(f"every grasp tilt {TILTS} skipped")
        c = self.cfg
        cmd = np.tile(HOME, (N_STEPS, 1))
        target = spec.target_object
        self.ik.place_boxes([((o.x, o.y, c.table_height + OBJECT_SIZES[o.kind][2] / 2),
                              tuple(s / 2 for s in OBJECT_SIZES[o.kind]), o.yaw) for o in spec.objects])  # fmt: skip
        chosen, ok = None, False
        for candidate in self.grasp_candidates(target, skip_tilts):  # the first (preferred) one whose moves work and clear the objects
            found = self._moves(target, candidate)
            if found is None:
                continue
            moves, approach_ok = found
            if not approach_ok:
                chosen = chosen or (moves, None)
                continue
            transit = self._transit(spec, moves)
            if chosen is None or chosen[1] is None or transit[4] > chosen[1][4]:
                chosen = (moves, transit)  # the best so far, should none clear the objects
            if transit[4] > MIN_CLEARANCE:
                ok = True
                break
        if chosen is None:  # nothing reachable: plan the best candidate anyway, marked infeasible
            best = min(self.grasp_candidates(target, skip_tilts), key=lambda k: k[0])
            chosen = self._moves(target, best, check=False)[0], None
        moves, transit = chosen
        if transit is None:
            transit = self._transit(spec, moves)
        q_grasp, point, _, _, _, lift, err = moves
        q_high, q_ready, q_pre, approach, clearance, high_up = transit
        err = {**err, "clearance": clearance, "high_up": high_up}
        eye, tilt = c.eye_offset, c.eye_tilt
        table_centre = np.array([*c.table_centre, c.table_height])
        obj_centre = np.array([target.x, target.y, c.table_height + OBJECT_SIZES[target.kind][2] / 2])
        neck_table = self.ik.look_at(table_centre, eye, tilt, HOME[7:9])
        neck_target = self.ik.look_at(obj_centre, eye, tilt, neck_table)
        neck_lift = self.ik.look_at(obj_centre + np.array([0, 0, LIFT]), eye, tilt, neck_target)

        def ramp(col, first, last, start, end):
            s = min_jerk(last - first + 1)
            cmd[first - 1 : last, col] = start + np.outer(s, end - start).reshape(len(s), -1).squeeze()
            cmd[last:, col] = end

        neck, arm, f, g = slice(7, 9), slice(0, 7), channels.FOVEATION, channels.GRASP
        t0, a0, a1 = PHASES["task_space"][0], *PHASES["attend"]
        ramp(neck, t0, t0 + TABLE_TURN - 1, HOME[neck], neck_table)  # then the table is in view
        ramp(neck, a0 + ATTEND_HOLD, a1, neck_table, neck_target)  # decide, then turn to the target
        ramp(f, *PHASES["observe"], HOME[f], FOVEA["observe"])
        ramp(f, *PHASES["reach"], FOVEA["observe"], FOVEA["reach"])
        r0, r1 = PHASES["reach"]  # 66..75 via a high pose to the ready pose, 76..85 to the pre-grasp, 86..95 onto it
        ramp(arm, r0, r0 + 5, HOME[arm], q_high)  # over the table high, then down to the ready pose
        ramp(arm, r0 + 6, r0 + 9, q_high, q_ready)
        ramp(arm, r0 + 10, r0 + 19, q_ready, q_pre)
        cmd[r0 + 20 - 1 : r1, arm] = approach
        cmd[r1:, arm] = q_grasp
        ramp(g, *PHASES["grasp"], 1.0, 10.0)
        l0 = PHASES["lift"][0]
        cmd[l0 - 1 : l0 + 9, arm] = lift
        cmd[l0 + 9 :, arm] = lift[-1]
        ramp(neck, l0, l0 + 9, neck_target, neck_lift)
        cmd = channels.clip(cmd)
        info = {**err, "grasp_point": point.round(4).tolist()}
        return Plan(cmd, phase_names(N_STEPS), ok, info)
