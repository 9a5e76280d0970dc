"""The mlp-int8 layer kinds (model/layers/int8_input.py, int8_dense.py): their arithmetic
against hand-computed cases and against the published formulas (gemmlowp's, written out
below with Python integers), the post-training quantized model (training/quantize_int8.py)
against its FP32 source, the checkpoint checks against hostile files, and the generated C
against the reference."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.model.layers import float_argmax, op_counts_of
from hypersnn_codegen.model.layers import int8_dense as dense
from hypersnn_codegen.model.layers import int8_input as inp
from hypersnn_codegen.model.layers.int8_dense import INT32_MAX, INT32_MIN
from hypersnn_codegen.training import quantize_int8 as ptq

ROOT = Path(__file__).resolve().parent.parent


def gemmlowp_high_mul(a: int, b: int) -> int:
    """gemmlowp's SaturatingRoundingDoublingHighMul as written: a nudge of 2^30 or 1 - 2^30
    by the product's sign, then C++ division (truncation toward zero) by 2^31."""
    if a == b == INT32_MIN:
        return INT32_MAX
    ab = a * b
    n = ab + ((1 << 30) if ab >= 0 else 1 - (1 << 30))
    return abs(n) // 2**31 * (1 if n >= 0 else -1)


def gemmlowp_divide_by_pot(x: int, e: int) -> int:
    mask = (1 << e) - 1
    return (x >> e) + ((x & mask) > (mask >> 1) + (x < 0))


def _int32s(rng, n):
    edges = [INT32_MIN, INT32_MIN + 1, -(1 << 30), -1, 0, 1, 1 << 30, INT32_MAX - 1, INT32_MAX]
    return np.concatenate([edges, rng.integers(INT32_MIN, INT32_MAX, n, endpoint=True)]).astype(np.int64)


# --------------------------------------------------------------------------- fixed point

def test_high_mul_hand_cases():
    cases = {  # (a, b): round(a * b / 2^31), ties toward +infinity
        (3, 1 << 30): 2,  # 1.5
        (-3, 1 << 30): -1,  # -1.5
        (1, 1 << 30): 1,  # 0.5
        (-1, 1 << 30): 0,  # -0.5
        (-1, (1 << 30) + 1): -1,  # just below -0.5
        (INT32_MIN, INT32_MIN): INT32_MAX,  # 2^31 saturates
        (INT32_MAX, INT32_MAX): 2**31 - 2,
        (INT32_MIN, INT32_MAX): -(2**31) + 1,
        (INT32_MIN, 1 << 30): -(1 << 30),
    }
    a, b = np.array(list(cases)).T
    assert dense.saturating_rounding_doubling_high_mul(a, b).tolist() == list(cases.values())


def test_high_mul_equals_gemmlowp_formula():
    rng = np.random.default_rng(1)
    a, b = _int32s(rng, 20000), _int32s(rng, 20000)[::-1]
    a, b = np.concatenate([a, a[:9], a[:9]]), np.concatenate([b, [INT32_MIN] * 9, a[:9]])
    got = dense.saturating_rounding_doubling_high_mul(a, b)
    assert got.tolist() == [gemmlowp_high_mul(int(x), int(y)) for x, y in zip(a, b)]


def test_rounding_divide_by_pot_hand_cases():
    cases = {  # (x, exponent): round(x / 2^exponent), ties away from zero
        (5, 1): 3, (-5, 1): -3, (4, 1): 2, (-4, 1): -2, (6, 2): 2, (-6, 2): -2, (5, 2): 1, (-5, 2): -1,
        (7, 0): 7, (-7, 0): -7, (INT32_MIN, 0): INT32_MIN,
        (1 << 30, 31): 1, ((1 << 30) - 1, 31): 0, (-(1 << 30), 31): -1, (-(1 << 30) + 1, 31): 0,
        (INT32_MAX, 31): 1, (INT32_MIN, 31): -1, (-1, 31): 0,
    }
    x, e = np.array(list(cases)).T
    assert dense.rounding_divide_by_pot(x, e).tolist() == list(cases.values())
    with pytest.raises(HypersnnError, match="0..31"):
        dense.rounding_divide_by_pot(1, 32)


def test_rounding_divide_by_pot_equals_gemmlowp_formula():
    rng = np.random.default_rng(2)
    x = _int32s(rng, 5000)
    for e in (0, 1, 7, 30, 31):
        assert dense.rounding_divide_by_pot(x, e).tolist() == [gemmlowp_divide_by_pot(int(v), e) for v in x]


def test_multiply_by_quantized_multiplier_rounds_twice():
    # 0.25 = 2^30 * 2^(-1 - 31): 5 * 0.25 = 1.25 is 2.5 -> 3 after the high mul, then
    # 3 / 2 = 1.5 -> 2 (the single-rounding build would give 1); -5: -2.5 -> -2, -1 -> -1
    m, s = ptq.quantize_multiplier(0.25)
    assert (m, s) == (1 << 30, -1)
    assert dense.multiply_by_quantized_multiplier([5, -5, 4, -4, 0], m, s).tolist() == [2, -1, 1, -1, 0]
    # a left shift: 3 * 2.0
    m, s = ptq.quantize_multiplier(2.0)
    assert (m, s) == (1 << 30, 2)
    assert dense.multiply_by_quantized_multiplier([3, -3], m, s).tolist() == [6, -6]
    # per channel: one multiplier and shift per column
    ms = [ptq.quantize_multiplier(r) for r in (0.5, 0.001)]
    out = dense.multiply_by_quantized_multiplier([[1000, 1000]], [m for m, _ in ms], [s for _, s in ms])
    assert out.tolist() == [[500, 1]]


