"""Closed-loop rollouts, `evaluate`, `occlude` and their CLI on an untrained checkpoint (a few trials)."""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from vmdnn_cli.cli import app
from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.evaluate import evaluate, parse_splits
from vmdnn_cli.model import VMDNN, act
from vmdnn_cli.model_config import get_condition
from vmdnn_cli.occlusion import check_times, merge_results, occlude
from vmdnn_cli.rollout import RolloutTask, make_batches, rollout, rollout_batch
from vmdnn_cli.rollout_journal import RolloutJournal
from vmdnn_cli.scene import VMDNNScene
from vmdnn_cli.splits import make_split
from vmdnn_cli.training import save_atomic
from vmdnn_cli.trial_log import read_trial

runner = CliRunner()


def save_checkpoint(folder, condition: str = "mstnn-slow", seed: int = 0):
    """An untrained VMDNN saved with the dict layout `training.train` writes."""
    torch.manual_seed(seed)
    model = VMDNN(get_condition(condition))
    folder.mkdir(parents=True, exist_ok=True)
    state = {"model": model.state_dict(), "optimizer": {}, "config": asdict(model.cfg), "train_config": {},
             "condition": condition, "epoch": 0, "loss": float("nan"), "kind": "vmdnn"}  # fmt: skip
    save_atomic(state, folder / "model.pt")
    return model.eval()


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    save_checkpoint(root / "mstnn-slow")
    return root


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(1)
    return VMDNN(get_condition("mstnn-slow")).eval()


@pytest.fixture(scope="module")
def scenes():
    envs = [VMDNNScene(), VMDNNScene()]
    yield envs
    for env in envs:
        env.close()


@pytest.fixture(scope="module")
def tr2():
    return make_split("tr", 0, 2)


@pytest.fixture(scope="module")
def batched(net, scenes, tr2):
    return rollout_batch(net, scenes, tr2, record=True)


def test_batched_rollout_equals_single_rollouts(net, scenes, tr2, batched):
    singles = [rollout_batch(net, scenes[:1], [s], record=True)[0] for s in tr2]
    for b, s in zip(batched, singles):
        np.testing.assert_array_equal(b.trial.commands, s.trial.commands)  # bit for bit
        np.testing.assert_array_equal(b.trial.images, s.trial.images)
        assert b.verdict == s.verdict
    assert not np.array_equal(batched[0].trial.commands, batched[1].trial.commands)  # two different trials
    t = batched[0].trial
    assert t.images.shape == (120, 48, 64) and t.commands.shape == (120, 11) and len(t.phases) == 120
    assert t.info["source"] == "network" and t.activations["V_F"].shape == (120, 4, 11, 15)


def test_occlusion_blanks_the_input_from_step_t(net, scenes, tr2, batched):
    T = 61
    occluded = rollout_batch(net, scenes[:1], tr2[:1], occlude_from=T, record=True)[0].trial
    seen = batched[0].trial
    with torch.no_grad():
        blank_vf = act(net.vf(torch.zeros(1, 1, 48, 64)))[0].numpy()  # V_F of a zero image (tau 1)
    vf = occluded.activations["V_F"]
    np.testing.assert_allclose(vf[T - 1 :], np.broadcast_to(blank_vf, vf[T - 1 :].shape), atol=1e-6)
    assert not np.allclose(vf[T - 2], blank_vf, atol=1e-3)  # the step before T saw the scene
    # up to step T-1 the network got the same images, so it gave the same commands
    np.testing.assert_array_equal(occluded.commands[: T - 1], seen.commands[: T - 1])
    assert occluded.info["occluded_from"] == T and occluded.images[T:].std() > 0  # the camera goes on


def test_worker_processes_give_the_same_results(runs, tr2):
    ckpt = runs / "mstnn-slow" / "model.pt"
    here = rollout(ckpt, tr2, occlude_from=86, workers=1)
    spawned = rollout(ckpt, tr2, occlude_from=86, workers=2)  # one trial per spawn worker
    assert [r.verdict for r in spawned] == [r.verdict for r in here]
    assert [r.spec for r in spawned] == tr2 and all(r.trial is None for r in spawned)


