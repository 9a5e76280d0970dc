"""The generated C is never silently wrong at the edges of what it accepts (issue 17):
index tables and counters wide enough for every size, integer entries exact for every
value of their input type, observations of the wrong shape refused, FLT_EVAL_METHOD 16
accepted, and names that differ only in case kept apart."""

import re
import shutil
import subprocess

import numpy as np
import pytest

from hypersnn_codegen.codegen.render import (check_name, macro_prefix, render, render_harness, render_shim,
                                             write_files)
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.model.layers import (HammingClassifier, InputQuantizer, IntegerReadout, SpikingLinear,
                                     counter_ctype, index_ctype, unsigned_ctype)
from hypersnn_codegen.model.reference import IntegerModel
from hypersnn_codegen.backends.host_c import CompiledModel
from hypersnn_codegen.backends.trace import as_integers, flatten
from hypersnn_codegen.evaluation.verify import Comparison, compare

from conftest import random_float_model, random_integer_model

STRICT = ["-Wall", "-Wextra", "-Wpedantic", "-Werror"]
C_EXTRA = ["-Wconversion", "-Wsign-conversion", "-Wshadow", "-Wdouble-promotion", "-Wcast-qual",
           "-Wstrict-prototypes"]


# ------------------------------------------------------------------ item 2: index and counter types

def test_index_and_counter_types_switch_exactly_at_their_limits():
    assert index_ctype(0) == index_ctype(65535) == "uint16_t"  # never narrower: shipped headers keep uint16_t
    assert index_ctype(65536) == "uint32_t"
    assert unsigned_ctype(64) == unsigned_ctype(255) == "uint8_t" and unsigned_ctype(256) == "uint16_t"
    assert counter_ctype(32767) == "int" and counter_ctype(32768) == "int32_t"  # int is 16 bits on AVR
    with pytest.raises(HypersnnError):
        counter_ctype(2**31)


def _spiking(rng, n_in, n_out, T, first, zero_columns=None):
    """A layer with 8-bit weights whose neurons fire on some inputs and not on others."""
    w = rng.integers(-127, 128, (n_out, n_in))
    if zero_columns is not None:
        w[:, zero_columns] = 0
    bias = rng.integers(-20, 21, n_out)
    theta = rng.integers(1, 64 if first else 4, n_out)
    return SpikingLinear(weight=w, bias=bias, threshold=theta, T=T, input_kind="integer" if first else "spikes",
                         input_max=127 if first else 1, weight_bits=8)


def _wide_model(kind: str, width: int, rng) -> IntegerModel:
    """One input and a layer of `width` neurons, with the neurons on both sides of index
    65,535 live and others pruned, so that every index table and active list holds indices
    up to width - 1:
      readout: 1 -> width -> readout          (_l0_live, _out_live_in, active[])
      hdc:     1 -> width -> 2 -> HDC         (_l0_live, _l1_live_in, active[])
      paired:  1 -> 1 -> width -> readout     (_l1_order of the paired layer, _out_live_in)"""
    quant = InputQuantizer(scale=np.array([127.0], dtype=np.float32), bits=8)
    dead = rng.random(width) < 0.5  # neurons that cannot reach the action
    dead[[width - 1, 65535 % width, 7]] = False
    info = {"task": "test", "config": "wide", "input_range": [1.0]}
    if kind == "readout":
        hidden = [_spiking(rng, 1, width, 2, True)]
        w = rng.integers(-127, 128, (3, width))
        w[:, dead] = 0
        out = IntegerReadout(weight=w, bias=rng.integers(-5, 6, 3), T=2, weight_bits=8)
    elif kind == "hdc":
        hidden = [_spiking(rng, 1, width, 1, True), _spiking(rng, width, 2, 1, False, zero_columns=dead)]
        labels = np.array([[0, 1], [1, 0]], dtype=np.uint8)
        out = HammingClassifier(labels=labels, mask=np.ones(2, dtype=np.uint8))
    else:
        first = SpikingLinear(weight=np.array([[100]]), bias=np.array([0]), threshold=np.array([50]), T=1,
                              input_kind="integer", input_max=127, weight_bits=8)
        hidden = [first, _spiking(rng, 1, width, 1, False)]
        w = rng.integers(-127, 128, (2, width))
        w[:, dead] = 0
        out = IntegerReadout(weight=w, bias=np.array([0, 0]), T=1, weight_bits=8)
    return IntegerModel(quant, hidden, out, info)


