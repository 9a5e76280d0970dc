"""`hypersnn-codegen quantize`: an mlp-fp32 checkpoint -> the mlp-int8 checkpoint, by
post-training int8 quantization (training/quantize_int8.py: TFLite's int8 scheme)."""

from __future__ import annotations

from hypersnn_codegen.commands.options import add_env, add_seed, command_line, use_env, whole
from hypersnn_codegen.fileio import check_file
from hypersnn_codegen.limits import MAX_CALIBRATION_EPISODES

NAME = "quantize"


def add_parser(sub) -> None:
    q = sub.add_parser(NAME, help="quantize an mlp-fp32 model to int8 (mlp-int8)",
                       description="Post-training int8 quantization of an mlp-fp32 checkpoint as TFLite Micro "
                                   "and CMSIS-NN define it (int8 weights and activations, int32 biases, "
                                   "fixed-point requantization), calibrated on the FP32 policy's own episodes; "
                                   "writes the mlp-int8 checkpoint with its reward on the 100 test episodes.")
    q.add_argument("model", metavar="MODEL", help="mlp-fp32 checkpoint (.pt)")
    q.add_argument("--out", required=True, help="mlp-int8 checkpoint to write (.pt)")
    q.add_argument("--per-channel", action="store_true",
                   help="one weight scale per output channel (default: one per layer)")
    q.add_argument("--calibration-episodes", type=whole(1, MAX_CALIBRATION_EPISODES), default=100,
                   metavar="N", help="closed-loop episodes of the FP32 policy whose observations set the "
                                     "ranges (default 100; seeds from training's range, never a test seed)")
    add_seed(q, "first calibration episode's seed offset (default 0)")
    add_env(q)
    q.set_defaults(func=run)


def run(a) -> int:
    # late: quantization reads the checkpoint with torch and runs Gymnasium episodes
    # (seconds to import), which --help does not need
    from hypersnn_codegen.training.quantize_int8 import quantize_file

    check_file(a.out, "--out")  # before the episodes, not after them
    use_env(a, [a.model])
    quantize_file(a.model, a.out, per_channel=a.per_channel, episodes=a.calibration_episodes, seed=a.seed,
                  command=command_line(a))
    return 0
