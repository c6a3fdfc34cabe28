"""`vmdnn train` / `vmdnn pretrain` through Typer's CliRunner on tiny real MCAP data (a few epochs)."""

from __future__ import annotations

import json
from dataclasses import asdict, replace

import pytest
import torch
from test_dataset import write_folder
from typer.testing import CliRunner

from vmdnn_cli import train_run
from vmdnn_cli.cli import app
from vmdnn_cli.model import VMDNN
from vmdnn_cli.model_config import get_condition, parse_units
from vmdnn_cli.training import load_checkpoint

runner = CliRunner()
TINY = ["--epochs", "2", "--batch-size", "2"]


def vmdnn(*args: str):
    return runner.invoke(app, [str(a) for a in args])


def log_epochs(folder) -> list[int]:
    return [json.loads(line)["epoch"] for line in (folder / "log.jsonl").read_text().splitlines()]


@pytest.fixture
def tr(tmp_path, monkeypatch):
    """A working folder (cwd) with 4 TR trials in data/tr."""
    monkeypatch.chdir(tmp_path)
    write_folder(tmp_path / "data" / "tr", n=4)
    return tmp_path


def test_train_writes_its_files_and_resumes(tr):
    out = tr / "runs" / "mstnn-slow"
    r = vmdnn("train", "--condition", "mstnn-slow", *TINY)
    assert r.exit_code == 0, r.output
    assert "training from scratch" in r.output and "open-loop fit on 4 training trials" in r.output
    for name in ("model.pt", "config.json", "log.jsonl", "fit.json"):
        assert (out / name).is_file(), name
    fit = json.loads((out / "fit.json").read_text())
    assert fit["condition"] == "mstnn-slow" and fit["epoch"] == 2 and fit["init"] == "scratch"
    assert {"joint_err_deg", "grasp_err", "foveation_err"} <= set(fit) and len(fit["per_channel"]) == 11
    assert json.loads((out / "config.json").read_text())["train"]["batch_size"] == 2
    assert log_epochs(out) == [1, 2]

    r = vmdnn("train", "--condition", "mstnn-slow", "--epochs", "3", "--batch-size", "2", "--threads", "1")
    assert r.exit_code == 0, r.output
    assert json.loads((out / "config.json").read_text())["train"]["num_threads"] == 1
    assert "resuming" in r.output and "resumed from epoch 2" in r.output
    assert log_epochs(out) == [1, 2, 3] and load_checkpoint(out / "model.pt")["epoch"] == 3
    assert json.loads((out / "fit.json").read_text())["init"] == "scratch"  # kept across the resume
    assert "were trained with" not in r.output  # the same settings (threads may change): nothing to say
    r = vmdnn("train", "--condition", "mstnn-slow", "--epochs", "4", "--batch-size", "2", "--jitter", "0.5")
    assert r.exit_code == 0, r.output
    assert "note: its epochs so far were trained with jitter 1 (now 0.5); the rest use the settings above" in r.output


def test_ctrl_c_keeps_the_checkpoint_and_the_same_command_resumes(tr, monkeypatch):
    out = tr / "runs" / "cnn-fast"
    assert vmdnn("train", "-c", "cnn-fast", "--epochs", "1", "--batch-size", "2").exit_code == 0
    real = train_run.train

    def interrupted(*args, on_epoch=None, **kw):
        def stop_after_2(record):
            on_epoch(record)
            if record["epoch"] == 2:
                raise KeyboardInterrupt

        return real(*args, on_epoch=stop_after_2, **kw)

    monkeypatch.setattr(train_run, "train", interrupted)
    again = ("train", "-c", "cnn-fast", "--epochs", "3", "--batch-size", "2")
    r = vmdnn(*again)
    assert r.exit_code == 130 and "interrupted" in r.output and "Traceback" not in r.output
    assert load_checkpoint(out / "model.pt")["epoch"] == 1  # the last checkpoint is intact
    monkeypatch.setattr(train_run, "train", real)
    r = vmdnn(*again)
    assert r.exit_code == 0 and "resumed from epoch 1" in r.output
    assert log_epochs(out) == [1, 2, 3]


