"""Every shipped model as a CMake export whose example firmware is built with cmake and
arm-none-eabi-gcc for Cortex-M4F and run under QEMU (mps2-an386) on the verify inputs: every
action against the reference's, and how long each step takes (issue 20).

    nice -n 10 .venv/bin/python benchmarks/bench_cmake.py [--models examples/a/b.pt,...]

For each model (the spiking ones and the mlp baselines), in a scratch folder WORK:

    hypersnn-codegen export MODEL --format cmake --name policy --out WORK/policy
    cmake -S WORK/policy/example -B WORK/build -DCMAKE_TOOLCHAIN_FILE=cmake/arm-none-eabi-cortex-m4f.cmake
          -DCMAKE_BUILD_TYPE=MinSizeRel -DCMAKE_COMPILE_WARNING_AS_ERROR=ON
          -DBOARD_SOURCES=WORK/board/board_inputs.c;WORK/board/inputs.s
          -DBOARD_STARTUP=runtime/mcu/cortex_m/startup.c -DBOARD_LINKER_SCRIPT=runtime/mcu/cortex_m/mps2.ld
          -DBOARD_LINK_OPTIONS=-nostdlib;-nostartfiles
    cmake --build WORK/build
    qemu-system-arm -M mps2-an386 -nographic -semihosting-config enable=on,target=native -kernel WORK/build/firmware.elf

The example's own main.c runs unchanged; only the board is the emulator's (BOARD_C: its
"sensors" read the inputs that BOARD_ASM puts in flash with .incbin, as float32 bit patterns,
so NaN payloads and infinities arrive exactly; its "actuator" prints each action over
semihosting), with the repository's startup code and linker script for QEMU. The inputs:
500 closed-loop states of the reference (evaluation.on_target.observations: consecutive
episodes from seed 0; a classifier: the start of its test set), then verify's random inputs
and edge values (evaluation.verify: NaN, infinities, out of range, every quantization step
and its neighbours, then mixed rows), at most INPUT_BYTES of them (a 64-input classifier
gets half the room for random inputs and a random subset of its edge rows in the rest).
Here 10,000 random inputs and 20,000 mixed edge rows (verify's own count);
tests/test_format_cmake.py runs every shipped model with fewer (RANDOM_TEST, COMBOS_TEST)
through the same `firmware_on_qemu`.

Writes benchmarks/results/cmake.json (with its provenance: commit, versions, commands).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULT = ROOT / "benchmarks" / "results" / "cmake.json"
SCRIPT = "benchmarks/bench_cmake.py"
sys.path.insert(0, str(ROOT / "benchmarks"))
from provenance import provenance  # noqa: E402

CORTEX_M = ROOT / "runtime" / "mcu" / "cortex_m"
TOOLCHAIN = "cmake/arm-none-eabi-cortex-m4f.cmake"  # relative: CMake also looks in the source dir (example/)
TOOLS = ("cmake", "arm-none-eabi-gcc", "qemu-system-arm")
NEEDS = ("the CMake export's checks need cmake, arm-none-eabi-gcc and qemu-system-arm (apt-get install cmake "
         "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm; bash scripts/setup-env.sh installs them)")
INPUT_BYTES = 2_500_000  # compiled-in inputs of one firmware at most (mps2-an386: 4 MB of flash)
RANDOM, COMBOS = 10_000, 20_000  # this script's inputs: verify's counts
RANDOM_TEST, COMBOS_TEST = 1000, 2000  # the test's: every single-component edge value, fewer mixed rows
CLOSED_LOOP = 500

BOARD_C = r"""/* A board for the emulator: the sensors read the inputs in flash (inputs.s), the actuator
 * prints each action, space-separated, over semihosting (runtime/mcu/cortex_m/startup.c). */
#include <stdint.h>

#include "board.h"

#define LINE 128

void hsnn_semihost_write0(const char *s);

extern const uint32_t input_rows[][BOARD_N_SENSORS]; /* inputs.s */
extern const uint32_t input_rows_count;

static uint32_t next;
static char line[LINE];
static unsigned used;

