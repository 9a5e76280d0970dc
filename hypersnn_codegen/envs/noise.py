"""Sensor noise added to observations (the paper's section 3.3), as the authors define it.

Four kinds, each a function of a random generator, the noise level k and a per-input
scale (`Task.noise_scale`: 1 for every input except Acrobot, whose relative noise is
0.1 k on the four angle terms and 0.4 k, 0.9 k on the two velocities):

    gaussian  k * s_i * N(0, 1)
    uniform   k * s_i * U(-1, 1)
    poisson   k * s_i * Poisson(1)                 (not zero-mean, as the authors')
    jitter    cumsum_i (N(0, k * s_i))             (clock jitter: the authors' cumulative sum
                                                    of normal draws over the observation vector)

The noisy observation is computed in float64 and rounded to float32, the type the policy
takes, so every backend sees the same numbers. `add_noise` is the one definition; the
wrappers and the vectorised sweeps all call it.

Two Gymnasium wrappers, both recording their arguments (`RecordConstructorArgs`) so that
`gym.make(env.spec)` rebuilds them and `check_env` accepts them:
`NoisyObservation` wraps one environment, `NoisyVectorObservation` a vector environment
(one batched draw per step, the way the robustness sweep draws). Both are seeded by
`reset(seed=s)` from (s, kind, level) and declare an unbounded float32 Box.
"""

from __future__ import annotations

import zlib

import gymnasium as gym
import numpy as np

from hypersnn_codegen.errors import HypersnnError

KINDS = ("gaussian", "uniform", "poisson", "jitter")
# The largest noise level anything here accepts from a user or a file (--train-noise, a
# checkpoint's train_noise). Levels are in a task's noise units (level x each input's noise
# scale), and Acrobot's relative levels go to 9 (docs/robustness.md); training also refuses a
# level above the largest its task's robustness sweep uses (training/noise.py check_task).
MAX_LEVEL = 10.0
LABELS = {"gaussian": "Gaussian noise (GN)", "uniform": "Uniform noise (UN)", "poisson": "Poisson noise (PN)",
          "jitter": "Clock jitter noise (CJN)"}


def check_kind(kind: str) -> str:
    if kind not in KINDS:
        raise HypersnnError(f"noise {kind!r}: expected one of {', '.join(KINDS)}")
    return kind


def sample(kind: str, rng: np.random.Generator, n: int, level: float, scale: np.ndarray) -> np.ndarray:
    """Noise for n observations [n, len(scale)] (float64)."""
    scale = np.asarray(scale, dtype=np.float64)
    shape = (n, scale.shape[0])
    if kind == "gaussian":
        return level * scale * rng.standard_normal(shape)
    if kind == "uniform":
        return level * scale * rng.uniform(-1.0, 1.0, shape)
    if kind == "poisson":
        return level * scale * rng.poisson(1.0, shape)
    if kind == "jitter":
        return np.cumsum(level * scale * rng.standard_normal(shape), axis=1)
    raise HypersnnError(f"noise {kind!r}: expected one of {', '.join(KINDS)}")


