"""A sweep's grid (`hypersnn-codegen sweep GRID.toml`): the file read and checked, expanded
into cells, and the summary table made from the cells' outputs.

The grid file is a user's file, hostile until proven otherwise: at most MAX_GRID_BYTES of
UTF-8 TOML, every key known, every value of its type, the cell count (the product of the
axis lengths) at most MAX_SWEEP_CELLS before anything is expanded, and only plain
Gymnasium ids (`module:EnvId` would import code). Each problem is one line naming the key.

A cell is one command of this tool with its own directory DIR/cells/<cell id>/ (grid_run.py
runs it). Per trained model (task, configuration, T, seed, training noise) there is a
`train` cell and, for each of the tables [evaluate], [verify], [robustness] the grid has,
one cell of that command reading the train cell's checkpoint (../train/model.pt). The
train cells of one (task, seed) share one DQN teacher, DIR/teachers/<task>-s<seed>.pt
(`train --teacher FILE`): the first of them trains it, and the others depend on it.

A table's keys are the command's own long options (`max_steps` or `max-steps` for
--max-steps; `quick = true` for a flag; a list is joined with commas), checked against the
command's argparse parser (passed in, so the two cannot drift); the command itself checks
the values when the cell runs. The options the sweep sets itself (--env, --out, --json,
...) and those that would import code or name files outside DIR are refused.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from hypersnn_codegen.configs import CONFIGS, T_MAX
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.fileio import read_regular_file
from hypersnn_codegen.limits import (MAX_GRID_BYTES, MAX_RESULTS_BYTES, MAX_SEED, MAX_STRING,
                                     MAX_SWEEP_CELLS)

SCHEMA = "hypersnn-codegen/sweep/1"
TABLES = ("train", "evaluate", "verify", "robustness")  # the commands a grid runs, in cell order
AFTER_TRAIN = TABLES[1:]
AXES = {"tasks": "tasks", "configs": "configs", "T": "T", "seeds": "seeds", "train_noise": "train_noise"}
MODEL = "model.pt"  # the train cell's checkpoint, in its directory
JSON_OUT = "result.json"  # evaluate's and verify's --json, in their directories
ROBUSTNESS_OUT = "robustness"  # robustness's --out, in its directory
MAX_ID = 200  # characters of a model's part of a cell id (a directory name)

# Options the sweep sets itself, per command (from the grid's axes or its cell layout)
OWNED = {
    "train": {"--env": "[grid] tasks", "--config": "[grid] configs", "--T": "[grid] T", "--seed": "[grid] seeds",
              "--train-noise": "[grid] train_noise", "--out": f"the cell ({MODEL})",
              "--teacher": "the sweep (DIR/teachers/)", "--quiet": "the sweep"},
    "evaluate": {"--json": "the cell", "--quiet": "the sweep"},
    "verify": {"--json": "the cell", "--quiet": "the sweep"},
    "robustness": {"--out": "the cell", "--quiet": "the sweep"},
}
# Options a grid may not give: they would import code or read and write files outside DIR
REFUSED = {
    "--env": "module:EnvId imports code; a grid names registered Gymnasium ids only",
    "--data": "it names a data set of classifiers; a sweep trains control policies",
    "--plots": "it names a directory outside the cell; classifiers only",
    "--help": "it is not an option to sweep",
}


@dataclass(frozen=True)
class Cell:
    """One command of the sweep. id: 'cartpole-v1-snn8-hdc-T1-s0-clean/train' (its
    directory under DIR/cells/); args: the command line after `python -m hypersnn_codegen`,
    with paths relative to the cell's directory; deps: the cells it needs finished; clear:
    files (relative to DIR) removed before it runs (the teacher its train cell stores)."""
    id: str
    command: str
    args: tuple[str, ...]
    deps: tuple[str, ...] = ()
    clear: tuple[str, ...] = ()


@dataclass(frozen=True)
class Row:
    """One trained model: its grid values and its cells ({command: cell id})."""
    model: str
    task: str
    config: str
    T: int
    seed: int
    train_noise: str
    cells: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Plan:
    grid: dict  # the grid as checked: axes and each table's options (for the summary)
    rows: tuple[Row, ...]
    cells: tuple[Cell, ...]  # in dependency order (every cell after its deps)
    tables: tuple[str, ...]  # the commands the grid runs


# ----------------------------------------------------------------------------- reading the grid

def read_grid(path: str, parsers: dict[str, argparse.ArgumentParser]) -> Plan:
    """The grid file at `path`, checked and expanded. parsers: {command: its argparse
    parser} for train, evaluate, verify and robustness (commands/sweep.py builds them)."""
    data = read_regular_file(path, MAX_GRID_BYTES, "grid")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise HypersnnError(f"{path}: not a TOML grid file (not UTF-8 text at byte {e.start})") from None
    toml = _toml()
    try:
        doc = toml.loads(text)
    except toml.TOMLDecodeError as e:
        raise HypersnnError(f"{path}: not a TOML grid file ({_first_line(str(e))})") from None
    except RecursionError:  # a deeply nested inline array
        raise HypersnnError(f"{path}: not a TOML grid file (nested too deeply)") from None
    return parse_grid(doc, parsers, str(path))


def _toml():
    try:
        import tomllib  # Python 3.11+
    except ModuleNotFoundError:  # Python 3.10: the same parser as the package tomli (a dependency there)
        import tomli as tomllib
    return tomllib


def parse_grid(doc: dict, parsers: dict[str, argparse.ArgumentParser], where: str = "grid") -> Plan:
    """A parsed TOML document checked (one line naming the key at the first problem) and
    expanded into the plan."""
    for key in doc:
        if key != "grid" and key not in TABLES:
            raise HypersnnError(f"{where}: unknown key {_shown(key)} (a grid has [grid], "
                                + ", ".join(f"[{t}]" for t in TABLES) + ")")
    if "grid" not in doc:
        raise HypersnnError(f"{where}: no [grid] table (tasks, configs, seeds, T, train_noise)")
    g = _table(doc, "grid", where)
    for key in g:
        if key not in AXES:
            raise HypersnnError(f"{where}: [grid] {_shown(key)}: unknown key (expected {', '.join(AXES)})")
    for key in ("tasks", "configs", "seeds"):
        if key not in g:
            raise HypersnnError(f"{where}: [grid] {key}: missing")
    axes = {key: g.get(key, default) for key, default in (("tasks", None), ("configs", None), ("T", [1]),
                                                           ("seeds", None), ("train_noise", [""]))}
    for key, values in axes.items():
        if not isinstance(values, list):
            raise HypersnnError(f"{where}: [grid] {key}: expected a list, got {_type(values)}")
        if not values:
            raise HypersnnError(f"{where}: [grid] {key}: empty list (nothing to sweep)")
    tables = tuple(t for t in AFTER_TRAIN if t in doc)
    # the bound before anything is expanded (or an element looked at): the product of the axes
    models = math.prod(len(v) for v in axes.values())
    count = models * (1 + len(tables))
    if count > MAX_SWEEP_CELLS:
        raise HypersnnError(f"{where}: [grid] makes {count} cells ({' x '.join(str(len(v)) for v in axes.values())} "
                            f"models x {1 + len(tables)} commands); a sweep may have at most {MAX_SWEEP_CELLS}")
    tasks = _unique([_task(v, where) for v in axes["tasks"]], "tasks", where)
    configs = _unique([_config(v, where) for v in axes["configs"]], "configs", where)
    Ts = _unique([_whole(v, 1, T_MAX, "T", where) for v in axes["T"]], "T", where)
    seeds = _unique([_whole(v, 0, MAX_SEED, "seeds", where) for v in axes["seeds"]], "seeds", where)
    noises = _unique([_noise(v, where) for v in axes["train_noise"]], "train_noise", where)
    options = {t: _options(doc.get(t, {}), t, parsers[t], where) for t in TABLES if t == "train" or t in doc}
    grid = {"tasks": tasks, "configs": configs, "T": Ts, "seeds": seeds, "train_noise": noises,
            "options": {t: list(options[t]) for t in options}}
    return expand(grid, tables, where)


def _table(doc: dict, key: str, where: str) -> dict:
    t = doc[key]
    if not isinstance(t, dict):
        raise HypersnnError(f"{where}: {key}: expected a table [{key}], got {_type(t)}")
    return t


def _unique(values: list, key: str, where: str) -> list:
    """values (checked strings or whole numbers), each once."""
    seen = set()
    for v in values:
        if v in seen:
            raise HypersnnError(f"{where}: [grid] {key}: {_shown(v)} is listed twice")
        seen.add(v)
    return values


def _task(v, where: str) -> str:
    if not isinstance(v, str):
        raise HypersnnError(f"{where}: [grid] tasks: expected Gymnasium ids (strings), got {_type(v)}")
    if ":" in v:
        raise HypersnnError(f"{where}: [grid] tasks: {_shown(v)}: the module:EnvId form imports a module (code), "
                            "which a grid file may not make the tool do; name a registered Gymnasium id, or train "
                            "your environment with `train --env module:EnvId` yourself")
    # late: gymnasium takes a second to import, which --help and the other checks do not need
    import gymnasium as gym

    if len(v) > MAX_STRING or gym.envs.registry.get(v) is None:
        raise HypersnnError(f"{where}: [grid] tasks: {_shown(v)}: not a registered Gymnasium id")
    return v


def _config(v, where: str) -> str:
    if not isinstance(v, str) or v not in CONFIGS:
        raise HypersnnError(f"{where}: [grid] configs: {_shown(v)}: expected one of {', '.join(CONFIGS)}")
    return v


def _whole(v, low: int, high: int, key: str, where: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
        raise HypersnnError(f"{where}: [grid] {key}: {_shown(v)}: expected whole numbers in {low}..{high}")
    return v


def _noise(v, where: str) -> str:
    if not isinstance(v, str) or len(v) > MAX_ID // 2 or "\0" in v:
        raise HypersnnError(f"{where}: [grid] train_noise: {_shown(v)}: expected strings of at most {MAX_ID // 2} "
                            "characters such as \"gaussian:0.05\" (\"\": clean)")
    return v


def parser_options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    """{'--episodes': its action, ...}: the long options of a command's parser, hidden ones
    (help=SUPPRESS) left out."""
    return {o: a for a in parser._actions for o in a.option_strings
            if o.startswith("--") and a.help != argparse.SUPPRESS}


def _options(table, command: str, parser: argparse.ArgumentParser, where: str) -> list[str]:
    """A table's keys as the command's options ('--episodes=100', '--quick')."""
    if not isinstance(table, dict):
        raise HypersnnError(f"{where}: {command}: expected a table [{command}], got {_type(table)}")
    known = parser_options(parser)
    out, seen = [], {}
    for key, value in table.items():
        name = "[" + command + "] " + _shown(key, bare=True)
        option = "--" + key.replace("_", "-")
        if option in seen:
            raise HypersnnError(f"{where}: {name}: the same option as {seen[option]!r}")
        seen[option] = key
        if option in OWNED[command]:
            raise HypersnnError(f"{where}: {name}: {option} is set by {OWNED[command][option]}")
        if option in REFUSED:
            raise HypersnnError(f"{where}: {name}: {option} is refused in a grid: {REFUSED[option]}")
        action = known.get(option)
        if action is None:
            raise HypersnnError(f"{where}: {name}: `hypersnn-codegen {command}` has no option {option}")
        out += _option_args(option, action, value, name, where)
    return out


def _option_args(option: str, action: argparse.Action, value, name: str, where: str) -> list[str]:
    if action.nargs == 0:  # a flag (--quick): true or false
        if not isinstance(value, bool):
            raise HypersnnError(f"{where}: {name}: {option} is a flag: expected true or false, got {_type(value)}")
        return [option] if value else []
    if isinstance(value, list):
        if not value:
            raise HypersnnError(f"{where}: {name}: empty list")
        text = ",".join(_scalar(v, name, where) for v in value)
    else:
        text = _scalar(value, name, where)
    # --name=value: a value starting with '-' cannot be taken for another option
    return [f"{option}={text}"]


def _scalar(v, name: str, where: str) -> str:
    if isinstance(v, bool):
        raise HypersnnError(f"{where}: {name}: expected a value for the option, got a boolean")
    if isinstance(v, int):
        if abs(v) > 10 ** 30:
            raise HypersnnError(f"{where}: {name}: {_shown(v)}: number too large")
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        if "\0" in v or len(v) > MAX_STRING:
            raise HypersnnError(f"{where}: {name}: expected a string of at most {MAX_STRING} characters "
                                "without NUL")
        return v
    raise HypersnnError(f"{where}: {name}: expected a string, a number or a list of them, got {_type(v)}")


# ----------------------------------------------------------------------------- expansion

def slug(text: str) -> str:
    """A readable file-name part: lower case, runs of other characters than letters,
    digits and '.' as one '-' ("gaussian:0.05" -> "gaussian-0.05")."""
    return re.sub(r"[^a-z0-9.]+", "-", text.lower()).strip("-.")


def teacher_file(task: str, seed: int) -> str:
    """The shared teacher of (task, seed), relative to DIR."""
    return f"teachers/{re.sub(r'[^A-Za-z0-9.-]+', '_', task)}-s{seed}.pt"


def expand(grid: dict, tables: tuple[str, ...], where: str = "grid") -> Plan:
    """The rows and cells of a checked grid. A float configuration (no time steps) is
    trained once, with T 1, whatever the T axis says."""
    rows, cells, ids = [], [], {}
    teacher_cell: dict[tuple[str, int], str] = {}
    for task in grid["tasks"]:
        for config in grid["configs"]:
            for T in (grid["T"] if CONFIGS[config].spiking else [1]):
                for seed in grid["seeds"]:
                    for noise in grid["train_noise"]:
                        model = f"{slug(task)}-{config}-T{T}-s{seed}-{slug(noise) if noise else 'clean'}"
                        key = (task, config, T, seed, noise)
                        if model in ids:
                            if ids[model] == key:
                                continue  # a float configuration under a second T
                            raise HypersnnError(f"{where}: [grid]: {_shown(ids[model])} and {_shown(key)} make "
                                                f"the same cell name {model!r}")
                        if len(model) > MAX_ID or model.endswith("-"):
                            raise HypersnnError(f"{where}: [grid]: {_shown(key)} makes an unusable cell name "
                                                f"{model!r}")
                        ids[model] = key
                        row_cells = {"train": f"{model}/train"}
                        teacher = teacher_file(task, seed)
                        owner = teacher_cell.setdefault((task, seed), row_cells["train"])
                        args = ("train", "--env", task, "--config", config, "--T", str(T), "--seed", str(seed),
                                "--teacher", f"../../../{teacher}", "--out", MODEL, "--quiet",
                                *grid["options"]["train"], *((f"--train-noise={noise}",) if noise else ()))
                        cells.append(Cell(row_cells["train"], "train", args,
                                          deps=() if owner == row_cells["train"] else (owner,),
                                          clear=(teacher,) if owner == row_cells["train"] else ()))
                        for command in tables:
                            row_cells[command] = f"{model}/{command}"
                            cells.append(Cell(row_cells[command], command,
                                              _after_train_args(command, grid["options"][command]),
                                              deps=(row_cells["train"],)))
                        rows.append(Row(model, task, config, T, seed, noise, row_cells))
    return Plan(grid=grid, rows=tuple(rows), cells=tuple(cells), tables=tables)


def _after_train_args(command: str, options: list[str]) -> tuple[str, ...]:
    model = f"../train/{MODEL}"
    if command == "robustness":
        # one CPU per cell (the sweep runs cells side by side), unless the grid says otherwise
        jobs = () if any(o.startswith("--jobs=") for o in options) else ("--jobs", "1")
        return ("robustness", model, "--out", ROBUSTNESS_OUT, "--quiet", *jobs, *options)
    return (command, model, "--json", JSON_OUT, "--quiet", *options)


# ----------------------------------------------------------------------------- the summary

def summary(plan: Plan, out_dir: str, records: dict[str, dict | None]) -> dict:
    """The summary of the sweep in out_dir, from the cells' outputs only. records: {cell id:
    its done.json record ({"status": "ok"|"failed", "exit_status": n, ...}), or
    {"status": "blocked"} when a cell it needs failed, or None when it did not run}.
    The "timing" section holds what differs between two runs of the same grid."""
    out = Path(out_dir)
    cells, timing, kinds = {}, {}, []
    rows = []
    for row in plan.rows:
        entry = {"model": row.model, "task": row.task, "config": row.config, "T": row.T, "seed": row.seed,
                 "train_noise": row.train_noise}
        for command, cell_id in row.cells.items():
            rec = records.get(cell_id)
            status = _status(rec)
            cells[cell_id] = {"command": command, "status": status,
                              "exit_status": rec.get("exit_status") if rec else None}
            if rec and rec.get("status") == "failed":
                cells[cell_id]["message"] = last_error_line(out / "cells" / cell_id / "stderr.txt")
            if rec and "wall_time_s" in rec:
                timing[cell_id] = {"wall_time_s": rec["wall_time_s"], "host": rec.get("host")}
            values = {}
            if status == "ok":
                values = _values(command, out / "cells" / cell_id)
            elif rec and rec.get("status") == "failed":  # verify's mismatches: exit 1, its JSON written
                values = {k: v for k, v in _values(command, out / "cells" / cell_id).items() if k != "error"}
            entry[command] = {"status": status, **values}
            for kind in values.get("mean_reward", {}):
                if kind not in kinds:
                    kinds.append(kind)
        rows.append(entry)
    failed = sorted(i for i, c in cells.items() if c["status"] != "ok")
    return {"schema": SCHEMA, "grid": plan.grid, "commands": ["train", *plan.tables], "rows": rows,
            "robustness_kinds": kinds, "cells": cells, "not_ok": failed,
            "timing": {"cells": timing}}


def _status(rec: dict | None) -> str:
    if rec is None:
        return "not run"
    if rec.get("status") == "failed":
        return f"failed (exit {rec.get('exit_status')})"
    return str(rec.get("status"))


def last_error_line(path: Path) -> str:
    """The last non-empty line of a cell's stderr (its one-line error), at most 500 characters."""
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            f.seek(max(0, f.tell() - 8192))
            tail = f.read().decode("utf-8", "replace")
    except OSError:
        return ""
    lines = [l.strip() for l in tail.replace("\r", "\n").splitlines() if l.strip()]
    return lines[-1][:500] if lines else ""


