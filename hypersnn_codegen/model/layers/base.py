"""What every layer kind provides, and the types the model and the code generator share.

A model is a sequence of layers; each kind says what it takes and gives ("float", "int",
"spikes" or "action") and owns, in its own module: the reference forward pass and its trace,
its trace fields, its op counts and report description, its checkpoint fields, and the view
its C template renders. Nothing outside a kind's module asks which kind a layer is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

FLOAT, INT, SPIKES, ACTION = "float", "int", "spikes", "action"  # what flows between layers


@dataclass(frozen=True)
class TraceField:
    name: str
    shape: tuple[int, ...]  # per observation; () for a scalar
    ctype: str

    @property
    def size(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64)) if self.shape else 1


@dataclass(frozen=True)
class Slot:
    """Where a layer sits in its model, as its view and its C need it: the model's C name,
    its number among the numbered layers (trace fields layerN_..., C prefix NAME_lN), the C
    variables it reads and writes, the model's loop counter and active-column types, the
    live neurons (None: all) of its output and of its input, and whether the action entries
    pass spike counts instead of spike trains into it (counts_in) or out of it (counts_out):
    a layer that integrates its input's spikes over all T steps needs only how often each
    input spiked, so its predecessor's action entry writes counts 0..T, not T spike vectors."""

    name: str
    number: int
    input: str
    output: str
    counter: str
    active_type: str
    live_out: list[int] | None = None
    live_in: list[int] | None = None
    counts_in: bool = False
    counts_out: bool = False


class Layer:
    """The interface of a layer kind (the defaults fit a layer without data-dependent cost,
    liveness or C buffer)."""

    kind: ClassVar[str]  # its name in reports and docs
    template: ClassVar[str]  # its C template, under templates/c/
    takes: ClassVar[str]  # FLOAT, INT or SPIKES
    gives: ClassVar[str]  # INT, FLOAT, SPIKES or ACTION
    numbered: ClassVar[bool] = False  # counts as layer N in trace names and C prefixes
    prepares_input: ClassVar[bool] = False  # only rescales the model's input (report: "input" group)
    traces_model_input: ClassVar[bool] = False  # first in a model: the trace starts with "input"
    computes_live_only: ClassVar[bool] = False  # the action entries compute only its live outputs
    reads_counts: ClassVar[bool] = False  # uses only the spike count of each input over the T steps
    checkpoint_output: ClassVar[str | None] = None  # the architecture.output it is, if an output kind

    # reference
    def trace_fields(self, number: int) -> list[TraceField]:
        raise NotImplementedError

    def run(self, x: np.ndarray, number: int, tally: dict | None) -> tuple[np.ndarray, dict]:
        """(output, {trace field: values [N, ...]}) for a batch of inputs."""
        raise NotImplementedError

    def output_from_trace(self, tr: dict[str, np.ndarray], number: int) -> np.ndarray:
        """Its output for a trace batch, as `run` gives it (for the activity of the next)."""
        raise NotImplementedError

    # cost model
    def worst_activity(self) -> dict:
        return {}

    def activity(self, x: np.ndarray | None, y: np.ndarray) -> dict:
        return {}

    def op_counts(self, activity: dict | None = None) -> dict[str, float]:
        raise NotImplementedError

    def input_spike_rate(self, activity: dict) -> float | None:
        return None

    # report
    def label(self) -> str:
        raise NotImplementedError

    def structure(self) -> str | None:
        """Table 5's 'model structure' part (Fc(in,out), HDC(kept of D)); None: not listed."""
        return None

    # code generation
    @property
    def width(self) -> int:
        """How many values it gives (per time step for spikes; classes for an action)."""
        raise NotImplementedError

    def loop_bound(self) -> int:
        """The largest count a loop of its C reaches (for the model's counter type)."""
        return self.width

    def active_columns(self) -> tuple[int, int] | None:
        """(entries, largest index) of the list of active spike columns its C keeps."""
        return None

    def live_inputs(self, live_out: np.ndarray | None, n_in: int) -> np.ndarray | None:
        """Which of its n_in inputs (bool) can reach the given live outputs (None: all
        outputs live); None: it does not know (every input counts as live)."""
        return None

    def c_output(self, number: int) -> str:
        """The C variable its output goes to ("" for the action)."""
        return ""

    def view(self, slot: Slot) -> dict:
        """What its template renders, as C text and numbers."""
        raise NotImplementedError


class WeightMatrix:
    """For a kind computing from `weight` [n_out, n_in]: its sizes from that matrix (an
    action layer's outputs are its classes)."""

    weight: np.ndarray

    @property
    def n_in(self) -> int:
        return int(self.weight.shape[1])

    @property
    def n_out(self) -> int:
        return int(self.weight.shape[0])

    @property
    def width(self) -> int:
        return self.n_out

    def weight_and_bias_bytes(self, bits: int) -> int:
        """Its weights and one bias per output at `bits` each, in whole bytes: the
        parameter memory the paper's Table 5 counts."""
        return (self.n_in + 1) * self.n_out * ((bits + 7) // 8)


class PerInput:
    """For a kind that maps each model input on its own, by a per-input `scale`."""

    scale: np.ndarray

    @property
    def n_inputs(self) -> int:
        return int(self.scale.shape[0])

    @property
    def width(self) -> int:
        return self.n_inputs


class PreAndOutputTrace:
    """For a numbered kind whose `forward(x, tally)` gives (pre, out): its trace is
    layerN_<PRE_FIELD> and layerN_out, of C types PRE_CTYPE and OUT_CTYPE."""

    PRE_FIELD: ClassVar[str]
    PRE_CTYPE: ClassVar[str]
    OUT_CTYPE: ClassVar[str]

    def trace_fields(self, number: int) -> list[TraceField]:
        return [TraceField(f"layer{number}_{self.PRE_FIELD}", (self.n_out,), self.PRE_CTYPE),
                TraceField(f"layer{number}_out", (self.n_out,), self.OUT_CTYPE)]

    def run(self, x, number, tally):
        pre, y = self.forward(x, tally)
        return y, {f"layer{number}_{self.PRE_FIELD}": pre, f"layer{number}_out": y}

    def output_from_trace(self, tr, number):
        return tr[f"layer{number}_out"]