@pytest.mark.parametrize("width", [65536, 65537])
@pytest.mark.parametrize("kind", ["readout", "hdc", "paired"])
def test_wide_layers_index_every_neuron(kind, width, gcc, monkeypatch):
    """65,536 neurons (largest index 65,535) still fit uint16_t; one more and every index
    table and the active spike list widen to uint32_t; the loop counters are int32_t (past
    32,767) in both. With 65,537 the C's trace, act and act_q equal the reference (with
    uint16_t indices, neuron 65,536 + k was read as k). (65,536 is only rendered: its
    uint16_t tables are what every header had; a compile costs ~10 s at this size.) The
    paired layer's table of 32,769 words per input is just above PairedWeights'
    MAX_TABLE_BYTES, which is lifted here: the indices of its lane order are under test."""
    from hypersnn_codegen.model.layers.paired import PairedWeights

    monkeypatch.setattr(PairedWeights, "MAX_TABLE_BYTES", 1 << 20)
    rng = np.random.default_rng(width)
    model = _wide_model(kind, width, rng)
    header = render(model, "wide")["wide.h"]
    wide_index = "uint32_t" if width > 65536 else "uint16_t"
    tables = {t: c for c, t in re.findall(r"static const (\w+) wide_(\w+_(?:live|live_in|order))\[", header)}
    expected = {"readout": {"l0_live", "out_live_in"}, "hdc": {"l0_live", "l1_live_in"},
                "paired": {"l1_order", "out_live_in"}}[kind]
    assert set(tables) == expected and set(tables.values()) == {wide_index}, tables
    assert re.search(rf"\b{wide_index} active\[", header)
    assert re.search(r"^    int32_t i, j, t\b", header, re.M) and "int32_t n_active" in header
    if kind == "paired":
        assert model.hidden[1].paired is not None
    if width == 65536:
        return
    compiled = CompiledModel(model, f"wide_{kind}", extra_flags=("-O1",))
    obs = np.concatenate([np.linspace(-1.2, 1.2, 49), [0.5, -0.0, np.inf, -np.inf, np.nan]]).astype(np.float32)
    cmp = Comparison()
    compare(model, compiled, obs.reshape(-1, 1), cmp)
    assert cmp.mismatches == 0, (cmp.fields, cmp.first)
    xq = np.arange(-128, 128).reshape(-1, 1)
    assert (compiled.act_q_batch(xq) == model.act_q_batch(xq)).all()


def test_hdc_positions_fit_uint16_up_to_the_largest_dimension_accepted():
    """HDC positions stay uint16_t: a query of 65,535 positions renders (largest position
    65,534), one of 65,536 is refused in one line, as the checkpoint validator refuses it."""
    rng = np.random.default_rng(2)
    for width, ok in ((65535, True), (65536, False)):
        quant = InputQuantizer(scale=np.array([127.0], dtype=np.float32), bits=8)
        labels = np.zeros((2, width), dtype=np.uint8)
        labels[1, [0, width - 1]] = 1
        mask = (labels[0] != labels[1]).astype(np.uint8)
        model = IntegerModel(quant, [_spiking(rng, 1, width, 1, True)], HammingClassifier(labels=labels, mask=mask),
                             {"task": "test", "config": "hdc", "input_range": [1.0]})
        if ok:
            header = render(model, "dim")["dim.h"]
            assert f"static const uint16_t dim_hdc_position[2] HSNN_FLASH = {{\n    0, {width - 1}\n}};" in header
        else:
            with pytest.raises(HypersnnError, match="HDC query dimension above 65535"):
                render(model, "dim")


def test_small_models_keep_int_counters_and_uint16_indices():
    """A model whose loops stay within 32,767 keeps `int` counters (the headers of every
    shipped model are unchanged), and one past it gets int32_t."""
    rng = np.random.default_rng(3)
    small = render(random_integer_model(rng, n_in=3, widths=[5, 4], T=2), "small")["small.h"]
    assert "    int i, j, t" in small and "uint16_t active[" in small
    assert "int32_t i" not in small
    big = random_integer_model(rng, n_in=1, widths=[8192], T=4, output="readout")  # T * width = 32,768
    assert "    int32_t i, j, t" in render(big, "big")["big.h"]
    flt = render(random_float_model(rng, n_in=2, widths=[32768], n_classes=2), "flt")["flt.h"]
    assert "    int32_t i, j;" in flt and "action = (int)j;" in flt