def _values(command: str, d: Path) -> dict:
    """What the summary shows of a finished cell, read from its outputs (an output that is
    missing or unreadable gives no values, and says so)."""
    output = d / {"train": MODEL, "robustness": f"{ROBUSTNESS_OUT}/results.json"}.get(command, JSON_OUT)
    if not output.is_file():
        return {"error": f"output missing: {output.relative_to(d)}"}
    try:
        if command == "train":
            # late: reading a checkpoint imports torch
            from hypersnn_codegen.model.checkpoint import read

            meta = read(output)["metadata"]
            return {"test_reward_mean": meta.get("eval_reward_mean"), "test_reward_std": meta.get("eval_reward_std"),
                    "test_episodes": meta.get("eval_episodes")}
        if command == "robustness":
            data = _json(output)
            by_kind: dict[str, list[float]] = {}
            for r in data["results"]:
                by_kind.setdefault(str(r["noise"]), []).append(float(r["reward_mean"]))
            return {"mean_reward": {k: sum(v) / len(v) for k, v in by_kind.items()},
                    "levels": sorted({float(r["level"]) for r in data["results"]})}
        r = _json(output)
        if command == "evaluate":
            r = r["results"][0]
            return {"reward_mean": float(r["reward_mean"]), "reward_std": float(r["reward_std"]),
                    "episodes": int(r["episodes"])}
        mismatches = int(r["mismatches"]) + int(r["random_mismatches"]) + int(r["edge_mismatches"])
        comparisons = int(r["steps"]) + int(r["random_inputs"]) + int(r["edge_inputs"])
        return {"mismatches": mismatches, "comparisons": comparisons}
    except (HypersnnError, OSError, ValueError, KeyError, TypeError, IndexError, ZeroDivisionError) as e:
        return {"error": f"output unreadable: {_first_line(str(e))[:200]}"}


