"""One end-to-end training run of a condition (`vmdnn train`): seed, data, init, BPTT, open-loop fit.

    >>> from vmdnn_cli.train_run import prepare_training, run_training
    >>> job = prepare_training("mstnn-slow", data="data/tr", epochs=10)   # validates, loads, inits
    >>> print(*job.notes, sep="\\n")
    >>> result = run_training(job)          # writes runs/mstnn-slow/{model,config,log,fit}...
    >>> result.fit["joint_err_deg"]         # median open-loop joint error on the training set (deg)

`prepare_training` checks everything a user can get wrong before any epoch runs (condition, recipe,
data, --init, a checkpoint of another condition in the output folder) and raises a one-line
VMDNNError; `run_training` trains through `training.train` (which resumes from `<out>/model.pt`),
then runs `open_loop_fit` and writes `<out>/fit.json`. Progress goes to a callback
`on_progress(stage, epoch, epochs, record)`: called once with record None before the first epoch
(epoch = the epoch resumed from), then after every epoch with the training log's record.
"""

from __future__ import annotations

import json
import random
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from vmdnn_cli import robot
from vmdnn_cli.augment import BLIND_FROM, ScreenDonors
from vmdnn_cli.channels import CHANNELS, FOVEATION, GRASP, N_JOINTS
from vmdnn_cli.dataset import TrialSet, collected_hand, join_trials, load_trials
from vmdnn_cli.encoding import decode
from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.model import VMDNN, load_vision
from vmdnn_cli.model_config import ModelConfig, get_condition, parse_units, units_of
from vmdnn_cli.spec import GESTURES
from vmdnn_cli.timeline import PHASES
from vmdnn_cli.train_config import TILTED, TrainConfig, get_train_config
from vmdnn_cli.training import (
    CHECKPOINT,
    TrainResult,
    load_checkpoint,
    to_float_images,
    train,
    write_json_atomic,
)
from vmdnn_cli.trial_log import read_spec

TRAIN_DATA = Path("data/tr")  # `vmdnn collect --split tr`
PRETRAIN_SPLIT = "pretrain"  # data/pretrain beside data/tr: the grasp trials rehearsed by default
LAYOUTS_SPLIT = "layouts"  # data/layouts beside data/tr: more two-object trials, trained beside TR by default
RUNS = Path("runs")  # runs/<condition>/
PRETRAIN_RUNS = RUNS / "pretrain"  # runs/pretrain/<condition>/model.pt: the default --init
PRETRAIN_SUMMARY = "pretrain.json"  # what `vmdnn pretrain` writes beside that model.pt
FIT = "fit.json"

OnProgress = Callable[[str, int, int, dict | None], None]  # (stage, epoch, epochs, record or None)


