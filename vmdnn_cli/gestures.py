"""Human gesture clips for the screen: an articulated figure drawn with OpenCV (DESIGN.md, "Human gestures").

No recorded videos exist, so each clip is rendered: a person from the hips up (head, neck, torso,
sleeved upper and lower arms, hands; thick limbs, high contrast) on a plain wall, grayscale
uint8. Four gestures of 40 frames each (§IV-C), all as seen by the robot that faces the person:
`left` / `right` point an arm towards the image's left / right edge (out and slightly down, at a
table object on that side; the whole body leans that way), `tall` holds one hand above the head
and one at the belly (a tall object's height), `long` holds both hands far apart at chest height
(a long object's length). A clip starts at rest (arms down), moves into the pose with a smooth
minimum-jerk profile, holds it and returns toward rest. Who gestures and how is a `Subject`
(`vmdnn_cli.subjects`); `seed` picks one take: smooth joint jitter plus small take-to-take changes
of amplitude (±4 %) and pace (±6 %).

The screen shows `screen_frames`: the rest pose until the subject's start offset, the 40 clip
frames, then the last frame until step 50 of the gesture window.

    python -c "from vmdnn_cli.gestures import *; print(render_clip('left', 's1').shape); \
write_gesture_sheet('/tmp/gesture_sheet.png')"
"""

from __future__ import annotations

import dataclasses
import zlib
from pathlib import Path

import cv2
import numpy as np

from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.subjects import (  # noqa: F401  (re-exported: the subject table belongs to this API)
    CLIP_FRAMES,
    GESTURE_STEPS,
    NOVEL_SUBJECTS,
    SUBJECTS,
    TRAINING_SUBJECTS,
    Subject,
    get_subject,
)

GESTURES = ("left", "right", "tall", "long")  # same order as vmdnn_cli.spec.GESTURES
FRAME_SIZE = (160, 120)  # (w, h) of the screen texture

# Geometry is laid out in a 160 x 120 reference frame and scaled to the requested size.
_REF_W, _REF_H = 160.0, 120.0
_BODY_PX = 92.0  # hips to head top at height 1.0, reference pixels
_HIP_Y = 126.0  # the hips sit just below the bottom edge
# Body units: hips at (0, 0), head top at y = 1, x towards the image's right, y up.
_SHOULDER_Y, _SHOULDER_HALF = 0.62, 0.18
_NECK_Y, _HEAD_H, _HEAD_W = 0.71, 0.27, 0.20
_ARM, _UPPER = 0.64, 0.47  # shoulder to hand centre; upper-arm share of it
_T_UPPER, _T_FORE, _R_HAND = 0.10, 0.085, 0.055  # limb thicknesses and hand radius
_LEAN = 3.5  # degrees the body leans towards the pointed side at full pose

# An arm's angles are (shoulder, elbow) in degrees in its own "outward" frame: 0 = hanging down,
# 90 = horizontal away from the body, 180 = straight up; negative = across the body. The elbow
# angle is added to the shoulder angle to give the forearm's direction. Hand positions in that
# frame are (x_out, y_down) in arm lengths from the shoulder.


def _ik(x_out: float, y_down: float) -> tuple[float, float]:
    """(shoulder, elbow) angles that put the hand at (x_out, y_down) arm lengths from the shoulder."""
    a, b = _UPPER, 1.0 - _UPPER
    d = min(float(np.hypot(x_out, y_down)), 0.985)
    phi = np.arctan2(x_out, y_down)
    beta = np.arccos(np.clip((d * d - a * a - b * b) / (2 * a * b), -1, 1))
    best = None
    for bb in (beta, -beta):  # pick the elbow that sits out and down, as people hold it
        th = phi - np.arctan2(b * np.sin(bb), a + b * np.cos(bb))
        score = np.sin(th) + np.cos(th)
        if best is None or score > best[0]:
            best = (score, th, bb)
    th = (np.degrees(best[1]) + 150.0) % 360.0 - 150.0  # raise arms outward, never over the head's back
    return th, float(np.degrees(best[2]))