def test_multiply_by_quantized_multiplier_refuses_outside_its_domain():
    with pytest.raises(HypersnnError, match="leaves int32"):
        dense.multiply_by_quantized_multiplier(1 << 29, 1 << 30, 2)
    with pytest.raises(HypersnnError, match="shift outside"):
        dense.multiply_by_quantized_multiplier(1, 1 << 30, 31)
    with pytest.raises(HypersnnError, match="shift outside"):
        dense.multiply_by_quantized_multiplier(1, 1 << 30, -32)


def test_quantize_multiplier_near_powers_of_two():
    assert ptq.quantize_multiplier(0.0) == (0, 0)
    assert ptq.quantize_multiplier(0.5) == (1 << 30, 0)
    assert ptq.quantize_multiplier(1.0) == (1 << 30, 1)
    assert ptq.quantize_multiplier(2.0**-31) == (1 << 30, -30)
    assert ptq.quantize_multiplier(2.0**-32) == (1 << 30, -31)
    assert ptq.quantize_multiplier(2.0**-33) == (0, 0)  # shift -32 flushes to zero
    # just below a power of two the mantissa rounds up to 2^31: halved, shift + 1
    assert ptq.quantize_multiplier(1 - 2.0**-40) == (1 << 30, 1)
    assert ptq.quantize_multiplier(0.5 - 2.0**-40) == (1 << 30, 0)
    # just above 0.5: q * 2^31 = 2^30 + 0.25 rounds down, 2^30 + 0.5 rounds away from zero
    assert ptq.quantize_multiplier(0.5 + 2.0**-33) == (1 << 30, 0)
    assert ptq.quantize_multiplier(0.5 + 2.0**-32) == ((1 << 30) + 1, 0)
    assert ptq.quantize_multiplier(-0.5 - 2.0**-32) == (-(1 << 30) - 1, 0)
    assert ptq.quantize_multiplier(1 - 2.0**-31) == (INT32_MAX, 0)
    for bad in (math.inf, -math.inf, math.nan):
        with pytest.raises(HypersnnError, match="not a finite"):
            ptq.quantize_multiplier(bad)


def test_quantize_multiplier_represents_its_real():
    rng = np.random.default_rng(3)
    for real in np.exp(rng.uniform(math.log(2.0**-31), math.log(2.0**29), 2000)):
        m, s = ptq.quantize_multiplier(real)
        assert 1 << 30 <= m <= INT32_MAX
        assert abs(m * 2.0 ** (s - 31) - real) <= real * 2.0**-31


# --------------------------------------------------------------------------- quantization

def test_quantize_input_rounds_half_away_and_defines_non_finite():
    x = np.array([0.5, -0.5, 2.5, -2.5, 1.4999, -1.4999, 127.5, -128.5, 1e30, -1e30,
                  math.inf, -math.inf, math.nan])
    assert inp.quantize_int8(x, 1.0, 0).tolist() == [1, -1, 3, -3, 1, -1, 127, -128, 127, -128, 127, -128, 0]
    # the zero point is added after rounding, NaN reads as the real value 0 (the zero point)
    assert inp.quantize_int8(x, 1.0, -5).tolist() == [-4, -6, -2, -8, -4, -6, 123, -128, 127, -128, 127, -128, -5]
    # per input: scale and zero point broadcast over the last axis
    assert inp.quantize_int8([[1.0, 1.0]], [0.5, 0.25], [0, 10]).tolist() == [[2, 14]]


def test_quantize_input_is_float32():
    # x is rounded to float32 first (1.5 - 2^-30 is 1.5 there: rounds to 2), and x / scale
    # is one float32 division
    assert inp.quantize_int8(1.5 - 2.0**-30, 1.0, 0).tolist() == 2
    x, s = np.float32(0.3), np.float32(0.1)
    assert inp.quantize_int8(x, s, 0).tolist() == int(inp.round_half_away(np.float32(x / s)))


def test_choose_quantization_params():
    s, z = ptq.choose_quantization_params(0.0, 6.0)  # a ReLU output
    assert (s, z) == (np.float32(6.0 / 255), -128)
    assert ptq.choose_quantization_params(-1.0, 1.0)[1] == -1  # -0.5 rounds away from zero
    assert ptq.choose_quantization_params(-2.0, 0.0)[1] == 127
    assert ptq.choose_quantization_params(1.0, 2.0) == ptq.choose_quantization_params(0.0, 2.0)  # 0 is kept
    with pytest.raises(HypersnnError, match="no scale"):
        ptq.choose_quantization_params(0.0, 0.0)
    # the real 0 is exactly representable: it quantizes to the zero point
    for lo, hi in ((-1.2, 0.6), (-0.07, 0.07), (-3.0, 17.0)):
        s, z = ptq.choose_quantization_params(lo, hi)
        assert inp.quantize_int8(0.0, s, z).tolist() == z


