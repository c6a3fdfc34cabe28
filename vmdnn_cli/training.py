"""End-to-end BPTT training of the VMDNN and pretraining of its visual pathway (paper §III-F).

    >>> from vmdnn_cli.training import train
    >>> result = train(model, images, targets, TrainConfig(), "runs/mstnn-slow", on_epoch=print)

`images` is a uint8 tensor (N, T, 48, 64) (grayscale as the V_I layer got it; converted to [-1, 1]
per batch as x / 127.5 - 1), `targets` the teaching softmax (N, T, 11, 10) (`encoding.encode` of the
11 analog commands; an (N, T, 11) tensor of analog values is encoded here). Loss (eq. 5): KL(teaching
softmax || output) summed over steps and groups, averaged over the trials of a batch.

`out_dir` receives `model.pt` (a plain dict: model, optimizer, config, train_config, condition,
epoch, loss; written to a temporary file and renamed; with `TrainConfig.ema` "model" is the
weights' moving average and "train_model" the trained weights, which a resumed run goes on from),
`config.json`, and `log.jsonl` (one line per
epoch: epoch, loss, open-loop median errors of the joints in degrees and of grasp / foveation in
levels, seconds). A run finds its own checkpoint and resumes; a non-finite loss stops it with a
VMDNNError and leaves the last good checkpoint. Nothing is printed: progress goes to `on_epoch`.
`pretrain_vision` does the same for the gesture classifier (§III-F (a)), writing `vision.pt`.
"""

from __future__ import annotations

import json
import math
import os
import re
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from vmdnn_cli.augment import ScreenDonors, blind, jitter
from vmdnn_cli.channels import ARM_JOINTS, FOVEATION, GRASP, N_CHANNELS, N_JOINTS
from vmdnn_cli.encoding import N_REFS, decode, encode
from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.model import VISION_PREFIXES, VMDNN, GestureClassifier
from vmdnn_cli.model_config import config_from_dict
from vmdnn_cli.timeline import PHASES
from vmdnn_cli.train_config import TrainConfig

CHECKPOINT = "model.pt"
LOG = "log.jsonl"
VISION_CHECKPOINT = "vision.pt"
VISION_LOG = "vision_log.jsonl"


@dataclass
class TrainResult:
    checkpoint: Path  # the checkpoint written last
    epoch: int  # epochs completed in total (resumed ones included)
    loss: float  # mean per-trial loss of the last epoch (nan when no epoch ran)
    resumed_from: int | None  # epoch of the checkpoint this run continued, if any
    history: list[dict] = field(default_factory=list)  # this run's log records


# ---- pieces --------------------------------------------------------------------------------------


def param_groups(params: list[tuple[str, nn.Parameter]], weight_decay: float) -> list[dict]:
    """Weight decay on kernels and weights (eq. 6-7), none on biases (eq. 8)."""
    decay = [p for n, p in params if not n.endswith("bias")]
    no_decay = [p for n, p in params if n.endswith("bias")]
    return [
        {"params": decay, "weight_decay": weight_decay, "name": "kernels_and_weights"},
        {"params": no_decay, "weight_decay": 0.0, "name": "biases"},
    ]


def set_decay(groups: list[dict], cfg: TrainConfig) -> None:
    """cfg's decay on the kernels-and-weights group: the L2 gradient term (eq. 6-7), or with
    cfg.decoupled_decay AdamW's shrink by lr x decoupled_decay an update; none on biases (eq. 8)."""
    for group in groups:
        decay = group["name"] == "kernels_and_weights"
        group["weight_decay"] = (cfg.decoupled_decay or cfg.weight_decay) if decay else 0.0
        if cfg.optimizer == "adam":
            group["decoupled_weight_decay"] = decay and cfg.decoupled_decay > 0


def make_optimizer(params: list[tuple[str, nn.Parameter]], cfg: TrainConfig) -> torch.optim.Optimizer:
    groups = param_groups(params, cfg.weight_decay)
    set_decay(groups, cfg)
    if cfg.optimizer == "sgd":  # eq. 6-8: w <- w - eta (dE/dw + 0.0005 w)
        return torch.optim.SGD(groups, lr=cfg.lr)
    return torch.optim.Adam(groups, lr=cfg.lr)


