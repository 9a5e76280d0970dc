"""Stable-Baselines3 model files for tests/test_sb3.py: real ones rewritten member by member,
files laid out as SB3 1.x (2021) wrote them (built here: SB3 1.x is not installed), and
hostile variants. The test side trusts these files; only the code under test must not."""

from __future__ import annotations

import base64
import io
import json
import os
import pickle
import zipfile
from pathlib import Path

import numpy as np
import torch


def members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as z:
        return {n: z.read(n) for n in z.namelist()}


def write_zip(path: Path, parts: dict[str, bytes], compression: int = zipfile.ZIP_STORED) -> Path:
    with zipfile.ZipFile(path, "w", compression=compression) as z:
        for name, blob in parts.items():
            z.writestr(name, blob)
    return path


def edited(src: Path, dst: Path, data=None, state=None, replace: dict | None = None) -> Path:
    """`src` with its `data` JSON passed through data(d) and its policy.pth state dict through
    state(sd) (each edits in place), and members replaced by `replace` (name -> bytes, or
    None to drop the member)."""
    parts = members(src)
    if data is not None:
        d = json.loads(parts["data"])
        data(d)
        parts["data"] = json.dumps(d).encode()
    if state is not None:
        sd = torch.load(io.BytesIO(parts["policy.pth"]), weights_only=True)
        state(sd)
        parts["policy.pth"] = torch_bytes(sd)
    for name, blob in (replace or {}).items():
        if blob is None:
            parts.pop(name, None)
        else:
            parts[name] = blob
    return write_zip(dst, parts)


def torch_bytes(obj) -> bytes:
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def class_pickle(module: str, name: str) -> str:
    """A pickle (protocol 2, the GLOBAL opcode) of a reference to module.name, base64 as SB3
    stores it. Unpickling it would import module; nothing here unpickles it."""
    return base64.b64encode(b"\x80\x02c" + module.encode() + b"\n" + name.encode() + b"\nq\x00.").decode()


class MakeDirectory:
    """A pickle that creates a directory when it is unpickled (code a file could run)."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return os.mkdir, (self.path,)


def trap_b64(marker: Path) -> str:
    return base64.b64encode(pickle.dumps(MakeDirectory(marker))).decode()


def serialized(kind: str, blob_b64: str, **attrs) -> dict:
    """A data field as SB3's data_to_json writes one that is not plain JSON."""
    return {":type:": kind, ":serialized:": blob_b64, **attrs}


def _np_text(values) -> str:
    return str(np.asarray(values, dtype=np.float32))


def sb3_1x_zip(path: Path, algorithm: str, state: dict, obs_low, obs_high, n_actions: int,
               policy_kwargs: dict | None = None, version: str = "1.0") -> Path:
    """A model file laid out as Stable-Baselines3 1.0 (March 2021) with gym 0.18 wrote it:
    the same members, `data` with that version's keys, gym's Box with `shape` (not `_shape`)
    and float32 bounds printed by numpy (FLT_MAX where Gymnasium now says inf), Discrete's
    `n` a JSON integer, the class references written with the GLOBAL opcode, policy.pth a
    torch zip archive. `policy_kwargs`: the JSON entry (plain, or made with `serialized`)."""
    policy = {"DQN": ("stable_baselines3.dqn.policies", "DQNPolicy"),
              "PPO": ("stable_baselines3.common.policies", "ActorCriticPolicy"),
              "A2C": ("stable_baselines3.common.policies", "ActorCriticPolicy")}[algorithm]
    low, high = np.asarray(obs_low, np.float32), np.asarray(obs_high, np.float32)
    data = {
        "policy_class": serialized("<class 'abc.ABCMeta'>", class_pickle(*policy), __module__=policy[0],
                                   __doc__="\n    Policy class ...\n    "),
        "verbose": 0, "policy_kwargs": {} if policy_kwargs is None else policy_kwargs,
        "observation_space": serialized("<class 'gym.spaces.box.Box'>", class_pickle("gym.spaces.box", "Box"),
                                        dtype="float32", shape=[len(low)], low=_np_text(low), high=_np_text(high),
                                        bounded_below=str(np.isfinite(low)), bounded_above=str(np.isfinite(high)),
                                        np_random="RandomState(MT19937)"),
        "action_space": serialized("<class 'gym.spaces.discrete.Discrete'>",
                                   class_pickle("gym.spaces.discrete", "Discrete"), n=n_actions, shape=[],
                                   dtype="int64", np_random="RandomState(MT19937)"),
        "n_envs": 1, "num_timesteps": 50000, "_total_timesteps": 50000, "seed": None, "action_noise": None,
        "start_time": 1616000000.0, "learning_rate": 0.0003, "tensorboard_log": None,
        "lr_schedule": serialized("<class 'function'>", class_pickle("stable_baselines3.common.utils",
                                                                     "constant_fn")),
        "_last_obs": serialized("<class 'numpy.ndarray'>", class_pickle("numpy.core.multiarray", "_reconstruct")),
        "_last_dones": serialized("<class 'numpy.ndarray'>", class_pickle("numpy.core.multiarray", "_reconstruct")),
        "_last_original_obs": None, "_episode_num": 0, "use_sde": False, "sde_sample_freq": -1,
        "_current_progress_remaining": 0.0, "ep_info_buffer": serialized("<class 'collections.deque'>",
                                                                         class_pickle("collections", "deque")),
        "ep_success_buffer": serialized("<class 'collections.deque'>", class_pickle("collections", "deque")),
        "_n_updates": 100,
    }
    if algorithm == "DQN":
        data.update(buffer_size=1000000, learning_starts=50000, batch_size=32, tau=1.0, gamma=0.99,
                    gradient_steps=1, optimize_memory_usage=False, exploration_initial_eps=1.0,
                    exploration_final_eps=0.05, exploration_fraction=0.1, target_update_interval=10000,
                    max_grad_norm=10, exploration_rate=0.05)
    else:
        data.update(n_steps=2048 if algorithm == "PPO" else 5, gamma=0.99, gae_lambda=0.95, ent_coef=0.0,
                    vf_coef=0.5, max_grad_norm=0.5)
        if algorithm == "PPO":
            data.update(batch_size=64, n_epochs=10, clip_range=serialized(
                "<class 'function'>", class_pickle("stable_baselines3.common.utils", "constant_fn")),
                clip_range_vf=None, target_kl=None)
        else:
            data.update(normalize_advantage=False)
    return write_zip(path, {"data": json.dumps(data, indent=4).encode(),
                            "pytorch_variables.pth": torch_bytes({}),
                            "policy.pth": torch_bytes(state),
                            "policy.optimizer.pth": torch_bytes({}),
                            "_stable_baselines3_version": version.encode()})


def dict_pickle(classes: dict[str, tuple[str, str]]) -> str:
    """A pickle (protocol 2) of a dict mapping each key to a class reference (module, name),
    as a pickled policy_kwargs holding activation_fn: base64."""
    out = b"\x80\x02}q\x00("
    for key, (module, name) in classes.items():
        k = key.encode()
        out += b"X" + len(k).to_bytes(4, "little") + k + b"c" + module.encode() + b"\n" + name.encode() + b"\n"
    return base64.b64encode(out + b"u.").decode()
