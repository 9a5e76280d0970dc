"""The int8 stage: post-training quantization of an `mlp-fp32` model to the mlp-int8 model
(model/layers/int8_input.py and int8_dense.py: TFLite's int8 scheme, CMSIS-NN's arithmetic).
Both `hypersnn-codegen quantize` and `train --config mlp-int8` (after the mlp-fp32 stages)
run `quantize_stage`.

1. Calibration data: every observation the FP32 policy acts on in `episodes` closed-loop
   episodes of its task, from seeds in training's range (rollout.TRAIN_SEED_BASE + seed + k),
   so that no evaluation episode (seeds from 0) is seen.
2. The input: per input j, the observed [min, max] cut to the task's useful range
   [-m_j, m_j] (tasks.checkpoint_task: a preset's input_range, else the checkpoint's), widened to contain 0, gives (scale_j, zero point_j)
   by TFLite's ChooseQuantizationParams.
3. Each layer's output range: min/max of the FP32 network's activations on the calibration
   observations (after ReLU for the hidden layers, the Q-values for the last), the same rule.
4. Weights: symmetric int8 per tensor (max |w| / 127), or per output channel; the first
   layer's weights are those times each input's scale (the per-input normalisation folded
   into them; int8_input.py's docstring). Biases: int32 of scale input scale * weight scale.
5. Requantization: QuantizeMultiplier of input scale * weight scale / output scale, the
   input and weight scales multiplied in float32 per tensor, as TFLite's
   GetQuantizedConvolutionMultipler does, and in double per channel.

Deterministic: the episodes are seeded and nothing else draws a random number.
"""

from __future__ import annotations

import hashlib
import math
import time

import numpy as np
import torch

from hypersnn_codegen.configs import CONFIGS
from hypersnn_codegen.envs.problem import is_classifier
from hypersnn_codegen.envs.rollout import TRAIN_SEED_BASE, run_episodes
from hypersnn_codegen.envs.tasks import checkpoint_task
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.fileio import read_regular_file
from hypersnn_codegen.limits import MAX_CHECKPOINT_BYTES
from hypersnn_codegen.model.checkpoint import build_model, read, save, validate
from hypersnn_codegen.model.layers.int8_dense import INT32_MAX, INT32_MIN, WEIGHT_MAX, Int8Dense
from hypersnn_codegen.model.layers.int8_input import INT8_MAX, INT8_MIN, Int8Input, round_half_away
from hypersnn_codegen.model.reference import Model, model_of
from hypersnn_codegen.training.convert import input_scale
from hypersnn_codegen.training.provenance import versions

CONFIG = "mlp-int8"
SOURCE_CONFIG = CONFIGS[CONFIG].quantizes  # the student this quantizes (mlp-fp32)
CALIBRATION_EPISODES = 100  # 20 missed CartPole states of 2000-step runs (cart at -0.73)
MIN_RANGE = 1e-6  # a calibrated range narrower than this (a dead layer) is widened to it


# --------------------------------------------------------------------------- parameters

def quantize_multiplier(real: float) -> tuple[int, int]:
    """TFLite's QuantizeMultiplier (default, double-rounding build): a real multiplier as
    (multiplier, shift) with real ~= multiplier * 2^(shift - 31).
        q, shift = frexp(real)              (|q| in [0.5, 1), real = q * 2^shift)
        multiplier = round(q * 2^31)        (ties away from zero, TfLiteRound)
        multiplier = 2^31 -> 2^30, shift + 1 (q rounded up to 1)
        shift < -31 -> (0, 0)               (|real| < ~2^-32 flushes to zero)
        real = 0 -> (0, 0)
    A positive real gives multiplier in [2^30, 2^31 - 1]. The shift is not clamped to 30 (only
    the single-rounding build does that); Int8Dense.check refuses a shift above 30."""
    real = float(real)
    if not math.isfinite(real):
        raise HypersnnError(f"quantize_multiplier: {real!r} is not a finite number")
    if real == 0.0:
        return 0, 0
    q, shift = math.frexp(real)
    scaled = abs(q) * 2**31  # exact: a power-of-two scaling
    fixed = int(math.floor(scaled + 0.5))  # exact in double: scaled < 2^31, its ulp <= 2^-22
    if fixed == 2**31:
        fixed //= 2
        shift += 1
    if shift < -31:
        return 0, 0
    return (fixed if q > 0 else -fixed), shift


