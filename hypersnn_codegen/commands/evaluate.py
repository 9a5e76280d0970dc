"""`hypersnn-codegen evaluate`: reward over seeded episodes, or a classifier's accuracy."""

from __future__ import annotations

import sys
from pathlib import Path

from hypersnn_codegen.commands.options import (add_backend, add_env, add_episodes, add_json, add_max_steps,
                                               add_models, add_quiet, add_seed, command_line, use_env)
from hypersnn_codegen.fileio import check_directory, check_file, write_json

NAME = "evaluate"


def add_parser(sub) -> None:
    ev = sub.add_parser(NAME, help="mean +- std reward of models over seeded episodes",
                        description="Run each MODEL's policy (the Python reference, or the compiled C with "
                                    "--backend c) for N episodes from distinct seeded initial states "
                                    "(episode k: reset(seed=S+k)) and print one table.")
    add_models(ev)
    add_episodes(ev, "episodes per model (default 100)")
    add_seed(ev, "seed of the first episode (default 0)")
    add_max_steps(ev, "episode step cap (default: the paper's cap for the task, e.g. CartPole 2000)")
    add_backend(ev)
    add_env(ev)
    ev.add_argument("--data", default=None, metavar="SOURCE",
                    help="classifiers: the data source whose test set to score (default: the one the "
                         "checkpoint names)")
    ev.add_argument("--plots", default=None, metavar="DIR",
                    help="classifiers: write DIR/MODEL-BACKEND-confusion.png")
    add_json(ev, "write the results (with every episode's reward) as JSON")
    add_quiet(ev, "only the table")
    ev.set_defaults(func=run)


def run(a) -> int:
    # late: evaluation imports torch and gymnasium (seconds), which --help does not need
    from hypersnn_codegen.evaluation.evaluate import confusion_text, evaluate_model, plot_confusion, table

    if a.plots:
        check_directory(a.plots, "--plots")  # before the run, not after it
    if a.json:
        check_file(a.json, "--json")
    use_env(a, a.models)

    results = []
    for path in a.models:
        results.append(evaluate_model(path, episodes=a.episodes, seed=a.seed, max_steps=a.max_steps,
                                      backend=a.backend, data=a.data))
        r = results[-1]
        if not a.quiet and len(a.models) > 1:
            score = f"{r['accuracy']:.2f}%" if "accuracy" in r else f"{r['reward_mean']:.2f} +- {r['reward_std']:.2f}"
            print(f"{path}: {score}", file=sys.stderr)
    print(table(results))
    for r in results:
        if "accuracy" not in r:
            continue
        if not a.quiet:
            print(f"\n{r['model']}: confusion matrix on {r['samples']} test samples ({r['dataset']})\n")
            print(confusion_text(r))
        if a.plots:
            png = Path(a.plots) / f"{Path(r['model']).stem}-{r['backend']}-confusion.png"
            plot_confusion(r, png, command_line(a))
            if not a.quiet:
                print(f"wrote {png}", file=sys.stderr)
    if a.json:
        write_json(a.json, {"results": results}, "--json")
    return 0
