"""The integer readout: a non-spiking output layer, argmax of the summed spike currents."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from hypersnn_codegen.model.layers.base import ACTION, SPIKES, Layer, Slot, TraceField, WeightMatrix
from hypersnn_codegen.model.layers.cformat import c_hex32, c_int, c_list, c_rows
from hypersnn_codegen.model.layers.ctypes import (ACC_MAX, INT64_MAX, accumulator_ctype, ctype_bytes,
                                                  index_ctype, signed_ctype)
from hypersnn_codegen.model.layers.ops import add_ops, int_op_prefix, op_counts_of
from hypersnn_codegen.model.layers.paired import (PairedWeights, count_lists, list_arrays, planes_variant,
                                                  weight_sum_bound, weight_table_bytes)


@dataclass(frozen=True, eq=False)
class IntegerReadout(WeightMatrix, Layer):
    """A non-spiking integer output layer for SNNs without HDC: A = sum_t W s_t + T b from
    the last spike trains; the action is the argmax of A, ties to the lowest index."""

    weight: np.ndarray  # int64 [C, n_in]
    bias: np.ndarray  # int64 [C]
    T: int
    weight_bits: int

    kind: ClassVar[str] = "integer readout"
    template: ClassVar[str] = "layers/integer_readout.h.j2"
    takes: ClassVar[str] = SPIKES
    gives: ClassVar[str] = ACTION
    checkpoint_output: ClassVar[str | None] = "readout"
    reads_counts: ClassVar[bool] = True  # A = W c + T b: only the input spike counts c matter

    @property
    def n_classes(self) -> int:
        return self.n_out

    @property
    def initial_current(self) -> np.ndarray:
        return self.T * self.bias  # a constant table in the C

    @property
    def initial_ctype(self) -> str:
        return signed_ctype(int(np.max(np.abs(self.initial_current), initial=0)))

    def forward(self, spikes: np.ndarray, tally: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
        counts = spikes.astype(np.int64).sum(axis=-2)
        acc = counts @ self.weight.T + self.T * self.bias
        # a = T b; a += w for every input spike
        add_ops(tally, f"{int_op_prefix(self.weight_bits)}_add", np.count_nonzero(spikes) * self.n_classes)
        return acc, np.argmax(acc, axis=1).astype(np.int64)

    def trace_fields(self, number: int) -> list[TraceField]:
        return [TraceField("output_current", (self.n_classes,), self.acc_ctype)]

    def run(self, x, number, tally):
        acc, action = self.forward(x, tally)
        return action, {"output_current": acc}

    def output_from_trace(self, tr, number):
        return tr["action"]

    # cost model
    def worst_activity(self) -> dict:
        return {"input_spikes": self.T * self.n_in}

    def activity(self, spikes: np.ndarray, y: np.ndarray | None = None) -> dict:
        return {"input_spikes": float(np.count_nonzero(spikes)) / spikes.shape[0]}

    def op_counts(self, activity: dict) -> dict[str, float]:
        return op_counts_of(**{f"{int_op_prefix(self.weight_bits)}_add": activity["input_spikes"] * self.n_classes})

    def input_spike_rate(self, activity: dict) -> float | None:
        return activity["input_spikes"] / (self.T * self.n_in)

    @property
    def param_bytes(self) -> int:
        return self.weight_and_bias_bytes(self.weight_bits)

    @property
    def paired(self) -> PairedWeights | None:
        """As SpikingLinear.paired: classes two per 32-bit addition where that is exact."""
        return PairedWeights.of_spike_sums(self.weight, self.T, self.acc_ctype)

    @property
    def table_bytes(self) -> int:
        weights = weight_table_bytes(self.paired, self.acc_ctype, self.weight, self.weight_ctype)
        return weights + self.n_classes * ctype_bytes(self.initial_ctype)

    def current_bound(self) -> int:
        return weight_sum_bound(self.weight, self.bias, 1, self.T)

    @property
    def weight_ctype(self) -> str:
        return signed_ctype(int(np.max(np.abs(self.weight), initial=0)))

    @property
    def acc_ctype(self) -> str:
        return accumulator_ctype(self.current_bound(), "readout layer")

    # report
    def label(self) -> str:
        return f"IntegerReadout({self.n_in}, {self.n_classes})"

    def structure(self) -> str:
        return f"Fc({self.n_in},{self.n_classes})"

    # code generation
    def active_columns(self) -> tuple[int, int] | None:
        return self.T * self.n_in, self.n_in - 1

    def live_inputs(self, live_out: np.ndarray | None, n_in: int) -> np.ndarray | None:
        return (self.weight != 0).any(axis=0)

    def view(self, slot: Slot) -> dict:
        acc_max, suffix = ACC_MAX[self.acc_ctype]
        paired = self.paired
        lists = count_lists(paired, self.acc_ctype, bool(slot.counts_in), self.T)
        listed = self.n_in if slot.counts_in else self.T * self.n_in  # entries of the active list
        return dict(prefix=f"{slot.name}_out", n_in=self.n_in, n_classes=self.n_classes, T=self.T,
                    wtype=self.weight_ctype, acc=self.acc_ctype, acc_max=acc_max, bound_suffix=suffix,
                    counter=slot.counter, active_type=slot.active_type, in_index=index_ctype(self.n_in - 1),
                    current_bound=self.current_bound(), weight=c_rows(self.weight),
                    itype=self.initial_ctype, init=c_list([c_int(v) for v in self.initial_current]),
                    input=slot.input, live_in=slot.live_in, paired=paired, counts_in=slot.counts_in,
                    variant=planes_variant(paired, self.acc_ctype,
                                           [(slot.active_type, "active", listed)] if lists else None),
                    count_lists=lists,
                    paired_table=None if paired is None else c_rows(paired.pack(self.weight), fmt=c_hex32),
                    live_in_list=c_list(slot.live_in or []),
                    # working memory: the active input columns (the classes' paired sums are
                    # a local of its function: kept in registers, as the spike layers' blocks)
                    scratch=[(slot.active_type, "active", listed * list_arrays(lists))],
                    trace_scratch=[(slot.active_type, "active", self.T * self.n_in)])

    # NIR (codegen/formats/nir.py builds the nodes from this plain data)
    def nir_form(self, T: int) -> dict:
        """This layer in a NIR graph: Affine(W, b), giving W s_t + b at each step; summed over
        the T steps that is our A = sum_t W s_t + T b, whose argmax (lowest index on a tie)
        is the action."""
        return dict(nodes=[("readout", "Affine", dict(weight=self.weight, bias=self.bias))],
                    edges=[], inputs=["readout"], outputs=["readout"], exact_up_to=None,
                    largest=self.current_bound(),
                    metadata=dict(kind="integer readout", read="sum over the T steps",
                                  rule="the Output summed over the T steps is A = sum_t W s_t + T b; "
                                       "action = argmax A, ties to the lowest index"))

    # checkpoint: int_params.readout {"weight", "bias"}
    @classmethod
    def check_checkpoint(cls, f, ck: dict, index: int) -> None:
        hidden, n_act = ck["architecture"]["hidden"], ck["architecture"]["n_actions"]
        T, wbits = ck["T"], ck["weight_bits"]
        qmax_w = 2 ** (wbits - 1) - 1
        span = f"outside the {wbits}-bit range {-qmax_w}..{qmax_w}"
        ro = f.get(ck["int_params"], "readout", "int_params.readout", dict)
        w = f.tensor(ro, "weight", "int_params.readout.weight", "int", (n_act, hidden[-1]))
        b = f.tensor(ro, "bias", "int_params.readout.bias", "int", (n_act,))
        f.within(w, "int_params.readout.weight", -qmax_w, qmax_w, span)
        f.within(b, "int_params.readout.bias", -qmax_w, qmax_w, span)
        bound = cls(weight=w, bias=b, T=T, weight_bits=wbits).current_bound()
        if bound > INT64_MAX:
            f.fail("int_params.readout", f"has a worst-case accumulator of {bound}, which overflows 64 bits "
                                         f"(T={T}, {wbits}-bit weights, fan-in {hidden[-1]})")

    @classmethod
    def from_checkpoint(cls, ck: dict, index: int, read) -> "IntegerReadout":
        ro = ck["int_params"]["readout"]
        return cls(weight=read(ro["weight"], np.int64), bias=read(ro["bias"], np.int64), T=ck["T"],
                   weight_bits=ck["weight_bits"])
