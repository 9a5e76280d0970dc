"""Noise-aware training (`train --train-noise gaussian:0.05,poisson:0.03`): the sensor noise
of envs/noise.py (the definitions the robustness sweeps use) added to what the student, the
SNN stage and the HDC stage see, and the DQN teacher labels those noisy observations.

A spec is `KIND:LEVEL` items, comma separated: each kind of envs.noise.KINDS at most once,
each level a finite number with 0 < level <= envs.noise.MAX_LEVEL and at most the largest
its task's robustness sweep uses (check_task). Noise of level k on input i is k times
the task's noise scale s_i (`Task.noise_scale`: 1 for every input of CartPole, MountainCar
and LunarLander; Acrobot's relative 0.1, 0.4, 0.9; an input's range for any other task).
Every noisy state gets one of the listed kinds, drawn uniformly per state, at its level.

Where the noise goes (train.py, episodes.py; docs/training.md "Training with sensor noise"):
  fit      each time a stage asks for its fit data, and each time the HDC stage asks for
           its labelled states, every stored state gets fresh noise, and the targets and
           weights are the teacher's on that noisy observation (the teacher's action on
           the clean state, the first design, made CartPole's students fail: a student
           fitting it from noisy inputs learns to lean on the least noisy inputs, which
           per state is right and in closed loop lets the pole fall; docs/training.md);
  collect  the student acts on noisy observations in its DAgger episodes; the clean
           states it visits are stored;
  validate the validation episodes run clean and noisy, scored over both; every
           validation run sees the same noise (per episode chunk, as the robustness
           sweep draws it), so rounds are compared under identical noise.
Each use has its own generator derived from the training seed (`generator`), so the same
seed and spec give the same checkpoint, and clean training draws nothing from them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hypersnn_codegen.envs.noise import KINDS, MAX_LEVEL, add_noise, sample
from hypersnn_codegen.errors import HypersnnError


# The generators of noise-aware training: np.random.default_rng([seed, PURPOSE, stream, ...]),
# PURPOSE a constant of its own so that no other generator of a run (the training seed's,
# the robustness sweep's noise_rng) shares their stream.
PURPOSE = 0x7A1E_0153
STREAMS = {"fit": 1, "collect": 2, "validate": 3}

EXAMPLE = "gaussian:0.05,poisson:0.03"


@dataclass(frozen=True)
class TrainNoise:
    """A parsed --train-noise spec: ((kind, level), ...) in the order of envs.noise.KINDS,
    so that two spellings of one spec train the same model."""

    items: tuple[tuple[str, float], ...]

    @property
    def text(self) -> str:
        """The canonical spec: "gaussian:0.05,poisson:0.03"."""
        return ",".join(f"{kind}:{level!r}" for kind, level in self.items)

    def metadata(self) -> list[dict]:
        """What the checkpoint records (metadata.train_noise)."""
        return [{"kind": kind, "level": level} for kind, level in self.items]

    def apply(self, obs: np.ndarray, rng: np.random.Generator, scale=None) -> np.ndarray:
        """obs [n, n_inputs] with fresh noise: per state one of the kinds, drawn uniformly,
        at its level, times `scale` per input (None: 1); float32, as the policy takes it."""
        obs = np.asarray(obs, dtype=np.float32)
        n, width = obs.shape
        scale = np.ones(width) if scale is None else np.asarray(scale, dtype=np.float64)
        which = rng.integers(0, len(self.items), n)
        out = np.empty_like(obs)
        for i, (kind, level) in enumerate(self.items):
            chosen = which == i
            out[chosen] = add_noise(obs[chosen], sample(kind, rng, int(chosen.sum()), level, scale))
        return out

    def wrap(self, policy, rng: np.random.Generator, scale=None):
        """`policy` acting on what noisy sensors show it (the caller still sees the clean
        observations it passes in)."""
        return lambda obs: policy(self.apply(obs, rng, scale))


def generator(seed: int, stream: str, *more: int) -> np.random.Generator:
    """The generator of one use (STREAMS) of noise-aware training with training seed `seed`
    (`more`: e.g. the first episode of a validation chunk)."""
    return np.random.default_rng([int(seed), PURPOSE, STREAMS[stream], *map(int, more)])



def check_task(noise: "TrainNoise", env_id: str, noise_levels: dict) -> None:
    """Refuse a training level above the largest level the task's robustness sweep uses for
    that kind (Task.noise_levels): a level is in the task's noise units (CartPole 0.01 k,
    Acrobot's relative k = 1..9), and one far above what the policy is judged at is more
    likely a slip of units (5 for 0.05) than a wish."""
    for kind, level in noise.items:
        top = max(noise_levels.get(kind) or [0.0])
        if level > top:
            raise HypersnnError(f"--train-noise {kind}:{level:g}: above {top:g}, the largest {kind} level of "
                                f"{env_id}'s robustness sweep (levels are in the task's noise units; "
                                "docs/training.md)")

def parse(text: str, what: str | None = None) -> TrainNoise:
    """A spec `KIND:LEVEL[,KIND:LEVEL...]` as a TrainNoise; anything else is a one-line
    HypersnnError that starts with `what` (default: "--train-noise 'TEXT'")."""
    shown = text if len(text) <= 40 else text[:40] + "..."
    what = f"--train-noise {shown!r}" if what is None else what
    usage = f"expected KIND:LEVEL items such as {EXAMPLE} (kinds {', '.join(KINDS)}; 0 < level <= {MAX_LEVEL:g})"
    found: dict[str, float] = {}
    for item in text.split(","):
        kind, sep, level_text = item.strip().partition(":")
        kind = kind.strip()
        if not sep or not kind:
            raise HypersnnError(f"{what}: {usage}")
        if kind not in KINDS:
            raise HypersnnError(f"{what}: noise {kind[:20]!r}: expected one of {', '.join(KINDS)}")
        if kind in found:
            raise HypersnnError(f"{what}: {kind} given twice; each kind at most once")
        try:
            level = float(level_text)
        except ValueError:
            level = math.nan
        if not (math.isfinite(level) and 0 < level <= MAX_LEVEL):
            raise HypersnnError(f"{what}: level {level_text.strip()[:20]!r} of {kind}: expected a "
                                f"number with 0 < level <= {MAX_LEVEL:g}")
        found[kind] = level
    return TrainNoise(tuple((kind, found[kind]) for kind in KINDS if kind in found))


def recorded(metadata: dict) -> TrainNoise | None:
    """The noise a checkpoint was trained with (its validated metadata.train_noise), or None
    for clean training."""
    items = metadata.get("train_noise") if isinstance(metadata, dict) else None
    if not items:
        return None
    by_kind = {item["kind"]: float(item["level"]) for item in items}
    return TrainNoise(tuple((kind, by_kind[kind]) for kind in KINDS if kind in by_kind))


def trained_with(metadata: dict) -> str:
    """"clean", or the canonical spec a checkpoint was trained with."""
    noise = recorded(metadata)
    return "clean" if noise is None else noise.text
