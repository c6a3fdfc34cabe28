"""Image augmentation (augment.py): the gesture phase re-timed, the rest of the trial untouched in
time; another performance of the gesture pasted over the screen."""

from __future__ import annotations

import pytest
import torch

from vmdnn_cli.augment import (
    BLIND_FROM,
    GESTURE_STEPS,
    MAX_DELAY,
    ScreenDonors,
    blind,
    jitter,
    screen_mask,
    time_indices,
)
from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.train_config import TrainConfig
from vmdnn_cli.training import to_float_images


def test_time_indices_move_only_the_gesture_phase():
    src = time_indices(500, 120, 1.0, torch.Generator().manual_seed(0))
    assert src.shape == (500, 120)
    assert torch.equal(src[:, GESTURE_STEPS:], torch.arange(GESTURE_STEPS, 120).expand(500, -1))
    gesture = src[:, :GESTURE_STEPS]
    assert gesture.min() == 0 and gesture.max() == GESTURE_STEPS - 1
    assert (gesture.diff(dim=1) >= 0).all()  # time never runs backwards
    delays = (gesture == 0).sum(dim=1) - 1  # steps the rest pose is held before the clip's frame 1
    assert delays.max() >= MAX_DELAY - 1 and (gesture[:, 0] > 0).any()  # later and earlier both drawn
    assert not torch.equal(gesture, torch.arange(GESTURE_STEPS).expand(500, -1))


def test_time_warp_bends_the_gesture_phase_only():
    """warp 0 is the plain jitter's stream; warp > 0 bends the gesture phase both ways, keeps its
    ends, never runs time backwards and leaves the other phases alone; alone (jitter 0) it still warps."""
    plain = time_indices(400, 120, 1.0, torch.Generator().manual_seed(3))
    assert torch.equal(time_indices(400, 120, 1.0, torch.Generator().manual_seed(3), warp=0.0), plain)
    bent = time_indices(400, 120, 1.0, torch.Generator().manual_seed(3), warp=0.3)
    assert torch.equal(bent[:, GESTURE_STEPS:], plain[:, GESTURE_STEPS:])
    g = bent[:, :GESTURE_STEPS]
    assert (g.diff(dim=1) >= 0).all() and g.min() == 0 and g.max() == GESTURE_STEPS - 1
    later = (g < plain[:, :GESTURE_STEPS]).any(dim=1)  # w > 1: a frame shown later than unbent
    earlier = (g > plain[:, :GESTURE_STEPS]).any(dim=1)  # w < 1
    assert later.float().mean() > 0.3 and earlier.float().mean() > 0.3
    only = time_indices(50, 120, 0.0, torch.Generator().manual_seed(0), warp=0.3)[:, :GESTURE_STEPS]
    ident = torch.arange(GESTURE_STEPS).expand(50, -1)
    assert not torch.equal(only, ident) and (only[:, [0, -1]] == ident[:, [0, -1]]).all()
    x = torch.randint(0, 256, (2, 120, 48, 64), dtype=torch.uint8)
    assert not torch.equal(jitter(x, 0.0, torch.Generator().manual_seed(0), warp=0.3), to_float_images(x, "cpu"))
    with pytest.raises(VMDNNError, match="warp must be in 0..1"):
        TrainConfig(warp=1.5)


def test_jitter_is_seeded_and_keeps_the_frames_of_the_other_phases():
    x = torch.randint(0, 256, (3, 120, 48, 64), dtype=torch.uint8)
    assert torch.equal(jitter(x, 0.0, torch.Generator().manual_seed(0)), to_float_images(x, "cpu"))
    a = jitter(x, 1.0, torch.Generator().manual_seed(1))
    b = jitter(x, 1.0, torch.Generator().manual_seed(1))
    assert a.dtype == torch.float32 and a.shape == (3, 120, 1, 48, 64) and torch.equal(a, b)
    assert a.min() >= -1 and a.max() <= 1 and not torch.equal(a, to_float_images(x, "cpu"))
    # after the gesture phase only the light changes: each trial's frames through one linear map
    for i in range(3):
        after, before = a[i, GESTURE_STEPS:].flatten(), x[i, GESTURE_STEPS:].float().flatten()
        inside = (after > -0.99) & (after < 0.99)  # not clipped
        r = torch.corrcoef(torch.stack([after[inside], before[inside]]))[0, 1]
        assert r > 0.9999


def test_jitter_strength_is_checked():
    with pytest.raises(VMDNNError, match="jitter must be in 0..1"):
        TrainConfig(jitter=1.5)


