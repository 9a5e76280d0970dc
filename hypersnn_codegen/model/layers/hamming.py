"""The HDC output layer: nearest class hypervector by Hamming distance (Algorithm 3)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.model.layers.base import ACTION, SPIKES, Layer, Slot, TraceField
from hypersnn_codegen.model.layers.bits import hamming_classify, pack_bits
from hypersnn_codegen.model.layers.cformat import c_hex32, c_list, c_rows
from hypersnn_codegen.model.layers.ctypes import index_ctype
from hypersnn_codegen.model.layers.ops import add_ops, op_counts_of

HDC_MAX_DIMENSION = 65535  # what the checkpoint admits (the C's positions are uint16_t)


@dataclass(frozen=True, eq=False)
class HammingClassifier(Layer):
    """The HDC output layer (Algorithm 3 labels, pruned).

    The query hypervector is the last spiking layer's spike train flattened (position
    p = t * width + j, dimension width * T). Only positions where the class labels differ
    (`mask`) are kept: position k of the pruned query is spike position `positions[k]`.
    Distance to class c = popcount(query ^ label_c) over the packed pruned words.
    """

    labels: np.ndarray  # uint8 [C, D], full (unpruned) binary class hypervectors
    mask: np.ndarray  # uint8 [D], 1 where the labels differ

    kind: ClassVar[str] = "HDC Hamming classifier"
    template: ClassVar[str] = "layers/hamming_classify.h.j2"
    takes: ClassVar[str] = SPIKES
    gives: ClassVar[str] = ACTION
    checkpoint_output: ClassVar[str | None] = "hdc"

    @property
    def n_classes(self) -> int:
        return int(self.labels.shape[0])

    @property
    def width(self) -> int:
        return self.n_classes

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

    @property
    def complementary(self) -> bool:
        """Two classes whose pruned labels differ at every kept position: then
        d_1 = kept - d_0, and one XOR per kept bit gives both distances."""
        pl = self.pruned_labels
        return self.n_classes == 2 and bool(np.all(pl[0] != pl[1]))

    @property
    def xor_labels(self) -> int:
        """Class labels the query is XORed with: 1 if complementary, else every class."""
        return 1 if self.complementary else self.n_classes

    def forward(self, spikes: np.ndarray, tally: dict | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        flat = spikes.reshape(spikes.shape[0], self.dimension)  # not -1: a batch may be empty
        query = pack_bits(flat[:, self.positions])
        labels = self.packed_labels
        if self.complementary:
            d0, _ = hamming_classify(query, labels[:1])
            dist = np.concatenate([d0, self.kept_bits - d0], axis=1)
            action = np.argmin(dist, axis=1).astype(np.int64)
        else:
            dist, action = hamming_classify(query, labels)
        add_ops(tally, "xor", query.shape[0] * self.kept_bits * self.xor_labels)
        return query, dist, action

    def trace_fields(self, number: int) -> list[TraceField]:
        return [TraceField("query", (self.words,), "uint32_t"),
                TraceField("distances", (self.n_classes,), "uint32_t")]

    def run(self, x, number, tally):
        query, dist, action = self.forward(x, tally)
        return action, {"query": query, "distances": dist}

    def output_from_trace(self, tr, number):
        return tr["action"]

    def op_counts(self, activity: dict | None = None) -> dict[str, float]:
        return op_counts_of(xor=self.kept_bits * self.xor_labels)

    @property
    def param_bytes(self) -> int:
        """The pruned class hypervectors, each rounded up to whole bytes (as Table 5)."""
        return self.n_classes * ((self.kept_bits + 7) // 8)

    @property
    def table_bytes(self) -> int:
        """Positions (uint16) and the packed labels the C XORs with (uint32 words)."""
        return 2 * self.kept_bits + 4 * self.words * self.xor_labels

    def label(self) -> str:
        return f"HammingClassifier({self.kept_bits} of {self.dimension} bits, {self.n_classes} classes)"

    def structure(self) -> str:
        return f"HDC({self.kept_bits} of {self.dimension})"

    def live_inputs(self, live_out: np.ndarray | None, n_in: int) -> np.ndarray | None:
        """The spiking neurons with a kept position (position = t * width + neuron)."""
        live = np.zeros(n_in, dtype=bool)
        live[self.positions % n_in] = True
        return live

    def view(self, slot: Slot) -> dict:
        if self.dimension > 65535:
            raise HypersnnError("HDC query dimension above 65535 is not supported")
        return dict(prefix=f"{slot.name}_hdc", kept=self.kept_bits, dimension=self.dimension,
                    words=self.words, n_classes=self.n_classes, input=slot.input,
                    complementary=self.complementary, counter=slot.counter,
                    position_type=index_ctype(self.dimension - 1),
                    positions=c_list([str(int(p)) for p in self.positions]),
                    labels=c_rows(self.packed_labels[:self.xor_labels], fmt=c_hex32),
                    scratch=[("uint32_t", "query", self.words)])  # the packed query hypervector

    # NIR (codegen/formats/nir.py builds the nodes from this plain data)
    def nir_form(self, T: int) -> dict:
        """This layer in a NIR graph. Over the kept positions, the Hamming distance to label
        h_c is d_c = |s| + |h_c| - 2 h_c.s, so argmin d_c = argmax (2 h_c.s - |h_c|): an
        Affine(2H, -|h|) (zero weight at the pruned positions), then argmax, lowest index
        on a tie (as argmin d_c). Its score is |s| - d_c, an integer. The query is the
        spike train flattened, position t * width + j, but a NIR consumer gets one spike
        vector s_t per step: for T > 1 step t's slice of 2H reads s_t through a Delay of
        T - 1 - t steps, so at the last step the Output (the sum of the T branches) is the
        whole score; the Output is read at that step, not summed."""
        width = self.dimension // T
        kept = self.labels * self.mask  # 0 at a pruned position: it adds the same to every class
        weight = 2 * kept.astype(np.int64)
        bias = -kept.sum(axis=1, dtype=np.int64)
        meta = dict(kind="HDC Hamming classifier", read="at the last step (t = T - 1)", positions=self.positions,
                    labels=self.labels, rule="score_c = 2 h_c.s - |h_c| over the kept positions "
                    "(= |s| - Hamming distance d_c); action = argmax score, ties to the lowest index")
        form = dict(exact_up_to=None, largest=2 * self.dimension, metadata=meta)
        if T == 1:
            return dict(nodes=[("hdc", "Affine", dict(weight=weight, bias=bias))], edges=[],
                        inputs=["hdc"], outputs=["hdc"], **form)
        nodes, edges, inputs, outputs = [], [], [], []
        for t in range(T):
            w = weight[:, t * width:(t + 1) * width]
            step = ("hdc_t%d" % t, "Affine", dict(weight=w, bias=bias if t == 0 else np.zeros_like(bias)))
            if t < T - 1:  # s_t is T - 1 - t steps old at the last step
                nodes.append(("hdc_t%d_delay" % t, "Delay", dict(delay=np.full(width, T - 1 - t))))
                edges.append(("hdc_t%d_delay" % t, step[0]))
                inputs.append("hdc_t%d_delay" % t)
            else:
                inputs.append(step[0])
            nodes.append(step)
            outputs.append(step[0])
        return dict(nodes=nodes, edges=edges, inputs=inputs, outputs=outputs, **form)

    # checkpoint: hdc {"labels", "mask"}
    @classmethod
    def check_checkpoint(cls, f, ck: dict, index: int) -> None:
        hidden, n_act = ck["architecture"]["hidden"], ck["architecture"]["n_actions"]
        hdc = f.get(ck, "hdc", "hdc", dict)
        dim = hidden[-1] * ck["T"]
        if dim > HDC_MAX_DIMENSION:
            f.fail("hdc.labels", f"have dimension {dim} (architecture.hidden[-1] * T); the C supports "
                                 f"at most {HDC_MAX_DIMENSION}")
        labels = f.tensor(hdc, "labels", "hdc.labels", "int", (n_act, dim))
        mask = f.tensor(hdc, "mask", "hdc.mask", "int", (dim,))
        f.within(labels, "hdc.labels", 0, 1, "expected only 0 and 1")
        f.within(mask, "hdc.mask", 0, 1, "expected only 0 and 1")
        if not mask.any():
            f.fail("hdc.mask", "keeps no position: every class label is the same")

    @classmethod
    def from_checkpoint(cls, ck: dict, index: int, read) -> "HammingClassifier":
        return cls(labels=read(ck["hdc"]["labels"], np.uint8), mask=read(ck["hdc"]["mask"], np.uint8))
