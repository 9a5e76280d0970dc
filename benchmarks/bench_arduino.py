"""Every shipped model as an Arduino library, its example built for the Uno offline: flash and
RAM as the Arduino builder reports them, and whether it fits (issue 20).

    nice -n 10 .venv/bin/python benchmarks/bench_arduino.py [--models a.pt,b.pt] [--docs-only]

For each shipped spiking model (and the mlp-fp32 / mlp-int8 baselines, for comparison):

    hypersnn-codegen export MODEL --format arduino --name NAME --out benchmarks/out/arduino/libraries/HyperSNN_NAME
    arduino-builder -compile ... -fqbn arduino:avr:uno .../examples/SerialAction/SerialAction.ino

(the builder's full command line: `builder_command`; Debian 12's arduino-builder 1.3.25 and
arduino-core-avr 1.8.7, no network). "Sketch uses N bytes" is the flash (program storage, of
the Uno's 32,256 bytes the bootloader leaves), "Global variables use M bytes" the static RAM
(of 2,048); the stack the model works on (NAME_SCRATCH_BYTES and the locals) comes on top of
it at run time. A model that does not fit is recorded with the builder's own error.

Writes benchmarks/results/arduino.json (each record with its provenance: commit, versions,
command) and benchmarks/results/arduino.md. tests/test_format_arduino.py builds with the same
`build` function.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "out" / "arduino"
RESULT = ROOT / "benchmarks" / "results" / "arduino.json"
DOC = ROOT / "benchmarks" / "results" / "arduino.md"
SCRIPT = "benchmarks/bench_arduino.py"
sys.path.insert(0, str(ROOT / "benchmarks"))
from provenance import provenance, run_cli, show  # noqa: E402
from shipped import SHIPPED_DIRS, models_of  # noqa: E402

# Where Debian's packages put the Arduino hardware (arduino-core-avr) and the builder's own
# platform and tools (arduino-builder): `dpkg -L arduino-core-avr arduino-builder`.
HARDWARE = Path("/usr/share/arduino/hardware")
BUILDER_SHARE = Path("/usr/share/arduino-builder")
NEEDS = "the Arduino build needs the Debian packages arduino-builder and arduino-core-avr (apt-get install " \
        "arduino-builder arduino-core-avr)"
UNO = "arduino:avr:uno"
EXAMPLE = "SerialAction"

_FLASH = re.compile(r"Sketch uses (\d+) bytes .*Maximum is (\d+) bytes")
_RAM = re.compile(r"Global variables use (\d+) bytes .*Maximum is (\d+) bytes")
# avr-ld, when the program is larger than the part's flash: the builder reports no size then
_OVERFLOW = re.compile(r"region .text' overflowed by (\d+) bytes")


@dataclass(frozen=True)
class Build:
    ok: bool  # the builder exited 0: the sketch compiled, linked and fits
    flash: int | None  # bytes of program storage ("Sketch uses N bytes"), None if it did not get that far
    flash_max: int | None
    ram: int | None  # bytes of static RAM ("Global variables use M bytes")
    ram_max: int | None
    overflow: int | None  # bytes the program is beyond the board's flash, when the linker says so
    error: str | None  # the builder's error lines when not ok
    output: str  # everything it printed
    seconds: float
    command: list[str]


def missing_tools() -> str | None:
    """None when the Arduino build can run here, else what to install."""
    if shutil.which("arduino-builder") is None or not (HARDWARE / "arduino" / "avr" / "boards.txt").is_file() \
            or not (BUILDER_SHARE / "platform.txt").is_file():
        return NEEDS
    return None


def builder_command(sketch: Path, libraries: list[Path], build_path: Path, fqbn: str = UNO,
                    warnings: str = "all", cache: Path | None = None) -> list[str]:
    """arduino-builder's command line for `sketch` (its .ino) against the `libraries` folders.
    -DDECIMAL_DIG=17: ArduinoCore-avr 1.8.7 uses DECIMAL_DIG, which gcc-avr 5.4's float.h
    defines for C only, not for C++ (ArduinoCore-avr issue 633; ../shared/notes/ecosystem.md).
    `cache`: a folder where the builder keeps the compiled Arduino core (core.a, named by the
    hash of the build's options) for the next build, which then compiles the sketch alone."""
    cmd = ["arduino-builder", "-compile", "-hardware", str(HARDWARE), "-hardware", str(BUILDER_SHARE),
           "-tools", str(BUILDER_SHARE)]
    if cache is not None:
        cmd += ["-build-cache", str(cache)]
    for lib in libraries:
        cmd += ["-libraries", str(lib)]
    return cmd + ["-fqbn", fqbn, "-build-path", str(build_path), "-warnings", warnings,
                  "-prefs", "tools.ctags.path=/usr/bin", "-prefs", "runtime.ide.version=10819",
                  "-prefs", "compiler.cpp.extra_flags=-DDECIMAL_DIG=17", str(sketch)]


def build(sketch: Path, libraries: list[Path], build_path: Path, fqbn: str = UNO, cache: Path | None = None,
          timeout: float = 300) -> Build:
    """Compile `sketch` with arduino-builder (offline) and read the sizes it reports."""
    build_path.mkdir(parents=True, exist_ok=True)
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
    cmd = builder_command(sketch.resolve(), [lib.resolve() for lib in libraries], build_path.resolve(), fqbn,
                          cache=cache.resolve() if cache is not None else None)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    seconds = time.perf_counter() - t0
    text = r.stdout + r.stderr
    flash, ram = _FLASH.search(text), _RAM.search(text)
    error = None
    if r.returncode != 0:  # the lines that say why, without the "exit status 1" that follows them
        lines = [line.strip() for line in text.splitlines()
                 if re.search(r"error:|overflowed by|will not fit|too big|not enough memory", line, re.I)
                 and "collect2" not in line]
        error = " / ".join(dict.fromkeys(lines)) or text.strip()[-500:]
    overflow = _OVERFLOW.search(text)
    return Build(ok=r.returncode == 0, flash=int(flash.group(1)) if flash else None,
                 flash_max=int(flash.group(2)) if flash else None, ram=int(ram.group(1)) if ram else None,
                 ram_max=int(ram.group(2)) if ram else None,
                 overflow=int(overflow.group(1)) if overflow else None, error=error, output=text,
                 seconds=round(seconds, 1), command=cmd)


def our_warnings(b: Build, *roots: Path) -> list[str]:
    """The compiler's warnings about files under `roots` (the library, the sketch): the
    Arduino core's own warnings (new.cpp, ...) are not ours to fix."""
    marks = [str(r.resolve()) for r in roots]
    return [line for line in b.output.splitlines()
            if "warning:" in line and any(m in line for m in marks)]


def example_of(library: Path) -> Path:
    return library / "examples" / EXAMPLE / f"{EXAMPLE}.ino"


# ----------------------------------------------------------------------------- the benchmark

def benchmark_models() -> list[str]:
    """Every shipped spiking model and the two MLP baselines of each task, in the tables' order."""
    return [m for task in SHIPPED_DIRS for m in models_of(task)]


def library_name(model: str) -> str:
    """cartpole/snn8-hdc.pt -> cartpole_snn8_hdc: unique over the shipped models."""
    p = Path(model)
    return re.sub(r"[^a-z0-9_]", "_", f"{p.parent.name}_{p.stem}".lower())


def measure(model: str) -> dict:
    name = library_name(model)
    libs = OUT / "libraries"
    lib = libs / f"HyperSNN_{name}"
    if lib.exists():
        shutil.rmtree(lib)
    export = ["export", model, "--format", "arduino", "--name", name, "--out", str(lib.relative_to(ROOT))]
    run_cli(export)
    b = build(example_of(lib), [libs], OUT / "build" / name, cache=OUT / "core-cache")
    fits = "fits" if b.ok else "does not fit" if b.overflow or b.flash else "does not build"
    print(f"[{b.seconds:6.1f} s] {model}: flash {b.flash} of {b.flash_max}, RAM {b.ram} of {b.ram_max}: {fits}"
          + (f" ({b.error})" if b.error else ""), flush=True)
    import torch

    config = torch.load(ROOT / model, weights_only=True)["config"]
    return {"model": model, "config": config, "library": lib.name, "flash_bytes": b.flash,
            "flash_max": b.flash_max, "ram_bytes": b.ram, "ram_max": b.ram_max, "flash_overflow_bytes": b.overflow, "fits": b.ok,
            "result": fits, "error": b.error, "build_s": b.seconds,
            "provenance": provenance([show(export), " ".join(b.command).replace(str(ROOT) + "/", "")],
                                     SCRIPT, ("avr-gcc",))}


def markdown(records: list[dict]) -> str:
    first = records[0]["provenance"]
    lines = [
        "# Arduino Uno: every shipped model's example sketch, built offline",
        "",
        f"By `{SCRIPT}` (`nice -n 10 .venv/bin/python {SCRIPT}`), commit `{first['commit']}`,",
        f"{first['versions'].get('avr-gcc')}, Debian 12's arduino-builder and arduino-core-avr. Each row:",
        "`hypersnn-codegen export MODEL --format arduino` and `arduino-builder -compile -fqbn arduino:avr:uno`",
        f"on its `examples/{EXAMPLE}/{EXAMPLE}.ino` (the full commands are in arduino.json). Flash is the",
        "builder's \"Sketch uses\" (the Uno has 32,256 bytes beside the bootloader), RAM its \"Global",
        "variables use\" (of 2,048): static RAM only, the stack the model works on comes on top at run time.",
        "The sketch alone (Serial, millis) takes part of both: the smallest rows show how much.",
        "",
        "| model | configuration | flash bytes | RAM bytes | result |",
        "|---|---|---:|---:|---|",
    ]
    for r in records:
        flash = f"{r['flash_bytes']:,}" if r["flash_bytes"] is not None else "-"
        ram = f"{r['ram_bytes']:,}" if r["ram_bytes"] is not None else "-"
        result = r["result"] + (f": {r['error']}" if r["error"] else "")
        lines.append(f"| `{r['model']}` | {r['config']} | {flash} | {ram} | {result} |")
    fit = sum(r["fits"] for r in records)
    lines += ["", f"{fit} of {len(records)} fit the Uno."]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", help="comma-separated checkpoints (default: every shipped model)")
    ap.add_argument("--docs-only", action="store_true", help="rewrite arduino.md from arduino.json only")
    a = ap.parse_args()
    if not a.docs_only:
        problem = missing_tools()
        if problem:
            sys.exit(problem)
        models = a.models.split(",") if a.models else benchmark_models()
        records = [measure(m) for m in models]
        RESULT.write_text(json.dumps({"records": records}, indent=2) + "\n")
    records = json.loads(RESULT.read_text())["records"]
    DOC.write_text(markdown(records))
    print(f"wrote {RESULT.relative_to(ROOT)} and {DOC.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
