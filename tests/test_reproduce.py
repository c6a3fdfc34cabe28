"""`vmdnn reproduce`: the whole chain at a tiny scale, real scene and training; resume; the page."""

import json
import re
from importlib.metadata import version
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from vmdnn_cli.cli import app
from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.provenance import cpu
from vmdnn_cli.reproduce import FULL, QUICK, get_plan, reproduce, stages
from vmdnn_cli.results_page import write_results_page
from vmdnn_cli.train_config import DaggerConfig
from vmdnn_cli.training import load_checkpoint

TINY = {
    "collect_trials": {"tr": 4, "layouts": 2, "pretrain": 2, "obj": 2, "sub": 2, "objxsub": 2},
    "perturbed": 1,
    "pretrain_epochs": 1,
    "train_epochs": 2,
    "dagger": DaggerConfig(rounds=1, epochs_per_round=1),
    "eval_trials": 2,
    "occlusion_times": (66,),
    "occlusion_trials": 2,
    "analyze_trials": 4,
    "conditions": ("cnn-fast", "mstnn-slow"),
    "workers": 1,
}


def test_quick_plan_and_bad_input():
    assert stages(QUICK)[0] == "collect:tr" and stages(QUICK)[-1] == "results"
    assert "train:mstnn-slow" in stages(QUICK)
    # the quick chain is the full one; perturbed executions and DAgger are off in both (measured)
    assert stages(QUICK) == stages(FULL)
    assert not [s for s in stages(FULL) if s.startswith("dagger:") or s.endswith("-perturbed")]
    both = get_plan("full", dagger_rounds=3, perturbed=2)
    assert both.dagger.rounds == 3 and both.dagger.epochs_per_round == FULL.dagger.epochs_per_round == 300
    assert get_plan("quick", dagger_rounds=2).dagger.epochs_per_round == 5
    assert "collect:tr-perturbed" in stages(both)
    assert stages(both).index("train:cnn-fast") < stages(both).index("dagger:cnn-fast") < stages(both).index(
        "eval:cnn-fast"
    )
    with pytest.raises(VMDNNError, match="unknown reproduction plan"):
        get_plan("tiny")
    for bad in (["--workers", "0"], ["--dagger-rounds", "-1"], ["--perturbed", "-2"]):
        result = CliRunner().invoke(app, ["reproduce", "--quick", *bad])
        assert result.exit_code != 0 and "Traceback" not in result.output
        assert len(result.output.strip().splitlines()) == 1, bad


def test_plan_key_follows_the_recipe_but_not_settings_added_off(monkeypatch):
    """A setting added later (decoupled_decay) leaves the key of a reproduction written before it
    as it was while off, and changes it when the default turns it on."""
    import dataclasses

    from vmdnn_cli import reproduce as rep

    key = FULL.key()
    assert "decoupled_decay" not in key["train_recipe"] and key["train_recipe"]["scale"] == 0.12
    on = dataclasses.replace(rep.TRAIN_CONFIGS["default"], decoupled_decay=0.03)
    monkeypatch.setitem(rep.TRAIN_CONFIGS, "default", on)
    assert FULL.key()["train_recipe"]["decoupled_decay"] == 0.03 and FULL.key() != key


def test_reproduce_runs_every_stage_then_resumes(tmp_path):
    plan = get_plan("quick", data=tmp_path / "data", runs=tmp_path / "runs", results=tmp_path / "page" / "results.md")
    from dataclasses import replace

    plan = replace(plan, **TINY)
    seen = []
    state = reproduce(plan, on_stage=lambda name, what: seen.append((name, what)))
    assert [n for n, w in seen if w == "done"] == stages(plan)
    assert all(state["stages"][n]["done"] for n in stages(plan))
    assert (tmp_path / "runs" / "mstnn-slow" / "eval.json").exists()
    assert state["stages"]["dagger:mstnn-slow"]["rounds"][0]["epoch"] == 3  # 2 epochs + one round of 1
    assert load_checkpoint(tmp_path / "runs" / "mstnn-slow" / "model.pt")["epoch"] == 3
    fit = json.loads((tmp_path / "runs" / "mstnn-slow" / "fit.json").read_text())  # the layouts beside TR
    assert fit["layouts"] == str(tmp_path / "data" / "layouts") and fit["layout_trials"] == state["stages"]["collect:layouts"]["tutor_ok"]
    assert (tmp_path / "runs" / "occlusion.json").exists()
    page = (tmp_path / "page" / "results.md").read_text()
    for heading in ("Table 1", "Table 2", "Fig. 3", "Fig. 4-6", "DAgger rounds", "Wall times"):
        assert heading in page
    assert "| mstnn-slow | 1 | 0.3 |" in page  # the DAgger round's row
    assert f"pybullet {version('pybullet')}, numpy {version('numpy')}" in page  # the packages that made its bits
    assert f"{cpu()['model']}, " in page  # and the processor
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", page)
    assert len(images) >= 4  # Fig. 3 and the analysis figures
    for rel in images:
        assert (tmp_path / "page" / rel).is_file(), rel
    # run again: every stage but the page is skipped
    seen.clear()
    again = reproduce(plan, on_stage=lambda name, what: seen.append((name, what)))
    assert [n for n, w in seen if w == "skip"] == stages(plan)[:-1]
    assert again["stages"]["train:mstnn-slow"]["seconds"] == state["stages"]["train:mstnn-slow"]["seconds"]
    assert Path(again["stages"]["results"]["files"][0]).exists()
    # a page of another name beside it (--results) keeps its figures apart from this page's
    other = write_results_page(replace(plan, results=tmp_path / "page" / "results-other.md"), again, page_only=True)
    other_images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", other[0].read_text())
    assert len(other_images) == len(images)
    for rel in other_images:
        assert rel.startswith("img/results-other/") and (tmp_path / "page" / rel).is_file(), rel
    # a run trained with another recipe (an older default) is refused, not resumed or passed as done
    assert plan.key()["train_recipe"]["scale"] == 0.12  # a changed default changes the plan: stages rerun
    ckpt_path = tmp_path / "runs" / "cnn-fast" / "model.pt"
    ckpt = load_checkpoint(ckpt_path)
    ckpt["train_config"]["scale"] = 0.0
    torch.save(ckpt, ckpt_path)
    state_path = tmp_path / "runs" / "reproduce.json"
    saved = json.loads(state_path.read_text())
    del saved["stages"]["train:cnn-fast"]
    state_path.write_text(json.dumps(saved))
    with pytest.raises(VMDNNError, match=r"was trained with scale 0 \(now 0.12\).*move .* away"):
        reproduce(plan)
    assert load_checkpoint(ckpt_path)["epoch"] == 3  # nothing trained over it
