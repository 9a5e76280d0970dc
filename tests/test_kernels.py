"""The fast forms of the action entries (issue 21) equal the reference: spike counts passed
between layers instead of spike trains; on DSP cores the 16-bit packed multiply-accumulate
of the embedding layer (hsnn_smlad), here compiled in portable C on the host
(HSNN_DSP_PORTABLE); and the digit planes of wide layers (HSNN_SPLIT_WIDE, on Thumb-1
cores), so that every input and every trace field is compared in each form."""

import re
from dataclasses import replace
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import hypersnn_codegen
from hypersnn_codegen.backends.host_c import CompiledModel
from hypersnn_codegen.codegen.render import render, write_files
from hypersnn_codegen.evaluation.verify import Comparison, compare, edge_observations, random_observations
from hypersnn_codegen.model.layers import SpikingLinear
from hypersnn_codegen.model.reference import IntegerModel
from hypersnn_codegen.model.layers.paired import count_lists, list_arrays

from conftest import random_integer_model

ROOT = Path(__file__).resolve().parents[1]
PORTABLE_DSP = ("-DHSNN_DSP_PORTABLE",)
PLANES = ("-DHSNN_SPLIT_WIDE=1",)  # the digit planes of wide layers, as on a Cortex-M0+
FORMS = [(), PORTABLE_DSP, PLANES]


def _exact(model, flags, rng, n=3000) -> Comparison:
    compiled = CompiledModel(model, "k", extra_flags=flags)
    obs = np.concatenate([random_observations(model, rng, n), edge_observations(model, rng, 2000)])
    cmp = Comparison()
    compare(model, compiled, obs, cmp)
    return cmp


@pytest.mark.parametrize("path", ["lunarlander/snn8-T4.pt", "lunarlander/snn8-T2.pt", "lunarlander/snn8-hdc-T4.pt",
                                  "lunarlander/snn32-T4.pt", "lunarlander/snn32-T2.pt",
                                  "lunarlander/snn32-hdc-T4.pt", "acrobot/snn8.pt", "mountaincar/snn8-hdc.pt",
                                  "digits/snn8-hdc-T2.pt"])
@pytest.mark.parametrize("flags", FORMS, ids=["plain", "dsp", "planes"])
def test_shipped_models_are_exact_in_both_forms(path, flags):
    cmp = _exact(hypersnn_codegen.load(ROOT / "examples" / path), flags, np.random.default_rng(3))
    assert cmp.samples > 4000 and cmp.mismatches == 0, cmp.fields


@pytest.mark.parametrize("seed", range(24))
def test_random_models_are_exact_in_both_forms(seed):
    """Odd and even fan-ins, 1-3 hidden layers, T = 1..4, HDC and readout outputs, weights
    anywhere in their 8-bit range: the DSP path and the counts match the reference."""
    rng = np.random.default_rng(seed)
    model = random_integer_model(rng, T=int(rng.integers(1, 5)))
    for flags in FORMS:
        cmp = _exact(model, flags, np.random.default_rng(seed + 100), n=1500)
        assert cmp.mismatches == 0, (flags, cmp.fields)


@pytest.mark.parametrize("seed", range(8))
def test_wide_weights_in_digit_planes_are_exact(seed):
    """16- and 32-bit weights, spike-input layers up to 40 wide at T up to 4: their spike sums
    in 2-4 digit planes (HSNN_SPLIT_WIDE=1) and in plain 64-bit sums equal the reference."""
    rng = np.random.default_rng(seed)
    bits = (16, 32)[seed % 2]
    model = random_integer_model(rng, n_in=3, widths=[int(rng.integers(20, 41)), int(rng.integers(2, 9))],
                                 T=int(rng.integers(2, 5)), weight_bits=bits, output="readout")
    planes = [layer.paired.planes for layer in model.layers if getattr(layer, "paired", None) is not None]
    assert planes and max(planes) > 1, planes
    for flags in ((), PLANES):
        cmp = _exact(model, flags, np.random.default_rng(seed + 200), n=1500)
        assert cmp.mismatches == 0, (flags, cmp.fields)



