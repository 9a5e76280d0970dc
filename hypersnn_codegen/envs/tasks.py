"""Everything that differs per control task, in one table; nothing else branches on the task.

Fields:
    hidden          widths of the hidden (spiking) layers (the paper's Table 5 networks)
    input_range     m of Algorithm 1 per input: the observation's useful range
    eval_max_steps  the paper's evaluation step cap (CartPole 2000, not Gymnasium's 500)
    solved_reward   validation mean reward at which a training stage stops early (more
                    rounds cannot improve it meaningfully)
    shaping         reward used *only* while training the DQN teacher; evaluation always
                    uses the environment's own reward
    teacher         Stable-Baselines3 DQN settings for the float teacher network
                    (rl-baselines3-zoo's tuned values where they exist)
    timesteps       default DQN budget (environment steps)
    check_every     teacher validation interval (environment steps); the best validated
                    teacher is kept, since DQN's greedy reward swings between checkpoints

The four tasks of the paper are presets; `task_for` gives the settings of any supported
Gymnasium environment (gym_env.check_spaces), a preset's with the options a user changed
(docs/training.md, "Your own environment"). A checkpoint whose settings are not a preset's
records them in its metadata (`settings_metadata`), and every command after training reads
them from there (`checkpoint_task`), never from this table.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from hypersnn_codegen.envs.gym_env import check_spaces
from hypersnn_codegen.envs.interface import Interface
from hypersnn_codegen.envs.rollout import registered_spec
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.limits import MAX_STEPS, check_network


def _cartpole_shaping(obs: np.ndarray, reward: float) -> float:
    # Keep the cart near the centre and the pole upright; stays in [0, 1] while alive so
    # that ending the episode is never attractive.
    return float(1.0 - 0.5 * abs(obs[0]) / 2.4 - 0.5 * abs(obs[2]) / 0.2095)


def _mountaincar_shaping(obs: np.ndarray, reward: float) -> float:
    # A bonus for speed helps exploration find the goal; it stays below the -1 step
    # penalty (|v| <= 0.07), so reaching the goal sooner is still always better.
    return float(reward + 10.0 * abs(obs[1]))


# rl-baselines3-zoo's DQN settings for Acrobot-v1 and LunarLander (the same recipe)
_ZOO_DQN = dict(net_arch=[256, 256], n_envs=1, learning_rate=6.3e-4, batch_size=128,
                buffer_size=50_000, learning_starts=0, gamma=0.99,
                target_update_interval=250, train_freq=4, gradient_steps=-1,
                exploration_fraction=0.12, exploration_final_eps=0.1)
# rl-baselines3-zoo's DQN settings for CartPole-v1: the default teacher of every environment
# that is not a preset. Unshaped and untuned it solved CartPole-v0 in 31,000 steps and an
# Acrobot-v1 that is not the preset in 41,000, where _ZOO_DQN left CartPole-v0 at 150 of
# 195 after 100,000 (benchmarks/results/default_teacher.md, docs/training.md); half a
# gradient step of 64 per environment step, a quarter of _ZOO_DQN's work per step.
DEFAULT_DQN = dict(net_arch=[256, 256], n_envs=1, learning_rate=2.3e-3, batch_size=64,
                   buffer_size=100_000, learning_starts=1000, gamma=0.99,
                   target_update_interval=10, train_freq=256, gradient_steps=128,
                   exploration_fraction=0.16, exploration_final_eps=0.04)


@dataclass(frozen=True)
class Task:
    env_id: str
    hidden: tuple[int, ...]
    input_range: tuple[float, ...] | None  # None: estimated by train (--input-range auto)
    eval_max_steps: int
    solved_reward: float
    shaping: Callable[[np.ndarray, float], float] | None
    teacher: dict = field(default_factory=dict)
    timesteps: int = 100_000
    check_every: int = 2000
    # Sensor noise (noise.py): per-input scale and the default levels of each noise kind.
    noise_scale: tuple[float, ...] | None = None  # None: 1 for every input
    noise_levels: dict = field(default_factory=dict)
    # Its inputs, actions and time step in a firmware engineer's terms (from the environment's
    # docstring): the exported examples' comments and control period (envs/interface.py).
    interface: Interface | None = None


def _k(first: int, last: int, unit: float) -> tuple[float, ...]:
    return tuple(round(k * unit, 10) for k in range(first, last + 1))


TASKS: dict[str, Task] = {
    "CartPole-v1": Task(
        env_id="CartPole-v1",
        hidden=(10,),
        input_range=(4.8, 4.8, 4.8, 4.8),
        eval_max_steps=2000,
        solved_reward=2000,
        shaping=_cartpole_shaping,
        teacher=dict(net_arch=[256, 256], n_envs=4, learning_rate=2.3e-3, batch_size=64,
                     buffer_size=100_000, learning_starts=1000, gamma=0.99,
                     target_update_interval=10, train_freq=64, gradient_steps=64,
                     exploration_fraction=0.16, exploration_final_eps=0.04),
        # the paper's levels (section 3.3): k * 0.01
        noise_levels={"gaussian": _k(0, 9, 0.01), "uniform": _k(3, 11, 0.01), "poisson": _k(0, 9, 0.01),
                      "jitter": _k(0, 8, 0.01)},
        interface=Interface(
            inputs=("cart position, m", "cart velocity, m/s", "pole angle, rad (0 = upright)",
                    "pole angular velocity, rad/s"),
            order="", actions=("push the cart to the left", "push the cart to the right"),
            period_ms=20, period_why="CartPole-v1 advances 0.02 s per step (its tau), the rate it was trained at"),
    ),
    # cos/sin of both joint angles lie in [-1, 1]; the joint speeds are bounded by 4 pi
    # and 9 pi (the authors use 9 pi for every input, which leaves the cos/sin inputs
    # only +-4 quantization levels at 8 bits).
    "Acrobot-v1": Task(
        env_id="Acrobot-v1",
        hidden=(64,),
        input_range=(1.0, 1.0, 1.0, 1.0, 4 * np.pi, 9 * np.pi),
        eval_max_steps=500,
        solved_reward=-75,
        shaping=None,
        teacher=_ZOO_DQN,
        timesteps=100_000,
        check_every=5000,
        # the paper's relative noise: 0.1 k on the first four inputs, 0.4 k and 0.9 k on the
        # two speeds, k = 1..9
        noise_scale=(0.1, 0.1, 0.1, 0.1, 0.4, 0.9),
        noise_levels=dict.fromkeys(("gaussian", "uniform", "poisson", "jitter"), _k(1, 9, 1.0)),
        interface=Interface(
            inputs=("cos(theta1), theta1 = first joint angle (0 = link pointing down)", "sin(theta1)",
                    "cos(theta2), theta2 = second joint angle relative to the first link", "sin(theta2)",
                    "angular velocity of theta1, rad/s", "angular velocity of theta2, rad/s"),
            order="", actions=("torque -1 N m on the actuated joint", "torque 0", "torque +1 N m"),
            period_ms=200, period_why="Acrobot-v1 integrates 0.2 s per step (its dt), the rate it was trained at"),
    ),
    # position in [-1.2, 0.6], velocity in [-0.07, 0.07]
    "MountainCar-v0": Task(
        env_id="MountainCar-v0",
        hidden=(24, 24),
        input_range=(1.2, 0.07),
        eval_max_steps=200,
        solved_reward=-100,
        shaping=_mountaincar_shaping,
        teacher=dict(net_arch=[256, 256], n_envs=1, learning_rate=4e-3, batch_size=128,
                     buffer_size=10_000, learning_starts=1000, gamma=0.98,
                     target_update_interval=600, train_freq=16, gradient_steps=8,
                     exploration_fraction=0.2, exploration_final_eps=0.07),
        timesteps=120_000,
        check_every=5000,
        # k * 0.01, k = 0..9, as for CartPole: the paper quotes MountainCar levels so
        # ("the MLP baseline ... hitting -200.0 by +0.05GN")
        noise_levels=dict.fromkeys(("gaussian", "uniform", "poisson", "jitter"), _k(0, 9, 0.01)),
        interface=Interface(
            inputs=("car position along the x axis, m (-1.2..0.6)", "car velocity, -0.07..0.07 per step"),
            order="", actions=("accelerate to the left", "do not accelerate", "accelerate to the right"),
            period_ms=100, period_why="MountainCar-v0 has no time unit (its velocity is per step): "
                                      "set the period your car's steps take"),
    ),
    # the authors' m = 2 for every input (positions, speeds, angle, leg contacts)
    "LunarLander-v3": Task(
        env_id="LunarLander-v3",
        hidden=(64, 64),
        input_range=(2.0,) * 8,
        eval_max_steps=1000,
        solved_reward=260,
        shaping=None,
        teacher=_ZOO_DQN,
        timesteps=250_000,
        check_every=10_000,
        # k * 0.01, k = 0..9, as for CartPole and MountainCar (the paper does not list them)
        noise_levels=dict.fromkeys(("gaussian", "uniform", "poisson", "jitter"), _k(0, 9, 0.01)),
        interface=Interface(
            inputs=("lander x position", "lander y position", "x velocity", "y velocity", "angle, rad",
                    "angular velocity", "left leg touches the ground (1) or not (0)",
                    "right leg touches the ground (1) or not (0)"),
            order="", actions=("do nothing", "fire the left orientation engine", "fire the main engine",
                               "fire the right orientation engine"),
            period_ms=20, period_why="LunarLander-v3 simulates 50 steps per second (its FPS), the rate it was "
                                     "trained at"),
    ),
}


def get_task(env_id: str) -> Task:
    try:
        return TASKS[env_id]
    except KeyError:
        raise HypersnnError(f"unknown task {env_id!r}; supported: {', '.join(sorted(TASKS))}") from None


# --------------------------------------------------------------------------- any environment

AUTO = "auto"  # --input-range auto: estimated from the teacher's own episodes
# The auto rule (docs/training.md): m_j = AUTO_MARGIN * the AUTO_PERCENTILE-th percentile of
# |obs_j| over the teacher's states; an input that is 0 on more than that share of the states
# (a contact flag) takes AUTO_MARGIN * its largest |obs_j|; one that never leaves 0 takes 1.
AUTO_PERCENTILE = 99.5
AUTO_MARGIN = 1.1
# Any input range (given or estimated) lies in these bounds: the 32-bit input scale
# (2^31 - 1) / m stays a finite float32 and an 8-bit level at least 1e-8 of the unit.
INPUT_RANGE_MIN, INPUT_RANGE_MAX = 1e-6, 1e9
DEFAULT_HIDDEN = (32, 32)  # spiking layers of an environment that is not a preset
DEFAULT_MAX_STEPS = 1000  # evaluation cap where the environment registers none
# Sensor-noise levels of a non-preset environment: k * 0.01 of each input's range m_j (the
# noise scale is the input range), k = 0..9 as the presets' absolute levels
DEFAULT_NOISE_LEVELS = dict.fromkeys(("gaussian", "uniform", "poisson", "jitter"), _k(0, 9, 0.01))
NO_EARLY_STOP = math.inf  # solved_reward of an environment without one: never stops early


def check_input_range(values, n_obs: int, what: str = "--input-range") -> tuple[float, ...]:
    """n_obs finite ranges in INPUT_RANGE_MIN..INPUT_RANGE_MAX, as floats."""
    try:
        m = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise HypersnnError(f"{what}: expected numbers or {AUTO!r}") from None
    if len(m) != n_obs:
        raise HypersnnError(f"{what}: {len(m)} values; the environment has {n_obs} inputs (one range each, "
                            f"or {AUTO!r})")
    bad = [v for v in m if not INPUT_RANGE_MIN <= v <= INPUT_RANGE_MAX]  # NaN fails too
    if bad:
        raise HypersnnError(f"{what}: {bad[0]!r} is out of range; each input's range m (inputs are clamped "
                            f"to [-m, m]) must lie in {INPUT_RANGE_MIN:g}..{INPUT_RANGE_MAX:g}")
    return m


def task_for(env_id: str, *, hidden: Sequence[int] | None = None,
             input_range: Sequence[float] | str | None = None, max_steps: int | None = None,
             solved: float | None = None) -> Task:
    """The task settings for the registered environment `env_id` (gym_env.resolve_env gives
    it): the preset's where it is one of TASKS, else the defaults above, with each given
    option in place of its default.

    hidden: widths of the spiking layers; input_range: m per input, or "auto" (the Task's
    input_range is then None until train estimates it: `with_input_range`); None keeps a
    preset's ranges and is "auto" for any other environment; max_steps: the evaluation cap
    (else the preset's, the environment's max_episode_steps, or DEFAULT_MAX_STEPS); solved:
    the early-stop reward (else the preset's, the environment's reward_threshold, or none)."""
    n_obs, n_act = check_spaces(env_id)
    spec = registered_spec(env_id)
    task = TASKS.get(env_id) or Task(
        env_id=env_id, hidden=DEFAULT_HIDDEN, input_range=None,
        eval_max_steps=int(spec.max_episode_steps or DEFAULT_MAX_STEPS),
        solved_reward=float(spec.reward_threshold) if spec.reward_threshold is not None else NO_EARLY_STOP,
        shaping=None, teacher=DEFAULT_DQN, timesteps=100_000, check_every=5000,
        noise_levels=DEFAULT_NOISE_LEVELS)
    changes = {}
    if hidden is not None:
        widths = tuple(hidden)
        if not widths or not all(isinstance(w, (int, np.integer)) and not isinstance(w, bool) and w >= 1
                                 for w in widths):
            raise HypersnnError(f"--hidden {_join(widths)}: expected widths >= 1, e.g. 32,32")
        widths = tuple(int(w) for w in widths)
        check_network((n_obs, *widths, n_act), f"--hidden {_join(widths)}")
        changes["hidden"] = widths
    if isinstance(input_range, str):
        if input_range != AUTO:
            raise HypersnnError(f"--input-range {input_range!r}: expected {AUTO!r} or numbers")
        changes["input_range"] = None
    elif input_range is not None:
        changes["input_range"] = check_input_range(input_range, n_obs)
    if max_steps is not None:
        if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or \
                not 1 <= max_steps <= MAX_STEPS:
            raise HypersnnError(f"--max-steps {max_steps!r}: expected a whole number in 1..{MAX_STEPS}")
        changes["eval_max_steps"] = int(max_steps)
    if solved is not None:
        if isinstance(solved, bool) or not isinstance(solved, (int, float)) or not math.isfinite(solved):
            raise HypersnnError(f"--solved {solved!r}: expected a finite reward")
        changes["solved_reward"] = float(solved)
    task = dataclasses.replace(task, **changes)
    if task.input_range is not None:
        task = with_input_range(task, task.input_range)
    return task


def with_input_range(task: Task, m: Sequence[float]) -> Task:
    """`task` with input ranges m; an environment that is not a preset takes its noise scale
    from them (noise levels are fractions of each input's range)."""
    m = tuple(float(v) for v in m)
    preset = task.env_id in TASKS
    return dataclasses.replace(task, input_range=m, noise_scale=task.noise_scale if preset else m)


def is_preset(task: Task) -> bool:
    """Whether `task` is exactly one of the paper's four (its checkpoint records no settings)."""
    return TASKS.get(task.env_id) == task


def auto_input_range(obs: np.ndarray) -> tuple[np.ndarray, dict]:
    """The auto rule on observed states obs [n, n_inputs]: (m per input, the record of the
    rule for the checkpoint's metadata, without the saturation figures)."""
    a = np.abs(np.asarray(obs, dtype=np.float64))
    m = AUTO_MARGIN * np.percentile(a, AUTO_PERCENTILE, axis=0)
    rare = m <= 0  # zero on more than AUTO_PERCENTILE % of the states
    m[rare] = AUTO_MARGIN * a.max(axis=0)[rare]
    m[m <= 0] = 1.0  # never left 0: nothing to measure
    m = np.clip(m, INPUT_RANGE_MIN, INPUT_RANGE_MAX)
    return m, {"rule": AUTO, "percentile": AUTO_PERCENTILE, "margin": AUTO_MARGIN, "states": int(len(a))}


def saturation(obs: np.ndarray, m: Sequence[float]) -> float:
    """The fraction of observed values beyond their input's range (clamped by the model)."""
    a = np.abs(np.asarray(obs, dtype=np.float64))
    return float(np.mean(a > np.asarray(m, dtype=np.float64)[None, :])) if a.size else 0.0


def settings_metadata(task: Task, input_rule: dict, caps: dict) -> dict:
    """What a checkpoint records of a task that is not a preset, for the commands after
    training (`checkpoint_task`): the evaluation cap, early-stop reward, sensor-noise scale
    and levels, and how the input range and cap were chosen (input_rule, caps: records for
    people)."""
    return {"eval_max_steps": int(task.eval_max_steps),
            "solved_reward": None if math.isinf(task.solved_reward) else float(task.solved_reward),
            "noise_scale": [float(v) for v in (task.noise_scale or (1.0,) * len(task.input_range))],
            "noise_levels": {k: [float(v) for v in levels] for k, levels in task.noise_levels.items()},
            "input_range": {**input_rule, "ranges": [float(v) for v in task.input_range]},
            **caps}


def settings_sources(task: Task, max_steps: int | None, solved: float | None) -> dict:
    """Where `task`'s evaluation cap and early-stop reward came from: {"text": for the log,
    "record": for the metadata}."""
    spec = registered_spec(task.env_id)
    preset = task.env_id in TASKS
    cap_from = ("--max-steps" if max_steps is not None else "the preset" if preset
                else "max_episode_steps" if spec.max_episode_steps else "default")
    solved_from = ("--solved" if solved is not None else "the preset" if preset
                   else "reward_threshold" if spec.reward_threshold is not None else "none")
    cap_text = {"--max-steps": "--max-steps", "the preset": "the preset's",
                "max_episode_steps": "the environment's max_episode_steps",
                "default": "the default: the environment registers no max_episode_steps"}[cap_from]
    if solved_from == "none":
        stop_text = "no early stop (neither a reward_threshold nor --solved): every round runs"
    else:
        origin = {"--solved": "--solved", "the preset": "the preset's",
                  "reward_threshold": "the environment's reward_threshold"}[solved_from]
        stop_text = f"early stop at validation reward {task.solved_reward:g} ({origin})"
    return {"text": f"evaluation cap {task.eval_max_steps} steps ({cap_text}); {stop_text}",
            "record": {"eval_max_steps_from": cap_from, "solved_reward_from": solved_from}}


def checkpoint_task(ck: dict) -> Task:
    """The task settings of a validated checkpoint: its metadata's task_settings (written by
    `settings_metadata`, bounded by checkpoint.validate), else the preset of its task, else
    defaults for a checkpoint that records none (the registry's cap, noise relative to its
    input ranges). Hidden widths and input ranges are the checkpoint's own."""
    ts = ck.get("metadata", {}).get("task_settings")
    arch = ck["architecture"]
    m = tuple(float(v) for v in np.asarray(ck["input_range"], dtype=np.float64))
    if ts is None and ck["task"] in TASKS:
        return TASKS[ck["task"]]
    base = TASKS.get(ck["task"])
    if ts is None:
        cap = int(registered_spec(ck["task"]).max_episode_steps or DEFAULT_MAX_STEPS)
        ts = {"eval_max_steps": cap, "solved_reward": None, "noise_scale": list(m),
              "noise_levels": DEFAULT_NOISE_LEVELS}
    fields = dict(hidden=tuple(arch["hidden"]), input_range=m, eval_max_steps=int(ts["eval_max_steps"]),
                  solved_reward=NO_EARLY_STOP if ts["solved_reward"] is None else float(ts["solved_reward"]),
                  noise_scale=tuple(float(v) for v in ts["noise_scale"]),
                  # the recorded levels of each known noise kind (checkpoint.validate bounds them)
                  noise_levels={k: tuple(float(v) for v in ts["noise_levels"].get(k, default))
                                for k, default in DEFAULT_NOISE_LEVELS.items()})
    if base is not None:
        return dataclasses.replace(base, **fields)
    return Task(env_id=ck["task"], shaping=None, teacher=DEFAULT_DQN, **fields)


def _join(widths) -> str:
    return ",".join(str(w) for w in widths)
