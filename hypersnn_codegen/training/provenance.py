"""What a checkpoint's metadata records of the software and the machine that trained it."""

from __future__ import annotations

import platform
import sys

import gymnasium as gym
import numpy as np
import torch

from hypersnn_codegen import __version__
from hypersnn_codegen.source_tree import commit


def cpu_fingerprint() -> str:
    """What decides the float results of training besides the seed and the versions: the
    processor and the kernels torch dispatches to on it (AVX2 or AVX-512; MKL's code path
    depends on the processor too). The same seed gives the same checkpoint on CPUs with the
    same fingerprint; on another one, the floats may round differently."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            model = next((l.split(":", 1)[1].strip() for l in f if l.startswith("model name")), model)
    except OSError:
        pass
    return f"{model}; torch {torch.backends.cpu.get_cpu_capability()}"


def versions() -> dict[str, str]:
    # Imported here, not at the top: Stable-Baselines3 adds seconds to the import of every
    # training module (measured ~4 s on top of torch on the shared 2-core machine), and its
    # version is wanted only once, when a checkpoint is written.
    import stable_baselines3

    versions = {"hypersnn_codegen": __version__, "torch": torch.__version__, "gymnasium": gym.__version__,
                "stable_baselines3": stable_baselines3.__version__, "numpy": np.__version__,
                "python": sys.version.split()[0], "cpu": cpu_fingerprint()}
    if commit() is not None:  # which code trained it, when run from a git checkout
        versions["commit"] = commit()
    return {k: str(v) for k, v in versions.items()}  # torch's is a str subclass pickle would keep
