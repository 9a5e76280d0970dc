"""The layer kinds of a HyperSNN model: one module per kind, registered in KINDS.

Each kind (a subclass of base.Layer) owns its parameters, its reference implementation
(`forward`, numpy, batched: this *is* the specification the generated C is tested against)
and trace, its op counts, its report description, its checkpoint fields and their checks,
and the view its one C template (`template`, under templates/c/) renders. The shared
arithmetic is in small modules beside them: ctypes (C type choice), ops (op tallies),
paired (paired weights, exact integer sums), fire (integrate-and-fire), bits (bit packing,
Hamming distance), cformat (C literals).

Integer arithmetic is done in int64 in numpy; the generator proves (from each kind's
bounds) that the C accumulator type it picks cannot overflow, so the two agree exactly.
"""

from __future__ import annotations

from hypersnn_codegen.model.layers.base import ACTION, FLOAT, INT, SPIKES, Layer, Slot, TraceField
from hypersnn_codegen.model.layers.bits import hamming_classify, pack_bits
from hypersnn_codegen.model.layers.ctypes import (INT32_MAX, INT64_MAX, accumulator_ctype, counter_ctype,
                                                  ctype_bytes, index_ctype, signed_ctype, unsigned_ctype)
from hypersnn_codegen.model.layers.fire import integrate_and_fire, spike_counts
from hypersnn_codegen.model.layers.float_linear import FloatLinear, float_argmax
from hypersnn_codegen.model.layers.hamming import HammingClassifier
from hypersnn_codegen.model.layers.input_quantizer import InputQuantizer, quantize_input
from hypersnn_codegen.model.layers.int8_dense import Int8Dense
from hypersnn_codegen.model.layers.int8_input import Int8Input
from hypersnn_codegen.model.layers.integer_readout import IntegerReadout
from hypersnn_codegen.model.layers.ops import OP_KINDS, int_op_prefix, op_counts_of
from hypersnn_codegen.model.layers.paired import PairedWeights
from hypersnn_codegen.model.layers.spiking_linear import SpikingLinear

# Every layer kind, once. A new kind is a module here, its template and its test file.
KINDS: tuple[type[Layer], ...] = (InputQuantizer, SpikingLinear, HammingClassifier, IntegerReadout, FloatLinear,
                                  Int8Input, Int8Dense)

__all__ = ["ACTION", "FLOAT", "INT", "SPIKES", "KINDS", "Layer", "Slot", "TraceField", "OP_KINDS",
           "INT32_MAX", "INT64_MAX", "FloatLinear", "HammingClassifier", "InputQuantizer", "Int8Dense", "Int8Input",
           "IntegerReadout",
           "PairedWeights", "SpikingLinear", "accumulator_ctype", "counter_ctype", "ctype_bytes",
           "float_argmax", "hamming_classify", "index_ctype", "int_op_prefix", "integrate_and_fire",
           "op_counts_of", "pack_bits", "quantize_input", "signed_ctype", "unsigned_ctype"]
