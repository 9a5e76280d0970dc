"""The shape of the generated C: one function per layer, control entries without trace
code, the scratch-buffer entries and NAME_SCRATCH_BYTES, lines of at most 100 columns."""

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import hypersnn_codegen
from hypersnn_codegen.backends.host_c import SANITIZE_FLAGS
from hypersnn_codegen.codegen.render import RUNTIME_HEADER, default_name, render, write_files
from hypersnn_codegen.codegen.resources import runtime_dir

from conftest import random_float_model, random_integer_model

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = sorted(ROOT.glob("examples/*/*.pt"))
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wunused", "-Wshadow"]
TRACE_GUARD = "#ifdef HYPERSNN_ENABLE_TRACE"


def _header(model, name: str) -> str:
    return render(model, name)[f"{name}.h"]


def _code(text: str) -> str:
    """The C without its comments."""
    return re.sub(r"/\*.*?\*/", "", text, flags=re.S)


def _control_part(header: str) -> str:
    """What a firmware without HYPERSNN_ENABLE_TRACE compiles: the header before the trace
    section (the trace section is last, up to its #endif)."""
    assert header.count(TRACE_GUARD) == 1
    before, after = header.split(TRACE_GUARD)
    assert after.count("#endif /* HYPERSNN_ENABLE_TRACE */") == 1
    return before + after.split("#endif /* HYPERSNN_ENABLE_TRACE */")[1]


def _functions(code: str) -> dict[str, str]:
    """{name: body} of every function defined in code (bodies end at a '}' in column 0)."""
    return {m.group(1): m.group(2) for m in
            re.finditer(r"^(?:static inline|HSNN_INLINE) \w+ (\w+)\([^)]*\)\n\{\n(.*?)^\}", code,
                        flags=re.S | re.M)}


def _random_models():
    """Models reaching every variant of every template: HDC (complementary or not) and
    readout outputs, paired and unpaired spike layers, live-only layers, 32-bit inputs,
    float MLPs."""
    models = [random_integer_model(np.random.default_rng(seed)) for seed in range(8)]
    models.append(random_integer_model(np.random.default_rng(21), n_in=3, widths=[70, 9], n_classes=3, T=4,
                                       output="readout"))  # unpaired: 4 * 70 spikes overflow a lane
    models.append(random_integer_model(np.random.default_rng(22), n_in=4, widths=[3], n_classes=2, T=2,
                                       input_bits=32, weight_bits=32))
    models += [random_float_model(np.random.default_rng(seed)) for seed in (1, 2)]
    return models


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_shipped_headers_lines_at_most_100_columns(path):
    name = default_name(path)
    header = _header(hypersnn_codegen.load(path), name)
    long = [(k + 1, len(line)) for k, line in enumerate(header.splitlines()) if len(line) > 100]
    assert not long, f"{name}.h: lines over 100 columns (line, length): {long[:10]}"


def test_runtime_header_lines_at_most_100_columns():
    lines = (runtime_dir() / RUNTIME_HEADER).read_text().splitlines()
    assert len(lines) > 100 and max(len(line) for line in lines) <= 100


def test_the_line_check_can_fail():
    """A long table row of the old layout (16 UINT32_C words) is what the check reports."""
    row = "    { " + ", ".join(["UINT32_C(0x007D0023)"] * 16) + " },"
    assert len(row) > 100


def test_one_function_per_layer_called_in_order(example_model_path):
    """CartPole snn8-hdc: NAME_quantize, NAME_l0, NAME_hdc, each commented, and the entries
    call them in that order."""
    header = _header(hypersnn_codegen.load(example_model_path), "pole")
    functions = _functions(_code(_control_part(header)))
    for fn in ("pole_quantize", "pole_l0", "pole_hdc"):
        assert fn in functions
        assert re.search(r"\*/\n(static inline|HSNN_INLINE) \w+ " + fn + r"\(", header), f"{fn} has no comment"
    network = functions["pole_network"]
    assert network.index("pole_l0(xq, s0)") < network.index("return pole_hdc(s0)")
    assert "pole_network(xq)" in functions["pole_act"] and "pole_network(x)" in functions["pole_act_q"]
    scratch = functions["pole_network_scratch"]
    assert scratch.index("pole_l0(s->xq, s->s0)") < scratch.index("return pole_hdc_scratch(s->s0, s->query)")


