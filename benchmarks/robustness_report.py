"""Write docs/robustness.md: reward against sensor noise for every shipped model in the paper's
configurations (not yet the mlp-int8 baseline), and MPC.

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
import functools
import json
import math
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from shipped import HEADLINE_STEMS, TASK_DIRS, models_of  # noqa: E402
import robustness_trained  # noqa: E402

# The paper's claim for each task, in its words (its Control problem analysis, one
# subsection per task), and the models it is about.
PAPER_CLAIM = {
    "CartPole-v1": "\"the superior noise resilience of our quantized models, averaging an enhancement of 9.5% "
                   "across varied noise types and intensities\"",
    "Acrobot-v1": "\"our quantized models with HDC's robustness, indicating an average 5.54% boost across noise "
                  "types\"",
    "MountainCar-v0": "\"our quantized models consistently outpace the MLP baseline in diverse noise scenarios\"; "
                      "\"the MLP baseline's performance diminishes sharply, hitting the maximum penalty of -200.0 by "
                      "+0.05GN\"; under Poisson noise \"all SNN models sustain more modest performance declines up "
                      "to +0.05PN\"",
    "LunarLander-v3": "\"our '8bits input+8bits SNN (T = 4)' model surpasses the baseline by an average factor of "
                      "1.824 across all noise scenarios\"",
}
PAPER_CLAIM_MODELS = {"CartPole-v1": ["snn32", "snn8", "snn32-hdc", "snn8-hdc"], "Acrobot-v1": ["snn32-hdc", "snn8-hdc"],
                      "MountainCar-v0": ["snn32", "snn8", "snn32-hdc", "snn8-hdc"], "LunarLander-v3": ["snn8-T4"]}
PAPER_FACTOR = {"LunarLander-v3": ("snn8-T4", "1.824")}  # the paper's mean reward ratio, as printed
# Task whose rewards have a floor every failing episode reaches: MountainCar's cap of 200 steps
FLOOR = {"MountainCar-v0": -200.0}
Z = 1.96  # a cell differs significantly when the mean rewards differ by more than 1.96 standard errors (95%)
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


def cell_verdict(mine: list[float], theirs: list[float]) -> int:
    """+1 / -1 when the model's mean reward in a cell is significantly above / below the MLP's
    (Welch: the difference against Z standard errors of the two means), else 0."""
    x, y = np.asarray(mine, dtype=float), np.asarray(theirs, dtype=float)
    diff = x.mean() - y.mean()
    se = math.sqrt(x.var(ddof=1) / len(x) + y.var(ddof=1) / len(y))
    if se == 0:
        return int(np.sign(diff))
    return 1 if diff > Z * se else -1 if diff < -Z * se else 0


def verdicts(data: dict) -> dict[str, dict[str, dict]]:
    """{model stem: {noise kind or "all": {"better", "worse", "cells"}}} against the sweep's baseline."""
    base = data["summary"][0]["baseline"]
    cells = {(c["model"], c["noise"], c["level"]): c for c in data["results"]}
    out: dict[str, dict[str, dict]] = {}
    for (model, kind, level), c in cells.items():
        if model == base:
            continue
        v = cell_verdict(c["rewards"], cells[(base, kind, level)]["rewards"])
        for key in (kind, "all"):
            t = out.setdefault(stem(model), {}).setdefault(key, {"better": 0, "worse": 0, "cells": 0})
            t["cells"] += 1
            t["better"] += v > 0
            t["worse"] += v < 0
    return out


def floor_level(data: dict, model: str, kind: str, floor: float) -> float | None:
    """The lowest level from which the model's mean reward is the floor at every level up, or None."""
    means = sorted((c["level"], c["reward_mean"]) for c in data["results"] if c["model"] == model and c["noise"] == kind)
    first = None
    for level, mean in means:
        first = (level if first is None else first) if mean <= floor else None
    return first


def in_words(t: dict) -> str:
    b, w, n = t["better"], t["worse"], t["cells"]
    if w == 0 and b == 0:
        return f"no cell significantly different from the MLP ({n} cells)"
    if w == 0:
        return f"more robust: significantly better in {b} of {n} cells, worse in none"
    if b == 0:
        return f"less robust: significantly worse in {w} of {n} cells, better in none"
    return f"mixed: significantly better in {b} and worse in {w} of {n} cells"


