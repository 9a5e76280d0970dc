"""Everything that differs per control task, in one table; nothing else branches on the task.

Fields:
    hidden          widths of the spiking layers (the paper's Table 1 networks)
    input_range     m of Algorithm 1 per input: the authors' value for the task
    eval_max_steps  the paper's evaluation step cap (CartPole 2000, not Gymnasium's 500)
    shaping         reward used *only* while training the DQN teacher; evaluation always
                    uses the environment's own reward
    teacher         Stable-Baselines3 DQN settings for the float teacher network
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .errors import HypersnnError


def _cartpole_shaping(obs: np.ndarray, reward: float) -> float:
    # Keep the cart near the centre and the pole upright; stays in [0, 1] while alive so
    # that ending the episode is never attractive.
    return float(1.0 - 0.5 * abs(obs[0]) / 2.4 - 0.5 * abs(obs[2]) / 0.2095)


@dataclass(frozen=True)
class Task:
    env_id: str
    hidden: tuple[int, ...]
    input_range: tuple[float, ...]
    eval_max_steps: int
    shaping: Callable[[np.ndarray, float], float] | None
    teacher: dict = field(default_factory=dict)
    # default DQN budget (environment steps); training stops earlier once the teacher's
    # greedy policy reaches the step cap on every validation episode
    timesteps: int = 100_000


TASKS: dict[str, Task] = {
    "CartPole-v1": Task(
        env_id="CartPole-v1",
        hidden=(10,),
        input_range=(4.8, 4.8, 4.8, 4.8),
        eval_max_steps=2000,
        shaping=_cartpole_shaping,
        teacher=dict(net_arch=[256, 256], n_envs=4, learning_rate=2.3e-3, batch_size=64,
                     buffer_size=100_000, learning_starts=1000, gamma=0.99,
                     target_update_interval=10, train_freq=64, gradient_steps=64,
                     exploration_fraction=0.16, exploration_final_eps=0.04),
    ),
}


def get_task(env_id: str) -> Task:
    try:
        return TASKS[env_id]
    except KeyError:
        raise HypersnnError(f"unknown task {env_id!r}; supported: {', '.join(sorted(TASKS))}") from None
