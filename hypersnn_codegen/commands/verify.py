"""`hypersnn-codegen verify`: the compiled C against the reference, bit for bit."""

from __future__ import annotations

import argparse
import subprocess
import sys

from hypersnn_codegen.commands.options import (add_env, add_episodes, add_json, add_max_steps, add_quiet, add_seed,
                                               use_env, whole)
from hypersnn_codegen.fileio import check_file, write_json
from hypersnn_codegen.limits import MAX_STEPS

NAME = "verify"
EXIT_SANITIZER = 3  # the exit status backends.host_c.sanitizer_environment gives the sanitizers


def add_parser(sub) -> None:
    v = sub.add_parser(NAME, help="compile the C and check it bit-exact against the reference",
                       description="Export MODEL, compile it with gcc into a shared library, run the task "
                                   "with the C choosing every action and compare every intermediate "
                                   "with the Python reference at every step; then compare on random and "
                                   "edge-value observations. Exit 1 on any mismatch.")
    v.add_argument("model", help="checkpoint (.pt)")
    add_episodes(v, "closed-loop episodes (default 100)", low=0)
    add_max_steps(v, "episode step cap (default: the paper's cap for the task, e.g. CartPole 2000)")
    add_seed(v, "first episode seed and random-input seed (default 0)")
    v.add_argument("--random-inputs", type=whole(0, MAX_STEPS), default=100_000,
                   help="random observations to compare (default 100000)")
    v.add_argument("--sanitize", action="store_true",
                   help="build the C with AddressSanitizer and UndefinedBehaviorSanitizer (float-cast-overflow "
                        "included); a report stops the run with exit status 3")
    v.add_argument("--data", default=None, metavar="SOURCE",
                   help="classifiers: the data source whose test set to compare on (default: the one the "
                        "checkpoint names)")
    add_env(v)
    add_json(v, "write the results as JSON to this file")
    v.add_argument("--name", default=None, help=argparse.SUPPRESS)
    add_quiet(v)
    v.set_defaults(func=run)


def run(a) -> int:
    # late: host_c and verify import numpy, jinja2 and cffi, and verify torch and gymnasium
    # (seconds), which --help does not need
    from hypersnn_codegen.backends.host_c import sanitizer_environment, sanitizer_loaded
    from hypersnn_codegen.evaluation.verify import verify

    if a.json:
        check_file(a.json, "--json")  # before the run, not after it
    use_env(a, [a.model])
    if a.sanitize and not sanitizer_loaded():
        # the sanitized library needs the ASan runtime loaded before anything else: run
        # this same command again in a process that preloads it
        env = sanitizer_environment()
        # -P (-I before Python 3.11): the working directory is not put on sys.path, so a
        # hypersnn_codegen/ folder or a module file there cannot stand in for the installed tool
        safe_path = "-P" if sys.version_info >= (3, 11) else "-I"
        r = subprocess.run([sys.executable, safe_path, "-m", "hypersnn_codegen", *a.argv], env=env)
        if r.returncode == EXIT_SANITIZER:
            print("hypersnn-codegen: error: the sanitizers reported undefined behaviour or a memory error "
                  "in the C (report above)", file=sys.stderr)
        return r.returncode
    result = verify(a.model, episodes=a.episodes, max_steps=a.max_steps, seed=a.seed,
                    random_inputs=a.random_inputs, progress=not a.quiet, name=a.name, sanitize=a.sanitize,
                    data=a.data)
    if a.json:
        write_json(a.json, result, "--json")
    bad = result["mismatches"] + result["random_mismatches"] + result["edge_mismatches"]
    return 1 if bad else 0
