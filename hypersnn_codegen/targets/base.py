"""What every target family shares: a model exported into a firmware directory with the test
harness, built with its inputs compiled in, run under an emulator, checked against the
Python reference and measured.

The harness (template `mcu_harness.c.j2`) runs the model's trace, act and act_q entries on
every input and prints one record per input (';'-terminated 64-bit hex values): the
flattened trace, or where the target sends digests, one digest per trace field, then the
actions. A family (cortex_m.CortexM, avr.Avr) says how to compile and link, how to run the
emulator, how to count each call and which programs it needs; registry.TARGETS names the
targets and their specs.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import tempfile
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hypersnn_codegen.backends.trace import as_integers, flatten
from hypersnn_codegen.codegen.render import render, render_harness, table_sizes, write_files
from hypersnn_codegen.errors import HypersnnError

ANSI = re.compile(r"\x1b\[[0-9;]*m")
WARNINGS = ["-Wall", "-Wextra", "-Wpedantic", "-Werror"]


@dataclass(frozen=True)
class Target:
    """One target: its family (the Firmware subclass that builds and runs it) and its spec."""

    family: type[Firmware]
    cflags: tuple[str, ...]
    machine: str  # the emulated machine: QEMU's -M board, simavr's -m part
    batch: int  # inputs per emulator run at most
    input_bytes: int  # float32 inputs compiled into one firmware's flash at most
    ld: str = ""  # the linker script (Cortex-M), in runtime/mcu/cortex_m


def run_tool(cmd: list[str], what: str, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run a compiler, binutil or emulator; a failure or timeout is one HypersnnError line."""
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        raise HypersnnError(f"{what}: timed out after {timeout:.0f} s") from None
    if r.returncode != 0:
        first = (r.stderr or r.stdout).strip().splitlines()
        raise HypersnnError(f"{what} failed: {first[0] if first else 'exit ' + str(r.returncode)}")
    return r