static void flush(void)
{
    line[used] = 0;
    hsnn_semihost_write0(line);
    used = 0;
}

void board_init(void)
{
    next = 0;
}

int board_read_sensors(float *obs)
{
    union { uint32_t bits; float value; } u; /* the bit pattern as it is, NaN payloads too */
    int i;
    if (next == input_rows_count) {
        return 0;
    }
    for (i = 0; i < BOARD_N_SENSORS; ++i) {
        u.bits = input_rows[next][i];
        obs[i] = u.value;
    }
    ++next;
    return 1;
}

void board_apply_action(int action)
{
    char digits[12];
    int n = 0;
    unsigned v = (unsigned)action;
    do {
        digits[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v);
    while (n) {
        line[used++] = digits[--n];
    }
    line[used++] = ' ';
    if (used > LINE - 16) {
        flush();
    }
}

void board_finish(void)
{
    flush();
    hsnn_semihost_write0("END\n");
}
"""

# The inputs as raw bytes in flash: .incbin takes a file of any size at once (as a C array
# of hex literals, 45,000 rows took gcc 5 s to parse).
BOARD_ASM = """    .section .rodata.input_rows, "a"
    .balign 4
    .global input_rows
input_rows:
    .incbin "{binary}"
    .global input_rows_count
    .balign 4
input_rows_count:
    .word {rows}
"""


def missing_tools() -> str | None:
    """None when the cross build and the emulator can run here, else what to install."""
    return NEEDS if any(shutil.which(t) is None for t in TOOLS) else None


def run(cmd: list, what: str, timeout: float = 600, **kw) -> subprocess.CompletedProcess:
    """Run a tool; a failure raises with the end of what it printed."""
    r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=timeout, **kw)
    if r.returncode != 0:
        raise RuntimeError(f"{what} failed ({r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    return r


def verify_inputs(path: Path, model, random_count: int = RANDOM, combos: int = COMBOS) -> tuple[np.ndarray, dict]:
    """The closed-loop states, random inputs and edge values (module docstring), float32,
    and how many of each."""
    from hypersnn_codegen.envs.problem import classifier_data, is_classifier
    from hypersnn_codegen.evaluation.on_target import observations
    from hypersnn_codegen.evaluation.verify import edge_observations, random_observations
    from hypersnn_codegen.model.checkpoint import read

    ck = read(path)
    rng = np.random.default_rng(0)
    samples = classifier_data(ck, where=str(path)).x_test if is_classifier(ck["task"]) else None
    loop = observations(model, "trace", episodes_steps=CLOSED_LOOP, env_id=ck["task"], samples=samples)
    room = INPUT_BYTES // (4 * model.n_inputs) - len(loop)  # rows of flash left
    rand = random_observations(model, rng, min(random_count, room // 2))
    edge = edge_observations(model, rng, combos)
    room -= len(rand)
    if len(edge) > room:
        edge = edge[np.sort(rng.choice(len(edge), room, replace=False))]
    obs = np.ascontiguousarray(np.concatenate([loop, rand, edge]), dtype=np.float32)
    return obs, {"closed_loop": len(loop), "random": len(rand), "edge": len(edge)}


def firmware_on_qemu(path: Path, work: Path, random_count: int = RANDOM, combos: int = COMBOS) -> dict:
    """Export `path` as cmake into work/, build its example for Cortex-M4F with the emulator's
    board, run it under QEMU and compare every action with the reference's. Returns the
    input counts, the mismatches, the reference's action counts, the commands and the
    seconds of each step."""
    from hypersnn_codegen.codegen.formats import export
    from hypersnn_codegen.model.checkpoint import load

    seconds = {}
    t = time.perf_counter()
    model = load(path)
    obs, counts = verify_inputs(path, model, random_count, combos)
    want = model.act_batch(obs)
    seconds["inputs_and_reference"] = time.perf_counter() - t

    t = time.perf_counter()
    out = work / "policy"
    export(path, str(out), name="policy", fmt="cmake")  # what the command line's export calls
    seconds["export"] = time.perf_counter() - t
    board = work / "board"
    board.mkdir()
    (board / "board_inputs.c").write_text(BOARD_C)
    (board / "inputs.s").write_text(BOARD_ASM.format(rows=len(obs), binary=board / "inputs.bin"))
    (board / "inputs.bin").write_bytes(obs.view(np.uint32).astype("<u4").tobytes())
    build = work / "build"
    configure = ["cmake", "-S", out / "example", "-B", build, f"-DCMAKE_TOOLCHAIN_FILE={TOOLCHAIN}",
                 "-DCMAKE_BUILD_TYPE=MinSizeRel", "-DCMAKE_COMPILE_WARNING_AS_ERROR=ON",
                 f"-DBOARD_SOURCES={board / 'board_inputs.c'};{board / 'inputs.s'}",
                 f"-DBOARD_STARTUP={CORTEX_M / 'startup.c'}", f"-DBOARD_LINKER_SCRIPT={CORTEX_M / 'mps2.ld'}",
                 "-DBOARD_LINK_OPTIONS=-nostdlib;-nostartfiles"]
    qemu = ["qemu-system-arm", "-M", "mps2-an386", "-nographic", "-semihosting-config", "enable=on,target=native",
            "-kernel", build / "firmware.elf"]
    steps = {"configure": configure, "build": ["cmake", "--build", build], "qemu": qemu}
    results = {}
    for step, cmd in steps.items():
        t = time.perf_counter()
        results[step] = run(cmd, f"{step} ({path.name})", stdin=subprocess.DEVNULL)
        seconds[step] = time.perf_counter() - t
    text = results["qemu"].stderr  # semihosting writes on the host's stderr
    if "FAULT" in text or not text.rstrip().endswith("END"):
        raise RuntimeError(f"{path.name}: the firmware did not finish ({text.strip()[-200:]!r})")
    got = np.array(text.rstrip()[:-3].split(), dtype=np.int64)
    return {"inputs": counts, "actions_compared": int(len(got)),
            "mismatches": int((got != want).sum()) if got.shape == want.shape else None,
            "reference_action_counts": np.bincount(want, minlength=model.n_actions).tolist(),
            "commands": [" ".join(str(c) for c in cmd).replace(str(work), "WORK").replace(str(ROOT) + "/", "")
                         for cmd in steps.values()],
            "seconds": {k: round(v, 2) for k, v in seconds.items()}}


def shipped_models() -> list[str]:
    """Every shipped spiking model and mlp baseline, as paths relative to the repository."""
    return sorted(str(p.relative_to(ROOT)) for p in (ROOT / "examples").glob("*/*.pt"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", help="comma-separated checkpoints (default: every shipped model)")
    a = ap.parse_args()
    problem = missing_tools()
    if problem:
        print(problem, file=sys.stderr)
        return 2
    models = a.models.split(",") if a.models else shipped_models()
    records = []
    for model in models:
        with tempfile.TemporaryDirectory(prefix="hsnn-cmake-") as work:
            r = firmware_on_qemu(ROOT / model, Path(work))
        records.append({"model": model, **r})
        print(f"{model:36s} {r['actions_compared']:6d} actions, {r['mismatches']} mismatches; "
              f"{' '.join(f'{k} {v:.1f} s' for k, v in r['seconds'].items())}", flush=True)
    exports = [f"hypersnn-codegen export {r['model']} --format cmake --name policy --out WORK/policy" for r in records]
    cmake_version = run(["cmake", "--version"], "cmake --version").stdout.splitlines()[0]
    record = {"machine": f"{platform.machine()}, {len(os.sched_getaffinity(0))} cores",
              "cmake": cmake_version, "records": records,
              "total_mismatches": sum(r["mismatches"] or 0 for r in records),
              "provenance": provenance(exports, SCRIPT, ("arm-none-eabi-gcc", "qemu-system-arm"))}
    RESULT.write_text(json.dumps(record, indent=2) + "\n")
    bad = [r["model"] for r in records if r["mismatches"] != 0]
    print(f"wrote {RESULT.relative_to(ROOT)}: {len(records)} models, "
          f"{sum(r['actions_compared'] for r in records)} actions, mismatches in {bad or 'none'}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
