"""Rendered gesture clips: shapes, determinism, what each gesture looks like, subjects, contact sheet."""

import dataclasses

import cv2
import numpy as np
import pytest

from vmdnn_cli import spec
from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.gestures import (
    CLIP_FRAMES,
    FRAME_SIZE,
    GESTURE_STEPS,
    GESTURES,
    NOVEL_SUBJECTS,
    SUBJECTS,
    TRAINING_SUBJECTS,
    Subject,
    clip_progress,
    render_clip,
    rest_frame,
    screen_frames,
    write_gesture_sheet,
)

ALL_SUBJECTS = TRAINING_SUBJECTS + NOVEL_SUBJECTS


def peak(gesture: str, subject: str) -> np.ndarray:
    """The frame in the middle of the held pose, as float."""
    p = clip_progress(gesture, subject)
    k = int(np.median(np.flatnonzero(p >= p.max() - 1e-3)))
    return render_clip(gesture, subject)[k].astype(float)


def figure_mask(frame: np.ndarray, subject: str) -> np.ndarray:
    return np.abs(frame - SUBJECTS[subject].background) > 25


def test_constants_and_table():
    assert GESTURES == spec.GESTURES
    assert (CLIP_FRAMES, GESTURE_STEPS, FRAME_SIZE) == (40, 50, (160, 120))
    assert TRAINING_SUBJECTS == tuple(f"s{i}" for i in range(1, 8))
    assert set(NOVEL_SUBJECTS) <= set(SUBJECTS) and len(NOVEL_SUBJECTS) >= 1
    assert all(SUBJECTS[s].name == s for s in SUBJECTS)


def test_shapes_dtype_and_sizes():
    clip = render_clip("left", "s1")
    assert clip.shape == (40, 120, 160) and clip.dtype == np.uint8
    assert render_clip("tall", "n1", size=(64, 48)).shape == (40, 48, 64)
    assert rest_frame("s3").shape == (120, 160) and rest_frame("s3").dtype == np.uint8
    assert screen_frames("long", "s2").shape == (50, 120, 160)


def test_deterministic_and_seeded():
    a, b = render_clip("right", "s4", seed=3), render_clip("right", "s4", seed=3)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, render_clip("right", "s4", seed=4))  # another take
    assert np.array_equal(render_clip("right", SUBJECTS["s4"], seed=3), a)  # name or Subject alike


def test_clip_starts_at_rest_moves_and_returns():
    for s in ALL_SUBJECTS:
        p = clip_progress("tall", s)
        assert p[0] == 0 and p.max() == pytest.approx(1.0, abs=0.01) and p[-1] < 0.5
        assert np.all(np.abs(np.diff(p)) < 0.25)  # smooth: no jumps between frames
        assert np.array_equal(render_clip("tall", s)[0], rest_frame(s))


def test_gestures_differ_for_each_subject():
    for s in ALL_SUBJECTS:
        peaks = {g: peak(g, s) for g in GESTURES}
        for i, a in enumerate(GESTURES):
            for b in GESTURES[i + 1:]:
                assert np.abs(peaks[a] - peaks[b]).mean() > 5.0, (s, a, b)


def test_same_gesture_differs_across_subjects():
    for g in GESTURES:
        frames = [peak(g, s) for s in ALL_SUBJECTS]
        for i in range(len(frames)):
            for j in range(i + 1, len(frames)):
                assert np.abs(frames[i] - frames[j]).mean() > 3.0, (g, ALL_SUBJECTS[i], ALL_SUBJECTS[j])