def test_weights_and_biases():
    w = np.array([[0.5, -1.0, 0.25], [0.01, 0.02, -0.04]])
    per_tensor = ptq.quantize_weights(w, ptq.symmetric_weight_scale(1.0))
    assert per_tensor.tolist() == [[64, -127, 32], [1, 3, -5]]  # 63.5 -> 64, 1.27 -> 1, 2.54 -> 3
    scales = [ptq.symmetric_weight_scale(m) for m in np.abs(w).max(axis=1)]
    assert ptq.quantize_weights(w, scales).tolist() == [[64, -127, 32], [32, 64, -127]]  # 31.75, 63.5
    assert ptq.quantize_bias([1.0, -1.0, 1e30], 0.4).tolist() == [3, -3, INT32_MAX]  # 2.5 -> 3


def test_argmax_ties_to_lowest_index():
    assert float_argmax(np.array([[3, 3, 1], [1, 5, 5], [-128, -128, -128], [0, -1, 127]])).tolist() == [0, 1, 0, 2]


# --------------------------------------------------------------------------- layers

def _dense(weight, bias, zin, real, zout, relu):
    ms = [ptq.quantize_multiplier(r) for r in real]
    return dense.Int8Dense(weight=np.array(weight, np.int64), bias=np.array(bias, np.int64),
                        input_zero_point=np.array(zin, np.int64),
                        multiplier=np.array([m for m, _ in ms], np.int64),
                        shift=np.array([s for _, s in ms], np.int64), output_zero_point=zout, relu=relu)


def test_dense_hand_computed():
    x = np.array([[5, 7], [-128, 127]])
    plain = _dense([[1, -2], [3, 4]], [10, -100], [-1, 2], [0.5, 0.25], 0, relu=False)
    plain.check()
    acc, y = plain.forward(x)
    # acc = b + w . (x - z): [10 + 6 - 10, -100 + 18 + 20], [10 - 127 - 250, -100 - 381 + 500]
    assert acc.tolist() == [[6, -62], [-367, 19]]
    # x 0.5 is the high mul alone (-183.5 -> -183: ties toward +inf, then -128 saturates);
    # x 0.25 rounds twice (-62: -31, then -15.5 -> -16 away from zero; 19: 9.5 -> 10, then 5)
    assert y.tolist() == [[3, -16], [-128, 5]]
    relu = _dense([[1, -2], [3, 4]], [10, -100], [-1, 2], [0.5, 0.25], 0, relu=True)
    assert relu.forward(x)[1].tolist() == [[3, 0], [0, 5]]  # clamped at the zero point
    shifted = _dense([[1, -2], [3, 4]], [10, -100], [-1, 2], [0.5, 0.25], -100, relu=True)
    assert shifted.forward(x)[1].tolist() == [[-97, -100], [-100, -95]]
    saturated = _dense([[1, -2], [3, 4]], [10, -100], [-1, 2], [0.5, 0.25], 120, relu=False)
    assert saturated.forward(x)[1].tolist() == [[123, 104], [-63, 125]]  # -183 + 120; 5 + 120
    # x = 0: acc = [10 + 1 + 4, -100 + 3 - 8] = [15, -105]; 7.5 -> 8, -52.5 -> -52 -> -26
    assert plain.forward(np.array([[0, 0]]))[1].tolist() == [[8, -26]]
    assert plain.op_counts() == op_counts_of(int8_mult=4, int32_mult=2, int32_add=4)


def test_accumulator_bound_is_the_extreme_over_every_int8_input():
    rng = np.random.default_rng(4)
    w = rng.integers(-127, 128, (3, 3))
    layer = _dense(w, [5, -7, 0], [-128, 0, 127], [0.01] * 3, 0, relu=False)
    corners = np.array(np.meshgrid(*[[-128, 127]] * 3)).reshape(3, -1).T
    acc, _ = layer.forward(corners)
    lo, hi = layer.accumulator_range()
    assert acc.min(axis=0).tolist() == lo.tolist() and acc.max(axis=0).tolist() == hi.tolist()
    assert layer.accumulator_bound() == int(np.abs(acc).max())


def test_check_refuses_an_accumulator_outside_int32():
    ok = _dense([[127, 127]], [INT32_MAX - 2 * 127 * 255], [-128, -128], [0.001], 0, relu=False)
    ok.check()
    over = _dense([[127, 127]], [INT32_MAX - 2 * 127 * 255 + 1], [-128, -128], [0.001], 0, relu=False)
    with pytest.raises(HypersnnError, match="outside int32"):
        over.check()
    shifted = _dense([[127, 127]], [0], [0, 0], [2.0**20], 0, relu=False)  # left shift 21
    with pytest.raises(HypersnnError, match="left shift 21"):
        shifted.check()
    with pytest.raises(HypersnnError, match="weight holds"):
        _dense([[-128, 0]], [0], [0, 0], [0.5], 0, relu=False).check()
    with pytest.raises(HypersnnError, match="shift holds"):
        _dense([[1, 0]], [0], [0, 0], [2.0**31], 0, relu=False).check()


# --------------------------------------------------------------------------- the quantized model

@pytest.fixture(scope="module")
def cartpole():
    from hypersnn_codegen.model.checkpoint import build_model, read
    from hypersnn_codegen.training.quantize_int8 import calibration_observations, quantize

    ck = read(ROOT / "examples" / "cartpole" / "mlp-fp32.pt")
    obs = calibration_observations(ck, episodes=5)
    return ck, build_model(ck), obs, quantize(ck, obs)