def short(t: dict) -> str:
    b, w = t["better"], t["worse"]
    return "no difference" if b == w == 0 else "better" if w == 0 else "worse" if b == 0 else f"mixed ({b}+/{w}-)"


def claims_section(task: str, data: dict) -> list[str]:
    """Per model and noise kind, whether the paper's claim holds for our models."""
    kinds, v = data["noise"], verdicts(data)
    rows = {stem(r["model"]): r for r in data["summary"]}
    out = [f"### {task}", "", f"The paper: {PAPER_CLAIM[task]}.", "",
           "| model | " + " | ".join(kinds) + " | all cells | mean over noise kinds |",
           "|---|" + "---|" * len(kinds) + "---|---|"]
    for m, t in v.items():
        r = rows[m]
        per = [f"{t[k]['better']} / {t[k]['worse']} of {t[k]['cells']} ({100 * r['by_noise'][k]['vs_baseline']:+.1f}%)"
               for k in kinds]
        out.append(f"| {m} | " + " | ".join(per) + f" | {t['all']['better']} / {t['all']['worse']} of "
                   f"{t['all']['cells']} ({100 * r['vs_baseline']:+.1f}%) | {100 * r['vs_baseline_mean_over_noise']:+.1f}% |")
    out.append("")
    for m in PAPER_CLAIM_MODELS[task]:
        r, t = rows[m], v[m]
        parts = sorted(kinds, key=lambda k: -abs(r["by_noise"][k]["vs_baseline"]))
        share = ", ".join(f"{k} {100 * r['by_noise'][k]['vs_baseline'] / len(kinds):+.1f}" for k in parts)
        out.append(f"- {m}: {in_words(t['all'])}; per kind: "
                   + ", ".join(f"{k} {short(t[k])}" for k in kinds)
                   + f". Its {100 * r['vs_baseline_mean_over_noise']:+.1f}% mean over noise kinds is, in points, "
                   + share + ".")
    claimed = {m: v[m]["all"] for m in PAPER_CLAIM_MODELS[task]}
    groups = {"holds (better in some cells, worse in none)":
                  [m for m, t in claimed.items() if t["worse"] == 0 < t["better"]],
              "mostly holds (better in more cells than worse)":
                  [m for m, t in claimed.items() if 0 < t["worse"] < t["better"]],
              "a tie (no cell significantly different, or as many better as worse)":
                  [m for m, t in claimed.items() if t["worse"] == t["better"]],
              "does not hold (worse in more cells than better)":
                  [m for m, t in claimed.items() if t["worse"] > t["better"]]}
    out.append("- The paper's claim, for the models it is about: "
               + "; ".join(f"{name}: {', '.join(ms)}" for name, ms in groups.items() if ms) + ".")
    others = [m for m in v if m not in PAPER_CLAIM_MODELS[task]]
    for m in others:
        out.append(f"- {m} (not a model of the paper's claim): {in_words(v[m]['all'])}, "
                   f"{100 * rows[m]['vs_baseline']:+.1f}% over all cells.")
    if task in PAPER_FACTOR:
        m, printed = PAPER_FACTOR[task]
        ours = rows[m].get("ratio_to_baseline")
        out.append(f"- The paper's factor for {m}, {printed}x the MLP's mean reward: ours is "
                   + ("undefined (negative rewards)" if ours is None else f"{ours:.3f}x") + ".")
    if task in FLOOR:
        floor = FLOOR[task]
        out += ["", f"First level from which the mean reward stays at {floor:g} (every episode fails) at every "
                "higher level, per model and noise kind (\"never\": not within the levels swept):", "",
                "| model | " + " | ".join(kinds) + " |", "|---|" + "---|" * len(kinds)]
        for r in data["summary"]:
            lv = [floor_level(data, r["model"], k, floor) for k in kinds]
            out.append(f"| {stem(r['model'])} | " + " | ".join("never" if x is None else f"{x:g}" for x in lv) + " |")
    return out + [""]


