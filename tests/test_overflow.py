"""The overflow proof: every accumulator's worst case is computed from the actual integers,
written into the header as a comment and a compile-time check, and decides the C type.
Adversarial models drive the accumulators to their proven bounds; the C must still equal
the reference (integer overflow in C is undefined behaviour, so a wrong proof would show
as a mismatch or a sanitizer report)."""

import re
import subprocess

import numpy as np
import pytest

from hypersnn_codegen.codegen.render import render
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.model.layers import INT32_MAX, INT64_MAX, IntegerReadout, SpikingLinear, accumulator_ctype
from hypersnn_codegen.backends.host_c import CompiledModel
from hypersnn_codegen.evaluation.verify import Comparison, compare, edge_observations

from conftest import random_integer_model


def _extreme_observations(n: int, rng) -> np.ndarray:
    """Every input at +-qmax after scaling (+-inf, +-FLT_MAX, 1e30), in every sign pattern."""
    signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * n)).reshape(n, -1).T
    big = np.concatenate([signs * np.float32(np.inf), signs * np.finfo(np.float32).max, signs * 1e30])
    return np.concatenate([big, rng.normal(0, 1e6, (500, n))]).astype(np.float32)


def _maximal(model, sign_pattern, rng):
    """The model with every weight and bias at the largest magnitude its bits allow."""
    hidden = []
    for i, layer in enumerate(model.hidden):
        q = 2 ** (layer.weight_bits - 1) - 1
        steps = 1 if i == 0 else layer.T
        fan = layer.n_in * layer.input_max + 1
        # as the converter does: the largest weights whose worst case fits in 2^62
        lim = min(q, 2**62 // (fan * steps * layer.T * 2))
        w = np.where(sign_pattern(layer.weight.shape, rng), lim, -lim).astype(np.int64)
        b = np.full(layer.n_out, lim, dtype=np.int64)
        th = np.full(layer.n_out, max(1, int(np.abs(w).sum(axis=1).max()) * layer.input_max), dtype=np.int64)
        hidden.append(SpikingLinear(weight=w, bias=b, threshold=th, T=layer.T, input_kind=layer.input_kind,
                                    input_max=layer.input_max, weight_bits=layer.weight_bits))
    out = model.output
    if isinstance(out, IntegerReadout):
        q = 2 ** (out.weight_bits - 1) - 1
        out = IntegerReadout(weight=np.full_like(out.weight, q), bias=np.full_like(out.bias, -q), T=out.T,
                             weight_bits=out.weight_bits)
    return type(model)(model.quantizer, hidden, out, model.info)


@pytest.mark.parametrize("bits", [8, 16, 32])
@pytest.mark.parametrize("pattern", ["positive", "negative", "mixed"])
def test_maximal_weights_reach_their_bounds_and_stay_exact(bits, pattern, gcc):
    rng = np.random.default_rng(bits)
    signs = {"positive": lambda s, r: np.ones(s, bool), "negative": lambda s, r: np.zeros(s, bool),
             "mixed": lambda s, r: r.random(s) < 0.5}[pattern]
    base = random_integer_model(rng, n_in=3, widths=[7, 6], n_classes=3, T=4, input_bits=bits, weight_bits=bits,
                                output="readout")
    model = _maximal(base, signs, rng)
    obs = _extreme_observations(3, rng)
    tr = model.trace_batch(obs)
    for i, layer in enumerate(model.hidden):
        reached = int(np.abs(tr[f"layer{i}_current"]).max())
        assert reached <= layer.current_bound()
        if pattern != "mixed":  # every input at its extreme: the worst case itself
            assert reached == layer.current_bound() or i > 0
    header = render(model, f"maximal{bits}")[f"maximal{bits}.h"]
    for i, layer in enumerate(model.hidden):
        assert f"|membrane| <= {layer.membrane_bound()}" in header
        assert f"typedef char maximal{bits}_l{i}_acc_fits[({layer.membrane_bound()}" in header
    if bits == 32:
        assert any(layer.acc_ctype == "int64_t" for layer in model.hidden)
    compiled = CompiledModel(model, f"maximal{bits}{pattern}")
    cmp = Comparison()
    compare(model, compiled, obs, cmp)
    compare(model, compiled, edge_observations(model, rng, combos=500), cmp)
    assert cmp.mismatches == 0, cmp.fields


def _layer_with_bound(bound: int) -> SpikingLinear:
    """A 8-bit-input layer whose proven membrane bound is exactly `bound`."""
    w = np.array([[2**20, -(2**20)]], dtype=np.int64)
    current = int(np.abs(w).sum()) * 127 + 1  # bias 1
    theta = bound - current
    assert theta >= 1
    return SpikingLinear(weight=w, bias=np.array([1]), threshold=np.array([theta]), T=1, input_kind="integer",
                         input_max=127, weight_bits=32)


def test_accumulator_type_switches_exactly_at_the_int32_limit(gcc):
    """A bound of INT32_MAX still fits int32_t; one more needs int64_t. Both headers compile
    (their compile-time checks hold) and equal the reference at the extremes."""
    assert accumulator_ctype(INT32_MAX, "x") == "int32_t"
    assert accumulator_ctype(INT32_MAX + 1, "x") == "int64_t"
    assert accumulator_ctype(INT64_MAX, "x") == "int64_t"
    with pytest.raises(HypersnnError, match="overflows 64 bits"):
        accumulator_ctype(INT64_MAX + 1, "spiking layer")
    rng = np.random.default_rng(0)
    for bound, ctype in ((INT32_MAX, "int32_t"), (INT32_MAX + 1, "int64_t")):
        base = random_integer_model(rng, n_in=2, widths=[1], n_classes=2, T=1, input_bits=8, weight_bits=32,
                                    output="readout")
        layer = _layer_with_bound(bound)
        assert layer.membrane_bound() == bound and layer.acc_ctype == ctype
        model = type(base)(base.quantizer, [layer], base.output, base.info)
        header = render(model, "edge32")["edge32.h"]
        assert re.search(rf"so {ctype} cannot overflow", header)
        compiled = CompiledModel(model, f"edge{ctype}")
        cmp = Comparison()
        compare(model, compiled, _extreme_observations(2, rng), cmp)
        assert cmp.mismatches == 0, cmp.fields


def test_a_wrong_bound_fails_to_compile(tmp_path, gcc):
    """The header's compile-time check is real: a header whose proven bound exceeds its
    accumulator type does not compile."""
    rng = np.random.default_rng(1)
    model = random_integer_model(rng, n_in=2, widths=[3], n_classes=2, T=2, output="readout")
    header = render(model, "lie")["lie.h"]
    lie = re.sub(r"(typedef char lie_l0_acc_fits\[\()\d+", r"\g<1>4294967296", header)
    assert lie != header
    (tmp_path / "lie.h").write_text(lie)
    (tmp_path / "hypersnn_runtime.h").write_text(render(model, "lie")["hypersnn_runtime.h"])
    (tmp_path / "t.c").write_text('#include "lie.h"\nint f(const float *o) { return lie_act(o); }\n')
    r = subprocess.run([gcc, "-std=c99", "-c", "-I", str(tmp_path), str(tmp_path / "t.c"), "-o",
                        str(tmp_path / "t.o")], capture_output=True, text=True)
    assert r.returncode != 0 and "acc_fits" in r.stderr