def _fk(th: float, el: float) -> np.ndarray:
    """Hand position (x_out, y_down) of arm angles (degrees)."""
    t1, t2 = np.radians(th), np.radians(th + el)
    return _UPPER * np.array([np.sin(t1), np.cos(t1)]) + (1 - _UPPER) * np.array([np.sin(t2), np.cos(t2)])


# name -> (how the arm gets there, hand target). "joint": the arm swings out in joint space (pointing,
# spreading); "hand": the hand travels straight from rest to the target (raising it in front, reaching
# across), which keeps a raised or crossing arm from passing through a pointing pose. "hand" targets lie
# a little beyond reach so that subjects with amplitude < 1 still stretch the arm.
_POSES = {
    "point": ("joint", (0.90, 0.36)),  # out and ~22 degrees down at a table object, nearly straight
    "across": ("hand", (-1.10, 0.15)),  # the other hand reaches straight across the chest
    "tall_up": ("hand", (-0.02, -1.20)),  # hand above the head
    "tall_down": ("hand", (-0.30, 0.50)),  # hand in front of the belly
    "long": ("joint", (0.84, 0.14)),  # hands far apart at chest height
}
_REST_HAND = _fk(7.0, 4.0)  # arms hanging, slightly out
_REST = _ik(*_REST_HAND)  # the same pose as the IK branch picks it, so "hand" poses start exactly here


def _arm_angles(pose: str | None, amount: float) -> np.ndarray:
    """(shoulder, elbow) of an arm `amount` of the way (amplitude x progress) from rest into `pose`."""
    if pose is None:
        return np.array(_REST)
    mode, target = _POSES[pose]
    if mode == "joint":
        return np.array(_REST) + amount * (np.array(_ik(*target)) - np.array(_REST))
    return np.array(_ik(*(_REST_HAND + amount * (np.array(target) - _REST_HAND))))


def _check_gesture(gesture: str) -> str:
    if gesture not in GESTURES:
        raise VMDNNError(f"unknown gesture {gesture!r}; expected one of {', '.join(GESTURES)}")
    return gesture


def _check_size(size) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in size)
    except (TypeError, ValueError):
        raise VMDNNError(f"frame size {size!r} is not (width, height)") from None
    if w < 8 or h < 6:
        raise VMDNNError(f"frame size {size!r} is too small; need at least (8, 6)")
    return w, h


def _key_pose(gesture: str, subject: Subject) -> tuple[tuple[str | None, str | None], float]:
    """Pose names of the two arms (image-left, image-right; None = rest) and the lean (+ = right)."""
    if gesture in ("left", "right"):
        side = 0 if gesture == "left" else 1
        # The person faces the robot, so their right hand appears on the image's left.
        arm = {"outer": side, "right": 0, "left": 1}[subject.hand]
        poses = [None, None]
        poses[arm] = "point" if arm == side else "across"
        lean = _LEAN * (1.0 if arm == side else 2.5)  # reaching across twists the body further
        return (poses[0], poses[1]), (lean if side else -lean)
    if gesture == "tall":
        return (("tall_up", "tall_down") if subject.hand != "left" else ("tall_down", "tall_up")), 0.0
    return ("long", "long"), 0.0


def _min_jerk(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10 - 15 * x + 6 * x * x)


def _progress(subject: Subject, n: int = CLIP_FRAMES) -> np.ndarray:
    """(n,) how far into the pose each frame is: 0 at rest, 1 holding, `end` at the last frame."""
    tau = (np.arange(n) / (n - 1)) ** subject.warp
    release = subject.peak + subject.hold
    rise = _min_jerk(tau / subject.peak)
    fall = _min_jerk((tau - release) / (1.0 - release))
    return rise * (1.0 - (1.0 - subject.end) * fall)


