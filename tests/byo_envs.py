"""Environments a user brings, for tests/test_byo_env.py: named on the command line as
`byo_envs:ByoCart-v0` (with tests/ on PYTHONPATH), importing this module registers them.

ByoCart-v0 is the supported kind: a 1-D float64 Box observation (cast to float32 by the
tool) and Discrete(3) actions, a cap registered (max_episode_steps) and no reward_threshold
(so training does not stop early). Its third input is always 0 (the auto input range's
floor) and its fourth is 0 except in rare states (its percentile rule's fallback). The
others have spaces the tool refuses.

If BYO_ENVS_MARKER names a file, importing this module appends its name there: a test
that loads a checkpoint of ByoCart-v0 checks that nothing imported it.
"""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
from gymnasium import spaces

if os.environ.get("BYO_ENVS_MARKER"):
    with open(os.environ["BYO_ENVS_MARKER"], "a") as fh:
        fh.write(__name__ + "\n")


class ByoCart(gym.Env):
    """A cart on a rail: push left, coast or push right; reward 1 - |x| per step, the episode
    ends when |x| > 1."""

    observation_space = spaces.Box(-np.inf, np.inf, (4,), np.float64)
    action_space = spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.v = self.np_random.uniform(-0.5, 0.5), self.np_random.uniform(-0.05, 0.05)
        return self._obs(), {}

    def _obs(self):
        near_edge = 1.0 if abs(self.x) > 0.95 else 0.0  # a rare contact-like flag
        return np.array([self.x, self.v, 0.0, near_edge], dtype=np.float64)

    def step(self, action):
        self.v = 0.95 * self.v + 0.01 * (int(action) - 1)
        self.x += self.v
        terminated = abs(self.x) > 1.0
        return self._obs(), float(1.0 - abs(self.x)), terminated, False, {}


class _Refused(gym.Env):
    """An environment whose spaces the tool refuses (set per registration)."""

    def __init__(self, observation_space, action_space):
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, True, False, {}


_FLAT = spaces.Box(-1.0, 1.0, (3,), np.float32)
REFUSED = {
    "ByoImage-v0": dict(observation_space=spaces.Box(0.0, 1.0, (8, 8), np.float32), action_space=spaces.Discrete(2)),
    "ByoDict-v0": dict(observation_space=spaces.Dict({"a": _FLAT}), action_space=spaces.Discrete(2)),
    "ByoStartOne-v0": dict(observation_space=_FLAT, action_space=spaces.Discrete(2, start=1)),
    "ByoIntBox-v0": dict(observation_space=spaces.Box(0, 9, (3,), np.int64), action_space=spaces.Discrete(2)),
}

gym.register(id="ByoCart-v0", entry_point="byo_envs:ByoCart", max_episode_steps=150)
for _id, _kwargs in REFUSED.items():
    gym.register(id=_id, entry_point="byo_envs:_Refused", kwargs=_kwargs, max_episode_steps=10)