def _json(path: Path):
    return json.loads(read_regular_file(path, MAX_RESULTS_BYTES, "result"))


def compared(summary_data: dict) -> dict:
    """The part of a summary two runs of one grid agree on (everything but "timing")."""
    return {k: v for k, v in summary_data.items() if k != "timing"}


def _num(v, digits: int = 2) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _columns(s: dict) -> list[tuple[str, callable]]:
    cols = [("task", lambda r: r["task"]), ("config", lambda r: r["config"]), ("T", lambda r: str(r["T"])),
            ("seed", lambda r: str(r["seed"])), ("train noise", lambda r: r["train_noise"] or "clean"),
            ("train", lambda r: r["train"]["status"]),
            ("test reward", lambda r: _pm(r["train"], "test_reward_mean", "test_reward_std"))]
    if "evaluate" in s["commands"]:
        cols += [("evaluate", lambda r: r["evaluate"]["status"]),
                 ("reward", lambda r: _pm(r["evaluate"], "reward_mean", "reward_std"))]
    if "verify" in s["commands"]:
        cols += [("verify", lambda r: r["verify"]["status"]),
                 ("mismatches / comparisons", lambda r: f"{r['verify']['mismatches']} / {r['verify']['comparisons']}"
                  if "mismatches" in r["verify"] else "-")]
    if "robustness" in s["commands"]:
        cols.append(("robustness", lambda r: r["robustness"]["status"]))
        for kind in s["robustness_kinds"]:
            cols.append((f"{kind} (mean over levels)",
                         lambda r, k=kind: _num(r["robustness"].get("mean_reward", {}).get(k))))
    return cols


