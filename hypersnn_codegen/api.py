"""The Python API: the CLI's main commands as functions, with the same checks and errors.

    import hypersnn_codegen as hs
    policy = hs.train(env="CartPole-v1", config="snn8-hdc", out="policy.pt")
    hs.export(policy, "firmware/policy", name="policy")
    result = hs.verify(policy)          # the dict `verify --json` writes
    policy.act(obs)                     # the reference: what the exported C returns

A user error (a bad argument, a hostile file, an environment that is not supported) raises
`HypersnnError` with the one-line message the CLI would print; nothing is half-written.
A model argument is a checkpoint path or a model this module returned (`load`, `train`):
export and verify work from the checkpoint file, the specification the C is tested against.
docs/api.md documents every function.
"""

from __future__ import annotations

import os
from pathlib import Path

from hypersnn_codegen.configs import T_MAX
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.limits import MAX_EPISODES, MAX_SEED, MAX_STEPS

__all__ = ["HypersnnError", "train", "export", "verify", "evaluate", "load"]

PathLike = str | os.PathLike


def _whole(what: str, value, low: int, high: int) -> int:
    """The CLI's integer options' check (commands/options.whole) for a keyword argument."""
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise HypersnnError(f"{what}={value!r}: expected a whole number from {low} to {high}")
    return value


def _episode_options(episodes: int, least: int, seed: int, max_steps: int | None, env: str | None) -> None:
    """The options of a command that runs a model's episodes (verify, evaluate), checked as
    the CLI checks them; `env` ("module:EnvId") is imported here, as `--env` is."""
    from hypersnn_codegen.envs.gym_env import resolve_env

    _whole("episodes", episodes, least, MAX_EPISODES)
    _whole("seed", seed, 0, MAX_SEED)
    if max_steps is not None:
        _whole("max_steps", max_steps, 1, MAX_STEPS)
    if env is not None:
        resolve_env(env)


def _quiet(_message: str) -> None:
    pass


def load(path: PathLike, precision: str = "model"):
    """The checkpoint at `path` as its bit-exact reference model: `act(obs)` (what the C
    returns), `act_batch`, `trace(obs)` (every intermediate). precision "float": the float
    network it was trained as. The model remembers its file (`checkpoint_path`), so it can be
    passed to export and verify."""
    from hypersnn_codegen.model.checkpoint import load as load_checkpoint

    if precision not in ("model", "float"):
        raise HypersnnError(f"precision={precision!r}: expected 'model' or 'float'")
    model = load_checkpoint(path, precision)
    model.checkpoint_path = Path(path)
    return model


def _checkpoint(model, what: str) -> Path:
    if isinstance(model, (str, os.PathLike)):
        return Path(model)
    path = getattr(model, "checkpoint_path", None)
    if path is None:
        raise HypersnnError(f"{what}: expected a checkpoint path or a model returned by hypersnn_codegen.load "
                            f"or train, not {type(model).__name__}")
    return path


def train(env: str, out: PathLike, config: str = "snn8-hdc", teacher: PathLike | None = None,
          hidden=None, input_range=None, seed: int = 0, T: int = 1, timesteps: int | None = None,
          max_steps: int | None = None, solved: float | None = None, quick: bool = False,
          progress: bool = False, log=_quiet, train_noise: str | None = None):
    """`hypersnn-codegen train`: train (or, with `teacher=`, convert) a policy for `env` in
    `config`, write the checkpoint to `out` and return it loaded (see `load`).

    env: a Gymnasium id, or "module:EnvId" (imports `module`, which registers the
    environment: only because this call names it). teacher: a Stable-Baselines3 .zip (read
    without unpickling) or a teacher file of an earlier run (stored there if it does not
    exist yet). hidden: widths of the spiking layers, e.g. (32, 32). input_range: the
    observation's range per input, or "auto". quick: the smoke-test budget. train_noise:
    train under sensor noise, `--train-noise`'s spec (e.g. "gaussian:0.05,poisson:0.03")."""
    from hypersnn_codegen.envs.gym_env import resolve_env
    from hypersnn_codegen.fileio import check_file
    from hypersnn_codegen.training.train import FULL, QUICK, train as run_training

    _whole("seed", seed, 0, MAX_SEED)
    _whole("T", T, 1, T_MAX)
    if timesteps is not None:
        _whole("timesteps", timesteps, 1, MAX_STEPS)
    if max_steps is not None:
        _whole("max_steps", max_steps, 1, MAX_STEPS)
    noise = None
    if train_noise is not None:
        from hypersnn_codegen.training.noise import EXAMPLE, parse

        if not isinstance(train_noise, str):
            raise HypersnnError(f"train_noise: expected a string such as {EXAMPLE!r}, not "
                                f"{type(train_noise).__name__}")
        noise = parse(train_noise, f"train_noise={train_noise[:40]!r}")
    env_id = resolve_env(env)
    check_file(Path(out), "out")  # before the training, not after it
    run_training(env_id, str(out), config=config, seed=seed, timesteps=timesteps, T=T,
                 teacher_path=None if teacher is None else str(teacher), progress=progress, log=log,
                 command=f"hypersnn_codegen.train(env={env!r}, config={config!r})",
                 budget=QUICK if quick else FULL, hidden=hidden, input_range=input_range,
                 max_steps=max_steps, solved=solved, train_noise=noise)
    return load(out)


def export(model, out_dir: PathLike, name: str | None = None, format: str = "header",
           zip: bool = False) -> list[Path]:
    """`hypersnn-codegen export`: write the model as header-only C (out_dir/NAME.h and the
    runtime header it includes), or, with `format`, as an Arduino or PlatformIO library, a
    CMake project or a NIR graph (docs/integration.md); with zip=True out_dir names the ZIP
    file to write instead. Returns the files written. name: the C prefix of every symbol
    (default: the checkpoint's file stem)."""
    from hypersnn_codegen.codegen.formats import export as format_export

    return format_export(_checkpoint(model, "export(model)"), out_dir, name, fmt=format, as_zip=zip)


def verify(model, episodes: int = 100, max_steps: int | None = None, seed: int = 0,
           random_inputs: int = 100_000, env: str | None = None, progress: bool = False,
           log=_quiet) -> dict:
    """`hypersnn-codegen verify`: compile the C and compare it with the reference on closed-
    loop episodes, edge values and random inputs; returns the dict `verify --json` writes
    (`mismatches`, `random_mismatches`, `edge_mismatches` are 0 when bit-exact).
    env: "module:EnvId" for a model of an environment that module registers."""
    from hypersnn_codegen.evaluation.verify import verify as run_verify

    _episode_options(episodes, 0, seed, max_steps, env)
    _whole("random_inputs", random_inputs, 0, MAX_STEPS)
    return run_verify(str(_checkpoint(model, "verify(model)")), episodes=episodes, max_steps=max_steps,
                      seed=seed, random_inputs=random_inputs, progress=progress, log=log)


def evaluate(model, episodes: int = 100, max_steps: int | None = None, seed: int = 0,
             backend: str = "reference", env: str | None = None) -> dict:
    """`hypersnn-codegen evaluate`: the mean reward over `episodes` episodes from distinct
    seeded initial states (seeds from `seed`, never training's), acted on by the reference
    or, with backend="c", by the compiled C; returns the row `evaluate --json` writes."""
    from hypersnn_codegen.evaluation.evaluate import evaluate_model

    _episode_options(episodes, 1, seed, max_steps, env)
    return evaluate_model(str(_checkpoint(model, "evaluate(model)")), episodes=episodes, seed=seed,
                          max_steps=max_steps, backend=backend)
