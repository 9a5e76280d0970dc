"""Float network -> integer HyperSNN model (Algorithm 1 steps 1-2, Algorithm 3).

Conversion is deterministic numpy, done once; inference never multiplies by a float again
except the single input scaling.

Scales. A neuron of the float network fires (clamp-and-quantize, CQ) on
z = W a + b against 1. For neuron j we pick an integer threshold theta_j and quantize
W and b by the same factor: W_q = round(W theta_j), b_q = round(b theta_j), so the integer
current is theta_j * z up to rounding and the comparison against theta_j is the float one.
theta_j = floor(qmax_w / f_j), f_j = max(|W_j|, |b_j|), is the largest factor that keeps
every weight within [-qmax_w, qmax_w] (Algorithm 1's f, taken per neuron rather than per
layer: the same operations, finer resolution). For the embedding layer the weights act on
the quantized input x_q = x * s, so W is divided by s first (the threshold absorbs every
scale, as the paper's Algorithm 1 does). Rounding is numpy's rint (half to even).
"""

from __future__ import annotations

import numpy as np

from .layers import HammingClassifier, IntegerReadout, SpikingLinear

# A threshold larger than this buys no resolution and only widens accumulators.
THETA_MAX = 2**20


def input_scale(input_range: np.ndarray, bits: int) -> np.ndarray:
    """s = (1 - 2^-(n-1)) * 2^(n-1) / m = (2^(n-1) - 1) / m, as the float32 the C uses."""
    m = np.asarray(input_range, dtype=np.float64)
    return ((2 ** (bits - 1) - 1) / m).astype(np.float32)


def neuron_thresholds(weight: np.ndarray, bias: np.ndarray, bits: int) -> np.ndarray:
    qmax = 2 ** (bits - 1) - 1
    f = np.maximum(np.abs(weight).max(axis=1, initial=0.0), np.abs(bias))
    with np.errstate(divide="ignore"):
        theta = np.floor(qmax / f)
    theta = np.where(np.isfinite(theta), theta, THETA_MAX)
    return np.clip(theta, 1, THETA_MAX).astype(np.int64)


def quantize_by(values: np.ndarray, factor: np.ndarray, bits: int) -> np.ndarray:
    qmax = 2 ** (bits - 1) - 1
    return np.clip(np.rint(values * factor), -qmax, qmax).astype(np.int64)


def effective_weights(float_layers: list[tuple[np.ndarray, np.ndarray]], scale: np.ndarray):
    """(W, b) in the units the integer layers see: the first layer acts on x_q = x * s."""
    out = []
    for i, (w, b) in enumerate(float_layers):
        w = np.asarray(w, dtype=np.float64)
        b = np.asarray(b, dtype=np.float64)
        if i == 0:
            w = w / scale.astype(np.float64)[None, :]
        out.append((w, b))
    return out


def convert_hidden(float_layers, scale: np.ndarray, T: int, input_bits: int,
                   weight_bits: int) -> list[SpikingLinear]:
    layers = []
    for i, (w, b) in enumerate(effective_weights(float_layers, scale)):
        theta = neuron_thresholds(w, b, weight_bits)
        layers.append(SpikingLinear(
            weight=quantize_by(w, theta[:, None], weight_bits),
            bias=quantize_by(b, theta, weight_bits),
            threshold=theta, T=T,
            input_kind="integer" if i == 0 else "spikes",
            input_max=2 ** (input_bits - 1) - 1 if i == 0 else 1,
            weight_bits=weight_bits))
    return layers


def convert_readout(weight: np.ndarray, bias: np.ndarray, T: int, weight_bits: int) -> IntegerReadout:
    """One factor for the whole layer: the argmax compares outputs with each other."""
    w = np.asarray(weight, dtype=np.float64)
    b = np.asarray(bias, dtype=np.float64)
    f = max(float(np.abs(w).max(initial=0.0)), float(np.abs(b).max(initial=0.0)))
    factor = (2 ** (weight_bits - 1) - 1) / f if f > 0 else 1.0
    return IntegerReadout(weight=quantize_by(w, factor, weight_bits),
                          bias=quantize_by(b, factor, weight_bits), T=T, weight_bits=weight_bits)


def hdc_labels(queries: np.ndarray, classes: np.ndarray, n_classes: int) -> np.ndarray:
    """Algorithm 3 ("HyGen") with the majority rule: L_c[i] = 1 iff more than half of the
    query vectors of class c have a 1 at position i. A class never seen gets all zeros."""
    queries = np.asarray(queries, dtype=np.int64)
    labels = np.zeros((n_classes, queries.shape[1]), dtype=np.uint8)
    for c in range(n_classes):
        sel = queries[classes == c]
        if len(sel):
            labels[c] = (2 * sel.sum(axis=0) > len(sel)).astype(np.uint8)
    return labels


def hdc_mask(labels: np.ndarray) -> np.ndarray:
    """1 at the positions where not every class label has the same bit (the rest cannot
    change which label is nearest, so they are pruned)."""
    return (labels.min(axis=0) != labels.max(axis=0)).astype(np.uint8)


def hamming_layer(queries: np.ndarray, classes: np.ndarray, n_classes: int) -> HammingClassifier:
    labels = hdc_labels(queries, classes, n_classes)
    return HammingClassifier(labels=labels, mask=hdc_mask(labels))