def test_make_batches_groups_and_spreads():
    specs = make_split("tr", 0, 5)
    tasks = [RolloutTask("a", s) for s in specs] + [RolloutTask("a", s, 51) for s in specs[:2]]
    jobs = make_batches(tasks, workers=2, batch_size=8)
    assert [idx for idx, _, _ in jobs] == [[0, 1, 2], [3, 4], [5], [6]]
    assert all(width == 8 for _, _, width in jobs)
    # past whole rounds of full batches the rest is shared out: 21 on 2 workers = 8 + 8 + 3 + 2
    jobs = make_batches([RolloutTask("a", specs[0])] * 21, workers=2, batch_size=8)
    assert [len(idx) for idx, _, _ in jobs] == [8, 8, 3, 2]
    assert [i for idx, _, _ in jobs for i in idx] == list(range(21))
    assert all(width == 8 for _, _, width in jobs)


def test_evaluate_writes_eval_json_md_and_recordings(runs):
    run = runs / "mstnn-slow"
    seen = []
    result = evaluate(run, "mstnn-slow", "tr,objxsub", trials=1, seed=0, workers=1, record=1,
                      on_progress=lambda done, total, r: seen.append((done, total)))  # fmt: skip
    assert seen == [(1, 2), (2, 2)]
    data = json.loads((run / "eval.json").read_text())
    assert [(r["split"], r["index"]) for r in data["per_trial"]] == [("tr", 0), ("objxsub", 0)]
    for r in data["per_trial"]:
        assert {"spec", "success", "confusion", "reason"} <= set(r)
        assert r["success"] is False and r["reason"] != "ok"  # an untrained net does not grasp (physics)
    agg = data["aggregated"]
    assert agg["tr"]["n"] == 1 and agg["tr"]["pc_success"] == 0.0 and "wall_seconds" in agg["tr"]
    assert data["paper"]["pc_success"]["tr"] == 98.5
    g = data["per_trial"][0]["spec"]["gesture"]
    assert agg["tr"]["by_gesture"] == {g: {"n": 1, "pc_success": 0.0, "pc_confusion": agg["tr"]["pc_confusion"]}}
    md = (run / "eval.md").read_text()
    assert "98.5" in md and "Table 2" in md and "| mstnn-slow (ours) |" in md and "by gesture" in md
    trial = read_trial(run / "rollouts" / "objxsub" / "trial_0000.mcap")
    assert trial.info["source"] == "network" and set(trial.activations) == {
        "V_F",
        "V_S",
        "PFC",
        "M_S",
        "M_F",
        "M_O",
    }
    assert (run / "rollouts" / "tr" / "trial_0000.png").stat().st_size > 0
    assert result["aggregated"]["overall"]["n"] == 2


def test_occlude_writes_json_and_png(runs):
    result = occlude([61], "all", runs, trials=1, seed=0, workers=1)
    data = json.loads((runs / "occlusion.json").read_text())
    assert data["conditions"] == ["mstnn-slow"] and set(data["skipped"]) == {
        "cnn-fast",
        "cnn-slow",
        "mstnn-fast",
    }
    assert data["pc_success"]["mstnn-slow"] == {"tr": {"61": 0.0}, "objxsub": {"61": 0.0}}
    assert [(r["split"], r["t"]) for r in data["per_trial"]] == [("tr", 61), ("objxsub", 61)]
    assert (runs / "occlusion.png").stat().st_size > 0 and len(result["files"]) == 2


class Interrupt(Exception):
    pass


def interrupt_after(n: int):
    """on_progress that stops the run after n rollouts (as Ctrl-C would)."""

    def progress(done, total, r):
        if done >= n:
            raise Interrupt

    return progress


def verdicts(result: dict) -> list[tuple]:
    return [(r["split"], r["index"], r["success"], r["reason"], r["target_lift_cm"]) for r in result["per_trial"]]