def test_pretrain_then_train_starts_from_it(tr):
    write_folder(tr / "data" / "pretrain", "grasp", n=2)
    write_folder(tr / "data" / "pretrain", "gesture", n=4)
    r = vmdnn("pretrain", "--epochs", "1", "--condition", "mstnn-slow")
    assert r.exit_code == 0, r.output
    folder = tr / "runs" / "pretrain" / "mstnn-slow"
    for name in ("vision.pt", "vision_log.jsonl", "model.pt", "config.json", "log.jsonl", "pretrain.json"):
        assert (folder / name).is_file(), name
    assert "on 4 clips" in r.output and "on 2 trials" in r.output and "wrote" in r.output
    assert load_checkpoint(folder / "vision.pt")["kind"] == "vision"
    pretrained = load_checkpoint(folder / "model.pt")
    assert pretrained["condition"] == "mstnn-slow" and pretrained["epoch"] == 1

    r = vmdnn("pretrain", "--epochs", "1", "--condition", "mstnn-slow")  # done: both stages skipped
    assert r.exit_code == 0 and r.output.count("already done, skipped") == 2

    r = vmdnn("train", "--condition", "mstnn-slow", "--epochs", "1", "--batch-size", "4")
    assert r.exit_code == 0, r.output
    assert "init: runs/pretrain/mstnn-slow/model.pt" in r.output
    fit = json.loads((tr / "runs" / "mstnn-slow" / "fit.json").read_text())
    assert fit["init"] == "runs/pretrain/mstnn-slow/model.pt"
    # the test files record no hand (the first hand's), the scene builds robot.SPREAD's: both noted
    assert json.loads((folder / "pretrain.json").read_text())["hand_spread_m"] == 0.0
    assert "was pretrained on grasps recorded with another hand" in " ".join(r.output.split())


def test_the_note_for_a_pretraining_with_another_hand(tmp_path, monkeypatch):
    from vmdnn_cli import robot
    from vmdnn_cli.train_run import init_hand_notes

    pre = tmp_path / "pretrain" / "mstnn-slow"
    pre.mkdir(parents=True)
    monkeypatch.setattr(robot, "SPREAD", 0.01)
    assert init_hand_notes(None) == [] and init_hand_notes(pre / "model.pt") == []  # no pretrain.json: a train run
    (pre / "pretrain.json").write_text(json.dumps({"data": str(tmp_path / "gone"), "hand_spread_m": 0.01}))
    assert init_hand_notes(pre / "model.pt") == []  # the scene's hand
    (pre / "pretrain.json").write_text(json.dumps({"data": str(tmp_path / "gone"), "hand_spread_m": 0.0}))
    (note,) = init_hand_notes(pre / "model.pt")
    assert "spread 0.0 cm a side, the scene's 1.0 cm" in note
    assert init_hand_notes(pre / "vision.pt") == []  # the vision stage: gesture clips, no grasps
    (pre / "pretrain.json").write_text(json.dumps({"data": str(tmp_path / "gone")}))  # older file, data gone
    assert init_hand_notes(pre / "model.pt") == []
    write_folder(tmp_path / "grasps", "grasp", n=1)  # ... data there, recorded without a hand: the first
    (pre / "pretrain.json").write_text(json.dumps({"data": str(tmp_path / "grasps")}))
    assert len(init_hand_notes(pre / "model.pt")) == 1


def test_init_from_a_vision_checkpoint_and_none(tr):
    torch.manual_seed(0)
    m = VMDNN(get_condition("cnn-slow", **parse_units(None)))  # the default size
    torch.save({"model": m.state_dict(), "config": asdict(m.cfg), "kind": "vision"}, tr / "vision.pt")
    r = vmdnn("train", "-c", "cnn-slow", "--init", tr / "vision.pt", "--epochs", "1", "--out", tr / "a")
    assert r.exit_code == 0 and "vision pathway" in r.output, r.output
    r = vmdnn("train", "-c", "cnn-slow", "--init", "none", "--epochs", "1", "--out", tr / "b")
    assert r.exit_code == 0 and "--init none" in r.output


def bad_init(tmp_path) -> str:
    cfg = replace(get_condition("mstnn-slow"), ms_units=10)
    torch.save({"model": VMDNN(cfg).state_dict(), "config": asdict(cfg)}, tmp_path / "small.pt")
    return str(tmp_path / "small.pt")


BAD = {
    "unknown condition": (["-c", "lstm"], "unknown condition 'lstm'"),
    "missing folder": (["-c", "cnn-fast", "--data", "nowhere"], "nowhere: no such data folder"),
    "empty folder": (["-c", "cnn-fast", "--data", "empty"], "empty: no trial files"),
    "epochs 0": (["-c", "cnn-fast", "--epochs", "0"], "--epochs must be > 0, got 0"),
    "epochs negative": (["-c", "cnn-fast", "--epochs", "-3"], "--epochs must be > 0, got -3"),
    "unknown recipe": (["-c", "cnn-fast", "--recipe", "fast"], "unknown training recipe 'fast'"),
    "threads 0": (["-c", "cnn-fast", "--threads", "0"], "--threads must be 1 to 16, got 0"),
    "corrupt mcap": (["-c", "cnn-fast", "--data", "broken"], "trial_0009.mcap: not an MCAP file"),
    "wrong-shape init": (["-c", "mstnn-slow", "--init", "{small}"], "pfc_from_vs.weight has shape (20, 8, 3, 5), this model needs (80, 8, 3, 5) (it has --units 20,10,50"),
    "init not a checkpoint": (["-c", "cnn-fast", "--init", "data/tr/trial_0000.mcap"], "not a readable checkpoint"),
    "init missing": (["-c", "cnn-fast", "--init", "nope.pt"], "nope.pt: no checkpoint there"),
    "other condition in out": (["-c", "cnn-fast", "--out", "runs/mstnn-slow"], "delete runs/mstnn-slow to start fresh"),
}  # fmt: skip