def seed_everything(seed: int) -> None:
    """Seed Python's, numpy's and torch's generators (the model's initial weights come from torch's)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def checkpoint_epoch(path: Path, cfg: ModelConfig, option: str = "--out") -> int:
    """Epochs done by the checkpoint at `path` (0 if none); VMDNNError if it belongs to another model."""
    return resume_point(path, cfg, option)[0]


def resume_point(path: Path, cfg: ModelConfig, option: str = "--out") -> tuple[int, dict]:
    """checkpoint_epoch's epochs and the train config the checkpoint was trained with ({} if none),
    from one read of the file."""
    if not path.exists():
        return 0, {}
    ckpt = load_checkpoint(path)
    if ckpt["config"] != asdict(cfg):
        other = ckpt.get("condition")
        their_units = units_of(ckpt["config"])
        if other != cfg.condition:
            what = f"condition '{other}', not '{cfg.condition}'"
        elif their_units != units_of(cfg):
            what = f"--units {their_units}, not {units_of(cfg)}"
        else:
            what = "another model config"
        raise VMDNNError(
            f"{path} is a checkpoint of {what}; pass another {option} or delete {path.parent} to start fresh"
        )
    return int(ckpt.get("epoch", 0)), ckpt.get("train_config", {})


def init_from(model: VMDNN, path: Path) -> str:
    """Load the checkpoint at `path` into `model`; return a note. A vision.pt gives the vision pathway only.

    VMDNNError when it is not a checkpoint or a parameter's shape differs from the model's.
    """
    ckpt = load_checkpoint(path)
    state, own = ckpt["model"], model.state_dict()
    if not isinstance(state, dict):
        raise VMDNNError(f"{path}: not a vmdnn checkpoint ('model' is not a state dict)")
    vision_only = ckpt.get("kind") == "vision"
    wanted = [k for k in own if not vision_only or k.startswith(("vf.", "vs.", "pfc_from_vs."))]
    missing = [k for k in wanted if k not in state]
    if missing:
        raise VMDNNError(f"{path}: not a checkpoint of this model (no {', '.join(missing[:3])})")
    for k in wanted:
        value = state[k]
        if not isinstance(value, torch.Tensor) or value.shape != own[k].shape:
            got = tuple(value.shape) if isinstance(value, torch.Tensor) else type(value).__name__
            their_units = units_of(ckpt["config"])
            hint = (
                f" (it has --units {their_units}, this model {units_of(model.cfg)}: pretrain with the same --units "
                "and pass its model.pt as --init)"
                if their_units != units_of(model.cfg)
                else ""
            )
            raise VMDNNError(f"{path}: {k} has shape {got}, this model needs {tuple(own[k].shape)}{hint}")
    if vision_only:
        load_vision(model, state)
    else:
        model.load_state_dict({k: state[k] for k in own})
    what = "vision pathway" if vision_only else f"all parameters, epoch {ckpt.get('epoch', '?')}"
    epochs = ckpt.get("train_config", {}).get("epochs")
    if not vision_only and epochs and ckpt.get("epoch", 0) < epochs:
        what += f" of {epochs}: an unfinished run"
    note = f"init: {path} ({what})"
    if ckpt.get("condition") not in (None, model.cfg.condition):
        note += f"; note: it was trained as condition '{ckpt['condition']}'"
    return note


def open_loop_fit(model: VMDNN, trials: TrialSet, batch_size: int = 20) -> dict:
    """Run `model` in sequence mode on the recorded images and compare its decoded outputs with the
    recorded commands: median |error| over all trials and steps, for the 9 joints together (degrees),
    grasp and foveation (levels), and per channel."""
    device = next(model.parameters()).device
    was_training = model.training
    model.eval()
    errors = []
    with torch.no_grad():
        for i in range(0, len(trials), batch_size):
            log_probs = model(to_float_images(trials.images[i : i + batch_size], device))  # (B, T, 11, 10)
            predicted = decode(log_probs.exp()).cpu()  # (B, T, 11)
            errors.append((predicted - trials.commands[i : i + batch_size]).abs())
    model.train(was_training)
    err = torch.cat(errors)  # (N, T, 11)
    joints = err[..., :N_JOINTS]
    by_phase = {}
    for phase, (first, last) in PHASES.items():  # the median hides the moving phases: report each
        if first <= trials.n_steps:
            by_phase[phase] = joints[:, first - 1 : min(last, trials.n_steps)].median().item()
    # the pose the hand closes in (the grasp phase's middle step): the largest arm-joint error of
    # each trial, median and 90th percentile over the trials (a grasp misses when any joint is off)
    grasp_step = min(sum(PHASES["grasp"]) // 2, trials.n_steps) - 1
    pose = err[:, grasp_step, :7].amax(dim=-1)
    return {
        "n_trials": len(trials),
        "n_steps": trials.n_steps,
        "grasp_pose_err_deg": pose.median().item(),
        "grasp_pose_err_deg_p90": torch.quantile(pose.float(), 0.9).item(),
        "joint_err_deg": joints.median().item(),
        "joint_err_deg_p95": torch.quantile(joints.reshape(-1).float(), 0.95).item(),
        "joint_err_deg_by_phase": by_phase,
        "grasp_err": err[..., GRASP].median().item(),
        "foveation_err": err[..., FOVEATION].median().item(),
        "per_channel": {name: err[..., i].median().item() for i, name in enumerate(CHANNELS)},
    }


@dataclass
class TrainJob:
    """Everything `run_training` needs, checked and loaded."""

    condition: str
    model: VMDNN  # initialised (seeded, --init loaded); a resumed run loads the checkpoint over it
    trials: TrialSet
    cfg: TrainConfig
    out: Path
    init: str  # what the weights started from: a path or "scratch" (kept across resumes in config.json)
    start_epoch: int  # epochs already done in out/model.pt
    notes: list[str] = field(default_factory=list)  # lines worth printing before training
    alternates: tuple[torch.Tensor, torch.Tensor] | None = None  # perturbed images, base index
    rehearsal: TrialSet | None = None  # grasp trials trained beside `trials` (--rehearse)
    screens: ScreenDonors | None = None  # other performances of each row's gesture (--swap)
    repeats: torch.Tensor | None = None  # draws an epoch per row, trials then rehearsal (--tilted-repeat)
    donors: list[str] = field(default_factory=list)  # the --donors folders among them
    changed: str = ""  # a resumed checkpoint's recipe settings that differ from cfg (changed_settings)


@dataclass
class TrainRunResult:
    out: Path
    train: TrainResult
    fit: dict
    files: list[Path]


def prepare_training(
    condition: str,
    data: str | Path = TRAIN_DATA,
    init: str | Path | None = None,
    out: str | Path | None = None,
    recipe: str = "default",
    epochs: int | None = None,
    batch_size: int | None = None,
    lr: float | None = None,
    seed: int = 0,
    pretrain_runs: str | Path = PRETRAIN_RUNS,
    perturbed: str | Path | list | None = None,
    augment: float | None = None,
    attend_weight: float | None = None,
    jitter: float | None = None,
    rehearse: str | Path | None = None,
    freeze_vision: bool | None = None,
    swap: float | None = None,
    stretch: float | None = None,
    scale: float | None = None,
    scale_chance: float | None = None,
    ema: float | None = None,
    gesture_loss: float | None = None,
    pfc_noise: float | None = None,
    donors: str | Path | list | None = None,
    warp: float | None = None,
    tilted_repeat: int | None = None,
    rehearse_draw: int | None = None,
    layouts_draw: int | None = None,
    decoupled_decay: float | None = None,
    grad_clip: float | None = None,
    blind: float | None = None,
    num_threads: int | None = None,
    units: str | None = None,
    layouts: str | Path | None = None,
) -> TrainJob:
    """Validate options, seed, load the data and initialise the model; VMDNNError on bad input.

    `perturbed`: folders (a list, or comma-separated) of other executions of the same trials with the
    same teaching signal (`vmdnn collect --perturbed`, `--on-policy`); None uses `<data>-perturbed`
    and `<out>/onpolicy` where they exist, "none" trains on `data` alone. `augment` is the chance
    a drawn trial uses one of them (TrainConfig.augment). `jitter` sets TrainConfig.jitter.

    `rehearse`: a pretrain folder whose single-object grasp trials join the training set (random
    placements all over the workspace, where TR has 5 pair locations; not in the paper, see
    docs/training.md); None: `<data>/../pretrain` if the recipe rehearses (TrainConfig.rehearse)
    and it holds grasp trials; "none": TR alone. `rehearse_draw`: how many of them an epoch draws
    (TrainConfig.rehearse_draw; 0: all). `layouts_draw`: the same for the layouts trials
    (TrainConfig.layouts_draw).

    `donors`: more gesture-clip folders (a list, or comma-separated; `vmdnn collect --split virtual`)
    whose clips join the screen donors of --swap / --gesture-loss; None or "none": the pretrain
    clips and the trials' own only.

    `init`: a checkpoint (model.pt, or a vision.pt for the vision pathway only); None picks
    `<pretrain_runs>/<condition>/model.pt` if it exists, else trains from scratch; "none" forces scratch.

    `num_threads`: torch CPU threads (TrainConfig.num_threads; None or 0: half the cores, see
    training.set_threads); a resumed run may change it.

    `layouts`: a folder of more two-object trials (`vmdnn collect --split layouts`: random layouts,
    training subjects; not in the paper, docs/training.md) joined to `data`'s; None: `<data>/../layouts`
    when it holds trials and the recipe trains them (TrainConfig.layouts); "none": `data` alone (the paper's TR).

    `units`: "PFC,M_S,M_F" sizes (model_config.parse_units; None: DEFAULT_UNITS, 80,120,200). Another
    size than the pretrained init's needs an --init pretrained with the same units.
    """
    model_cfg = get_condition(condition, **parse_units(units))
    overrides = {
        k: v
        for k, v in (("epochs", epochs), ("batch_size", batch_size), ("lr", lr), ("augment", augment),
                     ("attend_weight", attend_weight), ("jitter", jitter),
                     ("freeze_vision", freeze_vision), ("swap", swap), ("stretch", stretch), ("scale", scale),
                     ("scale_chance", scale_chance),
                     ("ema", ema), ("gesture_loss", gesture_loss), ("pfc_noise", pfc_noise), ("warp", warp),
                     ("tilted_repeat", tilted_repeat), ("rehearse_draw", rehearse_draw),
                     ("layouts_draw", layouts_draw),
                     ("decoupled_decay", decoupled_decay), ("grad_clip", grad_clip), ("blind", blind), ("num_threads", num_threads))
        if v is not None
    }
    cfg = get_train_config(recipe, seed=seed, **overrides)
    if scale_chance is not None and scale_chance < 1 and cfg.scale <= 0:
        raise VMDNNError(f"--scale-chance {scale_chance:g}: the screen is not scaled (give --scale above 0)")
    out = Path(out) if out is not None else RUNS / condition
    start, trained_with = resume_point(out / CHECKPOINT, model_cfg)

    seed_everything(seed)  # once: the initial weights below, the trial order via cfg.seed
    model = VMDNN(model_cfg)
    default = Path(pretrain_runs) / condition / CHECKPOINT
    if init is not None and str(init).lower() == "none":
        init_path, init_note = None, "init: none (--init none): training from scratch"
    elif init is not None:
        init_path = Path(init)
        init_note = init_from(model, init_path)  # checked even when resuming: a bad --init is an error
    elif default.exists():
        init_path = default
        init_note = "" if start else init_from(model, default)  # not needed when resuming
    else:
        init_path = None
        init_note = f"init: none ({default} not found): training from scratch; `vmdnn pretrain` makes it"
    trials = load_trials(data, kind="trial")  # after the cheap checks: a bad --init fails fast
    if layouts is None and not cfg.layouts:
        layouts = "none"
    if layouts is None:
        beside = Path(data).with_name(LAYOUTS_SPLIT)
        layouts = beside if beside.resolve() != Path(data).resolve() and _holds(beside, "trial") else "none"
    layouts = None if str(layouts).lower() == "none" else Path(layouts)
    if layouts is not None:
        if layouts.resolve() == Path(data).resolve():
            raise VMDNNError(f"--layouts {layouts}: the same folder as --data")
        trials = join_trials([trials, load_trials(layouts, kind="trial")])
    elif cfg.layouts_draw > 0:
        raise VMDNNError(f"--layouts-draw {cfg.layouts_draw}: no layouts trials are trained (give --layouts FOLDER)")
    notes = [f"data: {trials.describe()}"]
    if layouts is not None and 0 < cfg.layouts_draw < trials.parts[1][1]:
        notes.append(f"layouts: {cfg.layouts_draw} of the {trials.parts[1][1]} drawn an epoch")
    if units_of(model_cfg) != units_of(ModelConfig()):
        notes.append(f"units: PFC, M_S, M_F {units_of(model_cfg)} (the paper's {units_of(ModelConfig())}, §IV-B)")
    rehearsal = None
    if rehearse is None and cfg.rehearse:  # the pretrain split beside the trials, when collected
        beside = Path(data).with_name(PRETRAIN_SPLIT)
        rehearse = beside if _holds(beside, "grasp") else None
    if rehearse is not None and str(rehearse).lower() != "none":
        rehearsal = load_trials(rehearse, kind=rehearsal_kind(rehearse))
        if rehearsal.n_steps != trials.n_steps:
            raise VMDNNError(
                f"--rehearse: {rehearsal.folder} has trials of {rehearsal.n_steps} steps, {trials.folder} of "
                f"{trials.n_steps}"
            )
        drawn = "" if not 0 < cfg.rehearse_draw < len(rehearsal) else f" ({cfg.rehearse_draw} of them an epoch)"
        notes.append(f"rehearsal: {rehearsal.describe()}, trained beside the trials{drawn}")
    elif cfg.rehearse_draw > 0:
        raise VMDNNError(f"--rehearse-draw {cfg.rehearse_draw}: no trials are rehearsed (give --rehearse FOLDER)")
    repeats = None
    if cfg.tilted_repeat > 1:
        repeats, note = tilted_repeats([trials] + ([rehearsal] if rehearsal is not None else []), cfg.tilted_repeat)
        notes.append(note)
    if cfg.jitter > 0:
        notes.append(f"image jitter {cfg.jitter:g}: each drawn trial's gesture re-timed and re-lit")
    if cfg.warp > 0:
        notes.append(f"time warp {cfg.warp:g}: each drawn trial's gesture phase bent in time by an exponent in "
                     f"{1 / (1 + cfg.warp):.2f}..{1 + cfg.warp:.2f}")  # fmt: skip
    if cfg.pfc_noise > 0:
        notes.append(f"PFC noise {cfg.pfc_noise:g}: PFC's state kicked by Gaussian noise at every training step")
    if cfg.grad_clip > 0:
        notes.append(f"gradient clipped to a global norm of {cfg.grad_clip:g} before each update")
    if cfg.decoupled_decay > 0:
        notes.append(f"decoupled weight decay {cfg.decoupled_decay:g}: kernels and weights shrunk by lr x "
                     f"{cfg.decoupled_decay:g} an update (AdamW), in place of the L2 gradient term")  # fmt: skip
    if cfg.blind > 0:
        notes.append(f"blind {cfg.blind:g}: a drawn trial's input blanked with that chance from a step in "
                     f"{BLIND_FROM[0]}..{BLIND_FROM[1]} to its end")  # fmt: skip
    if cfg.ema > 0:
        notes.append(f"weight average: model.pt holds the weights' moving average (decay {cfg.ema:g} an update)")
    screens = None
    clips_folder = Path(data).with_name(PRETRAIN_SPLIT)
    # the settings that need the pretrain gesture clips: a recipe's default turns itself off without
    # them (with a note), an explicit option is refused by screen_donors
    needs_clips = (("swap", swap, "screen swap"), ("stretch", stretch, "screen stretch"),
                   ("scale", scale, "screen scale"), ("gesture_loss", gesture_loss, "gesture loss"))  # fmt: skip
    has_clips = _holds(clips_folder, "gesture")
    for name, given, label in needs_clips:
        if getattr(cfg, name) > 0 and given is None and not has_clips:
            hint = " (`vmdnn collect --split pretrain`)" if name == "swap" else ""
            notes.append(f"{label} off: no pretrain gesture clips in {clips_folder}{hint}")
            cfg = replace(cfg, **{name: 0.0})
    wanted = [name for name, _, _ in needs_clips if getattr(cfg, name) > 0]
    extra = donor_folders(donors)
    if extra and not has_clips:
        raise VMDNNError(f"--donors needs the pretrain split's gesture clips in {clips_folder} beside them; "
                         "collect them with `vmdnn collect --split pretrain`")  # fmt: skip
    if extra and not (cfg.swap > 0 or cfg.gesture_loss > 0):
        raise VMDNNError("--donors: the clips are pasted by the screen swap or read by the gesture loss; "
                         "both are off (give --swap or --gesture-loss above 0)")  # fmt: skip
    if wanted:
        option = "--" + wanted[0].replace("_", "-")
        screens, note = screen_donors(trials, rehearsal, clips_folder, option, extra)
        if cfg.swap > 0:
            notes.append(note + f", pasted over a drawn trial's screen with chance {cfg.swap:g}")
        if cfg.stretch > 0:
            notes.append(f"screen stretch: each drawn trial's screen picture {1 - cfg.stretch:g}-{1 + cfg.stretch:g} "
                         f"times as wide and, apart, as high, about the figure's base (column {screens.base[0]:.1f}, "
                         f"row {screens.base[1]:.0f})")  # fmt: skip
        if cfg.scale > 0:
            which = "each drawn trial's" if cfg.scale_chance >= 1 else f"with chance {cfg.scale_chance:g} a drawn trial's"
            notes.append(f"screen scale: {which} screen picture {1 - cfg.scale:g}-{1 + cfg.scale:g} "
                         f"times its size, proportions kept, about the figure's base (column {screens.base[0]:.1f}, "
                         f"row {screens.base[1]:.0f})")  # fmt: skip
        if cfg.gesture_loss > 0:
            notes.append(f"gesture loss {cfg.gesture_loss:g}: pretraining's gesture reading (V_F, V_S, PFC's kernel, a head) "
                         f"trained on beside, on the {len(screens.clips)} gesture phases of the trials and clips")  # fmt: skip
    alternates = None
    if perturbed is None:  # the robustness data beside the trials and the run's own on-policy trials
        base = Path(data)
        found = [base.with_name(base.name + "-perturbed"), out / "onpolicy"]
        perturbed = [f for f in found if f.is_dir() and any(f.glob("*.mcap"))] if cfg.augment > 0 else []
    elif isinstance(perturbed, (str, Path)):
        perturbed = [] if str(perturbed).lower() == "none" else [Path(f) for f in str(perturbed).split(",")]
    parts = [load_alternates(trials, folder) for folder in perturbed]
    if rehearsal is not None:  # on-policy executions of the rehearsed grasps (DAgger's grasp rollouts)
        parts += [
            load_alternates(rehearsal, folder, kind=rehearsal.kind, offset=len(trials))
            for folder in perturbed
            if _holds(folder, rehearsal.kind)
        ]
    if parts:
        images = torch.cat([p[0][0] for p in parts])
        alternates = (images, torch.cat([p[0][1] for p in parts]))
        notes += [p[1] + f", each trial replaced by one with chance {cfg.augment:g}" for p in parts]
    notes += hand_notes([Path(data), *([layouts] if layouts else []), *([rehearsal.folder] if rehearsal else []), *perturbed])
    if not start:
        notes += init_hand_notes(init_path)
    changed = ""
    if start:
        notes.append(f"resuming {out / CHECKPOINT} at epoch {start}" + ("; --init ignored" if init else ""))
        changed = changed_settings(trained_with, cfg)
        before, now = recorded_layouts(out, trained_with), str(layouts) if layouts else None
        if before is not False and _resolved(before) != _resolved(now):
            changed = ", ".join(filter(None, [changed, f"layouts {before or 'none'} (now {now or 'none'})"]))
        if changed:
            notes.append(f"note: its epochs so far were trained with {changed}; the rest use the settings above")
        init_desc = recorded_init(out) or f"resumed (epoch {start})"  # runs from before config.json kept it
    else:
        notes.append(init_note)
        init_desc = str(init_path) if init_path else "scratch"
    if start >= cfg.epochs:
        notes.append(f"already trained for {start} epochs (>= --epochs {cfg.epochs}): nothing to train")
    return TrainJob(condition, model, trials, cfg, out, init_desc, start, notes, alternates, rehearsal, screens, repeats,
                    [str(f) for f in extra], changed)  # fmt: skip


def _run_config(out: Path) -> dict:
    """A run's config.json as training wrote it when it began ({} when missing or unreadable)."""
    try:
        config = json.loads((out / "config.json").read_text())
    except (OSError, ValueError):
        return {}
    return config if isinstance(config, dict) else {}


def recorded_layouts(out: Path, trained_with: dict) -> str | None | bool:
    """The layouts folder a run's epochs so far were trained with (None: TR alone), as its
    config.json recorded it; a run whose recipe predates the option trained none; False: unknown."""
    data = _run_config(out).get("data")
    if isinstance(data, dict):
        return data.get("layouts")
    return None if trained_with and "layouts" not in trained_with else False


def _resolved(folder: str | None) -> Path | None:
    return None if folder is None else Path(folder).resolve()


def recorded_init(out: Path) -> str | None:
    """What a run's weights started from, as its config.json recorded it when training began."""
    init = _run_config(out).get("init")
    return init if isinstance(init, str) else None


def plan_tilt(path: Path) -> float | None:
    """The tilt (degrees) of the tutor's grasp recorded in a trial file's info, None without one."""
    tilt = read_spec(path)[1].get("info", {}).get("plan", {}).get("tilt")
    return None if tilt is None else float(tilt)


def tilted_repeats(sets: list[TrialSet], k: int) -> tuple[torch.Tensor, str]:
    """Draw counts for the rows of `sets` (in order): k for a trial whose tutor grasp tilted the
    fingers by TILTED degrees or more, 1 for the others; and the note that says how many."""
    counts, parts = [], []
    for ts in sets:
        tilted = [(plan_tilt(path) or 0.0) >= TILTED for path in ts.paths]
        counts += [k if t else 1 for t in tilted]
        parts.append(f"{sum(tilted)} of {len(ts)} {'trials' if ts.kind == 'trial' else ts.kind + ' trials'}")
    note = (f"tilted grasps: {' and '.join(parts)} (the tutor's fingers pitched {TILTED:g} deg or more) "
            f"drawn {k} times an epoch")  # fmt: skip
    if sum(c > 1 for c in counts) == 0:
        note += "; none found (trial files without the plan's tilt?), so nothing changes"
    return torch.tensor(counts), note


def donor_folders(donors: str | Path | list | None) -> list[Path]:
    """The --donors folders: None / "none" -> []; a comma-separated string or a list -> paths."""
    if donors is None or (isinstance(donors, (str, Path)) and str(donors).lower() in ("", "none")):
        return []
    items = str(donors).split(",") if isinstance(donors, (str, Path)) else [str(d) for d in donors]
    return [Path(d.strip()) for d in items if d.strip()]


def screen_donors(
    trials: TrialSet, rehearsal: TrialSet | None, clips_folder: Path, option: str = "--swap",
    extra: list[Path] = (),
) -> tuple[ScreenDonors, str]:  # fmt: skip
    """The gesture phases to paste (--swap): the pretrain gesture clips in `clips_folder`, the
    trials' own and those of the `extra` clip folders (--donors); every row's gesture id (-1 for the
    rehearsed pretrain grasps). The pretrain clips are required: their first frame (the bare table)
    tells where the screen ends (augment.screen_mask), their motion where the figure stands
    (--stretch, --scale). `option` names the option in errors."""
    steps = PHASES["gesture"][1]
    if not _holds(clips_folder, "gesture"):
        raise VMDNNError(
            f"{option} needs the pretrain split's gesture clips in {clips_folder}; collect them with "
            "`vmdnn collect --split pretrain`"
        )
    clips = load_trials(clips_folder, kind="gesture")
    if clips.n_steps < steps:
        raise VMDNNError(f"{option}: the clips in {clips.folder} have {clips.n_steps} steps, fewer than {steps}")
    more = []
    for folder in extra:
        if not _holds(folder, "gesture"):
            raise VMDNNError(f"--donors: no gesture clips in {folder}; collect them with `vmdnn collect --split virtual`")
        more.append(load_trials(folder, kind="gesture"))
        if more[-1].n_steps < steps:
            raise VMDNNError(f"--donors: the clips in {folder} have {more[-1].n_steps} steps, fewer than {steps}")
        if more[-1].images.shape[2:] != clips.images.shape[2:]:
            raise VMDNNError(f"--donors: the clips in {folder} are {tuple(more[-1].images.shape[2:])} images, "
                             f"the trials {tuple(clips.images.shape[2:])}")  # fmt: skip
    trial_gestures = _gesture_ids(trials)
    donors = ScreenDonors(
        torch.cat([trials.images[:, :steps], clips.images[:, :steps]] + [m.images[:, :steps] for m in more]),
        torch.cat([trial_gestures, _gesture_ids(clips)] + [_gesture_ids(m) for m in more]),
        torch.cat([trial_gestures] + ([_gesture_ids(rehearsal)] if rehearsal is not None else [])),
        rest_frame=clips.images[0, 0],
    )
    also = "".join(f", {len(m)} from {m.folder}" for m in more)
    return donors, (f"screen swap: the gesture phases of {len(trials)} trials' and {len(clips)} clips from "
                    f"{clips.folder}{also}")  # fmt: skip


def _gesture_ids(ts: TrialSet) -> torch.Tensor:
    return torch.tensor([GESTURES.index(s.gesture) if s.gesture in GESTURES else -1 for s in ts.specs])


def _holds(folder: str | Path, kind: str) -> bool:
    """Whether `folder` has a trial file of `kind` (named `<kind>_NNNN*.mcap`, as collected)."""
    return any(Path(folder).glob(f"{kind}_*.mcap"))


def rehearsal_kind(folder: str | Path) -> str:
    """The trials a rehearsal folder holds: "cued" (the cued split) if it has any, else "grasp"."""
    return "cued" if _holds(folder, "cued") else "grasp"


RESUME_FREE = ("epochs", "checkpoint_every", "num_threads", "device")  # settings a resumed run may change


def changed_settings(stored: dict, cfg: TrainConfig) -> str:
    """'scale 0 (now 0.12), ...' for the recipe settings a checkpoint was trained with that differ
    from `cfg` (not epochs and the machine's); '' when none do or the checkpoint does not say."""
    now = cfg.to_dict()
    diff = [f"{k} {stored[k]:g} (now {now[k]:g})" if isinstance(now[k], float) and isinstance(stored[k], int | float)
            else f"{k} {stored[k]} (now {now[k]})"
            for k in now if k not in RESUME_FREE and k in stored and stored[k] != now[k]]  # fmt: skip
    return ", ".join(diff)


def init_hand_notes(init: Path | None) -> list[str]:
    """A note when `init` is a pretraining (its folder's pretrain.json) whose grasps were recorded
    with another hand than the scene's: it learnt to close and lift with other fingers (the
    twelfth session measured what that costs, docs/training.md). A pretrain.json without
    `hand_spread_m` is read from its data folder when that is still there."""
    if init is None or Path(init).name == "vision.pt":  # the vision stage saw gesture clips only
        return []
    summary = Path(init).parent / PRETRAIN_SUMMARY
    if not summary.is_file():
        return []
    info = json.loads(summary.read_text())
    hand = info.get("hand_spread_m")
    if hand is None and info.get("data") and Path(info["data"]).is_dir():
        hand = collected_hand(info["data"])
    if hand is None or abs(hand - robot.SPREAD) <= 1e-9:
        return []
    note = (f"note: {init} was pretrained on grasps recorded with another hand (spread {hand * 100:.1f} cm a side, "
            f"the scene's {robot.SPREAD * 100:.1f} cm): `vmdnn pretrain` on data collected for this scene")  # fmt: skip
    return [note]


def hand_notes(folders: list[Path]) -> list[str]:
    """A note for each data folder recorded with another hand than the scene's (robot.SPREAD): its
    images show other fingers and its grasps were judged with them."""
    notes = []
    for folder in folders:
        hand = collected_hand(folder)
        if hand is not None and abs(hand - robot.SPREAD) > 1e-9:
            notes.append(f"note: {folder} was recorded with another hand (spread {hand * 100:.1f} cm a side, the "
                         f"scene's {robot.SPREAD * 100:.1f} cm; 0 is the first hand): recollect it with "
                         "`vmdnn collect` to train for the scene that `vmdnn eval` uses")  # fmt: skip
    return notes


def load_alternates(
    trials: TrialSet, folder: str | Path, kind: str = "trial", offset: int = 0
) -> tuple[tuple[torch.Tensor, torch.Tensor], str]:
    """The perturbed executions in `folder` of the trials in `trials`: ((images, base index), a note).

    Matched by split, seed and index; each must carry the same teaching commands as its trial
    (else the folder was collected from another plan: VMDNNError). Executions the judge failed are
    kept (their teaching signal is still the tutor's plan); those of trials not in `trials` are dropped.
    `kind` "grasp" matches a folder's grasp executions to rehearsed grasps; `offset` is added to the
    base indices (the rehearsal set comes after the trials in training).
    """
    alt = load_trials(folder, kind=kind, require_success=False)
    where = {(s.split, s.seed, s.index): i for i, s in enumerate(trials.specs)}
    keep, base = [], []
    for m, spec in enumerate(alt.specs):
        i = where.get((spec.split, spec.seed, spec.index))
        if i is None:
            continue
        if not torch.allclose(alt.commands[m], trials.commands[i], atol=1e-4):
            raise VMDNNError(
                f"{alt.paths[m]}: its teaching commands differ from "
                f"{trials.paths[i]}; recollect with `vmdnn collect --perturbed`"
            )
        keep.append(m)
        base.append(i)
    if not keep:
        raise VMDNNError(f"{alt.folder}: none of its trials matches one in {trials.folder}")
    idx = torch.tensor(keep)
    what = {"trial": "trials", "grasp": "grasps", "cued": "cued grasps"}.get(kind, f"{kind}s")
    note = f"alternates: {len(keep)} executions of {len(set(base))} {what} from {alt.folder}"
    return (alt.images[idx], torch.tensor(base) + offset), note


def recipe_of(run_dir: str | Path) -> dict:
    """The `prepare_training` options a run was trained with (its config.json and fit.json), so that
    more epochs on it (DAgger rounds) keep its recipe; {} for a run without them."""
    run_dir = Path(run_dir)
    config, fit = run_dir / "config.json", run_dir / FIT
    if not config.exists():
        return {}
    stored = json.loads(config.read_text())
    train_cfg = stored.get("train", {})
    keys = ("batch_size", "lr", "augment", "attend_weight")
    options = {k: train_cfg[k] for k in keys if k in train_cfg}
    # settings that came later: a run whose files lack them was trained without
    options["jitter"] = train_cfg.get("jitter", 0.0)
    options["freeze_vision"] = train_cfg.get("freeze_vision", False)
    options["swap"] = train_cfg.get("swap", 0.0)
    options["stretch"] = train_cfg.get("stretch", 0.0)
    options["scale"] = train_cfg.get("scale", 0.0)
    # a chance means nothing without the scale (and is refused beside --scale 0)
    options["scale_chance"] = train_cfg.get("scale_chance", 1.0) if options["scale"] > 0 else 1.0
    options["ema"] = train_cfg.get("ema", 0.0)
    options["gesture_loss"] = train_cfg.get("gesture_loss", 0.0)
    options["pfc_noise"] = train_cfg.get("pfc_noise", 0.0)
    options["warp"] = train_cfg.get("warp", 0.0)
    options["tilted_repeat"] = train_cfg.get("tilted_repeat", 1)
    options["rehearse_draw"] = train_cfg.get("rehearse_draw", 0)
    options["layouts_draw"] = train_cfg.get("layouts_draw", 0)
    options["decoupled_decay"] = train_cfg.get("decoupled_decay", 0.0)
    options["grad_clip"] = train_cfg.get("grad_clip", 0.0)
    options["blind"] = train_cfg.get("blind", 0.0)
    options["units"] = units_of(stored.get("model", {}))
    fitted = json.loads(fit.read_text()) if fit.exists() else {}
    options["rehearse"] = fitted.get("rehearse") or "none"
    options["layouts"] = fitted.get("layouts") or "none"
    options["donors"] = fitted.get("donors") or "none"
    return options


def _layout_rows(trials: TrialSet) -> tuple[int, int] | None:
    """The rows (start, stop) of the layouts trials joined after `data`'s (None: none joined)."""
    return (trials.parts[0][1], trials.parts[0][1] + trials.parts[1][1]) if len(trials.parts) > 1 else None


def _layouts_of(trials: TrialSet) -> str | None:
    """The layouts folder joined to a training set's trials (None: none)."""
    return str(trials.parts[1][0]) if len(trials.parts) > 1 else None


def run_training(job: TrainJob, on_progress: OnProgress | None = None) -> TrainRunResult:
    """Train (resuming from job.out/model.pt), then measure and write the open-loop fit (fit.json)."""
    epochs = job.cfg.epochs
    if on_progress is not None:
        on_progress("train", min(job.start_epoch, epochs), epochs, None)

    def on_epoch(record: dict) -> None:
        if on_progress is not None:
            on_progress("train", record["epoch"], epochs, record)

    images, targets = job.trials.images, job.trials.targets
    if job.rehearsal is not None:  # appended after the trials: the alternates' base indices still hold
        images = torch.cat([images, job.rehearsal.images])
        targets = torch.cat([targets, job.rehearsal.targets])
    result = train(job.model, images, targets, job.cfg, job.out, on_epoch=on_epoch, alternates=job.alternates,
                   screens=job.screens, repeats=job.repeats,
                   rehearsed=0 if job.rehearsal is None else len(job.rehearsal), init=job.init,
                   layouts=_layout_rows(job.trials),
                   sources={"data": str(job.trials.folder), "layouts": _layouts_of(job.trials)})  # fmt: skip
    fit = open_loop_fit(job.model, job.trials)
    info = {
        "condition": job.condition,
        "epoch": result.epoch,
        "data": str(job.trials.folder),
        "layouts": _layouts_of(job.trials),
        "layout_trials": job.trials.parts[1][1] if len(job.trials.parts) > 1 else 0,
        "skipped": job.trials.skipped,
        "init": job.init,
        "perturbed": None if job.alternates is None else int(job.alternates[1].numel()),
        "rehearse": None if job.rehearsal is None else str(job.rehearsal.folder),
        "rehearsal_trials": 0 if job.rehearsal is None else len(job.rehearsal),
        "donors": job.donors,
        "seed": job.cfg.seed,
        "units": {"joint_err_deg": "deg", "grasp_err": "level", "foveation_err": "level"},
    }
    path = job.out / FIT
    write_json_atomic({**info, **fit}, path)
    files = [job.out / name for name in (CHECKPOINT, "config.json", "log.jsonl", FIT)]
    return TrainRunResult(job.out, result, fit, files)
