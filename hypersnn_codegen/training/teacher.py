"""Stage 1, the teacher: a Stable-Baselines3 DQN float MLP (task.teacher: 256x256 for
CartPole) trained on the task's shaped training reward; it stops once its greedy policy
reaches the task's solved reward on the validation episodes, and the best validated
network is kept. A teacher can be stored and reused by `train --teacher FILE`, or be a
Stable-Baselines3 model the user brings (`train --teacher MODEL.zip`, read by sb3.py
without unpickling anything)."""

from __future__ import annotations

import copy
import hashlib
import io
import time

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from hypersnn_codegen.envs.rollout import TRAIN_SEED_BASE
from hypersnn_codegen.envs.tasks import Task
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.fileio import read_regular_file
from hypersnn_codegen.limits import MAX_SB3_FILE_BYTES
from hypersnn_codegen.model.checkpoint import atomic_torch_save
from hypersnn_codegen.training.budget import Budget
from hypersnn_codegen.training.episodes import validate
from hypersnn_codegen.training.progress import finish_bar, progress_bar
from hypersnn_codegen.training.sb3 import SB3Teacher, is_sb3_archive, read_model


class ShapedReward(gym.Wrapper):
    """The task's shaped training reward in place of the environment's (the teacher learns on it)."""

    def __init__(self, env, shaping):
        super().__init__(env)
        self._shaping = shaping

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, self._shaping(obs, reward), terminated, truncated, info


class Teacher:
    """The teacher's Q-network as a plain torch MLP (SB3's QNetwork without its wrapper)."""

    def __init__(self, q_net: nn.Module):
        self.q_net = q_net

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self.q_net(torch.as_tensor(obs, dtype=torch.float32)).numpy()

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.q_values(obs).argmax(axis=1)

    def margins(self, obs: np.ndarray) -> np.ndarray:
        """How much the greedy action matters in each state (the distillation weight's
        signal): the gap between the best two Q values."""
        srt = np.sort(self.q_values(obs), axis=1)
        return srt[:, -1] - srt[:, -2]


TEACHER_FORMAT = "hypersnn-codegen-teacher"


def mlp(n_in: int, arch: list[int], n_out: int) -> nn.Sequential:
    widths = [n_in, *arch]
    mods: list[nn.Module] = []
    for a, b in zip(widths[:-1], widths[1:]):
        mods += [nn.Linear(a, b), nn.ReLU()]
    mods.append(nn.Linear(widths[-1], n_out))
    return nn.Sequential(*mods)


def teacher_key(task: Task, seed: int, timesteps: int, budget: Budget) -> dict:
    return {"task": task.env_id, "seed": seed, "timesteps": timesteps,
            "net_arch": list(task.teacher["net_arch"]),
            # what of the budget the teacher depends on
            "teacher_validation": budget.teacher_validation, "max_steps": budget.max_steps}


def load_teacher(path: str, task: Task, seed: int, timesteps: int, budget: Budget) -> tuple[Teacher | SB3Teacher, dict]:
    """The teacher in `path`: a Stable-Baselines3 model (sb3.py; its observation space and
    action count must be the environment's), or a teacher saved by an earlier
    `train --teacher PATH` with the same task, seed and budget (so reusing it gives the same
    checkpoint as retraining it)."""
    raw = read_regular_file(path, MAX_SB3_FILE_BYTES, "teacher")
    if is_sb3_archive(raw, f"--teacher {path}"):
        return sb3_teacher(raw, path, task, seed, budget)
    try:
        obj = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unreadable file is the same user error
        raise HypersnnError(f"--teacher {path}: not a readable teacher file ({type(e).__name__}); it takes a "
                            "Stable-Baselines3 model (.zip) or a teacher file an earlier `train --teacher FILE` "
                            "wrote") from None
    if not isinstance(obj, dict) or obj.get("format") != TEACHER_FORMAT:
        raise HypersnnError(f"--teacher {path}: not a hypersnn-codegen teacher file nor a Stable-Baselines3 model")
    want = teacher_key(task, seed, timesteps, budget)
    if obj.get("key") != want:
        raise HypersnnError(f"--teacher {path}: was trained for {obj.get('key')}, this run needs {want}")
    probe = gym.make(task.env_id)
    net = mlp(int(probe.observation_space.shape[0]), want["net_arch"], int(probe.action_space.n))
    try:
        net.load_state_dict(obj["state_dict"])
    except (RuntimeError, KeyError, TypeError) as e:
        raise HypersnnError(f"--teacher {path}: its network does not fit ({str(e).splitlines()[0]})") from None
    return Teacher(net), dict(obj["stage"], cached=True)


def _check_observations(model, space, env_id: str, where: str) -> None:
    """The model's observation space is the environment's: the same length, and the same
    bounds wherever both give a finite one (SB3 1.x's gym wrote FLT_MAX or 2**31 - 2 where
    Gymnasium now says inf; bounds are compared at float32's 7 digits, the text SB3 stores)."""
    obs = model.observation
    n = int(space.shape[0]) if len(space.shape) == 1 else -1
    if obs.size != n:
        raise HypersnnError(f"{where}: the model observes {obs.size} values, {env_id} gives {tuple(space.shape)}")
    for side, mine, theirs in (("low", obs.low, space.low), ("high", obs.high, space.high)):
        if mine is None:
            continue
        theirs = np.asarray(theirs, dtype=np.float64).reshape(-1)
        both = np.isfinite(mine) & np.isfinite(theirs)
        off = both & ~np.isclose(mine, theirs, rtol=1e-6, atol=1e-6)
        if off.any():
            i = int(np.flatnonzero(off)[0])
            raise HypersnnError(f"{where}: the model's observation space differs from {env_id}'s: {side}[{i}] is "
                                f"{mine[i]:.7g} in the model, {theirs[i]:.7g} in the environment (trained on "
                                "another environment?)")


