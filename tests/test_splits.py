"""Trial specs of every split: sizes, balance, determinism, placement rules."""

import collections
import shutil

import pytest

from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.gestures import NOVEL_SUBJECTS, TRAINING_SUBJECTS
from vmdnn_cli.scene_config import ORIENTATIONS, SceneConfig
from vmdnn_cli.spec import GESTURES, TrialSpec
from vmdnn_cli.splits import PAIR_LOCATIONS, SPLIT_SIZES, make_split, make_splits, overlap


def test_tr_is_balanced_and_deterministic():
    tr = make_split("tr")
    assert len(tr) == 200 and tr == make_split("tr", seed=0) and tr != make_split("tr", seed=1)
    assert collections.Counter(s.gesture for s in tr) == {g: 50 for g in GESTURES}
    assert {s.subject for s in tr} == set(TRAINING_SUBJECTS)
    positions = {(o.x, o.y) for s in tr for o in s.objects}
    assert len(positions) == 2 * len(PAIR_LOCATIONS) == 10
    cells = collections.Counter((s.location, s.objects[0].kind, s.gesture) for s in tr)
    assert len(cells) == 5 * 2 * 4 and set(cells.values()) == {5}
    for s in tr:
        assert s.objects[0].y > s.objects[1].y  # object 0 is the left one
        assert {o.kind for o in s.objects} == {"tall", "long"}
        assert all(o.orientation in ORIENTATIONS for o in s.objects)
        assert not overlap(*s.objects)
        assert TrialSpec.from_dict(s.to_dict()) == s
    targets = collections.Counter((s.target_object.kind, s.target_object.orientation) for s in tr)
    assert set(targets.values()) == {20}  # every type x orientation is a target equally often
    layouts = collections.defaultdict(set)
    for s in tr:
        layouts[tuple((o.kind, o.x, o.y, o.orientation) for o in s.objects)].add(s.gesture)
    assert len(layouts) == 50 and all(g == set(GESTURES) for g in layouts.values())  # the table never tells the target


def test_target_rule():
    s = make_split("tr")[0]
    left = 0 if s.objects[0].y > s.objects[1].y else 1
    for gesture, expected in (("left", left), ("right", 1 - left)):
        assert TrialSpec(s.split, 0, 0, gesture, "s1", s.objects).target == expected
    for kind in ("tall", "long"):
        t = TrialSpec(s.split, 0, 0, kind, "s1", s.objects)
        assert t.target_object.kind == kind


def test_sub_reuses_tr_configurations_with_the_novel_subject():
    tr, sub = make_split("tr"), make_split("sub")
    assert [s.objects for s in sub] == [s.objects for s in tr]
    assert [s.gesture for s in sub] == [s.gesture for s in tr]
    assert {s.subject for s in sub} <= set(NOVEL_SUBJECTS)


def test_random_splits_stay_in_the_workspace_and_apart():
    cfg = SceneConfig()
    obj = make_split("obj", n=4)
    assert obj == make_split("obj", n=4)
    assert make_split("obj", n=2) == obj[:2]  # --trials N is the first N configurations
    objxsub = make_split("objxsub", n=4)
    assert [s.objects for s in obj] != [s.objects for s in objxsub]
    for s in obj + objxsub:
        assert not overlap(*s.objects)
        for o in s.objects:
            assert cfg.workspace_x[0] <= o.x <= cfg.workspace_x[1]
            assert cfg.workspace_y[0] <= o.y <= cfg.workspace_y[1]
    assert {s.subject for s in objxsub} <= set(NOVEL_SUBJECTS)
    layouts = make_split("layouts", n=2)  # training trials at random layouts: their own stream
    assert {s.split for s in layouts} == {"layouts"} and {s.subject for s in layouts} <= set(TRAINING_SUBJECTS)
    assert [s.objects for s in layouts] != [s.objects for s in obj[:2]] and not any(overlap(*s.objects) for s in layouts)


