"""Core pipeline benchmarks. Prints a table.

    .venv/bin/python benchmarks/bench_core.py [--seeds 0] [--skip-train] [--verify MODEL,...]

Targets on the 2-core reference machine: whole `train` for CartPole within 60 s;
closed-loop verify >= 20,000 steps/s and >= 1,000,000 random-input comparisons/s for
CartPole snn8-hdc. `verify` is also timed on each further --verify model (default:
LunarLander snn8-T4, issue 21: reported, no target), 100 episodes and 1,000,000 random
inputs each.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "cartpole" / "snn8-hdc.pt"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="0", help="comma-separated training seeds to time")
    ap.add_argument("--skip-train", action="store_true")
    ap.add_argument("--verify", default="examples/lunarlander/snn8-T4.pt",
                    help="comma-separated further models to time verify on (besides CartPole snn8-hdc)")
    a = ap.parse_args()
    rows = []
    if not a.skip_train:
        from hypersnn_codegen.training.train import train

        for seed in [int(s) for s in a.seeds.split(",")]:
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                ck = train("CartPole-v1", str(Path(tmp) / "m.pt"), seed=seed, progress=False, log=lambda *_: None)
                wall = time.perf_counter() - t0
            meta = ck["metadata"]
            rows.append((f"train CartPole-v1 seed {seed}", f"{wall:.1f} s",
                         f"<= 60 s; test reward {meta['eval_reward_mean']:.1f} +- {meta['eval_reward_std']:.1f} "
                         f"(100 episodes, cap 2000)"))
    from hypersnn_codegen.evaluation.verify import verify

    r = verify(str(EXAMPLE), episodes=100, max_steps=2000, seed=0, random_inputs=1_000_000,
               progress=False, log=lambda *_: None)
    rows.append(("verify closed loop (100 episodes, cap 2000)", f"{r['closed_loop_steps_per_s']:,.0f} steps/s",
                 f">= 20,000; {r['steps']} steps, {r['mismatches']} mismatches"))
    rows.append(("verify random inputs (1,000,000)", f"{r['random_comparisons_per_s']:,.0f} /s",
                 f">= 1,000,000; {r['random_mismatches']} mismatches"))
    for model in [m for m in a.verify.split(",") if m]:
        r = verify(str(ROOT / model), episodes=100, seed=0, random_inputs=1_000_000, progress=False,
                   log=lambda *_: None)
        name = "/".join(Path(model).parts[-2:])
        rows.append((f"verify {name} closed loop (100 episodes)", f"{r['closed_loop_steps_per_s']:,.0f} steps/s",
                     f"{r['steps']} steps, {r['mismatches']} mismatches"))
        rows.append((f"verify {name} random inputs (1,000,000)", f"{r['random_comparisons_per_s']:,.0f} /s",
                     f"{r['random_mismatches']} mismatches"))
    w = max(len(x[0]) for x in rows)
    v = max(len(x[1]) for x in rows)
    print(f"{'benchmark':<{w}}  {'measured':>{v}}  target / notes")
    for name, val, note in rows:
        print(f"{name:<{w}}  {val:>{v}}  {note}")


if __name__ == "__main__":
    main()
