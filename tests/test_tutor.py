"""The scripted tutor succeeds, judged from physics, and the judge tells failures apart."""

import math

import numpy as np
import pytest

from vmdnn_cli.collect import run_tutor_trial
from vmdnn_cli.judge import judge
from vmdnn_cli.scene import HOME
from vmdnn_cli.splits import make_split
from vmdnn_cli.timeline import N_STEPS, PHASES
from vmdnn_cli.tutor import ATTEND_HOLD, TABLE_TURN, TILTS, tilt_order


@pytest.mark.parametrize("index", [0, 57, 123])
def test_tutor_grasps_and_lifts_the_target_on_tr(scene, tutor, index):
    spec = make_split("tr")[index]
    trial = run_tutor_trial(scene, tutor, spec)
    verdict = trial.info["judge"]
    assert trial.tutor_success, verdict
    assert verdict["target_lift"] >= 0.03 and verdict["target_touch"] and verdict["other_lift"] < 0.015
    assert trial.images.shape == (N_STEPS, 48, 64) and trial.commands.shape == (N_STEPS, 11)


def test_tutor_on_random_obj_placements(scene, tutor):
    for spec in make_split("obj", n=2):
        trial = run_tutor_trial(scene, tutor, spec)
        assert trial.tutor_success, trial.info["judge"]


def test_plan_follows_the_timeline(tutor):
    spec = make_split("tr")[3]
    plan = tutor.plan(spec)
    c = plan.commands
    g0, g1 = PHASES["gesture"]
    assert np.allclose(c[g0 - 1 : g1], HOME)  # arms home and head at the screen while the clip plays
    assert np.abs(c[PHASES["task_space"][1] - 1, 7:9] - HOME[7:9]).max() > 5  # head turned to the table
    t0, a0 = PHASES["task_space"][0], PHASES["attend"][0]
    table = c[t0 + TABLE_TURN - 2, 7:9]  # ... within TABLE_TURN steps, and dwells there into attend
    assert np.allclose(c[t0 + TABLE_TURN - 2 : a0 + ATTEND_HOLD - 1, 7:9], table)
    assert not np.allclose(c[a0 + ATTEND_HOLD - 1, 7:9], table)  # then turns to the target ...
    assert np.allclose(c[PHASES["attend"][1] - 1 : PHASES["observe"][1], 7:9], c[PHASES["attend"][1] - 1, 7:9])
    assert c[PHASES["observe"][1] - 1, 10] > c[PHASES["observe"][0] - 2, 10]  # foveation rises
    assert c[PHASES["reach"][1] - 1, 10] > c[PHASES["observe"][1] - 1, 10]  # ... and rises while reaching
    assert c[PHASES["reach"][1] - 1, 9] == 1.0 and c[PHASES["grasp"][1] - 1, 9] == 10.0  # hand closes in grasp
    assert np.abs(np.diff(c[:, :9], axis=0)).max() < 25  # smooth: no jumps between steps (degrees)


def test_judge_a_trial_where_the_robot_did_nothing(scene):
    spec = make_split("tr")[0]
    scene.reset(options={"spec": spec})
    for _ in range(N_STEPS):
        scene.step(HOME)
    v = judge(scene)
    assert not v.success and not v.confusion and v.reason == "hand never closed"


def test_judge_calls_grasping_the_other_object_a_confusion(scene, tutor):
    from dataclasses import replace

    spec = make_split("tr")[0]
    wrong = replace(spec, notes={"target": 1 - spec.target})  # the tutor goes for the other object
    plan = tutor.plan(wrong)
    scene.reset(options={"spec": spec})
    for command in plan.commands:
        scene.step(command)
    v = judge(scene)
    assert not v.success and v.confusion, v


