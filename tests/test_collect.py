"""`vmdnn collect` end to end: real scene, real MCAP files, resume, determinism, bad input."""

import json
from importlib.metadata import version

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from typer.testing import CliRunner

from vmdnn_cli import robot
from vmdnn_cli.cli import app
from vmdnn_cli.collect import CollectConfig, collect
from vmdnn_cli.trial_log import read_trial

runner = CliRunner()
pybullet_version = version("pybullet")  # the physics the trials were made with, recorded beside them


def test_collect_writes_readable_trials_and_resumes(tmp_path):
    s = collect(CollectConfig(split="tr", trials=2, out=tmp_path, workers=1))
    assert (s.written, s.skipped, s.tutor_ok) == (2, 0, 2)
    files = sorted((tmp_path / "tr").glob("*.mcap"))
    assert [f.name for f in files] == ["trial_0000.mcap", "trial_0001.mcap"]
    with open(files[0], "rb") as f:  # the official reader, with the protobuf decoder Foxglove uses
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        images = [m for _, _, _, m in reader.iter_decoded_messages(topics=["/camera/image"])]
        meta = {r.name: r.metadata for r in reader.iter_metadata()}
    assert len(images) == 120 and images[0].encoding == "mono8"
    assert (images[0].width, images[0].height) == (64, 48)
    assert meta["trial"]["tutor_success"] == "true" and json.loads(meta["trial"]["spec_json"])["split"] == "tr"
    again = collect(CollectConfig(split="tr", trials=3, out=tmp_path, workers=1))
    assert (again.written, again.skipped) == (1, 2)
    r = runner.invoke(app, ["collect", "--split", "tr", "--trials", "3", "--out", str(tmp_path), "--workers", "1"])
    report = json.loads((tmp_path / "tr" / "collect.json").read_text())
    assert r.exit_code == 0 and report["tutor_retries"] == 3 and report["retried"] == [] and report["skipped"] == 3
    assert report["versions"]["pybullet"] == pybullet_version and report["versions"]["numpy"] == np.__version__
    assert report["cpu"]["model"] and "SSE2" in report["cpu"]["numpy_simd"]


def test_same_seed_same_content(tmp_path):
    a = collect(CollectConfig(split="tr", trials=1, out=tmp_path / "a", workers=1))
    b = collect(CollectConfig(split="tr", trials=1, out=tmp_path / "b", workers=1))
    ta, tb = (read_trial(s.folder / "trial_0000.mcap") for s in (a, b))
    np.testing.assert_array_equal(ta.images, tb.images)
    np.testing.assert_array_equal(ta.commands, tb.commands)
    assert ta.spec == tb.spec
    assert ta.info["hand_spread_m"] == robot.SPREAD  # the hand it was recorded with (train_run.hand_notes)


def test_pretrain_gesture_clips_are_50_steps(tmp_path):
    from vmdnn_cli.collect import run_tutor_trial
    from vmdnn_cli.scene import VMDNNScene
    from vmdnn_cli.splits import make_split

    clip = next(s for s in make_split("pretrain", n=1) if s.kind == "gesture")
    env = VMDNNScene()
    trial = run_tutor_trial(env, None, clip)
    env.close()
    assert trial.images.shape == (50, 48, 64) and trial.tutor_success


def test_virtual_split_collects_clips_of_virtual_subjects(tmp_path):
    s = collect(CollectConfig(split="virtual", trials=2, out=tmp_path, workers=1))
    assert (s.written, s.tutor_ok) == (2, 2)
    a, b = (read_trial(tmp_path / "virtual" / f"gesture_{i:04d}.mcap") for i in range(2))
    assert a.images.shape == (50, 48, 64) and (a.spec.subject, a.spec.gesture) == ("v0", "left")
    assert (b.spec.subject, b.spec.gesture) == ("v0", "right")
    assert np.abs(a.images[30].astype(int) - b.images[30]).mean() > 0.5  # the screen plays the gesture
    s = collect(CollectConfig(split="wide", trials=1, out=tmp_path, workers=1))  # the wide split: w<k>
    w = read_trial(tmp_path / "wide" / "gesture_0000.mcap")
    assert s.written == 1 and (w.spec.split, w.spec.subject, w.spec.gesture) == ("wide", "w0", "left")
    assert np.abs(w.images[30].astype(int) - a.images[30]).mean() > 0.5  # another person


def _one_line_error(result):
    assert result.exit_code != 0
    text = result.output.strip()
    assert "Traceback" not in text and len(text.splitlines()) == 1, text
    return text


def test_bad_input_gives_one_line_and_nonzero_exit(tmp_path):
    assert "--trials" in _one_line_error(runner.invoke(app, ["collect", "--trials", "-3", "--out", str(tmp_path)]))
    assert "unknown split" in _one_line_error(runner.invoke(app, ["collect", "--split", "bogus"]))
    assert "--tutor-retries" in _one_line_error(runner.invoke(app, ["collect", "--tutor-retries", "-1", "--out", str(tmp_path)]))
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert "cannot write" in _one_line_error(runner.invoke(app, ["collect", "--out", str(blocker / "sub")]))
    good = collect(CollectConfig(split="tr", trials=1, out=tmp_path, workers=1)).folder / "trial_0000.mcap"
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(good.read_bytes()[:-500])
    assert "cut.mcap" in _one_line_error(runner.invoke(app, ["collect", "--sheet", str(cut)]))


def test_sheet_and_gesture_sheet(tmp_path):
    good = collect(CollectConfig(split="tr", trials=1, out=tmp_path, workers=1)).folder / "trial_0000.mcap"
    result = runner.invoke(app, ["collect", "--sheet", str(good)])
    assert result.exit_code == 0 and good.with_suffix(".png").stat().st_size > 10_000
    sheet = tmp_path / "gestures.png"
    assert runner.invoke(app, ["collect", "--gestures", str(sheet)]).exit_code == 0 and sheet.exists()
