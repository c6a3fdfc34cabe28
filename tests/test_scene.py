"""The Gymnasium scene: spaces, images, the gesture screen and foveation (real PyBullet)."""

import numpy as np

from vmdnn_cli import channels
from vmdnn_cli.scene import HOME
from vmdnn_cli.spec import ObjectSpec, TrialSpec


def _spec(gesture="left", subject="s1", objects=None):
    objects = objects or (ObjectSpec("tall", 0.31, -0.06, -10.0), ObjectSpec("long", 0.31, -0.18, 20.0))
    return TrialSpec("tr", 0, 0, gesture, subject, objects)


def test_observation_matches_the_spaces(scene):
    obs, info = scene.reset(seed=0, options={"spec": _spec()})
    assert obs["image"].shape == (48, 64) and obs["image"].dtype == np.float32
    assert -1.0 <= obs["image"].min() and obs["image"].max() <= 1.0
    assert scene.observation_space.contains(obs)
    assert info["frame"].dtype == np.uint8 and info["frame"].shape == (48, 64)
    np.testing.assert_allclose(obs["image"], info["frame"] / 127.5 - 1.0, atol=1e-6)
    obs, _, terminated, truncated, info = scene.step(HOME)
    assert info["step"] == 2 and not terminated and not truncated
    np.testing.assert_allclose(obs["joints"], HOME[:9], atol=1.0)


def test_position_control_follows_the_commands(scene):
    scene.reset(options={"spec": _spec()})
    target = HOME.copy()
    target[channels.CHANNELS.index("r_elbow")] = 60.0
    target[channels.CHANNELS.index("neck_yaw")] = -20.0
    for _ in range(10):
        obs, *_ = scene.step(target)
    np.testing.assert_allclose(obs["joints"], target[:9], atol=1.5)


def test_the_screen_shows_the_gesture_clip(scene):
    frames = {}
    for gesture in ("left", "right", "tall", "long"):
        scene.reset(options={"spec": _spec(gesture)})
        for _ in range(22):  # into the held pose of the clip
            _, _, _, _, info = scene.step(HOME)
        frames[gesture] = info["frame"].astype(float)
    for a, fa in frames.items():
        for b, fb in frames.items():
            if a < b:
                assert np.abs(fa - fb).mean() > 0.5, (a, b)
    scene.reset(options={"spec": _spec("left", "s2")})
    for _ in range(22):
        _, _, _, _, info = scene.step(HOME)
    assert np.abs(info["frame"] - frames["left"]).mean() > 0.5  # another subject looks different


def _dark_pixels(scene, fovea):
    return int((scene.render_frame(fovea=fovea) < 100).sum())


def test_foveation_makes_the_target_larger(scene):
    from vmdnn_cli.kinematics import ArmKinematics

    spec = _spec(objects=(ObjectSpec("tall", 0.31, -0.12, 0.0),))
    scene.reset(options={"spec": spec})
    ik = ArmKinematics()
    neck = ik.look_at(np.array([0.31, -0.12, scene.cfg.table_height + 0.05]), scene.cfg.eye_offset, scene.cfg.eye_tilt)
    ik.close()
    command = HOME.copy()
    command[7:9] = neck
    for _ in range(10):
        scene.step(command)
    wide, narrow = _dark_pixels(scene, 1), _dark_pixels(scene, 10)
    assert narrow > 4 * wide > 0
    assert scene.fov(1) > scene.fov(5) > scene.fov(10)


def test_the_hand_squeezes_with_hold_force_once_it_pinches_a_box(tutor):
    """Soft close, firm hold: the fingers push with hand_force until the thumb and a finger both
    touch the box, then with hold_force; the motors' torques show it (real physics)."""
    from vmdnn_cli.bullet import p
    from vmdnn_cli.judge import judge
    from vmdnn_cli.scene import CLOSE_LEVEL, VMDNNScene
    from vmdnn_cli.scene_config import SceneConfig
    from vmdnn_cli.splits import make_split

    spec = make_split("tr")[0]
    plan = tutor.plan(spec)
    peak, first_grip = {}, {}
    for hold in (1.5, 4.0):
        env = VMDNNScene(SceneConfig(hand_force=1.5, hold_force=hold))
        env.reset(options={"spec": spec})
        gripping, torques = [], []
        for c in plan.commands:
            env.step(c)
            gripping.append(env.gripping)
            states = p.getJointStates(env.robot, env.hand, physicsClientId=env.client)
            torques.append(max(abs(s[3]) for s in states))
        assert judge(env).success
        env.close()
        g = np.array(gripping)
        if hold == 1.5:
            assert not g.any()  # no hold force: the contacts are never asked for
        else:
            t = int(np.argmax(g))  # the first step it pinches: after the close began, held to the end
            assert g.any() and plan.commands[t, channels.GRASP] >= CLOSE_LEVEL and g[t:].all()
            assert not g[: int(np.argmax(plan.commands[:, channels.GRASP] >= CLOSE_LEVEL))].any()
            first_grip[hold] = t
        peak[hold] = max(torques[first_grip.get(4.0, 100) + 1 :])
    assert peak[1.5] <= 1.5 + 1e-6 and peak[4.0] > 1.5 + 0.5, peak  # the squeeze goes past the soft close


