"""The exported C on Cortex-M0+ and Cortex-M4F under QEMU: bit-exact with the reference,
and measured (flash, RAM, stack, instructions). Needs arm-none-eabi-gcc and
qemu-system-arm (scripts/setup-env.sh installs them)."""

import json
import shutil

import numpy as np
import pytest

from conftest import ROOT, random_integer_model, run_cli
from hypersnn_codegen.mcu import Firmware

MODELS = [ROOT / "examples/cartpole/snn8-hdc.pt", ROOT / "examples/lunarlander/snn8-T4.pt",
          ROOT / "examples/cartpole/mlp-fp32.pt"]


@pytest.fixture(scope="module", autouse=True)
def toolchain():
    for tool in ("arm-none-eabi-gcc", "qemu-system-arm"):
        if shutil.which(tool) is None:
            pytest.fail(f"{tool} is required (bash scripts/setup-env.sh installs it)")


@pytest.mark.parametrize("target", ["cortex-m0plus", "cortex-m4f"])
def test_shipped_models_bit_exact_on_target(target, tmp_path):
    out = tmp_path / "mcu.json"
    r = run_cli("mcu", *MODELS, "--target", target, "--random", "1000", "--json", out)
    assert r.returncode == 0, r.stderr + r.stdout
    results = json.loads(out.read_text())["results"]
    assert len(results) == len(MODELS)
    for res in results:
        assert res["mismatches"] == 0 and res["inputs"]["trace"] == 500 and res["inputs"]["random"] == 1000
        assert res["inputs"]["edge"] > 1000
        assert res["flash_bytes"] > 0 and res["stack_bytes"] > 0 and res["instructions_per_inference"] > 0


@pytest.mark.parametrize("target", ["cortex-m0plus", "cortex-m3", "cortex-m4f"])
def test_random_models_bit_exact_on_target(target):
    rng = np.random.default_rng(21)
    for bits in (8, 32):
        model = random_integer_model(rng, n_in=3, widths=[5, 4], n_classes=3, T=3, input_bits=bits,
                                     weight_bits=bits)
        fw = Firmware(model, "rnd", target)
        obs = rng.normal(0, 3, (400, 3)).astype(np.float32)
        obs[::7, 1] = np.nan
        obs[::11, 2] = np.inf
        assert fw.check(obs)["mismatches"] == 0


def test_a_changed_weight_is_caught_on_target():
    from hypersnn_codegen.reference import IntegerModel

    model = random_integer_model(np.random.default_rng(3), n_in=3, widths=[6], n_classes=2, T=2,
                                 output="readout")
    fw = Firmware(model, "rnd", "cortex-m4f")
    w = model.hidden[0].weight.copy()
    w[0, 0] += 1 if w[0, 0] < 100 else -1
    from dataclasses import replace
    fw.model = IntegerModel(model.quantizer, [replace(model.hidden[0], weight=w)], model.output)
    obs = np.random.default_rng(4).normal(0, 3, (300, 3)).astype(np.float32)
    res = fw.check(obs)  # the firmware runs the exported model, the reference the changed one
    assert res["mismatches"] > 0 and "layer0_current" in res["fields"]


def test_instruction_count_of_nothing_is_zero():
    import hypersnn_codegen

    m = hypersnn_codegen.load(MODELS[0])
    fw = Firmware(m, "pole", "cortex-m0plus")
    o = np.array([[0.01, -0.02, 0.03, 0.1]], dtype=np.float32)
    assert fw.instructions(o, "none") == {"instructions": 0, "stack_bytes": 0}
    assert fw.instructions(o, "act_q")["instructions"] < fw.instructions(o, "act")["instructions"]
