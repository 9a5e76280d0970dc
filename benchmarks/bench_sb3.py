"""Convert Stable-Baselines3 CartPole policies (issue 19's acceptance): SB3 trains DQN and PPO
with rl-baselines3-zoo's CartPole-v1 hyperparameters, each must reach 500 (SB3's own
predict, 100 episodes from seed 0, cap 500), then each is converted, evaluated and
verified with the command line exactly as a user would:

    hypersnn-codegen train --env CartPole-v1 --teacher benchmarks/out/sb3/ALGO-CartPole-v1.zip \\
        --config snn8-hdc --out benchmarks/out/sb3/snn8-hdc-from-ALGO.pt --quiet
    hypersnn-codegen evaluate benchmarks/out/sb3/snn8-hdc-from-ALGO.pt --max-steps 500 --episodes 100 --json ...
    hypersnn-codegen verify benchmarks/out/sb3/snn8-hdc-from-ALGO.pt --json ...

    nice -n 10 .venv/bin/python benchmarks/bench_sb3.py [--algos dqn,ppo] [--seeds 0,1,2] [--docs-only]

Target: the snn8-hdc student >= 475 over the 100 unseen episodes (seeds 0..99, which
neither SB3's training nor ours used) at cap 500, 0 mismatches. A seed whose SB3 model does
not reach 500 is recorded and the next one of --seeds is tried. Writes
benchmarks/results/sb3.json (each record with its provenance: commit, versions, command)
and docs/sb3.md; the models and the zips stay in benchmarks/out/sb3/ (not committed).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "out" / "sb3"
RESULT = ROOT / "benchmarks" / "results" / "sb3.json"
DOC = ROOT / "docs" / "sb3.md"
SCRIPT = "benchmarks/bench_sb3.py"
sys.path.insert(0, str(ROOT / "benchmarks"))
from provenance import provenance, run_cli as run, show  # noqa: E402

ENV, EPISODES, CAP, TARGET = "CartPole-v1", 100, 500, 475

# rl-baselines3-zoo's hyperparams/{dqn,ppo}.yml, CartPole-v1 (lin_X: X times the remaining
# progress, the zoo's linear schedule)
ZOO = {
    "dqn": {"n_timesteps": 50_000, "n_envs": 1, "kwargs": dict(
        learning_rate=2.3e-3, batch_size=64, buffer_size=100_000, learning_starts=1000, gamma=0.99,
        target_update_interval=10, train_freq=256, gradient_steps=128, exploration_fraction=0.16,
        exploration_final_eps=0.04, policy_kwargs=dict(net_arch=[256, 256]))},
    "ppo": {"n_timesteps": 100_000, "n_envs": 8, "kwargs": dict(
        n_steps=32, batch_size=256, gae_lambda=0.8, gamma=0.98, n_epochs=20, ent_coef=0.0,
        learning_rate="lin_0.001", clip_range="lin_0.2")},
}


def rel(p: Path) -> str:
    return str(p.relative_to(ROOT))


def sb3_command(algo: str, seed: int) -> str:
    """The SB3 training as Python, for the record."""
    z = ZOO[algo]
    return (f"{algo.upper()}('MlpPolicy', make_vec_env('{ENV}', n_envs={z['n_envs']}, seed={seed}), seed={seed}, "
            f"device='cpu', **{z['kwargs']!r}).learn({z['n_timesteps']}); model.save(...)")


def linear(start: float):
    """The zoo's lin_X schedule: X at the start, 0 at the end (SB3 passes the remaining progress)."""
    return lambda progress: progress * start


