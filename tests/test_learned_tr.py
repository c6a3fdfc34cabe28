"""bench/learned_tr.py: TR and SUB split into the configurations a run trained on and those left out."""

import importlib.util
import json
from pathlib import Path

import pytest

SPEC = importlib.util.spec_from_file_location("learned_tr", Path(__file__).parent.parent / "bench" / "learned_tr.py")
learned_tr = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(learned_tr)


def _run(tmp_path: Path, split: str, skipped: list[str]) -> Path:
    data, run = tmp_path / "data", tmp_path / "run"
    data.mkdir()
    run.mkdir()
    (data / "collect.json").write_text(json.dumps({"split": split}))
    (run / "fit.json").write_text(json.dumps({"data": str(data), "skipped": skipped}))
    return run


def test_left_out_and_tally_split_tr_and_sub_by_the_skipped_trials(tmp_path):
    run = _run(tmp_path, "tr", ["trial_0002", "trial_0005"])
    skipped = learned_tr.left_out(run)
    assert skipped == {2, 5}
    per_trial = [
        {"split": "tr", "index": 1, "success": True, "confusion": False},
        {"split": "tr", "index": 2, "success": False, "confusion": True},
        {"split": "tr", "index": 3, "success": False, "confusion": False},
        {"split": "sub", "index": 5, "success": True, "confusion": False},
        {"split": "obj", "index": 2, "success": False, "confusion": True},
    ]
    out = learned_tr.tally(per_trial, skipped)
    assert out["tr"] == {"learned": [2, 1, 0], "left out": [1, 0, 1]}
    assert out["sub"] == {"learned": [0, 0, 0], "left out": [1, 1, 0]}
    assert "obj" not in out


def test_a_run_not_trained_on_a_tr_collection_is_refused(tmp_path):
    with pytest.raises(ValueError, match="not a TR collection"):
        learned_tr.left_out(_run(tmp_path, "obj", []))
    other = tmp_path / "other"
    other.mkdir()
    (other / "data").mkdir()
    (other / "data" / "collect.json").write_text(json.dumps({"split": "tr"}))
    (other / "fit.json").write_text(json.dumps({"data": str(other / "data"), "skipped": ["obj_trial_0003"]}))
    with pytest.raises(ValueError, match="trial_NNNN"):
        learned_tr.left_out(other)
