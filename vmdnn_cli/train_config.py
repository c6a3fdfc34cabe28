"""Training settings (paper §III-F, §IV-B): the paper's recipe and the faster default, as named configs.

    >>> from vmdnn_cli.train_config import TrainConfig, get_train_config
    >>> cfg = get_train_config("paper")          # SGD, eta 0.01, 13,000 epochs, one trial per update
    >>> cfg = TrainConfig(epochs=100)            # the default recipe, shorter

The default departs from the paper to fit a laptop CPU: mini-batches of 10 trials, Adam with a
cosine-decayed learning rate (2e-3 -> 2e-4) over 1,000 epochs instead of per-trial SGD at a
constant 0.01 over 13,000. The objective is the paper's (eq. 5-8): KL summed over steps and groups
plus the 0.0005 L2 term on kernels and weights, not biases (Adam's coupled weight decay adds exactly
that gradient term). On top of the paper's data the default trains the layouts split's 200
two-object trials at random placements and the pretrain split's 99 grasp trials beside TR, and
augments the screen (the gesture re-timed and re-lit, another performance of it pasted on half the
drawn trials, the picture scaled by up to 12 % on half of them); none of that is in the paper
(docs/training.md says why each is there and what it was measured to do). The network it trains
has four times the paper's units (model_config.DEFAULT_UNITS).
Measured on a 2-core CPU (AMD EPYC; mstnn-slow, 400 trials + 99 rehearsed, 50 updates an epoch):
3.36 s an epoch with 2 torch threads alone, 61 min for the 1,000; 4.43 s with 1 thread beside
another training (79 min; see `training.set_threads`). The paper's recipe makes 200 updates an
epoch at its units (3.8 s here without the augmentation: about 14 hours for 13,000 epochs).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

from vmdnn_cli.errors import VMDNNError

TILTED = 30.0  # degrees: a tutor grasp that pitched the fingers this much or more counts as tilted


@dataclass(frozen=True)
class TrainConfig:
    optimizer: str = "adam"
    """'adam' (default; mini-batches) or 'sgd' (the paper's eq. 6-8)."""
    lr: float = 2e-3
    """Learning rate; the paper's eta is 0.01 with SGD (§IV-B)."""
    lr_schedule: str = "cosine"
    """'constant' (the paper) or 'cosine': lr falls from lr to lr / 10 over the epochs."""
    epochs: int = 1000
    """Passes over the training trials; the paper trains 13,000 (§IV-B). 1,000 with the default's
    four times the paper's units and the layouts split beside TR (the forty-second session's runs,
    docs/training.md); 2,000 from the twenty-ninth session to the forty-third, at the paper's units
    on TR alone, where 1,000 fitted TR as well but generalized less with the screen scale on."""
    batch_size: int = 10
    """Trials per update; the paper updates after every trial (§III-F), i.e. 1."""
    weight_decay: float = 0.0005
    """L2 rate on kernels and weights, not biases (eq. 6-8)."""
    decoupled_decay: float = 0.0
    """With 'adam': decoupled weight decay (AdamW, Loshchilov & Hutter 2019) on kernels and weights
    in place of the L2 gradient term above: every update shrinks them by lr x decoupled_decay. The
    paper's per-trial SGD shrinks them by eta x 0.0005 = 5e-6 a trial (1e-3 an epoch of 200
    trials); Adam divides the L2 term by the gradient's running RMS like the rest of the gradient,
    which leaves it far weaker than that (docs/training.md measures how much); 0.03 gives about the
    paper's shrink per epoch under the default's cosine learning rate (not in the paper; an
    experiment, 0: off)."""
    grad_clip: float = 0.0
    """Clip the gradient's global norm to this (0: off, as in the paper)."""
    checkpoint_every: int = 50
    """Write model.pt every this many epochs (and at the end)."""
    augment: float = 0.5
    """Chance that a drawn trial's images are replaced by one of its perturbed executions, when the
    data has them (`vmdnn collect --perturbed`; not in the paper, see docs/training.md)."""
    jitter: float = 1.0
    """Strength (0..1) of the image augmentation `augment.jitter`: each drawn trial's gesture is
    replayed up to 6 steps later and 30 % slower or faster, with its contrast and brightness changed
    (not in the paper, see docs/training.md; 0: off)."""
    warp: float = 0.0
    """Time warp (0..1) of each drawn trial's gesture phase beside the jitter: its time axis bent by
    an exponent in [1 / (1 + warp), 1 + warp], so a performance lingers at its start and hurries its
    end or the reverse (`augment.time_indices`; not in the paper, see docs/training.md; 0: off)."""
    swap: float = 0.5
    """Chance that a drawn trial's screen during the gesture phase shows another performance of its
    gesture (a pretrain clip or another TR trial's, any training subject; `augment.ScreenDonors`),
    when the pretrain gesture clips are found (not in the paper, see docs/training.md; 0: off)."""
    stretch: float = 0.0
    """Largest relative change (0..0.5) of the width and the height of the screen's picture during
    the gesture phase, drawn apart for each drawn trial (`augment.ScreenDonors.stretch`, needs the
    pretrain gesture clips like `swap`; not in the paper, see docs/training.md; 0: off)."""
    scale: float = 0.12
    """Largest relative change (0..0.5) of the screen picture's size during the gesture phase, one
    factor for its width and height drawn in 1 +- scale for each drawn trial, about the figure's
    base (`augment.ScreenDonors.scale`: a taller or shorter person, proportions kept; needs the
    pretrain gesture clips like `swap`; not in the paper, see docs/training.md; 0: off). The
    default 0.12 covers the novel subject, drawn about a tenth shorter than any training subject
    (docs/evaluation.md, item 22)."""
    scale_chance: float = 0.5
    """Chance (0..1) that a drawn trial's screen is scaled when `scale` > 0; the others keep the
    recorded size, so the training subjects are seen at their own heights too (see
    docs/training.md; 1: every drawn trial, the sixteenth session's `--scale`)."""
    tilted_repeat: int = 1
    """How many times an epoch draws each trial whose tutor grasp pitched the fingers by
    `TILTED` degrees or more (the plan's `tilt` in the trial's info; few of them: 30 of 200 TR
    configurations, where closed-loop success falls to 63-72 %, docs/training.md). 1: once, like
    every other trial; an experiment, not in the paper."""
    rehearse: bool = True
    """Train the pretrain split's single-object grasp trials beside the trials, when they are found
    (`<data>/../pretrain`; not in the paper, see docs/training.md)."""
    layouts: bool = True
    """Train the layouts split's two-object trials (random placements, training subjects) beside the
    trials, when they are found (`<data>/../layouts`, `vmdnn collect --split layouts`; not in the
    paper, which trains TR's 5 pair locations alone: docs/training.md, docs/departures.md)."""
    layouts_draw: int = 0
    """How many of the layouts split's trials an epoch draws, a fresh random subset each epoch
    (0: all), so a larger layouts folder keeps TR's share of an epoch; not in the paper (docs/training.md)."""
    rehearse_draw: int = 0
    """How many of the rehearsed trials an epoch draws, a fresh random subset each epoch, so a
    large rehearsal folder (the cued split's 400 grasps) costs an epoch what the pretrain split's
    99 do (an experiment, see docs/training.md; 0: every rehearsed trial, every epoch)."""
    freeze_vision: bool = False
    """Keep V_F and V_S at their initial (pretrained) weights; PFC's kernel over V_S still learns
    (not in the paper, see docs/training.md)."""
    attend_weight: float = 1.0
    """Weight of the neck channels' KL at the attend and observe steps (55-65), where the head must
    turn to the target before the tutor's images give it away; 1 is the paper's eq. 5 (see
    docs/training.md)."""
    gesture_loss: float = 0.0
    """Weight of pretraining (a)'s objective kept on during end-to-end training: V_F, V_S and PFC's
    kernel (without recurrence) with a softmax head tell the gesture of a gesture phase drawn from
    the screen donors (the pretrain clips and the trials' own, re-timed and re-lit like the trials;
    `training.train`), cross-entropy summed over its 50 steps, added to each batch's loss times
    this weight. Needs the pretrain gesture clips like `swap` (not in the paper, see
    docs/training.md; 0: off)."""
    ema: float = 0.0
    """Decay (per update) of an exponential moving average of the weights, written as the run's
    model (the trained weights are kept beside it for resuming); 0.999 averages over about the last
    1,000 updates, some 33 epochs of the default (Polyak averaging; not in the paper, see
    docs/training.md; 0: off, the last update's weights)."""
    pfc_noise: float = 0.0
    """Std of Gaussian noise added to PFC's internal state u at every training step (drawn per
    trial and step from the batch's generator; never in rollouts). With PFC's time constant of 150
    the per-step kicks add up to a slowly drifting offset of about pfc_noise * sqrt(tau / 2) per unit,
    so the motor layers learn to reach from a PFC state a little off the trained ones, as a novel
    subject's gesture leaves it (not in the paper, see docs/training.md; 0: off)."""
    blind: float = 0.0
    """Chance (0..1) that a drawn trial's network input is blanked (zeros, as `vmdnn occlude` does)
    from a step drawn uniformly in `BLIND_FROM` to the trial's end, the teaching signal kept: the
    reach learnt from what the network held before, not from the tutor's arm in view, which closed
    loop never shows it (`augment.blind`; not in the paper, see docs/training.md; 0: off)."""
    seed: int = 0
    """Seed of the order in which trials are drawn (the caller seeds the model's initialisation)."""
    num_threads: int = 0
    """torch CPU threads; 0: half the cores this process may use, 1 to 4 (see training.set_threads)."""
    device: str = "cpu"
    """torch device for the model and batches ('cpu', 'cuda'); the data set stays in CPU memory."""

    def __post_init__(self) -> None:
        if self.optimizer not in ("adam", "sgd"):
            raise VMDNNError(f"train config: optimizer must be 'adam' or 'sgd', got '{self.optimizer}'")
        for name in ("epochs", "batch_size", "checkpoint_every", "tilted_repeat"):
            if getattr(self, name) < 1:
                raise VMDNNError(f"train config: {name} must be >= 1, got {getattr(self, name)}")
        if self.lr_schedule not in ("constant", "cosine"):
            raise VMDNNError(
                f"train config: lr_schedule must be 'constant' or 'cosine', got '{self.lr_schedule}'"
            )
        if not self.lr > 0:
            raise VMDNNError(f"train config: lr must be > 0, got {self.lr}")
        if not self.attend_weight > 0:
            raise VMDNNError(f"train config: attend_weight must be > 0, got {self.attend_weight}")
        for name in ("augment", "jitter", "swap", "warp", "scale_chance", "blind"):
            if not 0 <= getattr(self, name) <= 1:
                raise VMDNNError(f"train config: {name} must be in 0..1, got {getattr(self, name)}")
        if self.gesture_loss < 0:
            raise VMDNNError(f"train config: gesture_loss must be >= 0, got {self.gesture_loss}")
        if self.pfc_noise < 0:
            raise VMDNNError(f"train config: pfc_noise must be >= 0, got {self.pfc_noise}")
        if not 0 <= self.ema < 1:
            raise VMDNNError(f"train config: ema must be in 0..1 (below 1), got {self.ema}")
        for name in ("stretch", "scale"):
            if not 0 <= getattr(self, name) <= 0.5:
                raise VMDNNError(f"train config: {name} must be in 0..0.5, got {getattr(self, name)}")
        if self.weight_decay < 0 or self.grad_clip < 0 or self.num_threads < 0:
            raise VMDNNError("train config: weight_decay, grad_clip and num_threads must be >= 0")
        if not 0 <= self.decoupled_decay < 1:
            raise VMDNNError(f"train config: decoupled_decay must be in 0..1 (below 1), got {self.decoupled_decay}")
        if self.decoupled_decay > 0 and self.optimizer != "adam":
            raise VMDNNError("train config: decoupled_decay needs the 'adam' optimizer")
        for name in ("rehearse_draw", "layouts_draw"):
            if getattr(self, name) < 0:
                raise VMDNNError(f"train config: {name} must be >= 0, got {getattr(self, name)}")

    def lr_at(self, epoch: int) -> float:
        """Learning rate of epoch 1..epochs."""
        if self.lr_schedule == "constant" or self.epochs == 1:
            return self.lr
        progress = (min(epoch, self.epochs) - 1) / (self.epochs - 1)
        return self.lr * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * progress)))

    def to_dict(self) -> dict:
        return asdict(self)