def kl_loss(log_probs: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None = None) -> torch.Tensor:
    """Eq. 5: sum over steps and groups of KL(target || output), mean over the batch.

    `weight` (T, groups), if given, scales each step's and group's KL (TrainConfig.attend_weight)."""
    if weight is None:
        return F.kl_div(log_probs, target, reduction="sum") / log_probs.shape[0]
    kl = F.kl_div(log_probs, target, reduction="none").sum(-1)  # (B, T, groups)
    return (kl * weight).sum() / log_probs.shape[0]


NECK = slice(len(ARM_JOINTS), N_JOINTS)  # neck_pitch, neck_yaw


def loss_weight(cfg: TrainConfig, n_steps: int) -> torch.Tensor | None:
    """The (T, 11) KL weights of cfg: the neck channels at the attend and observe steps; None if all 1."""
    if cfg.attend_weight == 1:
        return None
    w = torch.ones(n_steps, N_CHANNELS)
    first, last = PHASES["attend"][0], PHASES["observe"][1]
    w[first - 1 : min(last, n_steps), NECK] = cfg.attend_weight
    return w


def to_float_images(images_u8: torch.Tensor, device: torch.device | str) -> torch.Tensor:
    """uint8 (B, T, H, W) -> float (B, T, 1, H, W) in [-1, 1] on `device`."""
    return images_u8.to(device).float().div_(127.5).sub_(1.0).unsqueeze(2)


