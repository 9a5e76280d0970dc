"""Control training: DQN teacher -> tiny clamp-and-quantize student -> 8-bit SNN -> HDC output.

Stages (docs/training.md gives the measurements behind the choice):
1. teacher  Stable-Baselines3 DQN trains a float MLP (task.teacher: 256x256 for CartPole)
            on the shaped training reward; it stops once its greedy policy reaches the step
            cap on every validation episode (the tiny Table 5 network trained directly by
            DQN learns only on some seeds). teacher.py.
2. student  The paper's network (task.hidden) with the clamp-and-quantize activation is
            distilled from the teacher's greedy actions by DAgger: it acts in the
            environment, the teacher labels the states it visits, and it is trained on
            all labelled states (cross-entropy weighted by the teacher's Q-value gap, so
            the states where the action matters count most).
3. snn      Quantization-aware fine-tuning with exactly the integer model's quantizers
            (8-bit input, per-neuron integer thresholds, 8-bit weights), then conversion to
            the integer SNN with an integer readout. snn.py.
4. hdc      Class hypervectors by Algorithm 3 from the SNN's query vectors on visited
            states, grouped by the teacher's action; fine-tuning through the HDC decision;
            position pruning. hdc.py.
With `train_noise` (noise-aware training, noise.py) stages 2-4 see the states, and the
student acts, through noisy sensors; the teacher labels what the sensors show.
Stages 2-4 are pipeline.py's, shared with classifier training; this module is the control
entry: the teacher, the DAgger source of labelled states, the test episodes and the
checkpoint's metadata. Every stage is evaluated on validation seeds; the best round of each
stage is kept. The final model is evaluated on the test seeds 0..99 (what `verify` uses by
default).
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from hypersnn_codegen.configs import check_T, get_config, trained_config
from hypersnn_codegen.envs.gym_env import check_spaces, env_module, resolve_env
from hypersnn_codegen.envs.rollout import run_episodes
from hypersnn_codegen.envs.tasks import (Task, auto_input_range, is_preset, saturation, settings_metadata,
                                         settings_sources, task_for, with_input_range)
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.model.checkpoint import build_model, save
from hypersnn_codegen.training.budget import FULL, QUICK, Budget, budget_name, control_work
from hypersnn_codegen.training.convert import input_scale
from hypersnn_codegen.training.episodes import NoisySignal, collect, validate
from hypersnn_codegen.training.hdc import PRUNE_TOLERANCE
from hypersnn_codegen.training.noise import TrainNoise, check_task, generator, parse
from hypersnn_codegen.training.pipeline import RewardScore, Source, run_stages, single_thread
from hypersnn_codegen.training.progress import log as default_log
from hypersnn_codegen.training.provenance import versions
from hypersnn_codegen.training.quantize_int8 import int8_checkpoint, quantize_stage
from hypersnn_codegen.training.snn import check_trainable, checkpoint_dict
from hypersnn_codegen.training.student import PolicyNet
from hypersnn_codegen.training.teacher import Teacher, load_teacher, save_teacher, train_teacher

__all__ = ["train", "Budget", "FULL", "QUICK", "DaggerData"]


class DaggerData:
    """Teacher-labelled states (DAgger aggregate)."""

    def __init__(self):
        self.obs: list[np.ndarray] = []

    def add(self, obs: np.ndarray):
        self.obs.append(np.asarray(obs, dtype=np.float32))

    def tensors(self, teacher: Teacher, shown=None):
        """(states, the teacher's actions, weights): a state's weight is the teacher's
        margin there (Teacher.margins: its Q-value gap between the best two actions), over
        the mean margin, at most 10. shown(states) -> what the sensors show instead
        (noise-aware training): then those are the inputs, and the teacher labels them."""
        obs = np.concatenate(self.obs)
        if shown is not None:
            obs = shown(obs)
        target = teacher.act(obs)
        gap = teacher.margins(obs)
        weight = gap / max(float(gap.mean()), 1e-8)
        return (torch.as_tensor(obs), torch.as_tensor(target, dtype=torch.long),
                torch.as_tensor(np.clip(weight, 0.0, 10.0), dtype=torch.float32))


def dagger_source(teacher: Teacher, data: DaggerData, task: Task, seed: int, rng: np.random.Generator,
                  budget: Budget, n_actions: int, noise: TrainNoise | None = None,
                  signal: NoisySignal | None = None) -> Source:
    """The pipeline's labelled states for control: the DAgger aggregate, labelled by the
    teacher, grown after each round by the student's own episodes.

    noise (noise-aware training): the stored states get fresh noise at every call of the
    fit data and of the labelled states, and the teacher labels and weighs the noisy
    observations (labelling the clean state instead made the students fail: docs/training.md),
    the student acts on noisy observations while the clean states it visits are stored, and
    validation runs on clean and on noisy observations (episodes.validate, each run shown to
    `signal`); task.noise_scale scales the noise."""
    if noise is None:
        def labelled():
            return tuple(t.numpy() for t in data.tensors(teacher))

        return Source(fit_data=lambda: data.tensors(teacher), labelled=labelled,
                      validate=lambda policy: validate(policy, task, seed, budget.validation),
                      solved=task.solved_reward, n_classes=n_actions, score=RewardScore(), how="distilled",
                      grow=lambda policy: data.add(collect(policy, task, rng, budget.collect, epsilon=0.05)))

    fit_rng, collect_rng = generator(seed, "fit"), generator(seed, "collect")

    def fit_data():
        return data.tensors(teacher, lambda obs: noise.apply(obs, fit_rng, task.noise_scale))

    def labelled():
        return tuple(t.numpy() for t in fit_data())

    def grow(policy):
        data.add(collect(noise.wrap(policy, collect_rng, task.noise_scale), task, rng, budget.collect, epsilon=0.05))

    return Source(fit_data=fit_data, labelled=labelled,
                  validate=lambda policy: validate(policy, task, seed, budget.validation, noise, signal),
                  solved=task.solved_reward, n_classes=n_actions, score=RewardScore(),
                  how=f"distilled under sensor noise {noise.text}", grow=grow)


def train(env_id: str, out: str, config: str = "snn8-hdc", seed: int = 0, timesteps: int | None = None,
          T: int = 1, teacher_path: str | None = None, progress: bool = True, log=default_log,
          command: str = "", budget: Budget = FULL, hidden: Sequence[int] | None = None,
          input_range: Sequence[float] | str | None = None, max_steps: int | None = None,
          solved: float | None = None, train_noise: TrainNoise | str | None = None) -> dict:
    """Run the stages of `config` and write the checkpoint to `out`; returns the checkpoint.

    config: a configuration of configs.py: the float one (teacher -> float ReLU student),
    spiking ones (-> CQ student -> quantization-aware SNN with integer readout), with the
    HDC output (-> HDC labels in place of the readout).
    teacher_path: reuse the teacher saved there by an earlier run with the same task, seed
    and budget, or save this run's teacher there (configs of one task can share it).
    env_id: a registered Gymnasium id or "module:EnvId" (imports module: the caller asked
    for it); hidden, input_range (None: the preset's, else "auto"; "auto"; or m per input),
    max_steps (the evaluation cap), solved (the early-stop reward): envs/tasks.py task_for.
    A run whose settings are not a preset's records them in the metadata (task_settings,
    env_module) for the commands after training.
    train_noise: noise-aware training (noise.py; a spec such as "gaussian:0.05" or its
    TrainNoise), recorded as metadata.train_noise; None trains on clean observations.
    """
    if isinstance(train_noise, str):
        train_noise = parse(train_noise)
    typed, env_id = env_id, resolve_env(env_id)
    module = env_module(typed)  # only recorded, as a hint for later commands
    task = task_for(env_id, hidden=hidden, input_range=input_range, max_steps=max_steps, solved=solved)
    preset = is_preset(task)
    sources = settings_sources(task, max_steps, solved)
    if not preset:
        log(f"task {env_id}: spiking layers {list(task.hidden)}; {sources['text']}")
    settled = task  # the settings the checkpoint records, before a budget's step cap
    if budget.max_steps is not None:
        task = dataclasses.replace(task, eval_max_steps=min(task.eval_max_steps, budget.max_steps))
    cfg = get_config(config)
    check_T(cfg, T)
    trained = trained_config(cfg)  # mlp-int8: the mlp-fp32 stages, then the int8 stage
    check_trainable(trained)
    timesteps = task.timesteps if timesteps is None else timesteps
    if timesteps < 1:
        raise HypersnnError(f"--timesteps {timesteps}: expected a positive number")
    if budget.teacher_timesteps is not None:
        timesteps = min(timesteps, budget.teacher_timesteps)
    if budget == QUICK:
        log(f"quick: a smoke test (teacher {timesteps} steps, {budget.student_rounds} student round(s), "
            f"{budget.validation} validation episodes, episodes capped at {task.eval_max_steps} steps): "
            "the model only shows that the pipeline runs; it is not a policy to deploy")
    if train_noise is not None:
        check_task(train_noise, env_id, task.noise_levels)
        log(f"train noise: {train_noise.text} (x the task's noise scale; the student, snn and hdc stages fit on "
            "noisy inputs, the student acts on noisy observations and is validated on clean and noisy ones, "
            "the teacher labels the noisy inputs)")
    t0 = time.time()
    with single_thread():
        torch.manual_seed(seed)
        rng = np.random.default_rng(seed)
        gen = torch.Generator().manual_seed(seed)
        if teacher_path and Path(teacher_path).exists():
            teacher, teacher_stage = load_teacher(teacher_path, task, seed, timesteps, budget)
            log(f"teacher: reused {teacher_path} (validation reward {teacher_stage['reward_mean']:.1f})")
        else:
            teacher, teacher_stage = train_teacher(task, seed, timesteps, progress, log, budget)
            if teacher_path:
                save_teacher(teacher_path, teacher, teacher_stage, task, seed, timesteps, budget)
        # the same generator state whether the teacher was trained or reused
        torch.manual_seed(seed)

        n_in, n_act = check_spaces(task.env_id)
        net = PolicyNet(n_in, task.hidden, n_act, T, activation=trained.activation)
        data = DaggerData()
        data.add(collect(teacher.act, task, rng, budget.first_collect, epsilon=0.1))
        if not preset:  # the input ranges: estimated from these teacher states, or checked on them
            task, settled, rule = _input_ranges(task, settled, np.concatenate(data.obs), log)
            task_meta = {"task_settings": settings_metadata(settled, rule, sources["record"]),
                         **({"env_module": module} if module else {})}
        scale = input_scale(np.asarray(task.input_range), trained.bits)
        spread = np.concatenate(data.obs).std(axis=0)
        net.input_gain.copy_(torch.as_tensor(1.0 / np.maximum(spread, 1e-6), dtype=torch.float32))
        signal = NoisySignal()
        source = dagger_source(teacher, data, task, seed, rng, budget, n_act, train_noise, signal)
        work = control_work(budget)
        if math.isinf(task.solved_reward):
            # no solved reward to measure the HDC pruning tolerance by: 1 % of the teacher's
            work = dataclasses.replace(work, prune_tolerance=PRUNE_TOLERANCE * max(
                abs(teacher_stage["reward_mean"]), 1.0))
        hdc, stages = run_stages(net, task, scale, T, trained, source, work, gen, progress, log)
        warning = signal.warning(train_noise.text) if train_noise is not None else None
        if warning:
            log(warning)

        final = build_model(checkpoint_dict(net, task, scale, T, trained, hdc))
        if cfg.quantizes:  # the int8 stage, as `hypersnn-codegen quantize` runs it
            source_ck = checkpoint_dict(net, task, scale, T, trained, hdc, None if preset else dict(task_meta))
            final, int8_stage = quantize_stage(source_ck, seed=seed)
            stages.append(int8_stage)
            log(f"int8: {int8_stage['description']}")
        rewards, _ = run_episodes(final.act_batch, task.env_id, budget.test_episodes, 0, task.eval_max_steps)
        wall = time.time() - t0
        metadata = {
            "seed": seed, "timesteps": timesteps, "teacher_env_steps": teacher_stage["env_steps"],
            "teacher_reused": bool(teacher_stage.get("cached", False)),
            "wall_time_s": round(wall, 1),
            "eval_reward_mean": float(rewards.mean()), "eval_reward_std": float(rewards.std()),
            "eval_episodes": budget.test_episodes, "eval_seed": 0, "eval_max_steps": task.eval_max_steps,
            "config": config, "T": T, "budget": budget_name(budget),
            "stages": [teacher_stage, *stages], "versions": versions(), "command": command,
        }
        if not preset:
            metadata.update(task_meta)
        if train_noise is not None:
            metadata["train_noise"] = train_noise.metadata()
        ck = checkpoint_dict(net, task, scale, T, trained, hdc, metadata)
        if cfg.quantizes:
            ck = int8_checkpoint(ck, final, metadata)
        save(ck, out)
        log(f"test: {rewards.mean():.1f} +- {rewards.std():.1f} over {budget.test_episodes} episodes (seeds from 0, "
            f"cap {task.eval_max_steps}); wall time {wall:.1f} s; wrote {out}")
        return ck


def _input_ranges(task: Task, settled: Task, obs: np.ndarray, log) -> tuple[Task, Task, dict]:
    """The input ranges of a task that is not a preset: estimated from the teacher's states
    `obs` (tasks.auto_input_range) where its input_range is None (auto), else the given ones;
    either way the fraction of these observed values they saturate is logged and recorded.
    Returns (the training task, the settings to record, the rule's record)."""
    if task.input_range is None:
        m, rule = auto_input_range(obs)
        how = (f"auto ({rule['margin']} x the {rule['percentile']}th percentile of |obs| per input over "
               f"{rule['states']} teacher states)")
    else:
        m, rule = np.asarray(task.input_range), {"rule": "given"}
        how = f"given (checked on {len(obs)} teacher states)"
    rule["saturated_fraction"] = saturation(obs, m)
    log(f"input range: {how}: [{', '.join(f'{v:.4g}' for v in m)}]; "
        f"{100 * rule['saturated_fraction']:.2f} % of the observed values saturate")
    return with_input_range(task, m), with_input_range(settled, m), rule
