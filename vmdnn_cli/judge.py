"""Success and confusion of a trial, judged from the physics state (DESIGN.md, Table 1 / Table 2).

A trial succeeds when, at its end, the target object is at least `LIFT_SUCCESS` above its resting
height and touches the hand, and the other object is not lifted. A failure is a confusion when
the hand went for the non-target object: it grasped or lifted it, or it was the object nearest
the hand when the grasp closed. Never computed from the network's outputs. A target that ended
neither lifted nor in the hand is told apart by what became of it: knocked over (tilted past
`TOPPLED`), pushed away (moved more than `PUSHED` across the table) or left where it stood.

    verdict = judge(env)      # env: a VMDNNScene at the end of a trial
    verdict.success, verdict.confusion, verdict.reason
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

LIFT_SUCCESS = 0.03  # metres above rest for the target (DESIGN.md)
LIFT_OTHER = 0.015  # the other object counts as lifted above this (m)
TOPPLED = 45.0  # a target tilted past this (degrees from upright) was knocked over
PUSHED = 0.02  # a target moved this far across the table (m) was pushed away


@dataclass(frozen=True)
class Verdict:
    success: bool
    confusion: bool
    reason: str  # "ok" or what went wrong
    target_lift: float  # metres
    other_lift: float
    target_touch: bool
    other_touch: bool
    nearest_at_grasp: int | None  # object index nearest the hand when the grasp closed
    target_tilt: float = 0.0  # degrees from upright at the end (0 in journals written before it)
    target_shift: float = 0.0  # metres moved across the table since reset

    def to_dict(self) -> dict:
        return asdict(self)


def judge(env) -> Verdict:
    spec = env.spec_
    ti = spec.target
    lifts = [float(env.object_position(i)[2] - env.rest_heights[i]) for i in range(len(env.objects))]
    touches = [env.touches_hand(i) for i in range(len(env.objects))]
    target_lift, target_touch = lifts[ti], touches[ti]
    tilt, shift = env.object_tilt(ti), env.object_shift(ti)
    if len(env.objects) > 1:
        oi = 1 - ti
        other_lift, other_touch = lifts[oi], touches[oi]
    else:
        oi, other_lift, other_touch = None, 0.0, False
    nearest = env.grasp_nearest
    other_lifted = other_lift > LIFT_OTHER
    success = target_lift >= LIFT_SUCCESS and target_touch and not other_lifted
    went_other = oi is not None and (other_lifted or other_touch or nearest == oi)
    confusion = (not success) and went_other
    if success:
        reason = "ok"
    elif other_lifted:
        reason = "lifted the other object"
    elif oi is not None and other_touch and not target_touch:
        reason = "grasped the other object"
    elif nearest is None:
        reason = "hand never closed"
    elif oi is not None and nearest == oi:
        reason = "closed the hand at the other object"
    elif not target_touch:  # what became of the target the hand did not hold
        if target_lift >= LIFT_SUCCESS:
            reason = "target lifted but dropped"
        elif tilt > TOPPLED:
            reason = "knocked the target over"
        elif shift > PUSHED:
            reason = "pushed the target away"
        else:
            reason = "target not in the hand"
    else:
        reason = f"target lifted only {100 * target_lift:.1f} cm"
    return Verdict(success, confusion, reason, target_lift, other_lift, target_touch, other_touch, nearest, tilt, shift)
