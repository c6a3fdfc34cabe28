"""Who performs the gestures: the parameter sets of the seven training subjects and the novel one.

The paper (§IV-C) recorded several gesture takes from 7 human subjects for training and tested on
a novel subject. No recordings exist here, so a subject is a set of rendering parameters (body,
clothing, pace, amplitude, handedness, timing) read by `vmdnn_cli.gestures`. The novel subject
`n1` lies outside the training subjects' ranges on several axes (shorter, broader, darker shirt,
slower, larger movements, later start, more jitter) while doing the same four gestures.

A virtual subject (`virtual_subject(k)`, named "v<k>"; not in the paper) draws every parameter
uniformly inside the training subjects' range of it (the hand among theirs): new combinations of
what the seven show, never beyond it, so `n1` stays outside on the same axes. A wide virtual subject
(`virtual_subject(k, wide=True)`, "w<k>"; not in the paper) draws every parameter in that range
widened to WIDE_SPREAD times its width about its middle (kept valid): people beyond the seven on
every axis at once, as domain randomisation. Both are screen donors for training (the virtual and
wide splits, docs/training.md), never test subjects.

    >>> from vmdnn_cli.subjects import SUBJECTS, TRAINING_SUBJECTS, get_subject
    >>> get_subject("n1").height < min(SUBJECTS[s].height for s in TRAINING_SUBJECTS)
    True
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from vmdnn_cli.errors import VMDNNError

CLIP_FRAMES = 40  # frames of one gesture clip (§IV-C)
GESTURE_STEPS = 50  # model steps of the gesture phase (DESIGN.md, "A trial": steps 1-50)
HANDS = ("outer", "right", "left")
INTENSITIES = ("clothing", "skin", "hair", "background")  # Subject fields that are 0..255 grey levels


@dataclass(frozen=True)
class Subject:
    """One person's way of gesturing. Sizes are relative to a nominal body; intensities are 0..255."""

    name: str  # id used in specs and MCAP metadata ("s1", "n1", ...)
    height: float = 1.0  # overall figure scale (1.0: hips to head top is 0.77 of the frame height)
    shoulder: float = 1.0  # shoulder width relative to nominal
    arm: float = 1.0  # arm length relative to nominal
    head: float = 1.0  # head size relative to nominal
    clothing: int = 70  # shirt and sleeve intensity
    skin: int = 180  # face and hands intensity
    hair: int = 45  # hair intensity
    background: int = 215  # wall behind the subject
    sleeve: float = 1.0  # fraction of the arm the sleeve covers (0.45: short sleeves, 1.0: long)
    warp: float = 1.0  # time-warp exponent on clip time: > 1 starts slowly and peaks later
    peak: float = 0.34  # fraction of (warped) clip time at which the pose is reached
    hold: float = 0.30  # fraction of (warped) clip time the pose is held
    end: float = 0.15  # fraction of the pose still held at the last frame (return toward rest)
    amplitude: float = 1.0  # scales the joint-angle excursion from rest
    hand: str = "outer"  # pointing hand: "outer" (the one on the pointed side), "right" or "left"
    offset: int = 3  # steps of the 50-step gesture window before the clip starts
    x_offset: float = 0.0  # horizontal position of the figure, pixels of the 160-px-wide frame
    noise: float = 1.5  # std of the (smooth) per-frame joint-angle jitter, degrees

    def __post_init__(self):
        if self.hand not in HANDS:
            raise VMDNNError(f"subject {self.name!r}: unknown hand {self.hand!r}; expected one of {HANDS}")
        if not 0 <= self.offset <= GESTURE_STEPS - CLIP_FRAMES:
            raise VMDNNError(
                f"subject {self.name!r}: offset {self.offset} outside 0..{GESTURE_STEPS - CLIP_FRAMES}"
            )
        for key in INTENSITIES:
            if not 0 <= getattr(self, key) <= 255:
                raise VMDNNError(f"subject {self.name!r}: {key} {getattr(self, key)} outside 0..255")
        if not (0 < self.peak and self.peak + self.hold < 1 and 0 <= self.end <= 1):
            raise VMDNNError(f"subject {self.name!r}: need 0 < peak, peak + hold < 1, 0 <= end <= 1")


# One row per subject; columns are the Subject fields in order (bg = background, amp = amplitude,
# x = x_offset). n1 is novel: shorter, broader, smaller head, darker shirt, slower (warp, peak, hold),
# larger movements, later start, more jitter.
_TABLE = """
name height shoulder arm  head clothing skin hair bg  sleeve warp peak hold end  amp  hand  offset x  noise
s1   1.00   1.00     1.00 1.00 70       180  45   215 1.00   1.00 0.34 0.30 0.15 1.00 outer 3      0  1.5
s2   0.95   0.92     0.97 1.05 120      165  30   205 0.50   0.90 0.30 0.34 0.10 0.95 right 5      -4 2.0
s3   1.03   1.08     1.03 0.95 55       190  60   222 1.00   1.10 0.38 0.26 0.20 1.04 outer 1      1  1.2
s4   0.97   0.96     1.00 1.00 95       155  25   210 0.45   0.95 0.28 0.32 0.05 0.90 left  6      2  2.4
s5   1.01   1.04     0.98 1.02 135      175  40   225 1.00   1.05 0.36 0.28 0.25 0.98 outer 2      -2 1.0
s6   0.93   0.94     1.05 0.98 80       185  70   200 0.60   1.15 0.40 0.24 0.12 1.06 right 7      4  1.8
s7   0.99   1.00     0.95 1.04 65       160  35   218 0.50   0.85 0.32 0.36 0.18 0.88 outer 0      -4 2.2
n1   0.88   1.12     1.00 0.92 28       170  20   212 0.55   1.35 0.46 0.20 0.30 1.16 right 9      1  3.0
"""


