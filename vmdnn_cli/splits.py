"""The trial configurations of every split (paper §IV-C; DESIGN.md "Splits"), from a seeded generator.

| split | configurations | gestures from |
|---|---|---|
| tr | 200: gestures balanced, 5 pair locations x left/right assignment x orientations | training subjects |
| obj | 60: positions and orientations at random in the workspace | training subjects |
| sub | the 200 TR configurations | the novel subject |
| objxsub | 60 other random configurations | the novel subject |
| pretrain | single-object grasps without gesture, then gesture clips watched from home | training subjects |
| cued | 200 single-object grasps at random places, each cued by a gesture that means the object | training subjects |
| virtual | 400 gesture clips watched from home: 100 virtual subjects x the 4 gestures | virtual subjects |
| wide | the same, by 100 wide virtual subjects | wide virtual subjects |
| layouts | 200 two-object layouts at random in the workspace, drawn as OBJ's are | training subjects |

The cued, virtual, wide and layouts splits are not in the paper. Cued: rehearsal grasps that look like TR trials
while the gesture plays (the screen lit, a subject gesturing), where the pretrain grasps face a dark
screen. Virtual: screens to paste over training trials (`vmdnn train --donors`), performed by
people drawn inside the training subjects' ranges (`subjects.virtual_subject`; docs/training.md);
wide: the same with every range widened (`subjects.wide_ranges`), people beyond the seven.
Layouts: more training trials beside TR, at placements TR's 5 pair locations never show; drawn like
OBJ's but from their own random stream, so no seed of them repeats a test layout's draw (`vmdnn
train` reads `<data>/../layouts` beside TR when it holds trials; docs/training.md).

The same seed gives the same specs. Random placements are kept only when both objects are
reachable with a feasible tutor plan and do not overlap.

    >>> specs = make_split("tr")            # doctest: +SKIP
    >>> len(specs), specs[0].gesture        # doctest: +SKIP
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
from pathlib import Path

import numpy as np

from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.gestures import NOVEL_SUBJECTS, TRAINING_SUBJECTS
from vmdnn_cli.scene_config import OBJECT_SIZES, ORIENTATIONS, SceneConfig, world_yaw
from vmdnn_cli.spec import GESTURES, OBJECT_KINDS, SPLITS, ObjectSpec, TrialSpec
from vmdnn_cli.subjects import VIRTUAL_PREFIX, WIDE_PREFIX

# The 5 pair locations of TR: (x, y of the left object, y of the right object), metres; the 10
# positions lie in the band where the iCub's right hand can present its pinch at every orientation.
PAIR_LOCATIONS = (
    (0.305, -0.100, -0.220),
    (0.315, -0.080, -0.200),
    (0.310, -0.060, -0.180),
    (0.305, -0.040, -0.160),
    (0.315, -0.020, -0.140),
)
SPLIT_SIZES = {"tr": 200, "obj": 60, "sub": 200, "objxsub": 60, "layouts": 200}
PRETRAIN_GRASPS = 100  # single-object grasp trials of the pretrain split
CUED_GRASPS = 200  # single-object grasps cued by a gesture (the cued split)
SIDE_MARGIN = 0.03  # a cued object this far from the workspace's middle (y) may be cued by its side
VIRTUAL_CLIPS = 400  # gesture clips of the virtual split: each virtual subject performs all 4 gestures
VIRTUAL_STRIDE = 1_000_000  # virtual subjects of split seed s are v(s * stride), v(s * stride + 1), ...
PRETRAIN_TAKES = 4  # takes per (gesture, training subject) among the pretrain gesture clips
MIN_GAP = 0.012  # free space between the two objects' footprints (m)
MIN_SEPARATION = 0.08  # left and right object centres at least this far apart in y (m)
_STREAM = {name: k for k, name in enumerate(SPLITS)}  # independent random streams per split
PLACED = ("pretrain", "obj", "objxsub", "cued", "layouts")  # splits whose placements are IK-checked (and cached)


def check_split(split: str) -> str:
    if split not in SPLITS:
        raise VMDNNError(f"unknown split {split!r}; choose one of {', '.join(SPLITS)}")
    return split


def footprint(o: ObjectSpec) -> np.ndarray:
    """The object's 4 footprint corners (x, y) on the table."""
    w, t, _ = OBJECT_SIZES[o.kind]
    a = math.radians(o.yaw)
    u, v = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
    c = np.array([o.x, o.y])
    return np.array([c + sx * w / 2 * u + sy * t / 2 * v for sx, sy in ((1, 1), (1, -1), (-1, -1), (-1, 1))])