def _take(gesture: str, subject: Subject, seed: int) -> tuple[Subject, np.ndarray]:
    """The subject as in this take (amplitude and pace varied) and its (40, 5) jitter in degrees."""
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise VMDNNError(f"seed {seed!r} must be a non-negative integer")
    rng = np.random.default_rng([int(seed), zlib.crc32(subject.name.encode()), GESTURES.index(gesture)])
    pace = rng.uniform(0.94, 1.06)
    peak = subject.peak * pace
    hold = min(subject.hold * pace, 0.97 - peak)
    amplitude = subject.amplitude * rng.uniform(0.96, 1.04)
    take = dataclasses.replace(subject, peak=peak, hold=hold, amplitude=amplitude)
    white = rng.normal(size=(CLIP_FRAMES + 2, 5))
    smooth = (white[:-2] + 2 * white[1:-1] + white[2:]) / np.sqrt(6.0)  # unit std, correlated over 3 frames
    window = np.minimum(1.0, np.arange(CLIP_FRAMES) / 3.0)[:, None]  # frame 0 is exactly the rest pose
    jitter = subject.noise * smooth * window
    jitter[:, 4] *= 0.3  # the body sways less than the arms
    return take, jitter


def clip_progress(gesture: str, subject: str | Subject, seed: int = 0) -> np.ndarray:
    """(40,) float in [0, 1]: how far each frame of this take is into the gesture's pose."""
    take, _ = _take(_check_gesture(gesture), get_subject(subject), seed)
    return _progress(take)


