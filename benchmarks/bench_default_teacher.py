"""The DQN teacher alone, trained with a candidate default recipe on small classic-control
tasks as an environment that is not a preset gets them (tasks.task_for), one run at a time.
Each run is printed as a line and added to benchmarks/results/default_teacher.md (a table,
and every run's record with its provenance in a JSON block at its end, which the next run
reads back; one record per task, recipe, seed and budget, replaced when run again). A
Markdown record, not a JSON one: tests/test_docs.py holds every JSON record under
benchmarks/results/ to a `hypersnn-codegen` command, and these runs call train_teacher
directly.

    .venv/bin/python benchmarks/bench_default_teacher.py --tasks CartPole-v0,AcrobotNoPreset-v1 \
        --recipes zoo-cartpole [--seed 0]

Why the teacher alone: it is the expensive stage and the one that decides (a student
distilled from a teacher that does not solve the task does not solve it either).

Tasks: CartPole-v0 (Gymnasium's: cap 200, reward_threshold 195), and copies of Acrobot-v1
and MountainCar-v0 registered here under other ids (the same dynamics, caps and
reward_threshold as Gymnasium registers them), so that they get the non-preset defaults
(no reward shaping, the default recipe) rather than the presets'; ByoCart-v0 is the tests'
environment (tests/byo_envs.py: no reward_threshold, so every run takes the whole budget).
The teacher stops once its validation reward reaches the task's solved reward (the
environment's reward_threshold) and keeps its best validated snapshot (training/teacher.py).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import gymnasium as gym

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT / "benchmarks"), str(ROOT / "tests")]  # provenance.py; byo_envs.py (ByoCart-v0)

from provenance import provenance  # noqa: E402
from hypersnn_codegen.envs.tasks import task_for  # noqa: E402
from hypersnn_codegen.training.budget import FULL  # noqa: E402
from hypersnn_codegen.training.teacher import train_teacher  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "default_teacher.md"
RECORDS_HEADING = "## Records"

# The candidates (Stable-Baselines3 DQN settings; the timesteps budget and validation
# interval are the non-preset Task's unless a recipe gives its own).
RECIPES = {
    # rl-baselines3-zoo's DQN for Acrobot-v1 and LunarLander: the non-preset default before
    "zoo-acrobot": dict(net_arch=[256, 256], n_envs=1, learning_rate=6.3e-4, batch_size=128,
                        buffer_size=50_000, learning_starts=0, gamma=0.99, target_update_interval=250,
                        train_freq=4, gradient_steps=-1, exploration_fraction=0.12,
                        exploration_final_eps=0.1),
    # rl-baselines3-zoo's DQN for CartPole-v1
    "zoo-cartpole": dict(net_arch=[256, 256], n_envs=1, learning_rate=2.3e-3, batch_size=64,
                         buffer_size=100_000, learning_starts=1000, gamma=0.99, target_update_interval=10,
                         train_freq=256, gradient_steps=128, exploration_fraction=0.16,
                         exploration_final_eps=0.04),
    # the CartPole-v1 preset's variant of it: 4 environments, 64 steps each between updates
    "preset-cartpole": dict(net_arch=[256, 256], n_envs=4, learning_rate=2.3e-3, batch_size=64,
                            buffer_size=100_000, learning_starts=1000, gamma=0.99, target_update_interval=10,
                            train_freq=64, gradient_steps=64, exploration_fraction=0.16,
                            exploration_final_eps=0.04),
}


def register_copies() -> None:
    """Acrobot-v1 and MountainCar-v0 under ids that are not presets; ByoCart-v0 (tests/)."""
    import byo_envs  # noqa: F401 - registers ByoCart-v0

    for copy_id, original in (("AcrobotNoPreset-v1", "Acrobot-v1"), ("MountainCarNoPreset-v0", "MountainCar-v0")):
        spec = gym.spec(original)
        gym.register(copy_id, entry_point=spec.entry_point, max_episode_steps=spec.max_episode_steps,
                     reward_threshold=spec.reward_threshold)


TASKS = ("CartPole-v0", "AcrobotNoPreset-v1", "MountainCarNoPreset-v0", "ByoCart-v0")


def run(env_id: str, recipe: str, seed: int, timesteps: int | None) -> dict:
    task = task_for(env_id)
    task = dataclasses.replace(task, teacher=dict(RECIPES[recipe]))
    steps = timesteps or task.timesteps
    t0 = time.time()
    _, stage = train_teacher(task, seed, steps, progress=False, log=lambda s: print(f"  {s}", flush=True),
                             budget=FULL)
    return {"task": env_id, "recipe": recipe, "seed": seed, "settings": RECIPES[recipe], "timesteps": steps,
            "check_every": task.check_every, "solved_reward": task.solved_reward,
            "eval_max_steps": task.eval_max_steps, "env_steps": stage["env_steps"],
            "best_step": stage["best_step"], "reward_mean": stage["reward_mean"], "reward_std": stage["reward_std"],
            "validation_episodes": 2 * FULL.teacher_validation,
            "solved": bool(stage["reward_mean"] >= task.solved_reward),
            "wall_time_s": round(time.time() - t0, 1)}


def read_records() -> list[dict]:
    if not RESULTS.exists():
        return []
    block = RESULTS.read_text().split(RECORDS_HEADING, 1)[1]
    return json.loads(block.split("```json", 1)[1].split("```", 1)[0])


def write_records(records: list[dict]) -> None:
    rows = ["| task | recipe | seed | validation reward (32 episodes) | solved at | solved | env steps "
            "(best at) | wall (s) |", "|---|---|---|---|---|---|---|---|"]
    for r in sorted(records, key=lambda r: (r["task"], r["recipe"], r["seed"], r["timesteps"])):
        rows.append(f"| {r['task']} | {r['recipe']} | {r['seed']} | {r['reward_mean']:.1f} +- {r['reward_std']:.1f} "
                    f"| {r['solved_reward']:g} | {'yes' if r['solved'] else 'no'} | {r['env_steps']:,} of "
                    f"{r['timesteps']:,} ({r['best_step']:,}) | {r['wall_time_s']} |")
    RESULTS.write_text(
        "# The default DQN teacher on tasks that are not presets\n\n"
        "Generated by `.venv/bin/python benchmarks/bench_default_teacher.py` (the command of each run is in\n"
        "its record below), run with `nice -n 5`, one run at a time, on the shared 2-core machine (wall\n"
        "times vary with the load). The teacher alone (training/teacher.py `train_teacher`, the full\n"
        "budget's validation), on the Task `tasks.task_for` gives the environment, with the recipe's DQN\n"
        "settings; it stops once the validation reward (16 episodes) reaches the solved reward and keeps\n"
        "its best validated snapshot, whose reward on 32 validation episodes is below.\n\n"
        + "\n".join(rows) + f"\n\n{RECORDS_HEADING}\n\n```json\n{json.dumps(records, indent=2)}\n```\n")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tasks", default=",".join(TASKS), help=f"comma-separated, of {', '.join(TASKS)}")
    ap.add_argument("--recipes", default="zoo-cartpole", help=f"comma-separated, of {', '.join(RECIPES)}")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timesteps", type=int, default=None, help="teacher budget (default: the task's)")
    a = ap.parse_args()
    register_copies()
    command = " ".join(["benchmarks/bench_default_teacher.py", *sys.argv[1:]])
    records = read_records()
    for env_id in a.tasks.split(","):
        for recipe in a.recipes.split(","):
            print(f"{env_id} {recipe} seed {a.seed}: training the teacher", flush=True)
            r = run(env_id, recipe, a.seed, a.timesteps)
            r["provenance"] = provenance(command, "benchmarks/bench_default_teacher.py")
            print(f"{env_id} {recipe} seed {a.seed}: validation {r['reward_mean']:.1f} +- {r['reward_std']:.1f} "
                  f"(solved {r['solved_reward']:g}: {'yes' if r['solved'] else 'NO'}) after {r['env_steps']} "
                  f"steps (best at {r['best_step']}), {r['wall_time_s']} s", flush=True)
            key = (env_id, recipe, a.seed, r["timesteps"])
            records = [x for x in records if (x["task"], x["recipe"], x["seed"], x["timesteps"]) != key] + [r]
            write_records(records)  # after every run: nothing measured is lost
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
