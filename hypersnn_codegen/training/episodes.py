"""The episodes control training runs: validation on the validation seeds of a training
seed, and states collected from fresh training seeds (envs/rollout.py's seed ranges)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from hypersnn_codegen.envs.rollout import (TRAIN_SEED_BASE, VALIDATION_SEED_BASE, EpisodeGroup, run_episodes,
                                           run_groups)
from hypersnn_codegen.envs.tasks import Task
from hypersnn_codegen.training.noise import TrainNoise, generator


class NoisySignal:
    """What the noisy half of noise-aware validation told: a run tells nothing when every noisy
    episode scored the same, below the clean episodes' mean (the noise makes every episode
    fail alike: MountainCar at the step cap, docs/training.md "Choosing the level"). Then
    only the clean half ranks rounds, and the level is likely too high for the task."""

    def __init__(self):
        self.runs, self.flat, self.reward = 0, 0, 0.0

    def see(self, clean: np.ndarray, noisy: np.ndarray) -> None:
        self.runs += 1
        if np.ptp(noisy) == 0 and noisy[0] < clean.mean():
            self.flat, self.reward = self.flat + 1, float(noisy[0])

    def warning(self, spec: str) -> str | None:
        """A line for the log when at least half of the runs told nothing, else None."""
        if self.runs == 0 or 2 * self.flat < self.runs:
            return None
        return (f"warning: under the training noise {spec}, {self.flat} of {self.runs} validation runs scored "
                f"every noisy episode alike ({self.reward:.1f}, below the clean episodes), so in those the clean "
                "half alone chose the round; a lower level may train better (docs/training.md, \"Choosing the "
                "level\")")


def validate(policy, task: Task, seed: int, episodes: int, noise: TrainNoise | None = None,
             signal: NoisySignal | None = None) -> tuple[float, float]:
    """(mean, std) of the reward of `policy` on the validation episodes of training seed `seed`.

    noise (noise-aware training): the episodes are run twice, on clean observations and on
    noisy ones, and the score is over both (the mean of the two means). Validated on noisy
    runs only, 4 of the 15 noise-aware models of the Acrobot grid scored -265.7 to -500.0 on
    clean sensors, where clean-trained ones scored -77 to -91 (docs/training.md). The noisy
    runs see the same noise in every validation run of the seed: each chunk of episodes
    draws from its own generator (seed, the chunk's first episode), for every environment of
    the chunk at every step, so the noise an episode meets does not depend on the policy (as
    in the robustness sweep), and two rounds are compared under identical noise. signal, if
    given, sees the clean and the noisy rewards of the run."""
    first = VALIDATION_SEED_BASE + 1000 * seed
    groups = [EpisodeGroup(episodes, first)]
    if noise is not None:
        def perturb(start):
            rng = generator(seed, "validate", start)
            return lambda obs: noise.apply(obs, rng, task.noise_scale)

        groups.append(EpisodeGroup(episodes, first, perturb))
    rewards = run_groups(policy, task.env_id, groups, task.eval_max_steps)[0]
    if signal is not None and noise is not None:
        signal.see(*rewards)
    r = np.concatenate(rewards)
    return float(r.mean()), float(r.std())


def collect(policy, task: Task, rng: np.random.Generator, n_envs: int, epsilon: float) -> np.ndarray:
    """States visited by `policy` with epsilon-random actions, from fresh training seeds."""
    seen: list[np.ndarray] = []
    n_act = gym.make(task.env_id).action_space.n

    def act(obs):
        a = policy(obs)
        flip = rng.random(len(a)) < epsilon
        return np.where(flip, rng.integers(0, n_act, len(a)), a)

    run_episodes(act, task.env_id, n_envs, int(rng.integers(TRAIN_SEED_BASE, VALIDATION_SEED_BASE)),
                 task.eval_max_steps, on_step=lambda o, a: seen.append(o.copy()))
    return np.concatenate(seen)
