"""The generated C against the reference, and the C contract itself."""

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import hypersnn_codegen
from hypersnn_codegen.codegen.render import render
from hypersnn_codegen.backends.host_c import CompiledModel
from hypersnn_codegen.evaluation.verify import Comparison, compare, edge_observations, random_observations, verify

from conftest import random_float_model, random_integer_model

STRICT = ["-Wall", "-Wextra", "-Wpedantic", "-Werror"]


def _edge_and_random(model, name, rng) -> Comparison:
    """Compile `model` and compare it with the reference on edge values and random inputs."""
    compiled = CompiledModel(model, name)
    cmp = Comparison()
    compare(model, compiled, edge_observations(model, rng, combos=2000), cmp)
    compare(model, compiled, random_observations(model, rng, 20000), cmp)
    return cmp


@pytest.mark.parametrize("seed", range(12))
def test_random_models_c_equals_reference(seed, gcc):
    rng = np.random.default_rng(seed)
    model = random_integer_model(rng, input_bits=int(rng.choice([4, 8, 16])),
                                 weight_bits=int(rng.choice([4, 8])))
    cmp = _edge_and_random(model, f"rand{seed}", rng)
    assert cmp.samples > 20000
    assert cmp.mismatches == 0, cmp.fields


@pytest.mark.parametrize("seed", range(4))
def test_random_32_bit_models_c_equals_reference(seed, gcc):
    rng = np.random.default_rng(100 + seed)
    model = random_integer_model(rng, input_bits=32, weight_bits=32)
    assert any(layer.acc_ctype == "int64_t" for layer in model.hidden)
    cmp = _edge_and_random(model, f"wide{seed}", rng)
    assert cmp.mismatches == 0, cmp.fields


@pytest.mark.parametrize("seed", range(6))
def test_random_float_models_c_equals_reference(seed, gcc):
    """The FP32 baseline's C: every pre-activation, activation and the action bit for bit,
    NaN, infinities and denormals included."""
    rng = np.random.default_rng(200 + seed)
    model = random_float_model(rng)
    cmp = _edge_and_random(model, f"flt{seed}", rng)
    assert cmp.samples > 20000
    assert cmp.mismatches == 0, cmp.fields


@pytest.mark.parametrize("n_out", [129, 300])
def test_float_layer_over_32_kb_is_split_into_row_tables_and_stays_exact(n_out, gcc):
    """A float layer over avr-gcc's 32,767-byte object limit becomes tables of whole rows
    (uneven when the rows do not divide: 65 + 64 of 64 floats, or 3 x 100), each within
    the limit, read in the reference's order: bit for bit on every intermediate."""
    from hypersnn_codegen.codegen.render import AVR_MAX_OBJECT, table_sizes

    rng = np.random.default_rng(n_out)
    model = random_float_model(rng, n_in=64, widths=[n_out], n_classes=3)
    sizes = dict((t, n) for n, t in table_sizes(render(model, "wide")["wide.h"]))
    parts = sorted(t for t in sizes if t.startswith("wide_l0_weight_p"))
    assert len(parts) == (2 if n_out == 129 else 3) and "wide_l0_weight" not in sizes
    assert sum(sizes[t] for t in parts) == 4 * 64 * n_out and max(sizes.values()) <= AVR_MAX_OBJECT
    cmp = _edge_and_random(model, f"wide{n_out}", rng)
    assert cmp.mismatches == 0, cmp.fields


def test_float_argmax_semantics():
    from hypersnn_codegen.model.layers import float_argmax

    nan, inf = np.float32(np.nan), np.float32(np.inf)
    q = np.array([[1, 2, 2], [nan, -inf, 0], [nan, nan, nan], [3, nan, 4], [-inf, nan, -inf], [0, -0.0, 0]],
                 dtype=np.float32)
    assert float_argmax(q).tolist() == [1, 2, 0, 2, 0, 0]


def test_comparison_detects_a_changed_weight(gcc, tmp_path):
    """The check can fail: a model whose C differs in one weight is caught."""
    rng = np.random.default_rng(1)
    model = random_integer_model(rng, n_in=3, widths=[4], n_classes=2, T=1, output="readout")
    other_w = model.hidden[0].weight.copy()
    other_w[0, 0] = -other_w[0, 0] if other_w[0, 0] else 5
    from dataclasses import replace
    tampered = type(model)(model.quantizer, [replace(model.hidden[0], weight=other_w)], model.output, model.info)
    compiled = CompiledModel(tampered, "tampered")
    cmp = Comparison()
    compare(model, compiled, random_observations(model, rng, 5000), cmp)
    assert cmp.mismatches > 0 and "layer0_current" in cmp.fields


