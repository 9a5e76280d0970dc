"""Stage 1, the teacher: a Stable-Baselines3 DQN float MLP (task.teacher: 256x256 for
CartPole) trained on the task's shaped training reward; it stops once its greedy policy
reaches the task's solved reward on the validation episodes, and the best validated
network is kept. A teacher can be stored and reused by `train --teacher FILE`."""

from __future__ import annotations

import copy
import time
import zipfile

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from hypersnn_codegen.envs.rollout import TRAIN_SEED_BASE
from hypersnn_codegen.envs.tasks import Task
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.model.checkpoint import atomic_torch_save
from hypersnn_codegen.training.budget import Budget
from hypersnn_codegen.training.episodes import validate
from hypersnn_codegen.training.progress import finish_bar, progress_bar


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


def is_sb3_zip(path: str) -> bool:
    """A Stable-Baselines3 save (model.save): a zip archive with a `data` member (JSON) and
    `policy.pth`. Only the archive's directory is read, nothing is unpickled. (A torch.save
    file is a zip archive too, with its members under one folder: never these names.)"""
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
    except Exception:  # noqa: BLE001 - not a zip, or a damaged one: the torch.load after says so
        return False
    return {"data", "policy.pth"} <= names


def load_teacher(path: str, task: Task, seed: int, timesteps: int, budget: Budget) -> tuple[Teacher, dict]:
    """A teacher saved by an earlier `train --teacher PATH` with the same task, seed and
    budget (so reusing it gives the same checkpoint as retraining it)."""
    if is_sb3_zip(path):
        raise HypersnnError(f"--teacher {path}: a Stable-Baselines3 model, which --teacher does not accept yet; "
                            "it takes a teacher file written by an earlier `hypersnn-codegen train --teacher FILE` "
                            "(a path that does not exist yet: this run trains the teacher and stores it there)")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unreadable file is the same user error
        raise HypersnnError(f"--teacher {path}: not a readable teacher file ({type(e).__name__})") from None
    if not isinstance(obj, dict) or obj.get("format") != TEACHER_FORMAT:
        raise HypersnnError(f"--teacher {path}: not a hypersnn-codegen teacher file")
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