def choose_quantization_params(rmin: float, rmax: float) -> tuple[np.float32, int]:
    """TFLite's ChooseQuantizationParams for int8 activations: the (scale, zero point) that
    map [rmin, rmax] (first widened to contain 0, which must be exact) onto [-128, 127].
        scale = (rmax - rmin) / 255                                    (double)
        zero point from whichever end has the smaller error:
            zmin = -128 - rmin / scale (error 128 + |rmin / scale|),
            zmax =  127 - rmax / scale (error 127 + |rmax / scale|)
        zero point = clamp(round(that), -128, 127), ties away from zero
    The scale is returned as the float32 a .tflite file stores. A range of one point has no
    scale (TFLite returns 0, which no division survives): refused."""
    rmin, rmax = min(float(rmin), 0.0), max(float(rmax), 0.0)
    if not (math.isfinite(rmin) and math.isfinite(rmax)) or rmin == rmax:
        raise HypersnnError(f"choose_quantization_params: range [{rmin}, {rmax}] has no scale")
    scale = (rmax - rmin) / (INT8_MAX - INT8_MIN)
    zmin, zmax = INT8_MIN - rmin / scale, INT8_MAX - rmax / scale
    z = zmin if abs(INT8_MIN) + abs(rmin / scale) < abs(INT8_MAX) + abs(rmax / scale) else zmax
    zero_point = int(min(max(round_half_away(z), INT8_MIN), INT8_MAX))
    return np.float32(scale), zero_point


def symmetric_weight_scale(max_abs: float) -> float:
    """The scale of symmetric int8 weights: max |w| / 127 (TFLite's symmetric quantization);
    an all-zero weight tensor or channel gets scale 1 (its integers are 0 whatever it is)."""
    return float(max_abs) / WEIGHT_MAX if max_abs > 0 else 1.0


def quantize_weights(w: np.ndarray, scale) -> np.ndarray:
    """clamp(round(w / scale), -127, 127), ties away from zero; scale per tensor (scalar) or
    per output channel ([n_out], broadcast over the rows of w [n_out, n_in])."""
    s = np.asarray(scale, dtype=np.float64)
    s = s.reshape(-1, 1) if s.ndim == 1 else s
    return np.clip(round_half_away(np.asarray(w, np.float64) / s), -WEIGHT_MAX, WEIGHT_MAX).astype(np.int64)


def quantize_bias(b: np.ndarray, scale) -> np.ndarray:
    """clamp(round(b / scale), INT32_MIN, INT32_MAX): int32 biases of scale input scale *
    weight scale (per tensor or per channel), zero point 0."""
    q = round_half_away(np.asarray(b, np.float64) / np.asarray(scale, np.float64))
    return np.clip(q, INT32_MIN, INT32_MAX).astype(np.int64)


# --------------------------------------------------------------------------- the stage

def calibration_observations(ck: dict, episodes: int = CALIBRATION_EPISODES, seed: int = 0) -> np.ndarray:
    """The observations the checkpoint's FP32 policy acts on, float32 [n, n_inputs], in
    `episodes` episodes from reset(seed=TRAIN_SEED_BASE + seed + k) at the task's
    evaluation step cap."""
    if episodes < 1:
        raise HypersnnError(f"calibration episodes {episodes}: expected >= 1")
    policy = build_model(ck)
    seen: list[np.ndarray] = []
    run_episodes(policy.act_batch, ck["task"], episodes, TRAIN_SEED_BASE + seed,
                 checkpoint_task(ck).eval_max_steps, on_step=lambda obs, _: seen.append(np.array(obs)))
    return np.concatenate(seen).astype(np.float32)


def _params(lo: float, hi: float) -> tuple[np.float32, int]:
    """(scale, zero point) of [lo, hi] widened to contain 0 and to at least MIN_RANGE."""
    lo, hi = min(lo, 0.0), max(hi, 0.0)
    return choose_quantization_params(lo, max(hi, lo + MIN_RANGE))


def _weight_scales(w: np.ndarray, per_channel: bool) -> np.ndarray:
    """float32 scales, one per output channel (per tensor: one value repeated)."""
    if per_channel:
        return np.array([symmetric_weight_scale(m) for m in np.abs(w).max(axis=1)], dtype=np.float32)
    return np.full(w.shape[0], symmetric_weight_scale(np.abs(w).max()), dtype=np.float32)


def check_source(ck: dict) -> None:
    """What the int8 stage starts from: an mlp-fp32 control policy (it calibrates on the
    policy's own episodes, which a classifier has none of)."""
    if ck["config"] != SOURCE_CONFIG:
        raise HypersnnError(f"int8 quantization starts from an {SOURCE_CONFIG} model; this one is "
                            f"{ck['config']}")
    if is_classifier(ck["task"]):
        raise HypersnnError(f"int8 quantization calibrates on a control task's episodes; {ck['task']} is a "
                            "classifier")


