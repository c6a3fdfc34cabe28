"""bench/failure_overlap.py: trials lost by k of N runs against independent draws, by gesture family."""

import importlib.util
from pathlib import Path

import pytest

SPEC = importlib.util.spec_from_file_location("failure_overlap", Path(__file__).parent.parent / "bench" / "failure_overlap.py")
failure_overlap = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(failure_overlap)


def _trial(index: int, gesture: str, success: bool, confusion: bool = False, split: str = "obj") -> dict:
    return {"split": split, "index": index, "spec": {"index": index, "gesture": gesture}, "success": success, "confusion": confusion}


def test_independent_draws_are_a_poisson_binomial():
    assert failure_overlap.independent([0.5, 0.5]) == pytest.approx([0.25, 0.5, 0.25])
    dist = failure_overlap.independent([0.1, 0.2, 0.3])
    assert sum(dist) == pytest.approx(1.0)
    assert dist[3] == pytest.approx(0.1 * 0.2 * 0.3)
    assert dist[0] == pytest.approx(0.9 * 0.8 * 0.7)


def test_overlap_counts_shared_losses_and_the_wrong_box_by_family():
    # trial 0 ("tall") lost by both runs at the other box; trial 1 ("left") lost by run b alone, at the right box
    a = [_trial(0, "tall", False, True), _trial(1, "left", True), _trial(2, "long", True), _trial(3, "right", True)]
    b = [_trial(0, "tall", False, True), _trial(1, "left", False), _trial(2, "long", True), _trial(3, "right", True)]
    c = failure_overlap.overlap([a, b])["obj"]
    assert c["trials"] == 4
    assert c["lost_by"] == [2, 1, 1]
    assert sum(c["independent"]) == pytest.approx(4)
    assert c["independent"][2] == pytest.approx(4 * 0.25 * 0.5)
    assert c["hard"] == [{"index": 0, "gesture": "tall", "lost_by": 2, "wrong_box": 2}]
    assert c["by_family"]["kind"] == {"trials": 4, "lost": 2, "wrong_box": 2}
    assert c["by_family"]["side"] == {"trials": 4, "lost": 1, "wrong_box": 0}


def test_runs_on_different_specs_are_refused():
    a = [_trial(0, "tall", True)]
    b = [_trial(0, "long", True)]
    with pytest.raises(ValueError, match="different trials"):
        failure_overlap.overlap([a, b])