def _draw(subject: Subject, angles: np.ndarray, lean: float, w: int, h: int) -> np.ndarray:
    """One frame (h, w) uint8 of `subject` with arm `angles` (2, 2) degrees, leaning `lean` degrees."""
    sx, sy = w / _REF_W, h / _REF_H
    unit = _BODY_PX * subject.height  # reference pixels per body unit
    cx = _REF_W / 2 + subject.x_offset
    # Python floats, not numpy scalars: the same IEEE doubles (same pixels), 3x faster to round
    c, s = float(np.cos(np.radians(lean))), float(np.sin(np.radians(lean)))

    def pt(x: float, y: float) -> tuple[int, int]:  # body units -> fixed-point image pixels
        x, y = float(x), float(y)
        xr, yr = x * c + y * s, -x * s + y * c
        return round((cx + unit * xr) * sx * 16), round((_HIP_Y - unit * yr) * sy * 16)

    k = unit * float(np.sqrt(sx * sy))  # image pixels per body unit

    def thick(t: float) -> int:
        return max(1, round(t * k))

    ol = int(0.45 * min(subject.clothing, subject.skin))  # outline intensity
    o = max(1, round(0.012 * k))  # outline width, image pixels
    aa = cv2.LINE_AA
    img = np.full((h, w), subject.background, np.uint8)

    half = _SHOULDER_HALF * subject.shoulder
    torso = np.array([pt(-0.07, _NECK_Y - 0.03), pt(0.07, _NECK_Y - 0.03), pt(half, _SHOULDER_Y + 0.02),
                      pt(half + 0.01, _SHOULDER_Y - 0.06), pt(0.86 * half, -0.1), pt(-0.86 * half, -0.1),
                      pt(-half - 0.01, _SHOULDER_Y - 0.06), pt(-half, _SHOULDER_Y + 0.02)], np.int32)
    cv2.polylines(img, [torso], True, ol, 2 * o + 1, aa, shift=4)
    cv2.fillPoly(img, [torso], subject.clothing, aa, shift=4)

    head_w, head_h = _HEAD_W * subject.head, _HEAD_H * subject.head
    head_c = (0.0, _NECK_Y + 0.02 + head_h / 2)
    cv2.line(img, pt(0, _NECK_Y - 0.04), pt(0, head_c[1]), ol, thick(0.09) + 2 * o, aa, shift=4)
    cv2.line(img, pt(0, _NECK_Y - 0.04), pt(0, head_c[1]), subject.skin, thick(0.09), aa, shift=4)
    axes = (round(head_w / 2 * k * 16), round(head_h / 2 * k * 16))
    cv2.ellipse(img, pt(*head_c), (axes[0] + 16 * o, axes[1] + 16 * o), -lean, 0, 360, ol, -1, aa, shift=4)
    cv2.ellipse(img, pt(*head_c), axes, -lean, 0, 360, subject.skin, -1, aa, shift=4)
    hair_c = pt(head_c[0], head_c[1] + 0.02 * subject.head)
    hair_axes = (axes[0] + 8, int(axes[1] * 0.92))
    cv2.ellipse(img, hair_c, hair_axes, -lean, 180, 360, subject.hair, -1, aa, shift=4)

    arm_len = _ARM * subject.arm * (0.9 + 0.1 * subject.shoulder)
    sleeve_col = max(0, subject.clothing - 10)
    for side, (th, el) in zip((-1.0, 1.0), angles):
        sh = np.array([side * (half - 0.025), _SHOULDER_Y - 0.005])
        t1, t2 = np.radians(th), np.radians(th + el)
        elbow = sh + _UPPER * arm_len * np.array([side * np.sin(t1), -np.cos(t1)])
        hand = elbow + (1 - _UPPER) * arm_len * np.array([side * np.sin(t2), -np.cos(t2)])
        wrist = elbow + 0.82 * (hand - elbow)
        up_len = _UPPER * arm_len
        cuff = subject.sleeve * (up_len + np.linalg.norm(wrist - elbow))  # sleeve length along the arm
        if cuff < up_len:
            cuff_pt = sh + (elbow - sh) * cuff / up_len
        else:
            cuff_pt = elbow + (wrist - elbow) * (cuff - up_len) / np.linalg.norm(wrist - elbow)
        tu, tf = thick(_T_UPPER), thick(_T_FORE)
        cv2.line(img, pt(*sh), pt(*elbow), ol, tu + 2 * o, aa, shift=4)
        cv2.line(img, pt(*elbow), pt(*wrist), ol, tf + 2 * o, aa, shift=4)
        cv2.circle(img, pt(*hand), round((_R_HAND * k + o) * 16), ol, -1, aa, shift=4)
        cv2.line(img, pt(*elbow), pt(*wrist), subject.skin, tf, aa, shift=4)
        cv2.line(img, pt(*sh), pt(*elbow), subject.skin, tu, aa, shift=4)
        if cuff < up_len:
            cv2.line(img, pt(*sh), pt(*cuff_pt), sleeve_col, tu, aa, shift=4)
        else:
            cv2.line(img, pt(*sh), pt(*elbow), sleeve_col, tu, aa, shift=4)
            cv2.line(img, pt(*elbow), pt(*cuff_pt), sleeve_col, tf, aa, shift=4)
        cv2.circle(img, pt(*hand), round(_R_HAND * k * 16), subject.skin, -1, aa, shift=4)
    return img


def rest_frame(subject: str | Subject, size=FRAME_SIZE) -> np.ndarray:
    """(H, W) uint8: the subject standing at rest, arms down (what the screen shows before a clip)."""
    w, h = _check_size(size)
    return _draw(get_subject(subject), np.array([_REST, _REST]), 0.0, w, h)


def render_clip(gesture: str, subject: str | Subject, seed: int = 0, size=FRAME_SIZE) -> np.ndarray:
    """(40, H, W) uint8: one take of `gesture` by `subject`; the same arguments give the same pixels."""
    _check_gesture(gesture)
    subj = get_subject(subject)
    w, h = _check_size(size)
    take, jitter = _take(gesture, subj, seed)
    p = _progress(take)  # (40,)
    poses, lean = _key_pose(gesture, subj)
    frames = np.empty((CLIP_FRAMES, h, w), np.uint8)
    for t in range(CLIP_FRAMES):
        amount = take.amplitude * p[t]
        angles = np.array([_arm_angles(pose, amount) for pose in poses]) + jitter[t, :4].reshape(2, 2)
        frames[t] = _draw(subj, angles, amount * lean + jitter[t, 4], w, h)
    return frames


