"""dataset: real MCAP trials in tmp_path -> tensors; the decode cache hits, notices changes; bad data is a user error.

`write_folder` / `make_trial` are shared with test_cli_train.py.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vmdnn_cli import dataset
from vmdnn_cli.channels import HIGH, LOW
from vmdnn_cli.dataset import CACHE_DIR, join_trials, load_gesture_clips, load_trials
from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.spec import GESTURES, ObjectSpec, TrialSpec
from vmdnn_cli.trial_log import Trial, write_trial

STEPS = {"trial": 120, "grasp": 120, "gesture": 50, "cued": 120}


def make_trial(kind: str = "trial", index: int = 0, success: bool = True, steps: int | None = None) -> Trial:
    """Random images and smooth commands inside the channel ranges."""
    T = steps or STEPS[kind]
    rng = np.random.default_rng(1000 * STEPS[kind] + index)
    tall, long = ObjectSpec("tall", 0.25, 0.08, 0.0), ObjectSpec("long", 0.25, -0.08, 45.0)
    gesture = GESTURES[index % 4]
    spec = {
        "trial": TrialSpec("tr", index, 0, gesture, "s1", (tall, long), location=0),
        "grasp": TrialSpec("pretrain", index, 0, None, None, (tall,)),
        "gesture": TrialSpec("pretrain", index, 0, gesture, "s2", ()),
        "cued": TrialSpec("cued", index, 0, "tall", "s3", (tall,)),
    }[kind]
    t = np.linspace(0, 1, T)[:, None]
    commands = LOW + (HIGH - LOW) * (0.5 + 0.3 * np.sin(2 * np.pi * t + rng.uniform(0, 6, 11)))
    return Trial(
        spec=spec,
        images=rng.integers(0, 256, (T, 48, 64), dtype=np.uint8),
        state=commands.astype(np.float32),
        commands=commands.astype(np.float32),
        phases=["gesture"] * T,
        tutor_success=success,
    )


def write_folder(folder, kind: str = "trial", n: int = 4, failed: tuple[int, ...] = (), start: int = 0):
    """Write n trial files of `kind` named like `vmdnn collect` does (<kind>_NNNN.mcap)."""
    return [
        write_trial(folder / f"{kind}_{i:04d}.mcap", make_trial(kind, i, success=i not in failed))
        for i in range(start, start + n)
    ]


def count_decodes(monkeypatch) -> list:
    calls = []
    real = dataset.read_trial

    def counting(path, **kw):
        calls.append(path.name)
        return real(path, **kw)

    monkeypatch.setattr(dataset, "read_trial", counting)
    return calls


def test_shapes_values_and_skipped_failures(tmp_path):
    write_folder(tmp_path, n=5, failed=(3,))
    ts = load_trials(tmp_path)
    assert len(ts) == 4 and ts.names == ["trial_0000", "trial_0001", "trial_0002", "trial_0004"]
    assert ts.skipped == ["trial_0003"] and "1 skipped" in ts.describe()
    assert ts.images.shape == (4, 120, 48, 64) and ts.images.dtype == torch.uint8
    assert ts.commands.shape == (4, 120, 11) and ts.commands.dtype == torch.float32
    assert ts.targets.shape == (4, 120, 11, 10) and ts.targets.dtype == torch.float32
    torch.testing.assert_close(ts.targets.sum(-1), torch.ones(4, 120, 11))
    expected = make_trial("trial", 4)
    assert np.array_equal(ts.images[3].numpy(), expected.images)
    torch.testing.assert_close(ts.commands[3], torch.from_numpy(expected.commands))
    assert ts.specs[3] == expected.spec and ts.n_steps == 120 and len(ts.phases[0]) == 120
    everything = load_trials(tmp_path, require_success=False)
    assert len(everything) == 5 and everything.skipped == []


def test_cache_hit_reads_no_mcap(tmp_path, monkeypatch):
    write_folder(tmp_path, n=4)
    calls = count_decodes(monkeypatch)
    first = load_trials(tmp_path)
    assert first.n_decoded == 4 and len(calls) == 4
    assert len(list((tmp_path / CACHE_DIR).glob("*.npz"))) == 4
    second = load_trials(tmp_path)
    assert second.n_decoded == 0 and len(calls) == 4  # nothing decoded again
    assert torch.equal(first.images, second.images) and torch.equal(first.commands, second.commands)
    assert first.specs == second.specs and first.phases == second.phases
    assert load_trials(tmp_path, cache=False).n_decoded == 4


def test_cache_notices_rewritten_added_and_removed_files(tmp_path, monkeypatch):
    paths = write_folder(tmp_path, n=4)
    load_trials(tmp_path)
    changed = make_trial("trial", 1)
    changed.commands = changed.commands[::-1].copy()
    write_trial(paths[1], changed)
    calls = count_decodes(monkeypatch)
    ts = load_trials(tmp_path)
    assert calls == ["trial_0001.mcap"] and ts.n_decoded == 1
    torch.testing.assert_close(ts.commands[1], torch.from_numpy(changed.commands))

    paths[2].unlink()
    write_folder(tmp_path, n=1, start=7)
    ts = load_trials(tmp_path)
    assert ts.names == ["trial_0000", "trial_0001", "trial_0003", "trial_0007"]
    assert calls[1:] == ["trial_0007.mcap"]
    assert not (tmp_path / CACHE_DIR / "trial_0002.npz").exists()


def test_damaged_cache_entry_is_decoded_again(tmp_path):
    write_folder(tmp_path, n=2)
    load_trials(tmp_path)
    (tmp_path / CACHE_DIR / "trial_0000.npz").write_bytes(b"not a zip")
    ts = load_trials(tmp_path)
    assert ts.n_decoded == 1 and np.array_equal(ts.images[0].numpy(), make_trial("trial", 0).images)


def test_kinds_in_one_pretrain_folder(tmp_path):
    write_folder(tmp_path, "grasp", n=3)
    write_folder(tmp_path, "gesture", n=5)
    grasp = load_trials(tmp_path, kind="grasp")
    assert grasp.images.shape == (3, 120, 48, 64) and all(s.kind == "grasp" for s in grasp.specs)
    clips, labels = load_gesture_clips(tmp_path)
    assert clips.shape == (5, 50, 48, 64) and clips.dtype == torch.uint8
    assert labels.dtype == torch.int64 and labels.tolist() == [0, 1, 2, 3, 0]
    with pytest.raises(VMDNNError, match=r"no trial files among 8 \.mcap files \(found 5 gesture, 3 grasp\)"):
        load_trials(tmp_path, kind="trial")


def test_missing_empty_and_failed_folders(tmp_path):
    with pytest.raises(VMDNNError, match="no such data folder"):
        load_trials(tmp_path / "nope")
    with pytest.raises(VMDNNError, match=r"no trial files \(no \.mcap files\)"):
        load_trials(tmp_path)
    write_folder(tmp_path, n=2, failed=(0, 1))
    with pytest.raises(VMDNNError, match="all 2 trial trials failed"):
        load_trials(tmp_path)
    with pytest.raises(VMDNNError, match="unknown trial kind"):
        load_trials(tmp_path, kind="video")


def test_corrupt_and_truncated_files_are_named(tmp_path):
    paths = write_folder(tmp_path, n=3)
    load_trials(tmp_path)  # cached; a damaged file must still be noticed
    data = paths[1].read_bytes()
    paths[1].write_bytes(data[: len(data) // 2])
    with pytest.raises(VMDNNError, match=r"trial_0001\.mcap: truncated") as e:
        load_trials(tmp_path)
    assert "\n" not in str(e.value)
    paths[1].write_bytes(b"hello" * 100)
    with pytest.raises(VMDNNError, match=r"trial_0001\.mcap: not an MCAP file"):
        load_trials(tmp_path)


def test_unequal_lengths(tmp_path):
    write_folder(tmp_path, n=2)
    write_trial(tmp_path / "trial_0002.mcap", make_trial("trial", 2, steps=100))
    with pytest.raises(VMDNNError, match=r"unequal length \(100 steps: trial_0002; 120 steps: trial_0000"):
        load_trials(tmp_path)


def test_collected_hand_and_the_note_for_another_hand(tmp_path, monkeypatch):
    from dataclasses import replace

    from vmdnn_cli import robot
    from vmdnn_cli.dataset import collected_hand
    from vmdnn_cli.train_run import hand_notes

    old, new, empty = tmp_path / "old", tmp_path / "new", tmp_path / "empty"
    write_folder(old, n=1)  # no hand recorded: written before the hand was, the first hand
    new.mkdir()
    write_trial(new / "trial_0000.mcap", replace(make_trial(), info={"hand_spread_m": 0.01}))
    empty.mkdir()
    assert collected_hand(old) == 0.0
    assert collected_hand(new) == 0.01
    assert collected_hand(empty) is None
    monkeypatch.setattr(robot, "SPREAD", 0.01)
    notes = hand_notes([old, new, empty])
    assert len(notes) == 1 and str(old) in notes[0] and "spread 0.0 cm a side, the scene's 1.0 cm" in notes[0]
    monkeypatch.setattr(robot, "SPREAD", 0.0)
    assert len(hand_notes([old, new])) == 1 and str(new) in hand_notes([old, new])[0]


def test_joined_folders_keep_order_names_and_files(tmp_path):
    write_folder(tmp_path / "tr", n=3)
    write_folder(tmp_path / "layouts", n=2, start=100)
    tr, more = load_trials(tmp_path / "tr"), load_trials(tmp_path / "layouts")
    both = join_trials([tr, more])
    assert len(both) == 5 and both.names[:3] == tr.names and both.names[3:] == ["layouts/trial_0100", "layouts/trial_0101"]
    assert both.paths[3] == tmp_path / "layouts" / "trial_0100.mcap" and all(p.is_file() for p in both.paths)
    assert torch.equal(both.images[3:], more.images) and torch.equal(both.commands[:3], tr.commands)
    assert both.specs[3].index == 100 and "from " + str(tmp_path / "tr") + " (3) and " in both.describe()
    assert join_trials([tr]) is tr
    with pytest.raises(VMDNNError, match="both hold tr trial 0"):
        join_trials([tr, load_trials(tmp_path / "tr")])  # the same trials twice
    write_folder(tmp_path / "short", n=1, start=200)
    short = load_trials(tmp_path / "short")
    short.images = short.images[:, :50]
    with pytest.raises(VMDNNError, match="of 50 steps"):
        join_trials([tr, short])