def _params(code: str, fn: str) -> str:
    return re.search(r"^(?:static inline|HSNN_INLINE) \w+ " + fn + r"\(([^)]*)\)", code, flags=re.M).group(1)


def test_working_arrays_are_locals_of_the_stack_layer_functions():
    """LunarLander snn8-T4: the active-spike list is a local of NAME_l1 and NAME_out (passed
    in as an array, GCC recomputed its address at every stored spike: 2 instructions each
    on a Cortex-M4); their _scratch variants, which only the scratch entries call, take it
    from the caller's buffer. The traced twins keep it local too; the stack network
    declares only the layer outputs. The action entries pass spike counts (64 per layer:
    one list entry per input that spiked), the trace entries the spike trains (256)."""
    ll = _code(_header(hypersnn_codegen.load(ROOT / "examples/lunarlander/snn8-T4.pt"), "ll"))
    functions = _functions(ll)
    for fn, size in (("ll_l1", 64), ("ll_out", 64), ("ll_l1_traced", 256), ("ll_out_traced", 256)):
        assert "active" not in _params(ll, fn), fn
        assert functions[fn].startswith(f"    uint16_t active[{size}];\n"), fn
    for fn in ("ll_l1_scratch", "ll_out_scratch"):
        assert _params(ll, fn).endswith("uint16_t active[64]"), fn
    assert "active" not in functions["ll_network"] + functions["ll_network_traced"]
    assert "ll_l1_scratch(s->s0, s->s1, s->active)" in functions["ll_network_scratch"]
    assert "ll_l1_scratch" not in functions["ll_network"] + functions["ll_act"]


@pytest.mark.parametrize("k", range(12))
def test_control_entries_contain_no_trace_code(k, example_model_path):
    """Outside the trace section: no trace pointer, no test of one, no trace struct; every
    function there is a control function (traced twins exist only in the trace section)."""
    models = _random_models() + [hypersnn_codegen.load(example_model_path)]
    header = _header(models[k], "m")
    control = _code(_control_part(header))
    assert not re.search(r"\btr\b|_trace|NULL", control), re.search(r".*(\btr\b|_trace|NULL).*", control).group(0)
    assert "(void)" not in _code(header)  # no unused local silenced anywhere
    traced = _functions(_code(header.split(TRACE_GUARD)[1]))
    assert traced and all(fn.endswith(("_traced", "_trace", "_trace_q")) for fn in traced)