def test_interrupted_eval_resumes_from_its_journal(tmp_path, runs):
    run = tmp_path / "mstnn-slow"
    run.mkdir()
    (run / "model.pt").write_bytes((runs / "mstnn-slow" / "model.pt").read_bytes())
    fresh = evaluate(run, "mstnn-slow", "tr,objxsub", trials=2, workers=1)
    assert fresh["resumed"] == 0 and not (run / "eval.journal.jsonl").exists()
    (run / "eval.json").unlink()
    with pytest.raises(Interrupt):
        evaluate(run, "mstnn-slow", "tr,objxsub", trials=2, workers=1, on_progress=interrupt_after(3))
    assert not (run / "eval.json").exists()
    assert len(RolloutJournal(run / "eval.journal.jsonl")) == 3  # two TR, the first OBJxSUB
    with open(run / "eval.journal.jsonl", "a") as f:
        f.write('{"checkpoint": "torn')  # killed mid-write: ignored
    seen = []
    resumed = evaluate(run, "mstnn-slow", "tr,objxsub", trials=2, workers=1,
                       on_progress=lambda d, t, r: seen.append(r.seconds))  # fmt: skip
    assert resumed["resumed"] == 3 and seen[:3] == [0.0, 0.0, 0.0] and seen[3] > 0
    assert verdicts(resumed) == verdicts(fresh)
    assert not (run / "eval.journal.jsonl").exists()  # the result is written: the journal goes


def test_journal_is_keyed_by_the_checkpoint_contents(tmp_path):
    spec = make_split("tr", 0, 1)[0]
    ckpt = tmp_path / "model.pt"
    save_checkpoint(tmp_path, seed=0)
    journal = RolloutJournal(tmp_path / "j.jsonl")
    verdict = rollout(ckpt, [spec])[0].verdict
    journal.add(str(ckpt), 61, spec, verdict)
    again = RolloutJournal(tmp_path / "j.jsonl")
    assert again.get(str(ckpt), 61, spec) == verdict and again.resumed == 1
    assert again.get(str(ckpt), None, spec) is None  # another occlusion time
    assert again.get(str(ckpt), 61, make_split("tr", 0, 2)[1]) is None  # another configuration
    save_checkpoint(tmp_path, seed=1)  # retrained in place: the old verdicts do not apply
    assert RolloutJournal(tmp_path / "j.jsonl").get(str(ckpt), 61, spec) is None


def test_interrupted_occlusion_resumes(tmp_path, runs):
    run = tmp_path / "mstnn-slow"
    run.mkdir()
    (run / "model.pt").write_bytes((runs / "mstnn-slow" / "model.pt").read_bytes())
    with pytest.raises(Interrupt):
        occlude([61, 86], "mstnn-slow", tmp_path, trials=1, workers=1, run_dir=run,
                on_progress=interrupt_after(2))  # fmt: skip
    assert len(RolloutJournal(run / "occlusion.journal.jsonl")) == 2
    result = occlude([61, 86], "mstnn-slow", tmp_path, trials=1, workers=1, run_dir=run)
    assert result["resumed"] == 2 and len(result["per_trial"]) == 4
    assert not (run / "occlusion.journal.jsonl").exists()


