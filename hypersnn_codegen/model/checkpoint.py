"""The checkpoint format: a plain dict of tensors and built-in types.

It loads with `torch.load(path, weights_only=True)`, so no pickled code from a user's file
is ever executed. Layout (format_version 1):

    format          "hypersnn-codegen"
    format_version  1
    task            Gymnasium id, e.g. "CartPole-v1"
    config          a name of configs.py: "snn8-hdc" | "snn8" | "snn32-hdc" | "snn32" | "mlp-fp32"
                    | "mlp-int8"
    architecture    {"n_inputs": int, "hidden": [int, ...], "n_actions": int,
                     "output": the configuration's output: "hdc" | "readout" | "linear" | "int8"}
    activation      the configuration's activation: "cq" (clamp-and-quantize, spiking configs)
                    | "relu" (mlp-fp32, mlp-int8)
    T               SNN time steps (1..64)
    input_bits, weight_bits   2..32
    input_range     float32 [n_inputs]: m of Algorithm 1, per input
    input_scale     float32 [n_inputs]: (2^(input_bits-1) - 1) / m, the exact C constants
    float_params    {"hidden": [{"weight", "bias"}, ...], "output": {"weight", "bias"}} float32
    int_params      {"hidden": [{"weight", "bias", "threshold"}, ...],
                     "readout": {"weight", "bias"} | None} int64, or None for mlp-fp32 and mlp-int8
    int8_params     (mlp-int8 only) {"input": {"scale": float32 [n_inputs], "zero_point": int8
                    [n_inputs]}, "layers": [{"weight": int8 [n_out, n_in], "bias": int32 [n_out],
                    "multiplier": int32 [n_out], "shift": int8 [n_out], "output_zero_point": int},
                    ...]}: one layer per architecture.hidden entry and the output layer (layers/
                    int8_input.py and int8_dense.py check them); float_params keep the mlp-fp32
                    network it was quantized from
    hdc             {"labels": uint8 [n_actions, width*T], "mask": uint8 [width*T]} or None
    metadata        dict: seed, timesteps, wall_time_s, evaluation reward, stages,
                    package versions, command; for a task that is not one of the four
                    presets (or a preset with changed settings) also task_settings
                    (envs/tasks.py settings_metadata: evaluation cap, early-stop reward,
                    noise scale and levels, the input-range rule) and env_module (the module
                    the user named in --env module:EnvId, only printed in a hint); for a
                    model trained under sensor noise (train --train-noise) train_noise:
                    [{"kind": a kind of envs/noise.py, "level": 0 < level <= 10}, ...], each
                    kind once (absent for clean training)

`read` bounds the work a file can cause before anything of it is used (see its docstring
and limits.py); `task` is an id, never "module:EnvId" (nothing read from a file imports
anything); the metadata fields that commands echo have their types checked.

`validate` checks all of it and reports the first problem as one line naming the field
("PATH: checkpoint field 'T' is 65, expected 1..64"). Beyond types and shapes: config fixes
architecture.output and activation (configs.py's table); float
tensors hold no NaN, infinity or value beyond float32; input_range > 0 and input_scale is
(2^(input_bits-1) - 1) / input_range to float32 rounding; integer weights and biases (hidden
and readout) lie in -(2^(weight_bits-1) - 1)..2^(weight_bits-1) - 1 and fit int64 exactly;
thresholds >= 1; every layer's worst-case accumulator (layers.py's bound, with these T,
input bits and thresholds) fits 64 bits; HDC labels and mask hold only 0 and 1, the mask
keeps a position, and width*T <= 65535; int8 parameters lie in their TFLite ranges (weights
-127..127, multipliers 0 or 2^30..2^31-1, shifts -31..30, zero points -128..127, int32
biases) and no int8 input takes an accumulator outside int32. Other integer and float dtypes than the ones above
are accepted when their values convert exactly.
"""

from __future__ import annotations

import io
import math
import os
import pickle
import re
import reprlib
import warnings
import zipfile

import numpy as np
import torch