def rest_view() -> torch.Tensor:
    """A home view: a screen (rows 0-19, brighter at the centre) above a bare table of grey 150."""
    frame = torch.full((48, 64), 150, dtype=torch.uint8)
    frame[:20] = 200
    frame[:22, 30:34] = 90  # the wall dips lower in a few columns
    return frame


def test_screen_mask_is_everything_above_the_table():
    m = screen_mask(rest_view())
    assert m[:20].all() and not m[22:].any()
    assert m[20:22, 30:34].all() and not m[20:22, :30].any()


def test_paste_swaps_the_screen_for_a_clip_of_the_same_gesture():
    clips = torch.stack([rest_view().expand(GESTURE_STEPS, -1, -1).clone() for _ in range(3)])
    clips[1, :, :20] = 10  # gesture 1's only clip: a dark screen
    clips[2, :, :20] = 250  # gesture 2's
    donors = ScreenDonors(clips, torch.tensor([0, 1, 2]), row_gestures=torch.tensor([1, 2, -1]), rest_frame=rest_view())
    x = torch.full((3, 120, 48, 64), 77, dtype=torch.uint8)
    x[:, :, 40:] = 33  # a box on the table, below the screen
    out = donors.paste(x, torch.tensor([0, 1, 2]), 1.0, torch.Generator().manual_seed(0))
    assert (out[0, :GESTURE_STEPS, :20] == 10).all() and (out[1, :GESTURE_STEPS, :20] == 250).all()
    assert torch.equal(out[2], x[2])  # a row without a gesture is kept
    assert torch.equal(out[:, GESTURE_STEPS:], x[:, GESTURE_STEPS:])  # after the gesture phase: kept
    assert torch.equal(out[:, :, 40:], x[:, :, 40:])  # the table and the box: kept
    assert (x == 77)[:, :, :40].all()  # the input is not changed in place
    assert donors.paste(x, torch.tensor([0, 1, 2]), 0.0, torch.Generator().manual_seed(0)) is x
    with pytest.raises(VMDNNError, match="swap must be in 0..1"):
        TrainConfig(swap=-0.1)


def test_stretch_scales_the_screen_picture_about_the_figure_base():
    clips = torch.stack([rest_view().expand(GESTURE_STEPS, -1, -1).clone() for _ in range(2)])
    clips[0, ::2, 10:20, 16:24] = 30  # a figure blinking behind the table edge's middle
    donors = ScreenDonors(clips, torch.tensor([0, 1]), row_gestures=torch.tensor([0, -1]), rest_frame=rest_view())
    cx, cy = donors.base
    assert abs(cx - 19.5) < 0.6 and cy == 20  # the figure's centre column, the table edge below it
    x = torch.full((2, 120, 48, 64), 200, dtype=torch.uint8)
    x[:, :, 12:20, 16:24] = 30  # an 8 x 8 figure standing on the edge (rows 12-19)
    x[:, :, 40:] = 33  # a box on the table
    rows = torch.tensor([0, 1])
    out = donors.stretch(x, rows, 0.5, torch.Generator().manual_seed(0))
    sx, sy = 1.0 + 0.5 * (2.0 * torch.rand(2, 2, generator=torch.Generator().manual_seed(0)) - 1.0)[0]
    dark = out[0, 0, :40] < 115  # above the box
    height, width = int(dark.any(dim=1).sum()), int(dark.any(dim=0).sum())
    assert abs(height - 8 * sy) <= 1.0 and abs(width - 8 * sx) <= 1.0  # scaled by the drawn factors
    assert dark[19].any() and not dark[20:40].any()  # still standing on the table edge
    assert torch.equal(out[1], x[1])  # a row without a gesture is kept
    assert torch.equal(out[:, GESTURE_STEPS:], x[:, GESTURE_STEPS:])  # after the gesture phase: kept
    assert torch.equal(out[:, :, 22:], x[:, :, 22:])  # the table and the box: kept
    assert (x[:, :, 12:20, 16:24] == 30).all()  # the input is not changed in place
    assert donors.stretch(x, rows, 0.0, torch.Generator().manual_seed(0)) is x
    with pytest.raises(VMDNNError, match="stretch must be in 0..0.5"):
        TrainConfig(stretch=0.6)