def test_spike_counts_widen_past_255_steps(gcc):
    """A neuron's spike count holds T: uint8_t up to T = 255 (the checkpoint allows 64), and
    a wider type beyond, in the C and the trace layout alike."""
    rng = np.random.default_rng(4)
    model = random_integer_model(rng, n_in=2, widths=[3], T=300, output="readout")
    model.hidden[0].threshold[:] = 1  # fire at every step for positive currents: counts up to 300
    assert model.trace_fields()[3].name == "layer0_counts" and model.trace_fields()[3].ctype == "uint16_t"
    assert "uint16_t count = 0;" in render(model, "steps")["steps.h"]
    compiled = CompiledModel(model, "steps")
    obs = np.concatenate([rng.normal(0, 3, (200, 2)), [[5.0, 5.0], [-5.0, -5.0]]]).astype(np.float32)
    cmp = Comparison()
    compare(model, compiled, obs, cmp)
    assert cmp.mismatches == 0, cmp.fields
    assert model.trace_batch(obs)["layer0_counts"].max() > 255


# ------------------------------------------------------------------ item 3: the integer entries saturate

def _hostile_input_model(bits: int, n_in: int, rng) -> IntegerModel:
    """Weights so large (2^28 for two 4-bit inputs) that the first layer's int32 accumulator
    provably holds the inputs within [-qmax, qmax] and overflows beyond (at 127: 2^35)."""
    qmax = 2 ** (bits - 1) - 1
    w_max = 2**29 // (n_in * qmax)  # T * current + threshold < 2^31
    quant = InputQuantizer(scale=rng.uniform(5, 60, n_in).astype(np.float32), bits=bits)
    w = np.where(rng.random((3, n_in)) < 0.5, -w_max, w_max)
    first = SpikingLinear(weight=w, bias=rng.integers(-1000, 1000, 3), threshold=rng.integers(1, 2**28, 3),
                          T=2, input_kind="integer", input_max=qmax, weight_bits=32)
    assert first.acc_ctype == "int32_t"  # the proof holds for the saturated range only
    second = SpikingLinear(weight=rng.integers(-100, 101, (2, 3)), bias=rng.integers(-5, 6, 2),
                           threshold=rng.integers(1, 100, 2), T=2, input_kind="spikes", input_max=1,
                           weight_bits=32)
    out = IntegerReadout(weight=rng.integers(-100, 101, (3, 2)), bias=rng.integers(-5, 6, 3), T=2, weight_bits=32)
    return IntegerModel(quant, [first, second], out,
                        {"task": "test", "config": "test", "input_range": list(qmax / quant.scale.astype(float))})