from hypersnn_codegen.configs import CONFIGS, OUTPUTS
from hypersnn_codegen.envs.names import is_module_name
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.fileio import read_regular_file
from hypersnn_codegen.limits import (MAX_CHECKPOINT_BYTES, MAX_CONTAINER_ITEMS, MAX_LEVELS, MAX_NESTING, MAX_PARAMETERS,
                                     MAX_STEPS, MAX_STRING, MAX_TENSOR_ELEMENTS, check_network)
from hypersnn_codegen.model.layers import (INT64_MAX, KINDS, FloatLinear, InputQuantizer, Int8Dense, Int8Input,
                                           SpikingLinear)
from hypersnn_codegen.model.reference import FloatModel, IntegerModel, Model, model_of

FORMAT = "hypersnn-codegen"
FORMAT_VERSION = 1


def _short(value, limit: int = 60) -> str:
    """A value for an error message: one line, never long (a tensor or a long string from a
    hostile file must not flood the terminal or break the one-line rule)."""
    if isinstance(value, torch.Tensor):
        return f"a {value.dtype} tensor of shape {tuple(value.shape)}"
    r = reprlib.Repr()
    r.maxstring = r.maxother = limit
    r.maxlist = r.maxtuple = r.maxdict = 6
    text = " ".join(r.repr(value).split())
    return text if len(text) <= limit + 10 else text[:limit] + "..."


def _index(idx) -> str:
    return "[" + ", ".join(str(int(i)) for i in idx) + "]"


class _Fields:
    """Small helpers that name the offending field in every error."""

    def __init__(self, where: str):
        self.where = where

    index = staticmethod(_index)  # an array index as errors write it

    def fail(self, field: str, problem: str):
        raise HypersnnError(f"{self.where}: checkpoint field '{field}' {problem}")

    def get(self, d: dict, key: str, field: str, kind):
        if not isinstance(d, dict):
            self.fail(field.rsplit(".", 1)[0] or field, f"is {_short(d)}, expected a dict")
        if key not in d:
            self.fail(field, "is missing")
        value = d[key]
        if (kind is not None and not isinstance(value, kind)) or (kind is int and isinstance(value, bool)):
            self.fail(field, f"has type {type(value).__name__}, expected {getattr(kind, '__name__', kind)}")
        return value

    def tensor(self, d: dict, key: str, field: str, kind: str, shape: tuple | None = None) -> np.ndarray:
        """The field as a numpy array (float32 or int64), refusing what would not convert
        exactly: NaN or infinity, floats beyond float32, integers beyond int64."""
        t = self.get(d, key, field, torch.Tensor)
        if t.layout != torch.strided or t.is_quantized or t.is_nested or t.device.type == "meta":
            self.fail(field, "is not a plain dense tensor (sparse, quantized, nested or meta)")
        if kind == "float" and not t.is_floating_point():
            self.fail(field, f"has dtype {t.dtype}, expected a float tensor")
        if kind == "int" and (t.is_floating_point() or t.is_complex() or t.dtype == torch.bool):
            self.fail(field, f"has dtype {t.dtype}, expected an integer tensor")
        if shape is not None and tuple(t.shape) != tuple(shape):
            self.fail(field, f"has shape {tuple(t.shape)}, expected {tuple(shape)}")
        try:
            t = t.detach().cpu()
            # float64 holds every float dtype exactly (bfloat16 and float16 have no numpy twin)
            a = t.to(torch.float64).numpy() if kind == "float" else t.numpy()
        except Exception as e:  # noqa: BLE001 - an exotic tensor kind; one message for all
            self.fail(field, f"cannot be read as a {kind} array ({type(e).__name__})")
        if kind == "float":
            for bad, what in ((np.isnan(a), "NaN"), (np.isinf(a), "infinity"),
                              (np.abs(a) > np.finfo(np.float32).max, "a value beyond the float32 range")):
                if bad.any():
                    self.fail(field, f"contains {what} at {_index(np.argwhere(bad)[0])}")
            return a.astype(np.float32)
        if a.dtype.kind == "u" and a.size and int(a.max()) > INT64_MAX:
            idx = np.argwhere(a > INT64_MAX)[0]
            self.fail(field, f"has {int(a[tuple(idx)])} at {_index(idx)}, beyond the 64-bit signed range")
        return a.astype(np.int64)

    def within(self, a: np.ndarray, field: str, lo: int, hi: int, expected: str) -> None:
        """Every value in lo..hi, else name the first one outside and where it is."""
        bad = (a < lo) | (a > hi)
        if bad.any():
            idx = np.argwhere(bad)[0]
            self.fail(field, f"has {int(a[tuple(idx)])} at {_index(idx)}, {expected}")