def test_left_and_right_point_to_the_image_sides():
    for s in ALL_SUBJECTS:
        w = FRAME_SIZE[0]
        left, right = figure_mask(peak("left", s), s), figure_mask(peak("right", s), s)
        assert left[:, : w // 2].sum() > right[:, : w // 2].sum() + 300, s
        assert right[:, w // 2:].sum() > left[:, w // 2:].sum() + 300, s
        # the pointing hand reaches further out on its side than the other gesture does
        lx, rx = np.nonzero(left.any(axis=0))[0], np.nonzero(right.any(axis=0))[0]
        assert lx.min() < rx.min() - 15 and rx.max() > lx.max() + 15, s


def test_tall_spreads_vertically_long_horizontally():
    for s in ALL_SUBJECTS:
        tall, long_ = figure_mask(peak("tall", s), s), figure_mask(peak("long", s), s)
        t_rows, l_rows = np.nonzero(tall.any(axis=1))[0], np.nonzero(long_.any(axis=1))[0]
        t_cols, l_cols = np.nonzero(tall.any(axis=0))[0], np.nonzero(long_.any(axis=0))[0]
        assert t_rows.min() < l_rows.min() - 15, s  # a hand above the head
        assert np.ptp(l_cols) > np.ptp(t_cols) + 50, s  # hands far apart sideways
        rest = figure_mask(rest_frame(s).astype(float), s)
        assert np.ptp(np.nonzero(rest.any(axis=0))[0]) < np.ptp(l_cols) - 50, s


def test_novel_subject_outside_training_ranges():
    numeric = [f.name for f in dataclasses.fields(Subject) if f.type in ("float", "int")]
    for n in NOVEL_SUBJECTS:
        outside = []
        for key in numeric:
            values = [getattr(SUBJECTS[s], key) for s in TRAINING_SUBJECTS]
            if not min(values) <= getattr(SUBJECTS[n], key) <= max(values):
                outside.append(key)
        assert len(outside) >= 4, (n, outside)
        assert {"height", "clothing", "amplitude", "offset"} <= set(outside)


def test_virtual_subjects_stay_inside_the_training_ranges():
    """v<k> draws every parameter inside the seven's range (n1 stays outside where it was), the same
    k gives the same person, other k other people, and a virtual subject renders like the rest."""
    from vmdnn_cli.subjects import get_subject, training_ranges, virtual_subject

    ranges = training_ranges()
    people = [virtual_subject(k) for k in range(60)]
    for v in people:
        for key, (lo, hi) in ranges.items():
            assert lo <= getattr(v, key) <= hi, (v.name, key)
        assert v.hand in {SUBJECTS[s].hand for s in TRAINING_SUBJECTS}
    for key in ("height", "clothing", "amplitude", "offset"):  # n1 is outside every virtual subject
        assert not ranges[key][0] <= getattr(SUBJECTS["n1"], key) <= ranges[key][1]
    # the draws cover the ranges, not one corner of them
    heights = [v.height for v in people]
    assert max(heights) - min(heights) > 0.7 * (ranges["height"][1] - ranges["height"][0])
    assert len({v.hand for v in people}) == 3
    assert get_subject("v7") == virtual_subject(7) and virtual_subject(7).name == "v7"
    assert virtual_subject(7) != virtual_subject(8)
    a = render_clip("long", "v7", seed=1)
    assert a.shape == (CLIP_FRAMES, FRAME_SIZE[1], FRAME_SIZE[0]) and np.array_equal(
        a, render_clip("long", "v7", seed=1)
    )
    assert np.abs(a.astype(int) - render_clip("long", "v8", seed=1)).mean() > 1.0
    for bad in ("v", "v07", "vx", "x3", "v-1", "w", "w07"):
        with pytest.raises(VMDNNError, match="unknown subject"):
            get_subject(bad)
    with pytest.raises(VMDNNError, match="non-negative"):
        virtual_subject(-1)


def test_wide_virtual_subjects_reach_beyond_the_training_ranges():
    """w<k> draws inside the widened ranges (twice the seven's width, the same middle, kept valid),
    reaches beyond the seven on every ranged axis, renders like the rest, and is not v<k>."""
    from vmdnn_cli.subjects import WIDE_SPREAD, get_subject, training_ranges, virtual_subject, wide_ranges

    narrow, wide = training_ranges(), wide_ranges()
    assert WIDE_SPREAD == 2.0 and set(wide) == set(narrow)
    for key, (lo, hi) in narrow.items():
        assert wide[key][0] <= lo and wide[key][1] >= hi and (wide[key][0] < lo or wide[key][1] > hi), key
    assert wide["offset"] == (0.0, 10.0) and wide["height"] == pytest.approx((0.88, 1.08))
    people = [virtual_subject(k, wide=True) for k in range(60)]
    beyond = set()
    for w in people:
        assert w.name.startswith("w") and w.peak + w.hold < 1
        for key, (lo, hi) in wide.items():
            assert lo - 1e-9 <= getattr(w, key) <= hi + 1e-9 or key == "hold", (w.name, key)
            if not narrow[key][0] <= getattr(w, key) <= narrow[key][1]:
                beyond.add(key)
    assert beyond == set(narrow) - {"sleeve"} or beyond == set(narrow)  # sleeve's range tops out at 1
    assert get_subject("w7") == virtual_subject(7, wide=True) != virtual_subject(7)
    a = render_clip("tall", "w7", seed=1)
    assert a.shape == (CLIP_FRAMES, FRAME_SIZE[1], FRAME_SIZE[0])
    assert np.abs(a.astype(int) - render_clip("tall", "v7", seed=1)).mean() > 1.0


def test_screen_frames_follow_the_start_offset():
    for s in ("s7", "s1", "n1"):
        off = SUBJECTS[s].offset
        clip, screen = render_clip("left", s, seed=2), screen_frames("left", s, seed=2)
        rest = rest_frame(s)
        assert all(np.array_equal(screen[i], rest) for i in range(off))
        assert np.array_equal(screen[off:off + CLIP_FRAMES], clip)
        assert all(np.array_equal(screen[i], clip[-1]) for i in range(off + CLIP_FRAMES, GESTURE_STEPS))
    assert screen_frames("left", "n1", n_steps=12).shape[0] == 12


def test_bad_inputs_raise_vmdnn_error():
    with pytest.raises(VMDNNError, match="'wave'.*left, right, tall, long"):
        render_clip("wave", "s1")
    with pytest.raises(VMDNNError, match="'s9'.*s1"):
        render_clip("left", "s9")
    with pytest.raises(VMDNNError, match="'s9'"):
        screen_frames("left", "s9")
    with pytest.raises(VMDNNError, match="hand"):
        Subject("x", hand="both")
    with pytest.raises(VMDNNError, match="offset"):
        Subject("x", offset=11)
    with pytest.raises(VMDNNError, match="seed"):
        render_clip("left", "s1", seed=-1)


def test_custom_subject_renders():
    me = dataclasses.replace(SUBJECTS["s1"], name="me", clothing=200, background=60)
    clip = render_clip("long", me)
    assert clip.shape == (40, 120, 160) and clip[0, 0, 0] == 60


def test_gesture_sheet_written(tmp_path):
    out = write_gesture_sheet(tmp_path / "sub" / "sheet.png")
    img = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    assert img is not None and img.shape[0] > 300 and img.shape[1] > 1000
    assert img.std() > 20 and len(np.unique(img)) > 50
    small = write_gesture_sheet(tmp_path / "two.png", subjects=["s1", "n1"], frames=(0, 20))
    assert cv2.imread(str(small)).shape[0] < img.shape[0]
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(VMDNNError, match="cannot write"):
        write_gesture_sheet(blocker / "sheet.png")
    with pytest.raises(VMDNNError, match="s9"):
        write_gesture_sheet(tmp_path / "x.png", subjects=["s9"])