def test_merge_combines_runs_occluded_apart(tmp_path, runs):
    a, b = tmp_path / "a", tmp_path / "b"
    (a).mkdir()
    (a / "model.pt").write_bytes((runs / "mstnn-slow" / "model.pt").read_bytes())
    save_checkpoint(b, "cnn-fast")
    ra = occlude([61], "mstnn-slow", tmp_path, trials=1, workers=1, run_dir=a)
    rb = occlude([61], "cnn-fast", tmp_path, trials=1, workers=1, run_dir=b)
    merged = merge_results([a, b / "occlusion.json"], tmp_path / "ab")
    assert merged["conditions"] == ["cnn-fast", "mstnn-slow"]  # the paper's order, not the arguments'
    assert merged["pc_success"] == {**ra["pc_success"], **rb["pc_success"]}
    assert len(merged["per_trial"]) == 4 and (tmp_path / "ab" / "occlusion.png").stat().st_size > 0
    on_disk = json.loads((tmp_path / "ab" / "occlusion.json").read_text())
    assert on_disk["merged_from"] == [str(a / "occlusion.json"), str(b / "occlusion.json")]
    with pytest.raises(VMDNNError, match="also in"):
        merge_results([a, a], tmp_path / "aa")
    # one condition's times occluded apart, on a copy of its checkpoint, join into one curve
    c = tmp_path / "c"
    c.mkdir()
    (c / "model.pt").write_bytes((a / "model.pt").read_bytes())
    rc = occlude([86], "mstnn-slow", tmp_path, trials=1, workers=1, run_dir=c)
    joined = merge_results([c, a], tmp_path / "ac")
    assert joined["times"] == [61, 86] and joined["conditions"] == ["mstnn-slow"]
    assert joined["pc_success"]["mstnn-slow"]["tr"] == {**ra["pc_success"]["mstnn-slow"]["tr"],
                                                        **rc["pc_success"]["mstnn-slow"]["tr"]}  # fmt: skip
    assert set(joined["aggregated"]["mstnn-slow"]["objxsub"]) == {"61", "86"}
    assert len(joined["per_trial"]) == 4
    with pytest.raises(VMDNNError, match="also in"):
        merge_results([a, c, c], tmp_path / "acc")
    save_checkpoint(c, "mstnn-slow", seed=1)  # other weights under the same name
    with pytest.raises(VMDNNError, match="not the weights"):
        merge_results([a, c], tmp_path / "ac")
    occlude([86], "cnn-fast", tmp_path, trials=1, workers=1, run_dir=b)
    with pytest.raises(VMDNNError, match="mstnn-slow lacks the occlusion times 86"):
        merge_results([a, b], tmp_path / "ab")
    one_line_error(["occlude", "--merge", str(a), "--merge", str(tmp_path / "none")], "no occlusion result")
    (b / "occlusion.json").write_text("{")
    one_line_error(["occlude", "--merge", str(a), "--merge", str(b)], "not readable JSON")


def test_checks():
    assert check_times(None) == (51, 55, 61, 66, 86) and check_times([86, 51, 86]) == (51, 86)
    for bad in ([0], [121]):
        with pytest.raises(VMDNNError, match="1..120"):
            check_times(bad)
    assert parse_splits("tr, OBJXSUB") == ("tr", "objxsub")
    with pytest.raises(VMDNNError, match="unknown split"):
        parse_splits("tr,test")


def one_line_error(args: list[str], needle: str) -> None:
    r = runner.invoke(app, args)
    assert r.exit_code != 0 and "Traceback" not in r.output, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], r.output


def test_cli_bad_inputs(runs, tmp_path):
    save_checkpoint(tmp_path / "cnn-fast", "cnn-fast")
    run = str(runs / "mstnn-slow")
    one_line_error(["eval", "-c", "mstnn-quick"], "unknown condition")
    one_line_error(["occlude", "-c", "mstnn-quick"], "unknown condition")
    one_line_error(["eval", "-c", "mstnn-slow", "--run", run, "--split", "tr,val"], "unknown split")
    one_line_error(["eval", "-c", "mstnn-slow", "--run", run, "--trials", "0"], "--trials")
    one_line_error(["occlude", "--t", "0", "--run", run, "-c", "mstnn-slow"], "1..120")
    one_line_error(["occlude", "--t", "51", "--t", "121", "--run", run, "-c", "mstnn-slow"], "1..120")
    one_line_error(["eval", "-c", "mstnn-slow", "--run", str(tmp_path / "cnn-fast")], "condition 'cnn-fast'")
    one_line_error(
        ["occlude", "-c", "mstnn-slow", "--run", str(tmp_path / "cnn-fast")], "condition 'cnn-fast'"
    )
    one_line_error(["eval", "-c", "mstnn-slow", "--run", str(tmp_path / "nothing")], "no checkpoint")
    one_line_error(["occlude", "--runs", str(tmp_path / "nothing")], "no checkpoint")
