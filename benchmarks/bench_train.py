"""Wall time of `train` from scratch (no reused teacher) for each task's headline
configuration, one run at a time, against the targets. Prints a table.

    .venv/bin/python benchmarks/bench_train.py [--tasks CartPole-v1,Acrobot-v1,...] [--seed 0]

Runs the command line exactly as a user would:
    hypersnn-codegen train --env ENV --config CONFIG --T T --seed S --out TMP/m.pt --quiet
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# task: (headline config, T, target seconds)
HEADLINE = {
    "CartPole-v1": ("snn8-hdc", 1, 60),
    "Acrobot-v1": ("snn8-hdc", 1, 300),
    "MountainCar-v0": ("snn8-hdc", 1, 300),
    "LunarLander-v3": ("snn8", 4, 1200),
}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tasks", default=",".join(HEADLINE))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", default=None, help="directory to keep the checkpoints in (default: discard)")
    a = ap.parse_args()
    rows = []
    for task in a.tasks.split(","):
        config, T, target = HEADLINE[task]
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(a.keep or tmp) / f"{task}-{config}-T{T}.pt"
            cmd = ["train", "--env", task, "--config", config, "--T", str(T), "--seed", str(a.seed),
                   "--out", str(out), "--quiet"]
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, "-m", "hypersnn_codegen", *cmd], capture_output=True, text=True)
            wall = time.perf_counter() - t0
            if proc.returncode != 0:
                print(proc.stderr, file=sys.stderr)
                return 1
            import torch

            meta = torch.load(out, weights_only=True)["metadata"]
        teacher = meta["stages"][0]
        rows.append((f"train {task} {config} T={T} seed {a.seed}", f"{wall:.1f} s",
                     f"<= {target} s: {'met' if wall <= target else 'MISSED'}; teacher {teacher['wall_time_s']} s "
                     f"({teacher['env_steps']} env steps); test reward {meta['eval_reward_mean']:.2f} +- "
                     f"{meta['eval_reward_std']:.2f} (100 episodes, cap {meta['eval_max_steps']})"))
        print(rows[-1], file=sys.stderr, flush=True)
    w = max(len(x[0]) for x in rows)
    v = max(len(x[1]) for x in rows)
    print(f"{'benchmark':<{w}}  {'measured':>{v}}  target / notes")
    for name, val, note in rows:
        print(f"{name:<{w}}  {val:>{v}}  {note}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