def task_section(task: str, data: dict, cmd: str) -> list[str]:
    d = TASK_DIRS[task]
    rows = data["summary"]
    kinds = data["noise"]
    out = [f"## {task}", "", "```", cmd, "```", "",
           f"{len(data['results'])} cells x {data['episodes']} episodes in {data['wall_time_s']:.0f} s.", "",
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


@functools.cache
def swept_models(task: str) -> list[str]:
    """The task's shipped models in the paper's configurations: the sweeps reproduce its
    Figures 6-21 (the mlp-int8 baseline, not one of them, is not swept yet)."""
    from hypersnn_codegen.configs import CONFIGS
    from hypersnn_codegen.model.checkpoint import read

    return [m for m in models_of(task) if CONFIGS[read(str(ROOT / m))["config"]].in_paper]


def sweep_args(task: str) -> list[str]:
    return ["robustness", *swept_models(task), "--episodes", "100", "--out", f"docs/robustness/{TASK_DIRS[task]}",
            "--quiet"]


def mpc_args(noise: str, steps: str) -> list[str]:
    return ["mpc", "examples/cartpole/snn8-hdc.pt", "--steps", steps, "--noise", noise,
            "--baseline", "examples/cartpole/mlp-fp32.pt", "--json", f"docs/robustness/mpc-{noise.replace(':', '-')}.json",
            "--quiet"]


def write_docs(machine: str | None = None, write: bool = True) -> dict[Path, str]:
    """docs/robustness.md and the sweep times, from the JSON the commands wrote: {path: text},
    written unless write is False (tests/test_docs.py compares them with the committed ones)."""
    from hypersnn_codegen.evaluation.mpc import table_text

    sections, times, headline, claims = [], [], [], []
    for task, d in TASK_DIRS.items():
        data = json.loads((ROOT / "docs" / "robustness" / d / "results.json").read_text())
        steps = sum(t["steps"] for t in data["timing"])
        wall = data["wall_time_s"]
        times.append(f"| {task} | {len(swept_models(task))} | {len(data['results'])} | {data['episodes']} | "
                     f"{steps:,} | {data['jobs']} | {wall:.0f} s | {steps / wall:,.0f} |")
        sections += task_section(task, data, "hypersnn-codegen " + " ".join(shlex.quote(x) for x in sweep_args(task)))
        claims += claims_section(task, data)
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
    machine = machine or f"{platform.machine()}, {len(os.sched_getaffinity(0))} cores"
    timing = ["| task | models | cells | episodes per cell | env steps | worker processes | wall time | steps/s |",
              "|---|---|---|---|---|---|---|---|", *times]
    template = (ROOT / "benchmarks" / "robustness.md.in").read_text()
    text = (template.replace("@HEADLINE@", "\n".join(
                ["| task | model | mean reward over all cells | vs our mlp-fp32 (all cells) | "
                 "(mean over noise kinds) | at least as robust |", "|---|---|---|---|---|---|", *headline]))
            .replace("@TASKS@", "\n".join(sections).rstrip())
            .replace("@CLAIMS@", "\n".join(claims).rstrip())
            .replace("@TRAINED@", robustness_trained.section())
            .replace("@MPC@", "\n".join(mpc).rstrip())
            .replace("@TIMING@", "\n".join(timing))
            .replace("@MACHINE@", machine))
    texts = {ROOT / "docs" / "robustness.md": text,
             ROOT / "benchmarks" / "results" / "robustness_times.md":
                 "# Robustness sweep times\n\nGenerated by `.venv/bin/python benchmarks/robustness_report.py` "
                 f"on {machine}, one task at a time (wall time of the sweep, as its results.json records).\n\n"
                 + "\n".join(timing) + "\n"}
    if write:
        for path, t in texts.items():
            path.write_text(t)
        print("wrote docs/robustness.md and benchmarks/results/robustness_times.md")
    return texts


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tasks", default=",".join(TASK_DIRS))
    ap.add_argument("--replot", action="store_true",
                    help="only draw the plots again from the stored results.json files")
    ap.add_argument("--docs-only", action="store_true", help="only rewrite the docs from the stored JSON")
    a = ap.parse_args()
    if a.replot:
        from hypersnn_codegen.evaluation.robustness import replot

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
