"""The exported C on Cortex-M0+ and Cortex-M4F under QEMU: bit-exact with the reference,
and measured (flash, RAM, stack, instructions). Needs arm-none-eabi-gcc and
qemu-system-arm (scripts/setup-env.sh installs them)."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, random_integer_model, run_cli
from hypersnn_codegen.targets.registry import firmware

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
    assert "| instructions (act) mean / max | (act_q) mean / max |" in r.stdout.splitlines()[0]
    results = json.loads(out.read_text())["results"]
    assert len(results) == len(MODELS)
    for res in results:
        assert res["mismatches"] == 0 and res["inputs"]["trace"] == 500 and res["inputs"]["random"] == 1000
        assert res["inputs"]["edge"] > 1000
        assert res["flash_bytes"] > 0 and res["stack_bytes"] > 0 and res["instructions_per_inference"] > 0
        assert res["measured_inputs"] == {"trace": 32, "random": 16, "edge": 16}
        for q in ("", "_q") if "instructions_per_inference_q" in res else ("",):
            assert res[f"instructions_max{q}"] >= res[f"instructions_mean{q}"] > 0
            assert res[f"instructions_max{q}"] >= res[f"instructions_per_inference{q}"]
            assert res[f"instructions_max_input{q}"]["kind"] in res["measured_inputs"]


@pytest.mark.parametrize("target", ["cortex-m0plus", "cortex-m3", "cortex-m4f"])
def test_random_models_bit_exact_on_target(target):
    rng = np.random.default_rng(21)
    for bits in (8, 32):
        model = random_integer_model(rng, n_in=3, widths=[5, 4], n_classes=3, T=3, input_bits=bits,
                                     weight_bits=bits)
        fw = firmware(model, "rnd", target)
        obs = rng.normal(0, 3, (400, 3)).astype(np.float32)
        obs[::7, 1] = np.nan
        obs[::11, 2] = np.inf
        assert fw.check(obs)["mismatches"] == 0


@pytest.mark.parametrize("target", ["cortex-m4f", "avr"])
def test_a_changed_weight_is_caught_on_target(target):
    """Also through the AVR's per-field digests."""
    from hypersnn_codegen.model.reference import IntegerModel

    model = random_integer_model(np.random.default_rng(3), n_in=3, widths=[6], n_classes=2, T=2,
                                 output="readout")
    fw = firmware(model, "rnd", target)
    w = model.hidden[0].weight.copy()
    w[0, 0] += 1 if w[0, 0] < 100 else -1
    from dataclasses import replace
    fw.model = IntegerModel(model.quantizer, [replace(model.hidden[0], weight=w)], model.output)
    obs = np.random.default_rng(4).normal(0, 3, (300, 3)).astype(np.float32)
    res = fw.check(obs)  # the firmware runs the exported model, the reference the changed one
    assert res["mismatches"] > 0 and "layer0_current" in res["fields"]


def test_firmware_digest_follows_the_firmware_sources_only():
    """bench_mcu flags a stored figure as stale by this digest: equal for the same model,
    target and flags however often it is built, different when a weight, the target or
    the optimisation level changes."""
    from dataclasses import replace

    from hypersnn_codegen.model.reference import IntegerModel

    model = random_integer_model(np.random.default_rng(3), n_in=3, widths=[6], n_classes=2, T=2)
    digest = firmware(model, "rnd", "cortex-m0plus").sources_digest()
    assert firmware(model, "rnd", "cortex-m0plus").sources_digest() == digest
    w = model.hidden[0].weight.copy()
    w[0, 0] += 1 if w[0, 0] < 100 else -1
    changed = IntegerModel(model.quantizer, [replace(model.hidden[0], weight=w)], model.output)
    others = {firmware(changed, "rnd", "cortex-m0plus").sources_digest(),
              firmware(model, "rnd", "cortex-m4f").sources_digest(),
              firmware(model, "rnd", "avr").sources_digest(),
              firmware(model, "rnd", "cortex-m0plus", opt="-O2").sources_digest()}
    assert digest not in others and len(others) == 4


