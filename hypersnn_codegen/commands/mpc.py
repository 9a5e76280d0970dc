"""`hypersnn-codegen mpc`: model predictive control for CartPole (Algorithm 4, Table 6)."""

from __future__ import annotations

from hypersnn_codegen.commands.options import (add_backend, add_env, add_episodes, add_json, add_max_steps, add_quiet,
                                               add_seed, use_env)
from hypersnn_codegen.fileio import check_file, write_json
from hypersnn_codegen.limits import MAX_LOOKAHEAD

NAME = "mpc"


def add_parser(sub) -> None:
    mp = sub.add_parser(NAME, help="model predictive control for CartPole (Algorithm 4, Table 6)",
                        description="Run Algorithm 4: at every step the policy's action is checked by rolling "
                                    "a copy of the environment l steps ahead from the noisy observation, and "
                                    "flipped if the rollout fails. Prints Table 6 with the energy per step.")
    mp.add_argument("model", help="CartPole checkpoint (.pt)")
    mp.add_argument("--steps", default="0..8",
                    help=f"look-aheads l in 0..{MAX_LOOKAHEAD}: 0..8 or 1,2,4; l = 0 is the policy alone, "
                         "without MPC (default 0..8)")
    mp.add_argument("--noise", default="gaussian:0.08", help="KIND:LEVEL (default gaussian:0.08)")
    add_episodes(mp, "episodes per look-ahead (default 100)")
    add_seed(mp, "first episode seed and noise seed (default 0)")
    add_max_steps(mp, "episode cap (default 2000, the paper's)", default=2000)
    add_backend(mp, help=None)
    add_env(mp)
    mp.add_argument("--baseline", default=None, metavar="MODEL",
                    help="the mlp-fp32 checkpoint to compare energy with (default: an FP32 network of the "
                         "same shape, which costs the same)")
    add_json(mp, "write the results as JSON")
    add_quiet(mp)
    mp.set_defaults(func=run)


def run(a) -> int:
    # late: MPC imports torch and gymnasium (seconds), which --help does not need
    from hypersnn_codegen.evaluation.mpc import mpc_table, parse_noise, parse_steps, table_text

    if a.json:
        check_file(a.json, "--json")  # before the run, not after it
    use_env(a, [a.model])
    result = mpc_table(a.model, parse_steps(a.steps), parse_noise(a.noise), episodes=a.episodes, seed=a.seed,
                       max_steps=a.max_steps, backend=a.backend, baseline=a.baseline, progress=not a.quiet)
    print(table_text(result), end="")
    if a.json:
        write_json(a.json, result, "--json")
    return 0
