"""`export --format arduino`: an Arduino library (format 1.5) whose example builds for the Uno
with Debian's arduino-builder and arduino-core-avr, offline, for every shipped spiking model;
its library.properties against the Arduino library specification's field list; two libraries
in one sketch; the --zip layout the IDE's "Add .ZIP Library" expects; a model too big for the
Uno reported by the builder's own error. The builder is benchmarks/bench_arduino.py's `build`
(the benchmark measures every shipped model the same way: benchmarks/results/arduino.md).
"""

from __future__ import annotations

import re
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, random_integer_model, run_cli

sys.path.insert(0, str(ROOT / "benchmarks"))
import bench_arduino  # noqa: E402
from shipped import SHIPPED_DIRS, models_of  # noqa: E402

from hypersnn_codegen.codegen.formats import arduino, package  # noqa: E402
from hypersnn_codegen.configs import CONFIGS  # noqa: E402
from hypersnn_codegen.errors import HypersnnError  # noqa: E402
from hypersnn_codegen.model.checkpoint import load  # noqa: E402

CARTPOLE = ROOT / "examples" / "cartpole" / "snn8-hdc.pt"
SPIKING = [m for task in SHIPPED_DIRS for m in models_of(task)
           if CONFIGS[load(ROOT / m).info["config"]].spiking]

# The Arduino library specification, rev. 2.2 (arduino.github.io/arduino-cli/latest/library-specification,
# and arduino-lint's etc/schemas/arduino-library-properties-*.json, which encode it): every field a
# library.properties may hold, the required ones, the categories, the name and version rules.
PROPERTIES_FIELDS = {"name", "version", "author", "maintainer", "email", "sentence", "paragraph", "category",
                     "url", "architectures", "depends", "dot_a_linkage", "includes", "precompiled", "ldflags"}
PROPERTIES_REQUIRED = {"name", "version", "author", "maintainer", "sentence", "paragraph", "url"}
CATEGORIES = {"Display", "Communication", "Signal Input/Output", "Sensors", "Device Control", "Timing",
              "Data Storage", "Data Processing", "Other"}
LIBRARY_NAME = re.compile(r"(([a-zA-Z][a-zA-Z0-9 _.\-]*)|([0-9][a-zA-Z0-9 _.\-]*[a-zA-Z][a-zA-Z0-9 _.\-]*))*\Z")
SEMVER = re.compile(r"(0|[1-9]\d*)\.(0|[1-9]\d*)\.(0|[1-9]\d*)(-[0-9A-Za-z.-]+)?(\+[0-9A-Za-z.-]+)?\Z")


def need_builder():
    problem = bench_arduino.missing_tools()
    if problem:
        pytest.fail(problem)


@pytest.fixture(scope="session")
def core_cache(tmp_path_factory):
    """The compiled Arduino core, kept between builds (one per test process: the builder does
    not lock it): a build after the first compiles the sketch only, 0.6 s instead of 4.7 s."""
    return tmp_path_factory.mktemp("arduino-core")


def build(sketch: Path, libraries: Path, build_path: Path, cache: Path) -> bench_arduino.Build:
    """The builder with -Wall -Wextra -Wpedantic on our files (assert_builds: none may warn)."""
    return bench_arduino.build(sketch, [libraries], build_path, cache=cache, pedantic=True)


def export_library(model_path: Path, name: str, libraries: Path, fmt: str = "arduino") -> Path:
    """The library of `model_path` written into libraries/HyperSNN_NAME, as export writes it."""
    files, _ = package(load(model_path), name, model_path.name, fmt)
    lib = libraries / arduino.library_name(name)
    for rel, body in files.items():
        (lib / rel).parent.mkdir(parents=True, exist_ok=True)
        (lib / rel).write_bytes(body.encode() if isinstance(body, str) else body)
    return lib


def properties(text: str) -> dict[str, str]:
    """library.properties as the Arduino tools read it: key=value lines, '#' comments."""
    out = {}
    for line in text.splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            key, sep, value = line.partition("=")
            assert sep, line
            assert key.strip() not in out, f"{key} twice"
            out[key.strip()] = value.strip()
    return out