def sb3_teacher(raw: bytes, path: str, task: Task, seed: int, budget: Budget) -> tuple[SB3Teacher, dict]:
    """A Stable-Baselines3 model (`raw`, the bytes of `path`) as the teacher of `task`, and
    its stage record: its reward measured here on the validation episodes of `seed`."""
    t0 = time.time()
    where = f"--teacher {path}"
    model = read_model(raw, where)
    probe = gym.make(task.env_id)
    _check_observations(model, probe.observation_space, task.env_id, where)
    n_act = int(getattr(probe.action_space, "n", -1))
    if model.n_actions != n_act:
        raise HypersnnError(f"{where}: the model has {model.n_actions} actions, {task.env_id} has "
                            f"{n_act if n_act >= 0 else probe.action_space}")
    teacher = SB3Teacher(model)
    mean, std = validate(teacher.act, task, seed, 2 * budget.teacher_validation)
    shown = str(path) if len(str(path)) <= 200 else "..." + str(path)[-197:]
    return teacher, {"name": "teacher", "description": f"{model.description} from {shown} (SB3 {model.version})",
                     "source": "stable-baselines3", "algorithm": model.algorithm, "net_arch": model.net_arch,
                     "activation": model.activation, "sb3_version": model.version,
                     "sha256": hashlib.sha256(raw).hexdigest(), "env_steps": model.env_steps,
                     "best_step": model.env_steps, "reward_mean": mean, "reward_std": std,
                     "validation_episodes": 2 * budget.teacher_validation, "cached": True,
                     "wall_time_s": round(time.time() - t0, 1)}


def save_teacher(path: str, teacher: Teacher, stage: dict, task: Task, seed: int, timesteps: int,
                 budget: Budget) -> None:
    atomic_torch_save({"format": TEACHER_FORMAT, "key": teacher_key(task, seed, timesteps, budget),
                       "state_dict": teacher.q_net.state_dict(), "stage": stage}, path)


def train_teacher(task: Task, seed: int, timesteps: int, progress: bool, log,
                  budget: Budget) -> tuple[Teacher, dict]:
    """Train the DQN teacher for at most `timesteps` environment steps; returns it and its
    stage record."""
    # Imported here: Stable-Baselines3 adds seconds to startup (see provenance.versions),
    # and a reused teacher (--teacher FILE) does not need it.
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    cfg = dict(task.teacher)
    n_envs = cfg.pop("n_envs", 1)
    net_arch = cfg.pop("net_arch")
    wrapper = (lambda e: ShapedReward(e, task.shaping)) if task.shaping else None
    env = make_vec_env(task.env_id, n_envs=n_envs, seed=TRAIN_SEED_BASE + 1000 * seed, wrapper_class=wrapper)
    # foreach Adam: bit-for-bit the same updates as the default per-tensor loop on CPU
    # (checked), about 15% faster where a gradient step follows every environment step
    dqn = DQN("MlpPolicy", env, policy_kwargs=dict(net_arch=net_arch, optimizer_kwargs=dict(foreach=True)),
              seed=seed, device="cpu", verbose=0, **cfg)
    teacher = Teacher(dqn.q_net.q_net)
    best = {"reward": -np.inf, "state": None, "step": 0}
    every = task.check_every
    t0 = time.time()

    class Callback(BaseCallback):
        def __init__(self):
            super().__init__()
            self.bar = progress_bar(timesteps, "teacher DQN", progress)
            self.next_check = cfg["learning_starts"] + every

        def _on_step(self) -> bool:
            # a last rollout may pass the budget: the bar stops at its total
            self.bar.update(min(self.training_env.num_envs, self.bar.total - self.bar.n))
            if self.num_timesteps < self.next_check:
                return True
            self.next_check += every
            mean, _ = validate(teacher.act, task, seed, budget.teacher_validation)
            self.bar.set_postfix(val_reward=f"{mean:.0f}")
            if mean > best["reward"]:
                best.update(reward=mean, state=copy.deepcopy(dqn.q_net.state_dict()), step=self.num_timesteps)
            if not mean < task.solved_reward:  # solved: more training cannot gain much
                self.bar.set_postfix(val_reward=f"{mean:.0f}", stopped="solved")
                return False
            return True

        def _on_training_end(self) -> None:
            finish_bar(self.bar)

    dqn.learn(total_timesteps=timesteps, callback=Callback())
    if best["state"] is not None:
        dqn.q_net.load_state_dict(best["state"])
    env.close()
    mean, std = validate(teacher.act, task, seed, 2 * budget.teacher_validation)
    log(f"teacher: DQN {net_arch} after {dqn.num_timesteps} steps (best at {best['step']}): "
        f"validation reward {mean:.1f} +- {std:.1f}")
    return teacher, {"name": "teacher", "description": f"SB3 DQN float MLP {net_arch}",
                     "env_steps": int(dqn.num_timesteps), "best_step": int(best["step"]),
                     "reward_mean": mean, "reward_std": std, "wall_time_s": round(time.time() - t0, 1)}


