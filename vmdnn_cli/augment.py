"""Image augmentation of training sequences: a new performance of the same gesture on each draw.

Not in the paper (docs/training.md, "Image jitter"). The novel subject `n1` starts later, moves
slower and wears a darker shirt than any training subject (subjects.py); a network fitted to 7
subjects' 198 trials reads its gestures worse than theirs (docs/evaluation.md). `jitter` varies the
gesture phase the way people vary, without changing what the trial teaches:

- time: the gesture-phase frames (steps 1-50, head and arms at home, so the teaching signal there
  does not depend on them) are replayed later or earlier by a few steps and slower or faster; frames
  before the first show the first (the rest pose), frames past the phase's end are dropped;
- light: a per-trial contrast and brightness change of the whole sequence.

Every draw is seeded by the caller's generator, so an epoch is reproducible.

    >>> x = torch.zeros(2, 120, 48, 64, dtype=torch.uint8)
    >>> jitter(x, 1.0, torch.Generator().manual_seed(0)).shape   # the model's input: float in [-1, 1]
    torch.Size([2, 120, 1, 48, 64])
"""

from __future__ import annotations

import torch

from vmdnn_cli.timeline import PHASES

GESTURE_STEPS = PHASES["gesture"][1]  # 50
MAX_DELAY = 6  # steps a gesture may start later at strength 1 (n1 starts 2-9 steps after s1..s7)
MAX_LEAD = 2  # steps earlier
MAX_STRETCH = 0.3  # relative pace change at strength 1 (slower up to x1.3, faster down to x0.77)
MAX_CONTRAST = 0.25
MAX_BRIGHTNESS = 20.0  # intensity levels of 255


def _uniform(n: int, lo: float, hi: float, g: torch.Generator) -> torch.Tensor:
    return lo + (hi - lo) * torch.rand(n, generator=g)


def time_indices(n: int, n_steps: int, strength: float, g: torch.Generator) -> torch.Tensor:
    """(n, n_steps) source step of every step: the gesture phase delayed and stretched, the rest kept."""
    steps = torch.arange(n_steps, dtype=torch.float32).expand(n, n_steps)
    delay = torch.round(_uniform(n, -MAX_LEAD * strength, MAX_DELAY * strength, g))[:, None]
    pace = torch.exp(_uniform(n, -1.0, 1.0, g) * torch.log1p(torch.tensor(MAX_STRETCH * strength)))[:, None]
    k = min(GESTURE_STEPS, n_steps)
    src = torch.round((steps[:, :k] - delay) / pace).clamp(0, k - 1)
    return torch.cat([src, steps[:, k:]], dim=1).long()


def jitter(images: torch.Tensor, strength: float, g: torch.Generator) -> torch.Tensor:
    """uint8 (B, T, H, W) -> the model's input, float (B, T, 1, H, W) in [-1, 1], re-timed and re-lit.

    With strength 0 it equals `training.to_float_images(images)`.
    """
    B, T = images.shape[:2]
    if strength <= 0:
        return images.float().div_(127.5).sub_(1.0).unsqueeze(2)
    src = time_indices(B, T, strength, g)
    x = images[torch.arange(B)[:, None], src].float()  # (B, T, H, W): the re-timed sequence
    contrast = 1.0 + _uniform(B, -MAX_CONTRAST * strength, MAX_CONTRAST * strength, g)
    brightness = _uniform(B, -MAX_BRIGHTNESS * strength, MAX_BRIGHTNESS * strength, g)
    # ((x - 128) * contrast + 128 + brightness) / 127.5 - 1 as one multiply and one add
    offset = (128.0 * (1.0 - contrast) + brightness) / 127.5 - 1.0
    x.mul_((contrast / 127.5).view(B, 1, 1, 1)).add_(offset.view(B, 1, 1, 1))
    return x.clamp_(-1.0, 1.0).unsqueeze(2)
