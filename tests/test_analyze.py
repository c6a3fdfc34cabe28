"""analysis: separability numbers, Fig. 4-6 and `vmdnn analyze` on a few real TR trials and an untrained checkpoint."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from test_dataset import write_folder
from test_eval import save_checkpoint
from typer.testing import CliRunner

from vmdnn_cli.analysis import (
    LABELS,
    PHASE_STEPS,
    analyze,
    nearest_centroid_accuracy,
    nearest_neighbour_accuracy,
    pick_fig5_trials,
    pick_fig6_trial,
    trial_labels,
)
from vmdnn_cli.cli import app
from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.splits import make_split

runner = CliRunner()
FIGURES = ("fig4_tsne.png", "fig5_trajectories.png", "fig6_pca_occlusion.png")


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """data/tr with 8 trials and runs/mstnn-slow/model.pt (untrained); no cnn-fast checkpoint."""
    root = tmp_path_factory.mktemp("analyze")
    write_folder(root / "data" / "tr", n=8)
    save_checkpoint(root / "runs" / "mstnn-slow")
    return root


@pytest.fixture(scope="module")
def result(work):
    return analyze("mstnn-slow", work / "data" / "tr", work / "runs", trials=8)


def brute_force_loo(x, y):
    y = np.asarray(y)
    hits = 0
    for i in range(len(x)):
        keep = np.arange(len(x)) != i
        classes = [c for c in np.unique(y) if (y[keep] == c).any()]
        cents = np.stack([x[keep][y[keep] == c].mean(0) for c in classes])
        hits += classes[((cents - x[i]) ** 2).sum(1).argmin()] == y[i]
    return hits / len(x)


def test_nearest_centroid_accuracy_separable_random_and_exact():
    rng = np.random.default_rng(0)
    y = np.repeat(np.arange(4), 30)
    centres = rng.normal(0, 10, (4, 12))
    assert nearest_centroid_accuracy(centres[y] + rng.normal(0, 1, (120, 12)), y) == 1.0
    y_rand = rng.integers(0, 4, 400)
    acc = nearest_centroid_accuracy(rng.normal(size=(400, 20)), y_rand)
    assert 0.12 < acc < 0.38  # chance 0.25 (LOO is slightly pessimistic on noise)
    assert nearest_centroid_accuracy(rng.normal(size=(5, 3)), ["a"] * 5) is None
    x = rng.normal(size=(25, 4))
    yy = rng.integers(0, 3, 25)
    assert nearest_centroid_accuracy(x, yy, standardise_first=False) == pytest.approx(brute_force_loo(x, yy))


def test_nearest_neighbour_credits_a_class_of_several_clusters():
    rng = np.random.default_rng(1)
    centres = rng.normal(0, 10, (8, 6))  # 8 tight clusters, 2 per class, far from each other
    cluster = np.repeat(np.arange(8), 15)
    x = centres[cluster] + rng.normal(0, 0.3, (120, 6))
    y = cluster % 4  # class k = clusters k and k + 4: a centroid sits between them
    assert nearest_neighbour_accuracy(x, y) == 1.0
    assert nearest_centroid_accuracy(x, y) < 1.0
    assert nearest_neighbour_accuracy(x, ["a"] * 120) is None


def test_fig5_picks_four_targets_each_meant_by_two_gestures():
    specs = make_split("tr", 0, None)
    picked = pick_fig5_trials(specs)
    assert len(picked) == 8 and len(set(picked)) == 8
    chosen = [specs[i] for i in picked]
    labels = trial_labels(chosen)
    assert sorted(set(labels["target"])) == ["long-left", "long-right", "tall-left", "tall-right"]
    for a, b in zip(chosen[::2], chosen[1::2]):  # pairs: the same target object, two gestures
        assert a.target_object == b.target_object and a.gesture != b.gesture
    assert set(labels["gesture"]) == {"left", "right", "tall", "long"}


def test_fig6_trial_is_one_both_runs_solved(tmp_path):
    specs = make_split("tr", 0, 6)
    for c, solved in (("mstnn-slow", {2, 4}), ("cnn-fast", {1, 4})):
        per_trial = [{"spec": s.to_dict(), "success": i in solved} for i, s in enumerate(specs)]
        (tmp_path / c).mkdir()
        (tmp_path / c / "eval.json").write_text(json.dumps({"per_trial": per_trial}))
    index, why = pick_fig6_trial(specs, {c: tmp_path / c for c in ("mstnn-slow", "cnn-fast")})
    assert index == 4 and "mstnn-slow and cnn-fast" in why
    assert pick_fig6_trial(specs, {c: tmp_path / "none" for c in ("mstnn-slow", "cnn-fast")})[0] == 0


def test_analyze_writes_figures_json_and_markdown(work, result):
    out = work / "runs" / "mstnn-slow" / "analysis"
    for name in FIGURES:
        img = cv2.imread(str(out / name))
        assert img is not None and img.shape[0] > 300 and img.shape[1] > 500, name
    saved = json.loads((out / "analysis.json").read_text())
    assert saved["condition"] == "mstnn-slow" and saved["n_trials"] == 8 and saved["checkpoint_epoch"] == 0
    assert set(saved["separability"]) == {"V_F", "V_S", "PFC", "M_S", "M_F"}
    for phases in saved["separability"].values():
        assert set(phases) == set(PHASE_STEPS)
        for accs in phases.values():
            assert set(accs) == set(LABELS)
            for label in ("gesture", "target"):
                assert 0.0 <= accs[label] <= 1.0
    assert saved["chance"]["gesture"] == 0.25 and saved["n_classes"]["gesture"] == 4
    assert any("perplexity lowered" in n for n in saved["notes"])  # 8 points < 30
    f6 = saved["fig6"]
    assert list(f6["conditions"]) == ["mstnn-slow"] and "cnn-fast" in f6["skipped"]
    assert f6["trial"] == "trial_0000" and "no eval.json" in f6["why"]
    assert set(f6["conditions"]["mstnn-slow"]["divergence"]) == {"PFC", "M_S", "M_F"}
    assert len(saved["fig5_trials"]) == 8 and len(saved["claims"]) > 5
    md = (out / "analysis.md").read_text()
    assert "| PFC | end of gesture (50) |" in md and "Fig. 6 skipped cnn-fast" in md


def test_analyze_cli_prints_the_table(work):
    out = work / "cli_out"
    r = runner.invoke(app, ["analyze", "-c", "mstnn-slow", "--data", str(work / "data" / "tr"),
                            "--runs", str(work / "runs"), "--out", str(out), "--trials", "4", "--no-fig6"])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "nearest-centroid accuracy" in r.output and "chance" in r.output and "wrote" in r.output
    assert (out / "fig4_tsne.png").is_file() and not (out / "fig6_pca_occlusion.png").exists()


@pytest.mark.parametrize(
    "args, message",
    [
        (["-c", "mstnn-medium"], "unknown condition"),
        (["-c", "cnn-slow"], "no checkpoint there"),
        (["--data", "nowhere"], "no such data folder"),
        (["--trials", "0"], "--trials must be at least 1"),
        (["--trials", "2"], "needs at least 4"),
        (["--fig6-trial", "9"], "--fig6-trial must be in 0..7"),
    ],
)
def test_bad_input_is_one_line(work, args, message):
    base = {"--data": str(work / "data" / "tr"), "--runs": str(work / "runs"), "--out": str(work / "bad")}
    for option in args[::2]:
        base.pop(option, None)
    argv = [x for kv in base.items() for x in kv] + args
    r = runner.invoke(app, ["analyze", *argv])
    assert r.exit_code == 2, r.output
    assert message in r.output and "Traceback" not in r.output and len(r.output.strip().splitlines()) == 1


def test_library_raises_user_errors(work):
    with pytest.raises(VMDNNError, match="not 'cnn-fast'"):
        analyze("cnn-fast", work / "data" / "tr", work / "runs", run_dir=work / "runs" / "mstnn-slow")
