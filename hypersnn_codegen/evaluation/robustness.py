"""`robustness`: reward against sensor-noise level, for every model, noise kind and level.

All (noise kind, level) cells of one model run side by side: one vector environment per
cell and chunk, stepped in lockstep, with one batched policy call per step over every
live episode (rollout.run_groups). Episode k of every cell starts from reset(seed=S+k),
the initial states `evaluate` uses, so the level-0 cells reproduce `evaluate`'s reward;
the noise of a cell depends only on (S, kind, level), so every model and both backends
see the same noise, and the reference and the C (bit-exact) give identical rewards.

A model trained under sensor noise (`train --train-noise`, its metadata.train_noise) is
labelled so in the tables and plot legends (" [noise-trained gaussian:0.05]") and its cells
and summary row record `train_noise`; a model trained clean gets neither, so its outputs
are what they were before noise-aware training existed (and older results files, which have
no such field, read as clean).
"""

from __future__ import annotations

import csv
import io
import json
import math
import multiprocessing
import os
import queue
import signal
import textwrap
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from hypersnn_codegen.backends.choose import batch_policy, check_backend
from hypersnn_codegen.codegen.render import default_name
from hypersnn_codegen.configs import CONFIGS
from hypersnn_codegen.envs.noise import KINDS, LABELS, add_noise, check_kind, noise_rng, sample
from hypersnn_codegen.envs.problem import default_max_steps, is_classifier
from hypersnn_codegen.envs.rollout import EpisodeGroup, run_groups
from hypersnn_codegen.envs.gym_env import resolve_env
from hypersnn_codegen.envs.tasks import checkpoint_task
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.fileio import write_file, write_set
from hypersnn_codegen.limits import MAX_LEVELS, MAX_RESULTS_BYTES
from hypersnn_codegen.model.checkpoint import build_model, read
from hypersnn_codegen.training.noise import recorded, trained_with

SCHEMA = "hypersnn-codegen/robustness/1"