def save_atomic(obj: dict, path: Path) -> None:
    """torch.save to a temporary file beside `path`, then rename it over `path`."""
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def write_json_atomic(obj: dict, path: Path) -> Path:
    """JSON to a temporary file beside `path`, then renamed over it; returns `path`."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2) + "\n")
    os.replace(tmp, path)
    return path


def load_checkpoint(path: str | Path) -> dict:
    """Read a checkpoint dict written by `train` / `pretrain_vision`; VMDNNError if missing or corrupt."""
    path = Path(path)
    if not path.is_file():
        raise VMDNNError(f"{path}: no checkpoint there")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unpickling failure means a bad file
        reason = re.sub(r"\x1b\[[0-9;]*m", "", str(e)).strip().split("\n")[0]  # torch's can span lines
        raise VMDNNError(f"{path}: not a readable checkpoint ({type(e).__name__}: {reason})") from None
    if not isinstance(ckpt, dict) or "model" not in ckpt or "config" not in ckpt:
        raise VMDNNError(f"{path}: not a vmdnn checkpoint (needs 'model' and 'config')")
    return ckpt


def load_model(path: str | Path) -> tuple[VMDNN, dict]:
    """Rebuild the VMDNN stored in a checkpoint (in eval mode) and return it with the checkpoint."""
    ckpt = load_checkpoint(path)
    model = VMDNN(config_from_dict(ckpt["config"]))
    model.load_state_dict(ckpt["model"])
    return model.eval(), ckpt


def cpu_cores() -> int:
    """The CPU cores this process may use (its affinity on Linux; elsewhere all cores)."""
    affinity = getattr(os, "sched_getaffinity", None)
    return len(affinity(0)) if affinity else os.cpu_count() or 1


def set_threads(cfg: TrainConfig) -> int:
    """Use cfg.num_threads CPU threads; 0: half the cores this process may use, 1 to 4.

    Half, because torch's thread pool collapses when its threads compete for cores with another
    busy process (measured on 2 shared cores: 2 threads 0.03 s a batch idle but 1.4 s beside another
    torch job; 1 thread 0.05 s either way), and the recurrent loop gains nothing from threads.
    """
    n = cfg.num_threads or max(1, min(4, cpu_cores() // 2))
    if torch.get_num_threads() != n:
        torch.set_num_threads(n)
    return n


def _check_inputs(images: torch.Tensor, n: int | None, what: str) -> None:
    if not isinstance(images, torch.Tensor) or images.dtype != torch.uint8 or images.dim() != 4:
        raise VMDNNError(f"{what}: images must be a uint8 tensor (N, T, H, W), got {_describe(images)}")
    if n is not None and images.shape[0] != n:
        raise VMDNNError(f"{what}: {images.shape[0]} image sequences but {n} targets / labels")
    if images.shape[0] == 0:
        raise VMDNNError(f"{what}: no trials to train on")


def _describe(x) -> str:
    return f"{x.dtype} {tuple(x.shape)}" if isinstance(x, torch.Tensor) else type(x).__name__


def _prepare_targets(targets: torch.Tensor, images: torch.Tensor) -> torch.Tensor:
    if not isinstance(targets, torch.Tensor):
        raise VMDNNError(f"train: targets must be a tensor, got {_describe(targets)}")
    if targets.dim() == 3 and targets.shape[-1] == N_CHANNELS:  # analog values -> teaching softmax
        targets = encode(targets.double()).float()
    if targets.dim() != 4 or tuple(targets.shape[2:]) != (N_CHANNELS, N_REFS):
        raise VMDNNError(f"train: targets must be (N, T, {N_CHANNELS}, {N_REFS}), got {_describe(targets)}")
    if tuple(targets.shape[:2]) != tuple(images.shape[:2]):
        raise VMDNNError(
            f"train: targets {tuple(targets.shape[:2])} and images {tuple(images.shape[:2])} differ in (N, T)"
        )
    return targets.float()


def _median(chunks: list[torch.Tensor]) -> float:
    return torch.cat([c.reshape(-1) for c in chunks]).median().item() if chunks else math.nan


FROZEN_PREFIXES = ("vf.", "vs.")  # TrainConfig.freeze_vision: the convolutional layers V_F and V_S


def _draw_generator(cfg: TrainConfig, idx: torch.Tensor, epoch: int) -> torch.Generator:
    """The generator of one batch's image jitter, seeded by the run's seed, the epoch and the batch."""
    return torch.Generator().manual_seed(cfg.seed * 15_485_863 + epoch * 32_452_843 + int(idx[0]) + 1)


def _alternate_picker(
    n: int, alternates: tuple[torch.Tensor, torch.Tensor] | None, images: torch.Tensor, cfg: TrainConfig
) -> Callable[[torch.Tensor, int], torch.Tensor]:
    """pick(idx, epoch) -> the batch's images, some replaced by an alternate (seeded by epoch and batch)."""
    if alternates is None or cfg.augment == 0:
        return lambda idx, epoch: images[idx]
    alt_images, base = alternates
    _check_inputs(alt_images, base.shape[0] if isinstance(base, torch.Tensor) else None, "train (alternates)")
    if tuple(alt_images.shape[1:]) != tuple(images.shape[1:]):
        raise VMDNNError(
            f"train: alternates {tuple(alt_images.shape[1:])} differ from images {tuple(images.shape[1:])}"
        )
    if base.min() < 0 or base.max() >= n:
        raise VMDNNError(f"train: alternates name trials outside 0..{n - 1}")
    options = [[] for _ in range(n)]
    for m, b in enumerate(base.tolist()):
        options[b].append(m)

    def pick(idx: torch.Tensor, epoch: int) -> torch.Tensor:
        g = torch.Generator().manual_seed(cfg.seed * 7_919 + epoch * 104_729 + int(idx[0]))
        draws = torch.rand(len(idx), generator=g).tolist()
        choice = torch.randint(0, 1 << 30, (len(idx),), generator=g).tolist()
        rows = []
        for j, u, c in zip(idx.tolist(), draws, choice):
            alts = options[j]
            rows.append(alt_images[alts[c % len(alts)]] if alts and u < cfg.augment else images[j])
        return torch.stack(rows)

    return pick


# ---- the epoch loop shared by both trainings -----------------------------------------------------


