"""`hypersnn-codegen train`: train a control policy in one of the configurations."""

from __future__ import annotations

from pathlib import Path

import argparse
import math

from hypersnn_codegen.commands.options import (add_max_steps, add_quiet, add_seed, command_line, config_names,
                                               env_help, steps_type, whole)
from hypersnn_codegen.configs import BASELINE, T_MAX
from hypersnn_codegen.fileio import check_file
from hypersnn_codegen.limits import MAX_HIDDEN_LAYERS, MAX_WIDTH

NAME = "train"


def add_parser(sub) -> None:
    t = sub.add_parser(NAME, help="train a policy (DQN teacher, distillation, SNN, HDC)",
                       description="Train the paper's network for a task, or a network of your size for any "
                                   "Gymnasium environment with a 1-D Box observation and Discrete actions, in "
                                   "one of the configurations, and write a checkpoint.")
    t.add_argument("--env", required=True, metavar="ID",
                   help="Gymnasium environment: a preset task (CartPole-v1, Acrobot-v1, MountainCar-v0, "
                        "LunarLander-v3: the paper's settings), any other registered id with a 1-D float Box "
                        "observation and Discrete actions, or " + env_help())
    t.add_argument("--hidden", type=widths_type, default=None, metavar="W1,W2,...",
                   help="widths of the spiking layers (default: the preset's, else 32,32)")
    t.add_argument("--input-range", type=input_range_type, default=None, metavar="M1,M2,...|auto",
                   help="per input, the range m its value is clamped to ([-m, m]), or auto: estimated from the "
                        "teacher's episodes (default: the preset's, else auto; docs/training.md)")
    add_max_steps(t, "evaluation step cap (default: the preset's, else the environment's max_episode_steps, "
                     "else 1000)")
    t.add_argument("--solved", type=reward_type, default=None, metavar="REWARD",
                   help="validation reward at which a stage stops early (default: the preset's, else the "
                        "environment's reward_threshold, else none)")
    t.add_argument("--config", default="snn8-hdc",
                   help=config_names({BASELINE: "FP32 MLP baseline"})
                   + " (x-bit input + x-bit SNN, with or without the HDC output; default snn8-hdc)")
    t.add_argument("--teacher", default=None, metavar="FILE",
                   help="the teacher: a Stable-Baselines3 model (.zip: DQN, QR-DQN, PPO or A2C MlpPolicy, read "
                        "without unpickling; 'convert my policy'), the DQN teacher stored in FILE by an earlier "
                        "run with the same task, seed and --timesteps, or a new FILE to store this run's teacher")
    t.add_argument("--out", required=True, help="checkpoint file to write (.pt)")
    add_seed(t, "seed for everything (default 0)")
    t.add_argument("--timesteps", type=steps_type, default=None,
                   help="DQN teacher budget in environment steps (default: the task's; "
                        "training stops early once the teacher is solved)")
    t.add_argument("--T", type=whole(1, T_MAX), default=1, help="SNN time steps (default 1)")
    t.add_argument("--quick", action="store_true",
                   help="smoke-test budget to check the pipeline in about a minute on any task (the teacher "
                        "capped at a few thousand DQN steps, --timesteps included; a few short rounds; episodes of "
                        "at most 200 steps); its model is not for real use (metadata budget: quick)")
    t.add_argument("--train-noise", type=train_noise_type, default=None, metavar="KIND:LEVEL,...",
                   help="train the student, SNN and HDC stages on observations with the robustness sweep's "
                        "sensor noise (e.g. gaussian:0.05,poisson:0.03: kinds gaussian, uniform, poisson, jitter, "
                        "each at most once, level in the task's noise units, at most its sweep's largest) and the "
                        "teacher labelling those noisy observations (docs/training.md)")
    add_quiet(t, "no progress bars")
    t.set_defaults(func=run)


def run(a) -> int:
    # late: training imports torch, gymnasium and Stable-Baselines3 (seconds), which the
    # other commands and --help do not need
    from hypersnn_codegen.training.train import FULL, QUICK, train

    out = Path(a.out)
    check_file(out, "--out")  # before hours of training, not after them
    train(a.env, str(out), config=a.config, seed=a.seed, timesteps=a.timesteps, T=a.T,
          teacher_path=a.teacher, progress=not a.quiet, command=command_line(a),
          budget=QUICK if a.quick else FULL, hidden=a.hidden, input_range=a.input_range,
          max_steps=a.max_steps, solved=a.solved, train_noise=a.train_noise)
    return 0


def widths_type(text: str) -> tuple[int, ...]:
    """--hidden 32,32: one to MAX_HIDDEN_LAYERS widths in 1..MAX_WIDTH (the network bound is
    checked with the environment's inputs and actions by tasks.task_for)."""
    parts = text.split(",")
    if len(parts) > MAX_HIDDEN_LAYERS:
        raise argparse.ArgumentTypeError(f"more than {MAX_HIDDEN_LAYERS} layers")
    width = whole(1, MAX_WIDTH)
    return tuple(width(p.strip()) for p in parts)


def input_range_type(text: str):
    """--input-range: "auto" or comma-separated positive numbers (their count and bounds are
    checked against the environment by tasks.task_for)."""
    if text.strip() == "auto":
        return "auto"
    parts = text.split(",")
    if len(parts) > MAX_WIDTH:
        raise argparse.ArgumentTypeError(f"more than {MAX_WIDTH} values")
    try:
        return tuple(float(p) for p in parts)
    except ValueError:
        shown = text if len(text) <= 40 else text[:40] + "..."
        raise argparse.ArgumentTypeError(f"expected auto or numbers such as 2.4,3,0.21,3, got {shown!r}") from None


def train_noise_type(text: str):
    """--train-noise gaussian:0.05,poisson:0.03 (training/noise.py parse; imported here, only
    when the option is given: it imports Gymnasium)."""
    from hypersnn_codegen.errors import HypersnnError
    from hypersnn_codegen.training.noise import parse

    try:
        return parse(text, repr(text if len(text) <= 40 else text[:40] + "..."))
    except HypersnnError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def reward_type(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not math.isfinite(v):
        shown = text if len(text) <= 40 else text[:40] + "..."
        raise argparse.ArgumentTypeError(f"expected a finite reward, got {shown!r}")
    return v
