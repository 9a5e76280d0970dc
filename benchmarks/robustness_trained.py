"""Robustness by training, measured fairly: the grids of benchmarks/grids/robustness-TASK.toml
(the paper's five configurations x 3 training seeds, each trained on clean observations and
with noise-aware training, every model swept under the four noise kinds at the task's levels,
100 episodes per cell) summarised with confidence intervals over the seeds.

    hypersnn-codegen sweep benchmarks/grids/robustness-TASK.toml --out benchmarks/sweeps/TASK
    .venv/bin/python benchmarks/robustness_trained.py [--tasks CartPole-v1,...] [--docs-only]
    .venv/bin/python benchmarks/robustness_trained.py --tried benchmarks/sweeps/tried/NAME

The script reads each finished sweep's cells and writes one compact record per task,
benchmarks/results/robustness_trained/TASK.json (every model's mean reward per noise kind and
level, with the sweep's command and commit), and the plots docs/robustness/trained/TASK-KIND.png.
robustness_report.py writes the section of docs/robustness.md from those records
(`section`), so --docs-only there or here rebuilds the page without the sweeps. --tried does
the same for a variant tried beside a grid (NAME/grid.toml and its sweep in NAME/<task>/):
NAME/record.json, NAME/tables.md and the plots in NAME/.

Statistics: a model's score under a noise kind is its mean reward over that kind's levels
(100 episodes each). Over the 3 seeds, a configuration's score is the mean with a 95%
confidence interval (Student's t, 2 degrees of freedom: 4.303 standard errors). A
configuration is compared with the mlp-fp32 trained the same way (clean or with the same
noise) by the per-seed difference (seed s of both shares its DQN teacher): better / worse
when the interval of the mean difference lies above / below 0, otherwise a tie; and each
configuration trained noise-aware with itself trained clean, paired by seed alike.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from shipped import TASK_DIRS  # noqa: E402

RECORDS = ROOT / "benchmarks" / "results" / "robustness_trained"
PLOTS = ROOT / "docs" / "robustness" / "trained"
T95 = {2: 12.706, 3: 4.303, 4: 3.182, 5: 2.776}  # Student's t, two-sided 95%, by number of seeds
CONFIGS = ("snn8", "snn8-hdc", "snn32", "snn32-hdc", "mlp-fp32")
BASELINE = "mlp-fp32"
KINDS = ("gaussian", "uniform", "poisson", "jitter")
TRIED_GRID = "grid.toml"  # a tried variant's grid, in its directory (--tried)


def sweep_dir(task: str) -> Path:
    return ROOT / "benchmarks" / "sweeps" / TASK_DIRS[task]


def sweep_command(task: str) -> str:
    d = TASK_DIRS[task]
    return f"hypersnn-codegen sweep benchmarks/grids/robustness-{d}.toml --out benchmarks/sweeps/{d}"


def collect(task: str, base: Path | None = None, grid: str | None = None, command: str | None = None) -> dict:
    """The record of one finished sweep (by default the task's grid's, else the sweep in
    `base` of the grid file `grid` run by `command`): per model its mean reward per noise
    kind and level."""
    from provenance import versions

    base = base or sweep_dir(task)
    summary = json.loads((base / "summary.json").read_text())
    models, commits = [], set()
    for row in summary["rows"]:
        cell = base / "cells" / row["model"]
        done = json.loads((cell / "robustness" / "done.json").read_text())
        if done["status"] != "ok":
            raise SystemExit(f"{task}: robustness cell of {row['model']} is {done['status']}: finish the sweep first")
        if not done.get("commit") or done["commit"].endswith("-dirty"):
            raise SystemExit(f"{task}: {row['model']} ran outside a clean git tree ({done.get('commit')}): rerun it")
        commits.add(done["commit"])
        results = json.loads((cell / "robustness" / "robustness" / "results.json").read_text())
        levels: dict[str, dict[str, float]] = {}
        for c in results["results"]:
            levels.setdefault(c["noise"], {})[f"{c['level']:g}"] = round(float(c["reward_mean"]), 4)
        verify = row.get("verify") or {}
        models.append({"config": row["config"], "T": row["T"], "seed": row["seed"], "commit": done["commit"],
                       "train_noise": row["train_noise"], "episodes": results["episodes"],
                       "test_reward": row["train"].get("test_reward_mean"),
                       "verify_mismatches": verify.get("mismatches"), "verify_comparisons": verify.get("comparisons"),
                       "reward": levels})
    newest = latest(commits)
    recorded = "collected from the sweep's cells by benchmarks/robustness_trained.py"
    if len(commits) > 1:
        recorded += (f"; the cells ran at {len(commits)} commits (each model's `commit`), the newest "
                     "descending from the others")
    return {"task": task, "grid": grid or f"benchmarks/grids/robustness-{TASK_DIRS[task]}.toml", "models": models,
            "provenance": {"commit": newest, "command": [command or sweep_command(task)], "versions": versions(),
                           "recorded": recorded}}


def latest(commits: set[str]) -> str:
    """The one of `commits` that descends from all the others (a sweep resumed at a later
    commit keeps the cells it had finished: e.g. the clean-trained cells when only
    noise-aware training changed); anything else is refused."""
    import subprocess

    for c in commits:
        if all(subprocess.run(["git", "merge-base", "--is-ancestor", o, c], cwd=ROOT).returncode == 0
               for o in commits if o != c):
            return c
    raise SystemExit(f"the sweep's cells ran at commits of no single line ({sorted(commits)})")


def score(model: dict, kind: str | None) -> float:
    """Mean reward over the kind's levels (None: over every kind's, each kind weighted alike)."""
    if kind is None:
        return float(np.mean([score(model, k) for k in model["reward"]]))
    return float(np.mean(list(model["reward"][kind].values())))


def interval(values: list[float]) -> tuple[float, float]:
    """(mean, half-width of the 95% interval) over seeds."""
    x = np.asarray(values, dtype=float)
    if len(x) < 2:
        return float(x.mean()), math.inf
    return float(x.mean()), T95.get(len(x), 1.96) * float(x.std(ddof=1)) / math.sqrt(len(x))


def groups(record: dict) -> dict[tuple[str, str], dict[int, dict]]:
    """{(config, train_noise): {seed: model}}."""
    out: dict[tuple[str, str], dict[int, dict]] = {}
    for m in record["models"]:
        out.setdefault((m["config"], m["train_noise"]), {})[m["seed"]] = m
    return out


def compare(record: dict, config: str, noise: str, kind: str | None) -> dict:
    """The configuration against the mlp-fp32 trained the same way, paired by seed."""
    g = groups(record)
    return paired(g[(config, noise)], g[(BASELINE, noise)], kind)


def training_effect(record: dict, config: str, kind: str | None) -> dict:
    """The configuration trained noise-aware against the same configuration trained clean,
    paired by seed (seed s of both shares its DQN teacher): what noise-aware training gains."""
    g = groups(record)
    return paired(g[(config, noise_aware(g, config))], g[(config, "")], kind)


def noise_aware(g: dict[tuple[str, str], dict], config: str) -> str | None:
    """The training noise of the configuration's noise-aware models in groups `g` (a grid
    trains one), or None when it has none."""
    return next((n for c, n in g if c == config and n), None)


def paired(mine: dict[int, dict], base: dict[int, dict], kind: str | None) -> dict:
    """The mean per-seed difference of `mine` to `base` with its 95% interval, relative to
    base's mean score, and the verdict: better / worse when the interval lies above / below 0."""
    seeds = sorted(set(mine) & set(base))
    diff = [score(mine[s], kind) - score(base[s], kind) for s in seeds]
    mean, half = interval(diff)
    ref = float(np.mean([score(base[s], kind) for s in seeds]))
    verdict = "better" if mean - half > 0 else "worse" if mean + half < 0 else "tie"
    return {"mean": mean, "half": half, "relative": mean / abs(ref) if ref else math.nan, "verdict": verdict,
            "seeds": len(seeds)}


