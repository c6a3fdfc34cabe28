"""Perturbed tutor trials: the tutor's plan executed a little off, so the network sees its own mistakes.

A network trained only on the tutor's images never sees the scene as it looks when its own commands
are a little early, late or off: in closed loop a small error in the head turn changes the next
images, the changed images change the next commands, and the trial drifts away (DESIGN.md
"Departures"; docs/training.md). A perturbed trial executes the plan with per-group delays and
smooth offsets, records the images that result, and keeps the *clean* plan as the teaching signal:
from slightly wrong views the network must still produce the tutor's commands.

With `gaze_delay_chance` > 0 (`vmdnn collect --perturbed K --gaze-delay P`; off by default) a
perturbation also starts the head's turn to the target late with that chance (`gaze_delay`, 3-10
steps): the head and the zoom stay on the table centre from step 55, then follow the plan that
much later.
In the tutor's own trials the view turns towards the target from step 56 on, so a network can copy
the turn it sees instead of deciding where to look; in a gaze-delayed trial the images keep both
objects centred while the teaching signal already turns to the target, so the decision must come
from the remembered gesture and the objects' shapes and sides. Measured, it did not help
(docs/evaluation.md, item 7), so it is off by default.

    >>> p = draw_perturbation(np.random.default_rng(0), n_steps=120)
    >>> executed = p.apply(plan.commands)          # (120, 11): what the scene is told to do
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vmdnn_cli.channels import ARM_JOINTS, FOVEATION, GRASP, JOINTS, N_CHANNELS, clip
from vmdnn_cli.timeline import PHASES

# channel groups that are delayed together: the arm, the neck, grasp, foveation
GROUPS = {
    "arm": list(range(len(ARM_JOINTS))),
    "neck": [JOINTS.index("neck_pitch"), JOINTS.index("neck_yaw")],
    "grasp": [GRASP],
    "foveation": [FOVEATION],
}
MAX_LAG = 2  # steps a group may run early (-) or late (+)
# largest smooth offset per channel: degrees for the joints, levels for grasp / foveation
MAX_OFFSET = np.array([4.0] * len(ARM_JOINTS) + [3.0, 3.0] + [0.3, 0.4])
SMOOTH_STEPS = 12.0  # correlation time of the offsets, in steps
GAZE = GROUPS["neck"] + GROUPS["foveation"]  # the channels that decide where the camera looks
GAZE_DELAY = (3, 10)  # steps the turn to the target may start late (inclusive range)
ATTEND = PHASES["attend"][0]  # step 55: the plan's head starts turning to the target


@dataclass(frozen=True)
class Perturbation:
    lags: dict[str, int]  # group -> steps late (+) or early (-)
    offsets: np.ndarray  # (T, 11) smooth additive offsets
    gaze_delay: int = 0  # steps the head's turn to the target (neck, foveation) starts late

    def apply(self, commands: np.ndarray) -> np.ndarray:
        """The executed commands: the gaze delayed, each group's plan shifted by its lag, plus the
        offsets, clipped."""
        commands = np.asarray(commands, np.float64)
        n = len(commands)
        if self.gaze_delay:  # from step ATTEND the gaze holds the step before's, then runs late
            source = np.arange(n)
            late = source >= ATTEND - 1  # 0-based rows of steps ATTEND..
            source[late] = np.maximum(ATTEND - 2, source[late] - self.gaze_delay)
            commands = commands.copy()
            commands[:, GAZE] = commands[source][:, GAZE]
        out = commands.copy()
        for group, lag in self.lags.items():
            source = np.clip(np.arange(n) - lag, 0, n - 1)
            out[:, GROUPS[group]] = commands[source][:, GROUPS[group]]
        return clip(out + self.offsets[:n])

    def to_dict(self) -> dict:
        return {"lags": dict(self.lags), "max_offset": np.abs(self.offsets).max(axis=0).round(3).tolist(),
                "gaze_delay": self.gaze_delay}  # fmt: skip


def smooth_noise(rng: np.random.Generator, n_steps: int, n_channels: int, tau: float) -> np.ndarray:
    """(n_steps, n_channels) noise with correlation time `tau` steps, scaled to a peak of 1 per channel."""
    x = np.zeros((n_steps, n_channels))
    a = np.exp(-1.0 / tau)
    state = rng.standard_normal(n_channels)
    for t in range(n_steps):  # a first-order low-pass of white noise, run twice for smoothness
        state = a * state + np.sqrt(1 - a * a) * rng.standard_normal(n_channels)
        x[t] = state
    y = np.zeros_like(x)
    s = x[0]
    for t in range(n_steps):
        s = a * s + (1 - a) * x[t]
        y[t] = s
    return y / np.maximum(np.abs(y).max(axis=0), 1e-9)


def draw_perturbation(
    rng: np.random.Generator, n_steps: int, strength: float | None = None, gaze_delay_chance: float = 0.0
) -> Perturbation:
    """A random perturbation; `strength` in 0..1 scales the offsets (None: drawn uniformly); with
    chance `gaze_delay_chance` the head's turn to the target also starts late.

    The gaze delay is drawn last, so lags and offsets do not depend on the chance."""
    strength = rng.uniform(0.3, 1.0) if strength is None else strength
    lags = {group: int(rng.integers(-MAX_LAG, MAX_LAG + 1)) for group in GROUPS}
    offsets = smooth_noise(rng, n_steps, N_CHANNELS, SMOOTH_STEPS) * MAX_OFFSET * strength
    gaze_delay = 0
    if rng.uniform() < gaze_delay_chance:
        gaze_delay = int(rng.integers(GAZE_DELAY[0], GAZE_DELAY[1] + 1))
    return Perturbation(lags, offsets, gaze_delay)
