"""The one PyBullet scene shared by collect, eval and occlude, as a Gymnasium environment.

The iCub upper body (robot.py) sits at a table with two boxes; a screen beyond the table shows
the gesture clip as a texture. The camera is the left eye; its field of view follows the
foveation level. Both the scripted tutor and the network act only through `step()`.

    env = VMDNNScene()
    obs, info = env.reset(seed=0, options={"spec": spec})
    while True:
        obs, _, terminated, truncated, info = env.step(action)   # action: 11 analog commands
        if terminated or truncated:
            break

Observation: "image" (48, 64) float32 in [-1, 1] (info["frame"] is the same as mono8),
"joints" (9,) degrees, "grasp" and "foveation" levels. Action: the 11 channels of channels.py.
"""

from __future__ import annotations

import math

import cv2
import gymnasium as gym
import numpy as np
from gymnasium import spaces

from vmdnn_cli import channels
from vmdnn_cli.bullet import p
from vmdnn_cli.robot import GRASP_POINT, HAND_JOINTS, derive_urdf, grasp_synergy
from vmdnn_cli.scene_config import OBJECT_SIZES, SceneConfig
from vmdnn_cli.spec import TrialSpec

# Home posture (paper §IV-C): head towards the screen, right arm stretched sideways, hand open. The
# head is pitched down and turned a little right so that the boxes on the table stay in view below
# the gesture figure (docs/departures.md).
HOME = np.array([-20.0, 80.0, 0.0, 20.0, 0.0, 0.0, 0.0, -19.0, -12.0, 1.0, 1.0])
CLOSE_LEVEL = 5.5  # a grasp level at or above this closes the hand (the judge's "grasp" moment)
HOLD_LEVEL = 9.0  # at or above this the hand has closed: a pinched box is held with hold_force
# the joints that squeeze with hold_force; the pinky stays soft (pushing harder it levers the box out)
SQUEEZE = tuple(n.startswith(("r_thumb", "r_index", "r_middle")) for n in HAND_JOINTS)


def eye_tilt_matrix(tilt_deg: float) -> np.ndarray:
    """Rotation of the eye about the head's left axis (positive tilt looks up)."""
    a = math.radians(tilt_deg)
    return np.array([[1, 0, 0], [0, math.cos(a), math.sin(a)], [0, -math.sin(a), math.cos(a)]])


