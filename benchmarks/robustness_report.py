"""Write docs/robustness.md: reward against sensor noise for every shipped model, and MPC.

    .venv/bin/python benchmarks/robustness_report.py [--tasks CartPole-v1,...]

For each task it runs, exactly as printed in docs/robustness.md,

    hypersnn-codegen robustness examples/TASK/*.pt --episodes 100 --out docs/robustness/TASK --quiet

(the paper's noise levels for the task, all four noise kinds), timing each sweep, and then

    hypersnn-codegen mpc examples/cartpole/snn8-hdc.pt --steps 1..8 --noise gaussian:0.08 --json ...
    hypersnn-codegen mpc examples/cartpole/snn8-hdc.pt --steps 0..8 --noise gaussian:0.3 --json ...

Sweep times go to benchmarks/results/robustness_times.md. One task at a time, nothing
else running, so the times are this machine's. --docs-only rebuilds the page from the
JSON the commands wrote; --replot draws the plots again from it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from shipped import HEADLINE_STEMS, TASK_DIRS, models_of  # noqa: E402

PAPER_CLAIM = {
    "CartPole-v1": "quantized models +9.5% on average over noise types and levels",
    "Acrobot-v1": "quantized models with HDC +5.54% on average over noise types",
    "MountainCar-v0": "the MLP is the most vulnerable; it reaches -200 by +0.05 GN",
    "LunarLander-v3": "8-bit T=4 SNN 1.824x the baseline on average over all noise scenarios",
}
MPC_RUNS = [("gaussian:0.08", "1..8"), ("gaussian:0.3", "0..8")]


def run(args: list[str]) -> tuple[str, float]:
    cmd = "hypersnn-codegen " + " ".join(shlex.quote(a) for a in args)
    print("$", cmd, flush=True)
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "hypersnn_codegen", *args], cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"failed: {cmd}\n{r.stderr}")
    return r.stdout, wall


def stem(path: str) -> str:
    return Path(path).stem


def task_section(task: str, data: dict, cmd: str) -> list[str]:
    d = TASK_DIRS[task]
    rows = data["summary"]
    kinds = data["noise"]
    out = [f"## {task}", "", "```", cmd, "```", "",
           f"{len(data['results'])} cells x {data['episodes']} episodes in {data['wall_time_s']:.0f} s. "
           f"The paper: {PAPER_CLAIM[task]}.", "",
           "| model | mean reward over all cells | " + " | ".join(f"{k} vs MLP" for k in kinds)
           + " | vs MLP, mean over noise kinds | mean reward / MLP's |",
           "|---|---|" + "---|" * len(kinds) + "---|---|"]
    for r in rows:
        per = [f"{100 * r['by_noise'][k]['vs_baseline']:+.1f}%" for k in kinds]
        ratio = r.get("ratio_to_baseline")
        bold = "**" if stem(r["model"]) in HEADLINE_STEMS[task] else ""
        out.append(f"| {bold}{stem(r['model'])}{bold} | {r['mean_reward']:.2f} | " + " | ".join(per)
                   + f" | {100 * r['vs_baseline_mean_over_noise']:+.1f}% | "
                   + ("-" if ratio is None else f"{ratio:.3f}x") + " |")
    out += ["", "Levels (k): " + "; ".join(
        f"{k} " + ", ".join(f"{v:g}" for v in sorted({c['level'] for c in data['results'] if c['noise'] == k}))
        for k in kinds) + ".", ""]
    for k in kinds:
        out += [f"![{task} {k}](robustness/{d}/{task}-{k}.png)", ""]
    return out


def sweep_args(task: str) -> list[str]:
    return ["robustness", *models_of(task), "--episodes", "100", "--out", f"docs/robustness/{TASK_DIRS[task]}",
            "--quiet"]


def mpc_args(noise: str, steps: str) -> list[str]:
    return ["mpc", "examples/cartpole/snn8-hdc.pt", "--steps", steps, "--noise", noise,
            "--baseline", "examples/cartpole/mlp-fp32.pt", "--json", f"docs/robustness/mpc-{noise.replace(':', '-')}.json",
            "--quiet"]


def write_docs() -> None:
    """docs/robustness.md and the sweep times, from the JSON the commands wrote."""
    from hypersnn_codegen.mpc import table_text

    sections, times, headline = [], [], []
    for task, d in TASK_DIRS.items():
        data = json.loads((ROOT / "docs" / "robustness" / d / "results.json").read_text())
        steps = sum(t["steps"] for t in data["timing"])
        wall = data["wall_time_s"]
        times.append(f"| {task} | {len(models_of(task))} | {len(data['results'])} | {data['episodes']} | "
                     f"{steps:,} | {data['jobs']} | {wall:.0f} s | {steps / wall:,.0f} |")
        sections += task_section(task, data, "hypersnn-codegen " + " ".join(shlex.quote(x) for x in sweep_args(task)))
        for r in data["summary"]:
            if stem(r["model"]) in HEADLINE_STEMS[task]:
                headline.append(f"| {task} | {stem(r['model'])} | {r['mean_reward']:.2f} | "
                                f"{r['vs_baseline']:+.1%} | {r['vs_baseline_mean_over_noise']:+.1%} | "
                                f"{'yes' if r['vs_baseline'] >= 0 else 'no'} |")
    mpc = []
    for noise, steps in MPC_RUNS:
        args = mpc_args(noise, steps)
        result = json.loads((ROOT / args[args.index("--json") + 1]).read_text())
        mpc += ["```", "hypersnn-codegen " + " ".join(shlex.quote(x) for x in args), "```", "",
                *table_text(result).strip().splitlines(), "", f"({result['wall_time_s']:.0f} s)", ""]
    machine = f"{platform.machine()}, {len(os.sched_getaffinity(0))} cores"
    timing = ["| task | models | cells | episodes per cell | env steps | worker processes | wall time | steps/s |",
              "|---|---|---|---|---|---|---|---|", *times]
    template = (ROOT / "benchmarks" / "robustness.md.in").read_text()
    text = (template.replace("@HEADLINE@", "\n".join(
                ["| task | model | mean reward over all cells | vs our mlp-fp32 (all cells) | "
                 "(mean over noise kinds) | at least as robust |", "|---|---|---|---|---|---|", *headline]))
            .replace("@TASKS@", "\n".join(sections).rstrip())
            .replace("@MPC@", "\n".join(mpc).rstrip())
            .replace("@TIMING@", "\n".join(timing))
            .replace("@MACHINE@", machine))
    (ROOT / "docs" / "robustness.md").write_text(text)
    (ROOT / "benchmarks" / "results" / "robustness_times.md").write_text(
        "# Robustness sweep times\n\nGenerated by `.venv/bin/python benchmarks/robustness_report.py` "
        f"on {machine}, one task at a time (wall time of the sweep, as its results.json records).\n\n"
        + "\n".join(timing) + "\n")
    print("wrote docs/robustness.md and benchmarks/results/robustness_times.md")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tasks", default=",".join(TASK_DIRS))
    ap.add_argument("--replot", action="store_true",
                    help="only draw the plots again from the stored results.json files")
    ap.add_argument("--docs-only", action="store_true", help="only rewrite the docs from the stored JSON")
    a = ap.parse_args()
    if a.replot:
        from hypersnn_codegen.robustness import replot

        for task in a.tasks.split(","):
            for p in replot(ROOT / "docs" / "robustness" / TASK_DIRS[task]):
                print("wrote", p.relative_to(ROOT))
        return
    if not a.docs_only:
        for task in a.tasks.split(","):
            run(sweep_args(task))
        for noise, steps in MPC_RUNS:
            run(mpc_args(noise, steps))
    write_docs()


if __name__ == "__main__":
    main()
