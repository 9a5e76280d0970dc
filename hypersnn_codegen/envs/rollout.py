"""Run many episodes side by side on Gymnasium's vector environments.

The set of episodes is fixed by (env id, seed, number of episodes, step cap): all episodes
of a chunk start with one `reset(seed=...)`, so the same arguments give the same initial
states, and every episode starts from a distinct one. Episodes end at termination or at
`max_steps`; finished environments are masked (their automatic resets are ignored).
Observations reach the policy as float32 (`as_policy_input`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import gymnasium as gym
import numpy as np

from hypersnn_codegen.errors import HypersnnError

CHUNK = 256  # environments stepped together

# Seed ranges, kept apart so that a reward is never measured on states training saw:
# evaluation and verification use seeds from 0 (the CLI's --seed, default 0);
# training draws from TRAIN_SEED_BASE, its model selection from VALIDATION_SEED_BASE.
TRAIN_SEED_BASE = 1_000_000_000
VALIDATION_SEED_BASE = 2_000_000_000


def registered_spec(env_id: str) -> gym.envs.registration.EnvSpec:
    """The registered Gymnasium environment `env_id`, looked up without importing anything.

    Gymnasium's own lookup (`gym.make`, `gym.spec`) imports `module` for an id written
    "module:EnvId"; a task id read from a checkpoint is data and must never do that, so only
    an exact entry of the registry (the environments of Gymnasium and of modules the user
    imported) is accepted."""
    spec = gym.envs.registry.get(env_id) if ":" not in env_id else None
    if spec is None:
        raise HypersnnError(f"task {env_id!r} is not a registered Gymnasium environment here "
                            "(a task named in a checkpoint is looked up, never imported)")
    return spec


def as_policy_input(obs) -> np.ndarray:
    """Observations as the policy takes them: float32, the type of the C entry's input. An
    environment with float64 (or float16) observations is seen rounded to float32, by the
    reference, the C and the teacher's labels alike (a float32 one is passed unchanged)."""
    return np.asarray(obs, dtype=np.float32)


def make_vector_env(env_id: str, n: int, max_steps: int) -> gym.vector.VectorEnv:
    # Uses the task's vectorised implementation where Gymnasium has one (CartPole).
    env_id = registered_spec(env_id).id
    try:
        return gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point",
                            max_episode_steps=max_steps)
    except (gym.error.Error, ValueError, TypeError):
        return gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", max_episode_steps=max_steps)


@dataclass
class EpisodeGroup:
    """`episodes` episodes from reset(seed=seed + k), run in chunks of CHUNK environments.
    perturb(chunk_start) -> f, with f(obs [n, n_obs]) -> the observations the policy sees
    (called once per step with every environment of the chunk, finished ones included,
    so what it draws does not depend on the policy)."""

    episodes: int
    seed: int
    perturb: Callable[[int], Callable[[np.ndarray], np.ndarray]] | None = None


def run_groups(policy: Callable[[np.ndarray], np.ndarray], env_id: str, groups: list[EpisodeGroup],
               max_steps: int, on_step: Callable[[np.ndarray, np.ndarray], None] | None = None,
               chunk: int = CHUNK, on_finished: Callable[[int], None] | None = None) -> tuple[list[np.ndarray], int]:
    """Every episode of every group stepped in lockstep, with one policy call per step on
    all active episodes together. Returns (rewards per group, total steps). A group's
    rewards are the same whatever else runs beside it: each chunk is its own vector
    environment, reset exactly as `run_episodes` resets it."""
    chunks = []  # [group, start, n, env, perturb fn, obs, done, ret]
    try:
        for g, group in enumerate(groups):
            for start in range(0, group.episodes, chunk):
                n = min(chunk, group.episodes - start)
                env = make_vector_env(env_id, n, max_steps)
                obs, _ = env.reset(seed=group.seed + start)
                obs = as_policy_input(obs)
                fn = group.perturb(start) if group.perturb is not None else None
                chunks.append([g, start, n, env, fn, obs, np.zeros(n, dtype=bool), np.zeros(n, dtype=np.float64)])
        total_steps = 0
        while True:
            live = [c for c in chunks if not c[6].all()]
            if not live:
                break
            seen = []
            for c in live:
                o = c[4](c[5]) if c[4] is not None else c[5]
                seen.append(o[~c[6]])
            batch = np.concatenate(seen)
            a = np.asarray(policy(batch)).astype(np.int64)
            if on_step is not None:
                on_step(batch, a)
            k = 0
            for c, o in zip(live, seen):
                active = ~c[6]
                actions = np.zeros(c[2], dtype=np.int64)
                actions[active] = a[k:k + len(o)]
                k += len(o)
                obs, r, term, trunc, _ = c[3].step(actions)
                c[5] = as_policy_input(obs)
                c[7] += np.where(active, r, 0.0)
                total_steps += int(active.sum())
                newly = (term | trunc) & active
                c[6] |= newly
                if on_finished is not None and newly.any():
                    on_finished(int(newly.sum()))
                if c[6].all():
                    c[3].close()
    finally:
        for c in chunks:
            c[3].close()
    rewards = [np.zeros(group.episodes, dtype=np.float64) for group in groups]
    for c in chunks:
        rewards[c[0]][c[1]:c[1] + c[2]] = c[7]
    return rewards, total_steps


def run_episodes(policy: Callable[[np.ndarray], np.ndarray], env_id: str, episodes: int,
                 seed: int, max_steps: int,
                 on_step: Callable[[np.ndarray, np.ndarray], None] | None = None,
                 chunk: int = CHUNK) -> tuple[np.ndarray, int]:
    """policy(obs [n_active, n_obs]) -> actions; returns (episode rewards, total steps).

    on_step(obs, actions) sees every observation the policy acted on (for verification
    and for collecting visited states)."""
    rewards, steps = run_groups(policy, env_id, [EpisodeGroup(episodes, seed)], max_steps, on_step, chunk)
    return rewards[0], steps