@pytest.mark.parametrize("case", list(BAD))
def test_bad_inputs_are_one_line_errors(tr, case):
    (tr / "empty").mkdir()
    write_folder(tr / "broken", n=1)
    (tr / "broken" / "trial_0009.mcap").write_bytes(b"\x00" * 500)
    if case == "other condition in out":
        assert vmdnn("train", "-c", "mstnn-slow", "--epochs", "1", "--batch-size", "4").exit_code == 0
    args, message = BAD[case]
    r = vmdnn("train", *[bad_init(tr) if a == "{small}" else a for a in args])
    assert r.exit_code != 0 and isinstance(r.exception, SystemExit)
    assert "Traceback" not in r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], r.output


def test_pretrain_bad_inputs(tr):
    r = vmdnn("pretrain", "--condition", "lstm")
    assert r.exit_code == 2 and r.output.strip().startswith("error: unknown condition")
    r = vmdnn("pretrain", "--condition", "cnn-fast", "--data", "nowhere")
    assert r.exit_code == 2 and "nowhere: no such data folder" in r.output
    r = vmdnn("pretrain", "--epochs", "0")
    assert r.exit_code == 2 and "--epochs must be > 0" in r.output


def test_rehearsal_and_jitter(tr):
    write_folder(tr / "data" / "pretrain", "grasp", n=2)
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--rehearse", "data/pretrain", "--jitter", "0.5")
    assert r.exit_code == 0, r.output
    assert "rehearsal: 2 grasp trials" in r.output and "image jitter 0.5" in r.output
    out = tr / "runs" / "cnn-fast"
    fit = json.loads((out / "fit.json").read_text())
    assert fit["rehearse"] == "data/pretrain" and fit["rehearsal_trials"] == 2
    assert fit["n_trials"] == 4  # the open-loop fit is on TR alone
    assert json.loads((out / "config.json").read_text())["train"]["jitter"] == 0.5
    # more epochs on the run (DAgger rounds) keep its recipe
    assert train_run.recipe_of(out) == {
        "batch_size": 2, "lr": 2e-3, "augment": 0.5, "attend_weight": 1.0, "jitter": 0.5,
        "freeze_vision": False, "rehearse": "data/pretrain", "swap": 0.0, "stretch": 0.0, "scale": 0.0, "scale_chance": 1.0,
        "ema": 0.0,
        "gesture_loss": 0.0, "pfc_noise": 0.0, "warp": 0.0, "tilted_repeat": 1, "rehearse_draw": 0, "layouts_draw": 0, "decoupled_decay": 0.0,
        "grad_clip": 0.0, "blind": 0.0, "donors": "none", "units": "80,120,200", "layouts": "none",
    }  # fmt: skip
    # by default the pretrain split beside data/tr is rehearsed; 'none' and the paper recipe do not
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "auto")
    assert r.exit_code == 0 and "rehearsal: 2 grasp trials" in r.output and "image jitter 1" in r.output
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "off", "--rehearse", "none", "--jitter", "0")
    assert r.exit_code == 0 and "rehearsal" not in r.output and "jitter" not in r.output, r.output
    assert train_run.recipe_of(tr / "off")["rehearse"] == "none"
    r = vmdnn("train", "-c", "cnn-fast", "--recipe", "paper", "--epochs", "1", "--out", "paper")
    assert r.exit_code == 0 and "rehearsal" not in r.output and "jitter" not in r.output, r.output
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "other", "--rehearse", "data/tr")
    assert r.exit_code != 0 and "Traceback" not in r.output and r.output.startswith("error: ")
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "other", "--jitter", "2")
    assert r.exit_code != 0 and "jitter must be in 0..1" in r.output