class WeightAverage:
    """Exponential moving average of a model's floating-point state (TrainConfig.ema; off at 0).

    The decay ramps up as min(ema, (1 + k) / (10 + k)) over the k-th update, so the average soon
    forgets the initial (pretrained) weights. A resumed run continues the average and its count
    from the checkpoint ("model" holds the average, "train_model" the trained weights).
    """

    def __init__(self, model: nn.Module, ema: float, ckpt: dict | None = None):
        self.model, self.ema = model, ema
        self.avg: dict[str, torch.Tensor] = {}
        self.updates = 0
        if ema <= 0:
            return
        averaged = ckpt is not None and "train_model" in ckpt  # a checkpoint that holds an average
        source = ckpt["model"] if averaged else model.state_dict()
        state = model.state_dict()  # tensors the optimizer updates in place: read once, kept
        keys = [k for k, v in state.items() if v.is_floating_point()]
        self.avg = {k: source[k].detach().to(state[k].device).clone() for k in keys}
        self._live = [state[k] for k in keys]
        self._avg = [self.avg[k] for k in keys]
        self.updates = int(ckpt.get("ema_updates", 0)) if averaged else 0

    @torch.no_grad()
    def update(self) -> None:
        if self.ema <= 0:
            return
        decay = min(self.ema, (1 + self.updates) / (10 + self.updates))
        torch._foreach_lerp_(self._avg, self._live, 1.0 - decay)
        self.updates += 1

    def averaged_state(self) -> dict:
        state = self.model.state_dict()
        return {k: self.avg.get(k, v).clone() for k, v in state.items()}

    def checkpoint_entries(self) -> dict:
        if self.ema <= 0:
            return {}
        return {"model": self.averaged_state(), "train_model": self.model.state_dict(), "ema_updates": self.updates}

    def load_into_model(self) -> None:
        if self.ema > 0:
            self.model.load_state_dict(self.averaged_state())


def epoch_order(
    n: int,
    repeats: torch.Tensor | None,
    seed: int,
    epoch: int,
    draw: tuple[int, int] | None = None,
    blocks: Sequence[tuple[int, int, int]] = (),
) -> torch.Tensor:
    """The trial indices one epoch draws, shuffled: each of the n once, or `repeats[i]` times
    (TrainConfig.tilted_repeat); with no repeats the same order as before the option existed.

    `draw` = (first, k): of the rows first..n-1 (the rehearsed trials) only k, drawn afresh each
    epoch, take part (TrainConfig.rehearse_draw); None or k >= n - first: all of them.
    `blocks`: more (start, stop, k) spans, each drawn the same way before `draw`'s (the layouts
    split's rows, TrainConfig.layouts_draw). With only `draw` the order is the one it always was."""
    g = torch.Generator().manual_seed(seed * 1_000_003 + epoch)
    rows = torch.arange(n) if repeats is None else torch.repeat_interleave(torch.arange(n), repeats)
    spans = [*blocks, *([(draw[0], n, draw[1])] if draw is not None else [])]
    spans = [(a, b, k) for a, b, k in spans if k < b - a]
    if spans:
        taking = torch.ones(n, dtype=torch.bool)
        for a, b, k in spans:
            taking[a:b] = False
            taking[a + torch.randperm(b - a, generator=g)[:k]] = True
        rows = rows[taking[rows]]
    return rows[torch.randperm(len(rows), generator=g)]