def test_quantized_model_agrees_with_fp32_on_random_inputs(cartpole):
    _, fp32, obs, model = cartpole
    x = np.random.default_rng(5).uniform(obs.min(axis=0), obs.max(axis=0), (20000, obs.shape[1]))
    agree = (model.act_batch(x) == fp32.act_batch(x.astype(np.float32))).mean()
    assert agree >= 0.97, agree
    # far outside the calibrated ranges the input saturates: still an action for every input
    wild = np.array([[math.nan] * 4, [math.inf] * 4, [-math.inf] * 4, [1e38] * 4])
    assert set(model.act_batch(wild).tolist()) <= {0, 1}


def test_quantization_is_deterministic(cartpole):
    from hypersnn_codegen.training.quantize_int8 import calibration_observations, quantize

    ck, _, obs, model = cartpole
    again = quantize(ck, calibration_observations(ck, episodes=5))
    assert np.array_equal(again.layers[0].scale, model.layers[0].scale)
    assert np.array_equal(again.layers[0].zero_point, model.layers[0].zero_point)
    for a, b in zip(again.layers[1:], model.layers[1:]):
        for f in ("weight", "bias", "input_zero_point", "multiplier", "shift"):
            assert np.array_equal(getattr(a, f), getattr(b, f))
        assert a.output_zero_point == b.output_zero_point


def test_quantize_refuses_another_configuration(cartpole):
    from hypersnn_codegen.training.quantize_int8 import quantize

    ck, _, obs, _ = cartpole
    with pytest.raises(HypersnnError, match="mlp-fp32"):
        quantize({**ck, "config": "snn8"}, obs)


# --------------------------------------------------------------------------- a C version

C_ARITHMETIC = r"""
#include <math.h>
#include <stdint.h>
#include <stdio.h>

static int32_t high_mul(int32_t a, int32_t b) {
    if (a == INT32_MIN && b == INT32_MIN) return INT32_MAX;
    return (int32_t)(((int64_t)a * b + ((int64_t)1 << 30)) >> 31);
}
static int32_t divide_pot(int32_t x, int e) {
    const int32_t mask = (int32_t)(((int64_t)1 << e) - 1); /* not (1 << 31) in int */
    return (x >> e) + ((x & mask) > (mask >> 1) + (x < 0));
}
static int32_t requantize(int32_t x, int32_t m, int s) {
    return divide_pot(high_mul(x * ((int32_t)1 << (s > 0 ? s : 0)), m), s > 0 ? 0 : -s);
}
static int32_t quantize(float x, float scale, int32_t zp) {
    float t = x / scale;
    int32_t q;
    if (t != t) return zp;
    if (t > 256.0f) t = 256.0f;
    if (t < -256.0f) t = -256.0f;
    q = (int32_t)roundf(t) + zp;
    return q < -128 ? -128 : (q > 127 ? 127 : q);
}
static float from_bits(uint32_t u) { union { uint32_t u; float f; } v; v.u = u; return v.f; }

int main(void) {
    char op;
    long a, b, c;
    while (scanf(" %c %ld %ld %ld", &op, &a, &b, &c) == 4) {
        int32_t r = 0;
        if (op == 'h') r = high_mul((int32_t)a, (int32_t)b);
        if (op == 'd') r = divide_pot((int32_t)a, (int)b);
        if (op == 'r') r = requantize((int32_t)a, (int32_t)b, (int)c);
        if (op == 'q') r = quantize(from_bits((uint32_t)a), from_bits((uint32_t)b), (int32_t)c);
        printf("%ld\n", (long)r);
    }
    return 0;
}
"""


def test_a_c_version_computes_the_same_integers(gcc, tmp_path):
    """The formulas written in C99 (int32/int64 arithmetic, roundf) give the reference's
    integers: what the mlp-int8 template will have to compute."""
    import subprocess

    (tmp_path / "a.c").write_text(C_ARITHMETIC)
    exe = tmp_path / "a.out"
    subprocess.run([gcc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-ffp-contract=off",
                    str(tmp_path / "a.c"), "-o", str(exe), "-lm"], check=True)
    rng = np.random.default_rng(6)
    a, b = _int32s(rng, 3000), _int32s(rng, 3000)[::-1]
    e = rng.integers(0, 32, a.size)
    # requantization inside its domain: a positive multiplier, x * 2^left within int32
    m = rng.integers(1 << 30, INT32_MAX, a.size, endpoint=True)
    s = rng.integers(-31, 31, a.size)
    x = np.clip(a >> np.maximum(s, 0), INT32_MIN >> np.maximum(s, 0), INT32_MAX >> np.maximum(s, 0))
    f = np.concatenate([rng.normal(0, 50, 3000), rng.integers(-300, 300, 1000) + 0.5,
                        [math.nan, math.inf, -math.inf, 1e38, -1e38, 0.0, -0.0, 1e-40]]).astype(np.float32)
    fs = np.exp(rng.uniform(-8, 2, f.size)).astype(np.float32)
    fz = rng.integers(-128, 128, f.size)
    lines = ([f"h {p} {q} 0" for p, q in zip(a, b)] + [f"d {p} {q} 0" for p, q in zip(a, e)]
             + [f"r {p} {q} {t}" for p, q, t in zip(x, m, s)]
             + [f"q {p} {q} {z}" for p, q, z in zip(f.view(np.uint32), fs.view(np.uint32), fz)])
    out = subprocess.run([str(exe)], input="\n".join(lines), capture_output=True, text=True, check=True)
    got = np.array(out.stdout.split(), dtype=np.int64)
    want = np.concatenate([dense.saturating_rounding_doubling_high_mul(a, b), dense.rounding_divide_by_pot(a, e),
                           dense.multiply_by_quantized_multiplier(x, m, s), inp.quantize_int8(f, fs, fz)])
    assert got.size == want.size and np.array_equal(got, want)