def test_judge_tells_a_knocked_over_or_pushed_target_from_a_missed_one(scene):
    import pybullet as p

    spec = make_split("tr")[0]
    closed = HOME.copy()
    closed[9] = 10.0  # the hand closes where it is, far from both boxes

    def trial(move=None):
        scene.reset(options={"spec": spec})
        if move is not None:
            body = scene.objects[spec.target]
            pos, quat = p.getBasePositionAndOrientation(body, physicsClientId=scene.client)
            p.resetBasePositionAndOrientation(body, *move(np.array(pos), quat), physicsClientId=scene.client)
        for _ in range(10):
            scene.step(closed)
        assert scene.grasp_nearest == spec.target  # the hand closed nearer the target than the other box
        return judge(scene)

    def topple(pos, quat):  # laid on its side (half its thickness above the table), as a pushed box falls
        up = p.multiplyTransforms((0, 0, 0), quat, (0, 0, 0), p.getQuaternionFromEuler((math.pi / 2, 0, 0)))[1]
        return (pos[0], pos[1], scene.cfg.table_height + 0.014 + 0.002), up

    untouched, over, pushed = trial(), trial(topple), trial(lambda pos, quat: (pos + [0.0, 0.04, 0.0], quat))
    assert untouched.reason == "target not in the hand" and untouched.target_tilt < 5 and untouched.target_shift < 0.005
    assert over.reason == "knocked the target over" and over.target_tilt > 80 and not over.success
    assert pushed.reason == "pushed the target away" and 0.035 < pushed.target_shift < 0.045 and pushed.target_tilt < 5
    assert not any(v.confusion for v in (untouched, over, pushed))


def test_plan_without_a_grasp_tilt(tutor):
    spec = make_split("tr")[18]
    first = tutor.plan(spec).info["tilt"]
    other = tutor.plan(spec, skip_tilts=(first,))
    assert other.info["tilt"] != first and other.feasible
    with pytest.raises(ValueError, match="every grasp tilt"):
        tutor.plan(spec, skip_tilts=(0.0, 15.0, 30.0, 45.0))


def test_a_plan_the_judge_fails_is_replanned_with_another_tilt(scene, tutor):
    # TR 18: the target the tall box turned -30 deg; its first plan (tilt 15, before tutor.FIRST_TILT)
    # dropped the box on the machine that found it, tilts 0, 30 and 45 lifted it (docs/evaluation.md, item 48)
    spec = make_split("tr")[18]
    once = run_tutor_trial(scene, tutor, spec, retries=0)
    kept = run_tutor_trial(scene, tutor, spec, retries=3)
    assert kept.tutor_success, kept.info["judge"]
    skipped = kept.info["plan"].get("skipped_tilts", [])
    if once.tutor_success:  # nothing to retry: the first plan is kept
        assert skipped == [] and kept.info["plan"]["tilt"] == once.info["plan"]["tilt"]
    else:
        assert skipped[0] == once.info["plan"]["tilt"] and kept.info["plan"]["tilt"] not in skipped
        assert not np.allclose(kept.commands, once.commands)


def test_at_minus_30_deg_both_kinds_are_grasped_with_one_wrist(tutor):
    # tutor.FIRST_TILT: at -30 deg (before it) the first tilt reached was 15 for a tall box, 30 or 45 for a long one
    specs = make_split("tr")
    for kind in ("tall", "long"):
        spec = next(s for s in specs if s.target == 0 and s.target_object.kind == kind and s.target_object.orientation == -30)
        plan = tutor.plan(spec)
        assert plan.feasible and plan.info["tilt"] == 45.0, (kind, plan.info)
    level = next(s for s in specs if s.target_object.orientation == 0)
    assert tutor.plan(level).info["tilt"] == 0.0
    steep = (45.0, 0.0, 15.0, 30.0)
    assert tilt_order(-30.0, "long") == tilt_order(-30.0, "tall") == steep and tilt_order(15.0, "tall") == TILTS
    # the class alone: bands around -30 and 30 were measured worse (docs/evaluation.md, item 57)
    assert tilt_order(-28.7, "long") == tilt_order(30.0, "tall") == tilt_order(-15.0, "tall") == TILTS
