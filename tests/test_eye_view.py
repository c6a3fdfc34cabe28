"""The links given an empty visual (robot.UNSEEN_VISUALS) never show in the eye, so dropping them
changes no image: rendered alone over the neck's whole range at more than the widest field of view."""

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from vmdnn_cli import channels
from vmdnn_cli import scene as scene_module
from vmdnn_cli.bullet import p
from vmdnn_cli.robot import UNSEEN_VISUALS, derive_urdf
from vmdnn_cli.scene import HOME, VMDNNScene
from vmdnn_cli.splits import make_split

REACH = (-40.0, 30.0, 20.0, 60.0, 0.0, 0.0, 0.0)  # the right arm forward over the table


def _only_unseen_drawn(out: Path) -> Path:
    """The URDF with UNSEEN_VISUALS drawn from their meshes and every other link drawing nothing."""
    src = derive_urdf(draw_unseen=True)
    tree = ET.parse(src)
    for link in tree.getroot().findall("link"):
        for mesh in link.iter("mesh"):
            mesh.set("filename", str(src.parent / mesh.get("filename")))
        if link.get("name") not in UNSEEN_VISUALS:
            for v in link.findall("visual"):
                link.remove(v)
            ET.SubElement(ET.SubElement(link, "visual"), "geometry").append(ET.Element("box", size="0 0 0"))
    tree.write(out)
    return out


def _scene(monkeypatch, urdf: Path) -> VMDNNScene:
    monkeypatch.setattr(scene_module, "derive_urdf", lambda: urdf)
    env = VMDNNScene()
    env.reset(options={"spec": make_split("tr", 0, 1)[0]})
    return env


def _seen_links(env: VMDNNScene, necks, arm=(0.0,) * 7) -> set[str]:
    """Robot links with a pixel in the eye, the robot alone (table, screen, boxes removed), at 128 x 96
    with 4 degrees more than the widest field of view and half the near plane."""
    cid, c = env.client, env.cfg
    for body in (env.table, env.screen, *env.objects):
        p.removeBody(body, physicsClientId=cid)
    names = {i: n for n, i in env.link_index.items()} | {-1: "root_link"}
    for j, a in zip(env.arm_neck, arm):
        p.resetJointState(env.robot, j, math.radians(a), physicsClientId=cid)
    proj = p.computeProjectionMatrixFOV(c.fov_wide + 4, c.width / c.height, c.near / 2, c.far)
    seen = set()
    for pitch, yaw in necks:
        p.resetJointState(env.robot, env.arm_neck[7], math.radians(pitch), physicsClientId=cid)
        p.resetJointState(env.robot, env.arm_neck[8], math.radians(yaw), physicsClientId=cid)
        pos, R = env.eye_pose()
        view = p.computeViewMatrix(pos, pos + R[:, 2], R[:, 1])
        seg = p.getCameraImage(128, 96, view, proj, renderer=p.ER_TINY_RENDERER, shadow=0,
                               flags=p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX, physicsClientId=cid)[4]  # fmt: skip
        seg = np.asarray(seg).reshape(-1)
        seg = seg[seg >= 0]
        robot = seg[(seg & ((1 << 24) - 1)) == env.robot]
        seen |= {names[int(v >> 24) - 1] for v in np.unique(robot)}
    return seen


NECK_GRID = [(pitch, yaw) for pitch in np.linspace(channels.LOW[7], channels.HIGH[7], 13)
             for yaw in np.linspace(channels.LOW[8], channels.HIGH[8], 11)]  # fmt: skip


def test_the_unseen_links_never_show_over_the_necks_range(monkeypatch, tmp_path):
    env = _scene(monkeypatch, _only_unseen_drawn(tmp_path / "unseen_only.urdf"))
    try:
        assert _seen_links(env, NECK_GRID) == set()
    finally:
        env.close()


def test_the_view_check_sees_the_arm_where_it_is_in_view(monkeypatch):
    env = _scene(monkeypatch, derive_urdf(draw_unseen=True))
    try:
        seen = _seen_links(env, [(-40.0, -50.0), (-30.0, -20.0)], arm=REACH)
        assert {"r_forearm", "r_palm"} <= seen and not seen & set(UNSEEN_VISUALS)
    finally:
        env.close()


@pytest.mark.parametrize("neck", [(-20.0, 0.0), (-40.0, -50.0), (22.0, 50.0)])
def test_the_eye_image_is_the_same_with_the_unseen_links_drawn(monkeypatch, neck):
    images = []
    for urdf in (derive_urdf(), derive_urdf(draw_unseen=True)):
        env = _scene(monkeypatch, urdf)
        try:
            empty = [d for d in p.getVisualShapeData(env.robot, physicsClientId=env.client)
                     if d[2] == p.GEOM_BOX and not any(d[3])]  # fmt: skip
            assert len(empty) == (len(UNSEEN_VISUALS) if urdf == derive_urdf() else 0)
            action = HOME.copy()
            action[:7], action[7:9] = REACH, neck
            frames = []
            for _ in range(8):
                env.step(action)
                frames.append(env.render_frame())
            images.append(np.stack(frames))
        finally:
            env.close()
    assert images[0].std() > 5  # the table, boxes and arm, not a blank
    assert np.array_equal(images[0], images[1])
