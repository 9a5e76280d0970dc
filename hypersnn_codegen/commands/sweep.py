"""`hypersnn-codegen sweep`: a grid of train, evaluate, verify and robustness cells
(tasks x configurations x T x seeds x training noise), each cell's outputs and command under
DIR/cells/, resumable, with one summary table (docs/sweeps.md)."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from hypersnn_codegen.commands.options import Parser, add_quiet, whole
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.fileio import check_directory, os_error, write_set
from hypersnn_codegen.limits import MAX_JOBS

NAME = "sweep"
RAY_EXTRA = 'pip install "hypersnn-codegen[ray]"'


def add_parser(sub) -> None:
    sw = sub.add_parser(NAME, help="run a grid of train, evaluate, verify and robustness cells (resumable)",
                        description="Run every cell of the grid in GRID (a TOML file: tasks x configurations x T "
                                    "x seeds x training noise; docs/sweeps.md) under DIR: each cell is one command "
                                    "of this tool in DIR/cells/<cell>/ with its command.txt, output and done.json. "
                                    "Finished cells are skipped when the sweep is run again. Writes "
                                    "DIR/summary.md, summary.csv and summary.json. Cells run on Ray (a local Ray "
                                    "instance, or the cluster at --ray-address) when it is installed, else in "
                                    "local processes. Exit 1 if a cell failed.")
    sw.add_argument("grid", metavar="GRID", help="the grid file (.toml)")
    sw.add_argument("--out", required=True, metavar="DIR", help="the sweep's directory (created; resumed if it exists)")
    where = sw.add_mutually_exclusive_group()
    where.add_argument("--local", action="store_true", help="run the cells in local processes, not on Ray")
    where.add_argument("--ray-address", default=None, metavar="ADDRESS",
                       help="run the cells on the Ray cluster at ADDRESS (HEAD:6379; DIR on a file system every "
                            "node shares); default: a Ray instance started on this machine")
    sw.add_argument("--jobs", type=whole(1, MAX_JOBS), default=None,
                    help="cells at a time on this machine (default: one per CPU); not with --ray-address, where "
                         "the cluster's CPUs decide")
    sw.add_argument("--retry-failed", action="store_true",
                    help="run the cells that failed before again (otherwise a resumed sweep keeps their result)")
    add_quiet(sw)
    sw.set_defaults(func=run)


def command_parsers() -> dict:
    """The parsers of the commands a grid runs, made by the commands' own add_parser (the
    ones `hypersnn-codegen --help` lists), so that a grid's options are checked against
    the options the commands really have."""
    from hypersnn_codegen.commands import evaluate, robustness, train, verify

    sub = Parser(prog="hypersnn-codegen").add_subparsers(dest="command", parser_class=Parser)
    for command in (train, evaluate, verify, robustness):
        command.add_parser(sub)
    return dict(sub.choices)


def run(a) -> int:
    # late: reading the grid imports gymnasium (its registry), the summary torch (the
    # checkpoints), the Ray executor Ray: seconds each, which --help does not need
    from tqdm import tqdm

    from hypersnn_codegen.evaluation import grid_run
    from hypersnn_codegen.evaluation.grid import markdown, read_grid, summary, summary_files

    if a.jobs is not None and a.ray_address:
        raise HypersnnError("sweep: --jobs counts cells on this machine; with --ray-address the cluster's CPUs decide")
    plan = read_grid(a.grid, command_parsers())
    out = Path(a.out)
    check_directory(out, "--out")  # before anything runs
    executor = "local" if a.local else "ray"
    if executor == "ray":
        try:
            grid_run.load_ray()
        except Exception as e:  # noqa: BLE001 - not installed (ImportError) or broken: the same answer
            why = "not installed" if isinstance(e, ImportError) else f"cannot be imported ({type(e).__name__})"
            if a.ray_address:
                raise HypersnnError(f"--ray-address: Ray is {why} ({RAY_EXTRA})") from None
            executor = "local"
            print(f"hypersnn-codegen: sweep: Ray is {why} ({RAY_EXTRA}); running the cells in "
                  f"{a.jobs or _cpus()} local processes", file=sys.stderr)
    try:
        for d in (out / "cells", out / "teachers"):
            d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise os_error(e, out, "--out") from None
    root = str(out.resolve())  # Ray's workers do not share our working directory
    t0 = time.monotonic()
    with grid_run.SweepLock(out):
        kept, to_run, blocked = grid_run.schedule(plan.cells, root, a.retry_failed)
        records = {**kept, **blocked}
        if not a.quiet:
            print(f"sweep: {len(plan.cells)} cells ({len(plan.rows)} models); {len(kept)} finished before, "
                  f"{len(to_run)} to run" + (f" ({'Ray' if executor == 'ray' else 'local processes'})"
                                             if to_run else ""), file=sys.stderr)
        bar = tqdm(total=len(to_run), desc="sweep", unit="cell", disable=a.quiet or not to_run, dynamic_ncols=True)
        failed = []

        def on_result(rec: dict) -> None:
            records[rec["id"]] = rec
            if rec["status"] != "ok":
                failed.append(rec["id"])
                bar.set_postfix_str(f"{len(failed)} not ok")
            bar.update(1)

        timing = {"executor": executor}
        try:
            if to_run and executor == "ray":
                timing.update(grid_run.run_ray(root, to_run, a.ray_address, a.jobs, on_result))
            elif to_run:
                timing["jobs"] = a.jobs or _cpus()
                grid_run.run_local(root, to_run, timing["jobs"], on_result)
        finally:
            bar.close()
        s = summary(plan, root, records)
        s["timing"].update(timing, wall_time_s=round(time.monotonic() - t0, 2), cells_run=len(to_run))
        write_set(summary_files(s), out, commit="summary.json")
    print(markdown(s), end="")
    bad = s["not_ok"]
    ran = sum(1 for c in to_run if records.get(c.id, {}).get("status") != "blocked")
    print(f"\n{len(plan.cells)} cells: {len(kept)} finished before, {ran} run now, {len(bad)} not ok; "
          f"wrote {out / 'summary.md'}, summary.csv and summary.json")
    return 1 if bad else 0


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1
