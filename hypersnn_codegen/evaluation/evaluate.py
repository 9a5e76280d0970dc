"""`evaluate`: mean +- std reward of one or more models over seeded episodes, or a
classifier's accuracy and confusion matrix on its test set.

The episodes are fixed by (task, seed, episodes, step cap): episode k starts from
`reset(seed=seed + k)`, so every model and both backends see the same initial states.
The default cap is the paper's for the task (tasks.py), not Gymnasium's. A classifier
(task "classify:NAME") is scored on every sample of its data source's test set, which
training never saw (the source is in the checkpoint's metadata, or given with --data).
Every result says what the model was trained on: `train_noise`, the checkpoint's record of
the sensor noise of `train --train-noise` (None: clean), and the table's "trained with"
column ("clean" or the spec).
"""

from __future__ import annotations

import textwrap
import time
from pathlib import Path

import numpy as np

from hypersnn_codegen.backends.choose import batch_policy, check_backend
from hypersnn_codegen.codegen.render import default_name
from hypersnn_codegen.envs.problem import (classifier_data, confusion_matrix, default_max_steps, is_classifier,
                                           percent_correct)
from hypersnn_codegen.envs.rollout import run_episodes
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.fileio import write_file
from hypersnn_codegen.model.checkpoint import build_model, read
from hypersnn_codegen.training.noise import recorded, trained_with


def evaluate_classifier(path: str, ck: dict, policy, backend: str, data: str | None = None) -> dict:
    ds = classifier_data(ck, data, str(path))
    t0 = time.perf_counter()
    predicted = np.asarray(policy(ds.x_test))
    wall = time.perf_counter() - t0
    confusion = confusion_matrix(ds.y_test, predicted, ds.n_classes)
    acc = percent_correct(ds.y_test, predicted)
    return {"model": str(path), "task": ck["task"], "config": ck["config"], "T": ck["T"],
            "backend": backend, "data": ds.source, "dataset": ds.description, "samples": int(len(ds.y_test)),
            "accuracy": acc, "class_names": list(ds.class_names), "confusion": confusion.tolist(),
            "wall_time_s": round(wall, 2), "train_noise": _train_noise(ck)}


def _train_noise(ck: dict) -> list[dict] | None:
    """metadata.train_noise in its canonical order (None: trained clean)."""
    noise = recorded(ck["metadata"])
    return None if noise is None else noise.metadata()


def confusion_text(result: dict) -> str:
    """The confusion matrix as a markdown table (rows: true class, columns: predicted)."""
    names = result["class_names"]
    rows = ["| true \\ predicted | " + " | ".join(names) + " | recall |",
            "|---|" + "---|" * (len(names) + 1)]
    for name, counts in zip(names, result["confusion"]):
        total = sum(counts)
        recall = f"{100 * counts[names.index(name)] / total:.1f}%" if total else "-"
        rows.append(f"| {name} | " + " | ".join(str(c) for c in counts) + f" | {recall} |")
    return "\n".join(rows)


def plot_confusion(result: dict, path: str | Path, command: str = "") -> None:
    """PNG of the confusion matrix, counts in the cells, the command that made it at the
    foot; written atomically."""
    import matplotlib  # late: matplotlib takes a second to import, and only --plots needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = np.asarray(result["confusion"])
    names = result["class_names"]
    n = len(names)
    size = max(4.0, 0.45 * n + 2.5)
    fig, ax = plt.subplots(figsize=(size, size * 0.9))
    ax.imshow(m, cmap="Blues")
    ax.set_xticks(range(n), names, rotation=90 if max(map(len, names)) > 2 else 0)
    ax.set_yticks(range(n), names)
    ax.set_xlabel("predicted class")
    ax.set_ylabel("true class")
    top = m.max() if m.size else 0
    if n <= 30:
        for i in range(n):
            for j in range(n):
                if m[i, j]:
                    ax.text(j, i, str(m[i, j]), ha="center", va="center", fontsize=7,
                            color="white" if m[i, j] > top / 2 else "black")
    ax.set_title(f"{Path(result['model']).name} ({result['config']}, T={result['T']}, {result['backend']}): "
                 f"{result['accuracy']:.2f}% of {result['samples']}", fontsize=9)
    lines = textwrap.wrap(command, 90) if command else []
    fig.tight_layout(rect=(0, 0.03 * len(lines), 1, 1))
    if lines:
        fig.text(0.01, 0.005, "\n".join(lines), fontsize=6, family="monospace", va="bottom")
    try:
        write_file(path, lambda fh: fig.savefig(fh, format="png", dpi=120), what="--plots")
    finally:
        plt.close(fig)


def evaluate_model(path: str, episodes: int = 100, seed: int = 0, max_steps: int | None = None,
                   backend: str = "reference", data: str | None = None) -> dict:
    check_backend(backend)
    if episodes < 1:
        raise HypersnnError(f"--episodes {episodes}: expected >= 1")
    ck = read(path)
    model = build_model(ck)
    classifier = is_classifier(ck["task"])
    if data is not None and not classifier:
        raise HypersnnError(f"--data {data}: {path} is a control policy ({ck['task']}), not a classifier; "
                            "--data names a classifier's test set")
    if not classifier:
        cap = default_max_steps(ck["task"], ck["metadata"]) if max_steps is None else max_steps
        if cap < 1:
            raise HypersnnError(f"--max-steps {cap}: expected >= 1")
    policy = batch_policy(model, backend, default_name(path))
    if classifier:
        return evaluate_classifier(path, ck, policy, backend, data)
    t0 = time.perf_counter()
    rewards, steps = run_episodes(policy, ck["task"], episodes, seed, cap)
    wall = time.perf_counter() - t0
    return {"model": str(path), "task": ck["task"], "config": ck["config"], "T": ck["T"],
            "backend": backend, "episodes": episodes, "seed": seed, "max_steps": cap,
            "reward_mean": float(rewards.mean()), "reward_std": float(rewards.std()),
            "reward_min": float(rewards.min()), "reward_max": float(rewards.max()),
            "steps": int(steps), "wall_time_s": round(wall, 2), "train_noise": _train_noise(ck),
            "rewards": [float(r) for r in rewards]}


def table(results: list[dict]) -> str:
    """One row per model; a classifier's row gives its test samples and accuracy in the
    episodes and reward columns. "trained with": "clean", or the sensor noise of train
    --train-noise."""
    head = ["model", "task", "config", "T", "trained with", "backend", "episodes", "cap", "reward (mean +- std)"]
    if any("accuracy" in r for r in results):
        head[6:] = ["episodes / samples", "cap", "reward (mean +- std) / accuracy"]
    rows = [[r["model"], r["task"], r["config"], str(r["T"]), trained_with(r), r["backend"], str(r["samples"]), "-",
             f"{r['accuracy']:.2f}%"] if "accuracy" in r else
            [r["model"], r["task"], r["config"], str(r["T"]), trained_with(r), r["backend"], str(r["episodes"]),
             str(r["max_steps"]), f"{r['reward_mean']:.2f} +- {r['reward_std']:.2f}"] for r in results]
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(head)]
    line = lambda cells: "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths)) + " |"  # noqa: E731
    return "\n".join([line(head), "|" + "|".join("-" * (w + 2) for w in widths) + "|", *map(line, rows)])

