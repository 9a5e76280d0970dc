"""What a model's inputs and outputs are in a firmware engineer's terms: the observation's
order and units, what each action does, and the period the task was trained at. The example
sketches say it in comments, since that is where the real sensor code goes.

Only the preset tasks and the bundled digits data set are described (the values come from
their Gymnasium docstrings and scikit-learn's load_digits); any other task gets the index and
the count, which is all the checkpoint knows.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class TaskIO:
    inputs: tuple[str, ...] | None  # one "what, unit" per input in order, or None: only the count is known
    order: str  # one sentence on the input order (for a loop over many inputs)
    actions: tuple[str, ...] | None  # what action k does, or None
    period_ms: int  # the fixed period of the example's loop
    period_why: str  # why that period (a comment)


_PERIOD_UNKNOWN = ("no time step is known for this task: set the period your system samples at")

# Gymnasium's own docstrings (gymnasium/envs/classic_control/*.py, box2d/lunar_lander.py)
_PRESETS = {
    "CartPole-v1": TaskIO(
        inputs=("cart position, m", "cart velocity, m/s", "pole angle, rad (0 = upright)",
                "pole angular velocity, rad/s"),
        order="", actions=("push the cart to the left", "push the cart to the right"),
        period_ms=20, period_why="CartPole-v1 advances 0.02 s per step (its tau), the rate it was trained at"),
    "Acrobot-v1": TaskIO(
        inputs=("cos(theta1), theta1 = first joint angle (0 = link pointing down)", "sin(theta1)",
                "cos(theta2), theta2 = second joint angle relative to the first link", "sin(theta2)",
                "angular velocity of theta1, rad/s", "angular velocity of theta2, rad/s"),
        order="", actions=("torque -1 N m on the actuated joint", "torque 0", "torque +1 N m"),
        period_ms=200, period_why="Acrobot-v1 integrates 0.2 s per step (its dt), the rate it was trained at"),
    "MountainCar-v0": TaskIO(
        inputs=("car position along the x axis, m (-1.2..0.6)", "car velocity, -0.07..0.07 per step"),
        order="", actions=("accelerate to the left", "do not accelerate", "accelerate to the right"),
        period_ms=100, period_why="MountainCar-v0 has no time unit (its velocity is per step): "
                                  "set the period your car's steps take"),
    "LunarLander-v3": TaskIO(
        inputs=("lander x position", "lander y position", "x velocity", "y velocity", "angle, rad",
                "angular velocity", "left leg touches the ground (1) or not (0)",
                "right leg touches the ground (1) or not (0)"),
        order="", actions=("do nothing", "fire the left orientation engine", "fire the main engine",
                           "fire the right orientation engine"),
        period_ms=20, period_why="LunarLander-v3 simulates 50 steps per second (its FPS), the rate it was trained at"),
    # scikit-learn's load_digits: 8x8 images, row by row, grey levels 0..16
    "classify:digits": TaskIO(
        inputs=None, order="obs[8 * row + column] = grey level 0..16 of that pixel of the 8x8 image "
                           "(scikit-learn's digits: rows top to bottom, columns left to right)",
        actions=tuple(f"the digit {k}" for k in range(10)),
        period_ms=1000, period_why="a classifier has no control period; one result a second is easy to read"),
}


def describe(task: str, n_inputs: int, n_actions: int) -> TaskIO:
    """The description of `task`, checked against the model's shape (a checkpoint of another
    shape under a preset's name gets the generic one rather than wrong comments)."""
    io = _PRESETS.get(task)
    if io is not None and (io.inputs is None or len(io.inputs) == n_inputs) \
            and (io.actions is None or len(io.actions) == n_actions):
        return io
    return TaskIO(inputs=None, order=f"obs[i] = observation i of the {n_inputs} of {task}, in the units "
                                     "of its observation space, in the order the model was trained on",
                  actions=None, period_ms=100, period_why=_PERIOD_UNKNOWN)