def screen_frames(gesture: str, subject: str | Subject, seed: int = 0, n_steps: int = GESTURE_STEPS,
                  size=FRAME_SIZE) -> np.ndarray:
    """(n_steps, H, W) uint8: the screen at steps 1..n_steps of the gesture window (index 0 = step 1).

    The rest pose for the subject's first `offset` steps, then the 40 clip frames, then the last frame
    held. It renders the clip each call: render once per trial and index the result.
    """
    if int(n_steps) < 1:
        raise VMDNNError(f"n_steps {n_steps!r} must be at least 1")
    clip = render_clip(gesture, subject, seed, size)
    k = np.arange(int(n_steps)) - get_subject(subject).offset
    return clip[np.clip(k, 0, CLIP_FRAMES - 1)]


def write_gesture_sheet(path, subjects=None, frames=(0, 10, 20, 30, 39), seed: int = 0,
                        scale: float = 0.5) -> Path:
    """A contact-sheet PNG: one row per subject (all by default), one block of `frames` per gesture."""
    subjects = TRAINING_SUBJECTS + NOVEL_SUBJECTS if subjects is None else subjects
    subs = [get_subject(s) for s in subjects]
    frames = [int(f) for f in frames]
    if not frames or min(frames) < 0 or max(frames) >= CLIP_FRAMES:
        raise VMDNNError(f"frames {frames} must be clip frame indices in 0..{CLIP_FRAMES - 1}")
    tw, th = max(8, round(FRAME_SIZE[0] * scale)), max(6, round(FRAME_SIZE[1] * scale))
    gap, block_gap, left, top = 2, 12, 70, 40
    block_w = len(frames) * (tw + gap)
    height, width = top + len(subs) * (th + gap) + 4, left + len(GESTURES) * (block_w + block_gap)
    sheet = np.full((height, width), 40, np.uint8)
    font, aa = cv2.FONT_HERSHEY_SIMPLEX, cv2.LINE_AA
    for g, gesture in enumerate(GESTURES):
        x0 = left + g * (block_w + block_gap)
        text_w = cv2.getTextSize(gesture, font, 0.6, 1)[0][0]
        cv2.putText(sheet, gesture, (x0 + (block_w - text_w) // 2, 18), font, 0.6, 255, 1, aa)
        for i, f in enumerate(frames):
            cv2.putText(sheet, f"f{f}", (x0 + i * (tw + gap) + 2, top - 6), font, 0.35, 200, 1, aa)
        for r, subj in enumerate(subs):
            clip = render_clip(gesture, subj, seed, (tw, th))
            y0 = top + r * (th + gap)
            for i, f in enumerate(frames):
                sheet[y0:y0 + th, x0 + i * (tw + gap):x0 + i * (tw + gap) + tw] = clip[f]
    for r, subj in enumerate(subs):
        y = top + r * (th + gap) + th // 2 + 5
        cv2.putText(sheet, subj.name, (6, y), font, 0.55, 255, 1, aa)
        if subj.name in NOVEL_SUBJECTS:
            cv2.putText(sheet, "novel", (6, y + 16), font, 0.4, 200, 1, aa)
    out = Path(path)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        ok = cv2.imwrite(str(out), sheet)
    except (OSError, cv2.error) as e:
        raise VMDNNError(f"cannot write gesture sheet {out}: {e}") from None
    if not ok:
        raise VMDNNError(f"cannot write gesture sheet {out} (not writable, or not a .png path)")
    return out