class VMDNNScene(gym.Env):
    metadata = {"render_modes": ("rgb_array",), "render_fps": 10}  # noqa: RUF012 (Gymnasium's convention)

    def __init__(self, config: SceneConfig | None = None):
        self.cfg = config or SceneConfig()
        c = self.cfg
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(-1.0, 1.0, (c.height, c.width), np.float32),
                "joints": spaces.Box(channels.LOW[:9], channels.HIGH[:9], dtype=np.float64),
                "grasp": spaces.Box(1.0, 10.0, (), np.float64),
                "foveation": spaces.Box(1.0, 10.0, (), np.float64),
            }
        )
        self.action_space = spaces.Box(channels.LOW, channels.HIGH, dtype=np.float64)
        self.client = p.connect(p.DIRECT)
        self.urdf = derive_urdf()  # resolved once: every reset loads it into a fresh world
        self._eye_offset = np.array(c.eye_offset)  # constants of every frame, made once
        self._eye_tilt = eye_tilt_matrix(c.eye_tilt)
        self._build_world()
        self.spec_: TrialSpec | None = None
        self.t = 0

    # ---------------------------------------------------------------- world construction
    def _build_world(self) -> None:
        c, cid = self.cfg, self.client
        p.resetSimulation(physicsClientId=cid)
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        p.setTimeStep(1.0 / c.physics_hz, physicsClientId=cid)
        self.objects: list[int] = []  # the boxes, added by reset
        self.robot = p.loadURDF(
            str(self.urdf),
            basePosition=(0, 0, 0),
            baseOrientation=p.getQuaternionFromEuler((0, 0, math.pi)),  # root link faces -x
            useFixedBase=True,
            flags=p.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=cid,
        )
        info = [p.getJointInfo(self.robot, i, physicsClientId=cid) for i in range(p.getNumJoints(self.robot, cid))]
        self.joint_index = {j[1].decode(): j[0] for j in info}
        self.link_index = {j[12].decode(): j[0] for j in info}
        self.arm_neck = [self.joint_index[n] for n in channels.JOINTS]
        self.hand = [self.joint_index[n] for n in HAND_JOINTS]
        self.head_link = self.link_index["head"]
        self.palm_link = self.link_index["r_palm"]
        hand_names = ("r_hand", "r_palm") + tuple(n for n in self.link_index if n.startswith(("r_thumb", "r_index", "r_middle", "r_pinky")))
        self.hand_links = {self.link_index[n] for n in hand_names}
        self.thumb_links = {self.link_index[n] for n in hand_names if n.startswith("r_thumb")}
        self.finger_links = {self.link_index[n] for n in hand_names if n.startswith(("r_index", "r_middle", "r_pinky"))}
        for link in self.hand_links:
            p.changeDynamics(self.robot, link, lateralFriction=c.finger_friction,
                             spinningFriction=c.finger_spinning_friction, physicsClientId=cid)  # fmt: skip
        for j in self.arm_neck + self.hand:  # no default velocity motors
            p.setJointMotorControl2(self.robot, j, p.VELOCITY_CONTROL, force=0, physicsClientId=cid)
        # table
        (tx, ty), (hx, hy), th = c.table_centre, c.table_half, c.table_height
        g = c.table_gray
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=(hx, hy, 0.02), physicsClientId=cid)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=(hx, hy, 0.02), rgbaColor=(g, g, g, 1), physicsClientId=cid)
        self.table = p.createMultiBody(0, col, vis, (tx, ty, th - 0.02), physicsClientId=cid)
        p.changeDynamics(self.table, -1, lateralFriction=c.table_friction, physicsClientId=cid)
        # screen: a thin panel facing the robot; the clip is mapped onto it at render time
        sx, sy, sz = c.screen_centre
        w, h = c.screen_size[0] / 2, c.screen_size[1] / 2
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=(0.005, w, h), rgbaColor=(0.5, 0.5, 0.5, 1),
                                  physicsClientId=cid)  # fmt: skip
        self.screen = p.createMultiBody(0, -1, vis, (sx + 0.005, sy, sz), physicsClientId=cid)
        # the screen's corners (top-left, top-right, bottom-right, bottom-left as the robot sees it)
        self.screen_corners = np.array([(sx, sy + w, sz + h), (sx, sy - w, sz + h), (sx, sy - w, sz - h), (sx, sy + w, sz - h)])
        self._corners_h = np.c_[self.screen_corners, np.ones(4)].T  # (4, 4) homogeneous, one per column
        self.screen_frames: np.ndarray | None = None
        self.screen_image: np.ndarray | None = None
        self._shapes: dict[str, tuple[int, int]] = {}

    def _object_shapes(self, kind: str) -> tuple[int, int]:
        """Collision and visual shape of a box type, made once per scene (shapes outlive bodies)."""
        if kind not in self._shapes:
            half = [s / 2 for s in OBJECT_SIZES[kind]]
            g, cid = self.cfg.object_gray, self.client
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=(g, g, g, 1), physicsClientId=cid)
            self._shapes[kind] = (col, vis)
        return self._shapes[kind]

    # ---------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        spec = (options or {}).get("spec")
        if not isinstance(spec, TrialSpec):
            raise TypeError("VMDNNScene.reset needs options={'spec': TrialSpec}")
        self.spec_ = spec
        # A fresh world every trial (14 ms): removing and re-adding the boxes kept some of Bullet's
        # state across trials (a blind rollout's verdict depended on the trials its scene ran
        # before; test_scene.py), so a trial's physics now depends on its spec and commands only.
        self._build_world()
        cid, c = self.client, self.cfg
        for o in spec.objects:
            half = [s / 2 for s in OBJECT_SIZES[o.kind]]
            col, vis = self._object_shapes(o.kind)
            quat = p.getQuaternionFromEuler((0, 0, math.radians(o.yaw)))
            body = p.createMultiBody(c.object_mass, col, vis, (o.x, o.y, c.table_height + half[2]), quat, physicsClientId=cid)
            p.changeDynamics(body, -1, lateralFriction=c.object_friction, spinningFriction=c.object_spinning_friction,
                             rollingFriction=0.0001, physicsClientId=cid)  # fmt: skip
            self.objects.append(body)
        self.rest_positions = [self.object_position(i) for i in range(len(self.objects))]
        self.rest_heights = [float(r[2]) for r in self.rest_positions]
        for j, v in zip(self.arm_neck, np.radians(HOME[:9])):
            p.resetJointState(self.robot, j, v, 0.0, physicsClientId=cid)
        for j in self.hand:
            p.resetJointState(self.robot, j, 0.0, 0.0, physicsClientId=cid)
        self.fovea = float(HOME[channels.FOVEATION])
        self.grasp = float(HOME[channels.GRASP])
        self.grasp_nearest: int | None = None  # object nearest the palm when the grasp closed
        self.gripping = False  # closed on a pinched object: thumb, index and middle push with hold_force
        if spec.gesture is not None:
            from vmdnn_cli.gestures import screen_frames

            self.screen_frames = screen_frames(spec.gesture, spec.subject, seed=spec.seed * 1000 + spec.index)
        else:
            self.screen_frames = None
        self.t = 1
        self._update_screen()
        self._apply(HOME)
        for _ in range(10):  # let the objects settle on the table
            p.stepSimulation(physicsClientId=cid)
        return self._observe()

    def step(self, action):
        action = channels.clip(np.asarray(action, dtype=np.float64).reshape(channels.N_CHANNELS))
        self._apply(action)
        for _ in range(self.cfg.substeps):
            p.stepSimulation(physicsClientId=self.client)
        if self.grasp_nearest is None and action[channels.GRASP] >= CLOSE_LEVEL:
            self.grasp_nearest = self.nearest_object()
        self._update_grip()
        self.t += 1
        self._update_screen()
        obs, info = self._observe()
        truncated = self.t > self.cfg.n_steps
        return obs, 0.0, False, truncated, info

    def close(self):
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None

    # ---------------------------------------------------------------- internals
    def _apply(self, action: np.ndarray) -> None:
        c, cid = self.cfg, self.client
        p.setJointMotorControlArray(
            self.robot, self.arm_neck, p.POSITION_CONTROL, targetPositions=np.radians(action[:9]),
            forces=[c.arm_force] * 9, positionGains=[c.position_gain] * 9, physicsClientId=cid,
        )  # fmt: skip
        self.grasp = float(action[channels.GRASP])
        self.fovea = float(action[channels.FOVEATION])
        targets = grasp_synergy(self.grasp)
        hold = self.gripping and self.grasp >= CLOSE_LEVEL
        force = [c.hold_force if hold and squeeze else c.hand_force for squeeze in SQUEEZE]
        p.setJointMotorControlArray(
            self.robot, self.hand, p.POSITION_CONTROL, targetPositions=[targets[n] for n in HAND_JOINTS],
            forces=force, positionGains=[c.position_gain] * len(self.hand),
            physicsClientId=cid,
        )  # fmt: skip

    def _update_grip(self) -> None:
        """The hand closes softly (hand_force, so a tall box is not pushed over before the thumb
        meets it); once the grasp level reaches HOLD_LEVEL with the thumb and a finger both
        touching one object, thumb, index and middle squeeze with hold_force until the level drops
        below CLOSE_LEVEL. Off (no contact queries) while hold_force == hand_force, the default:
        measured, a harder hold loses boxes the soft one keeps (docs/scene.md)."""
        if self.grasp < CLOSE_LEVEL:
            self.gripping = False
        elif not self.gripping and self.grasp >= HOLD_LEVEL and self.cfg.hold_force != self.cfg.hand_force:
            self.gripping = any(self.pinches(i) for i in range(len(self.objects)))

    def pinches(self, i: int) -> bool:
        """Whether the thumb and a finger both touch object i."""
        links = {pt[3] for pt in p.getContactPoints(self.robot, self.objects[i], physicsClientId=self.client)}
        return bool(links & self.thumb_links) and bool(links & self.finger_links)

    def _update_screen(self) -> None:
        """The screen shows clip frame t during the gesture window, then holds the last one."""
        if self.screen_frames is not None:
            self.screen_image = self.screen_frames[min(self.t, len(self.screen_frames)) - 1]
        else:
            self.screen_image = None

    def fov(self, level: float) -> float:
        """Vertical field of view (degrees) for a foveation level 1..10: zoom, centred."""
        c = self.cfg
        s = (min(max(level, 1.0), 10.0) - 1) / 9
        # interpolate the tangent so zoom is linear in magnification
        t = math.tan(math.radians(c.fov_wide / 2)) * (1 - s) + math.tan(math.radians(c.fov_narrow / 2)) * s
        return math.degrees(2 * math.atan(t))

    def eye_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Left-eye position and rotation (columns: left, up, forward) in the world."""
        ls = p.getLinkState(self.robot, self.head_link, computeForwardKinematics=True, physicsClientId=self.client)
        R = np.array(p.getMatrixFromQuaternion(ls[5])).reshape(3, 3)  # head: x left, y up, z forward
        pos = np.array(ls[4]) + R @ self._eye_offset
        return pos, R @ self._eye_tilt

    def render_frame(self, fovea: float | None = None) -> np.ndarray:
        """The left-eye image as mono8 (48, 64)."""
        c = self.cfg
        pos, R = self.eye_pose()
        view = p.computeViewMatrix(pos, pos + R[:, 2], R[:, 1], physicsClientId=self.client)
        proj = p.computeProjectionMatrixFOV(self.fov(self.fovea if fovea is None else fovea),
                                            c.width / c.height, c.near, c.far, physicsClientId=self.client)  # fmt: skip
        w, h = c.width * c.render_scale, c.height * c.render_scale
        _, _, rgba, _, seg = p.getCameraImage(
            w, h, view, proj, renderer=p.ER_TINY_RENDERER, shadow=0, physicsClientId=self.client,
        )  # fmt: skip
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3]
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        if self.screen_image is not None:
            self._composite_screen(gray, np.asarray(seg).reshape(h, w), view, proj)
        if c.render_scale > 1:
            gray = cv2.resize(gray, (c.width, c.height), interpolation=cv2.INTER_AREA)
        return gray

    def _composite_screen(self, gray: np.ndarray, seg: np.ndarray, view, proj) -> None:
        """Map the clip frame onto the visible screen pixels (an emissive display)."""
        mask = seg == self.screen
        if not mask.any():
            return
        h, w = gray.shape
        M = np.array(proj).reshape(4, 4).T @ np.array(view).reshape(4, 4).T  # column-major lists
        clip = M @ self._corners_h
        ndc = clip[:2] / clip[3]
        dst = np.stack([(ndc[0] + 1) / 2 * w, (1 - ndc[1]) / 2 * h], 1).astype(np.float32)
        fh, fw = self.screen_image.shape
        src = np.array([(0, 0), (fw, 0), (fw, fh), (0, fh)], np.float32)
        H = cv2.getPerspectiveTransform(src, dst)
        warped = cv2.warpPerspective(self.screen_image, H, (w, h), flags=cv2.INTER_AREA)
        gray[mask] = warped[mask]

    def joint_positions(self) -> np.ndarray:
        states = p.getJointStates(self.robot, self.arm_neck, physicsClientId=self.client)
        return np.degrees([s[0] for s in states])

    def analog_state(self) -> np.ndarray:
        """The 11-vector of measured joints (deg), grasp level and foveation level."""
        return np.concatenate([self.joint_positions(), [self.grasp, self.fovea]])

    def _observe(self):
        frame = self.render_frame()
        joints = self.joint_positions()
        obs = {
            "image": (frame.astype(np.float32) / 127.5 - 1.0),
            "joints": joints,
            "grasp": np.asarray(self.grasp, dtype=np.float64),
            "foveation": np.asarray(self.fovea, dtype=np.float64),
        }
        info = {"frame": frame, "step": self.t, "state": np.concatenate([joints, [self.grasp, self.fovea]])}
        return obs, info

    # ---------------------------------------------------------------- privileged state
    def object_position(self, i: int) -> np.ndarray:
        return np.array(p.getBasePositionAndOrientation(self.objects[i], physicsClientId=self.client)[0])

    def object_yaw(self, i: int) -> float:
        q = p.getBasePositionAndOrientation(self.objects[i], physicsClientId=self.client)[1]
        return math.degrees(p.getEulerFromQuaternion(q)[2])

    def object_tilt(self, i: int) -> float:
        """Degrees between the object's up axis and the world's (0 standing, 90 on its side)."""
        q = p.getBasePositionAndOrientation(self.objects[i], physicsClientId=self.client)[1]
        up_z = p.getMatrixFromQuaternion(q)[8]
        return math.degrees(math.acos(max(-1.0, min(1.0, up_z))))

    def object_shift(self, i: int) -> float:
        """How far (m) the object's centre has moved across the table since reset."""
        return float(np.linalg.norm(self.object_position(i)[:2] - self.rest_positions[i][:2]))

    def palm_pose(self) -> tuple[np.ndarray, np.ndarray]:
        ls = p.getLinkState(self.robot, self.palm_link, computeForwardKinematics=True, physicsClientId=self.client)
        return np.array(ls[4]), np.array(p.getMatrixFromQuaternion(ls[5])).reshape(3, 3)

    def grasp_centre(self) -> np.ndarray:
        """The point between finger and thumb pads, where a grasped object sits."""
        pos, R = self.palm_pose()
        return pos + R @ np.array(GRASP_POINT)

    def nearest_object(self) -> int:
        g = self.grasp_centre()
        return int(np.argmin([np.linalg.norm(self.object_position(i) - g) for i in range(len(self.objects))]))

    def touches_hand(self, i: int) -> bool:
        pts = p.getContactPoints(self.robot, self.objects[i], physicsClientId=self.client)
        return any(pt[3] in self.hand_links for pt in pts)

    def render(self):
        return self.render_frame()
