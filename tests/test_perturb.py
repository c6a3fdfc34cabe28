"""Perturbed tutor trials: what the scene executes is off, what the network is taught is the plan."""

import numpy as np
import pytest
import torch

from vmdnn_cli.channels import FOVEATION, JOINTS, clip
from vmdnn_cli.collect import CollectConfig, collect
from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.perturb import (
    ATTEND,
    GAZE,
    GAZE_DELAY,
    MAX_OFFSET,
    Perturbation,
    draw_perturbation,
    smooth_noise,
)
from vmdnn_cli.train_config import TrainConfig
from vmdnn_cli.training import _alternate_picker
from vmdnn_cli.trial_log import read_trial

NECK_YAW = JOINTS.index("neck_yaw")


def ramp_plan(n=30):
    plan = np.zeros((n, 11))
    plan[:, 9:] = 5.0
    plan[10:, NECK_YAW] = 20.0  # a step of the neck at t = 10
    return plan


def test_lag_shifts_a_group_and_nothing_else():
    zero = np.zeros((30, 11))
    plan = ramp_plan()
    late = Perturbation({"neck": 2, "arm": 0, "grasp": 0, "foveation": 0}, zero).apply(plan)
    assert late[11, NECK_YAW] == 0.0 and late[12, NECK_YAW] == 20.0
    early = Perturbation({"neck": -1, "arm": 0, "grasp": 0, "foveation": 0}, zero).apply(plan)
    assert early[9, NECK_YAW] == 20.0 and early[8, NECK_YAW] == 0.0
    clipped = clip(plan)  # the executed commands stay inside the joint limits
    np.testing.assert_array_equal(np.delete(late, [7, 8], axis=1), np.delete(clipped, [7, 8], axis=1))


def test_offsets_are_smooth_bounded_and_seeded():
    x = smooth_noise(np.random.default_rng(1), 120, 11, 12.0)
    assert np.allclose(np.abs(x).max(axis=0), 1.0)
    assert np.abs(np.diff(x, axis=0)).max() < 0.5  # no jumps from step to step
    a, b = (draw_perturbation(np.random.default_rng(3), 120) for _ in range(2))
    np.testing.assert_array_equal(a.offsets, b.offsets)
    assert a.lags == b.lags
    assert (np.abs(a.offsets) <= MAX_OFFSET + 1e-9).all()
    executed = a.apply(np.full((120, 11), 5.0))
    assert executed[:, FOVEATION].min() >= 1.0  # clipped into the channel ranges


def test_gaze_delay_holds_the_head_then_turns_late():
    n, zero, still = 120, np.zeros((120, 11)), {"neck": 0, "arm": 0, "grasp": 0, "foveation": 0}
    plan = np.full((n, 11), 5.0)
    plan[:, :9] = np.linspace(-20, 20, n)[:, None]  # every joint moves each step
    plan = clip(plan)  # inside the joint limits, so apply()'s clip changes nothing
    out = Perturbation(still, zero, gaze_delay=4).apply(plan)
    rows = np.arange(n)
    hold = (rows >= ATTEND - 1) & (rows < ATTEND + 3)  # steps 55..58
    np.testing.assert_array_equal(out[hold][:, GAZE], np.repeat(plan[[ATTEND - 2]][:, GAZE], 4, axis=0))
    np.testing.assert_array_equal(out[ATTEND + 3 :, GAZE], plan[ATTEND - 1 : n - 4, GAZE])  # 4 late
    np.testing.assert_array_equal(out[: ATTEND - 1], plan[: ATTEND - 1])  # before attend: the plan
    arm = [i for i in range(11) if i not in GAZE]
    np.testing.assert_array_equal(out[:, arm], plan[:, arm])  # the arm and grasp keep the plan
    delays = [
        draw_perturbation(np.random.default_rng(s), n, gaze_delay_chance=0.5).gaze_delay for s in range(200)
    ]
    assert 60 < sum(d == 0 for d in delays) < 140  # about half have one
    assert {d for d in delays if d} <= set(range(GAZE_DELAY[0], GAZE_DELAY[1] + 1))
    assert not any(
        draw_perturbation(np.random.default_rng(s), n).gaze_delay for s in range(50)
    )  # off by default
    a, b = (
        draw_perturbation(np.random.default_rng(9), n),
        draw_perturbation(np.random.default_rng(9), n, gaze_delay_chance=1),
    )
    np.testing.assert_array_equal(a.offsets, b.offsets)  # the chance changes nothing else
    assert a.lags == b.lags and b.gaze_delay > 0


