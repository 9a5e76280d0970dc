"""The Cortex-M targets: arm-none-eabi-gcc, freestanding with runtime/mcu/cortex_m's startup
and linker scripts, run under QEMU with semihosting (the harness writes on the host's
stderr). Each call is counted in instructions from QEMU's execution log, between its pair
of marker calls: every instruction from the call to its return, library routines included.
The stack a call uses is found by painting RAM below the stack pointer (in the harness)."""

from __future__ import annotations

import re
import subprocess
import threading
from pathlib import Path

import numpy as np

from hypersnn_codegen.codegen.resources import runtime_dir
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.targets.base import ANSI, Firmware, run_tool

CC = "arm-none-eabi-gcc"
QEMU = "qemu-system-arm"


class CortexM(Firmware):
    tools = (CC, "arm-none-eabi-nm", "arm-none-eabi-size", QEMU)
    needs = "the Cortex-M targets need the Debian packages gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm"
    binutils = "arm-none-eabi-"
    unit = "instructions"

    @property
    def runtime(self) -> Path:
        return runtime_dir() / "mcu" / "cortex_m"

    def _kept_runtime(self) -> list[Path]:
        return [self.runtime / "startup.c", *sorted(self.runtime.glob("*.ld"))]

    def _link(self, mode: str, common: list[str], elf: Path) -> list[str]:
        cmd = [self.tool(CC), *common, "-ffreestanding", "-nostdlib", "-nostartfiles", "-T", self.spec.ld,
               "-L", str(self.runtime), str(self.runtime / "startup.c"), str(self.dir / "harness.c"), "-lgcc",
               "-Wl,--gc-sections", f"-Wl,-Map={elf.with_suffix('.map')}", "-o", str(elf)]
        run_tool(cmd, f"{CC} ({self.target}, {mode.lower()})")
        return cmd

    def _emulate(self, elf: Path, extra: list[str], timeout: float) -> str:
        cmd = [self.tool(QEMU), "-M", self.spec.machine, "-nographic", "-semihosting-config",
               "enable=on,target=native", *extra, "-kernel", str(elf)]
        text = run_tool(cmd, f"{QEMU} -M {self.spec.machine}", timeout).stderr  # semihosting writes there
        return ANSI.sub("", text).replace("\n", "")

    def _symbols(self, elf: Path) -> dict[str, int]:
        """Symbol addresses, without the Thumb bit."""
        nm = run_tool([self.tool("arm-none-eabi-nm"), str(elf)], "arm-none-eabi-nm").stdout
        return {parts[2]: int(parts[0], 16) & ~1 for parts in (l.split() for l in nm.splitlines()) if len(parts) == 3}

    def _calls(self, obs: np.ndarray, entry: str, label: str) -> list[tuple[int, int, int]]:
        """Each observation's call of the entry: its action and stack from the harness's
        records, its instructions counted between its pair of marker calls in QEMU's
        execution log."""
        elf = self._measure_build(obs, entry, label)
        sym = self._symbols(elf)
        text, counts = self._run_counting(elf, sym["hsnn_marker_begin"], sym["hsnn_marker_end"])
        records = self.records(text)
        if len(counts) != len(records):
            raise HypersnnError(f"{self.target}: the execution log has {len(counts)} marker pairs for "
                                f"{len(records)} calls")
        return [(r, stack, n) for (r, stack, _), n in zip(records, counts)]

    def _run_counting(self, elf: Path, begin: int, end: int, timeout: float = 3600) -> tuple[str, list[int]]:
        """Run elf under QEMU with its execution log streamed through a pipe (a call of a
        large float model logs hundreds of MB): the harness's text, and per marker pair the
        instructions counted (BlockCounter)."""
        errors = elf.with_suffix(".stderr")
        cmd = [self.tool(QEMU), "-M", self.spec.machine, "-nographic", "-semihosting-config",
               "enable=on,target=native", "-d", "in_asm,exec,nochain", "-D", "/dev/stdout", "-kernel", str(elf)]
        counter = BlockCounter(begin, end)
        timed_out = threading.Event()
        with open(errors, "w") as err:
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, stdin=subprocess.DEVNULL)
            watchdog = threading.Timer(timeout, lambda: (timed_out.set(), proc.kill()))
            watchdog.start()
            try:
                tail = b""
                while chunk := proc.stdout.read(1 << 20):
                    cut = chunk.rfind(b"\n") + 1  # whole lines only; the rest waits for the next chunk
                    counter.feed(tail + chunk[:cut])
                    tail = chunk[cut:] if cut else tail + chunk
                counter.feed(tail)
                code = proc.wait()
            finally:
                watchdog.cancel()
                if proc.poll() is None:  # a log the counter refused: stop QEMU too
                    proc.kill()
                    proc.wait()
                proc.stdout.close()
        text = errors.read_text()  # semihosting writes on QEMU's stderr
        errors.unlink()
        what = f"{QEMU} -M {self.spec.machine}"
        if timed_out.is_set():
            raise HypersnnError(f"{what}: timed out after {timeout:.0f} s")
        if code != 0:
            first = text.strip().splitlines()
            raise HypersnnError(f"{what} failed: {first[0] if first else 'exit ' + str(code)}")
        return ANSI.sub("", text).replace("\n", ""), counter.counts