def overlap(a: ObjectSpec, b: ObjectSpec, gap: float = MIN_GAP) -> bool:
    """Separating-axis test of the two footprints grown by gap / 2."""
    pa, pb = footprint(a), footprint(b)
    for poly in (pa, pb):
        for i in range(4):
            edge = poly[(i + 1) % 4] - poly[i]
            n = np.array([-edge[1], edge[0]]) / np.linalg.norm(edge)
            ra, rb = pa @ n, pb @ n
            if ra.max() + gap < rb.min() or rb.max() + gap < ra.min():
                return False
    return True


def _object(kind: str, x: float, y: float, orientation: float) -> ObjectSpec:
    return ObjectSpec(kind, round(x, 4), round(y, 4), round(world_yaw(orientation, y), 3), round(orientation, 3))


def _subjects(rng: np.random.Generator, n: int, pool: tuple[str, ...]) -> list[str]:
    """n subjects, balanced over the pool, in a seeded order."""
    out = [pool[i % len(pool)] for i in range(n)]
    rng.shuffle(out)
    return out


def tr_specs(seed: int, split: str = "tr", subjects: tuple[str, ...] = TRAINING_SUBJECTS) -> list[TrialSpec]:
    """200 configurations: 5 locations x 2 assignments x 5 orientation pairs x 4 gestures.

    The layout (location, assignment, orientations) does not depend on the gesture: each of the 50
    layouts is shown with all four gestures, so the table alone never tells which object is the
    target (with the boxes in view during the gesture, a layout tied to one gesture let the network
    learn the target from the table and not read the gesture; docs/evaluation.md, item 11).
    """
    rng = np.random.default_rng([seed, _STREAM["tr"]])
    cells = list(itertools.product(range(len(PAIR_LOCATIONS)), range(2), range(len(GESTURES)), range(5)))
    order = rng.permutation(len(cells))
    people = _subjects(np.random.default_rng([seed, _STREAM[split], 1]), len(cells), subjects)
    specs = []
    for index, cell_index in enumerate(order):
        loc, assign, g, k = cells[cell_index]
        x, y_left, y_right = PAIR_LOCATIONS[loc]
        left_kind, right_kind = OBJECT_KINDS if assign == 0 else OBJECT_KINDS[::-1]
        o_left = ORIENTATIONS[(k + loc) % 5]  # every (location, assignment, gesture) sees all 5
        o_right = ORIENTATIONS[(2 * k + assign + loc) % 5]  # the same pair for every gesture
        objects = (_object(left_kind, x, y_left, o_left), _object(right_kind, x, y_right, o_right))
        specs.append(TrialSpec(split, index, seed, GESTURES[g], people[index], objects, location=loc))
    return specs


class _Sampler:
    """Random placements inside the workspace, kept when reachable (needs the tutor's IK)."""

    def __init__(self, seed: int, split: str, config: SceneConfig | None = None):
        from vmdnn_cli.tutor import Tutor

        self.cfg = config or SceneConfig()
        self.rng = np.random.default_rng([seed, _STREAM[split]])
        self.tutor = Tutor(self.cfg)

    def close(self) -> None:
        self.tutor.close()

    def reachable(self, o: ObjectSpec) -> bool:
        spec = TrialSpec("pretrain", 0, 0, None, None, (o,))
        return self.tutor.plan(spec).feasible

    def one(self, kind: str, y_range: tuple[float, float]) -> ObjectSpec:
        (x0, x1), rng = self.cfg.workspace_x, self.rng
        for _ in range(200):
            o = _object(kind, rng.uniform(x0, x1), rng.uniform(*y_range), rng.uniform(min(ORIENTATIONS), max(ORIENTATIONS)))
            if self.reachable(o):
                return o
        raise VMDNNError(f"no reachable placement for a {kind} object in y {y_range}")

    def pair(self) -> tuple[ObjectSpec, ObjectSpec]:
        (y0, y1), rng = self.cfg.workspace_y, self.rng
        kinds = list(OBJECT_KINDS)
        rng.shuffle(kinds)
        mid = (y0 + y1) / 2
        for _ in range(50):
            left = self.one(kinds[0], (mid, y1))
            right = self.one(kinds[1], (y0, min(mid, left.y - MIN_SEPARATION)))
            if not overlap(left, right) and all(
                self.tutor.plan(TrialSpec("obj", 0, 0, None, None, (left, right), notes={"target": i})).feasible
                for i in (0, 1)
            ):  # either may be the target: both reaches must clear the other object
                return left, right
        raise VMDNNError("could not place two non-overlapping reachable objects")


