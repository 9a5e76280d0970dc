"""Train every task in every configuration, evaluate, verify, and write the tables.

    .venv/bin/python benchmarks/reproduce_results.py [--tasks CartPole-v1,...] [--skip-train]

For each model it runs, exactly as written in docs/results.md and examples/*/README.md:

    hypersnn-codegen train --env ENV --config CONFIG --T T --seed 0 --out examples/DIR/FILE \
        --teacher benchmarks/out/teachers/ENV-seed0.pt --quiet
    hypersnn-codegen evaluate examples/DIR/FILE --episodes 100 --json ...
    hypersnn-codegen verify examples/DIR/FILE --episodes 100 --random-inputs 1000000 --json ...

The configurations of one task share its DQN teacher (the first one trains it, the others
reuse the file; reusing gives the same checkpoint as retraining, a test checks it), so the
from-scratch wall time of a configuration is the teacher's time plus its own.
Writes one record per model, benchmarks/results/models/DIR-FILE.json (with its provenance:
commit, versions, the three commands), docs/results.md, examples/DIR/README.md and
benchmarks/results/train_times.md.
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
OUT = ROOT / "benchmarks" / "out"
RESULTS = ROOT / "benchmarks" / "results"
CLI = [sys.executable, "-m", "hypersnn_codegen"]
sys.path.insert(0, str(ROOT / "benchmarks"))
from provenance import provenance  # noqa: E402
from shipped import TASK_DIRS  # noqa: E402

CONFIG_LABELS = {"mlp-fp32": "MLP (baseline, FP32)", "snn32": "32-bit input + 32-bit SNN",
                 "snn8": "8-bit input + 8-bit SNN", "snn32-hdc": "32-bit input + 32-bit SNN + HDC",
                 "snn8-hdc": "8-bit input + 8-bit SNN + HDC"}
FIVE = ("mlp-fp32", "snn32", "snn8", "snn32-hdc", "snn8-hdc")
CITATION = ('"The paper" is Z. Yan, S. Wang, K. Tang, W.-F. Wong, "HyperSNN: A new efficient and\n'
            'robust deep learning model for resource constrained control applications".')

# (task, config, T): the paper's reward (Tables 1-4), None where the paper has no such row
MODELS: list[tuple[str, str, int, float | None]] = [
    *[("CartPole-v1", c, 1, 2000.0) for c in FIVE],
    *[("Acrobot-v1", c, 1, r) for c, r in zip(FIVE, (-93.1, -92.82, -94.21, -89.17, -92.4))],
    *[("MountainCar-v0", c, 1, r) for c, r in zip(FIVE, (-135.59, -136.95, -134.05, -143.1, -131.43))],
    ("LunarLander-v3", "mlp-fp32", 1, 230.33),
    ("LunarLander-v3", "snn32", 2, 174.26),
    ("LunarLander-v3", "snn8", 2, 171.97),
    ("LunarLander-v3", "snn32", 4, 234.71),
    ("LunarLander-v3", "snn8", 4, 227.58),
    ("LunarLander-v3", "snn32-hdc", 4, None),
    ("LunarLander-v3", "snn8-hdc", 4, None),
]
HEADLINE = {("CartPole-v1", "snn8-hdc", 1), ("Acrobot-v1", "snn8-hdc", 1), ("MountainCar-v0", "snn8-hdc", 1),
            ("LunarLander-v3", "snn8", 4), ("LunarLander-v3", "snn8-hdc", 4)}


def model_file(task: str, config: str, T: int) -> str:
    multi_t = task == "LunarLander-v3" and config != "mlp-fp32"
    return f"examples/{TASK_DIRS[task]}/{config}{f'-T{T}' if multi_t else ''}.pt"


def result_file(task: str, path: str) -> Path:
    return RESULTS / "models" / f"{TASK_DIRS[task]}-{Path(path).stem}.json"


def commands(task: str, config: str, T: int) -> dict[str, list[str]]:
    path = model_file(task, config, T)
    tag = Path(path).stem
    d = TASK_DIRS[task]
    train = ["train", "--env", task, "--config", config, "--T", str(T), "--seed", "0", "--out", path,
             "--teacher", f"benchmarks/out/teachers/{task}-seed0.pt", "--quiet"]
    evaluate = ["evaluate", path, "--episodes", "100", "--json", f"benchmarks/out/{d}/{tag}.evaluate.json"]
    verify = ["verify", path, "--episodes", "100", "--random-inputs", "1000000", "--quiet",
              "--json", f"benchmarks/out/{d}/{tag}.verify.json"]
    return {"train": train, "evaluate": evaluate, "verify": verify}


def show(args: list[str]) -> str:
    return "hypersnn-codegen " + " ".join(shlex.quote(a) for a in args)


def run(args: list[str]) -> float:
    print(f"$ {show(args)}", flush=True)
    t0 = time.time()
    proc = subprocess.run(CLI + args, cwd=ROOT)
    if proc.returncode not in (0, 1):  # verify exits 1 on a mismatch: recorded, not fatal
        raise SystemExit(f"failed ({proc.returncode}): {show(args)}")
    return time.time() - t0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default=",".join(TASK_DIRS), help="comma-separated task ids")
    p.add_argument("--skip-train", action="store_true", help="evaluate and verify the existing models")
    p.add_argument("--docs-only", action="store_true", help="only rewrite the tables from the stored results")
    a = p.parse_args()
    if a.docs_only:
        write_docs(collect())
        return 0
    tasks = a.tasks.split(",")
    (RESULTS / "models").mkdir(parents=True, exist_ok=True)
    for task, config, T, paper in MODELS:
        if task not in tasks:
            continue
        cmds = commands(task, config, T)
        path = model_file(task, config, T)
        (OUT / TASK_DIRS[task]).mkdir(parents=True, exist_ok=True)
        store = result_file(task, path)
        entry = json.loads(store.read_text()) if store.exists() else {}
        if not a.skip_train:
            entry["train_wall_s"] = round(run(cmds["train"]), 1)
        run(cmds["evaluate"])
        run(cmds["verify"])
        import torch

        meta = torch.load(ROOT / path, weights_only=True)["metadata"]
        ev = json.loads((ROOT / cmds["evaluate"][-1]).read_text())["results"][0]
        ve = json.loads((ROOT / cmds["verify"][-1]).read_text())
        teacher = meta["stages"][0]
        entry.update({
            "task": task, "config": config, "T": T, "paper_reward": paper, "headline": (task, config, T) in HEADLINE,
            "commands": {k: show(v) for k, v in cmds.items()},
            "reward_mean": ev["reward_mean"], "reward_std": ev["reward_std"], "episodes": ev["episodes"],
            "max_steps": ev["max_steps"],
            "checkpoint_wall_time_s": meta["wall_time_s"], "teacher_reused": meta["teacher_reused"],
            "teacher_wall_time_s": teacher.get("wall_time_s"), "teacher_env_steps": teacher.get("env_steps"),
            "stages": meta["stages"],
            "verify": {k: ve[k] for k in ("episodes", "steps", "mismatches", "random_inputs", "random_mismatches",
                                          "edge_inputs", "edge_mismatches", "max_steps", "reward_mean")},
        })
        entry["path"] = path
        entry["provenance"] = provenance([show(cmds[k]) for k in ("train", "evaluate", "verify")] if not a.skip_train
                                         else [show(cmds[k]) for k in ("evaluate", "verify")],
                                         "benchmarks/reproduce_results.py", tools=("gcc",))
        store.write_text(json.dumps(entry, indent=2, sort_keys=True) + "\n")
    write_docs(collect())
    return 0


def collect() -> dict:
    """Every model's stored result, in the order of MODELS (runs for different tasks may
    go on side by side: each writes only its own files)."""
    results = {}
    for task, config, T, _ in MODELS:
        path = model_file(task, config, T)
        store = result_file(task, path)
        if store.exists():
            results[path] = json.loads(store.read_text())
    return results


def _reward(e: dict) -> str:
    return f"{e['reward_mean']:.2f} ± {e['reward_std']:.2f}"


def _mismatches(e: dict) -> int:
    v = e["verify"]
    return v["mismatches"] + v["random_mismatches"] + v["edge_mismatches"]


def _from_scratch(e: dict) -> float:
    """Wall time of this configuration trained alone: teacher + its own stages."""
    own = e["checkpoint_wall_time_s"]
    return own + (e["teacher_wall_time_s"] or 0.0) if e["teacher_reused"] else own


def mlp_vs_paper(results: dict) -> list[tuple[str, float, float]]:
    """(task, our FP32 MLP's mean reward, the paper's) for each task with both."""
    return [(e["task"], e["reward_mean"], e["paper_reward"]) for e in results.values()
            if e["config"] == "mlp-fp32" and e["paper_reward"] is not None]


def training_differs(results: dict) -> list[str]:
    """Why our rewards are not the paper's, and how far apart the two FP32 baselines are."""
    gaps = [f"{task.split('-')[0]} {'equal (both at the cap)' if ours == paper else f'{100 * (ours - paper) / abs(paper):+.1f}%'}"
            f" ({ours:.2f} vs {paper:g})" for task, ours, paper in mlp_vs_paper(results)]
    return ["**Our training is not the paper's**, so our rewards beside its are two different",
            "experiments, not a reproduction of its numbers. The paper trains each small network with",
            "DQN and fine-tunes it layer by layer (PyTorch 1.6 and 1.7, \"AI gym\"). We train a",
            "Stable-Baselines3 DQN teacher on a float 256x256 MLP, on a shaped reward for CartPole and",
            "MountainCar, and distil it into the paper's network (docs/training.md), on Gymnasium,",
            "the maintained successor of OpenAI Gym (its environment versions, e.g. LunarLander-v3;",
            "the package versions we test with are in requirements-lock.txt). Our own FP32 MLP baselines beat",
            "the paper's, by (ours - paper) / |paper|: " + "; ".join(gaps) + ". Compare each",
            "configuration with our MLP of its task (\"vs our FP32 MLP\"), not with the paper's reward."]