def assert_builds(b: bench_arduino.Build, *ours: Path):
    assert b.ok, b.output[-3000:]
    assert b.flash is not None and b.flash <= b.flash_max and b.ram is not None and b.ram <= b.ram_max
    assert bench_arduino.our_warnings(b, *ours) == []


# ----------------------------------------------------------------------------- the tree

def test_the_library_tree():
    files, commit = package(load(CARTPOLE), "cartpole", CARTPOLE.name, "arduino")
    assert sorted(files) == ["examples/SerialAction/SerialAction.ino", "library.properties",
                             "src/HyperSNN_cartpole.h", "src/cartpole.h", "src/hypersnn_runtime.h"]
    assert commit == "library.properties"
    # the header a sketch includes, named as the library (arduino-lint LS008): one line
    assert files["src/HyperSNN_cartpole.h"].count("\n") == 1
    assert files["src/HyperSNN_cartpole.h"].startswith('#include "cartpole.h"')
    ino = files["examples/SerialAction/SerialAction.ino"]
    assert "#include <HyperSNN_cartpole.h>" in ino and "cartpole_act(obs)" in ino
    assert "Serial.println(action)" in ino and "millis() - last_ms < PERIOD_MS" in ino
    assert "obs[2]  pole angle, rad" in ino and "PERIOD_MS = 20UL" in ino  # CartPole's 0.02 s step
    for path, text in files.items():
        if path.endswith((".ino", ".h")) and "/hypersnn_runtime.h" not in path and "/cartpole.h" not in path:
            assert max(len(line) for line in text.splitlines()) <= 100, path


def test_the_same_model_gives_the_same_bytes():
    assert package(load(CARTPOLE), "cartpole", "x.pt", "arduino") == package(load(CARTPOLE), "cartpole", "x.pt",
                                                                               "arduino")


@pytest.mark.parametrize("name", ["cartpole", "Policy_T4", "p" * 48])
def test_library_properties_follow_the_specification(name):
    files, _ = package(load(CARTPOLE), name, CARTPOLE.name, "arduino")
    p = properties(files["library.properties"])
    assert PROPERTIES_REQUIRED <= set(p) <= PROPERTIES_FIELDS, set(p) ^ PROPERTIES_REQUIRED
    assert all(p[k] for k in p), p
    assert p["name"] == f"HyperSNN_{name}" and LIBRARY_NAME.match(p["name"]) and len(p["name"]) <= 63
    assert not p["name"].lower().startswith("arduino")  # reserved for Arduino's own libraries
    assert SEMVER.match(p["version"]), p["version"]
    assert p["category"] in CATEGORIES
    assert p["architectures"] == "*"
    assert re.match(r"https?://[^\s/]+\.[^\s/]+/", p["url"])
    for header in p["includes"].split(","):
        assert f"src/{header.strip()}" in files
    assert p["sentence"] != p["paragraph"]


def test_every_shipped_task_makes_a_library():
    """No build: each shipped task's float baseline and last spiking model make a library
    whose example names every input (or their order) and calls the model."""
    for m in (m for task in SHIPPED_DIRS for m in (models_of(task)[0], models_of(task)[-1])):
        files, _ = package(load(ROOT / m), "policy", Path(m).name, "arduino")
        ino = files["examples/SerialAction/SerialAction.ino"]
        assert "policy_act(obs)" in ino and "STUB" in ino, m
        assert ("obs[0]  " in ino) or ("The order: obs[" in ino), m  # each input named, or their order
        assert max(len(line) for line in ino.splitlines()) <= 100, m


def test_a_name_that_would_clash_with_the_runtime_header_is_refused():
    with pytest.raises(HypersnnError, match="hypersnn_runtime.h"):
        package(load(CARTPOLE), "Runtime", CARTPOLE.name, "arduino")
    r = run_cli("export", CARTPOLE, "--format", "arduino", "--name", "runtime", "--out", ROOT / "nonexistent-dir")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert not (ROOT / "nonexistent-dir").exists()


# ----------------------------------------------------------------------------- builds for the Uno