def test_pretrain_has_grasps_and_gesture_clips():
    specs = make_split("pretrain", n=3)
    kinds = collections.Counter(s.kind for s in specs)
    assert kinds == {"grasp": 3, "gesture": 3}
    assert all(len(s.objects) == 1 and s.gesture is None for s in specs if s.kind == "grasp")


def test_cued_grasps_are_meant_by_their_gesture():
    specs = make_split("cued", n=12)
    assert [s.name for s in specs][:2] == ["cued_0000", "cued_0001"] and all(s.kind == "cued" for s in specs)
    assert [s.objects[0].kind for s in specs[:4]] == ["tall", "long", "tall", "long"]
    (y0, y1) = SceneConfig().workspace_y
    for s in specs:
        o = s.objects[0]
        assert s.target == 0 and s.subject in TRAINING_SUBJECTS
        if s.gesture in ("left", "right"):  # by side only when the object is clearly on that side
            assert (o.y > (y0 + y1) / 2 + 0.03) if s.gesture == "left" else (o.y < (y0 + y1) / 2 - 0.03)
        else:
            assert s.gesture == o.kind
    assert {s.gesture for s in specs} > {"tall", "long"}
    assert make_split("cued", n=5) == specs[:5]  # deterministic, a shorter n is a prefix


def test_virtual_split_is_gesture_clips_by_virtual_subjects():
    virtual = make_split("virtual")
    assert (
        len(virtual) == 400
        and virtual == make_split("virtual")
        and make_split("virtual", n=10) == virtual[:10]
    )
    assert {s.kind for s in virtual} == {"gesture"} and collections.Counter(s.gesture for s in virtual) == {
        g: 100 for g in GESTURES
    }
    by_subject = collections.defaultdict(set)
    for s in virtual:
        by_subject[s.subject].add(s.gesture)
    assert len(by_subject) == 100 and all(g == set(GESTURES) for g in by_subject.values())
    assert not set(by_subject) & set(TRAINING_SUBJECTS + NOVEL_SUBJECTS)
    other = {s.subject for s in make_split("virtual", seed=1)}
    assert len(other) == 100 and not other & set(by_subject)  # another seed, other people
    wide = make_split("wide")  # the same numbering, by the wide virtual subjects
    assert len(wide) == 400 and make_split("wide", n=10) == wide[:10] and {s.split for s in wide} == {"wide"}
    assert [(s.gesture, s.subject) for s in wide] == [(s.gesture, "w" + s.subject[1:]) for s in virtual]


def test_random_placements_are_cached_and_a_damaged_cache_is_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv("VMDNN_CACHE", str(tmp_path))
    first = make_split("objxsub", n=1)
    (cached,) = (tmp_path / "splits").glob("objxsub_seed0_n1_*.json")
    assert make_split("objxsub", n=1) == first
    cached.write_text("{not json")
    assert make_split("objxsub", n=1) == first
    cached.unlink()
    monkeypatch.setitem(SPLIT_SIZES, "objxsub", 1)  # n = the split's size is the whole split: one entry
    assert make_split("objxsub", n=1) == make_split("objxsub")
    assert [f.name.split("_")[2] for f in (tmp_path / "splits").glob("objxsub_*.json")] == ["nall"]


def test_placed_splits_drawn_side_by_side_are_those_drawn_one_after_the_other(tmp_path, monkeypatch):
    monkeypatch.setenv("VMDNN_CACHE", str(tmp_path))  # nothing cached: OBJ and OBJxSUB go to two processes
    wanted = {"objxsub": 2, "tr": 3, "obj": 1}
    both = make_splits(wanted, workers=2)
    assert list(both) == list(wanted)
    assert sorted(f.name.split("_n")[0] for f in (tmp_path / "splits").glob("*.json")) == ["obj_seed0", "objxsub_seed0"]
    shutil.rmtree(tmp_path / "splits")
    assert both == {s: make_split(s, n=n) for s, n in wanted.items()}
    with pytest.raises(VMDNNError, match="at least 1"):
        make_splits({"obj": 0}, workers=2)