def test_shipped_example_verifies(example_model_path, gcc):
    result = verify(str(example_model_path), episodes=4, max_steps=300, seed=123,
                    random_inputs=20000, progress=False, log=lambda *_: None)
    assert result["steps"] > 0
    assert result["mismatches"] == 0
    assert result["random_mismatches"] == 0 and result["edge_mismatches"] == 0
    assert result["edge_inputs"] > 1000


def _write(tmp_path: Path, model, name: str) -> Path:
    d = tmp_path / name
    d.mkdir()
    for fname, text in render(model, name).items():
        (d / fname).write_text(text)
    return d


def test_same_model_same_bytes(example_model_path):
    m = hypersnn_codegen.load(example_model_path)
    a = render(m, "snn8_hdc", source="snn8-hdc.pt")
    b = render(hypersnn_codegen.load(example_model_path), "snn8_hdc", source="snn8-hdc.pt")
    assert a == b
    text = a["snn8_hdc.h"]
    code = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    assert "malloc" not in code and "stdio" not in code and "printf" not in code
    for line in code.splitlines():  # file-scope data is static const: no mutable globals
        if re.match(r"(static\s+)?(const\s+)?(u?int\d+_t|float|int|char)\s+\w+\s*(\[|=|;)", line):
            assert line.startswith("static const"), line
    assert "/work" not in text and "/tmp" not in text  # no absolute paths, no timestamps


@pytest.mark.parametrize("compiler,std", [("gcc", "-std=c99"), ("gcc", "-std=c11"),
                                          ("clang", "-std=c99"), ("clang", "-std=c11"),
                                          ("g++", "-std=c++17")])
