"""The layer kinds of a HyperSNN model, each described exactly once.

Every kind carries its parameters, its reference implementation (`forward`, numpy, batched:
this *is* the specification the generated C is tested against), the name of the one C
template that renders it, and the facts the code generator needs (C types, worst-case
accumulator bound). Operation counts for the cost report are derived from these same
objects, so they cannot drift from what the reference and the C do.

Integer arithmetic is done in int64 in numpy; the generator proves (from the bounds below)
that the C accumulator type it picks cannot overflow, so the two agree exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .errors import HypersnnError

INT32_MAX = 2**31 - 1
INT64_MAX = 2**63 - 1


def signed_ctype(max_abs: int) -> str:
    """Smallest C fixed-width signed type that holds [-max_abs, max_abs]."""
    for bits in (8, 16, 32, 64):
        if max_abs <= 2 ** (bits - 1) - 1:
            return f"int{bits}_t"
    raise HypersnnError(f"value bound {max_abs} does not fit a 64-bit integer")


def accumulator_ctype(bound: int, what: str) -> str:
    """int32_t where the proven bound allows it, int64_t otherwise, else refuse."""
    if bound <= INT32_MAX:
        return "int32_t"
    if bound <= INT64_MAX:
        return "int64_t"
    raise HypersnnError(f"{what}: worst-case accumulator {bound} overflows 64 bits")


# --------------------------------------------------------------------------- input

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
class InputQuantizer:
    """Observation -> signed `bits`-bit integers: floor(x * (2^(bits-1)-1) / range), clamped."""

    scale: np.ndarray  # float32 [n_inputs]; exactly the constants the C multiplies by
    bits: int

    template: ClassVar[str] = "quantize_input.h.j2"

    @property
    def n_inputs(self) -> int:
        return int(self.scale.shape[0])

    @property
    def qmax(self) -> int:
        return 2 ** (self.bits - 1) - 1

    @property
    def ctype(self) -> str:
        return signed_ctype(self.qmax)

    def forward(self, obs: np.ndarray) -> np.ndarray:
        return quantize_input(obs, self.scale, self.qmax)


# --------------------------------------------------------------------------- spiking

def _exact_matmul(x: np.ndarray, w: np.ndarray, bound: int) -> np.ndarray:
    """x @ w.T in integers. Float64 BLAS is exact while every partial sum stays below 2^53
    (the layer's proven bound says so); otherwise numpy's int64 matmul."""
    if bound < 2**53:
        return (x.astype(np.float64) @ w.T.astype(np.float64)).astype(np.int64)
    return x.astype(np.int64) @ w.T

def integrate_and_fire(drive: np.ndarray, threshold: np.ndarray, T: int) -> np.ndarray:
    """T steps of an integrate-and-fire neuron fed a constant integer drive.

    Membrane starts at 0; each step u += drive; if u >= threshold the neuron spikes and
    u -= threshold (reset by subtraction). Returns spikes [..., T, n] as uint8.
    The count equals clamp(floor(T * drive / threshold), 0, T): the clamp-and-quantize
    activation times T, which is why the SNN equals the quantized ANN exactly.
    """
    u = np.zeros_like(drive)
    spikes = np.empty(drive.shape[:-1] + (T, drive.shape[-1]), dtype=np.uint8)
    for t in range(T):
        u += drive
        fired = u >= threshold
        if t + 1 < T:  # the last reset is never read
            u -= fired * threshold
        spikes[..., t, :] = fired
    return spikes


@dataclass(frozen=True, eq=False)
class SpikingLinear:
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

    template: ClassVar[str] = "spiking_linear.h.j2"

    @property
    def n_in(self) -> int:
        return int(self.weight.shape[1])

    @property
    def n_out(self) -> int:
        return int(self.weight.shape[0])

    @property
    def step_threshold(self) -> np.ndarray:
        return self.threshold * (self.T if self.input_kind == "spikes" else 1)

    def current(self, x: np.ndarray) -> np.ndarray:
        if self.input_kind == "integer":
            return _exact_matmul(x, self.weight, self.current_bound()) + self.bias
        # x: spikes [N, T, n_in]; summing over t first is the same integer as summing
        # the per-step weight sums, which is what the C does.
        counts = x.astype(np.int64).sum(axis=-2)
        return _exact_matmul(counts, self.weight, self.current_bound()) + self.T * self.bias

    def forward(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cur = self.current(x)
        spikes = integrate_and_fire(cur, self.step_threshold, self.T)
        counts = spikes.sum(axis=-2, dtype=np.int64)
        return cur, spikes, counts

    # Worst cases, from the actual integers: what the generator writes into the header.
    def current_bound(self) -> int:
        w = np.abs(self.weight).astype(object)
        steps = self.T if self.input_kind == "spikes" else 1
        per_neuron = w.sum(axis=1) * self.input_max * steps + np.abs(self.bias).astype(object) * steps
        return int(max(per_neuron)) if per_neuron.size else 0

    def membrane_bound(self) -> int:
        # u after t steps lies within t * |current| plus one threshold of headroom.
        return self.T * self.current_bound() + int(np.max(self.step_threshold))

    @property
    def weight_ctype(self) -> str:
        return signed_ctype(max(int(np.max(np.abs(self.weight), initial=0)),
                                int(np.max(np.abs(self.bias), initial=0))))

    @property
    def acc_ctype(self) -> str:
        return accumulator_ctype(self.membrane_bound(), "spiking layer")


# --------------------------------------------------------------------------- outputs

def pack_bits(bits: np.ndarray) -> np.ndarray:
    """[..., K] of 0/1 -> [..., ceil(K/32)] uint32; bit k goes to word k // 32, bit k % 32."""
    k = bits.shape[-1]
    words = (k + 31) // 32
    padded = np.zeros(bits.shape[:-1] + (words * 32,), dtype=np.uint8)
    padded[..., :k] = bits
    packed = np.packbits(padded, axis=-1, bitorder="little")  # byte b holds bits 8b..8b+7
    return np.ascontiguousarray(packed).view("<u4").astype(np.uint32)


def hamming_classify(query: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hamming distance of each packed query [N, W] to each packed label [C, W]:
    popcount(query ^ label) summed over the words; the nearest label wins, ties going to
    the lowest class index. Returns (distances [N, C], action [N])."""
    dist = np.bitwise_count(query[:, None, :] ^ labels[None, :, :]).sum(axis=-1, dtype=np.int64)
    return dist, np.argmin(dist, axis=1).astype(np.int64)


@dataclass(frozen=True, eq=False)
class HammingClassifier:
    """The HDC output layer (Algorithm 3 labels, pruned).

    The query hypervector is the last spiking layer's spike train flattened (position
    p = t * width + j, dimension width * T). Only positions where the class labels differ
    (`mask`) are kept: position k of the pruned query is spike position `positions[k]`.
    Distance to class c = popcount(query ^ label_c) over the packed pruned words.
    """

    labels: np.ndarray  # uint8 [C, D], full (unpruned) binary class hypervectors
    mask: np.ndarray  # uint8 [D], 1 where the labels differ

    template: ClassVar[str] = "hamming_classify.h.j2"

    @property
    def n_classes(self) -> int:
        return int(self.labels.shape[0])

    @property
    def dimension(self) -> int:
        return int(self.labels.shape[1])

    @property
    def positions(self) -> np.ndarray:
        return np.flatnonzero(self.mask).astype(np.int64)

    @property
    def kept_bits(self) -> int:
        return int(self.positions.shape[0])

    @property
    def words(self) -> int:
        return (self.kept_bits + 31) // 32

    @property
    def pruned_labels(self) -> np.ndarray:
        return self.labels[:, self.positions]

    @property
    def packed_labels(self) -> np.ndarray:
        return pack_bits(self.pruned_labels)

    def forward(self, spikes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        flat = spikes.reshape(spikes.shape[0], -1)
        query = pack_bits(flat[:, self.positions])
        dist, action = hamming_classify(query, self.packed_labels)
        return query, dist, action


@dataclass(frozen=True, eq=False)
class IntegerReadout:
    """A non-spiking integer output layer for SNNs without HDC: A = sum_t W s_t + T b from
    the last spike trains; the action is the argmax of A, ties to the lowest index."""

    weight: np.ndarray  # int64 [C, n_in]
    bias: np.ndarray  # int64 [C]
    T: int
    weight_bits: int

    template: ClassVar[str] = "integer_readout.h.j2"

    @property
    def n_in(self) -> int:
        return int(self.weight.shape[1])

    @property
    def n_classes(self) -> int:
        return int(self.weight.shape[0])

    def forward(self, spikes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        counts = spikes.astype(np.int64).sum(axis=-2)
        acc = counts @ self.weight.T + self.T * self.bias
        return acc, np.argmax(acc, axis=1).astype(np.int64)

    def current_bound(self) -> int:
        w = np.abs(self.weight).astype(object)
        per = w.sum(axis=1) * self.T + np.abs(self.bias).astype(object) * self.T
        return int(max(per)) if per.size else 0

    @property
    def weight_ctype(self) -> str:
        return signed_ctype(max(int(np.max(np.abs(self.weight), initial=0)),
                                int(np.max(np.abs(self.bias), initial=0))))

    @property
    def acc_ctype(self) -> str:
        return accumulator_ctype(self.current_bound(), "readout layer")


# --------------------------------------------------------------------------- float

@dataclass(frozen=True, eq=False)
class FloatLinear:
    """FP32 fully connected layer for the float baselines: y = act(W x + b).

    The sum is specified in order, in float32, without fused multiply-add:
    acc = b; acc = acc + W[:, i] * x[i] for i = 0..n_in-1, so a C loop compiled without
    contraction produces the same bits. Activation: "relu", "cq" (clamp-and-quantize
    floor(clamp(y, 0, 1) * T) / T) or "none" (the Q-value output).
    """

    weight: np.ndarray  # float32 [n_out, n_in]
    bias: np.ndarray  # float32 [n_out]
    activation: str
    T: int = 1

    template: ClassVar[str] = "float_linear.h.j2"
    C_ACTIVATIONS: ClassVar[tuple[str, ...]] = ("relu", "none")  # what the template renders

    @property
    def n_in(self) -> int:
        return int(self.weight.shape[1])

    @property
    def n_out(self) -> int:
        return int(self.weight.shape[0])

    def pre_activation(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float32)
        acc = np.broadcast_to(self.bias, x.shape[:-1] + (self.n_out,)).astype(np.float32)
        with np.errstate(invalid="ignore", over="ignore"):
            for i in range(self.n_in):
                acc = acc + self.weight[:, i] * x[..., i:i + 1]
        return acc

    def forward(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = self.pre_activation(x)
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
