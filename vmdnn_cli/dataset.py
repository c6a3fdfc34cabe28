"""The trials of a data folder as torch tensors, with a decode cache beside the data.

    >>> from vmdnn_cli.dataset import load_trials, load_gesture_clips
    >>> ts = load_trials("data/tr")                       # gesture + two-object trials
    >>> ts.images.shape, ts.commands.shape, ts.targets.shape
    (torch.Size([200, 120, 48, 64]), torch.Size([200, 120, 11]), torch.Size([200, 120, 11, 10]))
    >>> grasp = load_trials("data/pretrain", kind="grasp")   # single-object trials, no gesture
    >>> clips, labels = load_gesture_clips("data/pretrain")  # (N, 50, 48, 64) uint8, (N,) int64

A folder's `*.mcap` files are read in name order through `trial_log` (the only module that knows
MCAP); which kind a file holds comes from its spec (`TrialSpec.kind`), not from its name. Trials
whose tutor failed are left out unless `require_success=False` (`TrialSet.skipped` names them).

Cache: decoding a trial's JSON and protobuf messages costs a few ms, so each decoded file is kept as
`<folder>/.cache/<file stem>.npz` (uncompressed images, commands, state, and a JSON header with the
spec, phases and the MCAP file's key (name, size, mtime_ns)). A cache entry is used only while its
key matches the file on disk, so a rewritten file is decoded again, an added one is decoded once,
and the entries of removed files are deleted. Entries are written to a temporary name and renamed;
a damaged or unreadable entry is simply decoded again, and a read-only folder just goes uncached.
The cache is about 0.37 MB per 120-step trial (74 MB for the 200 TR trials).
"""

from __future__ import annotations

import json
import os
from contextlib import suppress
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from vmdnn_cli.encoding import encode
from vmdnn_cli.errors import VMDNNError
from vmdnn_cli.spec import GESTURES, TrialSpec
from vmdnn_cli.trial_log import read_spec, read_trial

KINDS = ("trial", "grasp", "gesture", "cued")  # TrialSpec.kind
CACHE_DIR = ".cache"
CACHE_VERSION = 1  # bump when the layout of a cache entry changes


@dataclass
class TrialSet:
    """The trials of one kind in one folder, in file-name order."""

    folder: Path
    kind: str  # trial | grasp | gesture | cued
    images: torch.Tensor  # (N, T, 48, 64) uint8: what V_I got
    commands: torch.Tensor  # (N, T, 11) float32: the teaching signal, channels.CHANNELS order
    state: torch.Tensor  # (N, T, 11) float32: measured joints, grasp, foveation
    phases: list[list[str]]  # N lists of T phase names
    specs: list[TrialSpec]
    names: list[str]  # file stems, e.g. "trial_0007"
    skipped: list[str] = field(default_factory=list)  # names left out because the tutor failed
    n_decoded: int = 0  # files decoded from MCAP by this load (the rest came from the cache)
    parts: list[tuple[Path, int]] = field(default_factory=list)  # (folder, rows) of a joined set, in order

    def __len__(self) -> int:
        return len(self.names)

    @property
    def paths(self) -> list[Path]:
        """Each row's MCAP file (the rows of a joined set come from several folders)."""
        if not self.parts:
            return [self.folder / f"{name}.mcap" for name in self.names]
        folders = [folder for folder, n in self.parts for _ in range(n)]
        return [folder / f"{name.split('/')[-1]}.mcap" for folder, name in zip(folders, self.names)]

    @property
    def n_steps(self) -> int:
        return int(self.images.shape[1])

    @property
    def targets(self) -> torch.Tensor:
        """The teaching softmax encode(commands): (N, T, 11, 10) float32 (computed on each access)."""
        return encode(self.commands.double()).float()

    def describe(self) -> str:
        """One line: '200 trials of 120 steps from data/tr (3 skipped: tutor failed)'."""
        what = {"trial": "trials", "grasp": "grasp trials", "gesture": "gesture clips", "cued": "cued grasps"}[self.kind]
        where = " and ".join(f"{folder} ({n})" for folder, n in self.parts) if self.parts else str(self.folder)
        text = f"{len(self)} {what} of {self.n_steps} steps from {where}"
        if self.skipped:
            text += f" ({len(self.skipped)} skipped: tutor failed)"
        return text


# ---- the cache -----------------------------------------------------------------------------------


def _key(path: Path) -> list:
    st = path.stat()
    return [path.name, st.st_size, st.st_mtime_ns]


def _cache_path(path: Path) -> Path:
    return path.parent / CACHE_DIR / (path.stem + ".npz")