def random_specs(seed: int, split: str, n: int, subjects: tuple[str, ...]) -> list[TrialSpec]:
    """The first n random configurations: labels are drawn for the whole split from their own
    stream and placements one after another, so a shorter n is a prefix of the full split."""
    size = max(n, SPLIT_SIZES.get(split, n))
    labels = np.random.default_rng([seed, _STREAM[split], 2])
    gestures = [GESTURES[i % len(GESTURES)] for i in range(size)]
    labels.shuffle(gestures)
    people = _subjects(labels, size, subjects)
    sampler = _Sampler(seed, split)
    try:
        return [TrialSpec(split, i, seed, gestures[i], people[i], sampler.pair()) for i in range(n)]
    finally:
        sampler.close()


def pretrain_specs(seed: int, n_grasps: int = PRETRAIN_GRASPS, takes: int = PRETRAIN_TAKES) -> list[TrialSpec]:
    """Single-object grasps (kind "grasp"), then gesture clips (kind "gesture"), indexed apart."""
    sampler = _Sampler(seed, "pretrain")
    try:
        (y0, y1) = sampler.cfg.workspace_y
        grasps = [
            TrialSpec("pretrain", i, seed, None, None, (sampler.one(OBJECT_KINDS[i % 2], (y0, y1)),))
            for i in range(n_grasps)
        ]
    finally:
        sampler.close()
    clips = [
        TrialSpec("pretrain", i, seed, g, s, (), notes={"take": t})
        for i, (t, g, s) in enumerate(itertools.product(range(takes), GESTURES, TRAINING_SUBJECTS))
    ]
    return grasps + clips


def virtual_specs(seed: int, n: int = VIRTUAL_CLIPS, wide: bool = False) -> list[TrialSpec]:
    """n gesture clips watched from home (kind "gesture"): clip i is gesture i mod 4 by virtual
    subject i // 4 of this seed, so every virtual subject performs the four gestures. `wide`: the
    wide split, by wide virtual subjects ("w<k>") instead."""
    split, prefix = ("wide", WIDE_PREFIX) if wide else ("virtual", VIRTUAL_PREFIX)
    if seed < 0 or seed * VIRTUAL_STRIDE + n // len(GESTURES) >= (seed + 1) * VIRTUAL_STRIDE:
        raise VMDNNError(f"{split} split: seed {seed} and {n} clips do not fit its subject numbering")
    return [
        TrialSpec(split, i, seed, GESTURES[i % len(GESTURES)],
                  f"{prefix}{seed * VIRTUAL_STRIDE + i // len(GESTURES)}", ())
        for i in range(n)
    ]  # fmt: skip


def cued_specs(seed: int, n: int = CUED_GRASPS) -> list[TrialSpec]:
    """n single-object grasps at random places, each with a training subject's gesture that means
    the object by the target rule: its type, or its side when it lies clearly left or right of the
    workspace's middle (half of those). Kinds alternate; a shorter n is a prefix."""
    sampler = _Sampler(seed, "cued")
    try:
        (y0, y1) = sampler.cfg.workspace_y
        mid = (y0 + y1) / 2
        specs = []
        for i in range(n):
            if i % CUED_GRASPS == 0:  # labels in blocks of CUED_GRASPS, each from its own stream
                block = i // CUED_GRASPS
                rng = np.random.default_rng([seed, _STREAM["cued"], 2] + ([block] if block else []))
                people = _subjects(rng, CUED_GRASPS, TRAINING_SUBJECTS)
            o = sampler.one(OBJECT_KINDS[i % 2], (y0, y1))
            side = "left" if o.y > mid else "right"  # larger y is further to the robot's left
            by_side = abs(o.y - mid) > SIDE_MARGIN and rng.random() < 0.5
            specs.append(TrialSpec("cued", i, seed, side if by_side else o.kind, people[i % CUED_GRASPS], (o,)))
        return specs
    finally:
        sampler.close()