def test_layouts_folder_joins_the_trials(tr):
    """data/layouts beside data/tr is trained with it by default; --layouts none and the paper recipe do not."""
    write_folder(tr / "data" / "layouts", n=2, start=100)
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--rehearse", "none")
    assert r.exit_code == 0, r.output
    assert "data: 6 trials of 120 steps from data/tr (4) and data/layouts (2)" in r.output
    out = tr / "runs" / "cnn-fast"
    fit = json.loads((out / "fit.json").read_text())
    assert fit["layouts"] == "data/layouts" and fit["layout_trials"] == 2 and fit["n_trials"] == 6
    assert train_run.recipe_of(out)["layouts"] == "data/layouts"
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "off", "--layouts", "none")
    assert r.exit_code == 0 and "data: 4 trials of 120 steps from data/tr" in r.output and "layouts" not in r.output
    assert train_run.recipe_of(tr / "off")["layouts"] == "none"
    assert json.loads((tr / "off" / "config.json").read_text())["data"] == {"data": "data/tr", "layouts": None}
    r = vmdnn("train", "-c", "cnn-fast", "--epochs", "3", "--batch-size", "2", "--out", "off")  # resumed: now beside
    assert r.exit_code == 0 and "trained with layouts none (now data/layouts)" in r.output, r.output
    r = vmdnn("train", "-c", "cnn-fast", "--recipe", "paper", "--epochs", "1", "--out", "paper")
    assert r.exit_code == 0 and "layouts" not in r.output, r.output
    for bad, message in (("nowhere", "nowhere: no such data folder"), ("data/tr", "the same folder as --data")):
        r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "bad", "--layouts", bad)
        assert r.exit_code != 0 and message in r.output and "Traceback" not in r.output, r.output


def test_weight_average_option(tr):
    """--ema writes the weights' moving average as model.pt; DAgger rounds keep it; bad values are one line."""
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--ema", "0.99", "--rehearse", "none")
    assert r.exit_code == 0 and "weight average: model.pt holds the weights' moving average (decay 0.99" in r.output
    out = tr / "runs" / "cnn-fast"
    assert train_run.recipe_of(out)["ema"] == 0.99
    assert set(load_checkpoint(out / "model.pt")) >= {"model", "train_model", "ema_updates"}
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "bad", "--ema", "1")
    assert r.exit_code != 0 and "Traceback" not in r.output and "ema must be in 0..1" in r.output, r.output


@pytest.mark.parametrize(
    "condition, option, value, key, note, bad, message",
    [
        ("cnn-slow", "--pfc-noise", 0.05, "pfc_noise", "PFC noise 0.05: PFC's state kicked", "-1",
         "pfc_noise must be >= 0"),
        ("cnn-fast", "--warp", 0.3, "warp",
         "time warp 0.3: each drawn trial's gesture phase bent in time by an exponent in 0.77..1.30", "2",
         "warp must be in 0..1"),
        ("mstnn-slow", "--blind", 0.3, "blind",
         "blind 0.3: a drawn trial's input blanked with that chance from a step in 61..100 to its end", "1.5",
         "blind must be in 0..1"),
    ],
)  # fmt: skip
def test_recipe_option_is_noted_recorded_and_kept(tr, condition, option, value, key, note, bad, message):
    """--pfc-noise, --warp, --blind: noted, recorded in config.json and kept by DAgger rounds; a bad value is one line."""
    r = vmdnn("train", "-c", condition, *TINY, option, str(value), "--rehearse", "none")
    assert r.exit_code == 0 and note in r.output, r.output
    out = tr / "runs" / condition
    assert json.loads((out / "config.json").read_text())["train"][key] == value
    assert train_run.recipe_of(out)[key] == value
    r = vmdnn("train", "-c", condition, *TINY, "--out", "bad", option, bad)
    assert r.exit_code != 0 and "Traceback" not in r.output and message in r.output, r.output


def test_units_pretrain_and_train_a_wider_network(tr):
    """--units: pretrain and train another size; noted, stored, kept by DAgger; the paper's init refused."""
    write_folder(tr / "data" / "pretrain", "grasp", n=2)
    write_folder(tr / "data" / "pretrain", "gesture", n=4)
    r = vmdnn("pretrain", "--epochs", "1", "-c", "mstnn-slow", "--units", "24,36,60", "--out", "runs/pre-wide")
    assert r.exit_code == 0, r.output
    wide = tr / "runs" / "pre-wide" / "mstnn-slow" / "model.pt"
    assert load_checkpoint(wide)["config"]["mf_units"] == 60
    r = vmdnn("pretrain", "--epochs", "1", "-c", "mstnn-slow", "--units", "20,30,50", "--out", "runs/pre-wide")
    assert r.exit_code != 0 and "--units 24,36,60, not 20,30,50" in r.output, r.output
    r = vmdnn("pretrain", "--epochs", "1", "-c", "mstnn-slow", "--units", "20,30")
    assert r.exit_code != 0 and "--units '20,30': give three positive whole numbers" in r.output, r.output

    r = vmdnn("train", "-c", "mstnn-slow", *TINY, "--units", "24,36,60", "--init", wide, "--rehearse", "none")
    assert r.exit_code == 0, r.output
    assert "units: PFC, M_S, M_F 24,36,60 (the paper's 20,30,50" in r.output
    out = tr / "runs" / "mstnn-slow"
    ckpt = load_checkpoint(out / "model.pt")
    assert (ckpt["config"]["pfc_units"], ckpt["config"]["ms_units"]) == (24, 36)
    assert ckpt["model"]["pfc_rec.weight"].shape == (24, 24 + 36)  # from PFC and M_S
    assert train_run.recipe_of(out)["units"] == "24,36,60"
    r = vmdnn("train", "-c", "mstnn-slow", "--epochs", "3", "--batch-size", "2")  # resumed without --units
    assert r.exit_code != 0 and "--units 24,36,60, not 80,120,200" in r.output, r.output
    # the paper-sized pretraining cannot start a wider network: one line that says what to do
    r = vmdnn("pretrain", "--epochs", "1", "-c", "mstnn-slow")
    assert r.exit_code == 0, r.output
    r = vmdnn("train", "-c", "mstnn-slow", *TINY, "--units", "24,36,60", "--out", "runs/w2")
    lines = r.output.strip().splitlines()
    assert r.exit_code != 0 and len(lines) == 1 and "pretrain with the same --units" in lines[0], r.output


