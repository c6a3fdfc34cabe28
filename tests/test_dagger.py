"""DAgger rounds (`vmdnn dagger`): rollouts, more epochs, a state file that resumes and extends."""

import json

import pytest
from typer.testing import CliRunner

from vmdnn_cli.cli import app
from vmdnn_cli.collect import CollectConfig, collect
from vmdnn_cli.dagger import run_dagger
from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.train_config import DaggerConfig
from vmdnn_cli.train_run import prepare_training, run_training
from vmdnn_cli.training import load_checkpoint


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("dagger")
    collect(CollectConfig(split="tr", trials=2, out=root / "data", workers=1))
    job = prepare_training("cnn-fast", data=root / "data" / "tr", out=root / "run", epochs=2,
                           pretrain_runs=root / "none")  # fmt: skip
    run_training(job)
    return root


def test_rounds_collect_train_and_resume(trained):
    run, data = trained / "run", trained / "data" / "tr"
    cfg = DaggerConfig(rounds=2, epochs_per_round=1, beta_first=0.5, beta_later=0.0)
    state = run_dagger("cnn-fast", cfg, run_dir=run, data=data, workers=1, pretrain_runs=trained / "none")
    assert state["base_epoch"] == 2
    assert [r["round"] for r in state["rounds"]] == [1, 2]
    assert [r["beta"] for r in state["rounds"]] == [0.5, 0.0]
    assert [r["epoch"] for r in state["rounds"]] == [3, 4]
    assert all(
        r["trained"] and r["rollouts"] == 2 and 0 <= r["rollout_success"] <= 1 for r in state["rounds"]
    )
    assert state["rounds"][1]["alternates"] == 4  # rounds 1 and 2, two trials each
    assert load_checkpoint(run / "model.pt")["epoch"] == 4
    names = sorted(p.name for p in (run / "onpolicy").glob("*.mcap"))
    assert names == ["trial_0000_o1.mcap", "trial_0000_o2.mcap", "trial_0001_o1.mcap", "trial_0001_o2.mcap"]
    assert json.loads((run / "dagger.json").read_text()) == state
    # a rerun skips both rounds (no rollouts, no epochs); one more round extends the run
    stamp = (run / "onpolicy" / "trial_0000_o1.mcap").stat().st_mtime_ns
    seen = []
    again = run_dagger("cnn-fast", cfg, run_dir=run, data=data, workers=1, pretrain_runs=trained / "none",
                       on_progress=lambda *a: seen.append(a))  # fmt: skip
    assert again["rounds"] == state["rounds"] and not seen
    assert (run / "onpolicy" / "trial_0000_o1.mcap").stat().st_mtime_ns == stamp
    more = run_dagger("cnn-fast", DaggerConfig(rounds=3, epochs_per_round=1, beta_first=0.5, beta_later=0.0), run_dir=run,
                      data=data, workers=1, pretrain_runs=trained / "none")  # fmt: skip
    assert [r["epoch"] for r in more["rounds"]] == [3, 4, 5]
    # other settings than the finished rounds had: refused, nothing changed
    with pytest.raises(VMDNNError, match="epochs_per_round"):
        run_dagger("cnn-fast", DaggerConfig(rounds=4, epochs_per_round=2, beta_first=0.5, beta_later=0.0), run_dir=run, data=data,
                   workers=1)  # fmt: skip
    with pytest.raises(VMDNNError, match="not 'mstnn-slow'"):
        run_dagger("mstnn-slow", cfg, run_dir=run, data=data, workers=1)
    assert load_checkpoint(run / "model.pt")["epoch"] == 5


def test_bad_input_is_one_line(tmp_path, trained):
    runner = CliRunner()
    for args in (
        ["dagger", "-c", "mstnn-slow", "--run", str(tmp_path / "nothing")],  # no checkpoint
        ["dagger", "-c", "cnn-fast", "--run", str(trained / "run"), "--beta", "1.5"],
        ["dagger", "-c", "cnn-fast", "--run", str(trained / "run"), "--rounds", "-1"],
        ["dagger", "-c", "nope", "--run", str(trained / "run")],
    ):
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (args, result.output)
        assert "Traceback" not in result.output and len(result.output.strip().splitlines()) == 1, (
            result.output
        )
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "model.pt").write_bytes((trained / "run" / "model.pt").read_bytes())
    (tmp_path / "run" / "dagger.json").write_text("{not json")
    result = runner.invoke(app, ["dagger", "-c", "cnn-fast", "--run", str(tmp_path / "run")])
    assert result.exit_code == 2 and "not readable JSON" in result.output


def test_grasp_rollouts_join_the_rehearsal(tmp_path):
    """--grasps: the rehearsed grasps are rolled out too and become alternates of the rehearsal set."""
    data = tmp_path / "data"
    collect(CollectConfig(split="tr", trials=1, out=data, workers=1))
    collect(CollectConfig(split="pretrain", trials=2, out=data, workers=1))  # 2 grasps + 2 clips
    job = prepare_training("cnn-fast", data=data / "tr", out=tmp_path / "run", epochs=1,
                           pretrain_runs=tmp_path / "none")  # fmt: skip
    assert job.rehearsal is not None and len(job.rehearsal) == 2
    run_training(job)
    cfg = DaggerConfig(rounds=1, epochs_per_round=1, grasps=True)
    state = run_dagger("cnn-fast", cfg, run_dir=tmp_path / "run", data=data / "tr", workers=1,
                       pretrain_runs=tmp_path / "none")  # fmt: skip
    r = state["rounds"][0]
    assert r["rollouts"] == 1 and r["grasp_rollouts"] == 2 and 0 <= r["grasp_rollout_success"] <= 1
    names = sorted(p.name for p in (tmp_path / "run" / "onpolicy").glob("*.mcap"))
    assert names == ["grasp_0000_o1.mcap", "grasp_0001_o1.mcap", "trial_0000_o1.mcap"]
    assert r["alternates"] == 3
    # the grasp executions stand in for the rehearsal rows (after the one trial), the trial's for row 0
    again = prepare_training("cnn-fast", data=data / "tr", out=tmp_path / "run", epochs=3,
                             pretrain_runs=tmp_path / "none")  # fmt: skip
    assert sorted(again.alternates[1].tolist()) == [0, 1, 2]
    assert any("2 executions of 2 grasps" in n for n in again.notes)