def _cache_header(cpath: Path, key: list) -> dict | None:
    """The header of a valid cache entry for `key`, or None (absent, stale, damaged)."""
    try:
        with np.load(cpath, allow_pickle=False) as z:
            header = json.loads(str(z["header"]))
    except Exception:  # noqa: BLE001 - a missing or damaged entry is decoded again
        return None
    if header.get("version") != CACHE_VERSION or header.get("key") != key:
        return None
    return header


def _cache_arrays(cpath: Path) -> dict[str, np.ndarray] | None:
    try:
        with np.load(cpath, allow_pickle=False) as z:
            return {name: z[name] for name in ("images", "commands", "state")}
    except Exception:  # noqa: BLE001
        return None


def _cache_write(cpath: Path, header: dict, arrays: dict[str, np.ndarray]) -> None:
    """Write one entry atomically; an unwritable folder is not an error (it stays uncached)."""
    tmp = cpath.with_name(f"{cpath.name}.{os.getpid()}.tmp")
    try:
        cpath.parent.mkdir(exist_ok=True)
        with open(tmp, "wb") as f:
            np.savez(f, header=np.array(json.dumps(header)), **arrays)
        os.replace(tmp, cpath)
    except OSError:
        with suppress(OSError):
            tmp.unlink(missing_ok=True)


def _prune(folder: Path, stems: set[str]) -> None:
    """Delete the cache entries of files that are gone."""
    cache = folder / CACHE_DIR
    if not cache.is_dir():
        return
    for entry in cache.glob("*.npz"):
        if entry.stem not in stems:
            with suppress(OSError):
                entry.unlink()


# ---- loading -------------------------------------------------------------------------------------


def _decode(path: Path, key: list) -> tuple[dict, dict[str, np.ndarray]]:
    """Read one trial file (TrialLogError names the file on damage); return (header, arrays)."""
    trial = read_trial(path)
    header = {
        "version": CACHE_VERSION,
        "key": key,
        "kind": trial.spec.kind,
        "spec": trial.spec.to_dict(),
        "phases": trial.phases,
        "tutor_success": trial.tutor_success,
    }
    arrays = {"images": trial.images, "commands": trial.commands, "state": trial.state}
    return header, arrays


def load_trials(
    folder: str | Path, kind: str = "trial", require_success: bool = True, cache: bool = True
) -> TrialSet:
    """All trials of `kind` in `folder` (sorted by file name) as a TrialSet; VMDNNError on bad data.

    Errors (one line each): the folder is missing; it holds no `kind` files (or none the tutor
    completed); a file is corrupt or truncated (named, with the reason); trials differ in length.
    """
    if kind not in KINDS:
        raise VMDNNError(f"unknown trial kind '{kind}'; choose one of {', '.join(KINDS)}")
    folder = Path(folder)
    if not folder.is_dir():
        what = "is not a folder" if folder.exists() else "no such data folder"
        raise VMDNNError(f"{folder}: {what}; collect trials with `vmdnn collect` (see --help)")
    paths = sorted(folder.glob("*.mcap"))
    if cache:
        _prune(folder, {p.stem for p in paths})

    others: dict[str, int] = {}  # kind -> count of the files that are not `kind`
    rows, skipped, n_decoded = [], [], 0
    for path in paths:
        key = _key(path)
        cpath = _cache_path(path)
        header = _cache_header(cpath, key) if cache else None
        arrays = None
        if header is None:
            spec, meta = read_spec(path)  # metadata only: cheap, and it tells the kind
            if spec.kind != kind:
                others[spec.kind] = others.get(spec.kind, 0) + 1
                continue
            if require_success and not meta["tutor_success"]:
                skipped.append(path.stem)  # not decoded now; decoded and cached when asked for
                continue
            header, arrays = _decode(path, key)
            n_decoded += 1
            if cache:
                _cache_write(cpath, header, arrays)
        if header["kind"] != kind:
            others[header["kind"]] = others.get(header["kind"], 0) + 1
            continue
        if require_success and not header["tutor_success"]:
            skipped.append(path.stem)
            continue
        if arrays is None:
            arrays = _cache_arrays(cpath)
            if arrays is None:  # the entry went bad between the two reads
                header, arrays = _decode(path, key)
                n_decoded += 1
        rows.append((path.stem, header, arrays))

    if not rows:
        found = ", ".join(f"{n} {k}" for k, n in sorted(others.items()))
        if skipped:
            raise VMDNNError(f"{folder}: all {len(skipped)} {kind} trials failed (tutor_success false)")
        detail = f" among {len(paths)} .mcap files (found {found})" if paths else " (no .mcap files)"
        raise VMDNNError(f"{folder}: no {kind} files{detail}; collect them with `vmdnn collect`")
    lengths: dict[int, list[str]] = {}
    for name, _, arrays in rows:
        lengths.setdefault(len(arrays["commands"]), []).append(name)
    if len(lengths) > 1:
        parts = "; ".join(
            f"{n} steps: {', '.join(names[:3])}" + (" ..." if len(names) > 3 else "")
            for n, names in sorted(lengths.items())
        )
        raise VMDNNError(f"{folder}: {kind} trials of unequal length ({parts})")

    def stack(name: str) -> torch.Tensor:
        return torch.from_numpy(np.stack([arrays[name] for _, _, arrays in rows]))

    return TrialSet(
        folder=folder,
        kind=kind,
        images=stack("images"),
        commands=stack("commands").float(),
        state=stack("state").float(),
        phases=[list(header["phases"]) for _, header, _ in rows],
        specs=[TrialSpec.from_dict(header["spec"]) for _, header, _ in rows],
        names=[name for name, _, _ in rows],
        skipped=skipped,
        n_decoded=n_decoded,
    )