def test_header_compiles_strictly_two_tus_two_models(compiler, std, tmp_path, example_model_path):
    """Warning-free under strict flags; two translation units including one model, and a
    second model in the same program, link and run."""
    if shutil.which(compiler) is None:
        pytest.fail(f"{compiler} is required (the README's test command installs it)")
    m1 = hypersnn_codegen.load(example_model_path)
    m2 = random_integer_model(np.random.default_rng(7), n_in=4, widths=[5, 3], n_classes=3, T=3)
    m3 = random_float_model(np.random.default_rng(8), n_in=4, widths=[6, 5], n_classes=2)
    m4 = random_integer_model(np.random.default_rng(9), n_in=4, widths=[3], n_classes=2, T=2,
                              input_bits=32, weight_bits=32)
    _write(tmp_path, m1, "pole")
    _write(tmp_path, m2, "other")
    _write(tmp_path, m3, "base")
    _write(tmp_path, m4, "wide")
    inc = [x for d in ("pole", "other", "base", "wide") for x in ("-I", str(tmp_path / d))]
    ext = "cpp" if compiler == "g++" else "c"
    (tmp_path / f"a.{ext}").write_text(
        '#include "pole.h"\n#include "other.h"\n#include "base.h"\n#include "wide.h"\n'
        "int use_a(const float *o);\n"
        "int use_a(const float *o) { return pole_act(o) + 10 * (other_act(o) + base_act(o) + wide_act(o)); }\n")
    (tmp_path / f"main.{ext}").write_text(
        '#include "pole.h"\n'
        "int use_a(const float *o);\n"
        "int main(void) { float o[4] = {0.01f, -0.2f, 0.03f, 0.1f};\n"
        "  pole_input_t q[POLE_N_INPUTS]; pole_quantize(o, q);\n"
        "  return (use_a(o) % 10 == pole_act(o) && pole_act_q(q) == pole_act(o)) ? 0 : 1; }\n")
    flags = [std, "-O2", *STRICT]
    if ext == "c":
        flags += ["-Wconversion", "-Wsign-conversion", "-Wshadow", "-Wdouble-promotion",
                  "-Wcast-qual", "-Wstrict-prototypes"]
    exe = tmp_path / "prog"
    proc = subprocess.run([compiler, *flags, *inc, str(tmp_path / f"a.{ext}"), str(tmp_path / f"main.{ext}"),
                           "-o", str(exe)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert subprocess.run([str(exe)]).returncode == 0


def test_trace_entry_behind_macro(tmp_path, example_model_path, gcc):
    m = hypersnn_codegen.load(example_model_path)
    _write(tmp_path, m, "pole")
    src = tmp_path / "t.c"
    src.write_text('#include "pole.h"\nint f(const float *o) { pole_trace_t t; return pole_trace(o, &t); }\n')
    cmd = [gcc, "-std=c99", *STRICT, "-I", str(tmp_path / "pole"), "-c", str(src), "-o", str(tmp_path / "t.o")]
    assert subprocess.run(cmd, capture_output=True).returncode != 0  # not declared without the macro
    assert subprocess.run(cmd[:1] + ["-DHYPERSNN_ENABLE_TRACE"] + cmd[1:], capture_output=True).returncode == 0


def test_exported_directory_compiles_alone(tmp_path, example_model_path, gcc):
    from hypersnn_codegen.codegen.formats import export

    out = tmp_path / "out"
    files = export(example_model_path, out)
    assert sorted(p.name for p in files) == ["hypersnn_runtime.h", "snn8_hdc.h"]
    src = tmp_path / "m.c"
    src.write_text('#include "snn8_hdc.h"\nint main(void) { float o[SNN8_HDC_N_INPUTS] = {0};'
                   " return snn8_hdc_act(o) < SNN8_HDC_N_ACTIONS ? 0 : 1; }\n")
    assert subprocess.run([gcc, "-std=c99", *STRICT, "-I", str(out), str(src), "-o", str(tmp_path / "m")]).returncode == 0
    assert subprocess.run([str(tmp_path / "m")]).returncode == 0


def test_action_entries_skip_neurons_that_cannot_reach_the_action(example_model_path):
    """CartPole's HDC keeps one position, so one of the ten neurons can change the action:
    the action entries compute only it (the trace entries compute all ten; every C test
    above checks both against the reference)."""
    m = hypersnn_codegen.load(example_model_path)
    live = m.live_neurons()
    assert len(live) == 1 and live[0].tolist() == [int(m.output.positions[0]) % 10]
    header = render(m, "pole")["pole.h"]
    assert "pole_l0_live[1]" in header


@pytest.mark.parametrize("fan_in,flush", [(64, 0), (65, 64)])
def test_paired_accumulation_at_its_lane_bound(fan_in, flush, gcc):
    """Spike layers add two neurons' weights per 32-bit addition where T * n_in spikes of
    the widest weight span cannot carry across the 16-bit lanes (254 * 4 * 64 = 65024 <=
    65535): extreme weights with every input spiking at every step reach that sum and stay
    exact. One input more (260 spikes, 66040) and the C empties the lanes into 32-bit sums
    every 64 inputs (each input adds at most 4 * 254), exact too."""
    from dataclasses import replace

    from hypersnn_codegen.model.layers import SpikingLinear

    rng = np.random.default_rng(5)
    model = random_integer_model(rng, n_in=2, widths=[fan_in, 9], n_classes=3, T=4, output="readout")
    first, second = model.hidden
    # every first-layer neuron fires at every step for the inputs below
    first = replace(first, weight=np.full_like(first.weight, 127), bias=np.full_like(first.bias, 127),
                    threshold=np.ones_like(first.threshold))
    w = np.where(rng.random(second.weight.shape) < 0.5, -127, 127)
    w[0], w[1] = 127, -127  # neurons whose lanes sum to the highest and the lowest value
    second = SpikingLinear(weight=w, bias=second.bias, threshold=second.threshold, T=4, input_kind="spikes",
                           input_max=1, weight_bits=8)
    model = type(model)(model.quantizer, [first, second], model.output, model.info)
    assert second.paired.planes == 1 and second.paired.flush == flush
    assert second.paired.lane_bound == 254 * 4 * 64
    assert "_l1_paired[" in render(model, "lanes")["lanes.h"]
    compiled = CompiledModel(model, f"lanes{fan_in}")
    cmp = Comparison()
    obs = np.abs(rng.normal(0, 1, (2000, 2))).astype(np.float32) + 0.5
    tr = model.trace_batch(obs)
    assert tr["layer0_spikes"].all()  # 4 * fan_in spikes into layer 1
    compare(model, compiled, obs, cmp)
    compare(model, compiled, edge_observations(model, rng, combos=500), cmp)
    assert cmp.mismatches == 0, cmp.fields


def test_paired_lanes_put_the_live_neurons_first(gcc):
    """After HDC pruning, the action entries add only the words of the neurons that can
    reach the action (their lanes come first, in the `_order` table); the trace entries
    still compute every neuron. Both equal the reference."""
    from dataclasses import replace

    rng = np.random.default_rng(12)
    model = random_integer_model(rng, n_in=3, widths=[12, 20], n_classes=3, T=2, output="hdc")
    mask = np.zeros_like(model.output.mask)
    mask[[3, 17, 22, 31]] = 1  # positions of neurons 3, 17, 2, 11
    model.output.labels[0, [3, 17, 22, 31]] = 0
    model.output.labels[1, [3, 17, 22, 31]] = 1
    model = type(model)(model.quantizer, model.hidden, replace(model.output, mask=mask), model.info)
    live = model.live_neurons()[1]
    assert live.tolist() == [2, 3, 11, 17] and model.hidden[1].paired is not None
    header = render(model, "ordered")["ordered.h"]
    assert "ordered_l1_order[20] HSNN_FLASH = {\n    2, 3, 11, 17, 0, 1, 4," in header
    cmp = _edge_and_random(model, "ordered", rng)
    assert cmp.samples > 20000 and cmp.mismatches == 0, cmp.fields