# --------------------------------------------------------------------------- the kinds in a model

SHIPPED = {task: ROOT / "examples" / task / "mlp-int8.pt" for task in ("cartpole", "acrobot", "mountaincar",
                                                                        "lunarlander")}


def _random_model(rng, widths, per_channel_zero=False):
    """An int8 model of random integers within the checked ranges: small weights and shifts
    so that check() holds, zero points anywhere in int8."""
    from hypersnn_codegen.model.reference import model_of

    n_in = widths[0]
    first = inp.Int8Input(scale=np.exp(rng.uniform(-6, 2, n_in)).astype(np.float32),
                          zero_point=rng.integers(-128, 128, n_in))
    layers, zin = [], first.zero_point
    for k, (a, b) in enumerate(zip(widths[:-1], widths[1:])):
        last = k == len(widths) - 2
        ms = [ptq.quantize_multiplier(r) for r in np.exp(rng.uniform(-14, 1, b))]
        layer = dense.Int8Dense(weight=rng.integers(-127, 128, (b, a)), bias=rng.integers(-50000, 50000, b),
                                input_zero_point=np.asarray(zin, np.int64).copy(),
                                multiplier=np.array([m for m, _ in ms]), shift=np.array([s for _, s in ms]),
                                output_zero_point=int(rng.integers(-128, 128)), relu=not last)
        layer.check()
        layers.append(layer)
        zin = np.full(b, layer.output_zero_point)
    return model_of([first, *layers], {"task": "CartPole-v1", "config": "mlp-int8"})


