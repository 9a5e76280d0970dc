"""The checkpoint format: a plain dict of tensors and built-in types.

It loads with `torch.load(path, weights_only=True)`, so no pickled code from a user's file
is ever executed. Layout (format_version 1):

    format          "hypersnn-codegen"
    format_version  1
    task            Gymnasium id, e.g. "CartPole-v1"
    config          "snn8-hdc" | "snn8" | "snn32-hdc" | "snn32" | "mlp-fp32"
    architecture    {"n_inputs": int, "hidden": [int, ...], "n_actions": int,
                     "output": "hdc" | "readout" | "linear"}
    activation      "cq" (clamp-and-quantize, spiking configs) | "relu" (mlp-fp32)
    T               SNN time steps (1..64)
    input_bits, weight_bits   2..32
    input_range     float32 [n_inputs]: m of Algorithm 1, per input
    input_scale     float32 [n_inputs]: (2^(input_bits-1) - 1) / m, the exact C constants
    float_params    {"hidden": [{"weight", "bias"}, ...], "output": {"weight", "bias"}} float32
    int_params      {"hidden": [{"weight", "bias", "threshold"}, ...],
                     "readout": {"weight", "bias"} | None} int64, or None for mlp-fp32
    hdc             {"labels": uint8 [n_actions, width*T], "mask": uint8 [width*T]} or None
    metadata        dict: seed, timesteps, wall_time_s, evaluation reward, stages,
                    package versions, command
"""

from __future__ import annotations

import os
import pickle
import tempfile
import warnings
from pathlib import Path

import numpy as np
import torch

from .errors import HypersnnError
from .layers import FloatLinear, HammingClassifier, InputQuantizer, IntegerReadout, SpikingLinear
from .reference import FloatModel, IntegerModel

FORMAT = "hypersnn-codegen"
FORMAT_VERSION = 1
CONFIGS = ("mlp-fp32", "snn32", "snn8", "snn32-hdc", "snn8-hdc")
OUTPUTS = ("hdc", "readout", "linear")


class _Fields:
    """Small helpers that name the offending field in every error."""

    def __init__(self, where: str):
        self.where = where

    def fail(self, field: str, problem: str):
        raise HypersnnError(f"{self.where}: checkpoint field '{field}' {problem}")

    def get(self, d: dict, key: str, field: str, kind):
        if not isinstance(d, dict):
            self.fail(field.rsplit(".", 1)[0] or field, "is not a dict")
        if key not in d:
            self.fail(field, "is missing")
        value = d[key]
        if (kind is not None and not isinstance(value, kind)) or (kind is int and isinstance(value, bool)):
            self.fail(field, f"has type {type(value).__name__}, expected {getattr(kind, '__name__', kind)}")
        return value

    def tensor(self, d: dict, key: str, field: str, kind: str, shape: tuple | None = None) -> np.ndarray:
        t = self.get(d, key, field, torch.Tensor)
        if kind == "float" and not t.is_floating_point():
            self.fail(field, f"has dtype {t.dtype}, expected a float tensor")
        if kind == "int" and (t.is_floating_point() or t.is_complex() or t.dtype == torch.bool):
            self.fail(field, f"has dtype {t.dtype}, expected an integer tensor")
        if shape is not None and tuple(t.shape) != tuple(shape):
            self.fail(field, f"has shape {tuple(t.shape)}, expected {tuple(shape)}")
        a = t.detach().cpu().numpy()
        if kind == "float":
            if not np.all(np.isfinite(a)):
                self.fail(field, "contains NaN or infinity")
            return a.astype(np.float32)
        return a.astype(np.int64)