@pytest.mark.parametrize("T", [2, 3, 4])
@pytest.mark.parametrize("output", ["readout", "hdc"])
def test_count_lists_of_wide_layers_are_exact(T, output):
    """The planes of 64-bit layers that read spike counts sort their inputs into one list
    per count bit (paired.count_lists), at every T that has a different layout, into both
    output kinds: exact with HSNN_SPLIT_WIDE=1, and the plain form beside them too."""
    rng = np.random.default_rng(10 * T + (output == "hdc"))
    model = random_integer_model(rng, n_in=3, widths=[int(rng.integers(24, 41)), int(rng.integers(16, 33))],
                                 T=T, weight_bits=32, output=output)
    header = render(model, "k")["k.h"]
    assert "n_bit1" in header.split("#ifdef HYPERSNN_ENABLE_TRACE")[0]
    for flags in ((), PLANES):
        cmp = _exact(model, flags, np.random.default_rng(T + 300), n=1500)
        assert cmp.samples > 2000 and cmp.mismatches == 0, (flags, cmp.fields)


@pytest.mark.parametrize("T", [2, 3, 4, 5, 7, 8, 15])
def test_count_lists_add_up_every_count_and_share_arrays_only_when_disjoint(T):
    """Horner over the lists, highest bit first, gives every count 1..T; two lists in one
    array never hold the same input; T = 2 needs one array, T = 4 two."""
    paired = SpikingLinear(weight=np.array([[2**31 - 1, -(2**31 - 1)]] * 2), bias=np.array([0, 0]),
                           threshold=np.array([1, 1]), T=T, input_kind="spikes", input_max=1,
                           weight_bits=32).paired
    lists = count_lists(paired, "int64_t", True, T)
    assert [l["bit"] for l in lists] == list(range(T.bit_length() - 1, -1, -1))
    for c in range(1, T + 1):
        total = 0
        for l in lists:
            total = 2 * total + (c >> l["bit"] & 1)
        assert total == c
    for a in range(list_arrays(lists)):
        shared = [l["bit"] for l in lists if l["array"] == a]
        assert len(shared) <= 2
        if len(shared) == 2:
            assert not any(c >> shared[0] & 1 and c >> shared[1] & 1 for c in range(1, T + 1))
    assert {2: 1, 4: 2}.get(T, list_arrays(lists)) == list_arrays(lists)
    assert count_lists(paired, "int64_t", False, T) is None  # spike trains: no counts
    assert count_lists(paired, "int32_t", True, T) is None  # 32-bit sums: the multiply form

def test_counts_are_passed_only_where_the_next_layer_reads_counts():
    """LunarLander snn8-hdc-T4: the embedding feeds an averaging IF layer (counts), which
    feeds the HDC layer (spike positions t * 64 + j: spike trains)."""
    header = render(hypersnn_codegen.load(ROOT / "examples/lunarlander/snn8-hdc-T4.pt"), "h")["h.h"]
    assert "HSNN_INLINE void h_l0(const int8_t xq[8], uint8_t s0[64])" in header
    assert "HSNN_INLINE void h_l1(const uint8_t s0[64], uint8_t s1[256])" in header
    traced = header.split("#ifdef HYPERSNN_ENABLE_TRACE")[1]
    assert "static inline void h_l0_traced(const int8_t xq[8], uint8_t s0[256], h_trace_t *tr)" in traced