def test_cued_rehearsal(tr):
    """A folder of cued grasps (the cued split) is rehearsed as such, beside TR's trials."""
    write_folder(tr / "data" / "cued", "cued", n=3)
    write_folder(tr / "data" / "cued", "grasp", n=1)  # another kind in the folder is not rehearsed
    assert train_run.rehearsal_kind(tr / "data" / "cued") == "cued"
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--rehearse", "data/cued")
    assert r.exit_code == 0 and "rehearsal: 3 cued grasps" in r.output, r.output
    assert json.loads((tr / "runs" / "cnn-fast" / "fit.json").read_text())["rehearsal_trials"] == 3


def test_screen_swap(tr):
    """--swap pastes the pretrain clips' and the trials' own gesture phases; the recipe keeps it."""
    write_folder(tr / "data" / "pretrain", "gesture", n=4)
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--swap", "0.5", "--rehearse", "none")
    assert r.exit_code == 0, r.output
    assert "screen swap: the gesture phases of 4 trials' and 4 clips from data/pretrain" in r.output
    assert train_run.recipe_of(tr / "runs" / "cnn-fast")["swap"] == 0.5
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "stretched", "--swap", "0", "--stretch", "0.15",
              "--rehearse", "none")  # fmt: skip
    assert r.exit_code == 0 and "screen stretch: each drawn trial's screen picture 0.85-1.15" in r.output, r.output
    assert "screen swap" not in r.output
    assert train_run.recipe_of(tr / "stretched")["stretch"] == 0.15
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "bad", "--stretch", "0.7")
    assert r.exit_code != 0 and "stretch must be in 0..0.5" in r.output
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "scaled", "--swap", "0", "--scale", "0.12",
              "--scale-chance", "1", "--rehearse", "none")  # fmt: skip
    assert r.exit_code == 0 and "screen scale: each drawn trial's screen picture 0.88-1.12 times its size" in r.output, r.output
    assert "screen swap" not in r.output and "screen stretch" not in r.output
    assert train_run.recipe_of(tr / "scaled")["scale"] == 0.12
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "bad", "--scale", "-0.1")
    assert r.exit_code != 0 and "scale must be in 0..0.5" in r.output
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "halfscaled", "--swap", "0", "--scale", "0.12",
              "--scale-chance", "0.5", "--rehearse", "none")  # fmt: skip
    assert r.exit_code == 0 and "screen scale: with chance 0.5 a drawn trial's screen picture 0.88-1.12" in r.output, r.output
    assert train_run.recipe_of(tr / "halfscaled")["scale_chance"] == 0.5
    assert train_run.recipe_of(tr / "scaled")["scale_chance"] == 1.0
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "bad", "--scale", "0", "--scale-chance", "0.5")
    assert r.exit_code != 0 and "--scale-chance 0.5: the screen is not scaled (give --scale above 0)" in r.output, r.output
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "bad", "--scale", "0.1", "--scale-chance", "2")
    assert r.exit_code != 0 and "scale_chance must be in 0..1" in r.output, r.output
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "bad", "--swap", "1.5")
    assert r.exit_code != 0 and "swap must be in 0..1" in r.output
    # on by default (0.5) when the clips are there, off in the paper recipe
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "default", "--rehearse", "none")
    assert r.exit_code == 0 and "with chance 0.5" in r.output, r.output
    assert "screen scale: with chance 0.5 a drawn trial's screen picture 0.88-1.12" in r.output, r.output
    assert train_run.recipe_of(tr / "default")["swap"] == 0.5
    assert (train_run.recipe_of(tr / "default")["scale"], train_run.recipe_of(tr / "default")["scale_chance"]) == (0.12, 0.5)
    r = vmdnn("train", "-c", "cnn-fast", "--recipe", "paper", "--epochs", "1", "--out", "paper")
    assert r.exit_code == 0 and "screen swap" not in r.output and "screen scale" not in r.output, r.output
    for p in (tr / "data" / "pretrain").glob("gesture_*.mcap"):
        p.unlink()
    # without clips: the default is off with a note, an explicit --swap refused in one line
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "noclips", "--rehearse", "none")
    assert r.exit_code == 0 and "screen swap off: no pretrain gesture clips" in r.output, r.output
    assert "screen scale off: no pretrain gesture clips" in r.output, r.output
    assert train_run.recipe_of(tr / "noclips")["swap"] == 0.0 and train_run.recipe_of(tr / "noclips")["scale"] == 0.0
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "bad", "--swap", "0.5")
    assert r.exit_code != 0 and "--swap needs the pretrain split's gesture clips" in r.output, r.output
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "bad", "--stretch", "0.1")
    assert r.exit_code != 0 and "--stretch needs the pretrain split's gesture clips" in r.output, r.output
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "bad", "--scale", "0.1")
    assert r.exit_code != 0 and "--scale needs the pretrain split's gesture clips" in r.output, r.output


