"""The arm's IK twin: its batched PyBullet calls and hand-written cross product change nothing."""

import numpy as np

from vmdnn_cli import channels
from vmdnn_cli.bullet import p
from vmdnn_cli.kinematics import ArmKinematics, _cross


def test_cross_is_numpys_to_the_bit():
    rng = np.random.default_rng(0)
    for a, b in rng.normal(size=(2000, 2, 3)) * 10.0 ** rng.integers(-6, 3, size=(2000, 2, 1)):
        assert np.array_equal(_cross(a, b), np.cross(a, b))


def test_forward_sets_the_arm_as_one_joint_at_a_time_would():
    ik = ArmKinematics()
    try:
        rng = np.random.default_rng(1)
        for q in rng.uniform(channels.LOW[:7], channels.HIGH[:7], size=(20, 7)):
            pos, rot = ik.forward(q)
            states = [s[0] for s in p.getJointStates(ik.robot, ik.arm, physicsClientId=ik.client)]
            assert states == np.radians(q).tolist()
            for j, v in zip(ik.arm, np.radians(q)):
                p.resetJointState(ik.robot, j, v, physicsClientId=ik.client)
            ls = p.getLinkState(ik.robot, ik.link, computeForwardKinematics=True, physicsClientId=ik.client)
            assert np.array_equal(pos, np.array(ls[4]))
            assert np.array_equal(rot, np.array(p.getMatrixFromQuaternion(ls[5])).reshape(3, 3))
    finally:
        ik.close()


def test_solve_reaches_a_reachable_palm_pose():
    ik = ArmKinematics()
    try:
        q_goal = np.array([-30.0, 30.0, 10.0, 50.0, 0.0, -10.0, 0.0])
        pos, rot = ik.forward(q_goal)
        q, pos_err, z_err, x_err = ik.solve(pos, rot, q_goal + 8.0)
        assert pos_err < 1e-3 and z_err < 1.0 and x_err < 5.0
        assert np.all(q >= channels.LOW[:7] - 1e-9) and np.all(q <= channels.HIGH[:7] + 1e-9)
    finally:
        ik.close()