def test_the_dsp_form_is_chosen_only_where_it_is_exact():
    layer = hypersnn_codegen.load(ROOT / "examples/lunarlander/snn8-T4.pt").layers[1]
    assert isinstance(layer, SpikingLinear) and layer.packed16 == 4
    w = layer.pack16()
    assert w.shape == (64, 4) and w.dtype == np.uint32
    lo = (w & 0xFFFF).astype(np.int64)
    lo[lo >= 32768] -= 65536
    assert lo.tolist() == layer.weight[:, 0::2].tolist()
    wide = SpikingLinear(weight=np.array([[40000, 1, 2]]), bias=np.array([0]), threshold=np.array([1]), T=1,
                         input_kind="integer", input_max=127, weight_bits=17)
    assert wide.packed16 is None  # a weight beyond 16 bits
    spikes = hypersnn_codegen.load(ROOT / "examples/lunarlander/snn8-T4.pt").layers[2]
    assert spikes.packed16 is None  # spike input: the paired lanes instead
    snn32 = hypersnn_codegen.load(ROOT / "examples/lunarlander/snn32-T4.pt").layers[1]
    assert snn32.packed16 is None  # 64-bit accumulator


@pytest.mark.parametrize("cpu, dsp", [("cortex-m4", True), ("cortex-m3", False), ("cortex-m0plus", False)])
def test_smlad_is_used_on_dsp_cores_only(cpu, dsp, tmp_path):
    cc = shutil.which("arm-none-eabi-gcc")
    if cc is None:
        pytest.fail("arm-none-eabi-gcc is required")
    write_files(render(hypersnn_codegen.load(ROOT / "examples/lunarlander/snn8-T4.pt"), "ll"), tmp_path)
    (tmp_path / "use.c").write_text('#include "ll.h"\nint use(const int8_t *x) { return ll_act_q(x); }\n')
    obj = tmp_path / "use.o"
    subprocess.run([cc, f"-mcpu={cpu}", "-mthumb", "-Os", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror",
                    "-c", str(tmp_path / "use.c"), "-o", str(obj)], check=True)
    asm = subprocess.run(["arm-none-eabi-objdump", "-d", str(obj)], capture_output=True, text=True, check=True).stdout
    assert bool(re.search(r"\bsmlad\b", asm)) == dsp
    if dsp:  # and HSNN_NO_DSP turns it off
        subprocess.run([cc, f"-mcpu={cpu}", "-mthumb", "-Os", "-DHSNN_NO_DSP", "-c", str(tmp_path / "use.c"),
                        "-o", str(obj)], check=True)
        asm = subprocess.run(["arm-none-eabi-objdump", "-d", str(obj)], capture_output=True, text=True).stdout
        assert not re.search(r"\bsmlad\b", asm)


def test_mcu_define_checks_and_measures_another_form():
    """`mcu --define HSNN_NO_DSP` builds, checks and measures the plain form on a DSP core:
    bit-exact too, more instructions than the SMLAD form, recorded as such."""
    from hypersnn_codegen.evaluation.on_target import run_mcu

    path = str(ROOT / "examples/acrobot/snn8.pt")
    dsp = run_mcu(path, "cortex-m4f", ["trace", "edge"], random_count=0)
    plain = run_mcu(path, "cortex-m4f", ["trace", "edge"], random_count=0, defines=["HSNN_NO_DSP"])
    assert dsp["mismatches"] == plain["mismatches"] == 0
    assert plain["defines"] == ["HSNN_NO_DSP"] and "defines" not in dsp
    assert plain["firmware_sha256"] != dsp["firmware_sha256"]
    assert plain["instructions_mean_q"] > dsp["instructions_mean_q"]


@pytest.mark.parametrize("bad", ["X;rm", "-O0", "A=B C", "1X"])
def test_mcu_define_refuses_anything_but_a_name_and_value(bad):
    r = subprocess.run([sys.executable, "-m", "hypersnn_codegen", "mcu", "examples/acrobot/snn8.pt", f"--define={bad}"],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) <= 2 and "NAME or NAME=VALUE" in r.stderr