def test_scale_keeps_the_figure_s_proportions_and_base():
    clips = torch.stack([rest_view().expand(GESTURE_STEPS, -1, -1).clone() for _ in range(2)])
    clips[0, ::2, 10:20, 16:24] = 30
    donors = ScreenDonors(clips, torch.tensor([0, 1]), row_gestures=torch.tensor([0, -1]), rest_frame=rest_view())
    x = torch.full((3, 120, 48, 64), 200, dtype=torch.uint8)
    x[:, :, 4:20, 12:28] = 30  # a 16 x 16 figure standing on the edge (rows 4-19)
    x[:, :, 40:] = 33
    rows = torch.tensor([0, 0, 1])
    out = donors.scale(x, rows, 0.5, torch.Generator().manual_seed(3))
    f = 1.0 + 0.5 * (2.0 * torch.rand(3, 1, generator=torch.Generator().manual_seed(3)) - 1.0)
    for b in (0, 1):
        dark = out[b, 0, :40] < 115
        height, width = int(dark.any(dim=1).sum()), int(dark.any(dim=0).sum())
        assert abs(height - 16 * f[b, 0]) <= 1.0 and abs(width - 16 * f[b, 0]) <= 1.0  # one factor for both
        assert dark[19].any() and not dark[20:40].any()  # still standing on the table edge
    assert abs(f[0, 0] - f[1, 0]) > 0.05  # each drawn trial its own factor
    assert torch.equal(out[2], x[2]) and torch.equal(out[:, GESTURE_STEPS:], x[:, GESTURE_STEPS:])
    assert torch.equal(out[:, :, 22:], x[:, :, 22:])
    # the same factors as a stretch drawn with equal width and height
    same = donors._resample(x, rows, f.expand(-1, 2))
    assert torch.equal(out, same)
    assert donors.scale(x, rows, 0.0, torch.Generator().manual_seed(0)) is x
    with pytest.raises(VMDNNError, match="scale must be in 0..0.5"):
        TrainConfig(scale=0.51)


def test_scale_chance_scales_only_some_rows_and_keeps_the_stream():
    clips = rest_view().expand(1, GESTURE_STEPS, -1, -1).clone()
    donors = ScreenDonors(clips, torch.tensor([0]), row_gestures=torch.tensor([0]), rest_frame=rest_view())
    x = torch.full((16, 120, 48, 64), 200, dtype=torch.uint8)
    x[:, :, 4:20, 12:28] = 30  # the same 16 x 16 figure on every row
    rows = torch.zeros(16, dtype=torch.long)
    every = donors.scale(x, rows, 0.3, torch.Generator().manual_seed(5))
    assert torch.equal(every, donors.scale(x, rows, 0.3, torch.Generator().manual_seed(5), chance=1.0))
    some = donors.scale(x, rows, 0.3, torch.Generator().manual_seed(5), chance=0.5)
    kept = [b for b in range(16) if torch.equal(some[b], x[b])]
    scaled = [b for b in range(16) if torch.equal(some[b], every[b]) and not torch.equal(every[b], x[b])]
    assert kept and scaled and len(kept) + len(scaled) == 16  # a row is either as recorded or scaled as before
    g = torch.Generator().manual_seed(5)
    torch.rand(16, 1, generator=g)  # the factors are drawn first, the chance after them
    assert kept == [b for b, u in enumerate(torch.rand(16, generator=g).tolist()) if u >= 0.5]
    assert donors.scale(x, rows, 0.3, torch.Generator().manual_seed(5), chance=0.0) is x
    with pytest.raises(VMDNNError, match="scale_chance must be in 0..1"):
        TrainConfig(scale_chance=1.5)


def test_blind_blanks_a_share_of_trials_from_an_onset_in_range_to_the_end():
    """blind: each trial blanked (zeros) with the chance from a 1-based step in BLIND_FROM on, the
    steps before it untouched; chance 0 changes nothing; a bad chance is refused by the config."""
    x = torch.rand(400, 120, 1, 2, 3) + 0.5  # no zeros anywhere
    out = blind(x.clone(), 0.3, torch.Generator().manual_seed(0))
    dark = (out == 0).flatten(2).all(dim=2)  # (B, T): the frames blanked
    hit = dark.any(dim=1)
    assert 0.2 < hit.float().mean() < 0.4
    onset = dark.float().argmax(dim=1)[hit] + 1  # 1-based first blank step of each blanked trial
    assert onset.min() == BLIND_FROM[0] and onset.max() == BLIND_FROM[1]  # both ends drawn
    for b in torch.nonzero(hit).flatten()[:20]:
        first = int(dark[b].float().argmax())
        assert dark[b, first:].all() and torch.equal(out[b, :first], x[b, :first])
    assert torch.equal(out[~hit], x[~hit])
    assert torch.equal(blind(x.clone(), 0.0, torch.Generator().manual_seed(0)), x)
    with pytest.raises(VMDNNError, match="blind must be in 0..1"):
        TrainConfig(blind=1.5)