def test_only_the_target_registry_names_a_target():
    """A target is a row of targets/registry.py and its family's class: no other module of
    the package compares anything with a target's name (mcu.Firmware switched on
    `target == "avr"` in seven places, the mcu command in two more)."""
    import ast

    from hypersnn_codegen.targets.registry import TARGETS

    package = ROOT / "hypersnn_codegen"
    found = []
    for path in sorted(package.rglob("*.py")):
        if path == package / "targets" / "registry.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Compare) and any(isinstance(c, ast.Constant) and c.value in TARGETS
                                                     for c in ast.walk(node)):
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert found == []


def test_an_unknown_target_is_refused_in_one_line():
    from hypersnn_codegen.errors import HypersnnError

    model = random_integer_model(np.random.default_rng(1), n_in=2, widths=[3], n_classes=2, T=1)
    with pytest.raises(HypersnnError, match=r"^--target 'riscv': expected one of cortex-m0plus, .*avr$"):
        firmware(model, "rnd", "riscv")


def test_instruction_count_of_nothing_is_zero():
    import hypersnn_codegen

    m = hypersnn_codegen.load(MODELS[0])
    fw = firmware(m, "pole", "cortex-m0plus")
    o = np.array([[0.01, -0.02, 0.03, 0.1]], dtype=np.float32)
    assert fw.instructions(o, "none") == {"instructions": 0, "stack_bytes": 0}
    assert fw.instructions(o, "act_q")["instructions"] < fw.instructions(o, "act")["instructions"]
    assert fw.calls(np.repeat(o, 3, axis=0), "none") == {"actions": [0] * 3, "stack_bytes": [0] * 3,
                                                         "counts": [0] * 3}


def _single_stepped(fw, obs, entry):
    """One call's instructions as `mcu` counted them before the per-block log: QEMU
    single-stepping, one logged line per instruction, from the return of the first marker
    to the branch into the second."""
    import re

    elf = fw._measure_build(obs[:1], entry, "single-stepped")
    nm = fw._symbols(elf)
    log = fw.dir / "exec.log"
    fw._emulate(elf, ["-singlestep", "-d", "exec,nochain", "-D", str(log)], 600)
    pcs = [int(p, 16) for p in re.findall(r"^Trace \d+: 0x[0-9a-f]+ \[[0-9a-f]+/([0-9a-f]+)/", log.read_text(),
                                           flags=re.M)]
    begin, end = nm["hsnn_marker_begin"], nm["hsnn_marker_end"]
    k = pcs.index(begin)
    while begin <= pcs[k] < begin + 8:
        k += 1
    return pcs.index(end, k) - k - 1


@pytest.mark.parametrize("target", ["cortex-m0plus", "cortex-m4f"])
def test_per_call_counts_equal_single_stepping_one_input_at_a_time(target):
    """The counts of one firmware calling the entry on several inputs (summed from the
    blocks QEMU logs) are those of single-stepping each input alone: the soft-float float
    entry on the M0+, the integer entry, and an int8 MLP (library multiplications)."""
    import hypersnn_codegen
    from hypersnn_codegen.evaluation.verify import random_observations

    for path, entries in ((MODELS[0], ("act", "act_q")), (ROOT / "examples/cartpole/mlp-int8.pt", ("act",))):
        m = hypersnn_codegen.load(path)
        fw = firmware(m, "m", target)
        obs = random_observations(m, np.random.default_rng(2), 4)
        for entry in entries:
            calls = fw.calls(obs, entry)
            assert calls["counts"] == [_single_stepped(fw, obs[k:k + 1], entry) for k in range(len(obs))]
            assert calls["actions"] == [int(a) for a in m.act_batch(obs)]


