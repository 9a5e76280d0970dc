"""`export --format cmake`: the CMake INTERFACE library hypersnn::NAME and its example firmware,
built with other people's tools: cmake and the host's gcc through add_subdirectory and
FetchContent (a folder, and the --zip file as a URL), two models in one program; and the
example built with arm-none-eabi-gcc for Cortex-M4F, run under QEMU (mps2-an386) on the
verify inputs with the same actions as the reference. Needs cmake, gcc, arm-none-eabi-gcc and
qemu-system-arm (bash scripts/setup-env.sh installs them)."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT
from hypersnn_codegen.codegen.formats import export, package
from hypersnn_codegen.model.checkpoint import load

sys.path.insert(0, str(ROOT / "benchmarks"))
import bench_cmake  # noqa: E402  (the Cortex-M4F build and QEMU run, shared with the benchmark)

EXAMPLES = ROOT / "examples"
SPIKING = sorted(str(p.relative_to(EXAMPLES)) for p in EXAMPLES.glob("*/snn*.pt"))
BASELINES = sorted(str(p.relative_to(EXAMPLES)) for p in EXAMPLES.glob("*/mlp-*.pt"))
TOOLCHAIN = bench_cmake.TOOLCHAIN


def tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.fail(f"{name} is required for the CMake export's checks (bash scripts/setup-env.sh installs it)")
    return path


def run(cmd, what: str, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=timeout, **kw)
    assert r.returncode == 0, f"{what} failed ({r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r


def cmake_build(source: Path, build: Path, *defs: str, cwd: Path | None = None) -> None:
    """Configure and build with warnings as errors (CMake's own switch, so that a -D of
    CMAKE_C_FLAGS does not replace the toolchain file's core flags)."""
    run([tool("cmake"), "-S", source, "-B", build, "-DCMAKE_COMPILE_WARNING_AS_ERROR=ON", *defs],
        f"cmake configure of {source}", cwd=cwd)
    run([tool("cmake"), "--build", build], f"cmake build of {source}", cwd=cwd)


def exported(model: str, out: Path, name: str, as_zip: bool = False) -> Path:
    export(EXAMPLES / model, str(out), name=name, fmt="cmake", as_zip=as_zip)
    return out


# ------------------------------------------------------------------ the tree


def test_tree_is_an_interface_library_holding_the_header_bytes():
    model = load(EXAMPLES / "cartpole/snn8-hdc.pt")
    files, commit = package(model, "policy", "snn8-hdc.pt", "cmake")
    again, _ = package(model, "policy", "snn8-hdc.pt", "cmake")
    assert files == again and list(files) == list(again)  # same model, same bytes, same order
    header, _ = package(model, "policy", "snn8-hdc.pt", "header")
    assert {f"include/{k}": v for k, v in header.items()} == {k: files[k] for k in files if k.startswith("include/")}
    assert commit == "CMakeLists.txt"
    root = files["CMakeLists.txt"]
    code = [line.split("#")[0] for line in root.splitlines()]
    assert [c.strip() for c in code if "add_library(" in c] == [
        "add_library(hypersnn_policy INTERFACE)", "add_library(hypersnn::policy ALIAS hypersnn_policy)"]
    assert not any(re.search(r"add_executable|add_custom|enable_language", c) for c in code)
    assert "project(hypersnn_policy LANGUAGES NONE)" in root
    assert set(files) >= {"README.md", "example/CMakeLists.txt", "example/main.c", "example/board.h",
                          "example/board_host.c", "example/README.md", "example/" + TOOLCHAIN}
    for path, text in files.items():
        assert "/tmp/" not in text and str(ROOT) not in text, path  # no absolute path of the machine
    longest, _ = package(model, "p" * 48, "snn8-hdc.pt", "cmake")  # --name's longest
    for path, text in longest.items():
        if path.startswith("example/") and path.endswith((".c", ".h")):  # the format's own C
            long = [n for n, line in enumerate(text.splitlines(), 1) if len(line) > 100]
            assert not long, (path, long)


def test_checkpoint_text_reaches_the_comments_as_printable_ascii():
    model = load(EXAMPLES / "cartpole/snn8.pt")
    model.info["task"] = "Cart\nPole */ \u00e9"
    files, _ = package(model, "policy", "snn8\n.pt", "cmake")
    assert "Cart?Pole *? ?" in files["CMakeLists.txt"] and "snn8?.pt" in files["CMakeLists.txt"]
    assert "(Cart?Pole *? ?: 4 observations" in files["example/board.h"]


# ------------------------------------------------------------------ the host


def stub_sweep(n_inputs: int, ticks: int = 10) -> np.ndarray:
    """board_host.c's made-up sensor vector at each tick."""
    t, i = np.meshgrid(np.arange(ticks), np.arange(n_inputs), indexing="ij")
    return (np.float32(0.25) * ((t + i) % 5 - 2).astype(np.float32)).astype(np.float32)


def test_host_example_builds_with_add_subdirectory_and_runs_the_reference_actions(tmp_path):
    tool("gcc")
    out = exported("acrobot/snn8-hdc.pt", tmp_path / "policy", "policy")
    cmake_build(out / "example", tmp_path / "build")
    r = run([tmp_path / "build" / "firmware"], "the host firmware", timeout=30)
    got = [int(a) for a in re.findall(r"^tick \d+: action (\d+)$", r.stdout, flags=re.M)]
    model = load(EXAMPLES / "acrobot/snn8-hdc.pt")
    assert got == model.act_batch(stub_sweep(model.n_inputs)).tolist() and r.stdout.endswith("10 ticks\n")


CONSUMER_MAIN = r"""
#include <stdio.h>
#include <string.h>

#include "a.h"
#include "b.h"

/* Each line: A_N_INPUTS float32 bit patterns in hex; prints both policies' actions. */
int main(void)
{
    float obs[A_N_INPUTS];
    unsigned long bits;
    int i;
    for (;;) {
        for (i = 0; i < A_N_INPUTS; ++i) {
            unsigned int word;
            if (scanf("%lx", &bits) != 1) {
                return 0;
            }
            word = (unsigned int)bits;
            memcpy(&obs[i], &word, sizeof obs[i]);
        }
        printf("%d %d\n", a_act(obs), b_act(obs));
    }
}
"""


def test_fetchcontent_from_a_folder_and_from_the_zip_links_two_models_into_one_program(tmp_path):
    """a: FetchContent(SOURCE_DIR) and add_subdirectory of the same folder again (defined
    once); b: FetchContent(URL file://b.zip), whose single top folder b/ FetchContent strips."""
    from hypersnn_codegen.evaluation.verify import edge_observations, random_observations

    tool("gcc")
    a = exported("cartpole/snn8.pt", tmp_path / "a", "a")
    b_zip = exported("cartpole/snn32-hdc.pt", tmp_path / "b.zip", "b", as_zip=True)
    app = tmp_path / "app"
    app.mkdir()
    (app / "main.c").write_text(CONSUMER_MAIN)
    (app / "CMakeLists.txt").write_text(f"""cmake_minimum_required(VERSION 3.14)
project(two_policies LANGUAGES C)
include(FetchContent)
FetchContent_Declare(policy_a SOURCE_DIR "{a}")
FetchContent_Declare(policy_b URL "file://{b_zip}" DOWNLOAD_EXTRACT_TIMESTAMP TRUE)
FetchContent_MakeAvailable(policy_a policy_b)
add_subdirectory("{a}" again_a)
add_executable(app main.c)
set_target_properties(app PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
target_compile_options(app PRIVATE -Wall -Wextra -Wpedantic)
target_link_libraries(app PRIVATE hypersnn::a hypersnn::b)
""")
    cmake_build(app, tmp_path / "build", "-Werror=dev")  # as README.md gives it: no CMake warning either
    model_a, model_b = load(EXAMPLES / "cartpole/snn8.pt"), load(EXAMPLES / "cartpole/snn32-hdc.pt")
    rng = np.random.default_rng(5)
    obs = np.concatenate([edge_observations(model_a, rng, combos=2000), random_observations(model_a, rng, 2000)])
    lines = "\n".join(" ".join(f"{w:x}" for w in row) for row in obs.view(np.uint32))
    r = run([tmp_path / "build" / "app"], "the two-policy program", input=lines + "\n", timeout=60)
    got = np.array([line.split() for line in r.stdout.splitlines()], dtype=np.int64)
    assert got.shape == (len(obs), 2)
    assert (got[:, 0] == model_a.act_batch(obs)).all() and (got[:, 1] == model_b.act_batch(obs)).all()
    assert len(set(got[:, 0].tolist())) == 2  # both actions occur: the inputs reach the policy


def test_a_cxx_only_project_links_the_library_and_probes_no_c_compiler(tmp_path):
    """LANGUAGES NONE: the header is compiled by the consumer's compiler (here C++), and the
    library's directory enables no language of its own."""
    tool("g++")
    out = exported("cartpole/snn8-hdc.pt", tmp_path / "policy", "policy")
    app = tmp_path / "app"
    app.mkdir()
    (app / "main.cpp").write_text(
        '#include <cstdio>\n#include "policy.h"\n'
        "int main() { const float obs[POLICY_N_INPUTS] = {0.5f, -0.25f, 0.125f, 1.0f};\n"
        '    std::printf("%d\\n", policy_act(obs)); }\n')
    (app / "CMakeLists.txt").write_text(f"""cmake_minimum_required(VERSION 3.13)
project(cxx_only LANGUAGES CXX)
add_subdirectory("{out}" policy)
add_executable(app main.cpp)
target_compile_options(app PRIVATE -Wall -Wextra -Wpedantic)
target_link_libraries(app PRIVATE hypersnn::policy)
""")
    cmake_build(app, tmp_path / "build")
    assert "CMAKE_C_COMPILER" not in (tmp_path / "build" / "CMakeCache.txt").read_text()
    r = run([tmp_path / "build" / "app"], "the C++ program", timeout=30)
    obs = np.array([[0.5, -0.25, 0.125, 1.0]], dtype=np.float32)
    assert r.stdout == f"{load(EXAMPLES / 'cartpole/snn8-hdc.pt').act_batch(obs)[0]}\n"


def test_another_model_under_a_defined_name_stops_the_configuration(tmp_path):
    first = exported("cartpole/snn8.pt", tmp_path / "one", "policy")
    second = exported("cartpole/snn32.pt", tmp_path / "two", "policy")
    app = tmp_path / "app"
    app.mkdir()
    (app / "CMakeLists.txt").write_text(f"""cmake_minimum_required(VERSION 3.13)
project(clash LANGUAGES NONE)
add_subdirectory("{first}" one)
add_subdirectory("{second}" two)
""")
    r = subprocess.run([tool("cmake"), "-S", app, "-B", tmp_path / "build"], capture_output=True, text=True)
    assert r.returncode != 0
    assert "hypersnn::policy is already defined by another model: export one of them with another --name" \
        in " ".join(r.stderr.split())


# ------------------------------------------------------------------ Cortex-M4F under QEMU


def test_cross_build_without_a_board_compiles_the_control_loop_for_the_core(tmp_path):
    """The toolchain file alone, as example/README.md gives the command (in the export's
    folder, $PWD/example/cmake/...): configure succeeds, and the loop and the policy compile
    for Cortex-M4F into libfirmware.a (no linker script: no image)."""
    tool("arm-none-eabi-gcc")
    out = exported("cartpole/snn8-hdc.pt", tmp_path / "policy", "policy")
    cmake_build(Path("example"), tmp_path / "build", f"-DCMAKE_TOOLCHAIN_FILE={out / 'example' / TOOLCHAIN}",
                cwd=out)
    lib = tmp_path / "build" / "libfirmware.a"
    assert lib.is_file() and not (tmp_path / "build" / "firmware.elf").exists()
    attributes = run([tool("arm-none-eabi-readelf"), "-A", lib], "readelf").stdout  # what the objects are for
    assert 'Tag_CPU_name: "7E-M"' in attributes and "Tag_ABI_VFP_args: VFP registers" in attributes


@pytest.mark.parametrize("model", SPIKING + BASELINES)
def test_example_firmware_on_cortex_m4f_under_qemu_gives_the_reference_actions(model, tmp_path):
    """benchmarks/bench_cmake.py's build with fewer inputs: every single-component edge
    value, 2000 mixed edge rows, 1000 random inputs, 500 closed-loop states."""
    if (problem := bench_cmake.missing_tools()) is not None:
        pytest.fail(problem)
    result = bench_cmake.firmware_on_qemu(EXAMPLES / model, tmp_path, bench_cmake.RANDOM_TEST,
                                          bench_cmake.COMBOS_TEST)
    assert result["mismatches"] == 0, result
    # 500 closed-loop states (digits: its whole test set, 450 samples)
    assert result["inputs"]["closed_loop"] >= 450 and result["inputs"]["edge"] > 1000, result
