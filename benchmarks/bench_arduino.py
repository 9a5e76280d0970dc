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

Writes benchmarks/results/arduino.json (with its provenance: commit, versions, the export
commands; each row has its build's command line) and benchmarks/results/arduino.md. tests/test_format_arduino.py builds with the same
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
                    warnings: str = "all", cache: Path | None = None, pedantic: bool = False) -> list[str]:
    """arduino-builder's command line for `sketch` (its .ino) against the `libraries` folders.
    -DDECIMAL_DIG=17: ArduinoCore-avr 1.8.7 uses DECIMAL_DIG, which gcc-avr 5.4's float.h
    defines for C only, not for C++ (ArduinoCore-avr issue 633; ../shared/notes/ecosystem.md).
    `cache`: a folder where the builder keeps the compiled Arduino core (core.a, named by the
    hash of the build's options) for the next build, which then compiles the sketch alone.
    `pedantic`: -Wpedantic on the C++ too (the Arduino IDE's "All" warnings are -Wall -Wextra),
    as the generated code's rule asks; sizes do not change."""
    cmd = ["arduino-builder", "-compile", "-hardware", str(HARDWARE), "-hardware", str(BUILDER_SHARE),
           "-tools", str(BUILDER_SHARE)]
    if cache is not None:
        cmd += ["-build-cache", str(cache)]
    for lib in libraries:
        cmd += ["-libraries", str(lib)]
    return cmd + ["-fqbn", fqbn, "-build-path", str(build_path), "-warnings", warnings,
                  "-prefs", "tools.ctags.path=/usr/bin", "-prefs", "runtime.ide.version=10819",
                  "-prefs", "compiler.cpp.extra_flags=-DDECIMAL_DIG=17" + (" -Wpedantic" if pedantic else ""),
                  str(sketch)]


def build(sketch: Path, libraries: list[Path], build_path: Path, fqbn: str = UNO, cache: Path | None = None,
          pedantic: bool = False, timeout: float = 300) -> Build:
    """Compile `sketch` with arduino-builder (offline) and read the sizes it reports."""
    build_path.mkdir(parents=True, exist_ok=True)
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
    cmd = builder_command(sketch.resolve(), [lib.resolve() for lib in libraries], build_path.resolve(), fqbn,
                          cache=cache.resolve() if cache is not None else None, pedantic=pedantic)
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


def _plain(error: str | None) -> str | None:
    """The builder's error without this machine's paths (the record names the command)."""
    if error is None:
        return None
    error = re.sub(r"\S*/avr/bin/ld:", "avr-ld:", error)
    return error.replace(str(ROOT) + "/", "")


# The sketch without a model: the same loop printing 0, to tell the model's bytes from the
# Arduino core's (Serial, millis, the startup code).
BASELINE = """void setup()
{
    Serial.begin(115200);
}

void loop()
{
    static unsigned long last_ms = 0;
    if (millis() - last_ms < 20UL) {
        return;
    }
    last_ms += 20UL;
    Serial.println(0);
}
"""


def baseline() -> dict:
    sketch = OUT / "Baseline" / "Baseline.ino"
    sketch.parent.mkdir(parents=True, exist_ok=True)
    sketch.write_text(BASELINE)
    b = build(sketch, [], OUT / "build" / "Baseline", cache=OUT / "core-cache")
    if not b.ok:
        sys.exit(f"the baseline sketch does not build:\n{b.output[-3000:]}")
    print(f"[{b.seconds:6.1f} s] the sketch without a model: flash {b.flash}, RAM {b.ram}", flush=True)
    return {"sketch": BASELINE, "flash_bytes": b.flash, "ram_bytes": b.ram, "build_command": _plain_command(b)}


def _plain_command(b: Build) -> str:
    return " ".join(b.command).replace(str(ROOT) + "/", "")


