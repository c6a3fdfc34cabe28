"""The 11 analog channels the network reads and writes (paper §IV-A, §IV-B).

Order: the 7 right-arm joints, the 2 neck joints, grasp level, foveation level. Joint values are
in degrees; their ranges are the joint limits of the official iCub model (icub-models,
iCubGazeboV2_5). Grasp and foveation are levels 1..10. Everything that stores, encodes or
executes an 11-vector (scene action, MCAP log, softmax encoding) uses this order.
"""

from __future__ import annotations

import numpy as np

ARM_JOINTS = (
    "r_shoulder_pitch",
    "r_shoulder_roll",
    "r_shoulder_yaw",
    "r_elbow",
    "r_wrist_prosup",
    "r_wrist_pitch",
    "r_wrist_yaw",
)
NECK_JOINTS = ("neck_pitch", "neck_yaw")
JOINTS = ARM_JOINTS + NECK_JOINTS  # the 9 controlled joints
CHANNELS = JOINTS + ("grasp", "foveation")  # the 11 analog values
N_JOINTS = len(JOINTS)
N_CHANNELS = len(CHANNELS)
GRASP = CHANNELS.index("grasp")
FOVEATION = CHANNELS.index("foveation")

# (low, high) per channel: degrees for joints (iCub joint limits), levels for grasp / foveation.
RANGES = np.array(
    [
        (-95.5, 10.0),  # r_shoulder_pitch
        (0.0, 160.8),  # r_shoulder_roll
        (-37.0, 80.0),  # r_shoulder_yaw
        (15.0, 106.0),  # r_elbow
        (-60.0, 60.0),  # r_wrist_prosup
        (-80.0, 25.0),  # r_wrist_pitch
        (-20.0, 25.0),  # r_wrist_yaw
        (-40.0, 22.0),  # neck_pitch
        (-50.0, 50.0),  # neck_yaw
        (1.0, 10.0),  # grasp level
        (1.0, 10.0),  # foveation level
    ],
    dtype=np.float64,
)
LOW = RANGES[:, 0]
HIGH = RANGES[:, 1]


def clip(values: np.ndarray) -> np.ndarray:
    """Clip an (..., 11) array of analog values into the channels' ranges."""
    return np.minimum(np.maximum(values, LOW), HIGH)  # np.clip's values, at half its overhead