@pytest.mark.parametrize("target,entry,first", [("cortex-m4f", "act", 124), ("cortex-m0plus", "act_q", 65)])
def test_cartpole_worst_case_over_the_measurement_inputs(target, entry, first):
    """The pinned CartPole snn8-hdc figures (docs/mcu.md's targets: M4F act 124, M0+ act_q
    65) are one call on the first closed-loop observation: instructions_per_inference (_q).
    Over the 64 measurement inputs the max is at least the mean and that first call, and a
    firmware measuring the input that gave the max alone counts it again."""
    import hypersnn_codegen
    from hypersnn_codegen.codegen.render import default_name
    from hypersnn_codegen.evaluation.on_target import measurement_inputs, observation_from_bits, run_mcu

    r = run_mcu(str(MODELS[0]), target, ["trace"], random_count=0)
    q = "_q" if entry == "act_q" else ""
    assert r[f"instructions_per_inference{q}"] == first
    assert r["measured_inputs"] == {"trace": 32, "random": 16, "edge": 16}
    most, mean = r[f"instructions_max{q}"], r[f"instructions_mean{q}"]
    assert most >= mean and most >= first and mean > 0
    worst = r[f"instructions_max_input{q}"]
    obs = observation_from_bits(worst["observation_bits"])
    m = hypersnn_codegen.load(MODELS[0])
    named = measurement_inputs(m, env_id="CartPole-v1")[worst["kind"]][worst["index"]]
    assert np.array_equal(obs[0].view(np.uint32), named.view(np.uint32))
    assert firmware(m, default_name(MODELS[0]), target).instructions(obs, entry)["instructions"] == most


@pytest.mark.parametrize("target", ["cortex-m0plus", "cortex-m3", "cortex-m4f", "avr"])
def test_library_flash_counts_the_soft_float_multiplication(target):
    """The float entry's one multiplication pulls in the soft-float routine wherever there
    is no FPU, and it is counted whatever its symbol looks like (weak on ARMv7-M, sizeless
    helpers on AVR); with an FPU, no library code."""
    import subprocess

    import hypersnn_codegen

    if target == "avr" and shutil.which("avr-gcc") is None:
        pytest.fail("avr-gcc is required (bash scripts/setup-env.sh installs it)")
    fw = firmware(hypersnn_codegen.load(MODELS[0]), "pole", target)
    sizes = fw.sizes(np.array([[0.01, -0.02, 0.03, 0.1]], dtype=np.float32))
    if target == "cortex-m4f":
        assert sizes["library_flash_bytes"] == 0
        return
    nm = "avr-nm" if target == "avr" else "arm-none-eabi-nm"
    out = subprocess.run([nm, "-S", str(fw.dir / "single" / "size.elf")], capture_output=True, text=True).stdout
    fmul = max(int(p[1], 16) for p in (line.split() for line in out.splitlines())
               if len(p) == 4 and p[3] in ("__aeabi_fmul", "__mulsf3", "__mulsf3x"))
    assert 0 < fmul <= sizes["library_flash_bytes"] < sizes["flash_bytes"]


