"""Image augmentation of training sequences: a new performance of the same gesture on each draw.

Not in the paper (docs/training.md, "Image jitter"). The novel subject `n1` starts later, moves
slower and wears a darker shirt than any training subject (subjects.py); a network fitted to 7
subjects' 198 trials reads its gestures worse than theirs (docs/evaluation.md). `jitter` varies the
gesture phase the way people vary, without changing what the trial teaches:

- time: the gesture-phase frames (steps 1-50, head and arms at home, so the teaching signal there
  does not depend on them) are replayed later or earlier by a few steps and slower or faster; frames
  before the first show the first (the rest pose), frames past the phase's end are dropped;
- light: a per-trial contrast and brightness change of the whole sequence;
- warp (TrainConfig.warp, off by default): the gesture phase's time axis bent by an exponent
  w in [1 / (1 + warp), 1 + warp] (log-uniform): w > 1 lingers at the start and hurries the end,
  w < 1 the reverse, so the shape of a performance's time course varies, not only its pace.

`ScreenDonors` (TrainConfig.swap) pastes another performance of the same gesture, by another
subject or take, over a drawn trial's screen during the gesture phase: a network that fits 198
trials can otherwise key its arm plan to which clip played with which layout (docs/training.md).
`ScreenDonors.stretch` (TrainConfig.stretch) scales the screen's picture about the figure's base,
width and height apart: people differ in build (the novel subject is shorter and broader).
`ScreenDonors.scale` (TrainConfig.scale) scales it with one factor, proportions kept: people differ in height.
`blind` (TrainConfig.blind, off by default) blanks a drawn trial's input from a step of the
observation or the reach (61-100) to its end, as `vmdnn occlude` does: in the tutor's images the arm
in view is always on its way to the right place, a cue no rollout gives.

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


def time_indices(n: int, n_steps: int, strength: float, g: torch.Generator, warp: float = 0.0) -> torch.Tensor:
    """(n, n_steps) source step of every step: the gesture phase delayed, stretched and (with `warp`)
    bent, the rest kept. The warp is drawn after the rest, so warp 0 keeps the random stream."""
    steps = torch.arange(n_steps, dtype=torch.float32).expand(n, n_steps)
    delay = torch.round(_uniform(n, -MAX_LEAD * strength, MAX_DELAY * strength, g))[:, None]
    pace = torch.exp(_uniform(n, -1.0, 1.0, g) * torch.log1p(torch.tensor(MAX_STRETCH * strength)))[:, None]
    k = min(GESTURE_STEPS, n_steps)
    src = ((steps[:, :k] - delay) / pace).clamp(0, k - 1)
    if warp > 0:
        w = torch.exp(_uniform(n, -1.0, 1.0, g) * torch.log1p(torch.tensor(float(warp))))[:, None]
        src = (k - 1) * (src / (k - 1)) ** w
    return torch.cat([torch.round(src), steps[:, k:]], dim=1).long()


def jitter(images: torch.Tensor, strength: float, g: torch.Generator, warp: float = 0.0) -> torch.Tensor:
    """uint8 (B, T, H, W) -> the model's input, float (B, T, 1, H, W) in [-1, 1], re-timed and re-lit
    (and, with `warp`, its gesture phase time-warped; see the module's docstring).

    With strength 0 and warp 0 it equals `training.to_float_images(images)`.
    """
    B, T = images.shape[:2]
    if strength <= 0 and warp <= 0:
        return images.float().div_(127.5).sub_(1.0).unsqueeze(2)
    src = time_indices(B, T, strength, g, warp)
    x = images[torch.arange(B)[:, None], src].float()  # (B, T, H, W): the re-timed sequence
    contrast = 1.0 + _uniform(B, -MAX_CONTRAST * strength, MAX_CONTRAST * strength, g)
    brightness = _uniform(B, -MAX_BRIGHTNESS * strength, MAX_BRIGHTNESS * strength, g)
    # ((x - 128) * contrast + 128 + brightness) / 127.5 - 1 as one multiply and one add
    offset = (128.0 * (1.0 - contrast) + brightness) / 127.5 - 1.0
    x.mul_((contrast / 127.5).view(B, 1, 1, 1)).add_(offset.view(B, 1, 1, 1))
    return x.clamp_(-1.0, 1.0).unsqueeze(2)


BLIND_FROM = (PHASES["observe"][0], 100)  # 1-based onsets: from the target's observation (61) into the grasp


def blind(x: torch.Tensor, chance: float, g: torch.Generator, onsets: tuple[int, int] = BLIND_FROM) -> torch.Tensor:
    """The model's input (B, T, 1, H, W), each trial blanked with `chance` from a 1-based step drawn
    uniformly in `onsets` (both ends included) to its end: zeros, what an occluded rollout sees."""
    B, T = x.shape[:2]
    hit = torch.rand(B, generator=g) < chance
    start = torch.randint(onsets[0] - 1, onsets[1], (B,), generator=g)  # 0-based first blank step
    dark = hit[:, None] & (torch.arange(T)[None, :] >= start[:, None])  # (B, T)
    x[dark] = 0.0
    return x


# ---- another subject on the screen ----------------------------------------------------------------

TABLE_TOLERANCE = 3  # grey levels: a pixel still showing the bare table
MOTION_GREY = 4.0  # grey levels of per-pixel std over a clip: where the figure moves


def screen_mask(rest_frame: torch.Tensor) -> torch.Tensor:
    """(H, W) bool: the pixels above the table's far edge in the home view (the screen and the wall).

    `rest_frame` is a frame of the home view with nothing on the table (a pretrain gesture clip's
    first frame): in each column, the table is the run of rows from the bottom that keep the bottom
    row's grey; everything above it is masked. The boxes stand below that edge, so they are kept.
    """
    f = rest_frame.int()
    bare = (f - f[-1]).abs() <= TABLE_TOLERANCE  # (H, W): the table's grey, per column
    below = torch.flip(torch.cumprod(torch.flip(bare, [0]).int(), 0), [0]).bool()  # table rows to the bottom
    return ~below


class ScreenDonors:
    """Gesture-phase screens to paste over drawn trials' (`TrainConfig.swap`): another take, another
    subject, the same gesture, so that nothing in the screen's look but the gesture tells a trial.

    `clips` uint8 (M, 50, H, W) with `clip_gestures` (M,) gesture ids; `row_gestures` (N,) the
    gesture id of every training row (-1: no gesture on the screen, e.g. a pretrain grasp: kept);
    `rest_frame` a home view with nothing on the table, for `screen_mask`.
    """

    def __init__(
        self, clips: torch.Tensor, clip_gestures: torch.Tensor, row_gestures: torch.Tensor, rest_frame: torch.Tensor
    ):
        self.clips, self.mask = clips, screen_mask(rest_frame)  # the mask from a view of the bare table
        self.clip_gestures = clip_gestures
        self.row_gestures = row_gestures
        self.by_gesture = {int(g): torch.nonzero(clip_gestures == g).flatten() for g in clip_gestures.unique()}
        self.base = figure_base(clips, self.mask)

    def paste(self, images: torch.Tensor, rows: torch.Tensor, chance: float, g: torch.Generator) -> torch.Tensor:
        """uint8 (B, T, H, W) of training rows `rows` -> a copy where, with `chance` each, the screen
        of steps 1..50 is another clip's of the row's gesture (drawn with `g`)."""
        draws = torch.rand(len(rows), generator=g)
        choice = torch.randint(0, 1 << 30, (len(rows),), generator=g)
        out = None
        for b, row in enumerate(rows.tolist()):
            pool = self.by_gesture.get(int(self.row_gestures[row]))
            if pool is None or draws[b] >= chance:
                continue
            if out is None:
                out = images.clone()
            clip = self.clips[pool[int(choice[b]) % len(pool)]]
            n = min(clip.shape[0], images.shape[1])
            out[b, :n] = torch.where(self.mask, clip[:n], out[b, :n])  # the screen's pixels, in one pass
        return images if out is None else out

    def stretch(self, images: torch.Tensor, rows: torch.Tensor, amount: float, g: torch.Generator) -> torch.Tensor:
        """uint8 (B, T, H, W) of training rows `rows` -> a copy where every row with a gesture has the
        screen of steps 1..50 scaled about the figure's base (`self.base`) by a width and a height
        factor drawn in 1 +- `amount` (drawn with `g`, for every row, so the stream does not depend
        on the rows)."""
        factors = 1.0 + amount * (2.0 * torch.rand(images.shape[0], 2, generator=g) - 1.0)  # (B, 2): width, height
        return images if amount <= 0 else self._resample(images, rows, factors)

    def scale(self, images: torch.Tensor, rows: torch.Tensor, amount: float, g: torch.Generator,
              chance: float = 1.0) -> torch.Tensor:  # fmt: skip
        """As `stretch`, with one factor for the width and the height, drawn in 1 +- `amount`: the
        figure grows or shrinks about its base, the way a taller or shorter person stands there
        (`subjects.Subject.height` scales the drawn figure alike), and keeps its proportions.
        With `chance` < 1 a row is scaled only with that chance (drawn after the factors, so
        chance 1 keeps the stream of before); the others keep their size (factor 1)."""
        factor = 1.0 + amount * (2.0 * torch.rand(images.shape[0], 1, generator=g) - 1.0)  # (B, 1)
        if chance < 1:
            factor = torch.where(torch.rand(images.shape[0], 1, generator=g) < chance, factor, 1.0)
        return images if amount <= 0 or chance <= 0 else self._resample(images, rows, factor.expand(-1, 2))

    def _resample(self, images: torch.Tensor, rows: torch.Tensor, factors: torch.Tensor) -> torch.Tensor:
        """The screen of steps 1..50 of every row with a gesture scaled about `self.base` by its
        (width, height) `factors` (B, 2); the rest of the image, the other rows and the rows whose
        factors are both 1 (left at their size by `scale`'s chance) kept without resampling."""
        _, T, H, W = images.shape
        unscaled = (factors == 1).all(dim=1).tolist()
        keep = [b for b, row in enumerate(rows.tolist()) if int(self.row_gestures[row]) >= 0 and not unscaled[b]]
        if not keep:
            return images
        n = min(GESTURE_STEPS, T)
        cx, cy = self.base
        xs = torch.arange(W, dtype=torch.float32)
        ys = torch.arange(H, dtype=torch.float32)
        sel = torch.tensor(keep)
        sx, sy = factors[sel, 0, None], factors[sel, 1, None]  # (K, 1)
        src_x = (cx + (xs - cx) / sx) * (2.0 / W) + (1.0 / W - 1.0)  # (K, W), grid_sample's [-1, 1]
        src_y = (cy + (ys - cy) / sy) * (2.0 / H) + (1.0 / H - 1.0)  # (K, H)
        grid = torch.stack(torch.broadcast_tensors(src_x[:, None, :], src_y[:, :, None]), dim=-1)  # (K, H, W, 2)
        frames = images[sel, :n].float()  # (K, n, H, W): the steps as channels share one grid
        warped = torch.nn.functional.grid_sample(frames, grid, mode="bilinear", padding_mode="border",
                                                 align_corners=False)  # fmt: skip
        out = images.clone()
        out[sel, :n] = torch.where(self.mask, warped.round_().clamp_(0, 255).to(torch.uint8), out[sel, :n])
        return out


def figure_base(clips: torch.Tensor, mask: torch.Tensor) -> tuple[float, float]:
    """(column, row) of the gesturing figure's base in the image: the column the figure's motion
    centres on (per-pixel std over the clips' steps, inside `mask`), the row where the screen meets
    the table in that column (the figure stands behind the table edge)."""
    motion = clips[:, :GESTURE_STEPS].float().std(dim=1).mean(dim=0) * mask  # (H, W)
    weight = (motion > MOTION_GREY).float() * motion
    if weight.sum() <= 0:  # no motion: the screen's middle (the image's, if no screen is seen)
        cols = torch.nonzero(mask.any(dim=0)).flatten().float()
        cx = float(cols.mean()) if len(cols) else (mask.shape[1] - 1) / 2
    else:
        cx = float((weight.sum(dim=0) * torch.arange(mask.shape[1])).sum() / weight.sum())
    cy = float(mask[:, round(cx)].sum())  # rows above the table edge in that column
    return cx, cy