def _pm(d: dict, mean: str, std: str) -> str:
    return "-" if d.get(mean) is None else f"{d[mean]:.2f} ± {d[std]:.2f}"


def markdown(s: dict) -> str:
    cols = _columns(s)
    lines = ["| " + " | ".join(c for c, _ in cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(f(r) for _, f in cols) + " |" for r in s["rows"]]
    bad = [(i, c) for i, c in s["cells"].items() if c["status"] != "ok"]
    if bad:
        lines += ["", "Cells that did not finish:", ""]
        for cell_id, c in bad:
            why = f": {c['message']}" if c.get("message") else ""
            lines.append(f"- `{cell_id}` {c['status']}{why}")
    return "\n".join(lines) + "\n"


def csv_text(s: dict) -> str:
    buf = io.StringIO()
    header = ["task", "config", "T", "seed", "train_noise", "train_status", "test_reward_mean", "test_reward_std"]
    if "evaluate" in s["commands"]:
        header += ["evaluate_status", "reward_mean", "reward_std"]
    if "verify" in s["commands"]:
        header += ["verify_status", "mismatches", "comparisons"]
    if "robustness" in s["commands"]:
        header += ["robustness_status", *(f"robustness_{k}" for k in s["robustness_kinds"])]
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in s["rows"]:
        line = [r["task"], r["config"], r["T"], r["seed"], r["train_noise"], r["train"]["status"],
                r["train"].get("test_reward_mean"), r["train"].get("test_reward_std")]
        if "evaluate" in s["commands"]:
            line += [r["evaluate"]["status"], r["evaluate"].get("reward_mean"), r["evaluate"].get("reward_std")]
        if "verify" in s["commands"]:
            line += [r["verify"]["status"], r["verify"].get("mismatches"), r["verify"].get("comparisons")]
        if "robustness" in s["commands"]:
            line += [r["robustness"]["status"],
                     *(r["robustness"].get("mean_reward", {}).get(k) for k in s["robustness_kinds"])]
        w.writerow(["" if v is None else v for v in line])
    return buf.getvalue()


def summary_files(s: dict) -> dict[str, str]:
    """summary.md, summary.csv and summary.json (the commit file of the set)."""
    return {"summary.md": markdown(s), "summary.csv": csv_text(s),
            "summary.json": json.dumps(s, indent=2, sort_keys=True) + "\n"}


# ----------------------------------------------------------------------------- helpers

def _type(v) -> str:
    return {bool: "a boolean", int: "a number", float: "a number", str: "a string", list: "a list",
            dict: "a table"}.get(type(v), type(v).__name__)


def _shown(v, bare: bool = False) -> str:
    text = v if bare and isinstance(v, str) else repr(v)
    text = text.replace("\n", "\\n").replace("\r", "\\r")
    return text if len(text) <= 60 else text[:60] + "..."


def _first_line(text: str) -> str:
    return text.strip().splitlines()[0] if text.strip() else ""