def test_paired_tables_stay_within_their_bound():
    """A layer whose pairs or planes would exceed PairedWeights.MAX_TABLE_BYTES keeps its
    plain weights (two 256-wide 8-bit layers at T = 2: 256 KiB of planes did not fit the
    Cortex-M0+ board's flash), and the exact C still matches the reference there."""
    from hypersnn_codegen.model.layers.paired import PairedWeights

    rng = np.random.default_rng(7)

    def layer(n_in, n_out, T, bits):
        q = 2 ** (bits - 1) - 1
        return SpikingLinear(weight=rng.integers(-q, q + 1, (n_out, n_in)), bias=rng.integers(-q, q + 1, n_out),
                             threshold=rng.integers(1, 100, n_out), T=T, input_kind="spikes", input_max=1,
                             weight_bits=bits)

    wide = layer(300, 256, 2, 16)  # 16-bit weights: 4 planes, 600 KiB
    assert wide.paired is None
    kept = layer(256, 256, 1, 8).paired  # one plane: 128 KiB, exactly the bound
    assert kept is not None and kept.table_bytes(256) == PairedWeights.MAX_TABLE_BYTES
    assert layer(257, 256, 1, 8).paired is None
    model = random_integer_model(rng, n_in=3, widths=[8, 300, 256], T=2, weight_bits=16, output="readout")
    assert [getattr(l, "paired", None) is None for l in model.layers[2:4]] == [False, True]
    cmp = _exact(model, (), np.random.default_rng(8), n=300)
    assert cmp.mismatches == 0, cmp.fields


def _saturated(T: int, output: str, wide: int):
    """A model whose 250 first-layer neurons spike at every step (bias far above any input's
    pull, threshold 1) into a `wide` layer whose even neurons have the largest weight from
    every input (-128 once, so the offset is 128): each of their lanes gains T * span per
    input, the most it can. Their thresholds make them spike at every step, and a lane that
    lost a carry would not; the odd neurons never spike. Readout: class 0 weighs the even
    neurons by the largest weight, class 1 is a bias of 1, so class 0 wins only while the
    even neurons spike and its lane lost no carry."""
    rng = np.random.default_rng(40 + T)
    base = random_integer_model(rng, n_in=3, widths=[250, wide], n_classes=3, T=T, output=output)
    emb, layer = base.hidden
    emb = replace(emb, weight=rng.integers(-1, 2, emb.weight.shape), bias=np.full(emb.n_out, 10_000),
                  threshold=np.ones(emb.n_out, dtype=np.int64))
    w = np.zeros(layer.weight.shape, dtype=np.int64)
    w[0::2] = 127
    w[-1, -1] = -128  # an odd neuron
    current = layer.T * w.sum(axis=1)  # every input spiking at every step
    layer = replace(layer, weight=w, bias=np.zeros(layer.n_out, dtype=np.int64),
                    threshold=np.maximum(1, current // T))
    out = base.output
    if output == "readout":
        w = np.zeros(out.weight.shape, dtype=np.int64)
        w[0, 0::2], w[2] = 127, -128
        out = replace(out, weight=w, bias=np.array([0, 1, 0]))
    return IntegerModel(base.quantizer, [emb, layer], out, base.info)


@pytest.mark.parametrize("T,output,wide", [(2, "readout", 256), (4, "readout", 256), (4, "hdc", 200), (3, "readout", 100)])
def test_flushed_lanes_of_wide_layers_are_exact_at_their_bound(T, output, wide):
    """Wide 8-bit layers at T > 1, where a 16-bit lane would overflow, empty their lanes into
    32-bit sums every `flush` inputs (PairedWeights.flush), one word per neuron pair: digit
    planes of two 256-wide layers exceeded the table bound, so they kept plain weights and the
    spiking model grew faster than the int8 MLP (issue 21). Here every lane reaches its bound
    exactly at each flush: one input more per flush would carry into its neighbour (tried)."""
    model = _saturated(T, output, wide)
    paired = [l.paired for l in model.layers[2:] if getattr(l, "paired", None) is not None]
    assert len(paired) == 1 + (output == "readout") and all(p.planes == 1 and p.flush for p in paired), paired
    assert all(p.span * p.entry_max * (p.flush + 1) > 65535 >= p.lane_bound for p in paired)
    for flags in FORMS:
        cmp = _exact(model, flags, np.random.default_rng(T + 500), n=300)
        assert cmp.samples > 400 and cmp.mismatches == 0, (flags, cmp.fields)