@pytest.mark.parametrize("model", SPIKING)
def test_the_example_builds_for_the_uno(model, tmp_path, core_cache):
    need_builder()
    lib = export_library(ROOT / model, "policy", tmp_path / "libraries")
    b = build(bench_arduino.example_of(lib), tmp_path / "libraries", tmp_path / "build", core_cache)
    assert_builds(b, lib)
    print(f"{model}: flash {b.flash} of {b.flash_max} bytes, RAM {b.ram} of {b.ram_max} ({b.seconds} s)")


def test_two_models_in_one_sketch(tmp_path, core_cache):
    """Both libraries bring hypersnn_runtime.h (the same bytes): one sketch uses both."""
    need_builder()
    libs = tmp_path / "libraries"
    a = export_library(CARTPOLE, "balance", libs)
    b = export_library(ROOT / "examples" / "lunarlander" / "snn8-T4.pt", "lander", libs)
    sketch = tmp_path / "TwoModels" / "TwoModels.ino"
    sketch.parent.mkdir()
    sketch.write_text("#include <HyperSNN_balance.h>\n#include <HyperSNN_lander.h>\n\n"
                      "void setup() { Serial.begin(115200); }\n\n"
                      "void loop()\n{\n"
                      "    float pole[BALANCE_N_INPUTS] = {0.0f};\n"
                      "    float lander[LANDER_N_INPUTS] = {0.0f};\n"
                      "    Serial.println(balance_act(pole) + 10 * lander_act(lander));\n"
                      "    delay(100);\n}\n")
    built = build(sketch, libs, tmp_path / "build", core_cache)
    assert_builds(built, a, b, sketch.parent)
    one = build(bench_arduino.example_of(a), libs, tmp_path / "build-one", core_cache)
    assert_builds(one, a)
    assert built.flash > one.flash  # the second model is in the firmware too


def test_the_zip_installs_as_the_ide_expects(tmp_path, core_cache):
    """--zip: one top folder with library.properties in it (what "Add .ZIP Library" unpacks
    into libraries/); the example builds from the unpacked folder."""
    need_builder()
    out = tmp_path / "cartpole.zip"
    r = run_cli("export", CARTPOLE, "--format", "arduino", "--name", "cartpole", "--zip", "--out", out)
    assert r.returncode == 0, r.stderr
    with zipfile.ZipFile(out) as z:
        names = z.namelist()
        assert {n.split("/")[0] for n in names} == {"HyperSNN_cartpole"}  # the folder named as the library
        assert "HyperSNN_cartpole/library.properties" in names and "HyperSNN_cartpole/src/HyperSNN_cartpole.h" in names
        z.extractall(tmp_path / "libraries")
    lib = tmp_path / "libraries" / "HyperSNN_cartpole"
    assert_builds(build(bench_arduino.example_of(lib), tmp_path / "libraries", tmp_path / "b", core_cache), lib)


def test_a_model_too_big_for_the_uno_is_the_builders_error(tmp_path, core_cache):
    """Two spiking layers of 120 x 120 8-bit weights (over 40,000 bytes of tables, each within
    the 32,767 bytes avr-gcc allows an object, which the header checks itself) cannot fit the
    Uno's 32,256: the build fails and says so, with the bytes it is over."""
    need_builder()
    rng = np.random.default_rng(0)
    model = random_integer_model(rng, n_in=120, widths=[120, 120], n_classes=2, T=1, output="readout")
    files, _ = package(model, "big", "big.pt", "arduino")
    lib = tmp_path / "libraries" / "HyperSNN_big"
    for rel, body in files.items():
        (lib / rel).parent.mkdir(parents=True, exist_ok=True)
        (lib / rel).write_text(body)
    b = build(bench_arduino.example_of(lib), tmp_path / "libraries", tmp_path / "build", core_cache)
    assert not b.ok
    # the linker's words: "region `text' overflowed by N bytes" (the builder prints no size then)
    assert b.overflow is not None and b.overflow > 0, b.output[-2000:]
    assert "overflowed by" in b.error and "warning" not in b.error, b.error
