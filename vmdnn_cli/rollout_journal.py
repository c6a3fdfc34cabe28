"""The rollout journal: each finished closed-loop verdict appended as it comes, so an interrupted
`vmdnn eval` or `vmdnn occlude` resumes where it stopped instead of starting over.

One JSON line per rollout: the checkpoint's content hash, the occlusion step, the spec and the
judge's verdict. `RolloutPool.run(tasks, journal=...)` takes a task's result from the journal only
when all three match (rollouts are deterministic, rollout.py), and appends every fresh result. A
torn last line (the process killed mid-write) is ignored. The caller removes the journal once its
result file is written, so a finished evaluation never feeds a later one.

    journal = RolloutJournal(run_dir / "eval.journal.jsonl")
    results = pool.run(tasks, on_progress, journal)   # resumed + fresh, in task order
    ...write eval.json...
    journal.discard()
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from vmdnn_cli.judge import Verdict
from vmdnn_cli.spec import TrialSpec


def checkpoint_digest(path: str | Path) -> str:
    """Content hash of a checkpoint file (a retrained model.pt at the same path is a new network)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:16]


def _spec_key(spec: TrialSpec | dict) -> str:
    d = spec.to_dict() if isinstance(spec, TrialSpec) else spec
    return json.dumps(json.loads(json.dumps(d)), sort_keys=True)  # round trip: floats as stored


class RolloutJournal:
    """Verdicts of finished rollouts, keyed by (checkpoint hash, occlusion step, spec)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._digests: dict[str, str] = {}
        self._done: dict[tuple, dict] = {}
        self.resumed = 0  # results taken from the journal by `get`
        self._torn = False  # the file ends mid-line: start the next line on a new one
        if self.path.is_file():
            text = self.path.read_text()
            self._torn = bool(text) and not text.endswith("\n")
            for line in text.splitlines():
                try:
                    d = json.loads(line)
                    key = (d["checkpoint"], d["t"], _spec_key(d["spec"]))
                    Verdict(**d["verdict"])  # a line of another layout is not a result
                except (ValueError, KeyError, TypeError):
                    continue
                self._done[key] = d["verdict"]

    def __len__(self) -> int:
        return len(self._done)

    def _key(self, checkpoint: str, occlude_from: int | None, spec: TrialSpec) -> tuple:
        if checkpoint not in self._digests:
            self._digests[checkpoint] = checkpoint_digest(checkpoint)
        return (self._digests[checkpoint], occlude_from, _spec_key(spec))

    def get(self, checkpoint: str, occlude_from: int | None, spec: TrialSpec) -> Verdict | None:
        d = self._done.get(self._key(checkpoint, occlude_from, spec))
        if d is None:
            return None
        self.resumed += 1
        return Verdict(**d)

    def add(self, checkpoint: str, occlude_from: int | None, spec: TrialSpec, verdict: Verdict) -> None:
        key = self._key(checkpoint, occlude_from, spec)
        line = json.dumps({"checkpoint": key[0], "t": occlude_from, "spec": json.loads(key[2]),
                           "verdict": verdict.to_dict()})  # fmt: skip
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a") as f:
            f.write(("\n" if self._torn else "") + line + "\n")
        self._torn = False
        self._done[key] = verdict.to_dict()

    def discard(self) -> None:
        """Remove the journal file (the result it fed is written)."""
        self.path.unlink(missing_ok=True)