def test_donors_join_the_screen_swap(tr):
    """--donors adds other gesture-clip folders (the virtual split) to the swap's donors; recorded in
    fit.json and kept by DAgger rounds; a folder without clips, or the swap off, is one line."""
    write_folder(tr / "data" / "pretrain", "gesture", n=4)
    write_folder(tr / "data" / "virtual", "gesture", n=3)
    write_folder(tr / "data" / "more", "gesture", n=2)
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--rehearse", "none", "--donors", "data/virtual,data/more")
    assert r.exit_code == 0, r.output
    assert ("screen swap: the gesture phases of 4 trials' and 4 clips from data/pretrain, 3 from data/virtual, "
            "2 from data/more, pasted") in r.output  # fmt: skip
    out = tr / "runs" / "cnn-fast"
    assert json.loads((out / "fit.json").read_text())["donors"] == ["data/virtual", "data/more"]
    assert train_run.recipe_of(out)["donors"] == ["data/virtual", "data/more"]
    job = train_run.prepare_training("cnn-fast", data="data/tr", out=tr / "job", epochs=1, rehearse="none",
                                     donors=["data/virtual"])  # fmt: skip
    assert len(job.screens.clips) == 4 + 4 + 3 and job.donors == ["data/virtual"]
    assert job.screens.clip_gestures.shape == (11,)
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "plain", "--rehearse", "none")
    assert r.exit_code == 0 and "from data/virtual" not in r.output
    assert train_run.recipe_of(tr / "plain")["donors"] == "none"
    for args, message in (
        (["--donors", "data/tr"], "--donors: no gesture clips in data/tr"),
        (["--donors", "data/nowhere"], "--donors: no gesture clips in data/nowhere"),
        (["--donors", "data/virtual", "--swap", "0"], "--donors: the clips are pasted by the screen swap"),
    ):
        r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "bad", "--rehearse", "none", *args)
        assert r.exit_code != 0 and "Traceback" not in r.output and message in r.output, (args, r.output)
    for p in (tr / "data" / "pretrain").glob("gesture_*.mcap"):  # without the pretrain clips: said so
        p.unlink()
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "bad", "--rehearse", "none", "--donors", "data/virtual")
    assert r.exit_code != 0 and "--donors needs the pretrain split's gesture clips" in r.output, r.output


def test_gesture_loss_keeps_pretraining_on(tr):
    """--gesture-loss trains pretraining's gesture reading beside the trials; the run keeps its head,
    its recipe, and refuses to resume the other way; without clips an explicit one is refused."""
    write_folder(tr / "data" / "pretrain", "gesture", n=4)
    r = vmdnn("train", "-c", "mstnn-fast", *TINY, "--gesture-loss", "1", "--swap", "0", "--rehearse", "none")
    assert r.exit_code == 0 and "gesture loss 1: pretraining's gesture reading" in r.output, r.output
    assert "on the 8 gesture phases of the trials and clips" in r.output and "screen swap" not in r.output
    out = tr / "runs" / "mstnn-fast"
    record = json.loads((out / "log.jsonl").read_text().splitlines()[-1])
    assert record["gesture_ce"] > 0 and 0 <= record["gesture_acc"] <= 1
    ckpt = load_checkpoint(out / "model.pt")
    assert set(ckpt["gesture_head"]) == {"weight", "bias"} and ckpt["train_config"]["gesture_loss"] == 1
    assert train_run.recipe_of(out)["gesture_loss"] == 1
    r = vmdnn("train", "-c", "mstnn-fast", "--epochs", "3", "--batch-size", "2", "--gesture-loss", "2",
              "--swap", "0", "--rehearse", "none")  # fmt: skip
    assert r.exit_code == 0 and "resuming" in r.output, r.output  # another weight, the same parameters
    r = vmdnn("train", "-c", "mstnn-fast", "--epochs", "4", "--batch-size", "2", "--swap", "0", "--rehearse", "none")
    assert r.exit_code != 0 and "Traceback" not in r.output and "(--gesture-loss on / off)" in r.output, r.output
    r = vmdnn("train", "-c", "mstnn-fast", *TINY, "--out", "bad", "--gesture-loss", "-1")
    assert r.exit_code != 0 and "gesture_loss must be >= 0" in r.output, r.output
    for p in (tr / "data" / "pretrain").glob("gesture_*.mcap"):
        p.unlink()
    r = vmdnn("train", "-c", "mstnn-fast", *TINY, "--out", "bad", "--gesture-loss", "1")
    assert r.exit_code != 0 and "--gesture-loss needs the pretrain split's gesture clips" in r.output, r.output


