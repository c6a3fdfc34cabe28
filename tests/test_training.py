"""Training: loss goes down, weight decay spares biases, checkpoints resume, a NaN stops the run."""

import json

import pytest
import torch

from vmdnn_cli.augment import ScreenDonors
from vmdnn_cli.encoding import encode
from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.model import VMDNN, load_vision
from vmdnn_cli.model_config import get_condition
from vmdnn_cli.train_config import TrainConfig, get_train_config
from vmdnn_cli.training import (
    WeightAverage,
    load_checkpoint,
    load_model,
    make_optimizer,
    param_groups,
    pretrain_vision,
    train,
)

N, T = 4, 10


def data(seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    imgs = torch.randint(0, 256, (N, T, 48, 64), generator=g, dtype=torch.uint8)
    low = torch.tensor([-90.0, 0, -30, 20, -50, -70, -15, -35, -45, 1, 1])
    high = torch.tensor([5.0, 150, 70, 100, 50, 20, 20, 20, 45, 10, 10])
    values = low + (high - low) * torch.rand(N, 1, 11, generator=g) * torch.linspace(0.2, 1, T)[:, None]
    return imgs, encode(values)  # (N, T, 48, 64) uint8, (N, T, 11, 10)


def small(**kw) -> TrainConfig:
    return TrainConfig(**{"epochs": 3, "batch_size": 2, "lr": 3e-3, "checkpoint_every": 1, **kw})


def model(seed: int = 0) -> VMDNN:
    torch.manual_seed(seed)
    return VMDNN(get_condition("mstnn-slow"))


def test_recipes():
    paper = get_train_config("paper")
    assert (paper.optimizer, paper.lr, paper.epochs, paper.batch_size, paper.weight_decay) == (
        "sgd",
        0.01,
        13_000,
        1,
        0.0005,
    )
    with pytest.raises(VMDNNError, match="unknown training recipe"):
        get_train_config("fast")


def test_loss_decreases(tmp_path):
    imgs, tgt = data()
    seen = []
    result = train(model(), imgs, tgt, small(epochs=8, lr=1e-2), tmp_path, resume=False, on_epoch=seen.append)
    assert seen == result.history and [r["epoch"] for r in seen] == list(range(1, 9))
    losses = [r["loss"] for r in result.history]
    assert losses[-1] < 0.7 * losses[0]
    record = json.loads((tmp_path / "log.jsonl").read_text().splitlines()[-1])
    assert set(record) >= {"epoch", "loss", "joint_err_deg", "grasp_err", "foveation_err", "seconds"}


def test_the_gradient_norm_is_logged_and_clipped(tmp_path):
    imgs, tgt = data()
    m = model()
    before = [p.detach().clone() for p in m.parameters()]
    cfg = small(epochs=1, optimizer="sgd", lr=1.0, weight_decay=0.0, grad_clip=1e-6)
    record = train(m, imgs, tgt, cfg, tmp_path, resume=False).history[-1]
    assert record["grad_norm_max"] >= record["grad_norm"] > 1e-3  # logged before clipping
    moved = torch.sqrt(sum(((p.detach() - b) ** 2).sum() for p, b in zip(m.parameters(), before)))
    assert 0 < moved <= 2 * 1e-6 * 1.01  # two updates of lr 1, each gradient clipped to norm 1e-6


def test_weight_decay_spares_biases(tmp_path):
    m = model()
    groups = param_groups(list(m.named_parameters()), 0.0005)
    decayed = {id(p) for p in groups[0]["params"]}
    for name, p in m.named_parameters():
        assert (id(p) in decayed) == (not name.endswith("bias")), name
    assert groups[0]["weight_decay"] == 0.0005 and groups[1]["weight_decay"] == 0.0
    # one SGD step on a loss with zero gradient: weights shrink by lr * 0.0005, biases stay
    opt = torch.optim.SGD(groups, lr=0.01)
    before = {n: p.detach().clone() for n, p in m.named_parameters()}
    (0.0 * sum(p.sum() for p in m.parameters())).backward()
    opt.step()
    for n, p in m.named_parameters():
        factor = 1.0 if n.endswith("bias") else 1 - 0.01 * 0.0005
        torch.testing.assert_close(p.detach(), before[n] * factor)


def test_decoupled_decay_shrinks_weights_by_lr_times_it_and_resumes_with_it(tmp_path):
    m = model()
    named = list(m.named_parameters())
    with pytest.raises(VMDNNError, match="needs the 'adam' optimizer"):
        TrainConfig(optimizer="sgd", decoupled_decay=0.03)
    with pytest.raises(VMDNNError, match="decoupled_decay must be in 0..1"):
        TrainConfig(decoupled_decay=-0.1)

    def zero_grad_step(opt):  # one update on a loss with zero gradient
        before = {n: p.detach().clone() for n, p in named}
        opt.zero_grad()
        (0.0 * sum(p.sum() for p in m.parameters())).backward()
        opt.step()
        return before

    # decoupled: every kernel and weight shrinks by exactly lr * 0.03, biases stay
    before = zero_grad_step(make_optimizer(named, TrainConfig(lr=2e-3, decoupled_decay=0.03)))
    for n, p in named:
        factor = 1.0 if n.endswith("bias") else 1 - 2e-3 * 0.03
        torch.testing.assert_close(p.detach(), before[n] * factor)
    # coupled (the default): Adam normalises the L2 term, so a weight moves by lr whatever its size
    before = zero_grad_step(make_optimizer(named, TrainConfig(lr=2e-3)))
    for n, p in named:
        if not n.endswith("bias"):
            big = before[n].abs() > 0.05  # where 0.0005 |w| is well above Adam's eps
            moved = (before[n] - p.detach())[big]
            torch.testing.assert_close(moved, 2e-3 * before[n].sign()[big], atol=1e-7, rtol=1e-3)

    # a run trained coupled and resumed decoupled trains on decoupled (and back)
    imgs, tgt = data()
    train(model(), imgs, tgt, small(epochs=1), tmp_path)
    seen = []
    real_step = torch.optim.Adam.step

    def spy(self, *a, **kw):
        seen.append([(g["name"], g["weight_decay"], g["decoupled_weight_decay"]) for g in self.param_groups])
        return real_step(self, *a, **kw)

    torch.optim.Adam.step = spy
    try:
        train(model(), imgs, tgt, small(epochs=2, decoupled_decay=0.05), tmp_path)
    finally:
        torch.optim.Adam.step = real_step
    assert seen and all(g == [("kernels_and_weights", 0.05, True), ("biases", 0.0, False)] for g in seen)
    assert load_checkpoint(tmp_path / "model.pt")["train_config"]["decoupled_decay"] == 0.05


def test_checkpoint_round_trip_and_resume(tmp_path):
    imgs, tgt = data()
    m = model()

    def interrupt_after_2(record):
        if record["epoch"] == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(m, imgs, tgt, small(epochs=4), tmp_path, on_epoch=interrupt_after_2)
    ckpt = load_checkpoint(tmp_path / "model.pt")
    assert ckpt["epoch"] == 2 and ckpt["condition"] == "mstnn-slow" and ckpt["config"]["tau_pfc"] == 150
    assert {"model", "optimizer", "train_config"} <= set(ckpt)
    loaded, _ = load_model(tmp_path / "model.pt")
    x = imgs[:1].float().div(127.5).sub(1).unsqueeze(2)
    torch.testing.assert_close(loaded(x), m.eval()(x))

    second = train(model(seed=1), imgs, tgt, small(epochs=4), tmp_path)  # a fresh model resumes
    assert second.resumed_from == 2 and [r["epoch"] for r in second.history] == [3, 4]
    assert load_checkpoint(tmp_path / "model.pt")["epoch"] == 4
    epochs = [json.loads(line)["epoch"] for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert epochs == [1, 2, 3, 4]

    # an uninterrupted 4-epoch run ends with the same parameters
    straight = model()
    train(straight, imgs, tgt, small(epochs=4), tmp_path / "straight")
    resumed, _ = load_model(tmp_path / "model.pt")
    for k, v in straight.state_dict().items():
        torch.testing.assert_close(resumed.state_dict()[k], v, atol=1e-5, rtol=1e-4)


def test_weight_average_follows_the_ramped_decay():
    lin = torch.nn.Linear(2, 1)
    w0 = lin.weight.detach().clone()
    avg = WeightAverage(lin, 0.5)
    with torch.no_grad():
        lin.weight.add_(1.0)
    avg.update()  # decay min(0.5, 1 / 10) = 0.1
    torch.testing.assert_close(avg.averaged_state()["weight"], w0 + 0.9)
    with torch.no_grad():
        lin.weight.add_(1.0)  # now w0 + 2
    avg.update()  # decay min(0.5, 2 / 11)
    d = 2 / 11
    torch.testing.assert_close(avg.averaged_state()["weight"], d * (w0 + 0.9) + (1 - d) * (w0 + 2))
    for _ in range(20):
        avg.update()  # the ramp is capped at 0.5: the average closes in on the weights
    torch.testing.assert_close(avg.averaged_state()["weight"], w0 + 2, atol=1e-4, rtol=0)
    assert WeightAverage(lin, 0.0).checkpoint_entries() == {}  # off: the checkpoint is as before


def test_weight_average_is_the_model_and_an_interrupted_run_resumes_it(tmp_path):
    imgs, tgt = data()
    plain = model()
    train(plain, imgs, tgt, small(epochs=4), tmp_path / "plain")
    assert "train_model" not in load_checkpoint(tmp_path / "plain" / "model.pt")

    averaged = model()
    result = train(averaged, imgs, tgt, small(epochs=4, ema=0.9), tmp_path / "ema")
    ckpt = load_checkpoint(tmp_path / "ema" / "model.pt")
    assert ckpt["ema_updates"] == 4 * (N // 2) and result.epoch == 4
    for k, v in plain.state_dict().items():  # the average does not change the training itself
        torch.testing.assert_close(ckpt["train_model"][k], v, atol=1e-5, rtol=1e-4)
    assert any(not torch.allclose(ckpt["model"][k], v) for k, v in ckpt["train_model"].items())
    for k, v in averaged.state_dict().items():  # the caller's model ends as the written average
        torch.testing.assert_close(v, ckpt["model"][k])

    def interrupt_after_2(record):
        if record["epoch"] == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(model(), imgs, tgt, small(epochs=4, ema=0.9), tmp_path / "cut", on_epoch=interrupt_after_2)
    assert load_checkpoint(tmp_path / "cut" / "model.pt")["ema_updates"] == 2 * (N // 2)
    train(model(seed=1), imgs, tgt, small(epochs=4, ema=0.9), tmp_path / "cut")
    resumed = load_checkpoint(tmp_path / "cut" / "model.pt")
    for key in ("model", "train_model"):
        for k, v in ckpt[key].items():
            torch.testing.assert_close(resumed[key][k], v, atol=1e-5, rtol=1e-4)
    with pytest.raises(VMDNNError, match="ema must be in 0..1"):
        TrainConfig(ema=1.0)


def test_gesture_loss_trains_the_gesture_reading(tmp_path):
    """With cfg.gesture_loss the drawn gesture phases are classified beside the trials' loss, and
    the reading is learned (a bright block in the quadrant the gesture names)."""
    imgs, tgt = data()
    clips = torch.full((8, T, 48, 64), 90, dtype=torch.uint8)
    labels = torch.arange(8) % 4
    for i, g in enumerate(labels.tolist()):
        r, c = divmod(g, 2)
        clips[i, 2:, r * 24 : r * 24 + 24, c * 32 : c * 32 + 32] = 230
    donors = ScreenDonors(clips, labels, labels[:N], rest_frame=clips[0, 0])
    torch.manual_seed(0)
    fast = VMDNN(get_condition("mstnn-fast"))  # PFC's tau 1: read within the 10 steps
    result = train(fast, imgs, tgt, small(epochs=12, lr=1e-2, gesture_loss=1.0, jitter=0.0), tmp_path,
                   resume=False, screens=donors)  # fmt: skip
    ce = [r["gesture_ce"] for r in result.history]
    assert ce[-1] < 0.5 * ce[0] and result.history[-1]["gesture_acc"] == 1.0, ce
    plain = train(model(), imgs, tgt, small(epochs=1), tmp_path / "plain", resume=False)
    assert "gesture_ce" not in plain.history[0]
    with pytest.raises(VMDNNError, match="gesture_loss needs the screen donors"):
        train(model(), imgs, tgt, small(epochs=1, gesture_loss=1.0), tmp_path / "none", resume=False)


def test_pfc_noise_is_drawn_per_batch_reproducibly_and_changes_the_training(tmp_path):
    imgs, tgt = data()
    noisy = [train(model(), imgs, tgt, small(epochs=2, pfc_noise=0.5), tmp_path / f"n{i}", resume=False)
             for i in range(2)]  # fmt: skip
    plain = train(model(), imgs, tgt, small(epochs=2), tmp_path / "plain", resume=False)
    assert [r["loss"] for r in noisy[0].history] == [r["loss"] for r in noisy[1].history]
    assert noisy[0].history[0]["loss"] != plain.history[0]["loss"]
    with pytest.raises(VMDNNError, match="pfc_noise must be >= 0"):
        TrainConfig(pfc_noise=-0.1)


def test_resume_refuses_another_condition(tmp_path):
    imgs, tgt = data()
    train(model(), imgs, tgt, small(epochs=1), tmp_path)
    with pytest.raises(VMDNNError, match="another model config"):
        train(VMDNN(get_condition("cnn-fast")), imgs, tgt, small(epochs=2), tmp_path)


def test_nan_stops_and_keeps_the_last_good_checkpoint(tmp_path):
    imgs, tgt = data()
    train(model(), imgs, tgt, small(epochs=2), tmp_path)
    bad = tgt.clone()
    bad[1, 3, 0, 0] = float("nan")
    with pytest.raises(VMDNNError, match="diverged: loss is nan at epoch 3.*last good checkpoint.*epoch 2"):
        train(model(), imgs, bad, small(epochs=5), tmp_path)
    loaded, ckpt = load_model(tmp_path / "model.pt")
    assert ckpt["epoch"] == 2
    assert all(torch.isfinite(p).all() for p in loaded.parameters())


def test_bad_inputs_are_user_errors(tmp_path):
    imgs, tgt = data()
    with pytest.raises(VMDNNError, match="uint8"):
        train(model(), imgs.float(), tgt, small(), tmp_path)
    with pytest.raises(VMDNNError, match="targets"):
        train(model(), imgs, tgt[:, :, :5], small(), tmp_path)


def test_pretrain_vision_learns_and_initialises_a_model(tmp_path):
    g = torch.Generator().manual_seed(0)
    labels = torch.tensor([0, 1, 2, 3, 0, 1, 2, 3])
    clips = torch.randint(0, 60, (8, 6, 48, 64), generator=g, dtype=torch.uint8)
    for k in range(4):  # a bright band whose place tells the gesture
        clips[labels == k, :, :, 16 * k : 16 * k + 16] += 180
    m = model()
    result = pretrain_vision(m, clips, labels, small(epochs=15, lr=1e-2, batch_size=4), tmp_path)
    assert result.history[-1]["loss"] < 0.5 * result.history[0]["loss"]
    ckpt = load_checkpoint(tmp_path / "vision.pt")
    assert ckpt["kind"] == "vision" and "head" in ckpt
    fresh = model(seed=3)
    load_vision(fresh, ckpt["model"])
    torch.testing.assert_close(fresh.vf.weight, m.vf.weight)


def test_attend_weight_scales_the_neck_at_steps_55_to_65():
    from vmdnn_cli.training import kl_loss, loss_weight

    assert loss_weight(TrainConfig(), 120) is None  # the paper's eq. 5
    w = loss_weight(TrainConfig(attend_weight=10), 120)
    assert w.shape == (120, 11)
    assert (w[54:65, 7:9] == 10).all() and w[53, 7] == 1 and w[65, 8] == 1  # steps 55..65, neck only
    assert w.sum() == 120 * 11 + 9 * 11 * 2
    g = torch.Generator().manual_seed(0)
    lp = torch.randn(2, 120, 11, 10, generator=g).log_softmax(-1)
    y = torch.randn(2, 120, 11, 10, generator=g).softmax(-1)
    kl = torch.nn.functional.kl_div(lp, y, reduction="none").sum(-1)  # (B, T, 11)
    assert torch.allclose(kl_loss(lp, y, torch.ones(120, 11)), kl_loss(lp, y))
    assert torch.allclose(kl_loss(lp, y, w), kl_loss(lp, y) + 9 * kl[:, 54:65, 7:9].sum() / 2)
    with pytest.raises(VMDNNError, match="attend_weight"):
        TrainConfig(attend_weight=0)
