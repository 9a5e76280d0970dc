"""Integer weight sums shared by the spike-input kinds: exact matrix products, and the
paired-lane layout the C accumulates two neurons per 32-bit addition with."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from hypersnn_codegen.model.layers.ctypes import ACC_LIMIT, ctype_bytes


def exact_matmul(x: np.ndarray, w: np.ndarray, bound: int) -> np.ndarray:
    """x @ w.T in integers. Float64 BLAS is exact while every partial sum stays below 2^53
    (the layer's proven bound says so); otherwise numpy's int64 matmul."""
    if bound < 2**53:
        return (x.astype(np.float64) @ w.T.astype(np.float64)).astype(np.int64)
    return x.astype(np.int64) @ w.T


def weight_sum_bound(weight: np.ndarray, bias: np.ndarray, input_max: int, steps: int) -> int:
    """The largest |sum_i w_ji x_i + b_j| (times `steps` input vectors) over every input with
    |x_i| <= input_max, in Python integers (nothing wraps)."""
    w = np.abs(weight).astype(object)
    per = w.sum(axis=1) * input_max * steps + np.abs(bias).astype(object) * steps
    return int(max(per)) if per.size else 0


@dataclass(frozen=True)
class PairedWeights:
    """The C's layout for spike-driven accumulation two neurons per 32-bit addition.

    Each weight plus `offset` is not negative (u = w + offset <= span). With one plane, word
    [i][q] holds u for neurons 2q (low 16 bits) and 2q+1 (high 16 bits) of input i. Adding
    the words of input spikes (or the word times the input's spike count) sums each lane to
    sum(u) <= span * n for n spikes; with n <= max_terms and span * max_terms <= 65535 no
    carry crosses a lane, so the sums are exact and each current is its lane minus
    offset * n.

    Where span * max_terms > 65535 (wide layers, 32-bit weights) u is written in `planes`
    digits of `bits` bits each, u = sum_p d_p 2^(bits p), and word [i][q * planes + p]
    holds digit p of both neurons: each digit lane sums to at most (2^bits - 1) * max_terms
    <= 65535, and the current is sum_p lane_p 2^(bits p) - offset * n. The planes of a word
    are adjacent, so a block of words the C keeps in registers holds all planes of its
    neurons. Words (per plane) are padded (weight 0) to a multiple of `block`.

    Where one plane overflows but one input's share does not (8-bit weights in wide layers:
    span * entry_max <= 65535 / MIN_FLUSH, entry_max the spikes one list entry adds), the
    lanes are instead emptied into 32-bit sums every `flush` inputs (flush * entry_max * span
    <= 65535): one word per pair, not a word per digit. Two 256-wide layers at T = 4 took
    2 planes of 6 bits, 256 KiB, over MAX_TABLE_BYTES, so their plain weights, and the
    spiking model grew faster than the int8 MLP (bench_scaling.py, issue 21)."""

    offset: int
    span: int
    max_terms: int
    words: int
    block: int
    planes: int = 1
    bits: int = 16
    flush: int = 0  # inputs between emptying the lanes into 32-bit sums (0: never needed)
    entry_max: int = 1  # the most spikes one input adds (its count, up to T), where flush

    LANE_MAX: ClassVar[int] = 65535
    BLOCK: ClassVar[int] = 4  # words in registers at once (all planes together)
    MAX_PLANES: ClassVar[int] = 4  # a 32-bit weight span in 8-bit digits at most
    # Fewest inputs between flushes worth one plane: emptying a word costs about what 8 of
    # its additions do, while a second plane costs one more addition per input.
    MIN_FLUSH: ClassVar[int] = 8
    # The largest paired table a layer gets; beyond it the layer keeps its plain weights.
    # The pairs take 2 bytes per weight, the planes 4-16 (8-bit weights: 1 plain), which
    # pays in speed but not where the table no longer fits a part's flash: two 256-wide
    # 8-bit layers at T = 2 needed 256 KiB of planes (64 KiB plain), more than the
    # Cortex-M0+ board's flash, while the same layers' 128 KiB of pairs at T = 1 fit. At
    # 32 KiB those pairs went plain too, and the model took 196,089 instructions per
    # action on the M0+ instead of 90,808. Every shipped model's tables are within 32 KiB.
    MAX_TABLE_BYTES: ClassVar[int] = 128 * 1024

    @classmethod
    def of(cls, weight: np.ndarray, max_terms: int, acc_max: int | None = None,
           entry_max: int = 1) -> "PairedWeights | None":
        """The layout for a [n_out, n_in] weight matrix whose lanes sum at most max_terms
        spikes, at most entry_max of them from one input (its count), or None where no lane
        width is exact, where its table would exceed MAX_TABLE_BYTES, or (acc_max given)
        where the planes' recombination or the flushed sums, at most span * max_terms, or the
        offset's offset * max_terms would not fit the layer's accumulator."""
        if weight.size == 0 or max_terms < 1 or entry_max < 1:
            return None
        lo, hi = int(weight.min()), int(weight.max())
        offset = max(0, -lo)
        span = max(hi, 0) + offset
        flush = cls.LANE_MAX // (span * entry_max) if span else 0
        wide_max = min(acc_max or 2**31 - 1, 2**31 - 1)  # the 32-bit sums, read as the accumulator
        if span * max_terms <= cls.LANE_MAX:
            planes, bits, flush = 1, 16, 0
        elif flush >= cls.MIN_FLUSH and max(span, offset) * max_terms <= wide_max:
            planes, bits = 1, 16
        else:
            flush = 0
            bits = (cls.LANE_MAX // max_terms + 1).bit_length() - 1  # largest with (2^bits - 1) n <= 65535
            if bits < 1:
                return None
            planes = -(-span.bit_length() // bits)
            if planes > cls.MAX_PLANES:
                return None
            if acc_max is not None and max(span, offset) * max_terms > acc_max:
                return None
        pairs = (weight.shape[0] + 1) // 2
        block = min(max(1, cls.BLOCK // planes), pairs)
        paired = cls(offset, span, max_terms, -(-pairs // block) * block, block, planes, bits,
                     flush, entry_max if flush else 1)
        return paired if paired.table_bytes(weight.shape[1]) <= cls.MAX_TABLE_BYTES else None

    @classmethod
    def of_spike_sums(cls, weight: np.ndarray, T: int, acc_ctype: str) -> "PairedWeights | None":
        """The layout of a layer that sums T spike vectors (or their counts, up to T per input)
        into an acc_ctype accumulator: what the spiking layers and the readout use."""
        return cls.of(weight, T * weight.shape[1], ACC_LIMIT[acc_ctype], T)

    def pack(self, weight: np.ndarray, order: np.ndarray | None = None) -> np.ndarray:
        """[n_in, words * planes] uint32; lane k holds neuron order[k] (default: neuron k).
        The C puts the neurons the action depends on first, so its action entries add only
        their words."""
        n_out, n_in = weight.shape
        lanes = np.zeros((n_in, 2 * self.words), dtype=np.int64)
        lanes[:, :n_out] = (weight if order is None else weight[np.asarray(order)]).T
        lanes += self.offset  # the padding lanes too: they are subtracted like any other
        if self.planes == 1:
            return (lanes[:, 0::2] | (lanes[:, 1::2] << 16)).astype(np.uint32)
        mask = (1 << self.bits) - 1
        out = np.empty((n_in, self.words, self.planes), dtype=np.int64)
        for p in range(self.planes):
            d = (lanes >> (self.bits * p)) & mask
            out[:, :, p] = d[:, 0::2] | (d[:, 1::2] << 16)
        return out.reshape(n_in, self.words * self.planes).astype(np.uint32)

    @property
    def digit_max(self) -> int:
        return self.span if self.planes == 1 else (1 << self.bits) - 1

    @property
    def lane_bound(self) -> int:
        """The most a 16-bit lane holds before it is read (or emptied)."""
        return self.digit_max * (self.flush * self.entry_max if self.flush else self.max_terms)

    @property
    def row_words(self) -> int:
        """The words of one input's row: every plane of every word."""
        return self.words * self.planes

    def table_bytes(self, n_in: int) -> int:
        return n_in * self.row_words * 4

    def words_for(self, neurons: int) -> int:
        """The words (per plane), whole blocks, that hold the first `neurons` lanes."""
        pairs = (neurons + 1) // 2
        return -(-pairs // self.block) * self.block


def planes_variant(paired: PairedWeights | None, acc_ctype: str, scratch: list | None = None) -> dict | None:
    """With a 32-bit accumulator digit planes always pay (two neurons per multiply-add of a
    digit word). With a 64-bit one they pay only where the wide multiply-accumulate is dear:
    on a Cortex-M0+ (no 32 x 32 -> 64 instruction) LunarLander snn32-T4 took 188,429
    instructions per action in int64 and 76,761 in 8-bit planes; on a Cortex-M4 (SMLAL)
    26,146 and 31,968. So such a layer has both forms in its header, the planes where the
    runtime sets HSNN_SPLIT_WIDE (Thumb-1 cores), else its plain weights
    (render._with_variant). `scratch`: the plain form's working arrays, where they are
    smaller than the planes' (count_lists)."""
    if paired is None or paired.planes == 1 or acc_ctype == "int32_t":
        return None
    overrides = dict(paired=None, count_lists=None)
    if scratch is not None:
        overrides["scratch"] = scratch
    return dict(macro="HSNN_SPLIT_WIDE", overrides=overrides)


def weight_table_bytes(paired: PairedWeights | None, acc_ctype: str, weight: np.ndarray, weight_ctype: str) -> int:
    """The bytes of a spike-summing layer's weights as the flash holds them: its pairs, or,
    where its planes are only the Thumb-1 form (planes_variant) or it has none, its plain
    table (the larger of its two forms is not counted twice)."""
    if paired is not None and planes_variant(paired, acc_ctype) is None:
        return paired.table_bytes(weight.shape[1])
    return weight.size * ctype_bytes(weight_ctype)


def count_lists(paired: PairedWeights | None, acc_ctype: str, counts_in: bool, T: int) -> list[dict] | None:
    """Where the planes of a 64-bit layer read spike counts (Thumb-1 only, planes_variant),
    the lists the C sorts its active inputs into: one per bit k of a count 1..T, each
    list's words added without a multiply and the sums doubled between lists, highest bit
    first (Horner: sum c w = 2 sum_(bit 1) w + sum_(bit 0) w). Multiplying by the count kept
    the pointer, the count and four sums live at once, more than a Thumb-1 core's eight low
    registers: LunarLander snn32-T2 on a Cortex-M0+ took 61,646 instructions per action
    (80,272 at most), 50,022 (62,806) with the lists, and 41,024 (48,640) with each walk
    reading rows from a pointer to its block's column (set once per block, not recomputed
    from the table and the block index per input).

    Each list is {bit, base, back}: its entries in `active` from base, at the front, or at
    the back of its n_in entries (back): two lists whose counts never share an input (bits
    0 and 1 at T = 2; 1 and 2 at T = 4) share one n_in-entry array, so T = 2 needs no more
    memory than one list, T = 4 twice as much. None where the layer has no such form."""
    if not counts_in or planes_variant(paired, acc_ctype) is None:
        return None
    counts = [{c for c in range(1, T + 1) if c >> k & 1} for k in range(int(T).bit_length())]
    arrays: list[list[int]] = []  # the bits of each array (front, then back)
    lists = []
    for k in reversed(range(len(counts))):
        shared = next((a for a, ks in enumerate(arrays) if len(ks) == 1 and not counts[ks[0]] & counts[k]), None)
        if shared is None:
            arrays.append([k])
            lists.append(dict(bit=k, array=len(arrays) - 1, back=False))
        else:
            arrays[shared].append(k)
            lists.append(dict(bit=k, array=shared, back=True))
    return lists


def list_arrays(lists: list[dict] | None) -> int:
    """The n_in-entry arrays the count lists take (1 without lists)."""
    return 1 + max(l["array"] for l in lists) if lists else 1


def live_first(live: list[int] | None, n: int) -> list[int] | None:
    """The neurons in the order of the paired lanes: the live ones first (None: all live,
    in their own order)."""
    if live is None:
        return None
    chosen = set(live)  # once: a set per neuron made this quadratic (minutes at 65,536 neurons)
    return list(live) + [j for j in range(n) if j not in chosen]