def join_trials(sets: list[TrialSet]) -> TrialSet:
    """One TrialSet of the rows of `sets` in order (several folders trained together, e.g. TR and the
    layouts split). Rows after the first set's are named `<folder name>/<file stem>`, so names stay
    unique; `TrialSet.paths` finds every row's file. VMDNNError when kinds, lengths or images differ."""
    first = sets[0]
    if len(sets) == 1:
        return first
    for other in sets[1:]:
        if other.kind != first.kind:
            raise VMDNNError(f"{other.folder} holds {other.kind} trials, {first.folder} {first.kind} trials")
        if other.n_steps != first.n_steps:
            raise VMDNNError(f"{other.folder} has trials of {other.n_steps} steps, {first.folder} of {first.n_steps}")
        if other.images.shape[2:] != first.images.shape[2:]:
            raise VMDNNError(f"{other.folder} has {tuple(other.images.shape[2:])} images, "
                             f"{first.folder} {tuple(first.images.shape[2:])}")  # fmt: skip
    names = list(first.names) + [f"{ts.folder.name}/{n}" for ts in sets[1:] for n in ts.names]
    seen: dict[tuple, int] = {}
    for k, ts in enumerate(sets):
        for spec in ts.specs:
            key = (spec.split, spec.seed, spec.index)
            if seen.setdefault(key, k) != k:
                raise VMDNNError(f"{ts.folder} and {sets[seen[key]].folder} both hold {spec.split} trial {spec.index} "
                                 f"(seed {spec.seed}): join folders of different trials")  # fmt: skip
    return TrialSet(
        folder=first.folder,
        kind=first.kind,
        images=torch.cat([ts.images for ts in sets]),
        commands=torch.cat([ts.commands for ts in sets]),
        state=torch.cat([ts.state for ts in sets]),
        phases=[p for ts in sets for p in ts.phases],
        specs=[sp for ts in sets for sp in ts.specs],
        names=names,
        skipped=list(first.skipped) + [f"{ts.folder.name}/{n}" for ts in sets[1:] for n in ts.skipped],
        n_decoded=sum(ts.n_decoded for ts in sets),
        parts=[(ts.folder, len(ts)) for ts in sets],
    )


def collected_hand(folder: str | Path) -> float | None:
    """The hand (`robot.SPREAD`, m) the first trial file in `folder` was recorded with: 0.0 for the
    files written before the hand was recorded (the first hand), None without files."""
    first = next(iter(sorted(Path(folder).glob("*.mcap"))), None)
    if first is None:
        return None
    return float(read_spec(first)[1].get("info", {}).get("hand_spread_m", 0.0))


def load_gesture_clips(folder: str | Path, cache: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """The gesture clips of a pretrain folder: (clips uint8 (N, T, 48, 64), labels int64 (N,)).

    Labels index `spec.GESTURES` (left, right, tall, long). A clip has no tutor to fail, so none is
    skipped for `tutor_success`.
    """
    ts = load_trials(folder, kind="gesture", require_success=False, cache=cache)
    labels = []
    for name, spec in zip(ts.names, ts.specs):
        if spec.gesture not in GESTURES:
            raise VMDNNError(f"{ts.folder / name}.mcap: a gesture clip without a gesture in its spec")
        labels.append(GESTURES.index(spec.gesture))
    return ts.images, torch.tensor(labels, dtype=torch.int64)