TRAIN_CONFIGS: dict[str, TrainConfig] = {
    "default": TrainConfig(),
    # §III-F / §IV-B: SGD with eta = 0.01, an update per trial, 13,000 epochs, weight decay 0.0005
    "paper": TrainConfig(
        optimizer="sgd",
        lr=0.01,
        lr_schedule="constant",
        epochs=13_000,
        batch_size=1,
        checkpoint_every=100,
        augment=0.0,
        jitter=0.0,
        swap=0.0,
        scale=0.0,
        scale_chance=1.0,
        rehearse=False,
        layouts=False,
    ),
}


@dataclass(frozen=True)
class DaggerConfig:
    """DAgger rounds after the default training (Ross et al. 2011; not in the paper, docs/training.md).

    Each round the network drives the TR configurations closed loop, its images are saved with the
    tutor's plan as the teaching signal, and training goes on for `epochs_per_round` more epochs.
    """

    rounds: int = 3
    """Rounds after `vmdnn train` (measured, docs/evaluation.md: mstnn-slow TR 22.0 -> 26.0 -> 33.5
    -> 40.0 % over three rounds at beta 0.3)."""
    epochs_per_round: int = 300
    """Further epochs of the default recipe after each round's rollouts."""
    beta_first: float = 0.3
    """Round 1: the scene executes beta * tutor's plan + (1 - beta) * network (DAgger's mixture)."""
    beta_later: float = 0.3
    """Rounds 2..: the same mixture. 0 (the network alone, Ross et al.'s beta_i = 1[i = 1]) was
    measured too and did not help (docs/evaluation.md); with 0 a round's rollout success is the
    closed-loop TR success of the previous round's network."""
    grasps: bool = False
    """Also roll out the rehearsed single-object grasps (the run's `--rehearse` folder) each round,
    so that the network is taught the tutor's plan from its own views at their random placements
    too, not only at TR's 5 pair locations (an experiment, docs/evaluation.md)."""

    def __post_init__(self) -> None:
        if self.rounds < 0 or self.epochs_per_round < 1:
            raise VMDNNError(
                f"dagger: rounds must be >= 0 and epochs per round >= 1, got {self.rounds}, {self.epochs_per_round}"
            )
        for b in (self.beta_first, self.beta_later):
            if not 0 <= b < 1:
                raise VMDNNError(f"dagger: beta must be in [0, 1), got {b}")

    def beta(self, round_: int) -> float:
        return self.beta_first if round_ == 1 else self.beta_later

    def to_dict(self) -> dict:
        return asdict(self)


def get_train_config(name: str = "default", **overrides) -> TrainConfig:
    """A named training recipe ('default' or 'paper'); `overrides` replace fields (e.g. epochs=10)."""
    if name not in TRAIN_CONFIGS:
        raise VMDNNError(f"unknown training recipe '{name}'; choose one of {', '.join(TRAIN_CONFIGS)}")
    return replace(TRAIN_CONFIGS[name], **overrides)
