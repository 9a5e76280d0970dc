"""Each target-specific form of the generated C against the form without it (issue 21, item 1):

    .venv/bin/python benchmarks/bench_kernels.py [--table-only]

The header of a model carries its forms, chosen by the preprocessor. Each is measured with
and without its switch by `hypersnn-codegen mcu --define ...`, which also checks that form
bit-exact on the target (the check builds get the same definitions):

- Cortex-M4F, the embedding layer's SMLAD on 16-bit weight pairs (HSNN_DSP, on by
  __ARM_FEATURE_DSP) against the plain multiply-adds (--define HSNN_NO_DSP);
- Cortex-M0+, the 64-bit layers of snn32 in 32-bit pieces (HSNN_SPLIT_WIDE, on for Thumb-1:
  spike sums in 8-bit digit planes, the embedding's inputs in 16-bit halves) against their
  plain 64-bit multiply-adds (--define HSNN_SPLIT_WIDE=0).

All of it against the C before issue 21's kernels (commit BEFORE, checked out into a
worktree under benchmarks/out/, its own `mcu` run there), which also shows the form that has
no switch: spike counts passed between layers instead of spike trains (on wherever T > 1).

Writes benchmarks/results/kernels.json (every run with its provenance) and
benchmarks/results/kernels.md (the table: act_q instructions per action, mean / max over
mcu's measurement inputs, and the saving). --table-only rewrites the table from the JSON.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = "benchmarks/bench_kernels.py"
sys.path.insert(0, str(ROOT / "benchmarks"))
from provenance import CLI, provenance, run_cli, show  # noqa: E402

OUT = ROOT / "benchmarks/out/kernels"
BEFORE = "d042ff4"  # main before the kernels of issue 21
RESULTS = ROOT / "benchmarks/results"

# (target, the switch that turns the form off, its name, the models it applies to)
FORMS = [
    ("cortex-m4f", "HSNN_NO_DSP", "SMLAD embedding (HSNN_DSP)",
     ["lunarlander/snn8-T4", "lunarlander/snn8-T2", "lunarlander/snn8-hdc-T4", "acrobot/snn8", "acrobot/snn8-hdc",
      "mountaincar/snn8", "cartpole/snn8"]),
    ("cortex-m0plus", "HSNN_SPLIT_WIDE=0", "32-bit pieces of 64-bit sums (HSNN_SPLIT_WIDE)",
     ["lunarlander/snn32-T4", "lunarlander/snn32-T2", "lunarlander/snn32-hdc-T4", "acrobot/snn32",
      "mountaincar/snn32"]),
]


def measure(model: str, target: str, define: str | None) -> tuple[dict, str]:
    tag = "off" if define else "on"
    out = OUT / f"{model.replace('/', '-')}-{target}-{tag}.json"
    OUT.mkdir(parents=True, exist_ok=True)
    args = ["mcu", f"examples/{model}.pt", "--target", target, "--json", str(out.relative_to(ROOT)), "--quiet"]
    if define:
        args += ["--define", define]
    run_cli(args)
    return json.loads(out.read_text())["results"][0], show(args)


def measure_before(model: str, target: str) -> tuple[dict, str]:
    """The model on the target with the C of commit BEFORE: that commit's tool, run in a
    worktree of it (its package first on the path, as `python -m` puts the working
    directory there)."""
    tree = OUT / f"tree-{BEFORE}"
    if not tree.exists():
        subprocess.run(["git", "worktree", "add", "--detach", str(tree), BEFORE], cwd=ROOT, check=True,
                       capture_output=True)
    out = f"benchmarks/out/kernels/{model.replace('/', '-')}-{target}.json"  # in the worktree
    args = ["mcu", f"examples/{model}.pt", "--target", target, "--json", out, "--quiet"]
    r = subprocess.run([*CLI, *args], cwd=tree, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"failed at {BEFORE}: {show(args)}\n{r.stderr[-3000:]}")
    print(f"[at {BEFORE}] {show(args)}", flush=True)
    return json.loads((tree / out).read_text())["results"][0], show(args)


def main() -> None:
    rows, runs = [], []
    if "--table-only" in sys.argv[1:]:
        record = json.loads((RESULTS / "kernels.json").read_text())
        stored = iter(record["runs"])  # in the order they were made: FORMS, then before / off / on
        for target, switch, form, models in FORMS:
            for model in models:
                rows.append((form, model, target, switch, *[next(stored)["result"] for _ in range(3)]))
    else:
        for target, switch, form, models in FORMS:
            for model in models:
                got = [measure_before(model, target), measure(model, target, switch), measure(model, target, None)]
                for (r, cmd), at in zip(got, (BEFORE, "this record's", "this record's")):
                    if r["mismatches"]:
                        sys.exit(f"{cmd}: {r['mismatches']} mismatches")
                    runs.append({"command": cmd, "commit": at, "result": r})
                rows.append((form, model, target, switch, *[r for r, _ in got]))
        RESULTS.mkdir(parents=True, exist_ok=True)
        record = {"runs": runs, "provenance": provenance([run["command"] for run in runs], SCRIPT,
                                                         ("arm-none-eabi-gcc", "qemu-system-arm"))}
        (RESULTS / "kernels.json").write_text(json.dumps(record, indent=2) + "\n")

    def cell(r: dict) -> str:
        return f"{r['instructions_mean_q']:,.1f} / {r['instructions_max_q']:,}"

    lines = ["# Target-specific forms of the generated C, each with and without its switch", "",
             f"Made by `{SCRIPT}` at commit {record['provenance']['commit']}: `hypersnn-codegen mcu` per model "
             f"and form (the form's switch by `--define`), and at commit {BEFORE} (the C before issue 21's "
             "kernels), -Os; instructions per action of the integer entry `act_q`, mean / max over mcu's "
             "measurement inputs. Every run checked bit-exact on the target (0 mismatches).", "",
             f"| form | model | target | {BEFORE} | now, without the form | now | now / {BEFORE} (mean) |",
             "|---|---|---|---|---|---|---|"]
    for form, model, target, switch, before, off, on in rows:
        lines.append(f"| {form} | {model} | {target} | {cell(before)} | {cell(off)} (`{switch}`) | {cell(on)} | "
                     f"{on['instructions_mean_q'] / before['instructions_mean_q']:.2f} |")
    (RESULTS / "kernels.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