def _fit(
    *,
    net: nn.Module,
    model: VMDNN,
    named_params: list[tuple[str, nn.Parameter]],
    n_trials: int,
    batch_loss: Callable[[torch.Tensor, int], tuple[torch.Tensor, dict]],
    epoch_metrics: Callable[[list[dict]], dict],
    cfg: TrainConfig,
    out_dir: Path,
    ckpt_name: str,
    log_name: str,
    extra: Callable[[], dict],
    load_extra: Callable[[dict], None],
    resume: bool,
    on_epoch: Callable[[dict], None] | None,
    repeats: torch.Tensor | None = None,
    blocks: Sequence[tuple[int, int, int]] = (),
) -> TrainResult:
    out_dir.mkdir(parents=True, exist_ok=True)
    ckpt_path, log_path = out_dir / ckpt_name, out_dir / log_name
    optimizer = make_optimizer(named_params, cfg)
    start, resumed_from = 0, None
    if resume and ckpt_path.exists():
        ckpt = load_checkpoint(ckpt_path)
        if ckpt["config"] != asdict(model.cfg):
            raise VMDNNError(
                f"{ckpt_path}: written for another model config (condition '{ckpt.get('condition')}'); "
                f"use another --out or delete it to start over"
            )
        stored = ckpt.get("train_config", {}).get("optimizer")
        if stored != cfg.optimizer:
            raise VMDNNError(
                f"{ckpt_path}: written with optimizer '{stored}', not '{cfg.optimizer}'; use another --out"
            )
        frozen = bool(ckpt.get("train_config", {}).get("freeze_vision", False))
        if frozen != cfg.freeze_vision:
            raise VMDNNError(
                f"{ckpt_path}: written with freeze_vision {frozen}, not {cfg.freeze_vision}; use another --out"
            )
        model.load_state_dict(ckpt.get("train_model", ckpt["model"]))  # the trained, not the averaged
        load_extra(ckpt)
        try:
            optimizer.load_state_dict(ckpt["optimizer"])
        except ValueError:  # another set of trained parameters (e.g. --gesture-loss on / off)
            raise VMDNNError(
                f"{ckpt_path}: written with other trained parameters than this recipe's "
                "(--gesture-loss on / off); use another --out"
            ) from None
        set_decay(optimizer.param_groups, cfg)  # this run's decay wins over the stored one
        start = resumed_from = int(ckpt["epoch"])
    elif log_path.exists():
        log_path.unlink()  # a fresh run starts a fresh log
    if log_path.exists():  # drop records of epochs after the checkpoint: they are redone
        lines = [ln for ln in log_path.read_text().splitlines() if ln.strip()]
        kept_lines = [ln for ln in lines if json.loads(ln).get("epoch", 0) <= start]
        log_path.write_text("".join(ln + "\n" for ln in kept_lines))

    last_saved = resumed_from  # epoch of the checkpoint on disk that this run may fall back to
    ema = cfg.ema if net is model else 0.0  # the end-to-end model; a pretraining head is not averaged
    averaged = WeightAverage(model, ema, ckpt if resumed_from is not None else None)

    def kept() -> str:
        if last_saved is None:
            return "no checkpoint was written yet; try a lower learning rate"
        return (
            f"the last good checkpoint ({ckpt_path}, epoch {last_saved}) is kept; try a lower learning rate"
        )

    def checkpoint(epoch: int, loss: float) -> None:
        nonlocal last_saved
        for name, p in net.named_parameters():
            if not torch.isfinite(p).all():
                raise VMDNNError(
                    f"training diverged: parameter {name} is not finite at epoch {epoch}; {kept()}"
                )
        state = {
            "model": model.state_dict(),
            **averaged.checkpoint_entries(),  # with cfg.ema: "model" is the average, "train_model" the weights
            "optimizer": optimizer.state_dict(),
            "config": asdict(model.cfg),
            "train_config": cfg.to_dict(),
            "condition": model.cfg.condition,
            "epoch": epoch,
            "loss": loss,
            "torch_version": str(torch.__version__),
        }
        save_atomic({**state, **extra()}, ckpt_path)
        last_saved = epoch

    history: list[dict] = []
    params = [p for _, p in named_params]
    net.train()
    for epoch in range(start + 1, cfg.epochs + 1):
        t0 = time.perf_counter()
        for group in optimizer.param_groups:
            group["lr"] = cfg.lr_at(epoch)
        order = epoch_order(n_trials, repeats, cfg.seed, epoch, blocks=blocks)
        total, parts, norms = 0.0, [], []
        for i in range(0, len(order), cfg.batch_size):
            idx = order[i : i + cfg.batch_size]
            loss, part = batch_loss(idx, epoch)
            if not torch.isfinite(loss):
                raise VMDNNError(
                    f"training diverged: loss is {loss.item()} at epoch {epoch} "
                    f"(batch of trials {i}..{i + len(idx) - 1}); {kept()}"
                )
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            norm = nn.utils.get_total_norm([p.grad for p in params if p.grad is not None])
            norms.append(norm.item())  # before clipping: the log shows the spikes
            if cfg.grad_clip > 0:
                nn.utils.clip_grads_with_norm_(params, cfg.grad_clip, norm)
            optimizer.step()
            averaged.update()
            total += loss.item() * len(idx)
            parts.append(part)
        record = {"epoch": epoch, "loss": total / len(order), **epoch_metrics(parts), "lr": cfg.lr_at(epoch),
                  "drawn": len(order), "grad_norm": statistics.median(norms) if norms else math.nan, "grad_norm_max": max(norms, default=math.nan)}  # fmt: skip
        record["seconds"] = time.perf_counter() - t0
        with log_path.open("a") as f:
            f.write(json.dumps(record) + "\n")
        history.append(record)
        if epoch % cfg.checkpoint_every == 0 or epoch == cfg.epochs:
            checkpoint(epoch, record["loss"])
        if on_epoch is not None:
            on_epoch(record)
    averaged.load_into_model()  # the caller goes on with the weights the checkpoint's "model" holds
    last = history[-1] if history else {"epoch": start, "loss": math.nan}
    return TrainResult(ckpt_path, last["epoch"], last["loss"], resumed_from, history)


