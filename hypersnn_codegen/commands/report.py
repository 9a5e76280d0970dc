"""`hypersnn-codegen report`: operation counts, modelled energy and size per action."""

from __future__ import annotations

import json
import sys

from hypersnn_codegen.commands.options import add_env, add_episodes, add_max_steps, add_models, add_seed, use_env
from hypersnn_codegen.fileio import check_file, write_file

NAME = "report"


def add_parser(sub) -> None:
    r = sub.add_parser(NAME, help="operation counts, modelled energy and size per action",
                       description="Count the operations one action of each MODEL costs, layer by layer "
                                   "(FP32/INT32/INT8 additions and multiplications, XORs), from the same "
                                   "layer objects the reference and the C generator use; model the energy "
                                   "with an energy table; give parameter and C table bytes. Several models "
                                   "give one comparison table per task, with energy as a percentage of the "
                                   "task's mlp-fp32 model among them. Rules: docs/energy.md.")
    add_models(r)
    r.add_argument("--format", choices=("md", "json"), default="md", help="markdown tables (default) or JSON")
    r.add_argument("--spike-rate", choices=("worst", "measured"), default="worst",
                   help="worst: every neuron fires at every step (the paper's count, default); measured: "
                        "the activity observed over --episodes reference episodes, beside the worst case")
    add_episodes(r, "episodes for --spike-rate measured (default 100)")
    add_seed(r, "seed of the first measured episode (default 0)")
    add_max_steps(r, "episode step cap for measuring (default: the paper's cap for the task)")
    add_env(r)
    r.add_argument("--energy-table", default=None, metavar="FILE",
                   help="JSON energy table (pJ per operation kind, with its source) instead of the "
                        "built-in 45 nm table; layout in docs/energy.md")
    r.add_argument("--summary", action="store_true", help="markdown: only the comparison and size tables")
    r.add_argument("--out", default=None, metavar="FILE", help="write to FILE instead of stdout")
    r.set_defaults(func=run)


def run(a) -> int:
    # late: the report reads checkpoints with torch (seconds), which --help does not need
    from hypersnn_codegen.evaluation.report import markdown, public, report

    if a.out:
        check_file(a.out, "--out")  # before the run, not after it
    use_env(a, a.models, runs_episodes=a.spike_rate == "measured")
    result = report(a.models, spike_rate=a.spike_rate, episodes=a.episodes, seed=a.seed,
                    max_steps=a.max_steps, energy_table=a.energy_table)
    if a.format == "json":
        text = json.dumps(public(result), indent=2, sort_keys=True) + "\n"
    else:
        text = markdown(result, details=not a.summary)
    if a.out:
        write_file(a.out, text, "--out")
    else:
        sys.stdout.write(text)
    return 0