def _edge_observations(rng, n_in, n=4000):
    x = rng.normal(0, 20, (n, n_in)).astype(np.float32)
    specials = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, 1e38, -1e38, 3.4e38, 1e-45, 0.5, -0.5, 2.5],
                        dtype=np.float32)
    x[: n // 4] = rng.choice(specials, (n // 4, n_in))
    return x


def test_model_trace_is_the_layers_in_order():
    model = _random_model(np.random.default_rng(7), [3, 5, 4])
    x = _edge_observations(np.random.default_rng(8), 3, 200)
    tr = model.trace_batch(x)
    assert [f.name for f in model.trace_fields()] == ["input", "input_q", "layer0_acc", "layer0_out",
                                                      "layer1_acc", "layer1_out", "action"]
    q = inp.quantize_int8(x, model.layers[0].scale, model.layers[0].zero_point)
    acc0, y0 = model.layers[1].forward(q)
    acc1, y1 = model.layers[2].forward(y0)
    assert np.array_equal(tr["input_q"], q) and np.array_equal(tr["layer0_acc"], acc0)
    assert np.array_equal(tr["layer1_out"], y1) and np.array_equal(tr["action"], np.argmax(y1, axis=1))
    assert y0.min() >= model.layers[1].output_zero_point  # ReLU: the clamp at the zero point
    assert not model.integer_entry  # int8 with zero points: the float entry only


def test_op_counts_equal_the_tally_of_forward():
    model = _random_model(np.random.default_rng(9), [4, 6, 3])
    x = _edge_observations(np.random.default_rng(10), 4, 37)
    tally = [dict() for _ in model.layers]
    tr = model.trace_batch(x, tally)
    for layer, counted, act in zip(model.layers, tally, model.activity(tr)):
        formula = layer.op_counts(act)
        assert {k: v * 37 for k, v in formula.items() if v} == counted, layer.label()
    assert model.layers[0].op_counts() == op_counts_of(fp32_mult=4, int32_add=4)
    assert model.layers[1].op_counts() == op_counts_of(int8_mult=24, int32_mult=6, int32_add=12)
    assert model.layers[1].param_bytes == 24 + 4 * 6 + 5 * 6


def test_folded_bias_gives_the_same_accumulators():
    layer = _random_model(np.random.default_rng(11), [5, 3]).layers[1]
    x = np.random.default_rng(12).integers(-128, 128, (500, 5))
    assert np.array_equal(layer.folded_bias() + x @ layer.weight.T, layer.forward(x)[0])


# --------------------------------------------------------------------------- the checkpoint

def _shipped(task="cartpole") -> dict:
    import torch

    return torch.load(SHIPPED[task], weights_only=True)


def _cli_error(tmp_path, ck, *fields):
    """Save ck in tmp_path; `export` must refuse it in one line naming every one of fields,
    exit 2, and write nothing."""
    import torch

    from conftest import run_cli

    path = tmp_path / "bad.pt"
    torch.save(ck, path)
    r = run_cli("export", path, "--out", tmp_path / "out")
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
    for field in fields:
        assert field in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()
    return r.stderr


def test_shipped_checkpoints_load_as_int8_models():
    import hypersnn_codegen

    for path in SHIPPED.values():
        model = hypersnn_codegen.load(path)
        assert [type(layer).__name__ for layer in model.layers] == ["Int8Input"] + ["Int8Dense"] * (
            len(model.layers) - 1)
        assert hypersnn_codegen.load(path, precision="float").layers[0].kind == "float linear"


def _bad_cases():
    import torch

    L0 = "int8_params.layers[0]"

    def put(path_keys, value):
        def mutate(ck):
            node = ck
            for k in path_keys[:-1]:
                node = node[k]
            node[path_keys[-1]] = value(node[path_keys[-1]]) if callable(value) else value
        return mutate

    w = ("int8_params", "layers", 0, "weight")
    return [
        ("float weight", put(w, lambda t: t.to(torch.float32)), [f"{L0}.weight", "expected an integer tensor"]),
        ("weight -128", put(w, lambda t: torch.full_like(t, -128)), [f"{L0}.weight", "-127..127"]),
        ("weight shape", put(w, lambda t: t[:, :1].contiguous()), [f"{L0}.weight", "shape"]),
        ("huge weight", put(w, lambda t: torch.zeros((t.shape[0], 10**6), dtype=torch.int8)),
         ["int8_params.layers[0].weight"]),
        ("multiplier below 2^30", put(("int8_params", "layers", 0, "multiplier"),
                                      lambda t: torch.full_like(t, 2**30 - 1)), [f"{L0}.multiplier", "2^30"]),
        ("negative multiplier", put(("int8_params", "layers", 1, "multiplier"), lambda t: -t),
         ["int8_params.layers[1].multiplier"]),
        ("shift 31", put(("int8_params", "layers", 0, "shift"), lambda t: torch.full_like(t, 31)),
         [f"{L0}.shift", "-31..30"]),
        ("shift -32", put(("int8_params", "layers", 1, "shift"), lambda t: torch.full_like(t, -32)),
         ["int8_params.layers[1].shift"]),
        ("left shift overflows", put(("int8_params", "layers", 0, "shift"), lambda t: torch.full_like(t, 30)),
         [L0, "outside int32"]),
        ("bias beyond int32", put(("int8_params", "layers", 0, "bias"),
                                  lambda t: torch.full(t.shape, 2**31, dtype=torch.int64)), [f"{L0}.bias", "int32"]),
        # every value in range, the sum not: 127s against the input zero point -128 on top of a
        # bias near INT32_MAX reach beyond int32 for some int8 input
        ("accumulator beyond int32", lambda ck: (
            put(w, lambda t: torch.full_like(t, 127))(ck),
            put(("int8_params", "input", "zero_point"), lambda t: torch.full_like(t, -128))(ck),
            put(("int8_params", "layers", 0, "bias"), lambda t: torch.full_like(t, 2**31 - 1000))(ck)),
         [L0, "outside int32"]),
        ("output zero point 128", put(("int8_params", "layers", 0, "output_zero_point"), 128),
         [f"{L0}.output_zero_point", "-128..127"]),
        ("output zero point text", put(("int8_params", "layers", 0, "output_zero_point"), "0"),
         [f"{L0}.output_zero_point", "expected int"]),
        ("input zero point -129", put(("int8_params", "input", "zero_point"), lambda t: torch.full(
            t.shape, -129, dtype=torch.int64)), ["int8_params.input.zero_point", "-128..127"]),
        ("input scale 0", put(("int8_params", "input", "scale"), lambda t: torch.zeros_like(t)),
         ["int8_params.input.scale", "expected > 0"]),
        ("input scale NaN", put(("int8_params", "input", "scale"), lambda t: torch.full_like(t, float("nan"))),
         ["int8_params.input.scale", "NaN"]),
        ("input scale int", put(("int8_params", "input", "scale"), lambda t: torch.ones(t.shape, dtype=torch.int32)),
         ["int8_params.input.scale", "expected a float tensor"]),
        ("layer missing", put(("int8_params", "layers"), lambda layers: layers[:1]),
         ["int8_params.layers", "has 1 layers"]),
        ("no int8 block", put(("int8_params",), None), ["int8_params", "expected dict"]),
        ("wrong output", put(("architecture", "output"), "linear"), ["architecture.output", "mlp-int8"]),
    ]


@pytest.mark.parametrize("case", _bad_cases(), ids=lambda c: c[0])
def test_hostile_int8_checkpoint_is_one_line(tmp_path, case):
    _, mutate, fields = case
    ck = _shipped()
    mutate(ck)
    _cli_error(tmp_path, ck, *fields)


# --------------------------------------------------------------------------- the command

def test_quantize_refuses_other_configurations_and_bad_options_in_one_line(tmp_path):
    from conftest import run_cli

    out = tmp_path / "q.pt"
    for args, words in (((ROOT / "examples/cartpole/snn8.pt",), "mlp-fp32"),
                        ((ROOT / "examples/cartpole/mlp-fp32.pt", "--calibration-episodes", "0"), "1..10000"),
                        ((tmp_path / "missing.pt",), "missing.pt"),
                        ((ROOT / "examples/digits/mlp-fp32.pt",), "classifier")):
        r = run_cli("quantize", *args, "--out", out)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert words in r.stderr and "Traceback" not in r.stderr
        assert not out.exists()


def test_quantize_command_gives_the_shipped_model(tmp_path):
    """The shipped CartPole model is what the command writes, and it records its source."""
    import torch

    from conftest import run_cli

    out = tmp_path / "q.pt"
    r = run_cli("quantize", ROOT / "examples/cartpole/mlp-fp32.pt", "--out", out)
    assert r.returncode == 0, r.stderr
    a, b = torch.load(out, weights_only=True), _shipped()
    for la, lb in zip(a["int8_params"]["layers"], b["int8_params"]["layers"]):
        assert all(torch.equal(la[k], lb[k]) for k in ("weight", "bias", "multiplier", "shift"))
        assert la["output_zero_point"] == lb["output_zero_point"]
    meta = a["metadata"]
    import hashlib

    assert meta["source"]["sha256"] == hashlib.sha256((ROOT / "examples/cartpole/mlp-fp32.pt").read_bytes()).hexdigest()
    assert meta["quantization"] == {"per_channel": False, "calibration_episodes": 100, "calibration_seed": 0}
    assert meta["eval_reward_mean"] == 2000.0 and meta["eval_episodes"] == 100
    assert meta["stages"][-1]["name"] == "int8"


# --------------------------------------------------------------------------- the C

def _tie_observations(model, rng, n=2000):
    """Inputs exactly at the rounding ties of the int8 input step ((k + 0.5) * scale: where
    round half away from zero and the clamp at +-256 decide), and NaN, +-inf, huge and
    subnormal values, mixed per input."""
    first = model.layers[0]
    k = rng.integers(-300, 300, (n, first.n_inputs)).astype(np.float64)
    x = ((k + 0.5) * first.scale.astype(np.float64)).astype(np.float32)
    specials = np.array([np.nan, np.inf, -np.inf, 3.4e38, -3.4e38, 1e-45, -1e-45, 0.0, -0.0], np.float32)
    mask = rng.random(x.shape) < 0.2
    x[mask] = rng.choice(specials, int(mask.sum()))
    return x


def _c_equals_reference(model, name, rng, n=20000):
    from hypersnn_codegen.backends.host_c import CompiledModel
    from hypersnn_codegen.evaluation.verify import Comparison, compare, edge_observations, random_observations

    compiled = CompiledModel(model, name)
    cmp = Comparison()
    for obs in (_tie_observations(model, rng), _edge_observations(rng, model.n_inputs),
                edge_observations(model, rng, combos=2000), random_observations(model, rng, n)):
        compare(model, compiled, obs, cmp)
    assert cmp.samples > 0 and cmp.mismatches == 0, (cmp.fields, cmp.first)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_int8_models_c_equals_reference(seed, gcc):
    rng = np.random.default_rng(100 + seed)
    widths = [[3, 5, 4], [6, 16, 8, 3], [2, 2]][seed]
    model = _random_model(rng, widths)
    model.info["input_range"] = [1.0] * widths[0]  # for verify's float-model edge values
    _c_equals_reference(model, f"rnd{seed}", rng)


def test_extreme_requantization_c_equals_reference(gcc):
    """Shifts at both ends (-31: the 64-bit mask) and small right shifts whose halves are
    common (the rounding away from zero of negative ties), left shifts, multipliers at 2^30,
    2^31 - 1 and 0, input zero points at -128 and 127."""
    from hypersnn_codegen.model.reference import model_of

    rng = np.random.default_rng(5)
    first = inp.Int8Input(scale=np.array([0.01, 1.0, 100.0], np.float32), zero_point=np.array([-128, 0, 127]))
    w = rng.integers(-127, 128, (6, 3))
    hidden = dense.Int8Dense(weight=w, bias=np.array([0, 1, -1, 1000, -1000, 7]),
                             input_zero_point=first.zero_point,
                             multiplier=np.array([2**30, 2**31 - 1, 0, 2**30 + 12345, 2**31 - 1, 2**30]),
                             shift=np.array([-31, -1, 0, -2, 1, 10]), output_zero_point=-128, relu=True)
    hidden.check()
    out = dense.Int8Dense(weight=rng.integers(-127, 128, (3, 6)), bias=np.array([5, -5, 0]),
                          input_zero_point=np.full(6, -128), multiplier=np.array([2**31 - 1, 2**30, 2**30]),
                          shift=np.array([-1, -31, -6]), output_zero_point=0, relu=False)
    out.check()
    model = model_of([first, hidden, out], {"task": "CartPole-v1", "config": "mlp-int8",
                                            "input_range": [1.0, 1.0, 1.0]})
    _c_equals_reference(model, "extreme", rng)


@pytest.mark.parametrize("task", sorted(SHIPPED))
def test_shipped_int8_models_verify(task, gcc):
    """`hypersnn-codegen verify` on the shipped model (fewer episodes and inputs than its
    defaults): closed loop, random and edge inputs, 0 mismatches; and the tie inputs."""
    import hypersnn_codegen
    from hypersnn_codegen.evaluation.verify import verify

    result = verify(str(SHIPPED[task]), episodes=3, max_steps=300, seed=0, random_inputs=20000, progress=False,
                    log=lambda *_: None)
    assert result["steps"] > 0
    assert result["mismatches"] == result["random_mismatches"] == result["edge_mismatches"] == 0
    _c_equals_reference(hypersnn_codegen.load(SHIPPED[task]), "shipped", np.random.default_rng(3), n=2000)


def test_header_compiles_strictly_with_both_compilers_and_as_cpp(tmp_path):
    import shutil
    import subprocess

    import hypersnn_codegen
    from hypersnn_codegen.codegen.render import render, write_files

    write_files(render(hypersnn_codegen.load(SHIPPED["lunarlander"]), "ll8"), tmp_path)
    (tmp_path / "a.c").write_text('#define HYPERSNN_ENABLE_TRACE\n#include "ll8.h"\n'
                                  "int f(const float *o) { ll8_trace_t t; return ll8_act(o) + ll8_trace(o, &t); }\n")
    (tmp_path / "b.cpp").write_text('#include "ll8.h"\nint g(const float *o) { return ll8_act(o); }\n')
    for cc, src, std in (("gcc", "a.c", "-std=c99"), ("clang", "a.c", "-std=c99"), ("g++", "b.cpp", "-std=c++11")):
        if shutil.which(cc) is None:
            pytest.fail(f"{cc} is required")
        r = subprocess.run([cc, std, "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-c", str(tmp_path / src),
                            "-o", str(tmp_path / f"{cc}.o")], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    assert max(len(line) for line in (tmp_path / "ll8.h").read_text().splitlines()) <= 100


@pytest.mark.parametrize("target", ["cortex-m4f", "avr"])
def test_int8_models_bit_exact_on_target(target):
    import hypersnn_codegen
    from hypersnn_codegen.targets.registry import firmware

    rng = np.random.default_rng(31)
    model = _random_model(rng, [3, 5, 3])
    model.info["input_range"] = [1.0] * 3
    obs = np.concatenate([_tie_observations(model, rng, 150), _edge_observations(rng, 3, 150)])
    assert firmware(model, "rnd", target).check(obs)["mismatches"] == 0
    shipped = hypersnn_codegen.load(SHIPPED["cartpole"])
    obs = np.concatenate([_tie_observations(shipped, rng, 150), _edge_observations(rng, 4, 150)])
    assert firmware(shipped, "cp8", target).check(obs)["mismatches"] == 0


def test_train_mlp_int8_is_the_mlp_fp32_run_then_the_int8_stage(tmp_path):
    """One pipeline: `train --config mlp-int8` gives the int8 parameters that the int8 stage
    gives from `train --config mlp-fp32` with the same seed, and keeps that FP32 network."""
    import torch

    from hypersnn_codegen.training.quantize_int8 import int8_checkpoint, quantize_stage
    from hypersnn_codegen.training.train import QUICK, train

    kw = dict(seed=2, timesteps=300, progress=False, log=lambda *_: None, budget=QUICK,
              teacher_path=str(tmp_path / "teacher.pt"))
    fp32 = train("CartPole-v1", str(tmp_path / "fp32.pt"), config="mlp-fp32", **kw)
    int8 = train("CartPole-v1", str(tmp_path / "int8.pt"), config="mlp-int8", **kw)
    model, stage = quantize_stage(fp32, seed=2)
    expected = int8_checkpoint(fp32, model, {})
    assert int8["config"] == "mlp-int8" and int8["metadata"]["stages"][-1] == stage
    for a, b in zip(int8["int8_params"]["layers"], expected["int8_params"]["layers"]):
        assert all(torch.equal(a[k], b[k]) for k in ("weight", "bias", "multiplier", "shift"))
    for a, b in zip(int8["float_params"]["hidden"], fp32["float_params"]["hidden"]):
        assert torch.equal(a["weight"], b["weight"])


@pytest.mark.parametrize("shift", [-31, -7, 0, 3])
def test_per_tensor_requantization_c_equals_reference(shift, gcc):
    """One multiplier and shift for a layer (the default quantization): the C's constants
    (folded shifts and mask) give the same integers as the per-output tables."""
    from hypersnn_codegen.model.reference import model_of

    rng = np.random.default_rng(40 + shift)
    first = inp.Int8Input(scale=np.array([0.05, 0.3, 2.0], np.float32), zero_point=np.array([-128, 3, 127]))
    layer = dense.Int8Dense(weight=rng.integers(-127, 128, (5, 3)), bias=rng.integers(-3000, 3000, 5),
                            input_zero_point=first.zero_point, multiplier=np.full(5, 2**30 + 777),
                            shift=np.full(5, shift), output_zero_point=-128, relu=True)
    out = dense.Int8Dense(weight=rng.integers(-127, 128, (2, 5)), bias=np.array([1, -1]),
                          input_zero_point=np.full(5, -128), multiplier=np.full(2, 2**31 - 1),
                          shift=np.full(2, max(min(shift, 0) - 1, -31)), output_zero_point=0, relu=False)
    model = model_of([first, layer, out], {"task": "CartPole-v1", "config": "mlp-int8",
                                           "input_range": [1.0] * 3})
    layer.check()
    out.check()
    assert model.layers[1].view(_slot())["per_tensor"]
    _c_equals_reference(model, "pt", rng, n=5000)


def _slot():
    from hypersnn_codegen.model.layers import Slot

    return Slot(name="m", number=0, input="xq", output="y0", counter="int", active_type="uint16_t")
