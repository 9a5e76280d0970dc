"""Flash, RAM, stack and instructions per action on Cortex-M, for shipped models.

    .venv/bin/python benchmarks/bench_mcu.py [--models examples/cartpole/snn8-hdc.pt,...]
                                             [--targets cortex-m0plus,cortex-m3,cortex-m4f] [--opt -Os]

Runs `hypersnn-codegen mcu` (the bit-exactness check on a 500-step episode and 1000
random inputs, then the measurements) and prints one table with the instruction ratio to
the task's mlp-fp32 export, and the issue's targets for CartPole snn8-hdc.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = ["examples/cartpole/snn8-hdc.pt", "examples/cartpole/mlp-fp32.pt", "examples/acrobot/snn8-hdc.pt",
           "examples/acrobot/mlp-fp32.pt", "examples/mountaincar/snn8-hdc.pt", "examples/mountaincar/mlp-fp32.pt",
           "examples/lunarlander/snn8-T4.pt", "examples/lunarlander/mlp-fp32.pt"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", default=",".join(DEFAULT))
    ap.add_argument("--targets", default="cortex-m0plus,cortex-m3,cortex-m4f")
    ap.add_argument("--opt", default="-Os")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "mcu.json"
        cmd = [sys.executable, "-m", "hypersnn_codegen", "mcu", *a.models.split(","), "--target", a.targets,
               "--inputs", "trace,random", "--random", "1000", f"--opt={a.opt}", "--json", str(out)]
        r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        if r.returncode != 0:
            sys.exit(r.stderr + r.stdout)
        results = json.loads(out.read_text())["results"]
    base = {(x["task"], x["target"]): x for x in results if x["config"] == "mlp-fp32"}
    print(f"{'model':36} {'target':14} {'mism.':>5} {'flash B':>8} {'RAM B':>6} {'stack B':>8} "
          f"{'instr (act)':>12} {'instr (act_q)':>14} {'act / mlp':>10}")
    for x in results:
        b = base.get((x["task"], x["target"]))
        ratio = f"{x['instructions_per_inference'] / b['instructions_per_inference']:.3f}" if b else "-"
        print(f"{x['model']:36} {x['target']:14} {x['mismatches']:5d} {x['flash_bytes']:8d} {x['ram_bytes']:6d} "
              f"{x['stack_bytes']:8d} {x['instructions_per_inference']:12d} "
              f"{str(x.get('instructions_per_inference_q', '-')):>14} {ratio:>10}")


if __name__ == "__main__":
    main()
