"""The FP32 fully connected layer of the float baselines, and their argmax."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.model.layers.base import FLOAT, Layer, PreAndOutputTrace, Slot, WeightMatrix
from hypersnn_codegen.model.layers.cformat import c_float, c_list, c_rows
from hypersnn_codegen.model.layers.ctypes import CTYPE_BYTES
from hypersnn_codegen.model.layers.ops import add_ops, op_counts_of

AVR_MAX_OBJECT = 32767  # avr-gcc: size_t is 16 bits and one object may not exceed PTRDIFF_MAX


def row_parts(weight, table: str) -> list[dict]:
    """The weight matrix as tables of whole rows, each within avr-gcc's object limit, so that
    a float layer of more than 32 KB (the digits baseline's 128x64) still builds for AVR.
    A matrix that fits is one table under its own name (the header of every such model is
    what it was); a larger one is split into equal runs of rows, table_p0, table_p1, ...,
    read in the same order, so the arithmetic is unchanged."""
    n_out, n_in = len(weight), len(weight[0])
    fit = AVR_MAX_OBJECT // (CTYPE_BYTES["float"] * n_in)
    n_parts = -(-n_out // fit) if fit else 1  # a row alone over the limit: nothing to gain, AVR refuses it
    per = -(-n_out // n_parts)
    return [dict(table=table if n_parts == 1 else f"{table}_p{k}", start=a, stop=min(a + per, n_out),
                 row="j" if a == 0 else f"j - {a}", weight=c_rows(weight[a:a + per], fmt=c_float))
            for k, a in enumerate(range(0, n_out, per))]


@dataclass(frozen=True, eq=False)
class FloatLinear(WeightMatrix, PreAndOutputTrace, Layer):
    """FP32 fully connected layer for the float baselines: y = act(W x + b).

    The sum is specified in order, in float32, without fused multiply-add:
    acc = W[:, 0] * x[0]; acc = acc + W[:, i] * x[i] for i = 1..n_in-1; acc = acc + b, so a
    C loop compiled without contraction produces the same bits. (The bias last: the
    products are MACs and the bias one addition, the paper's count.) Activation: "relu", "cq" (clamp-and-quantize
    floor(clamp(y, 0, 1) * T) / T) or "none" (the Q-value output).
    """

    weight: np.ndarray  # float32 [n_out, n_in]
    bias: np.ndarray  # float32 [n_out]
    activation: str
    T: int = 1

    kind: ClassVar[str] = "float linear"
    template: ClassVar[str] = "layers/float_linear.h.j2"
    takes: ClassVar[str] = FLOAT
    gives: ClassVar[str] = FLOAT
    numbered: ClassVar[bool] = True
    PRE_FIELD: ClassVar[str] = "pre"  # its trace: layerN_pre and layerN_out
    PRE_CTYPE: ClassVar[str] = "float"
    OUT_CTYPE: ClassVar[str] = "float"
    traces_model_input: ClassVar[bool] = True
    C_ACTIVATIONS: ClassVar[tuple[str, ...]] = ("relu", "none")  # what the template renders

    def pre_activation(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float32)
        with np.errstate(invalid="ignore", over="ignore"):
            acc = (self.weight[:, 0] * x[..., 0:1]).astype(np.float32)
            for i in range(1, self.n_in):
                acc = acc + self.weight[:, i] * x[..., i:i + 1]
            acc = acc + self.bias
        return acc.astype(np.float32)

    def forward(self, x: np.ndarray, tally: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
        z = self.pre_activation(x)
        n = z.shape[0] if z.ndim > 1 else 1
        add_ops(tally, "fp32_mult", n * self.n_in * self.n_out)  # the products (MACs)
        add_ops(tally, "fp32_add", n * self.n_out)  # the bias
        if self.activation == "relu":
            # (z < 0) ? 0 : z, as the C writes it: NaN stays NaN, -0.0 stays -0.0
            y = np.where(z < 0, np.float32(0), z)
        elif self.activation == "cq":
            T = np.float32(self.T)
            with np.errstate(invalid="ignore"):
                y = np.floor(np.clip(z, np.float32(0), np.float32(1)) * T) / T
        else:
            y = z
        return z, y.astype(np.float32)

    def op_counts(self, activity: dict | None = None) -> dict[str, float]:
        return op_counts_of(fp32_mult=self.n_in * self.n_out, fp32_add=self.n_out)

    @property
    def param_bytes(self) -> int:
        return self.weight_and_bias_bytes(32)

    @property
    def table_bytes(self) -> int:
        return self.param_bytes

    def label(self) -> str:
        return f"FloatLinear({self.n_in}, {self.n_out}, {self.activation})"

    def structure(self) -> str:
        return f"Fc({self.n_in},{self.n_out})"

    def c_output(self, number: int) -> str:
        return f"y{number}"

    def view(self, slot: Slot) -> dict:
        if self.activation not in self.C_ACTIVATIONS:
            raise HypersnnError(f"float layer {slot.number} has activation {self.activation!r}; the float C "
                                f"export renders {', '.join(self.C_ACTIVATIONS)} (export the "
                                "checkpoint's integer model instead)")
        return dict(prefix=f"{slot.name}_l{slot.number}", index=slot.number, n_in=self.n_in, n_out=self.n_out,
                    activation=self.activation, parts=row_parts(self.weight, f"{slot.name}_l{slot.number}_weight"),
                    bias=c_list([c_float(v) for v in self.bias], per_line=8),
                    input=slot.input, output=slot.output, counter=slot.counter, buffer=("float", self.n_out))

    # checkpoint: float_params.hidden[index] {"weight", "bias"}, or float_params.output for
    # index == len(hidden) (checked for every configuration: a spiking one keeps its float net)
    @classmethod
    def _field(cls, ck: dict, index: int) -> tuple[str, bool]:
        output = index == len(ck["architecture"]["hidden"])
        return ("float_params.output" if output else f"float_params.hidden[{index}]"), output

    @classmethod
    def check_checkpoint(cls, f, ck: dict, index: int) -> None:
        arch = ck["architecture"]
        widths = [arch["n_inputs"], *arch["hidden"], arch["n_actions"]]
        name, output = cls._field(ck, index)
        fp = ck["float_params"]
        layer = f.get(fp, "output", "float_params.output", dict) if output else fp["hidden"][index]
        f.tensor(layer, "weight", f"{name}.weight", "float", (widths[index + 1], widths[index]))
        f.tensor(layer, "bias", f"{name}.bias", "float", (widths[index + 1],))

    @classmethod
    def from_checkpoint(cls, ck: dict, index: int, read) -> "FloatLinear":
        name, output = cls._field(ck, index)
        fp = ck["float_params"]
        layer = fp["output"] if output else fp["hidden"][index]
        return cls(weight=read(layer["weight"], np.float32), bias=read(layer["bias"], np.float32),
                   activation="none" if output else ck["activation"], T=1 if output else ck["T"])


def float_argmax(q: np.ndarray) -> np.ndarray:
    """Argmax over the last axis as the C loop computes it: ties to the lowest index, and a
    NaN never wins against a number (all NaN: index 0)."""
    best = q[:, 0].copy()
    action = np.zeros(q.shape[0], dtype=np.int64)
    with np.errstate(invalid="ignore"):
        for j in range(1, q.shape[1]):
            v = q[:, j]
            win = (v > best) | (np.isnan(best) & ~np.isnan(v))
            best = np.where(win, v, best)
            action = np.where(win, j, action)
    return action