def _parse(table: str) -> dict[str, Subject]:
    fields = dataclasses.fields(Subject)
    cast = {"str": str, "int": int, "float": float}
    rows = [line.split() for line in table.strip().splitlines()[1:]]
    return {r[0]: Subject(**{f.name: cast[f.type](v) for f, v in zip(fields, r, strict=True)}) for r in rows}


SUBJECTS: dict[str, Subject] = _parse(_TABLE)
TRAINING_SUBJECTS = ("s1", "s2", "s3", "s4", "s5", "s6", "s7")
NOVEL_SUBJECTS = ("n1",)


VIRTUAL_PREFIX = "v"  # virtual subjects are "v0", "v1", ...
WIDE_PREFIX = "w"  # wide virtual subjects are "w0", "w1", ...
WIDE_SPREAD = 2.0  # a wide virtual subject's ranges: the training range's width times this, same middle
_APPEARANCE = ("name", "hand")  # the fields not drawn from a numeric range


def training_ranges() -> dict[str, tuple[float, float]]:
    """(min, max) over the training subjects of every numeric Subject field."""
    people = [SUBJECTS[s] for s in TRAINING_SUBJECTS]
    return {
        f.name: (min(getattr(p, f.name) for p in people), max(getattr(p, f.name) for p in people))
        for f in dataclasses.fields(Subject)
        if f.name not in _APPEARANCE
    }


def wide_ranges(spread: float = WIDE_SPREAD) -> dict[str, tuple[float, float]]:
    """training_ranges() widened to `spread` times their width about the same middle, clipped to
    what a Subject accepts (intensities 0..255, offset 0..10 steps, sizes and times above 0)."""
    out = {}
    for name, (lo, hi) in training_ranges().items():
        mid, half = (lo + hi) / 2, (hi - lo) * spread / 2
        lo, hi = mid - half, mid + half
        if name in INTENSITIES:
            lo, hi = max(lo, 0.0), min(hi, 255.0)
        elif name == "offset":
            lo, hi = max(lo, 0.0), min(hi, float(GESTURE_STEPS - CLIP_FRAMES))
        elif name in ("end", "sleeve"):
            lo, hi = max(lo, 0.0), min(hi, 1.0)
        elif name not in ("x_offset",):
            lo = max(lo, 0.01)
        out[name] = (lo, hi)
    return out


def virtual_subject(k: int, wide: bool = False) -> Subject:
    """Virtual subject k ("v<k>"): every numeric parameter drawn uniformly in the training subjects'
    range (integers rounded), the hand among the training subjects' hands; the same k, the same person.
    `wide`: wide virtual subject k ("w<k>"), drawn in `wide_ranges()` instead, from its own stream."""
    if not isinstance(k, (int, np.integer)) or k < 0:
        raise VMDNNError(f"virtual subject index {k!r} must be a non-negative integer")
    rng = np.random.default_rng([int(k), 0x5B1EC7] + ([0x171DE] if wide else []))
    values, ranges = {}, (wide_ranges() if wide else training_ranges())
    for f in dataclasses.fields(Subject):
        if f.name in _APPEARANCE:
            continue
        v = float(rng.uniform(*ranges[f.name]))
        values[f.name] = round(v) if f.type == "int" else round(v, 4)
    values["hold"] = min(values["hold"], 0.97 - values["peak"])
    hands = sorted({SUBJECTS[s].hand for s in TRAINING_SUBJECTS})
    prefix = WIDE_PREFIX if wide else VIRTUAL_PREFIX
    return Subject(name=f"{prefix}{int(k)}", hand=hands[int(rng.integers(len(hands)))], **values)


def get_subject(subject: str | Subject) -> Subject:
    """The `Subject` named `subject` (or `subject` itself): a table row, a virtual subject "v<k>" or
    a wide one "w<k>"; VMDNNError for an unknown name."""
    if isinstance(subject, Subject):
        return subject
    if subject in SUBJECTS:
        return SUBJECTS[subject]
    for prefix in (VIRTUAL_PREFIX, WIDE_PREFIX):
        digits = subject[len(prefix) :] if isinstance(subject, str) and subject.startswith(prefix) else ""
        if digits.isdigit() and digits == str(int(digits)):
            return virtual_subject(int(digits), wide=prefix == WIDE_PREFIX)
    raise VMDNNError(
        f"unknown subject {subject!r}; expected one of {', '.join(SUBJECTS)}, v<k> (virtual) or w<k> (wide virtual)"
    )