def _source_key() -> str:
    """A hash of the code that decides reachability, so cached placements follow code changes."""
    here = Path(__file__).parent
    names = ("splits.py", "tutor.py", "kinematics.py", "scene_config.py", "robot.py", "spec.py")
    return hashlib.sha1(b"".join((here / n).read_bytes() for n in names)).hexdigest()[:12]


def _cache_file(split: str, seed: int, n: int | None) -> Path:
    from vmdnn_cli.robot import cache_dir

    if n == SPLIT_SIZES.get(split):
        n = None  # the whole OBJ / OBJxSUB split, one entry (occlude asks for its 60)
    return cache_dir() / "splits" / f"{split}_seed{seed}_n{n or 'all'}_{_source_key()}.json"


def _cached(split: str, seed: int, n: int | None, build) -> list[TrialSpec]:
    """Random placements cost ~1 s each (IK checks): keep them in the cache folder as JSON."""
    path = _cache_file(split, seed, n)
    if path.exists():
        try:
            return [TrialSpec.from_dict(d) for d in json.loads(path.read_text())]
        except (ValueError, TypeError, KeyError):
            pass  # a damaged cache entry: rebuild it
    specs = build()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps([s.to_dict() for s in specs]))
        os.replace(tmp, path)
    except OSError:
        pass  # a read-only cache only costs time
    return specs


def _check_request(split: str, n: int | None) -> None:
    check_split(split)
    if n is not None and n < 1:
        raise VMDNNError(f"--trials must be at least 1, got {n}")


def make_split(split: str, seed: int = 0, n: int | None = None) -> list[TrialSpec]:
    """The specs of a split; `n` keeps the first n (for pretrain: n grasps and n clips)."""
    _check_request(split, n)
    if split == "tr":
        specs = tr_specs(seed)
    elif split == "sub":
        specs = tr_specs(seed, "sub", NOVEL_SUBJECTS)
    elif split in ("virtual", "wide"):
        return virtual_specs(seed, VIRTUAL_CLIPS if n is None else n, wide=split == "wide")
    elif split == "cued":
        return _cached(split, seed, n, lambda: cued_specs(seed, n or CUED_GRASPS))
    elif split in ("obj", "objxsub", "layouts"):
        pool = NOVEL_SUBJECTS if split == "objxsub" else TRAINING_SUBJECTS
        return _cached(split, seed, n, lambda: random_specs(seed, split, n or SPLIT_SIZES[split], pool))
    else:
        n_grasps = PRETRAIN_GRASPS if n is None else n
        specs = _cached(split, seed, n, lambda: pretrain_specs(seed, n_grasps))
        if n is not None:
            clips = [s for s in specs if s.kind == "gesture"][:n]
            specs = [s for s in specs if s.kind == "grasp"] + clips
        return specs
    return specs if n is None else specs[:n]


def make_splits(wanted: dict[str, int | None], seed: int = 0, workers: int = 1) -> dict[str, list[TrialSpec]]:
    """make_split(split, seed, n) for each {split: n}, in that order. Placed splits not yet in the
    cache are drawn side by side in up to `workers` spawned processes (one split each): every split
    draws from its own random stream, so the specs are the same as one after the other."""
    for split, n in wanted.items():
        _check_request(split, n)
    todo = [s for s, n in wanted.items() if s in PLACED and not _cache_file(s, seed, n).exists()]
    made: dict[str, list[TrialSpec]] = {}
    if workers > 1 and len(todo) > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(min(workers, len(todo)), mp_context=mp.get_context("spawn")) as pool:
            futures = {s: pool.submit(make_split, s, seed, wanted[s]) for s in todo}
            made = {s: f.result() for s, f in futures.items()}
    return {s: made[s] if s in made else make_split(s, seed, n) for s, n in wanted.items()}
