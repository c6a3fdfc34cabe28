"""What one trial is: the gesture, the subject performing it, and the two objects on the table.

A `TrialSpec` is plain data (JSON round-trips through `to_dict` / `from_dict`); it is written as
MCAP metadata with every trial and drives `VMDNNScene.reset(options={"spec": spec})`.
Positions are world-frame metres (x forward from the robot, y to the robot's left, z up);
yaw is in degrees about z.

    >>> s = TrialSpec(split="tr", index=0, seed=0, gesture="left", subject="s1",
    ...               objects=(ObjectSpec("tall", 0.25, 0.08, 0.0), ObjectSpec("long", 0.25, -0.08, 45.0)))
    >>> s.target, s.target_object.kind
    (0, 'tall')
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

GESTURES = ("left", "right", "tall", "long")
OBJECT_KINDS = ("tall", "long")
SPLITS = ("tr", "obj", "sub", "objxsub", "pretrain", "cued", "virtual", "wide", "layouts")  # the last four: not in the paper


@dataclass(frozen=True)
class ObjectSpec:
    kind: str  # "tall" (2.8 x 5 x 10 cm) or "long" (2.8 x 10 x 5 cm)
    x: float  # world metres
    y: float  # world metres, + is the robot's left
    yaw: float  # world yaw, degrees about z (0: the 2.8 cm thickness along world y)
    orientation: float = 0.0  # the paper's orientation class (§IV-C), relative to the reach bearing

    def __post_init__(self):
        if self.kind not in OBJECT_KINDS:
            raise ValueError(f"unknown object kind {self.kind!r}; expected one of {OBJECT_KINDS}")


@dataclass(frozen=True)
class TrialSpec:
    split: str  # tr | obj | sub | objxsub | pretrain | cued | virtual | wide | layouts
    index: int  # position within its split
    seed: int  # the generator seed the split was made with
    gesture: str | None  # left | right | tall | long; None for gesture-free pretrain trials
    subject: str | None  # subject id from gestures.SUBJECTS; None without gesture
    objects: tuple[ObjectSpec, ...]  # two objects (one for single-object pretrain trials)
    location: int = -1  # pair-location index 0..4 of the TR grid, -1 for random placements
    notes: dict = field(default_factory=dict)  # free-form extras (e.g. explicit target for pretrain)

    def __post_init__(self):
        if self.gesture is not None and self.gesture not in GESTURES:
            raise ValueError(f"unknown gesture {self.gesture!r}; expected one of {GESTURES}")
        object.__setattr__(self, "objects", tuple(self.objects))

    @property
    def target(self) -> int:
        """Index into `objects` of the object the gesture means (paper §IV-C target rule)."""
        if "target" in self.notes:
            return int(self.notes["target"])
        if not self.objects:  # a gesture-only clip (pretrain split): nothing to grasp
            return -1
        if len(self.objects) == 1:
            return 0
        a, b = self.objects
        if self.gesture == "left":  # larger y is further to the robot's left
            return 0 if a.y > b.y else 1
        if self.gesture == "right":
            return 0 if a.y < b.y else 1
        if self.gesture in OBJECT_KINDS:
            return 0 if a.kind == self.gesture else 1
        raise ValueError("a two-object trial without a gesture needs notes['target']")

    @property
    def target_object(self) -> ObjectSpec:
        return self.objects[self.target]

    @property
    def kind(self) -> str:
        """What the trial is: "trial" (gesture + two objects), "grasp" (pretrain, one object, no
        gesture), "gesture" (pretrain, a gesture clip watched from home, no objects) or "cued" (one
        object and a gesture that means it: the rehearsal grasps of the cued split)."""
        if not self.objects:
            return "gesture"
        if self.gesture is None:
            return "grasp"
        return "cued" if len(self.objects) == 1 else "trial"

    @property
    def name(self) -> str:
        return f"{self.kind}_{self.index:04d}"

    def to_dict(self) -> dict:
        d = asdict(self)
        d["objects"] = [asdict(o) for o in self.objects]
        d["target"] = self.target
        return d

    @classmethod
    def from_dict(cls, d: dict) -> TrialSpec:
        d = dict(d)
        d.pop("target", None)
        d["objects"] = tuple(ObjectSpec(**o) for o in d["objects"])
        return cls(**d)