def _compile(cc, src: Path, inc: Path, out: Path, *flags):
    proc = subprocess.run([cc, *STRICT, *flags, "-I", str(inc), str(src), "-o", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
def test_no_unused_locals_with_and_without_the_trace(compiler, tmp_path):
    """Every variant of every layer template, control and traced, under -Wall -Wextra
    -Wunused -Werror: no local is unused or set but not read."""
    cc = shutil.which(compiler)
    if cc is None:
        pytest.fail(f"{compiler} is required")
    for k, model in enumerate(_random_models()):
        name = f"m{k}"
        write_files(render(model, name), tmp_path / name)
        calls = f"{name}_act(o)" + (f" + {name}_act_q(q)" if model.integer_entry else "")
        q = f"{name}_input_t q[{name.upper()}_N_INPUTS] = {{0}};" if model.integer_entry else ""
        src = tmp_path / f"{name}.c"
        src.write_text(f'#include "{name}.h"\nint main(void)\n{{\n    float o[{name.upper()}_N_INPUTS] = {{0}};\n'
                       f"    {q}\n"
                       "#ifdef HYPERSNN_ENABLE_TRACE\n"
                       f"    {name}_trace_t tr;\n    return {name}_trace(o, &tr) + {calls} < 0;\n"
                       "#else\n"
                       f"    return {calls} < 0;\n#endif\n}}\n")
        for trace in ([], ["-DHYPERSNN_ENABLE_TRACE"]):
            _compile(cc, src, tmp_path / name, tmp_path / name / "run", "-O1", "-Wunused-but-set-variable", *trace)


_SCRATCH_MAIN = """#include <stdio.h>
#include <stdlib.h>
#include "{name}.h"
/* The scratch entries on a heap buffer of exactly SIZE bytes (AddressSanitizer reports any
 * byte used beyond it), filled with noise before each call, against the stack entries. */
int main(void)
{{
    float o[{NAME}_N_INPUTS];
    unsigned char *buf = (unsigned char *)malloc(SIZE);
    unsigned seed = 12345u;
    long k, i, bad = 0;
    if (buf == NULL) {{
        return 3;
    }}
    for (k = 0; k < 3000; ++k) {{
{fill_q}        for (i = 0; i < {NAME}_N_INPUTS; ++i) {{
            seed = seed * 1103515245u + 12345u;
            o[i] = (float)((int)(seed >> 8) % 4001 - 2000) / (float)(1 + k % 300);
        }}
        for (i = 0; i < (long)SIZE; ++i) {{
            seed = seed * 1103515245u + 12345u;
            buf[i] = (unsigned char)(seed >> 16);
        }}
        bad += {name}_act_scratch(o, buf) != {name}_act(o);
{check_q}    }}
    free(buf);
    printf("%ld\\n", bad);
    return 0;
}}
"""

_FILL_Q = """        {name}_input_t xq[{NAME}_N_INPUTS];
        for (i = 0; i < {NAME}_N_INPUTS; ++i) {{
            seed = seed * 1103515245u + 12345u;
            xq[i] = ({name}_input_t)(seed >> 9); /* any value of the type: act_q saturates */
        }}
"""
_CHECK_Q = """        for (i = 0; i < (long)SIZE; ++i) {{
            buf[i] = (unsigned char)(buf[i] * 7u + 1u);
        }}
        bad += {name}_act_q_scratch(xq, buf) != {name}_act_q(xq);
"""


def _scratch_program(model, name: str, d: Path, size: str) -> Path:
    write_files(render(model, name), d)
    NAME = name.upper()
    fmt = dict(name=name, NAME=NAME)
    src = d / "scratch.c"
    src.write_text(f"#define SIZE ({size})\n" + _SCRATCH_MAIN.format(
        **fmt, fill_q=_FILL_Q.format(**fmt) if model.integer_entry else "",
        check_q=_CHECK_Q.format(**fmt) if model.integer_entry else ""))
    return src


@pytest.mark.parametrize("which", ["cartpole", "lunarlander", "readout", "float", "wide"])
def test_scratch_entries_fit_scratch_bytes_and_equal_the_stack_entries(which, tmp_path, gcc):
    """NAME_SCRATCH_BYTES is at least what the functions use: the scratch entries run on a
    buffer of exactly that size under AddressSanitizer, with noise in it before every call,
    and give the stack entries' action on every input."""
    model = {"cartpole": lambda: hypersnn_codegen.load(ROOT / "examples/cartpole/snn8-hdc.pt"),
             "lunarlander": lambda: hypersnn_codegen.load(ROOT / "examples/lunarlander/snn8-T4.pt"),
             "readout": lambda: random_integer_model(np.random.default_rng(3), n_in=5, widths=[20, 30, 7],
                                                     n_classes=4, T=3, output="readout"),
             "float": lambda: random_float_model(np.random.default_rng(4), n_in=6, widths=[30, 20], n_classes=3),
             "wide": lambda: random_integer_model(np.random.default_rng(5), n_in=4, widths=[6, 5], n_classes=3,
                                                  T=2, input_bits=32, weight_bits=32)}[which]()
    src = _scratch_program(model, "m", tmp_path, "M_SCRATCH_BYTES")
    _compile(gcc, src, tmp_path, tmp_path / "run", "-O1", *SANITIZE_FLAGS)
    run = subprocess.run([str(tmp_path / "run")], capture_output=True, text=True)
    assert run.returncode == 0 and not run.stderr, run.stderr[-3000:]
    assert run.stdout.strip() == "0"


def test_a_scratch_buffer_too_small_is_caught(tmp_path, gcc):
    """The check above can fail: one byte less than the working memory and AddressSanitizer
    reports the write beyond it."""
    model = hypersnn_codegen.load(ROOT / "examples/lunarlander/snn8-T4.pt")
    src = _scratch_program(model, "m", tmp_path, "sizeof(m_scratch_t) - 1")
    # (gcc sees it too, as -Wstringop-overflow: let it through to the run)
    _compile(gcc, src, tmp_path, tmp_path / "run", "-O1", *SANITIZE_FLAGS, "-Wno-stringop-overflow")
    run = subprocess.run([str(tmp_path / "run")], capture_output=True, text=True)
    assert run.returncode != 0 and "heap-buffer-overflow" in run.stderr


def test_scratch_bytes_is_the_working_memory(example_model_path):
    """CartPole snn8-hdc: 4 quantized inputs, 10 spikes and one query word: 18 bytes, 20
    with the struct's alignment (4, its uint32_t); LunarLander snn8-T4 has two spike
    buffers of spike counts and the active list (the readout's two words of lane sums are a
    local)."""
    header = _header(hypersnn_codegen.load(example_model_path), "pole")
    assert "#define POLE_SCRATCH_BYTES 20\n#define POLE_SCRATCH_ALIGN 4\n" in header
    assert re.search(r"typedef struct pole_scratch \{\n    uint32_t query\[1\];\n    int8_t xq\[4\];\n"
                     r"    uint8_t s0\[10\];\n\} pole_scratch_t;", header)
    ll = _header(hypersnn_codegen.load(ROOT / "examples/lunarlander/snn8-T4.pt"), "ll")
    members = dict((v, (t, int(n))) for t, v, n in re.findall(r"^    (\w+) (\w+)\[(\d+)\];$",
                                                              ll.split("typedef struct ll_scratch {")[1]
                                                              .split("} ll_scratch_t;")[0], flags=re.M))
    # the action entries pass spike counts, 64 per layer (the trace entries: 4 x 64 spikes)
    assert members == {"active": ("uint16_t", 64), "xq": ("int8_t", 8), "s0": ("uint8_t", 64),
                       "s1": ("uint8_t", 64)}
    assert "#define LL_SCRATCH_BYTES 264\n" in ll  # 128 + 8 + 64 + 64


def test_layer_functions_are_inlined_at_os_on_avr(example_model_path, tmp_path):
    """avr-gcc -Os kept CartPole's NAME_l0 and NAME_hdc out of line (1,074 -> 1,128 B of
    code): the layer functions are HSNN_INLINE (always_inline under GCC and clang), so
    an object calling both entries of each family defines no layer function."""
    cc = shutil.which("avr-gcc")
    if cc is None:
        pytest.fail("avr-gcc is required")
    header = _header(hypersnn_codegen.load(example_model_path), "pole")
    for fn in ("pole_l0", "pole_hdc", "pole_hdc_scratch"):
        assert re.search(r"^HSNN_INLINE \w+ " + fn + r"\(", header, flags=re.M), fn
    write_files(render(hypersnn_codegen.load(example_model_path), "pole"), tmp_path)
    src = tmp_path / "use.c"
    src.write_text('#include "pole.h"\nint use(const float *o, const int8_t *q, void *s);\n'
                   "int use(const float *o, const int8_t *q, void *s)\n{\n"
                   "    return pole_act(o) + pole_act_q(q) + pole_act_scratch(o, s) + pole_act_q_scratch(q, s);\n}\n")
    obj = tmp_path / "use.o"
    proc = subprocess.run([cc, *STRICT, "-Os", "-mmcu=atmega2560", "-ffunction-sections", "-I", str(tmp_path),
                           "-c", str(src), "-o", str(obj)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    symbols = subprocess.run([shutil.which("avr-nm") or "avr-nm", str(obj)], capture_output=True,
                             text=True).stdout
    assert re.search(r"^\w+ T use$", symbols, flags=re.M)
    assert not re.search(r"^\w+ [tT] pole_(l0|hdc)", symbols, flags=re.M), symbols  # (tables: r)