def train_sb3(algo: str, seed: int, path: Path) -> dict:
    """Train with SB3 itself, save with its own `save`, and score it with its own predict."""
    import torch
    from stable_baselines3 import DQN, PPO
    from stable_baselines3.common.env_util import make_vec_env

    from hypersnn_codegen.envs.rollout import run_episodes

    z = ZOO[algo]
    kwargs = {k: linear(float(v[4:])) if isinstance(v, str) and v.startswith("lin_") else v
              for k, v in z["kwargs"].items()}
    torch.set_num_threads(1)  # small networks: one thread is faster on the shared 2 cores
    t0 = time.perf_counter()
    env = make_vec_env(ENV, n_envs=z["n_envs"], seed=seed)
    model = {"dqn": DQN, "ppo": PPO}[algo]("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **kwargs)
    model.learn(z["n_timesteps"])
    wall = time.perf_counter() - t0
    model.save(path)
    rewards, _ = run_episodes(lambda obs: model.predict(obs, deterministic=True)[0], ENV, EPISODES, 0, CAP)
    mean = float(rewards.mean())
    print(f"[{wall:6.1f} s] SB3 {algo.upper()} seed {seed}: {mean:.2f} +- {rewards.std():.2f} over {EPISODES} "
          f"episodes (seeds from 0, cap {CAP}) by SB3's predict; saved {rel(path)}", flush=True)
    return {"algorithm": algo.upper(), "seed": seed, "hyperparameters": z, "train_s": round(wall, 1),
            "reward_mean": mean, "reward_std": float(rewards.std()), "episodes": EPISODES, "eval_seed": 0,
            "max_steps": CAP, "zip": rel(path), "zip_bytes": path.stat().st_size,
            "provenance": provenance(sb3_command(algo, seed), SCRIPT)}


def convert(algo: str, zip_path: Path) -> dict:
    model = OUT / f"snn8-hdc-from-{algo}.pt"
    ev_json, ve_json = OUT / f"snn8-hdc-from-{algo}-evaluate.json", OUT / f"snn8-hdc-from-{algo}-verify.json"
    cmds = {"train": ["train", "--env", ENV, "--teacher", rel(zip_path), "--config", "snn8-hdc", "--out", rel(model),
                      "--quiet"],
            "evaluate": ["evaluate", rel(model), "--max-steps", str(CAP), "--episodes", str(EPISODES),
                         "--json", rel(ev_json)],
            "verify": ["verify", rel(model), "--json", rel(ve_json)]}
    walls = {step: round(run(args), 1) for step, args in cmds.items()}
    import torch

    meta = torch.load(model, weights_only=True)["metadata"]
    ev = json.loads(ev_json.read_text())["results"][0]
    ve = json.loads(ve_json.read_text())
    teacher = meta["stages"][0]
    return {
        "train": {"wall_s": walls["train"], "teacher": {k: teacher[k] for k in (
            "description", "sha256", "reward_mean", "reward_std", "validation_episodes")},
            "stages": [{"name": s["name"], "description": s["description"]} for s in meta["stages"]],
            "train_test_reward_mean": meta["eval_reward_mean"], "train_test_max_steps": meta["eval_max_steps"],
            "provenance": provenance(show(cmds["train"]), SCRIPT)},
        "evaluate": {"reward_mean": ev["reward_mean"], "reward_std": ev["reward_std"], "reward_min": ev["reward_min"],
                     "episodes": ev["episodes"], "seed": ev["seed"], "max_steps": ev["max_steps"],
                     "provenance": provenance(show(cmds["evaluate"]), SCRIPT, ("gcc",))},
        "verify": {"mismatches": ve["mismatches"], "random_mismatches": ve["random_mismatches"],
                   "edge_mismatches": ve["edge_mismatches"], "closed_loop_episodes": ve["episodes"],
                   "closed_loop_max_steps": ve["max_steps"], "random_inputs": ve["random_inputs"],
                   "edge_inputs": ve["edge_inputs"], "provenance": provenance(show(cmds["verify"]), SCRIPT, ("gcc",))},
    }


def combined_provenance(record: dict) -> dict:
    """The record's own provenance, from its parts': the hypersnn-codegen commands it ran (the
    SB3 training, Python, is in each sb3 part's), the commit and versions of the last one."""
    parts = [record[a][step]["provenance"] for a in ("dqn", "ppo") if a in record
             for step in ("train", "evaluate", "verify") if step in record[a]]
    if not parts:  # no model converted (none reached 500): the SB3 runs' own provenance
        parts = [record[a]["sb3"]["provenance"] for a in ("dqn", "ppo") if a in record]
    return {"commit": parts[-1]["commit"], "command": [p["command"] for p in parts],
            "versions": parts[-1]["versions"], "recorded": f"when the record was written, by {SCRIPT}"}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algos", default="dqn,ppo")
    ap.add_argument("--seeds", default="0,1,2", help="SB3 seeds to try in order until one reaches 500")
    ap.add_argument("--docs-only", action="store_true", help="only rewrite docs/sb3.md from the stored results")
    a = ap.parse_args()
    if not a.docs_only:
        OUT.mkdir(parents=True, exist_ok=True)
        record = json.loads(RESULT.read_text()) if RESULT.exists() else {}
        record["machine"] = f"{platform.machine()}, {len(os.sched_getaffinity(0))} cores"
        for algo in a.algos.split(","):
            attempts = []
            for seed in (int(s) for s in a.seeds.split(",")):
                zip_path = OUT / f"{algo}-{ENV}-seed{seed}.zip"
                attempts.append(train_sb3(algo, seed, zip_path))
                if attempts[-1]["reward_mean"] >= CAP:
                    break
            entry = {"sb3_attempts": attempts, "sb3": attempts[-1]}
            if attempts[-1]["reward_mean"] >= CAP:
                entry.update(convert(algo, zip_path))
            record[algo] = entry
            record["provenance"] = combined_provenance(record)
            RESULT.write_text(json.dumps(record, indent=2) + "\n")
    print(write_docs())
    return 0


def write_docs() -> str:
    record = json.loads(RESULT.read_text())
    rows, lines, summary = [], [], []
    for algo in ("dqn", "ppo"):
        if algo not in record:
            continue
        e = record[algo]
        s = e["sb3"]
        tries = ", ".join(f"seed {t['seed']}: {t['reward_mean']:.2f}" for t in e["sb3_attempts"])
        if "evaluate" not in e:
            rows.append(f"| SB3 {s['algorithm']} | {tries} | not converted: the SB3 model did not reach {CAP} | | |")
            summary.append(f"{s['algorithm']}: the SB3 model reached {s['reward_mean']:.2f}, not {CAP}")
            continue
        ev, ve, tr = e["evaluate"], e["verify"], e["train"]
        bad = ve["mismatches"] + ve["random_mismatches"] + ve["edge_mismatches"]
        met = ev["reward_mean"] >= TARGET and bad == 0
        rows.append(f"| SB3 {s['algorithm']} (zoo, {s['hyperparameters']['n_timesteps']:,} steps, seed {s['seed']}; "
                    f"{s['train_s']:.0f} s) | **{s['reward_mean']:.2f}** +- {s['reward_std']:.2f} ({tries}) | "
                    f"{tr['teacher']['description']}; validation reward {tr['teacher']['reward_mean']:.1f} "
                    f"({tr['teacher']['validation_episodes']} episodes, cap {tr['train_test_max_steps']}) | "
                    f"**{ev['reward_mean']:.2f}** +- {ev['reward_std']:.2f} "
                    f"(min {ev['reward_min']:.0f}) | {bad} | {tr['wall_s']:.0f} s | {'met' if met else 'MISSED'} |")
        lines += [f"- SB3 {s['algorithm']} reward: `{s['provenance']['command']}`, scored by "
                  f"`run_episodes(model.predict(obs, deterministic=True), '{ENV}', {EPISODES}, 0, {CAP})`",
                  f"- {s['algorithm']} student trained by `{tr['provenance']['command']}`",
                  f"- {s['algorithm']} student reward: `{ev['provenance']['command']}`",
                  f"- {s['algorithm']} mismatches: `{ve['provenance']['command']}` ({ve['closed_loop_episodes']} "
                  f"closed-loop episodes at cap {ve['closed_loop_max_steps']}, {ve['random_inputs']:,} random and "
                  f"{ve['edge_inputs']:,} edge inputs)"]
        summary.append(f"{s['algorithm']}: student {ev['reward_mean']:.2f} (target >= {TARGET}), {bad} mismatches: "
                       f"{'met' if met else 'MISSED'}")
    commit = next((record[a]["sb3"]["provenance"]["commit"] for a in ("dqn", "ppo") if a in record), "?")
    text = "\n".join([
        "# Converting a Stable-Baselines3 policy",
        "",
        "`hypersnn-codegen train --env CartPole-v1 --teacher MODEL.zip --config snn8-hdc --out policy.pt` takes a",
        "model saved by Stable-Baselines3 (`model.save`) as the teacher and distils it into the spiking",
        "network, which `export` turns into C. The file is read without unpickling anything",
        "(docs/security.md, guarantee 1c): DQN, QR-DQN, PPO and A2C with MlpPolicy, Discrete actions and a",
        "1-D Box observation, written by SB3 1.x or 2.x. The teacher's greedy action (argmax Q, or the most",
        "probable action) labels the states, weighted by its Q gap (DQN, QR-DQN) or its action-probability",
        "margin (PPO, A2C); the observation space and the action count must be the environment's.",
        "",
        f"Measured by `nice -n 10 .venv/bin/python {SCRIPT}` on {record.get('machine', '?')} (commit "
        f"{commit[:12]}): SB3 trains each policy with rl-baselines3-zoo's CartPole-v1 hyperparameters, which must",
        f"reach {CAP} over {EPISODES} episodes from seed 0 at cap {CAP}; each is converted to `snn8-hdc` and the student",
        f"is scored on the same {EPISODES} episodes (seeds 0..{EPISODES - 1}, which neither training used) at cap {CAP}.",
        f"Target: >= {TARGET}, 0 mismatches between the C and the reference. (In the SB3 commands, `lin_X` is the",
        "zoo's linear schedule: X times the remaining progress.)",
        "",
        f"| teacher | SB3 model's reward ({EPISODES} episodes, cap {CAP}) | teacher as read | snn8-hdc student's reward "
        f"({EPISODES} episodes, cap {CAP}) | mismatches | conversion wall time | target |",
        "|---|---|---|---|---|---|---|",
        *rows,
        "",
        "`train` distils the preset CartPole-v1 student, whose training and validation episodes run to the",
        "paper's cap of 2000 steps; the SB3 policies, trained on 500-step episodes, are measured there as",
        "teachers first (the validation reward above). Wall times are of niced runs on the shared machine.",
        "",
        "Each figure's command:",
        "",
        *lines,
        "",
        "The records, with their commit and versions: `benchmarks/results/sb3.json`.",
        "",
    ])
    DOC.write_text(text)
    return "\n".join(summary)


if __name__ == "__main__":
    sys.exit(main())