class Firmware:
    """One model exported into a build directory, built for one target in several modes.

    A family sets the class attributes below and implements _link, _emulate and
    _calls; everything else is the same on every target."""

    tools: tuple[str, ...] = ()  # every program the family's builds, runs and measurements use
    needs: str = ""  # "the ... need(s) the Debian packages ...": what provides them
    binutils: str = ""  # the prefix of the family's nm and size
    unit = "instructions"  # what calls() and instructions() count per call
    builds_per_measure = 1  # firmware builds (and runs) one calls() makes for one batch of inputs
    sends_digests = False  # the check sends one digest per trace field, not every value
    runtime: Path | None = None  # hand-written sources the firmware links (startup, linker scripts)

    @classmethod
    def tool(cls, name: str) -> str:
        path = shutil.which(name)
        if path is None:
            raise HypersnnError(f"{name} not found: {cls.needs} (bash scripts/setup-env.sh installs them)")
        return path

    @classmethod
    def check_tools(cls) -> None:
        """Every program the target's build, run and measurement use, before any of them
        starts (a missing emulator found after the builds would waste them)."""
        for name in cls.tools:
            cls.tool(name)

    # the values of the header's form macros on this family (render.table_sizes reads the
    # tables of those forms; unknown: every form's tables count)
    macros: dict[str, int] = {}

    def __init__(self, model, name: str, target: str, spec: Target, opt: str = "-Os", workdir: str | None = None,
                 keep: Path | None = None):
        """keep: a directory to copy the firmware's sources into, and every build's ELF, map
        file and compiled-in inputs (a subdirectory per build), as they are made."""
        self.model, self.name, self.target, self.spec, self.opt = model, name, target, spec, opt
        self._tmp = tempfile.TemporaryDirectory(prefix="hsnn-mcu-") if workdir is None else None
        self.dir = Path(workdir or self._tmp.name)
        files = render(model, name)
        self._check_header(files[f"{name}.h"])
        sizes = table_sizes(files[f"{name}.h"], self.macros)
        self.input_bytes = self._input_room(spec.input_bytes, sum(n for n, _ in sizes))
        self.tables = {table for _, table in sizes} | {"hsnn_inputs"}
        write_files(files, self.dir)
        self.fields = model.trace_fields()
        harness = render_harness(model, name)
        (self.dir / "harness.c").write_text(harness)
        self.keep = keep
        self.kept: list[str] = []  # the builds copied to keep, by name
        self.defines: tuple[str, ...] = ()  # NAME or NAME=VALUE for every build (mcu --define)
        if keep is not None:
            keep.mkdir(parents=True, exist_ok=True)
            sources = [p for p in self.dir.iterdir() if p.is_file()]  # the model's headers and harness.c
            for src in [*sources, *self._kept_runtime()]:
                shutil.copy2(src, keep / src.name)
            (keep / "commands.txt").write_text(
                "# each build's compiler command; its -I directory held the build's hsnn_inputs.h\n")

    # ------------------------------------------------------------------ what a family decides

    def _check_header(self, header: str) -> None:
        """Refuse a model header the target cannot build (one HypersnnError line)."""

    def _input_room(self, room: int, table_bytes: int) -> int:
        """The bytes of compiled-in inputs one firmware holds, beside tables of table_bytes."""
        return room

    def _kept_runtime(self) -> list[Path]:
        """The hand-written sources a kept build needs beside the model's files."""
        return []

    def _link(self, mode: str, common: list[str], elf: Path) -> list[str]:
        """Compile and link the harness with `common` flags into elf; the command run."""
        raise NotImplementedError

    def _emulate(self, elf: Path, extra: list[str], timeout: float) -> str:
        """Run elf under the emulator; the text the harness printed, on one line."""
        raise NotImplementedError

    def _calls(self, obs: np.ndarray, entry: str, label: str) -> list[tuple[int, int, int]]:
        """One call of the entry (float `act`, integer `act_q`, or `none` to calibrate) on each
        observation, in one firmware kept as `label`: per call (action, stack bytes, count in
        self.unit)."""
        raise NotImplementedError

    def calls(self, obs: np.ndarray, entry: str = "act") -> dict:
        """One call of the entry on every observation: {"counts": each call's count in
        self.unit, "stack_bytes": each call's stack, "actions": what each returned}, in the
        order of obs. The calls run in as few firmware builds as the target's input room
        allows (one, for the inputs `mcu` measures)."""
        batch = self._batch_size()
        got: list[tuple[int, int, int]] = []
        for start in range(0, len(obs), batch):
            label = f"measure-{entry}" + (f"-{start // batch}" if len(obs) > batch else "")
            chunk = obs[start:start + batch]
            rows = self._calls(chunk, entry, label)
            if len(rows) != len(chunk):
                raise HypersnnError(f"{self.target}: expected {len(chunk)} measured calls, got {len(rows)}")
            got += rows
        return {"actions": [a for a, _, _ in got], "stack_bytes": [s for _, s, _ in got],
                "counts": [c for _, _, c in got]}

    def instructions(self, obs: np.ndarray, entry: str = "act") -> dict:
        """One call of the entry on the first observation: {self.unit: its count,
        "stack_bytes": the stack it used}."""
        one = self.calls(obs[:1], entry)
        return {self.unit: one["counts"][0], "stack_bytes": one["stack_bytes"][0]}

    def _measure_build(self, obs: np.ndarray, entry: str, label: str | None = None) -> Path:
        """The firmware that calls the entry once per observation, each call between the
        harness's markers (AVR: timed)."""
        call = {"act": "hsnn_measure_act(o)", "act_q": "hsnn_measure_act_q(xq)", "none": "0"}[entry]
        return self.build("MEASURE", obs, call, defines=["HSNN_MEASURE_Q"] if entry == "act_q" else [],
                          keep_as=label or f"measure-{entry}")

    # ------------------------------------------------------------------ building and running

    def sources_digest(self) -> str:
        """SHA-256 of everything that decides the firmware apart from its compiled-in inputs:
        the target, the compiler flags and --define's, the model's files, the harness and (Cortex-M) the
        startup and linker scripts. A stored figure is that of today's C exactly when this
        is unchanged, whatever else in the code moved."""
        flags = (self.target, self.opt, WARNINGS, list(self.spec.cflags))
        h = hashlib.sha256(repr(flags + ((list(self.defines),) if self.defines else ())).encode())
        files = sorted(p for p in self.dir.iterdir() if p.is_file())
        if self.runtime is not None:
            files += sorted(p for p in self.runtime.iterdir() if p.is_file())
        for path in files:
            h.update(f"\0{path.name}\0{path.stat().st_size}\0".encode())
            h.update(path.read_bytes())
        return h.hexdigest()

    def _inputs(self, obs: np.ndarray, where: Path) -> None:
        bits = np.ascontiguousarray(np.asarray(obs, dtype=np.float32)).view(np.uint32)
        rows = ",\n".join("    {" + ", ".join(f"0x{int(v):08X}u" for v in row) + "}" for row in bits)
        (where / "hsnn_inputs.h").write_text(
            "#include <stdint.h>\n"
            f"#define HSNN_N_INPUTS {bits.shape[0]}u\n"
            f"static const uint32_t hsnn_inputs[{bits.shape[0]}][{bits.shape[1]}] HSNN_FLASH = {{\n{rows}\n}};\n")

    def build(self, mode: str, obs: np.ndarray, call: str | None = None, where: Path | None = None,
              defines: list[str] | tuple = (), keep_as: str | None = None) -> Path:
        """The firmware for `mode` with `obs` compiled in, built in `where` (a directory of
        its own, so that several builds can run at once; never the model's directory, where
        the harness's #include "hsnn_inputs.h" would look first). With a keep directory,
        the build is copied to keep/keep_as."""
        where = where or (self.dir / "single")
        where.mkdir(exist_ok=True)
        self._inputs(obs, where)
        elf = where / f"{mode.lower()}.elf"
        defs = [f"-DHSNN_MODE_{mode}", *(f"-D{d}" for d in (*self.defines, *defines))]
        if mode == "CHECK" and self.sends_digests:
            defs.append("-DHSNN_DIGEST")
        if call:
            defs.append(f"-DHSNN_MEASURED_CALL={call}")
        common = ["-std=c99", self.opt, *WARNINGS, *self.spec.cflags, "-ffunction-sections", "-fdata-sections",
                  *defs, "-I", str(where), "-I", str(self.dir)]
        cmd = self._link(mode, common, elf)
        if self.keep is not None and keep_as:
            self._keep_build(elf, keep_as, cmd)
        return elf

    def _keep_build(self, elf: Path, label: str, cmd: list[str]) -> None:
        into = self.keep / label
        into.mkdir(exist_ok=True)
        for src in (elf, elf.with_suffix(".map"), elf.parent / "hsnn_inputs.h"):
            shutil.copy2(src, into / src.name)
        with open(self.keep / "commands.txt", "a") as fh:  # one thread per build appends one line
            fh.write(f"{label}: {' '.join(cmd)}\n")
        self.kept.append(label)

    def run(self, elf: Path, extra: list[str] | None = None, timeout: float = 1200) -> list[list[int]]:
        """Run the firmware (extra: more emulator arguments); its records."""
        return self.records(self._emulate(elf, extra or [], timeout))

    def records(self, text: str) -> list[list[int]]:
        """The records in the harness's text (each ';'-terminated, of hex values), which must
        end with END;."""
        if "FAULT" in text or not text.rstrip().endswith("END;"):
            raise HypersnnError(f"{self.target}: the firmware did not finish ({text.strip()[-80:]!r})")
        records = text.rstrip()[:-4].split(";")
        return [[int(v, 16) for v in r.split()] for r in records if r.strip()]

    # ------------------------------------------------------------------ checks

    def batches(self, n: int) -> int:
        """How many firmware builds and emulator runs check() makes for n inputs."""
        return -(-n // self._batch_size())

    def _batch_size(self) -> int:
        return max(1, min(self.spec.batch, self.input_bytes // (4 * max(self.model.n_inputs, 1))))

    def check(self, obs: np.ndarray, jobs: int | None = None, label: str = "check", on_batch=None) -> dict:
        """Run the trace, act and act_q entries on every observation; count mismatches.

        Every trace value is compared, or, where the target sends digests (AVR), a
        64-bit digest of each trace field's values; the actions always as values. The
        batches run `jobs` emulators at once (default: one per core); on_batch() is called
        as each one finishes; label names the batches' builds (kept as label-0, ...)."""
        batch = self._batch_size()
        chunks = [obs[start:start + batch] for start in range(0, len(obs), batch)]
        jobs = max(1, min(jobs or os.cpu_count() or 1, len(chunks)))
        with ThreadPoolExecutor(jobs) as pool:
            futures = [pool.submit(self._check_batch, f"{label}-{k}", chunk) for k, chunk in enumerate(chunks)]
            for done in as_completed(futures):
                done.result()  # the first failure stops here
                if on_batch is not None:
                    on_batch()
            results = [f.result() for f in futures]
        return {"inputs": int(len(obs)), "mismatches": sum(r[0] for r in results),
                "fields": sorted(set().union(*(r[1] for r in results)))}

    def _check_batch(self, label: str, chunk: np.ndarray) -> tuple[int, set]:
        where = self.dir / label
        where.mkdir(exist_ok=True)
        records = self.run(self.build("CHECK", chunk, where=where, keep_as=label))
        if len(records) != len(chunk):
            raise HypersnnError(f"{self.target}: expected {len(chunk)} results, got {len(records)}")
        got = np.array(records, dtype=np.uint64).view(np.int64)
        ref = as_integers(self.model.trace_batch(chunk), self.fields)
        n_entries = 2 if self.model.integer_entry else 1
        values = field_digests(ref, self.fields) if self.sends_digests else flatten(ref, self.fields)
        want = np.concatenate([values, np.repeat(ref["action"][:, None], n_entries, axis=1)], axis=1)
        if got.shape != want.shape:
            raise HypersnnError(f"{self.target}: records of {got.shape[1]} values, expected {want.shape[1]}")
        bad = (got != want).any(axis=1)
        fields_bad: set = set()
        if bad.any():
            pos = 0
            for f in self.fields:
                width = 1 if self.sends_digests else f.size
                if (got[:, pos:pos + width] != want[:, pos:pos + width]).any():
                    fields_bad.add(f.name)
                pos += width
            if (got[:, pos:] != want[:, pos:]).any():
                fields_bad.add("act")
        shutil.rmtree(where, ignore_errors=True)
        return int(bad.sum()), fields_bad

    # ------------------------------------------------------------------ flash and RAM

    def sizes(self, obs: np.ndarray) -> dict:
        """Flash (text + rodata + data) and static RAM (data + bss) the model adds, and the
        part of that flash which is compiler library routines (soft float: __aeabi_fmul ...)."""
        size_tool = self.binutils + "size"

        def size(elf):
            out = run_tool([self.tool(size_tool), "-A", str(elf)], size_tool).stdout
            sec = {p[0]: int(p[1]) for p in (l.split() for l in out.splitlines()) if len(p) >= 2 and p[1].isdigit()}
            flash = sum(sec.get(k, 0) for k in (".text", ".isr_vector", ".data", ".ARM.exidx"))
            return flash, sec.get(".data", 0) + sec.get(".bss", 0)

        def library(elf):  # the compiler runtime's code: input sections from its archives
            return library_bytes(elf.with_suffix(".map").read_text())

        with_model = self.build("SIZE", obs[:1], keep_as="size")
        (f1, r1), lib1 = size(with_model), library(with_model)
        without = self.build("BASE", obs[:1], keep_as="base")
        (f0, r0), lib0 = size(without), library(without)
        return {"flash_bytes": f1 - f0, "ram_bytes": r1 - r0, "library_flash_bytes": lib1 - lib0}


_MAP_SECTION = re.compile(r"^ (\.\S+)\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)\s+(\S.*)$")
_MAP_NAME_ONLY = re.compile(r"^ (\.\S+)$")
_MAP_CONTINUED = re.compile(r"^\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)\s+(\S.*)$")
_ARCHIVE_MEMBER = re.compile(r"\.a\([^)]*\)$")


def library_bytes(map_text: str) -> int:
    """The flash bytes (code, constants, initialised data) a link took from archives -- the
    compiler's runtime libraries (libgcc, avr-libc's libm and libc; the firmware links no
    other archive) -- from the GNU ld map file. Symbols undercount these routines: some
    assembly routines carry no size (avr-libc's), some are weak (ARMv7-M's __aeabi_fmul),
    some share code (libgcc's float subtraction lies inside its addition); the map file
    lists each input section once, with its size."""
    body = map_text.split("Linker script and memory map", 1)[-1]
    total, pending = 0, None
    for line in body.splitlines():
        m = _MAP_SECTION.match(line)
        if m:
            name, size, source = m.group(1), int(m.group(3), 16), m.group(4)
        elif _MAP_NAME_ONLY.match(line):  # a long section name: its address and size follow
            pending = line.strip()
            continue
        elif pending and (c := _MAP_CONTINUED.match(line)):
            name, size, source = pending, int(c.group(2), 16), c.group(3)
        else:
            pending = None
            continue
        pending = None
        if _ARCHIVE_MEMBER.search(source.strip()) and name.startswith((".text", ".rodata", ".progmem", ".data")):
            total += size
    return total


def field_digests(trace: dict[str, np.ndarray], fields) -> np.ndarray:
    """[N, fields] the harness's HSNN_DIGEST: per trace field, a Fletcher-style pair of
    32-bit sums (a += word; b += a) over the low and high words of each value as an int64,
    as the 64-bit value b << 32 | a."""
    n = trace[fields[0].name].shape[0]
    out = np.empty((n, len(fields)), dtype=np.uint64)
    for k, f in enumerate(fields):
        vals = np.asarray(trace[f.name]).reshape(n, -1).astype(np.int64).view(np.uint64)
        words = np.empty((n, 2 * vals.shape[1]), dtype=np.uint32)
        words[:, 0::2] = (vals & np.uint64(0xFFFFFFFF)).astype(np.uint32)
        words[:, 1::2] = (vals >> np.uint64(32)).astype(np.uint32)
        a = np.cumsum(words, axis=1, dtype=np.uint32)  # wraps modulo 2**32, as the C does
        b = a.sum(axis=1, dtype=np.uint32)
        out[:, k] = (b.astype(np.uint64) << np.uint64(32)) | a[:, -1].astype(np.uint64)
    return out.view(np.int64)