def test_freeze_vision_keeps_the_convolutions(tr):
    r = vmdnn("train", "-c", "mstnn-slow", "--epochs", "1", "--batch-size", "2", "--out", "a")
    assert r.exit_code == 0, r.output
    r = vmdnn("train", "-c", "mstnn-slow", *TINY, "--init", "a/model.pt", "--out", "b", "--freeze-vision")
    assert r.exit_code == 0, r.output
    before, after = load_checkpoint(tr / "a" / "model.pt")["model"], load_checkpoint(tr / "b" / "model.pt")["model"]
    for name in before:
        same = torch.equal(before[name], after[name])
        assert same == name.startswith(("vf.", "vs.")), name  # V_F, V_S kept; the rest (PFC's kernel too) learns
    r = vmdnn("train", "-c", "mstnn-slow", "--epochs", "3", "--batch-size", "2", "--out", "b")
    assert r.exit_code != 0 and "freeze_vision True, not False" in r.output and "Traceback" not in r.output


def test_rehearse_draw(tr):
    """--rehearse-draw K: an epoch draws every trial and K of the rehearsed ones, afresh each epoch."""
    from vmdnn_cli.training import epoch_order

    write_folder(tr / "data" / "pretrain", "grasp", n=3)
    r = vmdnn("train", "-c", "cnn-fast", "--epochs", "3", "--batch-size", "2", "--rehearse-draw", "1")
    assert r.exit_code == 0, r.output
    assert "rehearsal: 3 grasp trials" in r.output and "(1 of them an epoch)" in r.output, r.output
    out = tr / "runs" / "cnn-fast"
    assert [json.loads(line)["drawn"] for line in (out / "log.jsonl").read_text().splitlines()] == [5, 5, 5]
    assert train_run.recipe_of(out)["rehearse_draw"] == 1
    assert json.loads((out / "fit.json").read_text())["rehearsal_trials"] == 3
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "all")  # default: all of them
    assert r.exit_code == 0 and "of them an epoch" not in r.output, r.output
    assert json.loads((tr / "all" / "log.jsonl").read_text().splitlines()[0])["drawn"] == 7
    # the epoch's rows: all of 0..first-1, k distinct of the rest, another k the next epochs
    subsets = set()
    for epoch in range(1, 30):
        order = epoch_order(10, None, 0, epoch, (6, 2)).tolist()
        assert len(order) == 8 and sorted(order)[:6] == list(range(6)) and len(set(order)) == 8
        subsets.add(tuple(sorted(order)[6:]))
    assert len(subsets) > 5
    reps = torch.tensor([1, 2, 1, 3, 1])  # with --tilted-repeat: a drawn rehearsed row keeps its count
    assert sorted(epoch_order(5, reps, 0, 1, (3, 5)).tolist()) == [0, 1, 1, 2, 3, 3, 3, 4]
    assert all(len(epoch_order(5, reps, 0, e, (3, 1))) in (5, 7) for e in range(1, 10))
    assert torch.equal(epoch_order(10, None, 0, 1, (6, 4)), epoch_order(10, None, 0, 1))  # k >= all: as before
    for args, message in ((("--rehearse", "none", "--rehearse-draw", "2"), "no trials are rehearsed"),
                          (("--rehearse-draw", "-1"), "rehearse_draw must be >= 0")):  # fmt: skip
        r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "bad", *args)
        assert r.exit_code != 0 and "Traceback" not in r.output and message in r.output, r.output