def write_docs(results: dict, machine: str | None = None, write: bool = True) -> dict[Path, str]:
    """docs/results.md, train_times.md and the examples' READMEs from the records: {path: text},
    written unless write is False (tests/test_docs.py compares them with the committed ones)."""
    machine = machine or (f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}, "
                          f"Python {platform.python_version()}")
    texts: dict[Path, str] = {}
    lines = ["# Results: the paper's Tables 1-4 (reward columns) beside ours", "",
             "Generated by `.venv/bin/python benchmarks/reproduce_results.py` (do not edit by hand); the",
             "raw numbers and their provenance (commit, commands) are in",
             "`benchmarks/results/models/`. Every model was trained with seed 0",
             "and evaluated on 100 episodes from the seeded initial states 0..99, which training never",
             "sees (it draws from seeds >= 10^9), at the paper's step caps: CartPole 2000, Acrobot 500,",
             "MountainCar 200, LunarLander 1000. Each row names the command that produced its cell;",
             "`verify` compares the exported C with the Python reference over the same 100 episodes,",
             "1,000,000 random and ~20,000 edge-value inputs. \"vs our FP32 MLP\" is",
             "(ours - MLP) / |MLP| for the same task: positive means more reward than the baseline.", "",
             *CITATION.splitlines(), "", *training_differs(results), ""]
    for task in TASK_DIRS:
        rows = [(p, e) for p, e in results.items() if e["task"] == task]
        if not rows:
            continue
        mlp = next((e["reward_mean"] for _, e in rows if e["config"] == "mlp-fp32"), None)
        lines += [f"## {task}", "", "| configuration | T | paper | ours (mean ± std, 100 episodes) | vs our FP32 MLP | "
                  "C vs reference mismatches | model | command |",
                  "|---|---|---|---|---|---|---|---|"]
        for p, e in rows:
            paper = "—" if e["paper_reward"] is None else f"{e['paper_reward']:g}"
            star = " **(headline)**" if e["headline"] else ""
            rel = "—" if mlp is None or e["config"] == "mlp-fp32" else \
                f"{100 * (e['reward_mean'] - mlp) / abs(mlp):+.1f}%"
            lines.append(f"| {CONFIG_LABELS[e['config']]}{star} | {e['T']} | {paper} | {_reward(e)} | {rel} | "
                         f"{_mismatches(e)} | `{p}` | `{e['commands']['evaluate'].split(' --json')[0]}` |")
        lines += ["", "Trained by:", ""]
        lines += [f"    {e['commands']['train']}" for _, e in rows]
        lines.append("")
    lines += [f"Machine: {machine}.", ""]
    texts[ROOT / "docs" / "results.md"] = "\n".join(lines)

    times = ["# Training wall time per task and configuration", "",
             "Generated by `.venv/bin/python benchmarks/reproduce_results.py`. `teacher` is the DQN",
             "teacher of the task (trained once, by the first configuration, and reused by the",
             "others); `own stages` is everything after it (distillation, SNN, HDC, the final",
             "100-episode test); `from scratch` = teacher + own stages, what `train` takes without",
             f"`--teacher`. Machine: {machine}. The own stages come from the last run of this script",
             "(one configuration at a time); the teacher times from the run that trained the cached",
             "teacher. `benchmarks/bench_train.py` times the headline configurations from scratch.", "",
             "| task | configuration | T | teacher (s) | teacher env steps | own stages (s) | from scratch (s) |",
             "|---|---|---|---|---|---|---|"]
    for p, e in results.items():
        own = e["checkpoint_wall_time_s"]
        if not e["teacher_reused"]:
            own -= e["teacher_wall_time_s"] or 0
        times.append(f"| {e['task']} | {e['config']} | {e['T']} | {e['teacher_wall_time_s']} | "
                     f"{e['teacher_env_steps']} | "
                     f"{own:.1f} | {_from_scratch(e):.1f} |")
    texts[RESULTS / "train_times.md"] = "\n".join(times) + "\n"

    for task, d in TASK_DIRS.items():
        rows = [(p, e) for p, e in results.items() if e["task"] == task]
        if not rows:
            continue
        readme = [f"# {task} examples", "",
                  "Generated by `.venv/bin/python benchmarks/reproduce_results.py`. Each model was trained",
                  "by the command below (seed 0; the `--teacher` file only saves retraining the shared DQN",
                  "teacher, the checkpoint is the same without it), evaluated on 100 unseen episodes at the",
                  "paper's step cap, and verified bit-exact in C. Wall times: two trainings ran side by",
                  "side on the 2-core machine (`benchmarks/results/train_times.md`); one at a time, see",
                  "`benchmarks/README.md`.", "",
                  "| model | configuration | T | reward (100 episodes) | wall time from scratch | C mismatches |",
                  "|---|---|---|---|---|---|"]
        for p, e in rows:
            readme.append(f"| `{Path(p).name}` | {e['config']} | {e['T']} | {_reward(e)} | {_from_scratch(e):.0f} s | "
                          f"{_mismatches(e)} |")
        readme += ["", "Commands:", ""]
        for p, e in rows:
            readme += [f"    {e['commands']['train']}", f"    {e['commands']['evaluate'].split(' --json')[0]}",
                       f"    {e['commands']['verify'].split(' --json')[0]}", ""]
        texts[ROOT / "examples" / d / "README.md"] = "\n".join(readme)
    if write:
        for path, text in texts.items():
            path.write_text(text)
    return texts


if __name__ == "__main__":
    raise SystemExit(main())