def noise_label(noise: str) -> str:
    return "clean" if not noise else "noise-aware"


def plot(record: dict, out_dir: Path) -> list[Path]:
    """Per noise kind: mean reward against level, one line per configuration (mean over seeds)
    and a band from the lowest to the highest seed, clean and noise-aware training side by side."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    g = groups(record)
    noises = sorted({n for _, n in g})
    written = []
    for kind in KINDS:
        fig, axes = plt.subplots(1, len(noises), figsize=(6 * len(noises), 4.2), sharey=True, squeeze=False)
        for ax, noise in zip(axes[0], noises):
            for config in CONFIGS:
                seeds = g.get((config, noise))
                if not seeds:
                    continue
                levels = sorted(next(iter(seeds.values()))["reward"][kind], key=float)
                y = np.array([[m["reward"][kind][lv] for lv in levels] for m in seeds.values()])
                x = [float(lv) for lv in levels]
                line, = ax.plot(x, y.mean(axis=0), marker="o", ms=3, label=config)
                ax.fill_between(x, y.min(axis=0), y.max(axis=0), color=line.get_color(), alpha=0.15)
            ax.set_title(f"{record['task']}, {kind}: trained {noise_label(noise)}"
                         + (f"\n({noise})" if noise else ""), fontsize=9)
            ax.set_xlabel("noise level")
            ax.grid(alpha=0.3)
        axes[0][0].set_ylabel(f"mean reward ({len(next(iter(g.values())))} seeds: mean, band min-max)")
        axes[0][-1].legend(fontsize=8)
        fig.text(0.01, 0.005, f"{record['provenance']['command'][0]}; .venv/bin/python "
                 f"benchmarks/robustness_trained.py{tried_option(record)}", fontsize=6, color="0.4")
        fig.tight_layout(rect=(0, 0.03, 1, 1))
        path = out_dir / f"{record['task']}-{kind}.png"
        fig.savefig(path, dpi=110, metadata={"Software": None})
        plt.close(fig)
        written.append(path)
    return written


def _cell(c: dict) -> str:
    return f"{c['mean']:+.1f} +- {c['half']:.1f} ({100 * c['relative']:+.1f}%) {c['verdict']}"


def tried_option(record: dict) -> str:
    """The script's option that made a tried variant's record (none for a task's grid)."""
    grid = Path(record["grid"])
    return f" --tried {grid.parent}" if grid.name == TRIED_GRID else ""


def task_lines(record: dict, images: str = "robustness/trained") -> list[str]:
    """The tables of one record (Markdown lines), its plots linked from `images`."""
    from robustness_report import PAPER_CLAIM, PAPER_CLAIM_MODELS

    task, g = record["task"], groups(record)
    noises = sorted({n for _, n in g})
    kinds = [k for k in KINDS if k in record["models"][0]["reward"]]
    n_seeds = len(next(iter(g.values())))
    out = [f"### {task}", "", "```", record["provenance"]["command"][0], "```", "",
           f"{len(record['models'])} models ({n_seeds} seeds each), {record['models'][0]['episodes']} episodes per "
           f"cell; noise-aware training: `{[n for n in noises if n][0] if any(noises) else '-'}`.", "",
           "Mean reward over each kind's levels (mean over seeds +- 95% interval):", "",
           "| configuration | training | " + " | ".join(kinds) + " | all kinds |",
           "|---|---|" + "---|" * len(kinds) + "---|"]
    for config in CONFIGS:
        for noise in noises:
            if (config, noise) not in g:
                continue
            ms = list(g[(config, noise)].values())
            cells = [interval([score(m, k) for m in ms]) for k in [*kinds, None]]
            out.append(f"| {config} | {noise_label(noise)} | " + " | ".join(f"{m:.1f} +- {h:.1f}" for m, h in cells)
                       + " |")
    out += ["", "Against the mlp-fp32 trained the same way: the mean per-seed difference +- its 95% interval "
            "(relative to the MLP's score), and the verdict:", "",
            "| configuration | training | " + " | ".join(kinds) + " | all kinds |",
            "|---|---|" + "---|" * len(kinds) + "---|"]
    for config in CONFIGS:
        if config == BASELINE:
            continue
        for noise in noises:
            if (config, noise) in g:
                out.append(f"| {config} | {noise_label(noise)} | "
                           + " | ".join(_cell(compare(record, config, noise, k)) for k in [*kinds, None]) + " |")
    trained_both = [c for c in CONFIGS if (c, "") in g and noise_aware(g, c)]
    if trained_both:
        out += ["", "Noise-aware training against clean training of the same configuration: the mean per-seed "
                "difference +- its 95% interval (relative to the clean-trained score; seed s of both shares its "
                "teacher), and the verdict:", "",
                "| configuration | " + " | ".join(kinds) + " | all kinds |", "|---|" + "---|" * len(kinds) + "---|"]
        out += [f"| {c} | " + " | ".join(_cell(training_effect(record, c, k)) for k in [*kinds, None]) + " |"
                for c in trained_both]
    out += ["", f"The paper: {PAPER_CLAIM[task]}."]
    claimed = []
    for config in PAPER_CLAIM_MODELS[task]:
        base = config.partition("-T")[0]
        for noise in noises:
            if (base, noise) not in g:
                continue
            per = {k: compare(record, base, noise, k)["verdict"] for k in kinds}
            held = [k for k, v in per.items() if v != "worse"]
            claimed.append(f"- {base} ({config} in the paper), trained {noise_label(noise)}: "
                           + ", ".join(f"{k} {v}" for k, v in per.items())
                           + f"; at least as robust as the MLP under {len(held)} of {len(kinds)} kinds.")
    out += [""] + claimed if claimed else []
    at = Counter(m["commit"] for m in record["models"])
    if len(at) > 1:  # a sweep resumed at a later commit kept the cells it had
        out += ["", "The models' cells ran at " + ", ".join(f"{c[:7]} ({n} models)" for c, n in sorted(at.items()))
                + " (a resumed sweep keeps its finished cells)."]
    mism = [m["verify_mismatches"] for m in record["models"] if m["verify_mismatches"] is not None]
    if mism:
        out += ["", f"`verify` of every model (C against the reference): {sum(mism)} mismatches "
                f"in {sum(m['verify_comparisons'] or 0 for m in record['models']):,} comparisons."]
    out += [""] + [f"![{task} {k}]({images}/{task}-{k}.png)" for k in kinds] + [""]
    return out


def section() -> str:
    """The part of docs/robustness.md on noise-aware training, from the stored records."""
    records = [json.loads(p.read_text()) for p in sorted(RECORDS.glob("*.json"))]
    if not records:
        return "No trained grid has been collected yet (benchmarks/robustness_trained.py)."
    order = {t: i for i, t in enumerate(TASK_DIRS)}
    records.sort(key=lambda r: order.get(r["task"], 99))
    head = ["snn8-hdc against the equally trained mlp-fp32, per noise kind (better / tie / worse: the 95% "
            "interval of the per-seed difference above 0 / across 0 / below 0):", "",
            "| task | training | " + " | ".join(KINDS) + " | at least as robust under every kind |",
            "|---|---|" + "---|" * len(KINDS) + "---|"]
    lines = []
    for r in records:
        g = groups(r)
        for noise in sorted({n for _, n in g}):
            if ("snn8-hdc", noise) not in g:
                continue
            per = [compare(r, "snn8-hdc", noise, k)["verdict"] for k in KINDS]
            head.append(f"| {r['task']} | {noise_label(noise)} | " + " | ".join(per)
                        + f" | {'yes' if 'worse' not in per else 'no'} |")
        lines += task_lines(r)
    return "\n".join(head + [""] + lines).rstrip()


def tried_tables(path: Path) -> str:
    """tables.md of a tried variant (`--tried`), from its stored record."""
    record = json.loads((path / "record.json").read_text())
    return "\n".join(task_lines(record, images=".")).rstrip() + "\n"


def tried(path: Path, docs_only: bool) -> None:
    """A variant tried beside a task's grid (benchmarks/sweeps/tried/NAME/: its grid.toml and
    the sweep of it in NAME/<task dir>/, e.g. another training noise): its record.json, plots
    and tables.md written in NAME/, with the same statistics as a grid's section."""
    import tomllib

    path = path.resolve()
    rel = path.relative_to(ROOT)
    if not docs_only:
        (task,) = tomllib.loads((path / TRIED_GRID).read_text())["grid"]["tasks"]
        out = f"{rel}/{TASK_DIRS[task]}"
        record = collect(task, ROOT / out, f"{rel}/{TRIED_GRID}",
                         f"hypersnn-codegen sweep {rel}/{TRIED_GRID} --out {out}")
        (path / "record.json").write_text(json.dumps(record, indent=1) + "\n")
        print("wrote", rel / "record.json")
    for p in plot(json.loads((path / "record.json").read_text()), path):
        print("wrote", p.relative_to(ROOT))
    (path / "tables.md").write_text(tried_tables(path))
    print("wrote", rel / "tables.md")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tasks", default=",".join(TASK_DIRS))
    ap.add_argument("--tried", metavar="DIR", help="a variant tried beside a grid (benchmarks/sweeps/tried/NAME: "
                    "its grid.toml and sweep): its record, plots and tables.md, in DIR")
    ap.add_argument("--docs-only", action="store_true", help="only redraw the plots from the stored records")
    a = ap.parse_args()
    if a.tried:
        tried(Path(a.tried), a.docs_only)
        return
    RECORDS.mkdir(parents=True, exist_ok=True)
    for task in a.tasks.split(","):
        path = RECORDS / f"{TASK_DIRS[task]}.json"
        if not a.docs_only:
            if not (sweep_dir(task) / "summary.json").exists():
                print(f"{task}: no finished sweep in {sweep_dir(task).relative_to(ROOT)}; skipped")
                continue
            path.write_text(json.dumps(collect(task), indent=1) + "\n")
            print("wrote", path.relative_to(ROOT))
        if path.exists():
            for p in plot(json.loads(path.read_text()), PLOTS):
                print("wrote", p.relative_to(ROOT))
    import robustness_report

    robustness_report.write_docs()


if __name__ == "__main__":
    main()
