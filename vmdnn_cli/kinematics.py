"""Inverse kinematics of the iCub right arm, on a kinematic twin of the robot.

The tutor plans with privileged state: it needs arm postures that put the palm at a pose. This
module loads the same derived URDF into a private PyBullet client (so planning never disturbs the
simulated scene) and solves damped-least-squares IK over the 7 arm joints within their limits.

    ik = ArmKinematics()
    q, pos_err, rot_err = ik.solve(target_pos, target_rot, q_init_deg)
"""

from __future__ import annotations

import math

import numpy as np

from vmdnn_cli import channels
from vmdnn_cli.bullet import p, quiet
from vmdnn_cli.robot import derive_urdf

ARM = channels.ARM_JOINTS


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of two 3-vectors: np.cross's own products and differences, without its axis handling
    (np.cross was a quarter of the planning time; the result is bit-identical)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


class ArmKinematics:
    def __init__(self, link: str = "r_palm"):
        self.client = p.connect(p.DIRECT)
        self.robot = p.loadURDF(
            str(derive_urdf()),
            baseOrientation=p.getQuaternionFromEuler((0, 0, math.pi)),
            useFixedBase=True,
            physicsClientId=self.client,
        )
        n = p.getNumJoints(self.robot, self.client)
        infos = [p.getJointInfo(self.robot, i, physicsClientId=self.client) for i in range(n)]
        names = {j[1].decode(): j[0] for j in infos}
        self.link = {j[12].decode(): j[0] for j in infos}[link]
        self.movable = [j[0] for j in infos if j[2] != p.JOINT_FIXED]
        self.arm = [names[a] for a in ARM]
        self.neck = [names[n] for n in channels.NECK_JOINTS]
        self.head = {j[12].decode(): j[0] for j in infos}["head"]
        self.cols = [self.movable.index(j) for j in self.arm]  # arm columns of the Jacobian
        # PyBullet gives a fixed base's Jacobian in the base's inertial frame: rotate it to world
        base_q = p.getBasePositionAndOrientation(self.robot, physicsClientId=self.client)[1]
        self.base_R = np.array(p.getMatrixFromQuaternion(base_q)).reshape(3, 3)
        with quiet():  # Bullet builds its inverse-dynamics tree on the first Jacobian, warning per joint
            zeros = [0.0] * len(self.movable)
            p.calculateJacobian(self.robot, self.link, (0, 0, 0), zeros, zeros, zeros, physicsClientId=self.client)
        self.lo = np.radians(channels.LOW[:7])
        self.hi = np.radians(channels.HIGH[:7])

    def close(self) -> None:
        if p.isConnected(self.client):
            p.disconnect(self.client)

    def forward(self, q_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Palm position and rotation matrix for arm angles (degrees)."""
        targets = [[v] for v in np.radians(q_deg).tolist()]  # one call for the 7 joints
        p.resetJointStatesMultiDof(self.robot, self.arm, targets, physicsClientId=self.client)
        ls = p.getLinkState(self.robot, self.link, computeForwardKinematics=True, physicsClientId=self.client)
        return np.array(ls[4]), np.array(p.getMatrixFromQuaternion(ls[5])).reshape(3, 3)

    def movable_positions(self) -> list[float]:
        """Every movable joint's angle (rad), as the Jacobian wants them (one PyBullet call)."""
        return [s[0] for s in p.getJointStates(self.robot, self.movable, physicsClientId=self.client)]

    def solve(
        self,
        pos: np.ndarray,
        rot: np.ndarray | None,
        q0_deg: np.ndarray,
        iters: int = 150,
        z_weight: float = 0.3,
        x_weight: float = 0.05,
        damping: float = 0.02,
    ) -> tuple[np.ndarray, float, float, float]:
        """Arm angles (deg) putting the palm at `pos` with its axes near `rot`'s columns.

        The palm's z axis (the closing direction) is weighted by `z_weight`, its x axis (the
        fingers) by the weaker `x_weight`, so the closing direction is met first and the finger
        direction is a preference. Returns (q, position error m, z error deg, x error deg).
        """
        q = np.radians(np.asarray(q0_deg, dtype=np.float64)).copy()
        zeros = [0.0] * len(self.movable)
        for _ in range(iters):
            cur_p, cur_R = self.forward(np.degrees(q))
            err = [pos - cur_p]
            if rot is not None:  # small-angle rotation errors that align each axis
                err.append(z_weight * _cross(cur_R[:, 2], rot[:, 2]))
                err.append(x_weight * _cross(cur_R[:, 0], rot[:, 0]))
            e = np.concatenate(err)
            if np.linalg.norm(e) < 2e-4:
                break
            lin, ang = p.calculateJacobian(self.robot, self.link, (0, 0, 0), self.movable_positions(), zeros, zeros,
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

    # ------------------------------------------------------------------ head
    def eye(self, neck_deg: np.ndarray, eye_offset, eye_tilt: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Eye position and optical axis for neck (pitch, yaw) in degrees."""
        for j, v in zip(self.neck, np.radians(neck_deg)):
            p.resetJointState(self.robot, j, v, physicsClientId=self.client)
        ls = p.getLinkState(self.robot, self.head, computeForwardKinematics=True, physicsClientId=self.client)
        R = np.array(p.getMatrixFromQuaternion(ls[5])).reshape(3, 3)  # head: x left, y up, z forward
        a = math.radians(eye_tilt)  # the eye's fixed tilt about the head's left axis
        axis = R @ np.array([0.0, math.sin(a), math.cos(a)])
        return np.array(ls[4]) + R @ np.asarray(eye_offset), axis

    def look_at(self, target: np.ndarray, eye_offset, eye_tilt: float = 0.0, q0_deg=(0.0, 0.0),
                iters: int = 12) -> np.ndarray:  # fmt: skip
        """Neck (pitch, yaw) in degrees that point the eye's optical axis at `target`."""
        q = np.asarray(q0_deg, dtype=np.float64).copy()
        lo, hi = channels.LOW[7:9], channels.HIGH[7:9]

        def err(qq):
            pos, fwd = self.eye(qq, eye_offset, eye_tilt)
            d = (target - pos) / np.linalg.norm(target - pos)
            return d - fwd

        for _ in range(iters):
            e = err(q)
            if np.linalg.norm(e) < 1e-5:
                break
            J = np.stack([(err(q + dq) - e) / 0.01 for dq in (np.array([0.01, 0]), np.array([0, 0.01]))], 1)
            q = np.clip(q - np.linalg.lstsq(J, e, rcond=None)[0], lo, hi)
        return q

    # ------------------------------------------------------------------ clearance
    def place_boxes(self, boxes: list[tuple[tuple[float, float, float], tuple[float, float, float], float]]) -> None:
        """Static copies of the table objects: (centre, half extents, yaw deg) each."""
        for body in getattr(self, "boxes", []):
            p.removeBody(body, physicsClientId=self.client)
        self.boxes = []
        shapes = self.__dict__.setdefault("_box_shapes", {})  # one shape per size: shapes outlive bodies
        for centre, half, yaw in boxes:
            if tuple(half) not in shapes:
                shapes[tuple(half)] = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=self.client)
            shape = shapes[tuple(half)]
            quat = p.getQuaternionFromEuler((0, 0, math.radians(yaw)))
            self.boxes.append(p.createMultiBody(0, shape, -1, centre, quat, physicsClientId=self.client))

    def clearance(self, path_deg: np.ndarray, box: int, horizon: float = 0.05) -> float:
        """Smallest distance (m, at most `horizon`) between the robot and box `box` along `path_deg`."""
        best = horizon
        for q in path_deg:
            self.forward(q)
            pts = p.getClosestPoints(self.robot, self.boxes[box], horizon, physicsClientId=self.client)
            if pts:
                best = min(best, min(pt[8] for pt in pts))
        return float(best)
