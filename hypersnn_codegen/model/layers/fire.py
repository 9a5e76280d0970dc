"""Integrate-and-fire over T steps: the spiking kinds' neuron."""

from __future__ import annotations

import numpy as np

from hypersnn_codegen.model.layers.ops import add_ops


def integrate_and_fire(drive: np.ndarray, threshold: np.ndarray, T: int,
                       tally: dict | None = None, add_kind: str = "int32_add") -> np.ndarray:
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
        add_ops(tally, add_kind, drive.size)
        fired = u >= threshold
        if t + 1 < T:  # the last reset is never read
            u -= fired * threshold
            add_ops(tally, add_kind, np.count_nonzero(fired))
        spikes[..., t, :] = fired
    return spikes


def spike_counts(drive: np.ndarray, threshold: np.ndarray, T: int) -> np.ndarray:
    """The spike count of integrate_and_fire over T steps, in closed form:
    clamp(floor(T * drive / threshold), 0, T). With reset by subtraction the membrane after
    t steps is t * drive minus threshold per spike so far: a drive below the threshold keeps
    it in [0, threshold) and gives floor(t * drive / threshold) spikes, one at or above it
    spikes every step, a negative one never. The C's action entries compute this where the
    next layer reads only counts (by repeated subtraction: no division), the trace entries
    the T steps."""
    drive = np.asarray(drive, dtype=np.int64)
    return np.clip(np.floor_divide(T * drive, threshold), 0, T).astype(np.uint8)
