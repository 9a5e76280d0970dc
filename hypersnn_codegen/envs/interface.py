"""A task's inputs and outputs in a firmware engineer's terms: the observation's order and
units, what each action does, and the period the task was trained at. The exported example
sketches and firmware say it in their comments, since that is where the real sensor code goes.
Each preset task carries its own (tasks.TASKS: `interface`), a bundled data set its own
(datasets.INTERFACES); problem.interface picks the one of a checkpoint's task."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Interface:
    inputs: tuple[str, ...] | None  # one "what, unit" per input in order, or None: only the count is known
    order: str  # one sentence on the input order (for a loop over many inputs), or ""
    actions: tuple[str, ...] | None  # what action k does, or None
    period_ms: int  # the fixed period of the example's loop
    period_why: str  # why that period (a comment)

    def fits(self, n_inputs: int, n_actions: int) -> bool:
        """Whether it describes a model of this shape (a checkpoint of another shape under a
        preset's name gets the generic description rather than wrong comments)."""
        return (self.inputs is None or len(self.inputs) == n_inputs) and \
            (self.actions is None or len(self.actions) == n_actions)


def generic(task: str, n_inputs: int) -> Interface:
    """What any task's checkpoint says about it: the count of its inputs."""
    return Interface(inputs=None, order=f"obs[i] = observation i of the {n_inputs} of {task}, in the units "
                                        "of its observation space, in the order the model was trained on",
                     actions=None, period_ms=100,
                     period_why="no time step is known for this task: set the period your system samples at")
