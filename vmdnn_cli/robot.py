"""The iCub upper body that PyBullet can load, derived at run time from the `icub-models` package.

The official URDF (robotology/icub-models, `iCubGazeboV2_5`) has 213 links, `package://` mesh
paths and ~110k-triangle visuals; PyBullet cannot use it as shipped and TinyRenderer would need
~11 ms a frame. `derive_urdf()` keeps the kinematic chain we need (root → torso → chest → neck →
head, chest → right arm → r_hand), freezes the joints nobody controls (torso, neck roll), drops
legs, the left arm and the sensor/skin frames, decimates every mesh by vertex clustering into a
small OBJ (also used for collision), gives the links the eye never sees (trunk, neck, the head shell
the camera sits in) an empty visual so that TinyRenderer skips their triangles, and adds a hand
with fingers to `r_hand`: a thumb that opposes an index and a middle finger plus a ring/little
pair, 9 revolute joints driven by one grasp synergy (see `HAND_JOINTS`, `grasp_synergy`).
The result is cached under `$VMDNN_CACHE` (default `~/.cache/vmdnn`), keyed by a content hash.

    >>> path = derive_urdf()          # doctest: +SKIP
    >>> p.loadURDF(str(path), useFixedBase=True)  # doctest: +SKIP
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from vmdnn_cli.channels import JOINTS
from vmdnn_cli.errors import VMDNNError

MODEL = "iCubGazeboV2_5"
DERIVE_VERSION = "10"  # bump when the derivation below changes (invalidates caches)
KEEP_LINKS = (
    "root_link", "torso_1", "torso_2", "chest", "neck_1", "neck_2", "head",
    "r_shoulder_1", "r_shoulder_2", "r_shoulder_3", "r_upper_arm", "r_elbow_1",
    "r_forearm", "r_wrist_1", "r_hand",
)  # fmt: skip
# Links the left eye never sees, over the neck's whole range at the widest field of view (the trunk
# is fixed, the head carries the camera; tests/test_eye_view.py renders them alone to check). PyBullet
# draws a link without a <visual> from its collision mesh, so they get an empty one instead: the
# images are unchanged and TinyRenderer skips ~1,500 triangles a frame (bench/bench_render.py).
UNSEEN_VISUALS = ("root_link", "torso_1", "torso_2", "chest", "neck_1", "neck_2", "head")
REPLACED = ("r_hand",)  # the shipped rigid mitten: replaced by the palm and fingers below
# The posture of the joints nobody controls (degrees), folded into their fixed origins.
FIXED_POSTURE: dict[str, float] = {}  # e.g. {"torso_pitch": 10.0}; the default is upright
VOXEL = 0.008  # metres: vertex-clustering cell for decimation (arm and hand)
COARSE_VOXEL = {"root_link": 0.04, "torso_1": 0.04, "torso_2": 0.04, "chest": 0.03, "head": 0.03,
                "neck_1": 0.03, "neck_2": 0.03, "r_upper_arm": 0.014, "r_shoulder_2": 0.012}  # fmt: skip

# Hand joints added to r_hand (iCub's 9 hand motors, one synergy): name -> closed angle (rad), for
# the first hand (SPREAD 0); `closed_angles()` gives them for the hand as built.
HAND_JOINTS = {
    "r_hand_finger": 0.0,  # adduction (kept open)
    "r_thumb_oppose": 0.0,  # thumb already opposes in this hand
    "r_thumb_proximal": 0.6,  # proximal joints swing the finger towards the thumb ...
    "r_thumb_distal": -0.6,  # ... and the distal joint turns back: the pads stay parallel (a pinch)
    "r_index_proximal": 0.6,
    "r_index_distal": -0.6,
    "r_middle_proximal": 0.6,
    "r_middle_distal": -0.6,
    "r_pinky": 0.35,
}


def closed_angles() -> dict[str, float]:
    """Closed angles for the hand as built: a wider hand (SPREAD > 0) swings its proximal joints
    further, so that each pad travels SPREAD more (and the pinky as far past the others' pads)."""
    return dict(_closed_for(SPREAD))


@functools.lru_cache(maxsize=4)
def _closed_for(spread: float) -> tuple[tuple[str, float], ...]:
    """closed_angles() for one spread, computed once (grasp_synergy runs every scene step)."""
    if spread == 0.0:
        return tuple(HAND_JOINTS.items())
    # the same squeeze past a centred 2.8 cm box as the first hand: travel = slack + overshoot
    first = math.sin(HAND_JOINTS["r_index_proximal"]) * PROX_L
    extra = math.asin(min(1.0, (first + spread) / PROX_L)) - HAND_JOINTS["r_index_proximal"]
    out = []
    for name, closed in HAND_JOINTS.items():
        if name.endswith("proximal") or name == "r_pinky":
            closed += extra
        elif name.endswith("distal"):
            closed -= extra
        out.append((name, closed))
    return tuple(out)


def grasp_synergy(level: float) -> dict[str, float]:
    """Hand joint angles (rad) for a grasp level 1 (open) .. 10 (closed)."""
    s = float(min(max((level - 1.0) / 9.0, 0.0), 1.0))
    return {name: s * closed for name, closed in _closed_for(SPREAD)}


def cache_dir() -> Path:
    return Path(os.environ.get("VMDNN_CACHE", Path.home() / ".cache" / "vmdnn"))


def source_urdf() -> Path:
    try:
        import icub_models
    except ImportError as e:  # pragma: no cover - dependency of the package
        raise VMDNNError("the icub-models package is not installed (pip install icub-models)") from e
    path = Path(icub_models.get_model_file(MODEL))
    if not path.exists():
        raise VMDNNError(f"icub-models has no {MODEL} URDF at {path}")
    return path


def _read_stl(path: Path) -> np.ndarray:
    """Triangles (n, 3, 3) of a binary STL file."""
    data = path.read_bytes()
    n = int.from_bytes(data[80:84], "little")
    rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    if len(data) < 84 + n * 50:
        raise VMDNNError(f"{path}: truncated STL mesh")
    return np.frombuffer(data, dtype=rec, count=n, offset=84)["v"].astype(np.float64)


def decimate(tris: np.ndarray, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering: snap vertices to a voxel grid, merge, drop degenerate faces."""
    verts = tris.reshape(-1, 3)
    keys = np.floor(verts / voxel).astype(np.int64)
    uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(uniq), 3))
    np.add.at(sums, inverse, verts)
    centres = sums / np.bincount(inverse, minlength=len(uniq))[:, None]
    faces = inverse.reshape(-1, 3)
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])]
    _, first = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
    faces = faces[np.sort(first)]
    return centres, faces


def _write_obj(path: Path, verts: np.ndarray, faces: np.ndarray) -> None:
    lines = [f"v {x:.5f} {y:.5f} {z:.5f}" for x, y, z in verts]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    tmp = path.with_suffix(f".{os.getpid()}.tmp")  # atomic: another process may be deriving too
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, path)


def _box_link(name: str, size, xyz, rgba="0.85 0.8 0.75 1", mass=0.01) -> ET.Element:
    link = ET.Element("link", name=name)
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz=" ".join(map(str, xyz)), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=str(mass))
    ET.SubElement(inertial, "inertia", ixx="1e-6", ixy="0", ixz="0", iyy="1e-6", iyz="0", izz="1e-6")
    for tag in ("visual", "collision"):
        el = ET.SubElement(link, tag)
        ET.SubElement(el, "origin", xyz=" ".join(map(str, xyz)), rpy="0 0 0")
        geom = ET.SubElement(el, "geometry")
        ET.SubElement(geom, "box", size=" ".join(map(str, size)))
        if tag == "visual":
            mat = ET.SubElement(el, "material", name=f"{name}_mat")
            ET.SubElement(mat, "color", rgba=rgba)
    return link


def _joint(name, parent, child, xyz, rpy, axis, lower, upper) -> ET.Element:
    j = ET.Element("joint", name=name, type="revolute")
    ET.SubElement(j, "parent", link=parent)
    ET.SubElement(j, "child", link=child)
    ET.SubElement(j, "origin", xyz=" ".join(f"{v:.5f}" for v in xyz), rpy=" ".join(f"{v:.5f}" for v in rpy))
    ET.SubElement(j, "axis", xyz=" ".join(map(str, axis)))
    ET.SubElement(j, "limit", lower=str(lower), upper=str(upper), effort="5", velocity="10")
    ET.SubElement(j, "dynamics", damping="0.05", friction="0.0")
    return j


# The added hand lives in a "palm" frame fixed to r_hand (at iCub's r_hand_dh_frame): +x along the
# fingers, +z out of the palm (the closing direction), +y across the fingers. Three fingers
# (index, middle, ring+little) root at the palm's distal edge; the thumb roots on a thenar post
# GAP above the palm and closes towards it, so the thumb pad opposes the finger pads.
PALM_IN_HAND = ((-0.0577, -0.0056, 0.0137), (-math.pi / 2, -0.2618, math.pi))  # r_hand_dh_frame
FINGER_W = 0.012  # finger width / thickness (m)
PROX_L, DIST_L = 0.035, 0.03  # finger segment lengths (m)
FINGER_ROOT = 0.02  # x of the finger roots on the palm (m)
GAP = 0.064  # distance between finger and thumb axes when open, before SPREAD (m)
# The hand opens SPREAD wider on each side than GAP: the fingers (with the palm) sit SPREAD below
# the palm frame's plane and the thumb SPREAD above GAP, so the grasp point between the pads
# (GRASP_POINT) does not move. 0 is the first hand, whose pads cleared a 2.8 cm box by 1.2 cm a side:
# the network's closed-loop misses at the right object were the descending fingers landing on the
# box at 2-3 cm off (docs/evaluation.md, item 17). 1 cm more a side (pads 7.2 cm apart open)
# forgives 4 deg of arm error in 85 % of the tutor's trials instead of 62.5 %
# (`python bench/grasp_slack.py`); 1.3 and 1.8 cm toppled tall boxes while closing.
SPREAD = 0.010
FINGER_Y = {"index": 0.015, "middle": 0.0, "pinky": -0.015}


def _fixed(robot: ET.Element, name: str, parent: str, child: str, xyz, rpy=(0, 0, 0)) -> None:
    j = ET.SubElement(robot, "joint", name=name, type="fixed")
    ET.SubElement(j, "parent", link=parent)
    ET.SubElement(j, "child", link=child)
    ET.SubElement(j, "origin", xyz=" ".join(map(str, xyz)), rpy=" ".join(map(str, rpy)))


def _add_hand(robot: ET.Element) -> None:
    """Palm, three fingers and an opposing thumb under r_hand (9 joints, see HAND_JOINTS)."""
    xyz, rpy = PALM_IN_HAND
    w, d = FINGER_W, SPREAD
    robot.append(_box_link("r_palm", (0.065, 0.05, 0.016), (-0.01, 0, -0.008 - d), rgba="0.8 0.8 0.8 1", mass=0.05))
    _fixed(robot, "r_palm_fixed", "r_hand", "r_palm", xyz, rpy)
    for name, y0 in FINGER_Y.items():
        prox = "r_pinky" if name == "pinky" else f"r_{name}_proximal"
        robot.append(_box_link(f"r_{name}_1", (PROX_L, w, w), (PROX_L / 2, 0, 0)))
        robot.append(_joint(prox, "r_palm", f"r_{name}_1", (FINGER_ROOT, y0, -d), (0, 0, 0), (0, -1, 0), -0.2, 1.6))
        robot.append(_box_link(f"r_{name}_2", (DIST_L, w, w), (DIST_L / 2, 0, 0)))
        if name == "pinky":  # iCub drives ring and little finger with one motor: distal is rigid
            _fixed(robot, "r_pinky_distal_fixed", f"r_{name}_1", f"r_{name}_2", (PROX_L, 0, 0))
        else:
            robot.append(
                _joint(f"r_{name}_distal", f"r_{name}_1", f"r_{name}_2", (PROX_L, 0, 0), (0, 0, 0),
                       (0, -1, 0), -1.6, 1.6)
            )  # fmt: skip
    # thenar post: abduction (r_hand_finger) and opposition joints, then the thumb phalanges.
    robot.append(_box_link("r_thumb_0", (0.03, 0.02, GAP + 2 * d - 0.012), (0.0, 0, GAP / 2), mass=0.01))
    robot.append(_joint("r_hand_finger", "r_palm", "r_thumb_0", (-0.005, 0.0, 0.0), (0, 0, 0), (1, 0, 0), -0.3, 0.3))
    robot.append(_box_link("r_thumb_a", (0.004, 0.004, 0.004), (0, 0, 0), mass=0.001))
    robot.append(_joint("r_thumb_oppose", "r_thumb_0", "r_thumb_a", (FINGER_ROOT, 0, GAP + d), (0, 0, 0), (0, 0, 1), -0.5, 0.5))
    robot.append(_box_link("r_thumb_1", (PROX_L, w * 1.5, w), (PROX_L / 2, 0, 0)))
    robot.append(_joint("r_thumb_proximal", "r_thumb_a", "r_thumb_1", (0, 0, 0), (0, 0, 0), (0, 1, 0), -0.2, 1.6))
    robot.append(_box_link("r_thumb_2", (DIST_L, w * 1.5, w), (DIST_L / 2, 0, 0)))
    robot.append(
        _joint("r_thumb_distal", "r_thumb_1", "r_thumb_2", (PROX_L, 0, 0), (0, 0, 0), (0, 1, 0), -1.6, 1.6)
    )


def _rpy_matrix(r: float, p_: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p_), math.sin(p_), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])  # fmt: skip


def _bake_rotation(joint: ET.Element, angle: float) -> None:
    """Freeze a revolute joint at `angle` by folding the rotation into its origin."""
    origin = joint.find("origin")
    rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
    axis = np.array([float(v) for v in joint.find("axis").get("xyz").split()])
    axis /= np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = _rpy_matrix(*rpy) @ (np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K)
    pitch = math.asin(-np.clip(R[2, 0], -1, 1))
    roll, yaw = math.atan2(R[2, 1], R[2, 2]), math.atan2(R[1, 0], R[0, 0])
    origin.set("rpy", f"{roll:.9f} {pitch:.9f} {yaw:.9f}")


def _derive(src: Path, out_dir: Path, full_meshes: bool = False, draw_unseen: bool = False) -> str:
    root = ET.parse(src).getroot()
    mesh_root = src.parent.parent.parent / "meshes"
    robot = ET.Element("robot", name="icub_upper_body")
    for link in root.findall("link"):
        name = link.get("name")
        if name not in KEEP_LINKS:
            continue
        if name in REPLACED:
            for el in link.findall("visual") + link.findall("collision"):
                link.remove(el)
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                mesh = el.find("geometry/mesh")
                if mesh is None:
                    continue
                if tag == "visual" and name in UNSEEN_VISUALS and not draw_unseen:
                    link.remove(el)
                    continue
                rel = mesh.get("filename").replace("package://iCub/meshes/", "")
                if full_meshes:  # the shipped meshes as they are (the benchmark's baseline)
                    mesh.set("filename", str(mesh_root / rel))
                    continue
                scale = float(mesh.get("scale", "1 1 1").split()[0])
                obj = out_dir / (Path(rel).stem + ".obj")
                if not obj.exists():
                    tris = _read_stl(mesh_root / rel) * scale
                    verts, faces = decimate(tris, COARSE_VOXEL.get(name, VOXEL))
                    _write_obj(obj, verts, faces)
                mesh.set("filename", obj.name)
                mesh.attrib.pop("scale", None)
        if name in UNSEEN_VISUALS and not draw_unseen:
            empty = ET.SubElement(ET.SubElement(link, "visual"), "geometry")
            ET.SubElement(empty, "box", size="0 0 0")
        robot.append(link)
    for joint in root.findall("joint"):
        if joint.find("parent").get("link") in KEEP_LINKS and joint.find("child").get("link") in KEEP_LINKS:
            if joint.get("name") not in JOINTS:
                joint.set("type", "fixed")  # torso, neck roll: not controlled (paper §IV-A)
                angle = FIXED_POSTURE.get(joint.get("name"), 0.0)
                if angle:
                    _bake_rotation(joint, math.radians(angle))
            axis = joint.find("axis")
            if axis is not None:  # the shipped axes are not all unit length
                v = np.array([float(a) for a in axis.get("xyz").split()])
                axis.set("xyz", " ".join(f"{a:.9f}" for a in v / np.linalg.norm(v)))
            robot.append(joint)
    _add_hand(robot)
    ET.indent(robot)
    return ET.tostring(robot, encoding="unicode")


def derive_urdf(out_dir: Path | None = None, full_meshes: bool = False, draw_unseen: bool = False) -> Path:
    """Write (once) and return the path of the loadable upper-body URDF (`full_meshes`: keep the
    shipped ~110k-triangle meshes instead of the decimated ones; `draw_unseen`: keep the meshes of
    UNSEEN_VISUALS as visuals too; both for benchmarks and tests)."""
    src = source_urdf()
    key = hashlib.sha1((DERIVE_VERSION + str(src.stat().st_size) + str(VOXEL) + str(sorted(COARSE_VOXEL.items()))
                        + str(sorted(FIXED_POSTURE.items())) + (f"spread{SPREAD}" if SPREAD else "")).encode()).hexdigest()[:10]
    out_dir = Path(out_dir) if out_dir else cache_dir() / f"icub_{key}{'_full' if full_meshes else ''}{'_drawn' if draw_unseen else ''}"
    urdf = out_dir / "icub_upper_body.urdf"
    if urdf.exists():
        return urdf
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        tmp = urdf.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(_derive(src, out_dir, full_meshes, draw_unseen))
        os.replace(tmp, urdf)
    except OSError as e:
        raise VMDNNError(f"cannot write the derived iCub URDF under {out_dir}: {e.strerror}") from e
    return urdf


# Where a grasped object sits, in the palm frame: half-way along the fingers, between the pads.
GRASP_POINT = (FINGER_ROOT + PROX_L + DIST_L / 2, 0.0, GAP / 2)
