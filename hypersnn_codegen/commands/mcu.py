"""`hypersnn-codegen mcu`: build the C for Cortex-M/AVR, run it emulated, check it, measure it."""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from hypersnn_codegen.commands.options import add_env, add_json, add_models, add_quiet, nonnegative, use_env
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.fileio import check_file, write_json
from hypersnn_codegen.limits import MEASURE_INPUTS

NAME = "mcu"


def add_parser(sub) -> None:
    mc = sub.add_parser(NAME, help="build the C for Cortex-M/AVR, run it emulated, check it bit-exact, measure it",
                        description="Build a test firmware around each MODEL's exported header for each target, "
                                    "run it emulated (QEMU; simavr for AVR), compare every action and trace value "
                                    "with the reference, and measure flash, static RAM, stack and instructions "
                                    "per action (CPU cycles on AVR): the mean and the maximum over one call per "
                                    f"measurement input ({MEASURE_INPUTS['trace']} closed-loop steps, {MEASURE_INPUTS['random']} random, "
                                    f"{MEASURE_INPUTS['edge']} edge rows; the JSON "
                                    "also has one call on the first step, and the input that gave the maximum). "
                                    "Exit 1 on any mismatch.")
    add_models(mc)
    mc.add_argument("--target", default="cortex-m0plus,cortex-m4f",
                    help="comma-separated: cortex-m0plus, cortex-m3, cortex-m4f, avr (ATmega2560 under simavr; "
                         "reports CPU cycles) (default cortex-m0plus,cortex-m4f)")
    mc.add_argument("--inputs", default="trace,random,edge",
                    help="comma-separated: trace (500 recorded closed-loop steps: seed 0's episode, then "
                         "seed 1's, ...; a classifier: its test set), random, edge (default: all)")
    mc.add_argument("--random", type=nonnegative, default=10_000, help="random inputs (default 10000)")
    mc.add_argument("--seed", type=nonnegative, default=0)
    mc.add_argument("--opt", choices=("-Os", "-O2"), default="-Os", help="optimisation level (default -Os)")
    mc.add_argument("--define", action="append", default=[], type=c_define, metavar="NAME[=VALUE]",
                    help="a preprocessor definition for every build, checks included (repeatable): measure "
                         "and check another form of the header, e.g. HSNN_NO_DSP (no SMLAD on a DSP core) "
                         "or HSNN_SPLIT_WIDE=0 / =1 (64-bit layers in 32-bit pieces off / on)")
    add_env(mc)
    add_json(mc, "write the results as JSON", metavar="FILE")
    mc.add_argument("--keep", default=None, metavar="DIR",
                    help="keep each run's firmware in DIR/MODEL-TARGET: the sources, the compiler commands, "
                         "and every build's ELF, map file and compiled-in inputs")
    add_quiet(mc)
    mc.set_defaults(func=run)


_DEFINE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(=[A-Za-z0-9_]*)?\Z")


def c_define(text: str) -> str:
    """--define NAME or NAME=VALUE: an identifier and an optional plain value (nothing that a
    compiler would read as another option)."""
    if not _DEFINE.match(text):
        raise argparse.ArgumentTypeError(f"{text!r} is not NAME or NAME=VALUE (letters, digits, '_')")
    return text


def keep_directories(keep: str, runs: list[tuple[str, str]]) -> list[Path]:
    """A directory per run: DIR/MODEL-TARGET, numbered if a name repeats."""
    if Path(keep).exists() and not Path(keep).is_dir():
        raise HypersnnError(f"--keep {keep}: exists and is not a directory")
    names: set[str] = set()
    out = []
    for path, t in runs:
        name, n = f"{Path(path).stem}-{t}", 1
        while name in names:
            n += 1
            name = f"{Path(path).stem}-{n}-{t}"
        names.add(name)
        out.append(Path(keep) / name)
    return out


def mean_max(result: dict, entry: str) -> str:
    """The table's "mean / max" of one entry ("-" for a model without the entry)."""
    key = f"{result['unit']}_{{}}{'_q' if entry == 'act_q' else ''}"
    mean = result.get(key.format("mean"))
    return "-" if mean is None else f"{mean:.1f} / {result[key.format('max')]}"


def run(a) -> int:
    # late: the firmware builds read checkpoints with torch and record episodes with
    # gymnasium (seconds), which --help does not need
    from hypersnn_codegen.evaluation.on_target import INPUT_KINDS, parse_list, prepare_keep, run_mcu
    from hypersnn_codegen.targets.registry import TARGETS, check_tools

    targets = parse_list("--target", a.target, TARGETS)
    inputs = parse_list("--inputs", a.inputs, INPUT_KINDS)
    for t in targets:  # every program every target needs, before hours of builds for the first
        check_tools(t)
    if a.json:
        check_file(a.json, "--json")  # before hours of builds, not after them
    use_env(a, a.models, runs_episodes="trace" in inputs)  # only the trace inputs run episodes
    runs = [(path, t) for path in a.models for t in targets]
    keeps: list[Path | None] = [None] * len(runs)
    if a.keep:
        keeps = keep_directories(a.keep, runs)
        for where in keeps:
            prepare_keep(where)
    # what "per action" counts: instructions on Cortex-M, CPU cycles on AVR (simavr)
    units = {TARGETS[t].family.unit for t in targets}
    unit = units.pop() if len(units) == 1 else "instructions (Cortex-M) / cycles (AVR)"
    results = []
    for (path, t), keep in zip(runs, keeps):
        r = run_mcu(path, t, inputs, opt=a.opt, random_count=a.random, seed=a.seed, progress=not a.quiet, keep=keep,
                    defines=a.define)
        if not results:  # the table's head once there is a row for it: a refusal prints only its error
            print(f"| model | target | inputs | mismatches | flash B | RAM B | stack B | {unit} (act) mean / max "
                  "| (act_q) mean / max |")
            print("|---|---|---|---|---|---|---|---|---|")
        results.append(r)
        print(f"| {path} | {t} | {sum(r['inputs'].values())} | {r['mismatches']} | {r['flash_bytes']} | "
              f"{r['ram_bytes']} | {r['stack_bytes']} | {mean_max(r, 'act')} | {mean_max(r, 'act_q')} |", flush=True)
        if keep is not None:
            print(f"kept in {keep}: the firmware sources, commands.txt and {len(r['kept']['builds'])} builds "
                  f"(ELF, map file, inputs): {', '.join(r['kept']['builds'])}", file=sys.stderr)
    if a.json:
        write_json(a.json, {"results": results}, "--json")
    return 1 if any(r["mismatches"] for r in results) else 0