def builder_versions() -> dict:
    """The Debian packages of the Arduino build (provenance.versions covers avr-gcc)."""
    out = {}
    for pkg in ("arduino-builder", "arduino-core-avr"):
        r = subprocess.run(["dpkg-query", "-W", "-f=${Version}", pkg], capture_output=True, text=True)
        out[pkg] = r.stdout.strip() if r.returncode == 0 else None
    return out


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
    sizes = f"flash {b.flash} of {b.flash_max}, RAM {b.ram} of {b.ram_max}" if b.flash is not None \
        else f"flash over by {b.overflow} bytes" if b.overflow else "no size"
    print(f"[{b.seconds:6.1f} s] {model}: {sizes}: {fits}" + (f" ({_plain(b.error)})" if b.error else ""), flush=True)
    import torch

    config = torch.load(ROOT / model, weights_only=True)["config"]
    return {"model": model, "config": config, "library": lib.name, "flash_bytes": b.flash,
            "flash_max": b.flash_max, "ram_bytes": b.ram, "ram_max": b.ram_max, "flash_overflow_bytes": b.overflow, "fits": b.ok,
            "result": fits, "error": _plain(b.error), "build_s": b.seconds, "export_command": show(export),
            "build_command": _plain_command(b)}


def markdown(stored: dict) -> str:
    records, base, prov, builder = stored["records"], stored["baseline"], stored["provenance"], stored["builder"]
    lines = [
        "# Arduino Uno: every shipped model's example sketch, built offline",
        "",
        f"By `{SCRIPT}` (`nice -n 10 .venv/bin/python {SCRIPT}`), commit `{prov['commit']}`,",
        f"{prov['versions'].get('avr-gcc')}, Debian's arduino-builder {builder['arduino-builder']} and "
        f"arduino-core-avr {builder['arduino-core-avr']}.",
        "Each row: `hypersnn-codegen export MODEL --format arduino` and `arduino-builder -compile -fqbn",
        f"arduino:avr:uno` on its `examples/{EXAMPLE}/{EXAMPLE}.ino` (the full commands are in arduino.json).",
        "Flash is the builder's \"Sketch uses\" (of the Uno's 32,256 bytes beside the bootloader), RAM its",
        "\"Global variables use\" (of 2,048): static RAM only; the model works on the stack, which comes on",
        "top at run time (its stack per action on AVR: docs/mcu.md, target avr). \"model\" is the flash",
        f"beyond the same sketch without a model ({base['flash_bytes']:,} bytes of flash, {base['ram_bytes']:,} of RAM:",
        "Serial, millis and the startup code). A model that does not fit has the linker's own error.",
        "",
        "| model | configuration | flash bytes | model | RAM bytes | result |",
        "|---|---|---:|---:|---:|---|",
    ]
    for r in records:
        flash = f"{r['flash_bytes']:,}" if r["flash_bytes"] is not None else "-"
        own = f"{r['flash_bytes'] - base['flash_bytes']:,}" if r["flash_bytes"] is not None else "-"
        ram = f"{r['ram_bytes']:,}" if r["ram_bytes"] is not None else "-"
        # the linker's one line that says by how much (the whole error is in arduino.json)
        why = f"avr-ld: region `text' overflowed by {r['flash_overflow_bytes']:,} bytes" \
            if r["flash_overflow_bytes"] else r["error"]
        result = r["result"] + (f": {why}" if why else "")
        lines.append(f"| `{r['model']}` | {r['config']} | {flash} | {own} | {ram} | {result} |")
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
        base = baseline()
        records = [measure(m) for m in models]
        # the record's commands: every export (the builds' command lines are in each row)
        record = {"baseline": base, "records": records, "builder": builder_versions(),
                  "provenance": provenance([r["export_command"] for r in records], SCRIPT, ("avr-gcc",))}
        RESULT.write_text(json.dumps(record, indent=2) + "\n")
    stored = json.loads(RESULT.read_text())
    DOC.write_text(markdown(stored))
    print(f"wrote {RESULT.relative_to(ROOT)} and {DOC.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