def parse_levels(spec: str) -> list[float]:
    """'0,0.04,0.08' or 'start:stop:step' (stop included); at most MAX_LEVELS levels,
    counted before any list is made."""
    text = spec.strip()
    try:
        if ":" in text:
            parts = [float(p) for p in text.split(":")]
            if len(parts) != 3:
                raise ValueError
            start, stop, step = parts
            if not all(math.isfinite(v) for v in parts):
                raise HypersnnError(f"--levels {spec!r}: expected finite levels >= 0")
            if step <= 0 or stop < start:
                raise HypersnnError(f"--levels {spec!r}: start:stop:step needs step > 0 and stop >= start")
            n = (stop - start) / step + 1e-9  # finite or inf (a huge span over a tiny step)
            if not n < MAX_LEVELS:
                raise HypersnnError(f"--levels {spec!r}: more than {MAX_LEVELS} levels; at most "
                                    f"{MAX_LEVELS} are supported")
            levels = [round(start + i * step, 10) for i in range(int(math.floor(n)) + 1)]
        else:
            levels = [float(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise HypersnnError(f"--levels {spec!r}: expected numbers like 0,0.04,0.08 or 0:0.09:0.01") from None
    if not levels or any(not math.isfinite(v) or v < 0 for v in levels):
        raise HypersnnError(f"--levels {spec!r}: expected finite levels >= 0")
    if len(levels) > MAX_LEVELS:
        raise HypersnnError(f"--levels: {len(levels)} levels; at most {MAX_LEVELS} are supported")
    return levels


def parse_kinds(spec: str) -> list[str]:
    kinds = [k.strip() for k in spec.split(",") if k.strip()]
    if not kinds:
        raise HypersnnError("--noise: give at least one of " + ", ".join(KINDS))
    return [check_kind(k) for k in kinds]


def _spiking(config: str) -> bool:
    """Whether a configuration has time steps (a name we do not know, from an older results
    file: shown with its T, as the spiking ones are)."""
    return config not in CONFIGS or CONFIGS[config].spiking


def _is_baseline(config: str) -> bool:
    return config in CONFIGS and CONFIGS[config].baseline


def _label(config: str) -> str:
    return CONFIGS[config].label if config in CONFIGS else config


def noise_suffix(record: dict) -> str:
    """" [noise-trained gaussian:0.05]" for a checkpoint's metadata or a result that records
    train_noise; "" for a model trained clean."""
    noise = recorded(record)
    return "" if noise is None else f" [noise-trained {noise.text}]"


def model_label(ck: dict) -> str:
    name = _label(ck["config"])
    label = f"{name} (T = {ck['T']})" if _spiking(ck["config"]) else name
    return label + noise_suffix(ck.get("metadata", {}))


def line_label(cell: dict) -> str:
    """A plot line's legend: the model's file name, then its configuration and T, so two
    models of one configuration are told apart; the noise it was trained under, if any."""
    t = f", T = {cell['T']}" if _spiking(cell["config"]) else ""
    return f"{Path(cell['model']).name} ({_label(cell['config'])}{t})" + noise_suffix(cell)


def _run_job(job: dict, progress_queue=None) -> list[dict]:
    """One model under some (noise, level) cells: every cell's episodes side by side."""
    path, seed, episodes, cap = job["path"], job["seed"], job["episodes"], job["max_steps"]
    for text in job["envs"]:  # a spawned worker imports the --env modules the user typed again
        resolve_env(text)
    ck = read(path)
    model = build_model(ck)
    policy = batch_policy(model, job["backend"], default_name(path))
    scale = np.asarray(job["scale"], dtype=np.float64)
    noise = recorded(ck["metadata"])
    trained = {} if noise is None else {"train_noise": noise.metadata()}  # absent for clean training

    def perturb_for(kind, level):
        def at_chunk(start):
            rng = noise_rng(seed, kind, level, start)
            return lambda obs: add_noise(obs, sample(kind, rng, obs.shape[0], level, scale))
        return at_chunk

    groups = [EpisodeGroup(episodes, seed, perturb_for(kind, level)) for kind, level in job["cells"]]
    report = (lambda n: progress_queue.put(n)) if progress_queue is not None else None
    t0 = time.perf_counter()
    rewards, steps = run_groups(policy, ck["task"], groups, cap, on_finished=report)
    wall = time.perf_counter() - t0
    out = []
    for (kind, level), r in zip(job["cells"], rewards):
        out.append({"model": str(path), "task": ck["task"], "config": ck["config"], "T": ck["T"],
                    "label": model_label(ck), "noise": kind, "level": level,
                    "reward_mean": float(r.mean()), "reward_std": float(r.std()),
                    "reward_min": float(r.min()), "reward_max": float(r.max()),
                    "rewards": [float(x) for x in r], **trained})
    return {"cells": out, "run_time_s": wall, "steps": steps, "model": str(path)}


_worker_progress = None  # in a worker process: the queue its finished episodes are counted on


def _init_worker(progress_queue) -> None:
    """Pool initializer: Ctrl-C is the parent's to handle (it terminates the pool), so a
    worker prints no traceback of its own."""
    global _worker_progress
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _worker_progress = progress_queue


def _job_worker(job):
    return _run_job(job, _worker_progress)


def _run_pool(work: list[dict], jobs: int, bar) -> list[dict]:
    """The jobs on a spawn Pool. Ctrl-C (SIGINT to the whole process group) reaches only
    the parent: the workers are started while the parent ignores SIGINT, so they are born
    ignoring it (an ignored signal stays ignored across exec, and Python then installs no
    KeyboardInterrupt handler; the initializer says it again), and the parent terminates
    them on any exception, KeyboardInterrupt included."""
    ctx = multiprocessing.get_context("spawn")  # no fork of a process that may hold threads
    progress_queue = ctx.Queue()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        pool = ctx.Pool(jobs, initializer=_init_worker, initargs=(progress_queue,))
    finally:
        signal.signal(signal.SIGINT, previous)
    try:
        pending = pool.map_async(_job_worker, work, chunksize=1)
        while not pending.ready():
            try:
                bar.update(progress_queue.get(timeout=0.2))
            except queue.Empty:
                pass
        parts = pending.get()
        while True:
            try:
                bar.update(progress_queue.get_nowait())
            except queue.Empty:
                break
        pool.close()
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()
    return parts


def sweep(paths: list[str], kinds: list[str], levels: list[float] | None = None, episodes: int = 100,
          seed: int = 0, backend: str = "reference", max_steps: int | None = None,
          progress: bool = True, jobs: int | None = None, envs: list[str] = ()) -> dict:
    """jobs: worker processes (default: the CPUs this process may use). The work is split
    by model and noise kind; a cell's result does not depend on the split. envs: the
    --env texts the user typed ("module:EnvId"), imported again by each worker process.
    The noise scale and default levels are the checkpoint's task settings (the preset's, or
    those its metadata records: tasks.checkpoint_task)."""
    if episodes < 1:
        raise HypersnnError(f"--episodes {episodes}: expected >= 1")
    check_backend(backend)
    work = []
    for path in paths:
        ck = read(path)
        if is_classifier(ck["task"]):
            raise HypersnnError(f"{path}: task {ck['task']!r} is a classifier; robustness runs control episodes")
        task = checkpoint_task(ck)
        n_in = int(ck["architecture"]["n_inputs"])
        scale = list(task.noise_scale) if task.noise_scale is not None else [1.0] * n_in
        cap = default_max_steps(ck["task"], ck["metadata"]) if max_steps is None else max_steps
        for kind in kinds:
            cells = [(kind, float(level)) for level in (levels if levels is not None else task.noise_levels[kind])]
            work.append({"path": str(path), "seed": seed, "episodes": episodes, "max_steps": cap,
                         "backend": backend, "scale": scale, "cells": cells, "envs": list(envs)})
    total = sum(len(j["cells"]) for j in work) * episodes
    jobs = max(1, min(jobs or len(os.sched_getaffinity(0)), len(work)))
    bar = tqdm(total=total, desc="robustness", unit="ep", disable=not progress, dynamic_ncols=True)
    t0 = time.perf_counter()
    try:
        if jobs == 1:
            parts = [_run_job(j) for j in work]
            for p in parts:
                bar.update(sum(len(c["rewards"]) for c in p["cells"]))
        else:
            parts = _run_pool(work, jobs, bar)
    finally:
        bar.close()
    results, timing = [], {}
    for p in parts:  # per model: its jobs' run time (summed over workers) and env steps
        results += p["cells"]
        t = timing.setdefault(p["model"], {"model": p["model"], "run_time_s": 0.0, "steps": 0})
        t["run_time_s"] = round(t["run_time_s"] + p["run_time_s"], 2)
        t["steps"] += p["steps"]
    return {"schema": SCHEMA, "backend": backend, "episodes": episodes, "seed": seed,
            "noise": kinds, "levels": levels, "results": results, "timing": list(timing.values()),
            "jobs": jobs, "wall_time_s": round(time.perf_counter() - t0, 2)}


def summary(result: dict) -> list[dict]:
    """Per model: mean reward over every (noise, level) cell, and relative to the task's
    mlp-fp32 model in the same sweep ((ours - mlp) / |mlp|), overall and per noise kind (a
    clean-trained mlp-fp32 model where the sweep has one and a noise-trained one)."""
    by_model: dict[str, list[dict]] = {}
    for r in result["results"]:
        by_model.setdefault(r["model"], []).append(r)
    rows = []
    for path, rs in by_model.items():
        task, config = rs[0]["task"], rs[0]["config"]
        # the task's baseline: a clean-trained one if the sweep has one (the paper's), else any
        bases = [p for p, b in by_model.items() if b[0]["task"] == task and _is_baseline(b[0]["config"])]
        base = next((p for p in bases if "train_noise" not in by_model[p][0]), bases[0] if bases else None)
        row = {"model": path, "task": task, "config": config, "label": rs[0]["label"],
               "mean_reward": float(np.mean([r["reward_mean"] for r in rs])), "by_noise": {}}
        if "train_noise" in rs[0]:
            row["train_noise"] = rs[0]["train_noise"]
        for kind in dict.fromkeys(r["noise"] for r in rs):
            mine = [r["reward_mean"] for r in rs if r["noise"] == kind]
            entry = {"mean_reward": float(np.mean(mine))}
            if base is not None:
                theirs = [r["reward_mean"] for r in by_model[base] if r["noise"] == kind]
                entry["vs_baseline"] = _relative(float(np.mean(mine)), float(np.mean(theirs)))
            row["by_noise"][kind] = entry
        if base is not None:
            b = float(np.mean([r["reward_mean"] for r in by_model[base]]))
            row["baseline"] = base
            row["vs_baseline"] = _relative(row["mean_reward"], b)
            # the paper's "average enhancement across noise types": the mean of the per-kind gains
            row["vs_baseline_mean_over_noise"] = float(np.mean([e["vs_baseline"] for e in row["by_noise"].values()]))
            # the paper's LunarLander figure ("surpasses the baseline by an average factor of
            # 1.824"): the ratio of the mean rewards, where the baseline's is positive
            row["ratio_to_baseline"] = row["mean_reward"] / b if b > 0 else None
        rows.append(row)
    return rows


def _relative(ours: float, base: float) -> float:
    return (ours - base) / abs(base) if base != 0 else 0.0


def csv_text(result: dict) -> str:
    """One row per cell; a sweep with a noise-trained model adds a last column train_noise
    ("clean" or the spec), a sweep of clean models has the columns it always had."""
    noisy = any("train_noise" in r for r in result["results"])
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["model", "task", "config", "T", "noise", "level", "episodes", "reward_mean", "reward_std",
                "reward_min", "reward_max", *(["train_noise"] if noisy else [])])
    for r in result["results"]:
        trained = [trained_with(r)] if noisy else []
        w.writerow([r["model"], r["task"], r["config"], r["T"], r["noise"], repr(r["level"]), len(r["rewards"]),
                    f"{r['reward_mean']:.6f}", f"{r['reward_std']:.6f}", f"{r['reward_min']:.6f}",
                    f"{r['reward_max']:.6f}", *trained])
    return buf.getvalue()


def plot(result: dict, out_dir: Path, command: str = "") -> list[Path]:
    """Write the figures of `figures` into out_dir, each atomically."""
    return [write_file(Path(out_dir) / name, png, what="--out") for name, png in figures(result, command).items()]


def figures(result: dict, command: str = "") -> dict[str, bytes]:
    """{TASK-KIND.png: PNG bytes}, one per task and noise kind: mean reward against level,
    a band of +- one standard deviation (clipped to the rewards seen), one line per model."""
    import matplotlib  # late: a second to import, and the sweep before it needs none of it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pngs = {}
    tasks = list(dict.fromkeys(r["task"] for r in result["results"]))
    for task in tasks:
        for kind in dict.fromkeys(r["noise"] for r in result["results"] if r["task"] == task):
            rs = [r for r in result["results"] if r["task"] == task and r["noise"] == kind]
            fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=110)
            for model in dict.fromkeys(r["model"] for r in rs):
                mr = sorted((r for r in rs if r["model"] == model), key=lambda r: r["level"])
                x = np.array([r["level"] for r in mr])
                y = np.array([r["reward_mean"] for r in mr])
                s = np.array([r["reward_std"] for r in mr])
                lo = np.maximum(y - s, [r["reward_min"] for r in mr])  # the band never leaves the
                hi = np.minimum(y + s, [r["reward_max"] for r in mr])  # rewards actually seen
                style = {}
                if _is_baseline(mr[0]["config"]):  # a noise-trained baseline keeps a colour of its own
                    style = dict(linestyle="--", **({} if "train_noise" in mr[0] else {"color": "black"}))
                (line,) = ax.plot(x, y, marker="o", markersize=3, label=line_label(mr[0]), **style)
                ax.fill_between(x, lo, hi, alpha=0.12, color=line.get_color())
            ax.set_xlabel(f"noise level k ({kind})")
            ax.set_ylabel(f"mean reward ({len(rs[0]['rewards'])} episodes)")
            ax.set_title(f"Performance under {LABELS[kind]} ({task})")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
            lines = textwrap.wrap(command, 150) if command else []
            if lines:  # the figure names the command that produced it
                fig.text(0.01, 0.005, "\n".join(lines), fontsize=5, color="gray", ha="left", va="bottom")
            fig.tight_layout(rect=(0, 0.012 + 0.018 * len(lines), 1, 1))
            png = io.BytesIO()
            fig.savefig(png, format="png")
            plt.close(fig)
            pngs[f"{task}-{kind}.png"] = png.getvalue()
    return pngs