def test_a_pushed_box_slides_on_a_slippery_table_and_tips_on_the_default():
    """`SceneConfig.table_friction` is the table's: a tall box set moving at 0.3 m/s across its thin
    side tips over on the default table (box on table 1.6) and slides centimetres standing on a
    slippery one, what the closing hand does to a box off the pads' centre (real physics)."""
    from vmdnn_cli.bullet import p
    from vmdnn_cli.scene import VMDNNScene
    from vmdnn_cli.scene_config import SceneConfig

    moved = {}
    for friction in (SceneConfig().table_friction, 0.1):
        env = VMDNNScene(SceneConfig(table_friction=friction))
        env.reset(options={"spec": _spec()})
        assert p.getDynamicsInfo(env.table, -1, physicsClientId=env.client)[1] == friction
        p.resetBaseVelocity(env.objects[0], (0.0, 0.3, 0.0), (0.0, 0.0, 0.0), physicsClientId=env.client)
        for _ in range(5):
            env.step(HOME)
        moved[friction] = (env.object_tilt(0), env.object_shift(0))
        env.close()
    assert moved[SceneConfig().table_friction][0] > 45.0, moved  # knocked over
    assert moved[0.1][0] < 5.0 and moved[0.1][1] > 0.015, moved  # slid, standing


def test_a_trial_does_not_depend_on_the_trials_before_it():
    """Every reset builds a fresh world. tests/data/history_commands.npz holds the commands a
    network executed in TR 6 (vision blanked from step 51) and then, in the same scene, in TR 62
    (blanked from 66): with the old reset (boxes removed and re-added in one world) TR 62 was lifted
    there and pushed away in a new scene. Both scenes now play it out bit for bit the same."""
    from pathlib import Path

    from vmdnn_cli.judge import judge
    from vmdnn_cli.scene import VMDNNScene
    from vmdnn_cli.splits import make_split

    specs = make_split("tr")
    recorded = np.load(Path(__file__).parent / "data" / "history_commands.npz")

    def play(env) -> tuple[np.ndarray, dict]:
        env.reset(options={"spec": specs[62]})
        poses = []
        for c in recorded["trial"]:
            env.step(c)
            poses.append(np.concatenate([env.object_position(i) for i in range(len(env.objects))]))
        return np.array(poses), judge(env).to_dict()

    fresh = VMDNNScene()
    used = VMDNNScene()
    used.reset(options={"spec": specs[6]})
    for c in recorded["before"]:
        used.step(c)
    a, b = play(fresh), play(used)
    fresh.close()
    used.close()
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]


def test_the_torsional_frictions_reach_the_boxes_and_the_hand():
    """`object_spinning_friction` and `finger_spinning_friction` (Bullet's spinningFriction) are set
    on both boxes and on every hand link, the defaults what the scene had before they were fields."""
    from vmdnn_cli.bullet import p
    from vmdnn_cli.scene import VMDNNScene
    from vmdnn_cli.scene_config import SceneConfig

    assert (SceneConfig().object_spinning_friction, SceneConfig().finger_spinning_friction) == (0.002, 0.0)
    env = VMDNNScene(SceneConfig(object_spinning_friction=0.03, finger_spinning_friction=0.01))
    env.reset(options={"spec": _spec()})
    info = lambda body, link: p.getDynamicsInfo(body, link, physicsClientId=env.client)
    assert [info(b, -1)[7] for b in env.objects] == [0.03, 0.03]
    assert env.hand_links and all(info(env.robot, link)[7] == 0.01 for link in env.hand_links)
    env.close()
