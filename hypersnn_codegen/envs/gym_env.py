"""Which Gymnasium environments the tool serves, and how a user names one.

A user names an environment as Gymnasium does: a registered id ("CartPole-v1") or
"module:EnvId", which imports `module` first so that it registers EnvId. That import happens
only here, in `resolve_env`, for text the user typed (a command line or a Python API
argument); an id read from a checkpoint goes through rollout.registered_spec, which never
imports. A checkpoint may record the module a user typed (metadata `env_module`) only for
`unregistered_hint` to print: the hint says which --env to pass, it never imports it.

Supported spaces (`check_spaces`): a 1-D Box observation of any float dtype (observations
are cast to float32, the type of the C entry's input: rollout.run_groups) and a Discrete
action space starting at 0 with at least 2 actions.
"""

from __future__ import annotations

import difflib
import importlib

import gymnasium as gym
import numpy as np

from hypersnn_codegen.envs.names import ENV_ID, MAX_NAME, MODULE, is_module_name
from hypersnn_codegen.envs.rollout import registered_spec
from hypersnn_codegen.errors import HypersnnError

SUPPORTED = ("supported: a 1-D float Box observation and a Discrete action space starting at 0 "
             "with at least 2 actions (e.g. CartPole-v1)")

def split_env(text: str) -> tuple[str | None, str]:
    """("module" or None, "EnvId") of "module:EnvId" or "EnvId", checked for shape only."""
    module, sep, env_id = text.rpartition(":")
    shown = text if len(text) <= 60 else text[:60] + "..."
    if len(text) > MAX_NAME or not ENV_ID.match(env_id) or (sep and not MODULE.match(module)):
        raise HypersnnError(f"--env {shown!r}: expected a Gymnasium id (CartPole-v1) or module:EnvId "
                            "(my_envs:MyEnv-v0, which imports my_envs to register MyEnv-v0)")
    return (module if sep else None), env_id


def resolve_env(text: str) -> str:
    """The registered id `text` names. "module:EnvId" imports `module` (the user asked for
    it) and then needs EnvId registered; a plain id must be registered already."""
    module, env_id = split_env(text)
    if module is not None:
        try:
            importlib.import_module(module)
        except ImportError as e:
            raise HypersnnError(f"--env {text}: cannot import module {module!r} ({type(e).__name__}: {e}); "
                                "is it on PYTHONPATH or installed?") from None
        except Exception as e:  # noqa: BLE001 - the user's module failed while importing: one line
            first = str(e).splitlines()[0] if str(e) else ""
            raise HypersnnError(f"--env {text}: importing module {module!r} failed "
                                f"({type(e).__name__}: {first})") from None
    if gym.envs.registry.get(env_id) is None:
        near = difflib.get_close_matches(env_id, list(gym.envs.registry), n=3, cutoff=0.8)
        where = f"module {module!r} registered no environment {env_id!r}" if module else \
            f"unknown task {env_id!r}, not a registered Gymnasium environment"
        also = f" (registered: {', '.join(near)})" if near else \
            ("" if module else "; for your own, pass --env module:EnvId (the module registers EnvId)")
        raise HypersnnError(f"--env {text}: {where}{also}")
    return env_id


def env_module(text: str) -> str | None:
    """The module a checkpoint records for its environment (a hint for later commands): the
    one the user typed, else the module of the registered entry point unless it is one of
    Gymnasium's own environments (always registered)."""
    module, env_id = split_env(text)
    if module is not None:
        return module
    entry = registered_spec(env_id).entry_point
    if isinstance(entry, str) and ":" in entry:
        mod = entry.partition(":")[0]
        if is_module_name(mod) and mod.split(".")[0] not in ("gymnasium", "gym"):
            return mod
    return None


def check_spaces(env_id: str) -> tuple[int, int]:
    """(inputs, actions) of a registered environment whose spaces the tool supports; any
    other space is refused in one line that says what is supported."""
    spec = registered_spec(env_id)
    try:
        env = gym.make(spec.id)
    except gym.error.DependencyNotInstalled as e:
        raise HypersnnError(f"{env_id}: {str(e).splitlines()[0]}") from None
    except Exception as e:  # noqa: BLE001 - the environment's constructor failed: one line
        raise HypersnnError(f"{env_id}: making the environment failed ({type(e).__name__}: "
                            f"{str(e).splitlines()[0] if str(e) else ''})") from None
    try:
        obs, act = env.observation_space, env.action_space
    finally:
        env.close()
    if not (isinstance(obs, gym.spaces.Box) and len(obs.shape) == 1 and obs.shape[0] >= 1
            and np.issubdtype(obs.dtype, np.floating)):
        raise HypersnnError(f"{env_id}: observation space {_short(obs)} is not supported; {SUPPORTED}")
    if not (isinstance(act, gym.spaces.Discrete) and int(act.start) == 0 and int(act.n) >= 2):
        raise HypersnnError(f"{env_id}: action space {_short(act)} is not supported; {SUPPORTED}")
    return int(obs.shape[0]), int(act.n)


def unregistered_hint(task: str, metadata: dict, where: str) -> None:
    """Refuse, in one line naming the --env to pass, a checkpoint whose environment is not
    registered in this process. The module comes from the checkpoint's metadata and is only
    printed (validated as a module name first); nothing is imported."""
    if gym.envs.registry.get(task) is not None:
        return
    module = metadata.get("env_module") if isinstance(metadata, dict) else None
    if is_module_name(module):
        raise HypersnnError(f"{where}: {task!r} is not a registered Gymnasium environment here; pass --env "
                            f"{module}:{task} (the module it was trained with: the checkpoint names it, and never "
                            "imports it)")
    raise HypersnnError(f"{where}: {task!r} is not a registered Gymnasium environment here; for your own "
                        f"environment pass --env MODULE:{task} with the module that registers it (a checkpoint "
                        "never imports one)")


def _short(space) -> str:
    text = str(space)
    return text if len(text) <= 80 else text[:80] + "..."