# QEMU's `-d in_asm,exec,nochain` log, line by line: "IN:" opens the guest code of a block it
# has just translated, one "0x<pc>:" line per instruction; "Trace" is the entry into a block,
# with [cs_base/pc/flags/cflags], the key QEMU itself finds the block by
_LOG_LINE = re.compile(rb"^(?:(IN:)|0x([0-9a-f]+):|"
                       rb"Trace \d+: 0x[0-9a-f]+ \[(([0-9a-f]+)/([0-9a-f]+)/[0-9a-f]+/[0-9a-f]+)\])", flags=re.M)


class BlockCounter:
    """Instructions per marker pair, from QEMU's log of translated and entered blocks.

    With `nochain` every block's entry is logged, and a block runs whole (it ends at the
    first branch; the model raises no exception mid-block), so the instructions executed
    are the sum of the entered blocks' lengths, as each block's translation (logged just
    before its first entry) lists them: the same count as single-stepping, 5x faster.
    Counted: from the return of hsnn_marker_begin to the entry of hsnn_marker_end, less
    the branch into the second marker (so that a call of nothing counts 0)."""

    def __init__(self, begin: int, end: int):
        self.begin, self.end = begin, end
        self.counts: list[int] = []
        self._length: dict[bytes, int] = {}  # block key -> instructions
        self._block: list = [None, 0]  # the translation being read: [first pc, instructions]
        self._reading = False
        self._state = "outside"  # or "begin" (inside the first marker), "counting"
        self._count = 0

    def feed(self, text: bytes) -> None:
        for m in _LOG_LINE.finditer(text):
            if m.group(1):
                self._reading, self._block = True, [None, 0]
            elif m.group(2) is not None:
                if self._reading:
                    if self._block[0] is None:
                        self._block[0] = int(m.group(2), 16)
                    self._block[1] += 1
            else:
                self._enter(m.group(3), int(m.group(5), 16))

    def _enter(self, key: bytes, pc: int) -> None:
        if self._reading:  # normally the first entry of the block just translated
            if self._block[0] == pc:
                self._length[key] = self._block[1]
            # else a block translated and not entered: unknown, so an error if it is ever counted
            self._reading = False
        if self._state == "outside":
            if pc == self.begin:
                self._state = "begin"
            return
        if self._state == "begin":
            if self.begin <= pc < self.begin + 8:  # still the marker's own body
                return
            self._state, self._count = "counting", 0
        if pc == self.end:
            self.counts.append(self._count - 1)
            self._state = "outside"
            return
        if key not in self._length:
            raise HypersnnError(f"the execution log enters 0x{pc:x} without its translation")
        self._count += self._length[key]