def read(path: str | os.PathLike) -> dict:
    """Read and validate a checkpoint; every problem is a one-line HypersnnError."""
    p = Path(path)
    if not p.exists():
        raise HypersnnError(f"{path}: no such file")
    if p.is_dir():
        raise HypersnnError(f"{path}: is a directory, not a checkpoint file")
    if p.stat().st_size == 0:
        raise HypersnnError(f"{path}: file is empty, not a checkpoint")
    try:
        with warnings.catch_warnings():  # torch warns about odd pickle protocols in garbage
            warnings.simplefilter("ignore")
            obj = torch.load(p, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        raise HypersnnError(f"{path}: refused: the file holds Python objects other than tensors "
                            "and plain data (it was not written by hypersnn-codegen, and loading "
                            "it would run code)") from None
    except Exception as e:  # noqa: BLE001 - garbage bytes make the unpickler fail in any way
        # (EOFError, BadZipFile, IndexError, KeyError, ...); all mean the same to the user
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        raise HypersnnError(f"{path}: not a readable checkpoint ({type(e).__name__}"
                            f"{': ' + first[:120] if first else ''})") from None
    validate(obj, str(path))
    return obj


def validate(ck, where: str = "checkpoint") -> None:
    f = _Fields(where)
    if not isinstance(ck, dict):
        raise HypersnnError(f"{where}: not a hypersnn-codegen checkpoint (top level is "
                            f"{type(ck).__name__}, expected a dict)")
    if ck.get("format") != FORMAT:
        raise HypersnnError(f"{where}: not a hypersnn-codegen checkpoint (field 'format' is "
                            f"{ck.get('format')!r}, expected {FORMAT!r})")
    version = f.get(ck, "format_version", "format_version", int)
    if version != FORMAT_VERSION:
        f.fail("format_version", f"is {version}; this hypersnn-codegen reads version {FORMAT_VERSION}")
    f.get(ck, "task", "task", str)
    config = f.get(ck, "config", "config", str)
    if config not in CONFIGS:
        f.fail("config", f"is {config!r}, expected one of {', '.join(CONFIGS)}")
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
        f.fail("architecture.hidden", f"is {hidden!r}, expected a non-empty list of widths >= 1")
    if output not in OUTPUTS:
        f.fail("architecture.output", f"is {output!r}, expected one of {', '.join(OUTPUTS)}")
    activation = f.get(ck, "activation", "activation", str)
    if activation not in ("cq", "relu"):
        f.fail("activation", f"is {activation!r}, expected 'cq' or 'relu'")
    T = f.get(ck, "T", "T", int)
    if not 1 <= T <= 64:
        f.fail("T", f"is {T}, expected 1..64")
    for key in ("input_bits", "weight_bits"):
        bits = f.get(ck, key, key, int)
        if not 2 <= bits <= 32:
            f.fail(key, f"is {bits}, expected 2..32")
    rng = f.tensor(ck, "input_range", "input_range", "float", (n_in,))
    if np.any(rng <= 0):
        f.fail("input_range", "must be > 0 for every input")
    scale = f.tensor(ck, "input_scale", "input_scale", "float", (n_in,))
    if np.any(scale <= 0):
        f.fail("input_scale", "must be > 0 for every input")

    widths = [n_in, *hidden]
    fp = f.get(ck, "float_params", "float_params", dict)
    fh = f.get(fp, "hidden", "float_params.hidden", list)
    if len(fh) != len(hidden):
        f.fail("float_params.hidden", f"has {len(fh)} layers, architecture.hidden has {len(hidden)}")
    for i, layer in enumerate(fh):
        f.tensor(layer, "weight", f"float_params.hidden[{i}].weight", "float", (widths[i + 1], widths[i]))
        f.tensor(layer, "bias", f"float_params.hidden[{i}].bias", "float", (widths[i + 1],))
    fo = f.get(fp, "output", "float_params.output", dict)
    f.tensor(fo, "weight", "float_params.output.weight", "float", (n_act, hidden[-1]))
    f.tensor(fo, "bias", "float_params.output.bias", "float", (n_act,))

    if output == "linear":
        return
    ip = f.get(ck, "int_params", "int_params", dict)
    ih = f.get(ip, "hidden", "int_params.hidden", list)
    if len(ih) != len(hidden):
        f.fail("int_params.hidden", f"has {len(ih)} layers, architecture.hidden has {len(hidden)}")
    qmax_w = 2 ** (ck["weight_bits"] - 1) - 1
    for i, layer in enumerate(ih):
        name = f"int_params.hidden[{i}]"
        w = f.tensor(layer, "weight", f"{name}.weight", "int", (widths[i + 1], widths[i]))
        b = f.tensor(layer, "bias", f"{name}.bias", "int", (widths[i + 1],))
        th = f.tensor(layer, "threshold", f"{name}.threshold", "int", (widths[i + 1],))
        if np.any(np.abs(w) > qmax_w) or np.any(np.abs(b) > qmax_w):
            f.fail(f"{name}.weight", f"has values outside the {ck['weight_bits']}-bit range")
        if np.any(th < 1):
            f.fail(f"{name}.threshold", "must be >= 1 for every neuron")
    if output == "readout":
        ro = f.get(ip, "readout", "int_params.readout", dict)
        f.tensor(ro, "weight", "int_params.readout.weight", "int", (n_act, hidden[-1]))
        f.tensor(ro, "bias", "int_params.readout.bias", "int", (n_act,))
    else:
        hdc = f.get(ck, "hdc", "hdc", dict)
        dim = hidden[-1] * T
        labels = f.tensor(hdc, "labels", "hdc.labels", "int", (n_act, dim))
        mask = f.tensor(hdc, "mask", "hdc.mask", "int", (dim,))
        if not (np.isin(labels, (0, 1)).all() and np.isin(mask, (0, 1)).all()):
            f.fail("hdc.labels", "and hdc.mask must hold only 0 and 1")
        if not mask.any():
            f.fail("hdc.mask", "keeps no position: every class label is the same")
    f.get(ck, "metadata", "metadata", dict)


def build_model(ck: dict, precision: str = "model") -> IntegerModel | FloatModel:
    """The reference model a validated checkpoint describes.

    precision "model": what the checkpoint's config is (integer SNN, or FP32 for mlp-fp32);
    "float": the FP32 network of its float parameters, with its training activation.
    """
    arch = ck["architecture"]
    info = {"task": ck["task"], "config": ck["config"],
            "input_range": [float(v) for v in _np(ck["input_range"], np.float32)]}
    if precision == "float" or arch["output"] == "linear":
        layers = [FloatLinear(weight=_np(l["weight"], np.float32), bias=_np(l["bias"], np.float32),
                              activation=ck["activation"], T=ck["T"])
                  for l in ck["float_params"]["hidden"]]
        out = ck["float_params"]["output"]
        layers.append(FloatLinear(weight=_np(out["weight"], np.float32),
                                  bias=_np(out["bias"], np.float32), activation="none"))
        return FloatModel(layers, info)
    T = ck["T"]
    quantizer = InputQuantizer(scale=_np(ck["input_scale"], np.float32), bits=ck["input_bits"])
    hidden = []
    for i, l in enumerate(ck["int_params"]["hidden"]):
        hidden.append(SpikingLinear(
            weight=_np(l["weight"], np.int64), bias=_np(l["bias"], np.int64),
            threshold=_np(l["threshold"], np.int64), T=T,
            input_kind="integer" if i == 0 else "spikes",
            input_max=quantizer.qmax if i == 0 else 1, weight_bits=ck["weight_bits"]))
    if arch["output"] == "hdc":
        output = HammingClassifier(labels=_np(ck["hdc"]["labels"], np.uint8),
                                   mask=_np(ck["hdc"]["mask"], np.uint8))
    else:
        ro = ck["int_params"]["readout"]
        output = IntegerReadout(weight=_np(ro["weight"], np.int64), bias=_np(ro["bias"], np.int64),
                                T=T, weight_bits=ck["weight_bits"])
    model = IntegerModel(quantizer, hidden, output, info)
    for layer in model.hidden:  # refuse networks whose accumulators cannot be proven safe
        _ = layer.acc_ctype
    return model


def _np(t, dtype) -> np.ndarray:
    return (t.detach().cpu().numpy() if isinstance(t, torch.Tensor) else np.asarray(t)).astype(dtype)


def load(path: str | os.PathLike, precision: str = "model") -> IntegerModel | FloatModel:
    """Load a checkpoint as its reference model (`act(obs) -> int`, `trace(obs)`)."""
    return build_model(read(path), precision)


def save(ck: dict, path: str | os.PathLike) -> None:
    """Validate, then write atomically: a crash or error never leaves half a file."""
    validate(ck, str(path))
    atomic_torch_save(ck, path, check=read)  # what we write must load with weights_only=True


def atomic_torch_save(obj, path: str | os.PathLike, check=None) -> None:
    """torch.save into a temporary file beside `path`, optionally check(temp path), then
    rename into place; on any error the temporary file is removed and `path` untouched."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            torch.save(obj, fh)
        if check is not None:
            check(tmp)
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
