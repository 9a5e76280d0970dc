"""The largest model and input the tool accepts, in one place.

A model is meant for a microcontroller: a few kilobytes to a few megabytes of tables. The
bounds below are far above any such model and far below what would let a small hostile
file cost gigabytes of memory or hours of work. Everything that reads a size from a user's
file or command line checks it against these numbers *before* it allocates anything.
"""

from __future__ import annotations

from hypersnn_codegen.errors import HypersnnError

MAX_HIDDEN_LAYERS = 64  # hidden layers of one model
MAX_WIDTH = 1 << 20  # neurons of one layer, inputs of the model
MAX_PARAMETERS = 1 << 22  # elements of all weight and bias tensors of a model together (4 Mi)
MAX_TENSOR_ELEMENTS = MAX_PARAMETERS  # elements of any one tensor in a checkpoint
MAX_CHECKPOINT_BYTES = 256 << 20  # size of a checkpoint file
MAX_NESTING = 16  # depth of nested containers in a checkpoint (its layout needs 4)
MAX_CONTAINER_ITEMS = 4096  # entries of one list or dict in a checkpoint (hidden layers, metadata)
MAX_STRING = 4096  # characters of one string in a checkpoint

# The command line: counts of work, bounded so that a typo cannot ask for years of it.
MAX_SEED = 2**32 - 1  # --seed (numpy's and Gymnasium's seeds are 32-bit)
MAX_EPISODES = 10**6  # --episodes
MAX_STEPS = 10**9  # --max-steps, --timesteps, --random-inputs: counts of work, not of memory
MAX_JOBS = 1024  # robustness --jobs: worker processes
MAX_LEVELS = 1000  # robustness --levels: noise levels of one sweep (the paper's figures have 10 to 20)
MAX_LOOKAHEAD = 64  # mpc --steps: look-ahead steps of Algorithm 4 (the paper's Table 6 goes to 8)
# quantize --calibration-episodes: each episode's observations stay in memory (up to the
# task's step cap each)
MAX_CALIBRATION_EPISODES = 10_000
MAX_RESULTS_BYTES = 64 << 20  # a previous robustness results.json, read for its plot names
# sweep GRID.toml: the grid file, and its cells (commands), counted from the axis lengths
# before the grid is expanded (a few lines of TOML could otherwise ask for billions)
MAX_GRID_BYTES = 1 << 20
MAX_SWEEP_CELLS = 10_000


def parameter_count(widths: list[int] | tuple[int, ...]) -> int:
    """Weights and biases of the fully connected chain widths[0] -> widths[1] -> ..."""
    return sum((a + 1) * b for a, b in zip(widths[:-1], widths[1:]))


def check_network(widths: list[int] | tuple[int, ...], what: str) -> None:
    """Refuse a network (inputs, hidden widths..., outputs) beyond the bounds, in one line."""
    hidden = len(widths) - 2
    if hidden > MAX_HIDDEN_LAYERS:
        raise HypersnnError(f"{what}: {hidden} hidden layers; at most {MAX_HIDDEN_LAYERS} are supported")
    wide = max(widths)
    if wide > MAX_WIDTH:
        raise HypersnnError(f"{what}: a layer of {wide} neurons; at most {MAX_WIDTH} are supported")
    n = parameter_count(widths)
    if n > MAX_PARAMETERS:
        raise HypersnnError(f"{what}: {n} weights and biases; at most {MAX_PARAMETERS} are supported "
                            "(a microcontroller model is far smaller)")

# A Stable-Baselines3 model file (`train --teacher MODEL.zip`, training/sb3.py). SB3 writes
# six members (data, policy.pth, policy.optimizer.pth, pytorch_variables.pth,
# _stable_baselines3_version, system_info.txt), stored uncompressed: a CartPole DQN
# [64, 64] is 96 KB, its `data` 10 KB. The bounds hold the zip's directory, each member
# and all of them together before anything is read or inflated.
MAX_SB3_FILE_BYTES = 256 << 20  # the .zip file, read once into memory
MAX_SB3_DIRECTORY_BYTES = 1 << 20  # its central directory (parsed before the members are listed)
MAX_SB3_MEMBERS = 64  # members of the archive
MAX_SB3_MEMBER_BYTES = 256 << 20  # declared (inflated) size of one member
MAX_SB3_TOTAL_BYTES = 512 << 20  # declared sizes of all members together
MAX_SB3_COMPRESSION_RATIO = 100  # inflated / compressed size of a compressed member (DEFLATE reaches ~1000)
MAX_SB3_DATA_BYTES = 32 << 20  # the `data` JSON (its cloudpickled fields are base64 text: never unpickled)
MAX_SB3_STATE_ELEMENTS = 4 * MAX_PARAMETERS  # all tensors of policy.pth (target and value networks too)

# `mcu`: the inputs each entry is measured on, one call each (their mean and maximum per
# action): closed-loop steps (a classifier's first test samples), random, edge rows
MEASURE_INPUTS = {"trace": 32, "random": 16, "edge": 16}