def quantize(ck: dict, obs: np.ndarray, per_channel: bool = False) -> Model:
    """The int8 model (Int8Input, then one Int8Dense per layer) of an mlp-fp32 checkpoint
    `ck` (checkpoint.read's dict), calibrated on `obs` (calibration_observations)."""
    check_source(ck)
    fp32 = build_model(ck)
    obs = np.asarray(obs, dtype=np.float32)
    m = np.asarray(checkpoint_task(ck).input_range, dtype=np.float64)
    lo = np.maximum(obs.min(axis=0).astype(np.float64), -m)
    hi = np.minimum(obs.max(axis=0).astype(np.float64), m)
    inputs = [_params(a, b) for a, b in zip(lo, hi)]
    first = Int8Input(scale=np.array([s for s, _ in inputs], dtype=np.float32),
                      zero_point=np.array([z for _, z in inputs], dtype=np.int64))

    tr = fp32.trace_batch(obs)
    layers = []
    in_scale, in_zp = np.float32(1.0), first.zero_point  # the first layer sees the integer levels
    for i, fl in enumerate(fp32.layers):
        w = fl.weight.astype(np.float64)
        if i == 0:
            w = w * first.scale.astype(np.float64)[None, :]  # the input's scales folded in
        last = i == len(fp32.layers) - 1
        out = tr[f"layer{i}_out"]
        out_scale, out_zp = _params(float(out.min()), float(out.max()))
        ws = _weight_scales(w, per_channel)
        if per_channel:
            real = np.float64(in_scale) * ws.astype(np.float64) / np.float64(out_scale)
        else:  # TFLite multiplies the two float32 scales in float32 first
            real = (in_scale * ws).astype(np.float64) / np.float64(out_scale)
        mult_shift = [quantize_multiplier(r) for r in real]
        layer = Int8Dense(
            weight=quantize_weights(w, ws),
            bias=quantize_bias(fl.bias, (in_scale * ws).astype(np.float64)),
            input_zero_point=np.broadcast_to(np.asarray(in_zp, dtype=np.int64), (w.shape[1],)).copy(),
            multiplier=np.array([ms[0] for ms in mult_shift], dtype=np.int64),
            shift=np.array([ms[1] for ms in mult_shift], dtype=np.int64),
            output_zero_point=int(out_zp), relu=not last)
        layer.check(f"int8 layer {i}")
        layers.append(layer)
        in_scale, in_zp = out_scale, out_zp
    return model_of([first, *layers], {"task": ck["task"], "config": CONFIG})


def quantize_checkpoint(ck: dict, per_channel: bool = False, episodes: int = CALIBRATION_EPISODES,
                        seed: int = 0) -> Model:
    """calibration_observations then quantize."""
    return quantize(ck, calibration_observations(ck, episodes, seed), per_channel)


def params_digest(ck: dict) -> str:
    """sha256 of a checkpoint's float parameters (names, dtypes, shapes and bytes, in order):
    which FP32 network an int8 model was made from, whatever its file's metadata."""
    h = hashlib.sha256()
    fp = ck["float_params"]
    for name, layer in [(f"hidden[{i}]", l) for i, l in enumerate(fp["hidden"])] + [("output", fp["output"])]:
        for key in ("weight", "bias"):
            a = np.ascontiguousarray(torch.as_tensor(layer[key]).detach().cpu().to(torch.float32).numpy())
            h.update(f"{name}.{key} {a.dtype} {a.shape}\n".encode())
            h.update(a.tobytes())
    return h.hexdigest()


def int8_checkpoint(source: dict, model: Model, metadata: dict) -> dict:
    """The mlp-int8 checkpoint of `model`, quantized from the mlp-fp32 checkpoint `source`:
    its task, architecture and float parameters (the FP32 network it came from), the int8
    parameters, and `metadata`; validated."""
    check_source(source)
    first, layers = model.layers[0], model.layers[1:]
    t8 = lambda a: torch.as_tensor(np.asarray(a, dtype=np.int8))  # noqa: E731
    t32 = lambda a: torch.as_tensor(np.asarray(a, dtype=np.int32))  # noqa: E731
    bits = CONFIGS[CONFIG].bits
    ck = dict(source)
    ck.update(config=CONFIG, architecture={**source["architecture"], "output": CONFIGS[CONFIG].output},
              activation=CONFIGS[CONFIG].activation, T=1, input_bits=bits, weight_bits=bits,
              input_scale=torch.as_tensor(input_scale(np.asarray(source["input_range"], dtype=np.float64), bits)),
              int_params=None, hdc=None, metadata=metadata,
              int8_params={"input": {"scale": torch.as_tensor(np.asarray(first.scale, dtype=np.float32)),
                                     "zero_point": t8(first.zero_point)},
                           "layers": [{"weight": t8(l.weight), "bias": t32(l.bias), "multiplier": t32(l.multiplier),
                                       "shift": t8(l.shift), "output_zero_point": int(l.output_zero_point)}
                                      for l in layers]})
    validate(ck, "int8 checkpoint")
    return ck