@pytest.mark.parametrize("opt", ["-Os", "-O2"])
def test_header_compiles_for_avr_with_tables_in_flash(opt, tmp_path):
    """avr-gcc (8-bit, 16-bit int): warning-free under -Werror, and no table copied to RAM
    (HSNN_FLASH puts them in program memory, HSNN_RD_* reads them from there). A header
    for a model that does not fit the ATmega328P's 32 KB of flash (the digits FP32
    baseline's 38 KB) is built for the ATmega2560."""
    import subprocess

    import hypersnn_codegen
    from hypersnn_codegen.codegen.render import AVR_MACROS, render, table_sizes, write_files

    if shutil.which("avr-gcc") is None:
        pytest.fail("avr-gcc is required (bash scripts/setup-env.sh installs it)")
    paths = sorted(ROOT.glob("examples/*/*.pt"))  # every shipped model
    assert len(paths) >= 20
    big = []
    for k, path in enumerate(paths):
        name = f"m{k}"
        d = tmp_path / name
        write_files(render(hypersnn_codegen.load(path), name), d)
        (d / "t.c").write_text(f'#include "{name}.h"\nint use(const float *o);\n'
                               f"int use(const float *o) {{ return {name}_act(o); }}\n"
                               f"int main(void) {{ static float o[{name.upper()}_N_INPUTS]; return use(o); }}\n")
        elf = d / "t.elf"
        fits = sum(n for n, _ in table_sizes((d / f"{name}.h").read_text(), AVR_MACROS)) < 28_000
        if not fits:
            big.append(f"{path.parent.name}/{path.name}")
        r = subprocess.run(["avr-gcc", f"-mmcu={'atmega328p' if fits else 'atmega2560'}", "-std=c99", opt, "-Wall",
                            "-Wextra", "-Wpedantic", "-Werror", "-I", str(d), str(d / "t.c"), "-o", str(elf)],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        sizes = subprocess.run(["avr-size", "-A", str(elf)], capture_output=True, text=True).stdout
        data = [int(line.split()[1]) for line in sizes.splitlines() if line.startswith(".data ")]
        assert data in ([], [0]), sizes  # nothing initialised in RAM: the tables stay in flash
    assert big == ["digits/mlp-fp32.pt"]


@pytest.mark.parametrize("target", ["cortex-m0plus", "cortex-m3", "cortex-m4f"])
def test_every_shipped_header_compiles_on_arm_at_o2(target):
    """-O2 -Werror on each Cortex-M core, every shipped model (docs/mcu.md builds all of
    them at -Os, bench_mcu.py)."""
    import hypersnn_codegen

    for path in sorted(ROOT.glob("examples/*/*.pt")):
        m = hypersnn_codegen.load(path)
        firmware(m, "m", target, opt="-O2").build("SIZE", np.zeros((1, m.n_inputs), dtype=np.float32))


def test_shipped_models_bit_exact_on_avr(tmp_path):
    """8-bit AVR (ATmega2560 under simavr, int is 16 bits, tables in flash): CartPole and
    LunarLander on a recorded 500-step episode, random and edge inputs (the traces compared
    through one digest per field)."""
    if shutil.which("simavr") is None or shutil.which("avr-gcc") is None:
        pytest.fail("avr-gcc and simavr are required (bash scripts/setup-env.sh installs them)")
    out = tmp_path / "avr.json"
    r = run_cli("mcu", MODELS[0], MODELS[1], "--target", "avr", "--random", "1000", "--json", out)
    assert r.returncode == 0, r.stderr + r.stdout
    head = r.stdout.splitlines()[0]  # AVR counts CPU cycles, and the table and the JSON keys say so
    assert "| cycles (act) mean / max | (act_q) mean / max |" in head and "instructions" not in head
    for res in json.loads(out.read_text())["results"]:
        assert res["mismatches"] == 0 and res["inputs"]["trace"] == 500 and res["inputs"]["random"] == 1000
        assert res["inputs"]["edge"] > 1000
        assert res["unit"] == "cycles" and res["cycles_per_inference"] > res["cycles_per_inference_q"] > 0
        assert res["cycles_max"] >= res["cycles_mean"] > 0 and res["cycles_max_q"] >= res["cycles_mean_q"] > 0
        assert not any(key.startswith("instructions") for key in res)


def test_avr_cycles_of_a_call_do_not_depend_on_the_inputs_around_it():
    """Timed inside the harness's loop, avr-gcc placed the call's setup differently for one
    input and for several (CartPole snn8-hdc act_q: 670 cycles alone, 672 among six); the
    timed call now has a function of its own."""
    import hypersnn_codegen
    from hypersnn_codegen.evaluation.verify import random_observations

    if shutil.which("simavr") is None or shutil.which("avr-gcc") is None:
        pytest.fail("avr-gcc and simavr are required (bash scripts/setup-env.sh installs them)")
    m = hypersnn_codegen.load(MODELS[0])
    fw = firmware(m, "pole", "avr")
    obs = random_observations(m, np.random.default_rng(2), 6)
    for entry in ("act", "act_q"):
        calls = fw.calls(obs, entry)
        assert [fw.instructions(obs[k:k + 1], entry)["cycles"] for k in (0, 5)] == [calls["counts"][0],
                                                                                   calls["counts"][5]]
        assert calls["actions"] == [int(a) for a in m.act_batch(obs)] and min(calls["stack_bytes"]) > 0


@pytest.mark.parametrize("target", ["cortex-m0plus", "cortex-m4f"])
def test_example_firmware_builds_and_balances_the_pole(target, tmp_path):
    """examples/firmware: the copyable main loop, built with its Makefile, keeps a simulated
    CartPole up for all 500 steps on the emulated core."""
    import subprocess
    import sys
    from pathlib import Path

    if shutil.which("make") is None:
        pytest.fail("make is required (bash scripts/setup-env.sh installs it)")
    hypersnn = Path(sys.executable).parent / "hypersnn-codegen"
    r = subprocess.run(["make", "-s", "-C", str(ROOT / "examples/firmware"), f"TARGET={target}",
                        f"BUILD={tmp_path}", f"HYPERSNN={hypersnn}", "run"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr + r.stdout
    assert "cartpole: the pole is up after step 500 of 500" in r.stdout + r.stderr


def test_avr_build_stops_with_a_named_error_beyond_64_kb_of_tables(tmp_path):
    """Every table fits avr-gcc's 32,767-byte object limit, but together they pass the 64 KB
    that pgm_read_* can address: the header says so instead of reading wrong weights."""
    import subprocess

    from conftest import random_float_model
    from hypersnn_codegen.codegen.render import render, write_files

    if shutil.which("avr-gcc") is None:
        pytest.fail("avr-gcc is required (bash scripts/setup-env.sh installs it)")
    model = random_float_model(np.random.default_rng(3), n_in=90, widths=[90, 90], n_classes=2)  # 2 x 32,400 B
    files = render(model, "big")
    assert "pgm_read_* on AVR reaches only the first 65536 bytes of flash" in files["big.h"]
    write_files(files, tmp_path)
    (tmp_path / "t.c").write_text('#include "big.h"\nint main(void) { static float o[BIG_N_INPUTS]; '
                                  "return big_act(o); }\n")
    r = subprocess.run(["avr-gcc", "-mmcu=atmega2560", "-std=c99", "-Os", "-I", str(tmp_path), str(tmp_path / "t.c"),
                        "-o", str(tmp_path / "t.elf")], capture_output=True, text=True)
    assert r.returncode != 0 and "#error" in r.stderr and "reaches only the first 65536 bytes" in r.stderr
    # the same header builds for the host: the check is AVR's alone
    r = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-I", str(tmp_path),
                        str(tmp_path / "t.c"), "-o", str(tmp_path / "t")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def _wide_cartpole_checkpoint(path):
    """CartPole's FP32 baseline widened to 8192 hidden units: the output layer's 2 rows of
    8192 floats are 32 KB each, so no split into row tables brings them under avr-gcc's limit."""
    import torch

    from hypersnn_codegen.model.checkpoint import read, save

    ck = read(ROOT / "examples/cartpole/mlp-fp32.pt")
    ck["architecture"]["hidden"] = [8192]
    ck["float_params"]["hidden"] = [{"weight": torch.zeros(8192, 4), "bias": torch.zeros(8192)}]
    ck["float_params"]["output"] = {"weight": torch.zeros(2, 8192), "bias": torch.zeros(2)}
    save(ck, path)
    return path


def test_mcu_refuses_a_model_too_big_for_avr_in_one_line(tmp_path):
    """A table beyond avr-gcc's object limit: `mcu --target avr` says so in one line before
    building anything, prints no table and writes no JSON; avr-gcc itself stops at the
    header's #error naming the table."""
    import subprocess

    import hypersnn_codegen
    from hypersnn_codegen.codegen.render import render, write_files

    wide = _wide_cartpole_checkpoint(tmp_path / "wide.pt")
    out = tmp_path / "mcu.json"
    r = run_cli("mcu", wide, "--target", "avr", "--json", out)
    assert r.returncode != 0 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "wide.h cannot be built for AVR: table wide_l1_weight is 65536 bytes" in lines[0] \
        and "32767 bytes per object" in lines[0], r.stderr
    assert not out.exists()
    write_files(render(hypersnn_codegen.load(wide), "wide"), tmp_path / "c")
    (tmp_path / "t.c").write_text('#include "wide.h"\nint main(void) { static float o[4]; return wide_act(o); }\n')
    r = subprocess.run(["avr-gcc", "-mmcu=atmega2560", "-std=c99", "-Os", "-I", str(tmp_path / "c"),
                        str(tmp_path / "t.c"), "-o", str(tmp_path / "t.elf")], capture_output=True, text=True)
    first = next(line for line in r.stderr.splitlines() if "error" in line)
    assert r.returncode != 0 and "#error" in first and "avr-gcc allows at most 32767 bytes per object" in first


def test_digits_fp32_baseline_on_avr_keeps_its_tables_and_inputs_within_64_kb(tmp_path):
    """The digits FP32 baseline (38 KB of tables, its 128x64 layer in two row tables) builds
    for AVR, and the inputs compiled beside it get only the flash pgm_read_* still reaches:
    its batches are smaller than the 32,000 bytes a small model gets, and it is bit-exact.
    With the full 32,000 bytes the tables would end past 64 KB, and the build says so
    instead of reading other bytes."""
    import hypersnn_codegen
    from hypersnn_codegen.errors import HypersnnError

    if shutil.which("simavr") is None or shutil.which("avr-gcc") is None:
        pytest.fail("avr-gcc and simavr are required (bash scripts/setup-env.sh installs them)")
    m = hypersnn_codegen.load(ROOT / "examples/digits/mlp-fp32.pt")
    fw = firmware(m, "digits", "avr", workdir=str(tmp_path / "fw"))
    assert 20_000 < fw.input_bytes < 32_000
    obs = np.random.default_rng(5).uniform(-1, 17, (6, m.n_inputs)).astype(np.float32)
    res = fw.check(obs, jobs=1)
    assert res == {"inputs": 6, "mismatches": 0, "fields": []}
    fw.input_bytes = 32_000
    big = np.zeros((32_000 // (4 * m.n_inputs), m.n_inputs), dtype=np.float32)
    with pytest.raises(HypersnnError, match=r"table \w+ ends at flash byte \d+, beyond the 65536 bytes"):
        fw.build("CHECK", big, where=tmp_path / "big")


def test_trace_inputs_are_500_closed_loop_steps_across_episodes():
    """An Acrobot episode of a good policy ends within about 100 steps: the trace goes on
    with the episodes of the next seeds, and starts with the seed's own episode."""
    import hypersnn_codegen
    from hypersnn_codegen.evaluation.on_target import observations
    from hypersnn_codegen.envs.rollout import run_episodes

    m = hypersnn_codegen.load(ROOT / "examples/acrobot/snn8-hdc.pt")
    trace = observations(m, "trace", env_id="Acrobot-v1", seed=0)
    assert trace.shape == (500, m.n_inputs) and trace.dtype == np.float32
    first: list[np.ndarray] = []
    _, steps = run_episodes(m.act_batch, "Acrobot-v1", 1, 0, 500, on_step=lambda o, a: first.append(o))
    assert steps < 500
    assert np.array_equal(trace[:steps], np.concatenate(first))


def _main(*args):
    """The CLI in this process (for refusals that come before any build): exit status,
    stdout, stderr lines."""
    import contextlib
    import io

    from hypersnn_codegen.commands.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue().strip().splitlines()


@pytest.mark.parametrize("option,value", [("--target", ""), ("--target", " , "), ("--target", "cortex-m4f,,avr"),
                                          ("--target", "avr,avr"), ("--inputs", ""), ("--inputs", "trace,,edge"),
                                          ("--inputs", "edge,trace,edge")])
def test_mcu_refuses_an_empty_or_repeated_target_or_input_kind(option, value, tmp_path):
    """An empty list checked nothing and exited 0; an empty name between commas is a typo,
    not a shorter list; a name twice would run twice. One line, exit 2, nothing written."""
    out = tmp_path / "r.json"
    code, stdout, err = _main("mcu", MODELS[0], option, value, "--json", out)
    assert code == 2 and stdout == "" and len(err) == 1 and option in err[0], err
    assert not out.exists()


@pytest.mark.parametrize("target,packages", [
    ("avr", "gcc-avr avr-libc simavr"),
    ("cortex-m0plus", "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm")])
def test_a_missing_toolchain_names_the_targets_debian_packages(target, packages, tmp_path, monkeypatch):
    """Before any build: the packages of the target's own toolchain and the real setup
    command (there is no `setup-env.sh --mcu`)."""
    monkeypatch.setenv("PATH", str(tmp_path))  # no compiler, no emulator
    code, stdout, err = _main("mcu", MODELS[0], "--target", target)
    assert code == 2 and stdout == "" and len(err) == 1, err
    assert f"Debian packages {packages} (bash scripts/setup-env.sh installs them)" in err[0] and "--mcu" not in err[0]


def test_mcu_keep_copies_every_build_and_names_it_with_a_progress_bar(tmp_path):
    """--keep DIR: the firmware sources, the compiler commands and every build (ELF, map
    file, inputs) in DIR/MODEL-TARGET, named on stderr; a progress bar over the builds
    unless --quiet; a second run replaces the directory it made, and a directory of the
    user's is refused before anything is built."""
    keep = tmp_path / "keep"
    r = run_cli("mcu", MODELS[0], "--target", "cortex-m0plus", "--inputs", "trace", "--keep", keep)
    assert r.returncode == 0, r.stderr + r.stdout
    kept = keep / "snn8-hdc-cortex-m0plus"
    builds = ["base", "check-trace-0", "measure-act", "measure-act_q", "size"]
    assert sorted(p.name for p in kept.iterdir() if p.is_dir()) == builds
    for build in builds:
        elf = next((kept / build).glob("*.elf"))
        assert elf.read_bytes()[:4] == b"\x7fELF"
        assert elf.with_suffix(".map").stat().st_size > 0 and (kept / build / "hsnn_inputs.h").is_file()
    for source in ("harness.c", "snn8_hdc.h", "hypersnn_runtime.h", "startup.c", "microbit.ld", "sections.ld"):
        assert (kept / source).is_file(), source
    commands = (kept / "commands.txt").read_text()
    assert all(f"{b}: " in commands for b in builds) and "-mcpu=cortex-m0plus" in commands
    assert f"kept in {kept}" in r.stderr and ", ".join(builds) in r.stderr
    assert "snn8-hdc.pt on cortex-m0plus:" in r.stderr  # the progress bar

    (kept / "check-trace-0" / "stale.elf").write_bytes(b"")
    r = run_cli("mcu", MODELS[0], "--target", "cortex-m0plus", "--inputs", "trace", "--keep", keep, "--quiet")
    assert r.returncode == 0, r.stderr + r.stdout
    assert "on cortex-m0plus:" not in r.stderr and not (kept / "check-trace-0" / "stale.elf").exists()

    mine = tmp_path / "mine"
    (mine / "snn8-hdc-avr").mkdir(parents=True)
    (mine / "snn8-hdc-avr" / "notes.txt").write_text("the user's")
    code, stdout, err = _main("mcu", MODELS[0], "--target", "avr", "--keep", mine)
    assert code == 2 and stdout == "" and len(err) == 1 and "not made by mcu --keep" in err[0], err
    assert (mine / "snn8-hdc-avr" / "notes.txt").read_text() == "the user's"


def _make(*args, path=None, timeout=300):
    import os
    import subprocess

    env = dict(os.environ, PATH=path or os.environ["PATH"])
    return subprocess.run(["make", "-s", "-C", str(ROOT / "examples/firmware"), *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, env=env)


def _hypersnn():
    import sys
    from pathlib import Path

    return Path(sys.executable).parent / "hypersnn-codegen"


def test_example_firmware_rebuilds_when_model_is_switched_or_changed(tmp_path):
    """The export reruns when MODEL= names another file, also an older one (it ran only
    when the model was newer than the last export: the previous policy was built), and
    when the file's bytes change under an old date; not when nothing changed."""
    import os
    import shutil as sh

    from hypersnn_codegen.codegen.formats import export

    if shutil.which("make") is None:
        pytest.fail("make is required (bash scripts/setup-env.sh installs it)")
    build, header = tmp_path / "build", tmp_path / "build" / "policy" / "policy.h"
    a, b = ROOT / "examples/cartpole/snn8-hdc.pt", ROOT / "examples/cartpole/snn8.pt"

    def exported(model):  # the header an export of the model's file as it is now gives
        export(str(model), str(tmp_path / "expected"), "policy")
        return (tmp_path / "expected" / "policy.h").read_text()

    def build_with(model):
        r = _make(f"BUILD={build}", f"MODEL={model}", f"HYPERSNN={_hypersnn()}", "all")
        assert r.returncode == 0, r.stderr + r.stdout
        return header.stat().st_mtime_ns, (build / "firmware.elf").stat().st_mtime_ns

    first = build_with(a)
    assert header.read_text() == exported(a)
    second = build_with(b)
    assert header.read_text() == exported(b) != exported(a) and second[0] != first[0] and second[1] != first[1]
    assert build_with(b) == second  # the same model: no export, no link

    model = tmp_path / "model.pt"  # the same path, other bytes, an old date
    sh.copyfile(a, model)
    os.utime(model, ns=(1_000_000_000, 1_000_000_000))
    build_with(model)
    from_a = header.read_text()
    assert from_a == exported(model)
    sh.copyfile(b, model)
    os.utime(model, ns=(1_000_000_000, 1_000_000_000))
    build_with(model)
    assert header.read_text() == exported(model) != from_a


def test_example_firmware_refuses_a_policy_of_another_shape_at_compile_time(tmp_path):
    """An Acrobot policy (6 inputs, 3 actions) in the CartPole board (4 sensors, 2 actions)
    would leave two inputs uninitialised: the compile fails, the message names both checks."""
    r = _make(f"BUILD={tmp_path}", f"MODEL={ROOT / 'examples/acrobot/snn8-hdc.pt'}", f"HYPERSNN={_hypersnn()}", "all")
    assert r.returncode != 0
    assert "policy_N_INPUTS_must_equal_BOARD_N_SENSORS" in r.stderr, r.stderr
    assert "policy_N_ACTIONS_must_equal_BOARD_N_ACTIONS" in r.stderr
    assert not (tmp_path / "firmware.elf").exists()


def test_example_firmware_finds_the_venv_tool_or_says_how_to_get_it(tmp_path):
    """Without HYPERSNN= and without hypersnn-codegen on PATH (after the README's setup it
    is only in the repository's .venv): the Makefile uses the .venv's; with neither it says
    what to do in one line instead of make's Error 127."""
    import os

    path = os.pathsep.join(d for d in os.environ["PATH"].split(os.pathsep)
                           if d and not (Path(d) / "hypersnn-codegen").exists())
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    (venv / "bin" / "hypersnn-codegen").symlink_to(_hypersnn())
    r = _make(f"BUILD={tmp_path / 'a'}", f"VENV={venv}", "all", path=path)
    assert r.returncode == 0, r.stderr + r.stdout
    assert (tmp_path / "a" / "policy" / "policy.h").is_file()
    r = _make(f"BUILD={tmp_path / 'b'}", f"VENV={tmp_path / 'none'}", "all", path=path)
    assert r.returncode != 0 and "Error 127" not in r.stderr
    first = r.stderr.splitlines()[0]
    assert first.startswith("hypersnn-codegen not found") and "bash scripts/setup-env.sh" in first \
        and "HYPERSNN=" in first, r.stderr
