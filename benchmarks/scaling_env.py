"""The environment of benchmarks/bench_scaling.py's synthetic models: importing this module
registers `HsnnUniform-v0`, whose every observation is 8 values drawn uniformly in [-1, 1]
(the distribution the issue's CMSIS-NN figures were measured on, and the synthetic models'
input range) and whose 4 actions change nothing. It exists so that the project's own
commands (`mcu`'s closed-loop "trace" inputs, `verify`'s episodes) run on those inputs:

    PYTHONPATH=. hypersnn-codegen mcu MODEL.pt --env benchmarks.scaling_env:HsnnUniform-v0 ...

(from the repository root; `python -m hypersnn_codegen` has the root on its path already).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

ENV_ID = "HsnnUniform-v0"
N_INPUTS = 8
N_ACTIONS = 4
MAX_STEPS = 1000  # the registered cap: the rollouts of mcu (500 steps) and verify stop sooner


class UniformObservations(gym.Env):
    """Observations uniform in [-1, 1]^8 from the episode's seed, reward 0, no end but the cap."""

    observation_space = spaces.Box(-1.0, 1.0, (N_INPUTS,), np.float32)
    action_space = spaces.Discrete(N_ACTIONS)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self._draw(), {}

    def step(self, action):
        return self._draw(), 0.0, False, False, {}

    def _draw(self) -> np.ndarray:
        return self.np_random.uniform(-1.0, 1.0, N_INPUTS).astype(np.float32)


if ENV_ID not in gym.envs.registry:
    gym.register(ENV_ID, entry_point=UniformObservations, max_episode_steps=MAX_STEPS)