def read(path: str | os.PathLike) -> dict:
    """Read and validate a checkpoint; every problem is a one-line HypersnnError.

    The file is hostile until proven otherwise, so the checks come in the order that keeps
    the work bounded: a regular file of at most MAX_CHECKPOINT_BYTES, read once; a zip
    archive of uncompressed records (as torch.save writes them: a compressed record could
    inflate to gigabytes inside torch's reader); `torch.load(weights_only=True)`, which
    builds tensors and plain data only and never runs code; then a walk of what was loaded
    that bounds nesting, entries, strings and tensor elements (counting a tensor or list
    shared through the pickle memo once per reference, as every later step would see it)
    before any of it is converted or computed with; then the format's own rules."""
    data = read_regular_file(path, MAX_CHECKPOINT_BYTES, "checkpoint")
    _check_archive(data, path)
    try:
        with warnings.catch_warnings():  # torch warns about odd pickle protocols in garbage
            warnings.simplefilter("ignore")
            obj = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        text = str(e)
        if "global" in text.lower():  # the unpickler met a class or function it would have to import
            raise HypersnnError(f"{path}: refused: the file holds Python objects other than tensors "
                                "and plain data (it was not written by hypersnn-codegen, and loading "
                                "it would run code)") from None
        # anything else is a broken pickle: say what torch's restricted unpickler reported
        detail = next((l.strip() for l in text.splitlines()
                       if l.strip() and "WeightsUnpickler" not in l and "Weights only" not in l
                       and "documentation" not in l and "arbitrary code" not in l), "")
        raise HypersnnError(f"{path}: not a readable checkpoint (malformed pickle data"
                            f"{': ' + detail[:80] if detail else ''})") from None
    except MemoryError:
        raise HypersnnError(f"{path}: not a readable checkpoint (out of memory while loading it)") from None
    except Exception as e:  # noqa: BLE001 - a broken archive makes the reader fail in any way
        # (EOFError, RuntimeError, IndexError, KeyError, ...); all mean the same to the user
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        raise HypersnnError(f"{path}: not a readable checkpoint ({type(e).__name__}"
                            f"{': ' + first[:120] if first else ''})") from None
    del data
    _check_structure(obj, str(path))
    with warnings.catch_warnings(), np.errstate(all="ignore"):  # the one line is the whole answer
        warnings.simplefilter("ignore")
        validate(obj, str(path))
    return obj


MAX_ARCHIVE_RECORDS = 4 * MAX_CONTAINER_ITEMS  # a checkpoint has one record per tensor, and a few more


