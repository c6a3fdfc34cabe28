"""The upper-body URDF derived from icub-models loads in PyBullet with the joints we control."""

import math

import numpy as np

from vmdnn_cli import channels, robot
from vmdnn_cli.bullet import p
from vmdnn_cli.robot import GRASP_POINT, HAND_JOINTS, closed_angles, decimate, derive_urdf, grasp_synergy


def _load():
    cid = p.connect(p.DIRECT)
    body = p.loadURDF(str(derive_urdf()), useFixedBase=True, physicsClientId=cid)
    joints = {}
    for i in range(p.getNumJoints(body, physicsClientId=cid)):
        info = p.getJointInfo(body, i, physicsClientId=cid)
        joints[info[1].decode()] = info
    return cid, joints


def test_derived_urdf_has_the_controlled_joints_with_icub_limits():
    cid, joints = _load()
    try:
        movable = {n for n, j in joints.items() if j[2] != p.JOINT_FIXED}
        assert set(channels.JOINTS) <= movable
        assert set(HAND_JOINTS) <= movable  # the added fingers
        assert movable == set(channels.JOINTS) | set(HAND_JOINTS)  # torso, neck roll, legs, left arm gone
        for k, name in enumerate(channels.JOINTS):
            lo, hi = joints[name][8], joints[name][9]
            assert abs(math.degrees(lo) - channels.LOW[k]) < 0.2
            assert abs(math.degrees(hi) - channels.HIGH[k]) < 0.2
        assert not any(n.startswith(("l_", "r_hip", "r_knee", "r_ankle")) for n in joints)
    finally:
        p.disconnect(cid)


def test_derived_urdf_uses_local_meshes_and_is_cached():
    path = derive_urdf()
    text = path.read_text()
    assert "package://" not in text
    assert path == derive_urdf()  # second call: the cached file
    for name in {line.split('"')[1] for line in text.splitlines() if 'filename="' in line}:
        assert (path.parent / name).exists()


def test_decimation_reduces_triangles_and_keeps_the_shape():
    rng = np.random.default_rng(0)
    # a finely tessellated unit square: 2 * 50 * 50 triangles
    n = 50
    g = np.linspace(0, 1, n + 1)
    tris = []
    for i in range(n):
        for j in range(n):
            a, b, c, d = (g[i], g[j], 0), (g[i + 1], g[j], 0), (g[i + 1], g[j + 1], 0), (g[i], g[j + 1], 0)
            tris += [(a, b, c), (a, c, d)]
    tris = np.array(tris) + rng.normal(0, 1e-4, (len(tris), 3, 3))
    verts, faces = decimate(tris, 0.1)
    assert len(faces) < len(tris) / 5
    assert np.allclose(verts.min(0)[:2], 0, atol=0.06) and np.allclose(verts.max(0)[:2], 1, atol=0.06)


def test_grasp_synergy_spans_open_to_closed():
    assert all(v == 0 for v in grasp_synergy(1).values())
    closed = grasp_synergy(10)
    assert closed == closed_angles()
    half = grasp_synergy(5.5)
    assert all(abs(half[k] - closed[k] / 2) < 1e-9 for k in HAND_JOINTS)


def test_closed_angles_travel_the_spread_further(monkeypatch):
    monkeypatch.setattr(robot, "SPREAD", 0.0)
    assert closed_angles() == HAND_JOINTS  # the first hand
    monkeypatch.setattr(robot, "SPREAD", 0.01)
    wide = closed_angles()
    for name in ("r_thumb", "r_index", "r_middle"):
        travel = robot.PROX_L * (math.sin(wide[f"{name}_proximal"]) - math.sin(HAND_JOINTS[f"{name}_proximal"]))
        assert abs(travel - 0.01) < 1e-9  # each pad travels the extra opening
        assert abs(wide[f"{name}_distal"] + wide[f"{name}_proximal"]) < 1e-9  # pads stay parallel
    assert wide["r_pinky"] > HAND_JOINTS["r_pinky"]


def _pad_faces(cid, body, joints):
    """The open hand's inner pad faces along the palm's closing axis, and the grasp centre, in the
    palm frame (m)."""
    link = {p.getJointInfo(body, j[0], physicsClientId=cid)[12].decode(): j[0] for j in joints.values()}
    palm = link["r_palm"]
    ps = p.getLinkState(body, palm, computeForwardKinematics=True, physicsClientId=cid)
    pos, rot = np.array(ps[4]), np.array(p.getMatrixFromQuaternion(ps[5])).reshape(3, 3)

    def z_of(name):
        s = p.getLinkState(body, link[name], computeForwardKinematics=True, physicsClientId=cid)
        return (rot.T @ (np.array(s[4]) - pos))[2]

    half = robot.FINGER_W / 2
    return z_of("r_index_2") + half, z_of("r_thumb_2") - half


def test_the_open_hand_clears_a_box_by_the_spread_and_centres_the_grasp_point():
    cid, joints = _load()
    try:
        body = 0
        finger, thumb = _pad_faces(cid, body, joints)
        clearance = thumb - finger
        assert abs(clearance - (robot.GAP - robot.FINGER_W + 2 * robot.SPREAD)) < 1e-4
        assert abs((finger + thumb) / 2 - GRASP_POINT[2]) < 1e-4  # the grasp point between the pads
        assert (clearance - 0.028) / 2 > 0.02  # > 2 cm a side past the 2.8 cm box
    finally:
        p.disconnect(cid)