# ---- end-to-end training (§III-F) ----------------------------------------------------------------


def train(
    model: VMDNN,
    images: torch.Tensor,
    targets: torch.Tensor,
    cfg: TrainConfig,
    out_dir: str | Path,
    resume: bool = True,
    on_epoch: Callable[[dict], None] | None = None,
    alternates: tuple[torch.Tensor, torch.Tensor] | None = None,
    screens: ScreenDonors | None = None,
    repeats: torch.Tensor | None = None,
    rehearsed: int = 0,
    init: str | None = None,
    sources: dict | None = None,
    layouts: tuple[int, int] | None = None,
) -> TrainResult:
    """Train `model` end to end with BPTT on uint8 images (N, T, 48, 64) and teaching softmax (N, T, 11, 10).

    `alternates` = (images (M, T, 48, 64), base (M,)): other image sequences of trial base[m] with
    the same teaching signal (perturbed executions, perturb.py). Each time a trial is drawn, one of
    its alternates replaces its images with probability cfg.augment; an epoch costs the same.
    `screens`: other performances of each row's gesture, pasted with chance cfg.swap, and the
    screen's picture stretched by up to cfg.stretch and scaled by up to cfg.scale (augment.py).
    `repeats` (N,) int >= 1: how many times an epoch draws each row (None: once each).
    `rehearsed`: how many of the last rows are rehearsed trials, of which an epoch draws
    cfg.rehearse_draw when that is above 0.
    `layouts` = (start, stop): rows start..stop-1 are the layouts split's trials, of which an epoch
    draws cfg.layouts_draw when that is above 0.
    `init`: what the weights started from (a path, "scratch"), recorded in config.json.
    `sources`: the data folders the rows came from ({"data": ..., "layouts": ...}), recorded there too.
    """
    _check_inputs(images, targets.shape[0] if isinstance(targets, torch.Tensor) else None, "train")
    if not 0 <= rehearsed <= images.shape[0]:
        raise VMDNNError(f"train: rehearsed must be in 0..{images.shape[0]}, got {rehearsed}")
    if layouts is not None and not 0 <= layouts[0] <= layouts[1] <= images.shape[0] - rehearsed:
        raise VMDNNError(f"train: layouts rows {layouts} are not within the {images.shape[0] - rehearsed} trials")
    if repeats is not None and (repeats.shape != (images.shape[0],) or int(repeats.min()) < 1):
        raise VMDNNError(f"train: repeats must be ({images.shape[0]},) counts >= 1, got {_describe(repeats)}")
    targets = _prepare_targets(targets, images)
    pick = _alternate_picker(images.shape[0], alternates, images, cfg)
    set_threads(cfg)
    device = torch.device(cfg.device)
    model.to(device)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    config = {"condition": model.cfg.condition, "model": asdict(model.cfg), "train": cfg.to_dict()}
    if init is not None:  # what the weights started from, so that a resumed run still knows
        config["init"] = init
    if sources is not None:  # so that a resumed run can tell whether its data changed
        config["data"] = sources
    write_json_atomic(config, out_dir / "config.json")

    weight = loss_weight(cfg, images.shape[1])
    weight = None if weight is None else weight.to(device)
    reader = None  # pretraining (a)'s gesture classifier, kept on (cfg.gesture_loss)
    if cfg.gesture_loss > 0:
        if screens is None:
            raise VMDNNError("gesture_loss needs the screen donors (the pretrain gesture clips)")
        reader = GestureClassifier(model).to(device)
        gesture_phases, gesture_ids = screens.clips, screens.clip_gestures

    def gesture_loss(n: int, g: torch.Generator) -> tuple[torch.Tensor, dict]:
        """Cross-entropy of the gesture read from n gesture phases drawn from the donors, summed
        over their steps, averaged over the n (pretraining's objective, `pretrain_vision`)."""
        rows = torch.randint(0, gesture_phases.shape[0], (n,), generator=g)
        logits = reader(jitter(gesture_phases[rows], cfg.jitter, g, cfg.warp).to(device))  # (n, 50, 4)
        y = gesture_ids[rows].to(device)
        T = logits.shape[1]
        ce = F.cross_entropy(logits.reshape(n * T, -1), y.repeat_interleave(T), reduction="sum") / n
        return ce, {"gesture_ce": ce.detach().cpu().view(1), "gesture_ok": (logits[:, -1].argmax(-1) == y).cpu()}

    def batch_loss(idx: torch.Tensor, epoch: int) -> tuple[torch.Tensor, dict]:
        g = _draw_generator(cfg, idx, epoch)
        raw = pick(idx, epoch)  # (B, T, H, W) uint8
        if screens is not None and cfg.swap > 0:
            raw = screens.paste(raw, idx, cfg.swap, g)
        if screens is not None and cfg.stretch > 0:
            raw = screens.stretch(raw, idx, cfg.stretch, g)
        if screens is not None and cfg.scale > 0:
            raw = screens.scale(raw, idx, cfg.scale, g, cfg.scale_chance)
        x = jitter(raw, cfg.jitter, g, cfg.warp)  # (B, T, 1, H, W)
        if cfg.blind > 0:  # the input blanked from a step of the reach on (TrainConfig.blind)
            x = blind(x, cfg.blind, g)
        x = x.to(device)
        y = targets[idx].to(device)  # (B, T, 11, 10)
        noise = None
        if cfg.pfc_noise > 0:  # PFC's state kicked each step (TrainConfig.pfc_noise)
            noise = (cfg.pfc_noise * torch.randn(*x.shape[:2], model.cfg.pfc_units, generator=g)).to(device)
        log_probs = model(x, pfc_noise=noise)  # (B, T, 11, 10)
        with torch.no_grad():  # open-loop errors of the decoded outputs
            err = (decode(log_probs.exp()) - decode(y)).abs()  # (B, T, 11)
        errors = {"joint": err[..., :N_JOINTS], "grasp": err[..., GRASP], "foveation": err[..., FOVEATION]}
        loss, part = kl_loss(log_probs, y, weight), {k: v.cpu() for k, v in errors.items()}
        if reader is not None:
            ce, extra = gesture_loss(len(idx), g)
            loss, part = loss + cfg.gesture_loss * ce, {**part, **extra}
        return loss, part

    def epoch_metrics(parts: list[dict]) -> dict:
        metrics = {
            "joint_err_deg": _median([p["joint"] for p in parts]),
            "grasp_err": _median([p["grasp"] for p in parts]),
            "foveation_err": _median([p["foveation"] for p in parts]),
        }
        if reader is not None:  # the gesture reading: its loss and its accuracy at the phase's last step
            metrics["gesture_ce"] = torch.cat([p["gesture_ce"] for p in parts]).mean().item()
            metrics["gesture_acc"] = torch.cat([p["gesture_ok"] for p in parts]).float().mean().item()
        return metrics

    frozen = FROZEN_PREFIXES if cfg.freeze_vision else ()
    for name, p in model.named_parameters():  # no gradient below PFC when frozen: backward stops there
        p.requires_grad_(not name.startswith(frozen))
    return _fit(
        net=model,
        model=model,
        named_params=[(n, p) for n, p in model.named_parameters() if p.requires_grad]
        + ([] if reader is None else [(f"gesture_head.{n}", p) for n, p in reader.head.named_parameters()]),
        n_trials=images.shape[0],
        batch_loss=batch_loss,
        epoch_metrics=epoch_metrics,
        cfg=cfg,
        out_dir=out_dir,
        ckpt_name=CHECKPOINT,
        log_name=LOG,
        extra=lambda: {"kind": "vmdnn", **({} if reader is None else {"gesture_head": reader.head.state_dict()})},
        load_extra=lambda ckpt: None if reader is None else reader.head.load_state_dict(ckpt["gesture_head"]),
        resume=resume,
        on_epoch=on_epoch,
        repeats=repeats,
        blocks=[  # the layouts' span drawn before the rehearsal's: the rehearsal-only order as it always was
            *([(*layouts, cfg.layouts_draw)] if cfg.layouts_draw > 0 and layouts is not None else []),
            *([(images.shape[0] - rehearsed, images.shape[0], cfg.rehearse_draw)] if cfg.rehearse_draw > 0 and rehearsed else []),
        ],
    )