def _check_archive(data: bytes, path) -> None:
    """A zip archive whose records are stored, not compressed, as torch.save writes them.
    Only the archive's directory is read here."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            records = z.infolist()
    except (zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, EOFError, OSError) as e:
        raise HypersnnError(f"{path}: not a readable checkpoint (not a zip archive as torch.save "
                            f"writes: {type(e).__name__})") from None
    if len(records) > MAX_ARCHIVE_RECORDS:
        raise HypersnnError(f"{path}: not a readable checkpoint ({len(records)} records in the archive; "
                            f"at most {MAX_ARCHIVE_RECORDS})")
    for r in records:
        if r.compress_type != zipfile.ZIP_STORED:
            raise HypersnnError(f"{path}: refused: archive record {_short(r.filename)} is compressed; "
                                "torch.save stores records uncompressed (a compressed record may "
                                "inflate far beyond the file)")
        if r.file_size > len(data):
            raise HypersnnError(f"{path}: not a readable checkpoint (record {_short(r.filename)} declares "
                                f"{r.file_size} bytes, more than the file has)")


MAX_NODES = 100_000  # containers, tensors and scalars visited, shared ones once per reference
MAX_TOTAL_ELEMENTS = 3 * MAX_PARAMETERS  # float and integer parameters, and the HDC labels
_SCALARS = (bool, int, float, type(None), torch.dtype, torch.device)


def _check_structure(obj, where: str) -> None:
    """Bound what torch.load built before anything iterates over it or converts it: depth,
    entries per container, string length, elements per tensor and in all, and the number of
    objects reached (a small pickle can share one list through its memo so that a walk
    meets 2^40 leaves: the walk stops at MAX_NODES). Tensors must be plain contiguous
    arrays: a stride-0 or overlapping view declares far more elements than its file holds."""
    nodes = 0
    elements = 0
    stack = [(obj, 0, "")]
    while stack:
        node, depth, name = stack.pop()
        nodes += 1
        field = name or "(top level)"
        if nodes > MAX_NODES:
            raise HypersnnError(f"{where}: refused: the checkpoint holds more than {MAX_NODES} objects "
                                "(counting shared ones at each use)")
        if depth > MAX_NESTING:
            raise HypersnnError(f"{where}: refused: checkpoint field '{field}' nests more than "
                                f"{MAX_NESTING} containers deep")
        if isinstance(node, torch.Tensor):
            n = node.numel()
            if n > MAX_TENSOR_ELEMENTS:
                raise HypersnnError(f"{where}: checkpoint field '{field}' has {n} elements; at most "
                                    f"{MAX_TENSOR_ELEMENTS} per tensor")
            elements += n
            if elements > MAX_TOTAL_ELEMENTS:
                raise HypersnnError(f"{where}: refused: the checkpoint's tensors hold more than "
                                    f"{MAX_TOTAL_ELEMENTS} elements in all (counting shared ones at each use)")
            if node.layout == torch.strided and n > 1 and not node.is_contiguous():
                raise HypersnnError(f"{where}: checkpoint field '{field}' is a strided view (stride 0 or "
                                    "overlapping), not a plain array; save a contiguous tensor")
        elif isinstance(node, dict):
            if len(node) > MAX_CONTAINER_ITEMS:
                raise HypersnnError(f"{where}: checkpoint field '{field}' has {len(node)} entries; at most "
                                    f"{MAX_CONTAINER_ITEMS}")
            for key, value in node.items():
                if not isinstance(key, (str, int)) or isinstance(key, bool) or (
                        isinstance(key, str) and len(key) > 200):
                    raise HypersnnError(f"{where}: checkpoint field '{field}' has a key {_short(key)}; "
                                        "keys are short strings")
                stack.append((value, depth + 1, f"{name}.{key}" if name else str(key)))
        elif isinstance(node, (list, tuple)):
            if len(node) > MAX_CONTAINER_ITEMS:
                raise HypersnnError(f"{where}: checkpoint field '{field}' has {len(node)} entries; at most "
                                    f"{MAX_CONTAINER_ITEMS}")
            stack.extend((v, depth + 1, f"{field if name else ''}[{i}]") for i, v in enumerate(node))
        elif isinstance(node, (str, bytes)):
            if len(node) > MAX_STRING:
                raise HypersnnError(f"{where}: checkpoint field '{field}' is a string of {len(node)} "
                                    f"characters; at most {MAX_STRING}")
        elif not isinstance(node, _SCALARS) and not isinstance(node, torch.Size):
            raise HypersnnError(f"{where}: checkpoint field '{field}' holds a {type(node).__name__}; "
                                "a checkpoint holds tensors, numbers, strings, lists and dicts")


# A task id is data: it names a registered Gymnasium environment ("[namespace/]Name-vN") or a
# classifier's data set ("classify:NAME"). Gymnasium reads "module:EnvId" as "import module
# first", so a colon anywhere else, or any character outside these, is refused: nothing read
# from a file may cause an import.
_GYM_ID = re.compile(r"(?:[A-Za-z0-9_.\-]+/)?[A-Za-z0-9_.\-]+\Z")
_CLASSIFIER_ID = re.compile(r"classify:[A-Za-z0-9_.\-]+\Z")


def _check_task(f: _Fields, task: str) -> None:
    if len(task) > 200 or not (_GYM_ID.match(task) or _CLASSIFIER_ID.match(task)):
        f.fail("task", f"is {_short(task)}, expected a Gymnasium id such as 'CartPole-v1' or "
                       "'classify:NAME' (a task named in a file is never imported: no 'module:' prefix)")


# Metadata fields that commands echo (report, evaluate, verify), with what each must be.
# (The rest of the metadata is a record for people; nothing reads it back.)
_METADATA_NUMBERS = ("eval_reward_mean", "eval_reward_std", "test_accuracy")
_METADATA_COUNTS = ("eval_episodes", "eval_seed", "eval_max_steps", "test_samples")
_METADATA_TEXT = ("data",)
# and what commands read back: env_module (printed in the --env hint of an unregistered
# environment, never imported), task_settings (a non-preset task's cap and noise) and
# train_noise (the sensor noise it was trained under, shown by evaluate and robustness)


def _check_metadata(f: _Fields, meta: dict, n_inputs: int) -> None:
    for key in _METADATA_NUMBERS:
        if key in meta:
            v = meta[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                f.fail(f"metadata.{key}", f"is {_short(v)}, expected a finite number")
    for key in _METADATA_COUNTS:
        if key in meta:
            v = meta[key]
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= INT64_MAX:
                f.fail(f"metadata.{key}", f"is {_short(v)}, expected a whole number >= 0")
    for key in _METADATA_TEXT:
        if key in meta and not isinstance(meta[key], str):
            f.fail(f"metadata.{key}", f"has type {type(meta[key]).__name__}, expected str")
    if "test_accuracy" in meta and not 0 <= meta["test_accuracy"] <= 100:
        f.fail("metadata.test_accuracy", f"is {_short(meta['test_accuracy'])}, expected a percentage 0..100")
    if "env_module" in meta and not is_module_name(meta["env_module"]):  # printed in an --env hint
        f.fail("metadata.env_module", f"is {_short(meta['env_module'])}, expected a dotted Python module name")
    if "task_settings" in meta:
        _check_task_settings(f, meta["task_settings"], n_inputs)
    if "train_noise" in meta:
        _check_train_noise(f, meta["train_noise"])


def _check_train_noise(f: _Fields, items) -> None:
    """metadata.train_noise (training/noise.py TrainNoise.metadata): 1 to len(KINDS) entries
    {"kind", "level"}, distinct kinds, levels finite in (0, 10]; evaluate and robustness
    print it."""
    from hypersnn_codegen.envs.noise import KINDS as NOISE_KINDS  # late: envs.noise imports Gymnasium
    from hypersnn_codegen.envs.noise import MAX_LEVEL as NOISE_MAX_LEVEL

    where = "metadata.train_noise"
    expected = (f"expected a list of 1 to {len(NOISE_KINDS)} {{'kind': one of {', '.join(NOISE_KINDS)}, "
                f"'level': a number in (0, {NOISE_MAX_LEVEL:g}]}}, each kind once")
    if not isinstance(items, list) or not 1 <= len(items) <= len(NOISE_KINDS):
        f.fail(where, f"is {_short(items)}, {expected}")
    seen = set()
    for i, item in enumerate(items):
        if not isinstance(item, dict) or set(item) != {"kind", "level"}:
            f.fail(f"{where}[{i}]", f"is {_short(item)}, expected {{'kind': ..., 'level': ...}}")
        kind, level = item["kind"], item["level"]
        if not isinstance(kind, str) or kind not in NOISE_KINDS:
            f.fail(f"{where}[{i}].kind", f"is {_short(kind)}, expected one of {', '.join(NOISE_KINDS)}")
        if kind in seen:
            f.fail(f"{where}[{i}].kind", f"is {kind!r} again; each kind at most once")
        seen.add(kind)
        if not _finite(level) or not 0 < level <= NOISE_MAX_LEVEL:
            f.fail(f"{where}[{i}].level",
                   f"is {_short(level)}, expected a finite number in (0, {NOISE_MAX_LEVEL:g}]")


def _finite(v, low: float = -math.inf, high: float = math.inf) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) and low <= v <= high


def _check_task_settings(f: _Fields, ts, n_inputs: int) -> None:
    """metadata.task_settings (tasks.settings_metadata): the settings of a task that is not a
    preset, read back by evaluation, quantization and robustness (tasks.checkpoint_task)."""
    where = "metadata.task_settings"
    if not isinstance(ts, dict):
        f.fail(where, f"has type {type(ts).__name__}, expected dict")
    cap = ts.get("eval_max_steps")
    if isinstance(cap, bool) or not isinstance(cap, int) or not 1 <= cap <= MAX_STEPS:
        f.fail(f"{where}.eval_max_steps", f"is {_short(cap)}, expected a whole number in 1..{MAX_STEPS}")
    solved = ts.get("solved_reward", "missing")
    if solved is not None and not _finite(solved):
        f.fail(f"{where}.solved_reward", f"is {_short(solved)}, expected a finite number or None")
    scale = ts.get("noise_scale")
    if not (isinstance(scale, list) and len(scale) == n_inputs and all(_finite(v, 0.0) for v in scale)):
        f.fail(f"{where}.noise_scale", f"is {_short(scale)}, expected {n_inputs} finite numbers >= 0")
    levels = ts.get("noise_levels")
    if not (isinstance(levels, dict) and all(
            isinstance(k, str) and isinstance(v, list) and len(v) <= MAX_LEVELS and all(_finite(x, 0.0) for x in v)
            for k, v in levels.items())):
        f.fail(f"{where}.noise_levels", f"is {_short(levels)}, expected {{kind: [levels >= 0, ...]}}")


def validate(ck, where: str = "checkpoint") -> None:
    """Check a loaded checkpoint against format_version 1; the first problem found is a
    one-line HypersnnError naming its field. A checkpoint that passes builds a model whose
    C accumulators provably cannot overflow."""
    f = _Fields(where)
    if not isinstance(ck, dict):
        raise HypersnnError(f"{where}: not a hypersnn-codegen checkpoint (top level is "
                            f"{type(ck).__name__}, expected a dict)")
    fmt = ck.get("format")
    if not isinstance(fmt, str) or fmt != FORMAT:
        raise HypersnnError(f"{where}: not a hypersnn-codegen checkpoint (field 'format' is "
                            f"{_short(fmt)}, expected {FORMAT!r})")
    version = f.get(ck, "format_version", "format_version", int)
    if version != FORMAT_VERSION:
        f.fail("format_version", f"is {_short(version)}; this hypersnn-codegen reads version {FORMAT_VERSION}")
    _check_task(f, f.get(ck, "task", "task", str))
    config = f.get(ck, "config", "config", str)
    if config not in CONFIGS:
        f.fail("config", f"is {_short(config)}, expected one of {', '.join(CONFIGS)}")
    arch = f.get(ck, "architecture", "architecture", dict)
    n_in = f.get(arch, "n_inputs", "architecture.n_inputs", int)
    hidden = f.get(arch, "hidden", "architecture.hidden", list)
    n_act = f.get(arch, "n_actions", "architecture.n_actions", int)
    output = f.get(arch, "output", "architecture.output", str)
    if n_in < 1:
        f.fail("architecture.n_inputs", f"is {n_in}, expected >= 1")
    if n_act < 2:
        f.fail("architecture.n_actions", f"is {n_act}, expected >= 2")
    if not hidden or not all(isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in hidden):
        f.fail("architecture.hidden", f"is {_short(hidden)}, expected a non-empty list of widths >= 1")
    check_network((n_in, *hidden, n_act), f"{where}: checkpoint field 'architecture'")
    want_output, want_activation = CONFIGS[config].output, CONFIGS[config].activation
    if output not in OUTPUTS:
        f.fail("architecture.output", f"is {_short(output)}, expected one of {', '.join(OUTPUTS)}")
    if output != want_output:
        f.fail("architecture.output", f"is {output!r}, but config {config!r} has output {want_output!r}")
    activation = f.get(ck, "activation", "activation", str)
    if activation != want_activation:
        f.fail("activation", f"is {_short(activation)}, expected {want_activation!r} for config {config!r}")
    T = f.get(ck, "T", "T", int)
    if not 1 <= T <= 64:
        f.fail("T", f"is {T}, expected 1..64")
    for key in ("input_bits", "weight_bits"):
        bits = f.get(ck, key, key, int)
        if not 2 <= bits <= 32:
            f.fail(key, f"is {bits}, expected 2..32")
    _check_metadata(f, f.get(ck, "metadata", "metadata", dict), n_in)
    InputQuantizer.check_checkpoint(f, ck, 0)  # input_range and input_scale: every config has them

    fp = f.get(ck, "float_params", "float_params", dict)
    fh = f.get(fp, "hidden", "float_params.hidden", list)
    if len(fh) != len(hidden):
        f.fail("float_params.hidden", f"has {len(fh)} layers, architecture.hidden has {len(hidden)}")
    for i in range(len(hidden) + 1):
        FloatLinear.check_checkpoint(f, ck, i)

    if output == "linear":
        return
    if output == "int8":
        for kind, index in _int8_kinds(ck):
            kind.check_checkpoint(f, ck, index)
        return
    ip = f.get(ck, "int_params", "int_params", dict)
    ih = f.get(ip, "hidden", "int_params.hidden", list)
    if len(ih) != len(hidden):
        f.fail("int_params.hidden", f"has {len(ih)} layers, architecture.hidden has {len(hidden)}")
    for i, kind in enumerate(_integer_kinds(ck)[1:]):
        kind.check_checkpoint(f, ck, i)


def _integer_kinds(ck: dict) -> list:
    """The layer kinds of a format_version 1 integer network: the input quantizer, one
    spiking layer per architecture.hidden entry, and the output kind architecture.output
    names (each kind's checkpoint_output)."""
    arch = ck["architecture"]
    output = next(kind for kind in KINDS if kind.checkpoint_output == arch["output"])
    return [InputQuantizer, *[SpikingLinear] * len(arch["hidden"]), output]


def _int8_kinds(ck: dict) -> list[tuple[type, int]]:
    """(kind, its index in int8_params) of each layer of an int8 network: the input quantizer,
    then one int8 dense layer per architecture.hidden entry and the output layer."""
    return [(Int8Input, 0)] + [(Int8Dense, i) for i in range(len(ck["architecture"]["hidden"]) + 1)]


def build_model(ck: dict, precision: str = "model") -> Model:
    """The reference model a validated checkpoint describes.

    precision "model": what the checkpoint's config is (integer SNN, FP32 for mlp-fp32, int8
    for mlp-int8); "float": the FP32 network of its float parameters, with its training
    activation.
    """
    arch = ck["architecture"]
    info = {"task": ck["task"], "config": ck["config"],
            "input_range": [float(v) for v in _np(ck["input_range"], np.float32)]}
    if precision == "float" or arch["output"] == "linear":
        kinds = [FloatLinear] * (len(arch["hidden"]) + 1)
        return FloatModel([kind.from_checkpoint(ck, i, _np) for i, kind in enumerate(kinds)], info)
    if arch["output"] == "int8":
        return model_of([kind.from_checkpoint(ck, index, _np) for kind, index in _int8_kinds(ck)], info)
    kinds = _integer_kinds(ck)
    # the quantizer is the checkpoint's input stage; the layers after it count from 0
    return model_of([kinds[0].from_checkpoint(ck, 0, _np)]
                    + [kind.from_checkpoint(ck, i, _np) for i, kind in enumerate(kinds[1:])], info)


def _np(t, dtype) -> np.ndarray:
    """A validated tensor as a numpy array of dtype. Through float64 or int64 first: numpy has
    no bfloat16, and every value the validator accepted converts to these exactly."""
    if isinstance(t, torch.Tensor):
        t = t.detach().cpu()
        return t.to(torch.float64 if t.is_floating_point() else torch.int64).numpy().astype(dtype)
    return np.asarray(t).astype(dtype)


def load(path: str | os.PathLike, precision: str = "model") -> IntegerModel | FloatModel:
    """Load a checkpoint as its reference model (`act(obs) -> int`, `trace(obs)`)."""
    return build_model(read(path), precision)


def save(ck: dict, path: str | os.PathLike) -> None:
    """Validate, then write atomically: a crash or error never leaves half a file."""
    validate(ck, str(path))
    atomic_torch_save(ck, path, check=read)  # what we write must load with weights_only=True


def atomic_torch_save(obj, path: str | os.PathLike, check=None, what: str | None = None) -> None:
    """torch.save all-or-nothing (fileio.write_file): into a temporary file beside `path`,
    optionally check(temporary path), then renamed into place; on any error `path` is
    untouched, nothing is left behind and an OSError is one line naming `path`."""
    from hypersnn_codegen.fileio import write_file

    write_file(path, lambda fh: torch.save(obj, fh), what=what, check=check)
