"""The AVR target: avr-gcc with avr-libc for the ATmega2560 (8-bit, int is 16 bits; 256 KB
flash, 8 KB RAM), run under simavr. The harness writes on USART0, which simavr shows on
stderr; a check sends one digest per trace field (HSNN_DIGEST), not every value, as the
simulated UART is slow. Each call is counted in CPU cycles by Timer1 (simavr has no
instruction trace to count), less a calibration build's count for the timer's start and
stop. Tables are read through pgm_read_*, which reaches only the first 64 KB of flash: the
model's tables and the compiled-in inputs must end there."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hypersnn_codegen.codegen.render import AVR_MACROS, AVR_MAX_TABLES, avr_table_problem
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.targets.base import ANSI, Firmware, run_tool

AVR_VECTORS_RESERVE = 1024  # the ATmega2560's vector table (228 B) and a margin, before .progmem
CLOCK_HZ = "16000000"


class Avr(Firmware):
    tools = ("avr-gcc", "avr-nm", "avr-size", "simavr")
    needs = "the avr target needs the Debian packages gcc-avr avr-libc simavr"
    binutils = "avr-"
    unit = "cycles"
    builds_per_measure = 2  # each measured call and its calibration build
    sends_digests = True
    macros = AVR_MACROS

    def _check_header(self, header: str) -> None:
        problem = avr_table_problem(header)
        if problem is not None:
            raise HypersnnError(f"{self.name}.h cannot be built for AVR: {problem}")

    def _input_room(self, room: int, table_bytes: int) -> int:
        # The inputs compiled into the firmware sit in flash beside the model's tables, and
        # pgm_read_* reaches only the first 64 KB: a large model leaves less room for them
        # (AVR_VECTORS_RESERVE keeps clear of the vector table before .progmem).
        return min(room, AVR_MAX_TABLES + 1 - AVR_VECTORS_RESERVE - table_bytes)

    def _link(self, mode: str, common: list[str], elf: Path) -> list[str]:
        cmd = [self.tool("avr-gcc"), *common, str(self.dir / "harness.c"), "-Wl,--gc-sections",
               f"-Wl,-Map={elf.with_suffix('.map')}", "-o", str(elf)]
        run_tool(cmd, f"avr-gcc ({mode.lower()})")
        self._check_flash_reach(elf)
        return cmd

    def _check_flash_reach(self, elf: Path) -> None:
        """Every table read through pgm_read_* (the model's and the inputs) must end in the
        first 64 KB of flash, or the firmware would read other bytes without a word."""
        nm = run_tool([self.tool("avr-nm"), "-S", str(elf)], "avr-nm").stdout
        for line in nm.splitlines():
            parts = line.split()
            if len(parts) == 4 and parts[3] in self.tables:
                end = int(parts[0], 16) + int(parts[1], 16)
                if end > AVR_MAX_TABLES + 1:
                    raise HypersnnError(f"{elf.name}: table {parts[3]} ends at flash byte {end}, beyond the "
                                        f"{AVR_MAX_TABLES + 1} bytes pgm_read_* reaches on AVR")

    def _emulate(self, elf: Path, extra: list[str], timeout: float) -> str:
        cmd = [self.tool("simavr"), "-m", self.spec.machine, "-f", CLOCK_HZ, *extra, str(elf)]
        text = run_tool(cmd, "simavr", timeout).stderr  # simavr prints the UART on stderr
        return ANSI.sub("", text).replace("\n", "").replace(".", "")  # and each newline as '.'

    def _calls(self, obs: np.ndarray, entry: str, label: str) -> list[tuple[int, int, int]]:
        """Each observation's call of the entry: its action, its stack and its CPU cycles by
        Timer1, less the timer's own start and stop (a `none` build's count for the same
        observation)."""
        rows = [tuple(r) for r in self.run(self._measure_build(obs, entry, label))]
        if entry == "none":
            return rows
        base = self._calls(obs, "none", label.replace(entry, "none"))
        return [(r, stack, cycles - b[2]) for (r, stack, cycles), b in zip(rows, base)]
