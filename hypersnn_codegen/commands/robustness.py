"""`hypersnn-codegen robustness`: reward against sensor-noise level (the paper's Figures 6-21)."""

from __future__ import annotations

from pathlib import Path

from hypersnn_codegen.commands.options import (add_backend, add_env, add_episodes, add_max_steps, add_models,
                                               add_quiet, add_seed, command_line, use_env, whole)
from hypersnn_codegen.fileio import check_directory
from hypersnn_codegen.limits import MAX_JOBS

NAME = "robustness"


def add_parser(sub) -> None:
    rb = sub.add_parser(NAME, help="reward against sensor-noise level (the paper's Figures 6-21)",
                        description="Run every MODEL under each noise kind at each level for N episodes "
                                    "(episode k from reset(seed=S+k), the same noise for every model) and "
                                    "write results.json, results.csv and one PNG per task and noise kind.")
    add_models(rb)
    rb.add_argument("--noise", default="gaussian,uniform,poisson,jitter",
                    help="comma-separated kinds: gaussian, uniform, poisson, jitter (default: all four)")
    rb.add_argument("--levels", default=None, metavar="SPEC",
                    help="levels k: 0,0.04,0.08 or start:stop:step (default: the paper's levels for the task)")
    add_episodes(rb, "episodes per level (default 100)")
    add_seed(rb, "first episode seed and noise seed (default 0)")
    add_max_steps(rb, "episode step cap (default: the paper's cap for the task)")
    add_backend(rb)
    add_env(rb)
    rb.add_argument("--out", default="robustness", metavar="DIR", help="output directory (default robustness/)")
    rb.add_argument("--jobs", type=whole(1, MAX_JOBS), default=None,
                    help="worker processes (default: one per CPU); results do not depend on it")
    add_quiet(rb)
    rb.set_defaults(func=run)


def run(a) -> int:
    # late: the sweep imports torch, gymnasium and matplotlib (seconds), which --help does not need
    from hypersnn_codegen.evaluation.robustness import parse_kinds, parse_levels, summary_table, sweep, write_outputs

    kinds = parse_kinds(a.noise)
    levels = parse_levels(a.levels) if a.levels else None
    out = Path(a.out)
    check_directory(out, "--out")  # before the sweep, not after it
    use_env(a, a.models)
    result = sweep(a.models, kinds, levels, episodes=a.episodes, seed=a.seed, backend=a.backend,
                   max_steps=a.max_steps, progress=not a.quiet, jobs=a.jobs, envs=a.env or [])
    written = write_outputs(result, out, command_line(a))
    print(summary_table(result))
    print(f"\n{len(result['results'])} cells in {result['wall_time_s']:.1f} s; wrote "
          + ", ".join(str(p) for p in written[:2]) + f" and {len(written) - 2} plots in {out}")
    return 0
