"""The input quantizer: observation -> signed `bits`-bit integers, the model's one float step."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from hypersnn_codegen.model.layers.base import FLOAT, INT, Layer, PerInput, Slot, TraceField
from hypersnn_codegen.model.layers.cformat import c_float, c_int, c_list
from hypersnn_codegen.model.layers.ctypes import ctype_bytes, signed_ctype
from hypersnn_codegen.model.layers.ops import add_ops, op_counts_of


def quantize_input(obs: np.ndarray, scale: np.ndarray, qmax: int) -> np.ndarray:
    """The single float step of the integer model (Algorithm 1, step 1), specified exactly.

    x is first rounded to float32 (what a C caller passing `float` does), then
    t = x * scale is one IEEE-754 float32 multiplication (correctly rounded, no FMA, no
    wider intermediate), and
        q = qmax             if t >= qmax   (includes +inf)
        q = -qmax            if t <= -qmax  (includes -inf)
        q = 0                if t is NaN
        q = floor(t)         otherwise.
    The C runtime (`hsnn_quantize_input`) implements the same cases in the same order, so
    no out-of-range float is ever converted to an integer (undefined behaviour in C).
    """
    x = np.asarray(obs, dtype=np.float32)
    with np.errstate(invalid="ignore", over="ignore"):
        t = x * scale.astype(np.float32)  # float32 x float32 -> float32, IEEE rounding
        f = np.floor(t.astype(np.float64))  # exact: every float32 is a float64
        f = np.where(np.isnan(f), 0.0, f)
        f = np.clip(f, -qmax, qmax)
    return f.astype(np.int64)


@dataclass(frozen=True, eq=False)
class InputQuantizer(PerInput, Layer):
    """Observation -> signed `bits`-bit integers: floor(x * (2^(bits-1)-1) / range), clamped."""

    scale: np.ndarray  # float32 [n_inputs]; exactly the constants the C multiplies by
    bits: int

    kind: ClassVar[str] = "input quantizer"
    template: ClassVar[str] = "layers/quantize_input.h.j2"
    takes: ClassVar[str] = FLOAT
    gives: ClassVar[str] = INT
    prepares_input: ClassVar[bool] = True

    @property
    def qmax(self) -> int:
        return 2 ** (self.bits - 1) - 1

    @property
    def ctype(self) -> str:
        return signed_ctype(self.qmax)

    def forward(self, obs: np.ndarray, tally: dict | None = None) -> np.ndarray:
        q = quantize_input(obs, self.scale, self.qmax)
        add_ops(tally, "fp32_mult", q.size)  # x * scale, once per input
        return q

    def trace_fields(self, number: int) -> list[TraceField]:
        return [TraceField("input_q", (self.n_inputs,), self.ctype)]

    def run(self, x, number, tally):
        q = self.forward(x, tally)
        return q, {"input_q": q}

    def run_integer(self, xq: np.ndarray) -> tuple[np.ndarray, dict]:
        """The integer entry's start: inputs already within [-qmax, qmax] are its output."""
        return xq, {"input_q": xq}

    def output_from_trace(self, tr, number):
        return tr["input_q"]

    def op_counts(self, activity: dict | None = None) -> dict[str, float]:
        return op_counts_of(fp32_mult=self.n_inputs)

    @property
    def param_bytes(self) -> int:
        return 0  # not a learned parameter (the paper's Table 5 does not count it)

    @property
    def table_bytes(self) -> int:
        return 4 * self.n_inputs  # the float scale table

    def label(self) -> str:
        return f"InputQuantizer({self.n_inputs}, {self.bits}-bit)"

    def c_output(self, number: int) -> str:
        return "xq"

    def view(self, slot: Slot) -> dict:
        return dict(prefix=f"{slot.name}_input", n=self.n_inputs, bits=self.bits, ctype=self.ctype,
                    counter=slot.counter, output=slot.output, buffer=(self.ctype, self.n_inputs),
                    qmax=c_int(self.qmax), qmax_f=c_float(np.float32(self.qmax)),
                    # the type's largest value exceeds qmax (4-bit inputs in int8_t): act_q
                    # saturates from above too (from below always: int8_t reaches -128)
                    clamp_high=self.qmax < 2 ** (8 * ctype_bytes(self.ctype) - 1) - 1,
                    scale=c_list([c_float(s) for s in self.scale], per_line=8))

    # NIR (codegen/formats/nir.py builds the graph; NIR has no quantizer node)
    def nir_form(self, T: int) -> dict:
        """NIR has no quantizer: it stays outside the graph, whose Input takes x_q (the same
        vector at each of the T steps). No nodes; the rule and its constants as metadata."""
        return dict(nodes=[], edges=[], inputs=[], outputs=[], exact_up_to=None, largest=self.qmax,
                    metadata=dict(kind="input quantizer", scale=self.scale, qmax=self.qmax, bits=self.bits,
                                  rule="outside the graph: t = float32(x) * scale (one float32 "
                                       "multiplication); x_q = qmax if t >= qmax, -qmax if t <= -qmax, "
                                       "0 if t is NaN, else floor(t); the Input takes x_q at every step"))

    # checkpoint: input_range and input_scale (checked for every configuration)
    @classmethod
    def check_checkpoint(cls, f, ck: dict, index: int) -> None:
        n_in = ck["architecture"]["n_inputs"]
        rng = f.tensor(ck, "input_range", "input_range", "float", (n_in,))
        if np.any(rng <= 0):
            f.fail("input_range", f"has {rng[rng <= 0][0]} at {f.index(np.argwhere(rng <= 0)[0])}, "
                                  "expected > 0")
        scale = f.tensor(ck, "input_scale", "input_scale", "float", (n_in,))
        qmax_in = 2 ** (ck["input_bits"] - 1) - 1
        expected = (qmax_in / rng.astype(np.float64)).astype(np.float32)  # convert.input_scale
        off = ~np.isclose(scale, expected, rtol=1e-6, atol=0.0)
        if off.any():
            i = int(np.flatnonzero(off)[0])
            f.fail("input_scale", f"has {scale[i]:.9g} at [{i}], expected (2^(input_bits-1) - 1) / "
                                  f"input_range = {expected[i]:.9g}")

    @classmethod
    def from_checkpoint(cls, ck: dict, index: int, read) -> "InputQuantizer":
        return cls(scale=read(ck["input_scale"], np.float32), bits=ck["input_bits"])