def test_layouts_draw(tr):
    """--layouts-draw K: an epoch draws every TR trial and K of the layouts trials, afresh each epoch."""
    from vmdnn_cli.training import epoch_order

    write_folder(tr / "data" / "layouts", n=3, start=100)
    r = vmdnn("train", "-c", "cnn-fast", "--epochs", "3", "--batch-size", "2", "--rehearse", "none", "--layouts-draw", "1")
    assert r.exit_code == 0, r.output
    assert "layouts: 1 of the 3 drawn an epoch" in r.output, r.output
    out = tr / "runs" / "cnn-fast"
    assert [json.loads(line)["drawn"] for line in (out / "log.jsonl").read_text().splitlines()] == [5, 5, 5]
    assert train_run.recipe_of(out)["layouts_draw"] == 1
    # rows 2..5 drawn 2 an epoch, 8..9 (the rehearsal, drawn after) 1; the rest always
    subsets = set()
    for epoch in range(1, 30):
        order = epoch_order(10, None, 0, epoch, (8, 1), [(2, 6, 2)]).tolist()
        assert len(order) == 7 == len(set(order)) and {0, 1, 6, 7} <= set(order), order
        assert len(set(order) & {2, 3, 4, 5}) == 2 and len(set(order) & {8, 9}) == 1, order
        subsets.add(tuple(sorted(set(order) & {2, 3, 4, 5})))
    assert len(subsets) > 3
    assert torch.equal(epoch_order(10, None, 0, 1, (6, 2), [(0, 6, 6)]), epoch_order(10, None, 0, 1, (6, 2)))
    for args, message in ((("--layouts", "none", "--layouts-draw", "2"), "no layouts trials are trained"),
                          (("--layouts-draw", "-1"), "layouts_draw must be >= 0")):  # fmt: skip
        r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "bad", *args)
        assert r.exit_code != 0 and "Traceback" not in r.output and message in r.output, r.output


def test_decoupled_decay(tr):
    """--decoupled-decay D trains with AdamW's decay, says so, records it; refused without Adam."""
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--decoupled-decay", "0.05")
    assert r.exit_code == 0, r.output
    assert "decoupled weight decay 0.05" in r.output, r.output
    assert train_run.recipe_of(tr / "runs" / "cnn-fast")["decoupled_decay"] == 0.05
    for args, message in ((("--recipe", "paper"), "decoupled_decay needs the 'adam' optimizer"),
                          ((), "decoupled_decay must be in 0..1")):  # fmt: skip
        bad = "1.5" if not args else "0.03"
        r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "bad", "--decoupled-decay", bad, *args)
        assert r.exit_code != 0 and "Traceback" not in r.output and message in r.output, r.output


def test_grad_clip(tr):
    """--grad-clip G clips each update's gradient, says so, records it; a negative bound is refused."""
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--grad-clip", "0.5")
    assert r.exit_code == 0, r.output
    assert "gradient clipped to a global norm of 0.5" in r.output, r.output
    assert train_run.recipe_of(tr / "runs" / "cnn-fast")["grad_clip"] == 0.5
    record = json.loads((tr / "runs" / "cnn-fast" / "log.jsonl").read_text().splitlines()[-1])
    assert record["grad_norm_max"] >= record["grad_norm"] > 0
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "bad", "--grad-clip", "-1")
    assert r.exit_code != 0 and "Traceback" not in r.output and "grad_clip" in r.output, r.output


def test_tilted_repeat(tr):
    """--tilted-repeat K draws the trials whose tutor grasp was tilted K times an epoch; noted, kept."""
    from test_dataset import make_trial

    from vmdnn_cli.training import epoch_order
    from vmdnn_cli.trial_log import write_trial

    for i, tilt in enumerate((0.0, 45.0, 15.0, 30.0)):  # the plan's tilt, as `vmdnn collect` records it
        trial = replace(make_trial("trial", i), info={"source": "tutor", "plan": {"tilt": tilt}})
        write_trial(tr / "data" / "tr" / f"trial_{i:04d}.mcap", trial)
    job = train_run.prepare_training("cnn-fast", rehearse="none", epochs=2, batch_size=2, tilted_repeat=3)
    assert job.repeats.tolist() == [1, 3, 1, 3]
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--tilted-repeat", "3", "--rehearse", "none")
    assert r.exit_code == 0, r.output
    assert "tilted grasps: 2 of 4 trials (the tutor's fingers pitched 30 deg or more) drawn 3 times an epoch" in r.output
    out = tr / "runs" / "cnn-fast"
    assert json.loads((out / "config.json").read_text())["train"]["tilted_repeat"] == 3
    assert train_run.recipe_of(out)["tilted_repeat"] == 3
    # the epoch's draws: each row its count, shuffled; without repeats the order of before the option
    order = epoch_order(4, job.repeats, 0, 1)
    assert sorted(order.tolist()) == [0, 1, 1, 1, 2, 3, 3, 3]
    assert torch.equal(epoch_order(4, None, 0, 1), torch.randperm(4, generator=torch.Generator().manual_seed(1)))
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "bad", "--tilted-repeat", "0")
    assert r.exit_code != 0 and "Traceback" not in r.output and "tilted_repeat must be >= 1" in r.output, r.output
    write_folder(tr / "data" / "old", n=2)  # trial files without the plan's tilt
    r = vmdnn("train", "-c", "cnn-fast", *TINY, "--out", "old", "--data", "data/old", "--tilted-repeat", "2",
              "--rehearse", "none")  # fmt: skip
    assert r.exit_code == 0 and "none found (trial files without the plan's tilt?)" in r.output, r.output