# ---- pretraining (a): the visual pathway as a gesture classifier (§III-F) -------------------------


def pretrain_vision(
    model: VMDNN,
    clips: torch.Tensor,
    labels: torch.Tensor,
    cfg: TrainConfig,
    out_dir: str | Path,
    resume: bool = True,
    on_epoch: Callable[[dict], None] | None = None,
) -> TrainResult:
    """Train V_F, V_S, the PFC kernel and a softmax head to classify gesture clips (N, T, 48, 64) uint8.

    `labels` (N,) are gesture indices 0..3. The loss is the cross-entropy (KL to the one-hot teaching
    signal) summed over the clip's steps, averaged over trials; the log reports the accuracy at the
    last step. Writes `vision.pt`: the model's state dict (copy its visual pathway into an end-to-end
    model with `model.load_vision(vmdnn, ckpt["model"])`) plus the head's, and `vision_log.jsonl`.
    """
    _check_inputs(clips, labels.shape[0] if isinstance(labels, torch.Tensor) else None, "pretrain")
    labels = labels.long()
    n_classes = model.cfg.n_gestures
    if labels.dim() != 1 or labels.min() < 0 or labels.max() >= n_classes:
        raise VMDNNError(f"pretrain: labels must be (N,) gesture indices 0..{n_classes - 1}")
    set_threads(cfg)
    device = torch.device(cfg.device)
    classifier = GestureClassifier(model).to(device)
    trained = tuple(f"model.{prefix}" for prefix in VISION_PREFIXES) + ("head.",)
    named = [(n, p) for n, p in classifier.named_parameters() if n.startswith(trained)]

    def batch_loss(idx: torch.Tensor, epoch: int) -> tuple[torch.Tensor, dict]:
        x = jitter(clips[idx], cfg.jitter, _draw_generator(cfg, idx, epoch), cfg.warp).to(device)
        logits = classifier(x)  # (B, T, 4)
        y = labels[idx].to(device)
        B, T = logits.shape[:2]
        loss = F.cross_entropy(logits.reshape(B * T, -1), y.repeat_interleave(T), reduction="sum") / B
        return loss, {"correct": (logits[:, -1].argmax(-1) == y).sum().item(), "n": B}

    def epoch_metrics(parts: list[dict]) -> dict:
        return {"accuracy": sum(p["correct"] for p in parts) / max(1, sum(p["n"] for p in parts))}

    return _fit(
        net=classifier,
        model=model,
        named_params=named,
        n_trials=clips.shape[0],
        batch_loss=batch_loss,
        epoch_metrics=epoch_metrics,
        cfg=cfg,
        out_dir=Path(out_dir),
        ckpt_name=VISION_CHECKPOINT,
        log_name=VISION_LOG,
        extra=lambda: {"kind": "vision", "head": classifier.head.state_dict()},
        load_extra=lambda ckpt: classifier.head.load_state_dict(ckpt["head"]),
        resume=resume,
        on_epoch=on_epoch,
    )
