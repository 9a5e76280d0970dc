"""`evaluate`: mean +- std reward of one or more models over seeded episodes.

The episodes are fixed by (task, seed, episodes, step cap): episode k starts from
`reset(seed=seed + k)`, so every model and both backends see the same initial states.
The default cap is the paper's for the task (tasks.py), not Gymnasium's.
"""

from __future__ import annotations

import time

from .errors import HypersnnError

BACKENDS = ("reference", "c")


def default_max_steps(env_id: str) -> int:
    import gymnasium as gym

    from .tasks import TASKS

    if env_id in TASKS:
        return TASKS[env_id].eval_max_steps
    try:
        spec = gym.spec(env_id)
    except gym.error.Error:
        raise HypersnnError(f"task {env_id!r} is not a Gymnasium environment here") from None
    return int(spec.max_episode_steps or 1000)


def evaluate_model(path: str, episodes: int = 100, seed: int = 0, max_steps: int | None = None,
                   backend: str = "reference") -> dict:
    from .checkpoint import build_model, read
    from .codegen import default_name
    from .rollout import run_episodes

    if backend not in BACKENDS:
        raise HypersnnError(f"--backend {backend!r}: expected one of {', '.join(BACKENDS)}")
    if episodes < 1:
        raise HypersnnError(f"--episodes {episodes}: expected >= 1")
    ck = read(path)
    model = build_model(ck)
    cap = default_max_steps(ck["task"]) if max_steps is None else max_steps
    if cap < 1:
        raise HypersnnError(f"--max-steps {cap}: expected >= 1")
    if backend == "c":
        from .verify import CompiledModel

        policy = CompiledModel(model, default_name(path)).act_batch
    else:
        policy = model.act_batch
    t0 = time.perf_counter()
    rewards, steps = run_episodes(policy, ck["task"], episodes, seed, cap)
    wall = time.perf_counter() - t0
    return {"model": str(path), "task": ck["task"], "config": ck["config"], "T": ck["T"],
            "backend": backend, "episodes": episodes, "seed": seed, "max_steps": cap,
            "reward_mean": float(rewards.mean()), "reward_std": float(rewards.std()),
            "reward_min": float(rewards.min()), "reward_max": float(rewards.max()),
            "steps": int(steps), "wall_time_s": round(wall, 2),
            "rewards": [float(r) for r in rewards]}


def table(results: list[dict]) -> str:
    head = ["model", "task", "config", "T", "backend", "episodes", "cap", "reward (mean +- std)"]
    rows = [[r["model"], r["task"], r["config"], str(r["T"]), r["backend"], str(r["episodes"]),
             str(r["max_steps"]), f"{r['reward_mean']:.2f} +- {r['reward_std']:.2f}"] for r in results]
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(head)]
    line = lambda cells: "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths)) + " |"  # noqa: E731
    return "\n".join([line(head), "|" + "|".join("-" * (w + 2) for w in widths) + "|", *map(line, rows)])

