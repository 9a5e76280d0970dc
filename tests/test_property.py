"""The integer SNN equals T x the clamp-and-quantize activations of the quantized ANN,
exactly (rational arithmetic, no tolerance), for random small networks."""

from fractions import Fraction

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hypersnn_codegen.training.convert import convert_hidden, input_scale
from hypersnn_codegen.model.layers import SpikingLinear, integrate_and_fire, quantize_input, spike_counts


def cq_times_T(z: Fraction, T: int) -> int:
    """T * floor(clamp(z, 0, 1) * T) / T, in exact arithmetic."""
    z = min(max(z, Fraction(0)), Fraction(1))
    return int((z * T).__floor__())


def quantized_ann_counts(layers, xq):
    """The quantized ANN: a_0 = x_q; z = (W_q a + b_q) / theta with a = counts / T for spike
    layers; activation CQ; returns T * activation per layer (integers)."""
    out, a = [], [Fraction(int(v)) for v in xq]
    for layer in layers:
        T = layer.T
        counts = []
        for j in range(layer.n_out):
            s = sum(Fraction(int(layer.weight[j, i])) * a[i] for i in range(layer.n_in)) + int(layer.bias[j])
            counts.append(cq_times_T(s / int(layer.threshold[j]), T))
        out.append(counts)
        a = [Fraction(c, T) for c in counts]
    return out


@st.composite
def networks(draw):
    T = draw(st.integers(1, 8))
    bits = draw(st.sampled_from([4, 8, 12]))
    qmax = 2 ** (bits - 1) - 1
    widths = [draw(st.integers(1, 5)) for _ in range(draw(st.integers(1, 3)))]
    n_in = draw(st.integers(1, 4))
    layers, fan_in = [], n_in
    for i, w in enumerate(widths):
        ints = st.integers(-qmax, qmax)
        weight = np.array(draw(st.lists(st.lists(ints, min_size=fan_in, max_size=fan_in),
                                        min_size=w, max_size=w)), dtype=np.int64)
        bias = np.array(draw(st.lists(ints, min_size=w, max_size=w)), dtype=np.int64)
        theta = np.array(draw(st.lists(st.integers(1, 4 * qmax), min_size=w, max_size=w)), dtype=np.int64)
        layers.append(SpikingLinear(weight=weight, bias=bias, threshold=theta, T=T,
                                    input_kind="integer" if i == 0 else "spikes",
                                    input_max=qmax if i == 0 else 1, weight_bits=bits))
        fan_in = w
    xq = np.array(draw(st.lists(st.integers(-qmax, qmax), min_size=n_in, max_size=n_in)), dtype=np.int64)
    return layers, xq


@settings(max_examples=300, deadline=None)
@given(networks())
def test_snn_spike_counts_equal_T_times_cq_of_quantized_ann(net):
    layers, xq = net
    expected = quantized_ann_counts(layers, xq)
    x = xq[None, :]
    for layer, exp in zip(layers, expected):
        _, spikes, counts = layer.forward(x)
        assert counts[0].tolist() == exp
        x = spikes


@st.composite
def float_networks(draw):
    T = draw(st.integers(1, 4))
    n_in = draw(st.integers(1, 4))
    widths = [draw(st.integers(1, 4)) for _ in range(draw(st.integers(1, 3)))]
    fl = st.floats(-3, 3, allow_nan=False, width=32)
    layers, fan_in = [], n_in
    for w in widths:
        W = np.array(draw(st.lists(st.lists(fl, min_size=fan_in, max_size=fan_in), min_size=w, max_size=w)))
        b = np.array(draw(st.lists(fl, min_size=w, max_size=w)))
        layers.append((W, b))
        fan_in = w
    rng = np.array(draw(st.lists(st.floats(0.1, 10), min_size=n_in, max_size=n_in)))
    obs = np.array(draw(st.lists(st.floats(-20, 20, width=32), min_size=n_in, max_size=n_in)), dtype=np.float32)
    return layers, rng, obs, T


@settings(max_examples=200, deadline=None)
@given(float_networks())
def test_converted_float_network_is_its_quantized_ann(net):
    """Conversion from float weights (Algorithm 1) gives an SNN that equals the quantized
    ANN it defines, exactly, and its integers stay within 8 bits."""
    layers, rng, obs, T = net
    scale = input_scale(rng, 8)
    snn = convert_hidden(layers, scale, T, 8, 8)
    xq = quantize_input(obs[None, :], scale, 127)[0]
    expected = quantized_ann_counts(snn, xq)
    x = xq[None, :]
    for layer, exp in zip(snn, expected):
        assert np.abs(layer.weight).max() <= 127 and np.abs(layer.bias).max() <= 127
        _, spikes, counts = layer.forward(x)
        assert counts[0].tolist() == exp
        x = spikes


@settings(max_examples=300, deadline=None)
@given(st.integers(-10_000, 10_000), st.integers(1, 500), st.integers(1, 64))
def test_integrate_and_fire_closed_form(drive, theta, T):
    spikes = integrate_and_fire(np.array([[drive]]), np.array([theta]), T)
    count = int(spikes.sum())
    assert count == min(max((T * drive) // theta, 0), T)
    assert int(spike_counts(np.array([drive]), np.array([theta]), T)[0]) == count  # the C's action entries
    # and the train itself: spike at step t iff the count first reaches floor((t+1) I / theta)
    if 0 <= drive < theta:
        assert [int(v) for v in spikes[0, :, 0]] == [((t + 1) * drive) // theta - (t * drive) // theta
                                                      for t in range(T)]
