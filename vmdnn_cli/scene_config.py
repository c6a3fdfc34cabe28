"""Settings of the PyBullet scene (paper §IV-A, §IV-C; DESIGN.md "The scene").

World frame: the robot's root link at the origin, x forward, y to the robot's left, z up; metres.
Everything the scene, the tutor and the split generator share about geometry lives here.
"""

from __future__ import annotations

from dataclasses import dataclass

# Object sizes (paper §IV-C) as box extents along local x (width), y (the 2.8 cm thickness), z.
OBJECT_SIZES = {"tall": (0.05, 0.028, 0.10), "long": (0.10, 0.028, 0.05)}
ORIENTATIONS = (-30.0, -15.0, 0.0, 15.0, 30.0)  # paper §IV-C has ±45 and ±22.5: see docs (wrist limits)

# Orientation is measured from the right hand's reach bearing at the object's spot, which turns
# with y (the iCub wrist cannot present every world yaw everywhere): world yaw = orientation +
# BEARING_PER_M * (y - BEARING_Y0). Measured with kinematics.ArmKinematics over the workspace.
BEARING_PER_M = 220.0  # degrees per metre of y
BEARING_Y0 = -0.032  # y (m) where the bearing is straight ahead


def world_yaw(orientation: float, y: float) -> float:
    return orientation + BEARING_PER_M * (y - BEARING_Y0)


@dataclass(frozen=True)
class SceneConfig:
    # timing
    n_steps: int = 120  # model steps per trial (DESIGN.md trial table)
    step_seconds: float = 0.1  # simulated seconds per model step
    physics_hz: int = 240  # PyBullet time step 1/240 s (its default)
    # camera (paper §IV-A: left eye, 64 (w) x 48 (h) grayscale)
    width: int = 64
    height: int = 48
    render_scale: int = 1  # render at scale x the size, then area-downsample
    fov_wide: float = 56.0  # vertical field of view at foveation level 1 (degrees)
    fov_narrow: float = 14.0  # ... at level 10
    eye_offset: tuple[float, float, float] = (0.034, 0.065, 0.075)  # head frame: left, up, forward (m)
    eye_tilt: float = -20.0  # the eyes' fixed tilt below the head's forward axis (degrees)
    near: float = 0.02
    far: float = 3.0
    # table: top surface height and the centre / half extents of its top (x, y)
    table_height: float = -0.10
    table_centre: tuple[float, float] = (0.30, -0.08)
    table_half: tuple[float, float] = (0.18, 0.30)
    # screen beyond the table, facing the robot, showing the gesture clip; low and near enough that
    # from the home posture the figure and the boxes share the view (docs/departures.md)
    screen_centre: tuple[float, float, float] = (0.90, -0.05, -0.19)
    screen_size: tuple[float, float] = (0.88, 0.66)  # width, height (m)
    # workspace for object centres (x range, y range), inside the table and the arm's reach
    workspace_x: tuple[float, float] = (0.30, 0.325)
    workspace_y: tuple[float, float] = (-0.23, -0.01)
    # objects
    object_mass: float = 0.05  # kg
    object_friction: float = 2.0
    finger_friction: float = 2.0
    object_spinning_friction: float = 0.002  # torsional friction of a box's contacts (Bullet's spinningFriction)
    finger_spinning_friction: float = 0.0  # ... of the hand's links: what stops a pinched box pivoting between the pads
    table_friction: float = 0.8  # Bullet multiplies a contact's two coefficients: box on table 1.6
    object_gray: float = 0.25  # rendered intensity (same for both objects: type is read from shape)
    table_gray: float = 0.8
    # motors
    arm_force: float = 40.0  # N m per arm/neck joint
    hand_force: float = 1.5  # N m per finger joint while closing (5 with the wider hand knocked tall boxes over)
    hold_force: float = 1.5  # N m for thumb, index, middle once closed on a box (= hand_force: off, measured)
    position_gain: float = 0.3

    @property
    def substeps(self) -> int:
        return max(1, round(self.step_seconds * self.physics_hz))