def add_noise(obs: np.ndarray, noise: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore", invalid="ignore"):
        return (np.asarray(obs, dtype=np.float64) + noise).astype(np.float32)


def noise_rng(seed: int, kind: str, level: float, chunk_start: int = 0) -> np.random.Generator:
    """The generator of one (kind, level) cell: the same noise whichever other cells,
    models or backend share the run."""
    level_key = int(round(float(level) * 1e9))
    return np.random.default_rng([seed, zlib.crc32(kind.encode()), level_key & 0xFFFFFFFF, level_key >> 32,
                                  chunk_start])


def _checked_args(space: gym.Space, who: str, kind, level, scale, seed) -> tuple[str, float, np.ndarray, int]:
    """(kind, level, scale [n], seed) checked against the observation space of one
    environment, each problem named in one line."""
    if not isinstance(space, gym.spaces.Box):
        raise HypersnnError(f"{who}: needs a Box observation space, got {space}")
    check_kind(kind)
    try:
        level = float(level)
    except (TypeError, ValueError):
        raise HypersnnError(f"{who}: noise level {level!r} is not a number") from None
    if not (np.isfinite(level) and level >= 0):
        raise HypersnnError(f"{who}: noise level {level!r}: expected a finite number >= 0")
    n = int(np.prod(space.shape))
    try:
        scale = np.ones(n) if scale is None else np.asarray(scale, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise HypersnnError(f"{who}: noise scale {scale!r} is not a list of numbers") from None
    if scale.shape != (n,) or not np.isfinite(scale).all():
        raise HypersnnError(f"{who}: noise scale: expected {n} finite numbers (one per observation "
                            f"input), got {scale.tolist()}")
    # Keeping k * s_i within float32's range keeps every draw finite in float64 (an
    # infinite k * s_i times a Poisson 0, or a cumulative sum of +inf and -inf, would be
    # NaN), so an observation is never NaN; anything larger only gives infinities anyway.
    if level * np.abs(scale).max(initial=0.0) > np.finfo(np.float32).max:
        raise HypersnnError(f"{who}: noise level {level!r} times scale exceeds float32's range")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise HypersnnError(f"{who}: noise seed {seed!r}: expected an integer >= 0")
    return kind, level, scale, int(seed)


def noisy_space(space: gym.spaces.Box) -> gym.spaces.Box:
    """The space of the noisy observations of an environment with observation space
    `space`. Unbounded: Gaussian and jitter noise have no bound, so the inner space's bounds
    (widened by any finite amount) would not hold every observation, and a sum beyond
    float32's range rounds to +-inf, which only an infinite bound contains. float32: what
    `add_noise` returns, whatever the inner dtype."""
    return gym.spaces.Box(-np.inf, np.inf, shape=space.shape, dtype=np.float32)


def _scale_arg(scale) -> tuple[float, ...] | None:
    # the recorded form: JSON- and spec-friendly (no numpy arrays)
    return None if scale is None else tuple(float(v) for v in np.asarray(scale, dtype=np.float64).reshape(-1))


class NoisyObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Adds one kind of noise to every observation of a single environment.

    Seeded: `reset(seed=s)` also reseeds the noise (`noise_rng(s, kind, level)`), so an
    episode's noise is reproducible; without a seed the noise generator continues (the
    first episodes before any seeded reset draw from `noise_rng(seed, kind, level)`).
    scale: one factor per observation input (None: 1 each). The observation space is
    `noisy_space` of the inner one."""

    def __init__(self, env: gym.Env, kind: str, level: float, scale=None, seed: int = 0):
        kind, level_f, scale_a, seed = _checked_args(env.observation_space, "NoisyObservation",
                                                     kind, level, scale, seed)
        gym.utils.RecordConstructorArgs.__init__(self, kind=kind, level=level_f, scale=_scale_arg(scale),
                                                 seed=seed)
        gym.ObservationWrapper.__init__(self, env)
        self.kind, self.level, self.scale = kind, level_f, scale_a
        self.observation_space = noisy_space(env.observation_space)
        self._rng = noise_rng(seed, kind, level_f)

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self._rng = noise_rng(seed, self.kind, self.level)
        return super().reset(seed=seed, options=options)

    def observation(self, observation):
        noise = sample(self.kind, self._rng, 1, self.level, self.scale)[0]
        return add_noise(observation, noise.reshape(np.shape(observation)))


class NoisyVectorObservation(gym.vector.VectorObservationWrapper, gym.utils.RecordConstructorArgs):
    """Adds one kind of noise to the observation of every sub-environment of a vector
    environment: one `sample(kind, rng, num_envs, level, scale)` call per reset and per step,
    row i for sub-environment i (finished or just auto-reset ones included).

    Seeded: `reset(seed=s)` (an int, or a list whose first entry is s) reseeds the noise
    with `noise_rng(s, kind, level)`; a reset without a seed (or with a list starting with
    None) continues the generator, which starts as `noise_rng(seed, kind, level)`.

    The robustness sweep (`evaluation/robustness.py`'s `perturb_for`, stepped by
    `envs/rollout.py`'s `run_groups`) draws the same way: each chunk of CHUNK episodes is
    one vector environment reset with seed + chunk_start, whose observations get one
    `sample` call per step from `noise_rng(seed, kind, level, chunk_start)`. So this wrapper
    around `make_vector_env(env_id, n, max_steps)` reset with seed S gives exactly the
    observations the sweep's policy sees for its first chunk (n <= CHUNK episodes, seed S);
    for a later chunk the sweep's generator is keyed by (S, chunk_start), not by the chunk's
    reset seed, so it differs. (The sweep first rounds the clean observations to float32,
    no change for an environment with float32 observations, as every task's.)"""

    def __init__(self, env: gym.vector.VectorEnv, kind: str, level: float, scale=None, seed: int = 0):
        kind, level_f, scale_a, seed = _checked_args(env.single_observation_space, "NoisyVectorObservation",
                                                     kind, level, scale, seed)
        gym.utils.RecordConstructorArgs.__init__(self, kind=kind, level=level_f, scale=_scale_arg(scale),
                                                 seed=seed)
        gym.vector.VectorObservationWrapper.__init__(self, env)
        self.kind, self.level, self.scale = kind, level_f, scale_a
        self.single_observation_space = noisy_space(env.single_observation_space)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self._rng = noise_rng(seed, kind, level_f)

    def reset(self, *, seed=None, options=None):
        first = (seed[0] if len(seed) > 0 else None) if isinstance(seed, (list, tuple)) else seed
        if first is not None:
            self._rng = noise_rng(first, self.kind, self.level)
        return super().reset(seed=seed, options=options)

    def observations(self, observations):
        noise = sample(self.kind, self._rng, self.num_envs, self.level, self.scale)
        return add_noise(observations, noise.reshape(np.shape(observations)))