def test_perturbed_collection_keeps_the_plan_as_teaching_signal(tmp_path):
    clean = collect(CollectConfig(split="tr", trials=1, out=tmp_path, workers=1))
    pert = collect(CollectConfig(split="tr", trials=1, out=tmp_path, workers=1, perturbed=2, gaze_delay=0.5))
    assert pert.folder == tmp_path / "tr-perturbed" and pert.written == 2
    base = read_trial(clean.folder / "trial_0000.mcap")
    variants = [read_trial(pert.folder / f"trial_0000_p{k}.mcap") for k in (1, 2)]
    for v in variants:
        np.testing.assert_allclose(v.commands, base.commands, atol=1e-5)  # taught: the clean plan
        assert v.spec == base.spec and v.info["source"] == "tutor-perturbed"
        assert np.abs(v.state[:, :9] - base.state[:, :9]).max() > 0.5  # executed: something else
        assert np.abs(v.images.astype(int) - base.images).mean() > 0.5  # ... and so seen differently
    assert np.abs(variants[0].images.astype(int) - variants[1].images).mean() > 0.1
    delays = [v.info["perturbation"]["gaze_delay"] for v in variants]
    assert any(delays)  # this seed draws one (variant 1: 4 steps)
    for v, delay in zip(variants, delays):  # a late gaze leaves the table centre in view: no turn yet
        if delay:
            neck = v.state[ATTEND - 1 : ATTEND - 1 + delay, 7:9]
            assert (
                np.ptp(neck, axis=0).max()
                < np.ptp(base.state[ATTEND - 1 : ATTEND - 1 + delay, 7:9], axis=0).max()
            )
    again = collect(CollectConfig(split="tr", trials=1, out=tmp_path, workers=1, perturbed=2))
    with pytest.raises(VMDNNError, match="--gaze-delay"):
        collect(CollectConfig(split="tr", trials=1, out=tmp_path, gaze_delay=0.5))  # without --perturbed
    with pytest.raises(VMDNNError, match="--gaze-delay"):
        collect(CollectConfig(split="tr", trials=1, out=tmp_path, perturbed=1, gaze_delay=2.0))
    assert (again.written, again.skipped) == (0, 2)


def test_alternate_picker_draws_alternates_with_the_chance_asked():
    images = torch.zeros(4, 3, 48, 64, dtype=torch.uint8)
    alt = torch.full((2, 3, 48, 64), 7, dtype=torch.uint8)
    base = torch.tensor([1, 1])
    idx = torch.arange(4)
    never = _alternate_picker(4, (alt, base), images, TrainConfig(augment=0.0))(idx, 1)
    assert never.eq(0).all()
    always = _alternate_picker(4, (alt, base), images, TrainConfig(augment=1.0))(idx, 1)
    assert always[1].eq(7).all() and always[[0, 2, 3]].eq(0).all()  # only trial 1 has alternates
    half = _alternate_picker(4, (alt, base), images, TrainConfig(augment=0.5))
    used = sum(bool(half(torch.tensor([1]), e)[0].eq(7).all()) for e in range(1, 201))
    assert 70 < used < 130
    with pytest.raises(VMDNNError, match="outside"):
        _alternate_picker(4, (alt, torch.tensor([0, 4])), images, TrainConfig())
