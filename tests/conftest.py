import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "cartpole" / "snn8-hdc.pt"


def git_commit(tree: Path) -> str | None:
    """The commit of the source tree `tree` the running package was imported from, as git
    itself reports it ('-dirty' when tracked files differ from HEAD), or None when it is not
    a git checkout (an installed copy, as scripts/test.sh's in-process tests import; the
    CLI run from the checkout imports the checkout): what the tool must record."""
    if not (tree / ".git").exists():
        return None
    head = subprocess.run(["git", "-C", str(tree), "rev-parse", "HEAD"], capture_output=True, text=True,
                          check=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(tree), "diff", "--quiet", "HEAD", "--"]).returncode != 0
    return head + ("-dirty" if dirty else "")


from hypersnn_codegen.model.layers import (HammingClassifier, InputQuantizer,  # noqa: E402
                                     IntegerReadout, SpikingLinear)
from hypersnn_codegen.model.reference import IntegerModel  # noqa: E402


def random_float_model(rng: np.random.Generator, n_in=None, widths=None, n_classes=None):
    """A random FP32 MLP (ReLU hidden layers, linear output) like the mlp-fp32 baseline."""
    from hypersnn_codegen.model.layers import FloatLinear
    from hypersnn_codegen.model.reference import FloatModel

    n_in = n_in or int(rng.integers(1, 9))
    widths = widths or [int(rng.integers(1, 40)) for _ in range(int(rng.integers(1, 4)))]
    n_classes = n_classes or int(rng.integers(2, 5))
    layers, fan_in = [], n_in
    for k, w in enumerate([*widths, n_classes]):
        layers.append(FloatLinear(weight=rng.normal(0, 1, (w, fan_in)).astype(np.float32),
                                  bias=rng.normal(0, 0.5, w).astype(np.float32),
                                  activation="none" if k == len(widths) else "relu"))
        fan_in = w
    return FloatModel(layers, {"task": "test", "config": "mlp-fp32", "input_range": [2.0] * n_in})


def random_integer_model(rng: np.random.Generator, n_in=None, widths=None, n_classes=None, T=None,
                         input_bits=8, weight_bits=8, output=None) -> IntegerModel:
    """A random but valid integer model: weights anywhere in their range, thresholds small
    enough that neurons fire on some inputs."""
    n_in = n_in or int(rng.integers(1, 6))
    widths = widths or [int(rng.integers(1, 7)) for _ in range(int(rng.integers(1, 4)))]
    n_classes = n_classes or int(rng.integers(2, 5))
    T = T or int(rng.integers(1, 5))
    qw = 2 ** (weight_bits - 1) - 1
    qin = 2 ** (input_bits - 1) - 1
    quant = InputQuantizer(scale=rng.uniform(5, 60, n_in).astype(np.float32), bits=input_bits)
    hidden, fan_in, in_max = [], n_in, qin
    for i, w in enumerate(widths):
        # wide layers: keep the worst case within 64 bits, as the converter does
        steps = 1 if i == 0 else T
        lim = min(qw, 2**61 // ((fan_in * in_max + 1) * steps * T))
        weight = rng.integers(-lim, lim + 1, (w, fan_in))
        bias = rng.integers(-lim, lim + 1, w)
        scale = max(1, int(np.abs(weight).sum(axis=1).mean() * in_max / 4))
        theta = rng.integers(1, scale + 1, w)
        hidden.append(SpikingLinear(weight=weight, bias=bias, threshold=theta, T=T,
                                    input_kind="integer" if i == 0 else "spikes",
                                    input_max=in_max if i == 0 else 1, weight_bits=weight_bits))
        fan_in, in_max = w, 1
    output = output or ("hdc" if rng.random() < 0.6 else "readout")
    if output == "hdc":
        D = fan_in * T
        labels = rng.integers(0, 2, (n_classes, D)).astype(np.uint8)
        labels[0, 0], labels[1, 0] = 0, 1  # at least one position differs
        mask = (labels.min(axis=0) != labels.max(axis=0)).astype(np.uint8)
        u = rng.random()
        if u < 0.3:  # pruned further, as training's position pruning does (position 0 stays)
            mask[1:] &= rng.integers(0, 2, D - 1).astype(np.uint8)
        elif u < 0.4:  # a kept position where every label agrees (never complementary)
            mask[int(rng.integers(0, D))] = 1
        out = HammingClassifier(labels=labels, mask=mask)
    else:
        out = IntegerReadout(weight=rng.integers(-qw, qw + 1, (n_classes, fan_in)),
                             bias=rng.integers(-qw, qw + 1, n_classes), T=T, weight_bits=weight_bits)
    m = float(qin) / quant.scale.astype(np.float64)
    return IntegerModel(quant, hidden, out, {"task": "test", "config": "test", "input_range": list(m)})


@pytest.fixture(scope="session")
def example_model_path():
    if not EXAMPLE.exists():
        pytest.fail(f"shipped example {EXAMPLE} is missing")
    return EXAMPLE


@pytest.fixture(scope="session")
def gcc():
    path = shutil.which("gcc")
    if path is None:
        pytest.fail("gcc is required for the C tests")
    return path


def run_cli(*args, cwd=None):
    import subprocess

    return subprocess.run([sys.executable, "-m", "hypersnn_codegen", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


def checkpoint_values(obj, prefix=""):
    """Every tensor and scalar of a checkpoint, by dotted path, except measured times, the
    command line and the commit (for comparing two trainings)."""
    out = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            if "wall_time" in str(k) or str(k) in ("seconds", "command", "commit"):
                continue
            out.update(checkpoint_values(v, f"{prefix}{k}."))
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            out.update(checkpoint_values(v, f"{prefix}{i}."))
    else:
        out[prefix.rstrip(".")] = obj
    return out
