"""On-policy (DAgger) trials: guided rollouts execute the blend; the files teach the tutor's plan."""

import numpy as np
from test_eval import save_checkpoint

from vmdnn_cli.collect import CollectConfig, collect
from vmdnn_cli.dataset import load_trials
from vmdnn_cli.on_policy import collect_on_policy
from vmdnn_cli.train_run import prepare_training
from vmdnn_cli.trial_log import read_trial


def test_on_policy_trials_keep_the_plan_and_train_beside_the_data(tmp_path):
    collect(CollectConfig(split="tr", trials=2, out=tmp_path / "data", workers=1))
    save_checkpoint(tmp_path / "run")  # an untrained network: its own commands are far off
    tutor = load_trials(tmp_path / "data" / "tr")
    near = collect_on_policy(tmp_path / "run", data=tmp_path / "data" / "tr", out=tmp_path / "near",
                             beta=0.999, workers=1)  # fmt: skip
    far = collect_on_policy(tmp_path / "run", data=tmp_path / "data" / "tr", beta=0.0, workers=1)
    assert near["written"] == far["written"] == 2
    for i, name in enumerate(tutor.names):
        a = read_trial(tmp_path / "near" / f"{name}_o1.mcap")
        b = read_trial(tmp_path / "run" / "onpolicy" / f"{name}_o1.mcap")
        for t in (a, b):  # the teaching signal is the tutor's plan, whoever drove
            np.testing.assert_allclose(t.commands, tutor.commands[i].numpy(), atol=1e-5)
            assert t.info["source"] == "network-on-policy"
        # almost the tutor driving: the arm goes where the tutor's did; the network alone: elsewhere
        near_gap = np.abs(a.state[:, :9] - tutor.state[i, :, :9].numpy()).max()
        far_gap = np.abs(b.state[:, :9] - tutor.state[i, :, :9].numpy()).max()
        assert near_gap < 3.0 and far_gap > 10.0, (near_gap, far_gap)
    assert near["network_success"] == 1.0  # the blended run succeeds like the tutor's
    job = prepare_training("mstnn-slow", data=tmp_path / "data" / "tr", out=tmp_path / "run", epochs=1,
                           pretrain_runs=tmp_path / "none", units="paper")  # fmt: skip (the run's size)
    assert job.alternates is not None and job.alternates[1].tolist() == [0, 1]  # <run>/onpolicy found
