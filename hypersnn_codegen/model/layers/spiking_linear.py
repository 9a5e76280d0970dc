"""The spiking linear layer: fully connected integrate-and-fire neurons, integer weights."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from hypersnn_codegen.model.layers.base import INT, SPIKES, Layer, Slot, TraceField, WeightMatrix
from hypersnn_codegen.model.layers.cformat import c_hex32, c_int, c_list, c_rows
from hypersnn_codegen.model.layers.ctypes import (ACC_MAX, INT64_MAX, accumulator_ctype, ctype_bytes,
                                                  index_ctype, signed_ctype, unsigned_ctype)
from hypersnn_codegen.model.layers.fire import integrate_and_fire
from hypersnn_codegen.model.layers.ops import add_ops, int_op_prefix, op_counts_of
from hypersnn_codegen.model.layers.paired import (PairedWeights, count_lists, exact_matmul, list_arrays, live_first,
                                                  planes_variant, weight_sum_bound, weight_table_bytes)


@dataclass(frozen=True, eq=False)
class SpikingLinear(WeightMatrix, Layer):
    """A fully connected integrate-and-fire layer with integer weights and thresholds.

    input_kind "integer" (the embedding layer, Algorithm 1 step 3): the input is the
    quantized observation x; the constant current is I = W x + b and each neuron
    integrates I for T steps against its threshold theta.

    input_kind "spikes" (intermediate layers, Algorithm 2, "averaging IF"): the input is the
    previous layer's T spike vectors s_t. The average current V = (1/T) sum_t (W s_t + b) is
    kept integer by not dividing: A = sum_t W s_t + T b, integrated for T steps against
    T * theta. W s_t is a sum of the weights whose input spiked: additions only.

    The trace's "current" is I for the embedding layer and A for the others.
    """

    weight: np.ndarray  # int64 [n_out, n_in]
    bias: np.ndarray  # int64 [n_out]
    threshold: np.ndarray  # int64 [n_out], > 0
    T: int
    input_kind: str  # "integer" | "spikes"
    input_max: int  # largest |input| entering the layer (qmax of the input, or 1 for spikes)
    weight_bits: int

    kind: ClassVar[str] = "spiking linear"
    template: ClassVar[str] = "layers/spiking_linear.h.j2"
    gives: ClassVar[str] = SPIKES
    numbered: ClassVar[bool] = True
    computes_live_only: ClassVar[bool] = True

    @property
    def takes(self) -> str:  # type: ignore[override]
        return SPIKES if self.input_kind == "spikes" else INT

    @property
    def reads_counts(self) -> bool:  # type: ignore[override]
        """A spike-input layer sums its input over all T steps (A = W c + T b, c the counts)."""
        return self.input_kind == "spikes"

    @property
    def steps(self) -> int:
        """Input vectors summed into one current: T spike vectors, or the one integer input."""
        return self.T if self.input_kind == "spikes" else 1

    @property
    def step_threshold(self) -> np.ndarray:
        return self.threshold * self.steps

    def current(self, x: np.ndarray) -> np.ndarray:
        if self.input_kind == "integer":
            return exact_matmul(x, self.weight, self.current_bound()) + self.bias
        # x: spikes [N, T, n_in]; summing over t first is the same integer as summing
        # the per-step weight sums, which is what the C does.
        counts = x.astype(np.int64).sum(axis=-2)
        return exact_matmul(counts, self.weight, self.current_bound()) + self.T * self.bias

    @property
    def initial_current(self) -> np.ndarray:
        """What the accumulator starts from, a constant table in the C: b for the embedding
        layer, T * b for spike input (so no multiplication is left at run time)."""
        return self.bias * self.steps

    @property
    def initial_ctype(self) -> str:
        return signed_ctype(int(np.max(np.abs(self.initial_current), initial=0)))

    @property
    def op_prefix(self) -> str:
        return int_op_prefix(self.weight_bits)

    def forward(self, x: np.ndarray, tally: dict | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cur = self.current(x)
        n = cur.shape[0]
        if self.input_kind == "integer":
            # cur = b; cur += w * x: one MAC per weight
            add_ops(tally, f"{self.op_prefix}_mult", n * self.n_in * self.n_out)
        else:
            # cur = T b; cur += w for every input spike (numpy sums by matmul, which gives the
            # same integer): one addition per spike and fan-out
            add_ops(tally, f"{self.op_prefix}_add", np.count_nonzero(x) * self.n_out)
        spikes = integrate_and_fire(cur, self.step_threshold, self.T, tally, f"{self.op_prefix}_add")
        counts = spikes.sum(axis=-2, dtype=np.int64)
        return cur, spikes, counts

    # reference trace
    def trace_fields(self, number: int) -> list[TraceField]:
        return [TraceField(f"layer{number}_current", (self.n_out,), self.acc_ctype),
                TraceField(f"layer{number}_spikes", (self.T * self.n_out,), "uint8_t"),
                TraceField(f"layer{number}_counts", (self.n_out,), self.count_ctype)]

    def run(self, x, number, tally):
        cur, spikes, counts = self.forward(x, tally)
        return spikes, {f"layer{number}_current": cur,
                        f"layer{number}_spikes": spikes.reshape(spikes.shape[0], self.T * self.n_out),
                        f"layer{number}_counts": counts}

    def output_from_trace(self, tr, number):
        return tr[f"layer{number}_spikes"].reshape(-1, self.T, self.n_out)

    # cost model
    def worst_activity(self) -> dict:
        """Every neuron fires at every step (the paper's conservative count)."""
        return {"input_spikes": self.T * self.n_in if self.input_kind == "spikes" else 0,
                "resets": (self.T - 1) * self.n_out}

    def activity(self, x: np.ndarray, spikes: np.ndarray) -> dict:
        """Mean activity per inference of a batch: input spikes and membrane resets that are
        read (a reset at the last step is not performed)."""
        return {"input_spikes": float(np.count_nonzero(x)) / x.shape[0] if self.input_kind == "spikes" else 0,
                "resets": float(np.count_nonzero(spikes[:, :-1, :])) / spikes.shape[0]}

    def op_counts(self, activity: dict) -> dict[str, float]:
        k = self.op_prefix
        integrate = self.T * self.n_out + activity["resets"]  # u += cur every step; u -= theta on a read spike
        if self.input_kind == "integer":
            return op_counts_of(**{f"{k}_mult": self.n_in * self.n_out, f"{k}_add": integrate})
        return op_counts_of(**{f"{k}_add": activity["input_spikes"] * self.n_out + integrate})

    def input_spike_rate(self, activity: dict) -> float | None:
        if self.input_kind != "spikes":
            return None
        return activity["input_spikes"] / (self.T * self.n_in)

    @property
    def param_bytes(self) -> int:
        """Weights and biases at their bit width (Table 5 of the paper counts these)."""
        return self.weight_and_bias_bytes(self.weight_bits)

    @property
    def paired(self) -> PairedWeights | None:
        """The C accumulates the spikes of a spike-input layer two neurons per addition
        where the lanes provably cannot overflow (8-bit weights, T * n_in spikes at most, at
        most T from one input: its count)."""
        if self.input_kind != "spikes":
            return None
        return PairedWeights.of_spike_sums(self.weight, self.T, self.acc_ctype)

    @property
    def packed16(self) -> int | None:
        """The words per neuron of the 16-bit weight pairs the embedding layer multiplies by
        packed-input pairs on DSP cores (hsnn_smlad, two multiply-adds per instruction), or
        None where that is not exact: the weights and inputs must fit 16 bits and the
        accumulator must be 32 bits (every partial sum is within its bound)."""
        if self.input_kind != "integer" or self.acc_ctype != "int32_t":
            return None
        if int(np.max(np.abs(self.weight), initial=0)) > 32767 or self.input_max > 32767:
            return None
        return (self.n_in + 1) // 2

    @property
    def split16(self) -> bool:
        """The embedding layer of a 64-bit accumulator can take each input in 16-bit halves,
        x = hi 2^16 + lo (lo in 0..65535), summing W hi and W lo in 32 bits and joining
        them once per neuron: where every neuron's sum of |w| times 65535 fits 32 bits,
        which makes both sums exact. The C does so where HSNN_SPLIT_WIDE (Thumb-1, where a
        64-bit multiply is a library call)."""
        if self.input_kind != "integer" or self.acc_ctype != "int64_t" or self.input_max > 2**31 - 1:
            return False
        per_neuron = np.abs(self.weight).astype(object).sum(axis=1)
        return bool(per_neuron.size) and int(max(per_neuron)) * 65535 <= 2**31 - 1

    def pack16(self) -> np.ndarray:
        """[n_out, packed16] uint32: word [j][p] holds w[j][2p] (low half, two's complement)
        and w[j][2p + 1] (high half; 0 past the last input)."""
        w = np.zeros((self.n_out, 2 * self.packed16), dtype=np.int64)
        w[:, :self.n_in] = self.weight
        w &= 0xFFFF
        return (w[:, 0::2] | (w[:, 1::2] << 16)).astype(np.uint32)

    @property
    def table_bytes(self) -> int:
        """The constant tables the C holds: weights, initial currents, thresholds."""
        weights = weight_table_bytes(self.paired, self.acc_ctype, self.weight, self.weight_ctype)
        return weights + self.n_out * ctype_bytes(self.initial_ctype) + self.n_out * ctype_bytes(self.acc_ctype)

    # report
    def label(self) -> str:
        return f"SpikingLinear({self.n_in}, {self.n_out}, {self.input_kind} input)"

    def structure(self) -> str:
        return f"Fc({self.n_in},{self.n_out})"

    # Worst cases, from the actual integers: what the generator writes into the header.
    def current_bound(self) -> int:
        return weight_sum_bound(self.weight, self.bias, self.input_max, self.steps)

    def membrane_bound(self) -> int:
        # u after t steps lies within t * |current| plus one threshold of headroom (Python
        # integers: a hostile threshold times T must not wrap around in int64).
        return self.T * self.current_bound() + int(np.max(self.threshold, initial=0)) * self.steps

    @property
    def weight_ctype(self) -> str:
        return signed_ctype(int(np.max(np.abs(self.weight), initial=0)))

    @property
    def acc_ctype(self) -> str:
        return accumulator_ctype(self.membrane_bound(), "spiking layer")

    @property
    def count_ctype(self) -> str:
        """A neuron's spike count, 0..T (uint8_t for the checkpoint's T <= 64)."""
        return unsigned_ctype(self.T)

    # code generation
    def loop_bound(self) -> int:
        return self.T * self.n_out  # the spike positions t * width + j

    def active_columns(self) -> tuple[int, int] | None:
        return (self.T * self.n_in, self.n_in - 1) if self.input_kind == "spikes" else None

    def live_inputs(self, live_out: np.ndarray | None, n_in: int) -> np.ndarray | None:
        rows = self.weight if live_out is None else self.weight[live_out]
        return (rows != 0).any(axis=0)

    def c_output(self, number: int) -> str:
        return f"s{number}"

    def view(self, slot: Slot) -> dict:
        acc_max, suffix = ACC_MAX[self.acc_ctype]
        spike_input = self.input_kind == "spikes"
        live_out = slot.live_out
        order = live_first(live_out, self.n_out)
        paired = self.paired
        # packing the inputs costs about what SMLAD saves on one neuron: CartPole snn8-hdc,
        # one live neuron of 10, took 46 instead of 45 instructions (act_q, M4F) with it
        packed16 = self.packed16 if len(live_out or range(self.n_out)) >= 4 else None
        lists = count_lists(paired, self.acc_ctype, bool(slot.counts_in) and spike_input, self.T)
        # working memory beyond its output: the list of active input columns (each input once
        # where it reads counts, in the count lists where it has them, else each spike)
        listed = self.n_in if slot.counts_in else self.T * self.n_in
        scratch = [(slot.active_type, "active", listed * list_arrays(lists))] if spike_input else []
        plain = [(slot.active_type, "active", listed)] if lists else None
        return dict(
            kind="spiking", prefix=f"{slot.name}_l{slot.number}", index=slot.number,
            n_in=self.n_in, n_out=self.n_out, T=self.T, spike_input=spike_input,
            description=("spike input (Algorithm 2): A = sum_t W s_t + T b, integrate-and-fire "
                         "against T * theta" if spike_input else
                         "embedding (Algorithm 1): I = W xq + b, integrate-and-fire against theta"),
            wtype=self.weight_ctype, acc=self.acc_ctype, acc_max=acc_max, bound_suffix=suffix,
            counter=slot.counter, active_type=slot.active_type, count_type=self.count_ctype,
            out_index=index_ctype(self.n_out - 1), in_index=index_ctype(self.n_in - 1),
            current_bound=self.current_bound(), membrane_bound=self.membrane_bound(),
            weight=c_rows(self.weight), itype=self.initial_ctype,
            init=c_list([c_int(v) for v in self.initial_current]),
            threshold=c_list([c_int(v) for v in self.step_threshold]),
            input=slot.input, output=slot.output, live_out=live_out,
            counts_in=slot.counts_in, counts_out=slot.counts_out,
            live_in=slot.live_in if spike_input else None,
            paired=paired, order=order,
            packed16=packed16,
            variant=planes_variant(paired, self.acc_ctype, plain), count_lists=lists,
            split16=self.split16,
            weight16=c_rows(self.pack16(), fmt=c_hex32) if packed16 else None,
            paired_table=None if paired is None else c_rows(paired.pack(self.weight, order), fmt=c_hex32),
            live_words=paired.words_for(len(live_out)) if paired and live_out else None,
            order_list=c_list(order or []), live_list=c_list(live_out or []),
            live_in_list=c_list(slot.live_in or []),
            # its output: spike counts [n_out] in the action entries where the next layer reads
            # only those, the spikes [T * n_out] otherwise and in the trace entries
            buffer=(self.count_ctype, self.n_out) if slot.counts_out else ("uint8_t", self.T * self.n_out),
            trace_buffer=("uint8_t", self.T * self.n_out),
            scratch=scratch,
            trace_scratch=[(slot.active_type, "active", self.T * self.n_in)] if spike_input else [])

    # NIR (codegen/formats/nir.py builds the nodes from this plain data; model/ knows no nir)
    def nir_form(self, T: int) -> dict:
        """This layer in a NIR graph: Affine(W, b) then IF(r = 1, v_threshold = theta - 1/2,
        v_reset = 0). Our neuron spikes when its integer membrane u >= theta; for an integer
        u that is NIR's strict u > theta - 1/2. Per NIR step the Affine gives W x + b: the
        embedding layer's constant current; for spike input, the step's share W s_t + b of
        our averaged A = sum_t W s_t + T b (against T theta: the same ratio as theta per step).
        `largest` bounds every partial sum a simulator forms (the dtype must hold it exactly).
        `exact_up_to`: the largest T at which NIR's IF (reset to v_reset, step by step) gives
        our spikes: for a constant drive I, reset to 0 and subtraction agree for T <= 2 (the
        2nd step spikes iff I >= theta after a spike, iff 2I >= theta otherwise, either way),
        not at T = 3 (theta = 3, I = 2: 2 spikes by subtraction, 1 by reset to 0); a layer
        fed spikes integrates their average over all T steps, which a step does not have."""
        n = self.n_out
        return dict(nodes=[("affine", "Affine", dict(weight=self.weight, bias=self.bias)),
                           ("if", "IF", dict(r=np.ones(n), v_threshold=self.threshold - 0.5,
                                             v_reset=np.zeros(n)))],
                    edges=[("affine", "if")], inputs=["affine"], outputs=["if"],
                    largest=self.membrane_bound(), exact_up_to=2 if self.input_kind == "integer" else 1,
                    metadata=dict(kind="spiking linear", input=self.input_kind, threshold=self.threshold,
                                  rule="u starts at 0; " + (
                                      "u += W x_q + b each step; spike when u >= theta, then u -= theta"
                                      if self.input_kind == "integer" else
                                      "averaging IF: A = sum_t W s_t + T b over all T input steps; u += A "
                                      "each step; spike when u >= T theta, then u -= T theta")))

    # checkpoint: int_params.hidden[index] {"weight", "bias", "threshold"}
    @classmethod
    def check_checkpoint(cls, f, ck: dict, index: int) -> None:
        arch = ck["architecture"]
        widths = [arch["n_inputs"], *arch["hidden"]]
        T, wbits = ck["T"], ck["weight_bits"]
        qmax_w = 2 ** (wbits - 1) - 1
        span = f"outside the {wbits}-bit range {-qmax_w}..{qmax_w}"
        name = f"int_params.hidden[{index}]"
        layer = ck["int_params"]["hidden"][index]
        w = f.tensor(layer, "weight", f"{name}.weight", "int", (widths[index + 1], widths[index]))
        b = f.tensor(layer, "bias", f"{name}.bias", "int", (widths[index + 1],))
        th = f.tensor(layer, "threshold", f"{name}.threshold", "int", (widths[index + 1],))
        f.within(w, f"{name}.weight", -qmax_w, qmax_w, span)
        f.within(b, f"{name}.bias", -qmax_w, qmax_w, span)
        f.within(th, f"{name}.threshold", 1, INT64_MAX, "expected >= 1")
        # the exact worst case the generator will prove (Python integers: nothing wraps)
        bound = cls._of(ck, index, w, b, th).membrane_bound()
        if bound > INT64_MAX:
            f.fail(name, f"has a worst-case accumulator of {bound}, which overflows 64 bits (T={T}, "
                         f"{wbits}-bit weights, fan-in {widths[index]}, thresholds up to {int(th.max())})")

    @classmethod
    def from_checkpoint(cls, ck: dict, index: int, read) -> "SpikingLinear":
        layer = ck["int_params"]["hidden"][index]
        layer = cls._of(ck, index, read(layer["weight"], np.int64), read(layer["bias"], np.int64),
                        read(layer["threshold"], np.int64))
        _ = layer.acc_ctype  # refuse a network whose accumulators cannot be proven safe
        return layer

    @classmethod
    def _of(cls, ck: dict, index: int, weight, bias, threshold) -> "SpikingLinear":
        first = index == 0  # the embedding layer takes the quantized input, the others spikes
        return cls(weight=weight, bias=bias, threshold=threshold, T=ck["T"],
                   input_kind="integer" if first else "spikes",
                   input_max=2 ** (ck["input_bits"] - 1) - 1 if first else 1, weight_bits=ck["weight_bits"])