def quantize_stage(source: dict, per_channel: bool = False, episodes: int = CALIBRATION_EPISODES,
                   seed: int = 0) -> tuple[Model, dict]:
    """The int8 stage on a validated mlp-fp32 checkpoint dict: (the int8 model, its stage
    record for the checkpoint's metadata)."""
    check_source(source)
    model = quantize_checkpoint(source, per_channel, episodes, seed)
    weights = "per-channel" if per_channel else "per-tensor"
    stage = {"name": "int8", "description": f"post-training int8 quantization ({weights} symmetric weights, "
                                            f"{episodes} calibration episodes from seed {seed})",
             "per_channel": per_channel, "calibration_episodes": episodes, "calibration_seed": seed,
             "source_config": source["config"], "source_float_params_sha256": params_digest(source)}
    return model, stage


TEST_EPISODES, TEST_SEED = 100, 0  # the test episodes training evaluates a model on (seeds 0..99)


def int8_metadata(source: dict, model: Model, stage: dict, command: str, started: float,
                  source_sha256: str | None = None) -> dict:
    """What an mlp-int8 checkpoint records, as training records it for the other
    configurations: the reward on the test episodes (TEST_EPISODES from seed TEST_SEED at the
    task's evaluation cap), the stages (the source's, then the int8 stage), the versions and
    the command; and the source model (its file's sha256 when it came from a file, the digest
    of its float parameters always, its recorded reward); and the source's train_noise, if any."""
    task = checkpoint_task(source)
    rewards, _ = run_episodes(model.act_batch, task.env_id, TEST_EPISODES, TEST_SEED, task.eval_max_steps)
    meta = source.get("metadata", {})
    return {
        "seed": stage["calibration_seed"], "wall_time_s": round(time.time() - started, 1),
        "eval_reward_mean": float(rewards.mean()), "eval_reward_std": float(rewards.std()),
        "eval_episodes": TEST_EPISODES, "eval_seed": TEST_SEED, "eval_max_steps": task.eval_max_steps,
        "config": CONFIG, "T": 1,
        "source": {"config": source["config"], "sha256": source_sha256,
                   "float_params_sha256": stage["source_float_params_sha256"],
                   "eval_reward_mean": meta.get("eval_reward_mean"), "budget": meta.get("budget")},
        "quantization": {k: stage[k] for k in ("per_channel", "calibration_episodes", "calibration_seed")},
        "stages": [*meta.get("stages", []), stage], "versions": versions(), "command": command,
        # the sensor noise the mlp-fp32 model was trained under (train --train-noise) is the int8 model's too
        **({"train_noise": meta["train_noise"]} if "train_noise" in meta else {}),
    }


def quantize_file(model_path, out, per_channel: bool = False, episodes: int = CALIBRATION_EPISODES,
                  seed: int = 0, command: str = "", log=print) -> dict:
    """`hypersnn-codegen quantize`: the mlp-int8 checkpoint of the mlp-fp32 checkpoint at
    `model_path`, written to `out` all-or-nothing; returns it."""
    started = time.time()
    data = read_regular_file(model_path, MAX_CHECKPOINT_BYTES, "checkpoint")
    source = read(model_path)
    check_source(source)
    model, stage = quantize_stage(source, per_channel, episodes, seed)
    meta = int8_metadata(source, model, stage, command, started, hashlib.sha256(data).hexdigest())
    ck = int8_checkpoint(source, model, meta)
    save(ck, out)
    log(f"int8: {stage['description']}; test: {meta['eval_reward_mean']:.1f} +- {meta['eval_reward_std']:.1f} "
        f"over {TEST_EPISODES} episodes (seeds from {TEST_SEED}, cap {meta['eval_max_steps']}; the mlp-fp32 "
        f"model recorded {_reward(meta['source']['eval_reward_mean'])}); wrote {out}")
    return ck


def _reward(value) -> str:
    return "no reward" if value is None else f"{value:.1f}"