def previous_plots(out_dir: Path) -> list[str]:
    """The PNG names the robustness run that wrote out_dir/results.json drew there: its
    "plots" list (older files: one TASK-KIND.png per task and noise of its results).
    Only bare *.png names; nothing when the file is not a robustness results.json we can
    read, so files we did not write are never named."""
    p = Path(out_dir) / "results.json"
    try:
        if p.is_symlink() or not p.is_file() or p.stat().st_size > MAX_RESULTS_BYTES:
            return []  # larger than any we write: no plot is removed
        data = json.loads(p.read_bytes())
    except (OSError, ValueError, RecursionError):
        return []
    if not isinstance(data, dict) or data.get("schema") != SCHEMA:
        return []
    names = data.get("plots")
    if names is None and isinstance(data.get("results"), list):
        names = [f"{r.get('task')}-{r.get('noise')}.png" for r in data["results"] if isinstance(r, dict)]
    if not isinstance(names, list):
        return []
    return [n for n in dict.fromkeys(names) if isinstance(n, str) and n.endswith(".png")
            and "/" not in n and "\0" not in n and not n.startswith(".")]


def write_outputs(result: dict, out_dir: str | os.PathLike, command: str = "") -> list[Path]:
    """results.json, results.csv and the plots as one set (fileio.write_set, results.json
    renamed last); then the plots a previous run in out_dir drew and this one did not are
    removed (previous_plots), so the directory shows this sweep alone."""
    out = Path(out_dir)
    stale = previous_plots(out) if os.path.isdir(out) else []
    pngs = figures(result, command)
    data = dict(result, summary=summary(result), command=command, plots=list(pngs))
    files = {"results.csv": csv_text(result), **pngs,
             "results.json": json.dumps(data, indent=2, sort_keys=True) + "\n"}
    write_set(files, out, commit="results.json")
    for name in stale:
        p = out / name
        if name not in files and os.path.isfile(p) and not os.path.islink(p):
            try:
                p.unlink()
            except OSError:  # the new results are in place; a stale plot that stays is no error
                pass
    return [out / "results.json", out / "results.csv", *(out / n for n in pngs)]


def summary_table(result: dict) -> str:
    rows = summary(result)
    kinds = list(dict.fromkeys(r["noise"] for r in result["results"]))
    head = ["task", "model", "mean reward", *[f"{k} vs mlp" for k in kinds], "vs mlp (all cells)",
            "vs mlp (mean over noise)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        per = [f"{100 * r['by_noise'][k]['vs_baseline']:+.1f}%" if "vs_baseline" in r["by_noise"].get(k, {})
               else "-" for k in kinds]
        lines.append(f"| {r['task']} | {r['model']}{noise_suffix(r)} | {r['mean_reward']:.2f} | "
                     + " | ".join(per) + " | "
                     + (f"{100 * r['vs_baseline']:+.1f}% | {100 * r['vs_baseline_mean_over_noise']:+.1f}%"
                        if "vs_baseline" in r else "- | -") + " |")
    return "\n".join(lines)


def replot(out_dir: str | os.PathLike) -> list[Path]:
    """Draw the plots of a finished sweep again from its results.json (same figures the
    sweep drew; for changes to the plotting alone)."""
    out = Path(out_dir)
    data = json.loads((out / "results.json").read_text())
    return plot(data, out, data.get("command", ""))