def _run_integer_entries(model, name, rows, tmp_path, cc) -> np.ndarray:
    """act_q and trace_q of the C, built with UndefinedBehaviorSanitizer (any report stops
    it), on every row: [N, 1 + trace length] (act_q's action, then the trace flattened)."""
    d = tmp_path / name
    write_files(render(model, name), d)
    fields = model.trace_fields()
    prints = "\n".join(
        f'        for (i = 0; i < {f.size}; ++i) printf(" %lld", (long long)tr.{f.name}[i]);' if f.shape else
        f'        printf(" %lld", (long long)tr.{f.name});' for f in fields)
    n = model.n_inputs
    (d / "main.c").write_text(f"""#define HYPERSNN_ENABLE_TRACE
#include <stdio.h>
#include "{name}.h"
int main(void)
{{
    long v[{n}];
    int i;
    while (scanf("{' '.join(['%ld'] * n)}", {', '.join(f'&v[{k}]' for k in range(n))}) == {n}) {{
        {name}_input_t xq[{n}];
        {name}_trace_t tr;
        for (i = 0; i < {n}; ++i) xq[i] = ({name}_input_t)v[i];
        printf("%d", {name}_act_q(xq));
        (void){name}_trace_q(xq, &tr);
{prints}
        printf("\\n");
    }}
    return 0;
}}
""")
    exe = d / "run"
    build = subprocess.run([cc, "-std=c99", "-O1", *STRICT, "-fsanitize=undefined", "-fno-sanitize-recover=all",
                            "-I", str(d), str(d / "main.c"), "-o", str(exe)], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    text = "\n".join(" ".join(map(str, r)) for r in rows.tolist()) + "\n"
    run = subprocess.run([str(exe)], input=text, capture_output=True, text=True)
    assert run.returncode == 0 and not run.stderr, run.stderr[-2000:]  # no UBSan report
    return np.loadtxt(run.stdout.splitlines(), dtype=np.int64, ndmin=2)


@pytest.mark.parametrize("bits,n_in", [(4, 2), (8, 2), (4, 9), (16, 1)],
                         ids=["4-bit", "8-bit", "4-bit-loop", "16-bit"])
def test_integer_entries_saturate_every_value_of_their_type(bits, n_in, tmp_path, gcc):
    """act_q and trace_q on every value of NAME_input_t (every pair for two inputs; for
    nine, every value in every input, and random rows): no undefined behaviour, and the
    action and the whole trace (input_q saturated to [-qmax, qmax]) equal the reference."""
    rng = np.random.default_rng(bits * 10 + n_in)
    model = _hostile_input_model(bits, n_in, rng)
    ctype = model.quantizer.ctype
    lo, hi = {"int8_t": (-128, 127), "int16_t": (-32768, 32767)}[ctype]
    values = np.arange(lo, hi + 1)
    if n_in == 2:
        rows = np.stack(np.meshgrid(values, values), axis=-1).reshape(-1, 2)
    elif n_in == 1:
        rows = values.reshape(-1, 1)
    else:
        rows = np.concatenate([np.repeat(values[:, None], n_in, axis=1), rng.integers(lo, hi + 1, (5000, n_in)),
                               np.where(rng.random((500, n_in)) < 0.5, lo, hi)])
    got = _run_integer_entries(model, f"sat{bits}_{n_in}", rows, tmp_path, gcc)
    ref = model.trace_q_batch(rows)
    assert np.abs(ref["input_q"]).max() == model.quantizer.qmax  # saturated, and reached
    expected = np.concatenate([ref["action"][:, None], flatten(as_integers(ref, model.trace_fields()),
                                                              model.trace_fields())], axis=1)
    assert got.shape == expected.shape
    assert (got == expected).all(), np.argwhere(got != expected)[:5]
    assert (model.act_q_batch(rows) == ref["action"]).all()
    header = render(model, "h")["h.h"]
    assert ("> 7) ? 7" in header) == (bits == 4)  # from above only where the type exceeds qmax


def test_reference_integer_entries_saturate_and_refuse_what_the_c_type_cannot_hold():
    rng = np.random.default_rng(5)
    model = random_integer_model(rng, n_in=2, widths=[4], T=2, input_bits=4)
    assert model.quantizer.ctype == "int8_t" and model.quantizer.qmax == 7
    assert model.act_q([127, -128]) == model.act_q([7, -7])
    assert model.trace_q([100, -100])["input_q"].tolist() == [7, -7]
    assert model.trace_q_batch([[-128, 127]])["input_q"].tolist() == [[-7, 7]]
    assert model.act_q([3.0, -2.0]) == model.act_q([3, -2])  # integral floats are integers
    for bad, message in (([128, 0], r"input 128 is outside int8_t \(-128\.\.127\)"),
                         ([0, -129], r"input -129 is outside int8_t"),
                         ([0.5, 0], r"expected integers, got 0\.5"),
                         ([np.nan, 0], "expected integers"),
                         (np.array([2**64 - 1, 0], dtype=np.uint64), "is outside int8_t")):
        with pytest.raises(HypersnnError, match=message):
            model.act_q(bad)
    with pytest.raises(HypersnnError, match="outside int8_t"):
        model.act_q_batch([[0, 0], [0, 300]])


# ------------------------------------------------------------------ item 9: the shape of an observation

@pytest.mark.parametrize("kind", ["integer", "float"])
def test_observations_of_the_wrong_shape_or_not_numbers_are_refused(kind):
    rng = np.random.default_rng(6)
    model = (random_integer_model(rng, n_in=3, widths=[4], T=2) if kind == "integer"
             else random_float_model(rng, n_in=3, widths=[4], n_classes=2))
    good = [0.1, -0.2, 0.3]
    assert model.act(good) == model.act(np.array(good, dtype=np.float32)) == int(model.act_batch([good])[0])
    single = [(0.1, r"expected one observation of shape \(3,\), got shape \(\)"),
              ("0.1", "expected numbers, got strings"),
              ([0.1, 0.2], r"shape \(3,\), got shape \(2,\)"),
              ([0.1, 0.2, 0.3, 0.4], r"got shape \(4,\)"),
              ([good, good], r"got shape \(2, 3\)"),
              (["0.1", "0.2", "0.3"], "got strings"),
              ([0.1, [0.2], 0.3], "ragged"),
              ([0.1, None, 0.3], "object values"),
              ([1j, 0, 0], "complex128 values")]
    for entry in (model.act, model.trace) + ((model.act_q, model.trace_q) if kind == "integer" else ()):
        for bad, message in single:
            with pytest.raises(HypersnnError, match=message) as err:
                entry(bad)
            assert "\n" not in str(err.value) and str(err.value).startswith(entry.__name__ + ":")
    batch = [(np.zeros((5, 4)), r"shape \(N, 3\) or \(3,\), got shape \(5, 4\)"),
             (np.zeros((2, 3, 1)), r"got shape \(2, 3, 1\)"),
             (np.zeros(4), r"got shape \(1, 4\)"),
             (np.array([["a", "b", "c"]]), "got strings")]
    for entry in (model.act_batch, model.trace_batch) + ((model.act_q_batch, model.trace_q_batch)
                                                        if kind == "integer" else ()):
        for bad, message in batch:
            with pytest.raises(HypersnnError, match=message):
                entry(bad)
        assert len(entry(np.zeros((0, 3)))["action"] if "trace" in entry.__name__ else entry(np.zeros((0, 3)))) == 0


# ------------------------------------------------------------------ item 10: FLT_EVAL_METHOD 16

def _flt_eval_method(cmd: list[str], tmp_path) -> int:
    src = tmp_path / "fem.c"
    src.write_text("#include <float.h>\nint flt_eval_method = FLT_EVAL_METHOD;\n")
    out = subprocess.run([*cmd, "-E", str(src)], capture_output=True, text=True, check=True).stdout
    return int(re.search(r"flt_eval_method = \(?(-?\d+)\)?;", out).group(1))


@pytest.mark.parametrize("cmd", [
    ["arm-none-eabi-gcc", "-std=gnu11", "-mcpu=cortex-m55", "-mfloat-abi=hard", "-mthumb", "-ffreestanding"],
    ["gcc", "-std=gnu11", "-march=sapphirerapids"],
], ids=["cortex-m55", "avx512-fp16"])
def test_float_header_accepts_flt_eval_method_16(cmd, tmp_path):
    """GNU modes on cores with _Float16 arithmetic set FLT_EVAL_METHOD to 16, which
    evaluates float in float: the mlp-fp32 header compiles there (it used to #error)."""
    if shutil.which(cmd[0]) is None:
        pytest.fail(f"{cmd[0]} is required")
    assert _flt_eval_method(cmd, tmp_path) == 16
    model = random_float_model(np.random.default_rng(7), n_in=3, widths=[5], n_classes=2)
    write_files(render(model, "base"), tmp_path / "base")
    (tmp_path / "t.c").write_text('#include "base.h"\nint use(const float *o);\nint use(const float *o) '
                                  "{ return base_act(o); }\n")
    r = subprocess.run([*cmd, "-O2", "-ffp-contract=off", *STRICT, "-I", str(tmp_path / "base"), "-c",
                        str(tmp_path / "t.c"), "-o", str(tmp_path / "t.o")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_float_header_still_refuses_wider_evaluation(tmp_path, gcc):
    """x87 arithmetic (FLT_EVAL_METHOD 2) evaluates float in long double: refused."""
    cmd = [gcc, "-std=c99", "-mfpmath=387"]
    assert _flt_eval_method(cmd, tmp_path) == 2
    model = random_float_model(np.random.default_rng(8), n_in=2, widths=[3], n_classes=2)
    write_files(render(model, "base"), tmp_path / "base")
    (tmp_path / "t.c").write_text('#include "base.h"\n')
    r = subprocess.run([*cmd, "-I", str(tmp_path / "base"), "-c", str(tmp_path / "t.c"), "-o",
                        str(tmp_path / "t.o")], capture_output=True, text=True)
    assert r.returncode != 0 and "needs float arithmetic evaluated in single precision" in r.stderr


# ------------------------------------------------------------------ item 12: names that differ in case

def test_macro_prefix_keeps_lowercase_names_and_separates_case():
    assert macro_prefix("snn8_hdc") == "SNN8_HDC" and macro_prefix("policy") == "POLICY"
    assert macro_prefix("Policy") == "POLICY_c1" and macro_prefix("snn8_T4") == "SNN8_T4_c20"
    names = ["policy", "Policy", "POLICY", "pOLICY", "policy_c1", "POLICY_c1", "policy_C1", "Policy_c1",
             "a", "A", "ab", "aB", "Ab", "AB", "ab_c3", "x" * 48, "X" * 48]
    prefixes = [macro_prefix(check_name(n)) for n in names]
    assert len(set(prefixes)) == len(names)  # one prefix per exact name
    assert all(re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", p) for p in prefixes)


@pytest.mark.parametrize("compiler", ["gcc", "clang", "g++"])
def test_two_models_differing_in_case_work_in_one_program(compiler, tmp_path):
    """`Policy` and `policy` in one translation unit (and a second one): separate header
    guards and macros, both usable, warning-free, linked, each equal to its reference."""
    if shutil.which(compiler) is None:
        pytest.fail(f"{compiler} is required")
    rng = np.random.default_rng(9)
    upper = random_integer_model(rng, n_in=3, widths=[4], n_classes=2, T=2)
    lower = random_integer_model(rng, n_in=2, widths=[5], n_classes=3, T=3)
    write_files(render(upper, "Policy"), tmp_path / "upper")
    write_files(render(lower, "policy"), tmp_path / "lower")
    head = (tmp_path / "upper" / "Policy.h").read_text()
    assert "#ifndef HYPERSNN_MODEL_POLICY_c1_H" in head and "#define POLICY_c1_N_INPUTS 3" in head
    assert "#define POLICY_N_INPUTS 2" in (tmp_path / "lower" / "policy.h").read_text()
    obs_u, obs_l = [0.3, -0.1, 0.2], [-0.4, 0.25]
    ext = "cpp" if compiler == "g++" else "c"
    (tmp_path / f"a.{ext}").write_text(
        '#include "Policy.h"\n#include "policy.h"\n#include "Policy.h"\n'
        "int both(void);\n"
        "int both(void) {\n"
        f"    float u[POLICY_c1_N_INPUTS] = {{ {', '.join(f'{v}f' for v in obs_u)} }};\n"
        f"    float l[POLICY_N_INPUTS] = {{ {', '.join(f'{v}f' for v in obs_l)} }};\n"
        "    return Policy_act(u) * 10 + policy_act(l) + 100 * (POLICY_c1_N_ACTIONS * 10 + POLICY_N_ACTIONS);\n}\n")
    (tmp_path / f"main.{ext}").write_text('#include "policy.h"\n#include "Policy.h"\n#include <stdio.h>\n'
                                          "int both(void);\nint main(void) { printf(\"%d\\n\", both()); return 0; }\n")
    flags = [f"-std={'c++17' if ext == 'cpp' else 'c99'}", "-O2", *STRICT, *(C_EXTRA if ext == "c" else [])]
    exe = tmp_path / "prog"
    r = subprocess.run([compiler, *flags, "-I", str(tmp_path / "upper"), "-I", str(tmp_path / "lower"),
                        str(tmp_path / f"a.{ext}"), str(tmp_path / f"main.{ext}"), "-o", str(exe)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = int(subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout)
    assert out == 100 * 23 + upper.act(obs_u) * 10 + lower.act(obs_l)


def test_mcu_harness_and_verify_shim_use_the_case_encoded_prefix(tmp_path, gcc):
    """The test firmware (rendered by mcu.py with the name alone) and the verify shim build
    against a mixed-case header: here, the firmware's check mode compiled for the host."""
    model = random_integer_model(np.random.default_rng(10), n_in=2, widths=[3], T=2)
    write_files(render(model, "snn8_T4"), tmp_path)
    harness = render_harness(model, "snn8_T4")
    (tmp_path / "harness.c").write_text(harness)
    (tmp_path / "hsnn_inputs.h").write_text("#define HSNN_N_INPUTS 1u\n"
                                            "static const uint32_t hsnn_inputs[1][2] = {{0u, 0u}};\n")
    r = subprocess.run([gcc, "-std=c99", *STRICT, "-DHSNN_MODE_CHECK", "-I", str(tmp_path), "-c",
                        str(tmp_path / "harness.c"), "-o", str(tmp_path / "h.o")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "SNN8_T4_c20_N_INPUTS" in render_shim(model, "snn8_T4")
    CompiledModel(model, "snn8_T4")  # the shim compiles against the header
