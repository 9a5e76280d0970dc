"""Run many episodes side by side on Gymnasium's vector environments.

The set of episodes is fixed by (env id, seed, number of episodes, step cap): all episodes
of a chunk start with one `reset(seed=...)`, so the same arguments give the same initial
states, and every episode starts from a distinct one. Episodes end at termination or at
`max_steps`; finished environments are masked (their automatic resets are ignored).
"""

from __future__ import annotations

from typing import Callable

import gymnasium as gym
import numpy as np

CHUNK = 256  # environments stepped together

# Seed ranges, kept apart so that a reward is never measured on states training saw:
# evaluation and verification use seeds from 0 (the CLI's --seed, default 0);
# training draws from TRAIN_SEED_BASE, its model selection from VALIDATION_SEED_BASE.
TRAIN_SEED_BASE = 1_000_000_000
VALIDATION_SEED_BASE = 2_000_000_000


def make_vector_env(env_id: str, n: int, max_steps: int) -> gym.vector.VectorEnv:
    # Uses the task's vectorised implementation where Gymnasium has one (CartPole).
    try:
        return gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point",
                            max_episode_steps=max_steps)
    except (gym.error.Error, ValueError, TypeError):
        return gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", max_episode_steps=max_steps)


def run_episodes(policy: Callable[[np.ndarray], np.ndarray], env_id: str, episodes: int,
                 seed: int, max_steps: int,
                 on_step: Callable[[np.ndarray, np.ndarray], None] | None = None,
                 chunk: int = CHUNK) -> tuple[np.ndarray, int]:
    """policy(obs [n_active, n_obs]) -> actions; returns (episode rewards, total steps).

    on_step(obs, actions) sees every observation the policy acted on (for verification
    and for collecting visited states)."""
    rewards = np.zeros(episodes, dtype=np.float64)
    total_steps = 0
    for start in range(0, episodes, chunk):
        n = min(chunk, episodes - start)
        env = make_vector_env(env_id, n, max_steps)
        try:
            obs, _ = env.reset(seed=seed + start)
            done = np.zeros(n, dtype=bool)
            ret = np.zeros(n, dtype=np.float64)
            while not done.all():
                active = ~done
                act_obs = obs[active]
                a = np.asarray(policy(act_obs)).astype(np.int64)
                if on_step is not None:
                    on_step(act_obs, a)
                actions = np.zeros(n, dtype=np.int64)
                actions[active] = a
                obs, r, term, trunc, _ = env.step(actions)
                ret += np.where(active, r, 0.0)
                total_steps += int(active.sum())
                done |= (term | trunc) & active
        finally:
            env.close()
        rewards[start:start + n] = ret
    return rewards, total_steps
