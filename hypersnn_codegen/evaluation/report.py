"""`report`: operation counts, modelled energy and model size of converted models.

Every figure is derived from the layer objects the reference and the code generator use
(`op_counts`, `param_bytes`, `table_bytes` in layers.py), so it describes the C that is
exported. Energy = sum over operation kinds of count x energy per operation, from an
energy table (data, with its source; the default is the paper's 45 nm table). Energies
are computed with exact fractions, so a formula such as 40 x 3.7 + 10 x 0.9 gives 157
exactly, and printed rounded.

Spike rates: "worst" assumes every neuron fires at every step (the paper's conservative
count); "measured" runs evaluation episodes with the reference and uses the activity it
observed (input spikes and membrane resets per inference), reported beside the worst case.

The JSON layout (`--format json`) is documented in docs/energy.md and versioned by
`SCHEMA`.
"""

from __future__ import annotations

import json
from decimal import Decimal, InvalidOperation
from fractions import Fraction
from importlib import resources

import numpy as np

from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.configs import BASELINE
from hypersnn_codegen.envs.problem import classifier_data, default_max_steps, is_classifier, percent_correct
from hypersnn_codegen.fileio import read_regular_file
from hypersnn_codegen.model.checkpoint import build_model, read
from hypersnn_codegen.model.layers import OP_KINDS

SCHEMA = "hypersnn-codegen/report/1"
SPIKE_RATES = ("worst", "measured")
FORMATS = ("md", "json")
DEFAULT_TABLE = "horowitz-45nm.json"

# The energy columns of the paper's per-task tables (Yan, Wang, Tang, Wong, "HyperSNN: A new
# efficient and robust deep learning model for resource constrained control applications":
# CartPole, Acrobot, MountainCar and Lunar Lander, one row per configuration), character for
# character as printed, one cell per layer column. Every figure we quote as the paper's is
# derived from these strings, so a paper figure is never our own count in disguise (the
# CartPole MLP's output cell is printed "75pJ", though 2 x 0.9 + 20 x 3.7 = 75.8).
PAPER_ENERGY_PRINTED = {
    "CartPole-v1": {"mlp-fp32": ("157pJ", "75pJ"), "snn32": ("139.8pJ", "2.2pJ"),
                    "snn8": ("23.1pJ", "0.66pJ"), "snn32-hdc": ("139.8pJ", "2.43fJ"),
                    "snn8-hdc": ("23.1pJ", "2.43fJ")},
    "Acrobot-v1": {"mlp-fp32": ("1478.4pJ", "713.1pJ"), "snn32": ("1219pJ", "19.5pJ"),
                   "snn8": ("100.92pJ", "5.85pJ"), "snn32-hdc": ("1219pJ", "0.148pJ"),
                   "snn8-hdc": ("100.92pJ", "0.148pJ")},
    "MountainCar-v0": {"mlp-fp32": ("199.2pJ", "2152.8pJ", "269.1pJ"), "snn32": ("158.6pJ", "60pJ", "7.5pJ"),
                       "snn8": ("17.72pJ", "18pJ", "2.25pJ"), "snn32-hdc": ("158.6pJ", "60pJ", "0.0462pJ"),
                       "snn8-hdc": ("17.72pJ", "18pJ", "0.0462pJ")},
    "LunarLander-v3": {"mlp-fp32": ("1.952J", "15.212J", "950.8pJ"), "snn32-T2": ("1.629J", "0.8384J", "52.4pJ"),
                       "snn8-T2": ("0.1358J", "0.256J", "15.72pJ"), "snn32-T4": ("1.6424J", "1.6832J", "105.2pJ"),
                       "snn8-T4": ("0.1397J", "0.5184J", "31.56pJ")},
}
# The paper's text for each task's headline configuration, as printed: its energy, the
# MLP's where the text gives it, and the ratio (its abstract: "1.36% to 9.96%").
PAPER_HEADLINE_PRINTED = {
    "CartPole-v1": {"energy": "23.10243 pJ", "ratio": "9.96%"},
    "Acrobot-v1": {"energy": "101.07 pJ", "ratio": "4.61%"},
    "MountainCar-v0": {"energy": "35.7662 pJ", "ratio": "1.36%"},
    "LunarLander-v3": {"energy": "0.6897 J", "mlp_energy": "18.1148 J", "ratio": "3.8%"},
}
_PRINTED_UNITS_PJ = {"fJ": Fraction(1, 1000), "pJ": Fraction(1),
                     "J": Fraction(1000)}  # LunarLander's "J" is nJ: its layers sum with "950.8pJ" to "18.1148 J"


def printed_pj(cell: str) -> Fraction:
    """A printed energy cell ("2.43fJ", "157pJ", LunarLander's "1.952J") in pJ, exactly."""
    for unit in ("fJ", "pJ", "J"):
        if cell.endswith(unit):
            return Fraction(cell[:-len(unit)]) * _PRINTED_UNITS_PJ[unit]
    raise ValueError(cell)


# The sum of each row's printed layer columns, in pJ (the paper prints no total column).
PAPER_TOTAL_PJ = {task: {cfg: sum((printed_pj(c) for c in cells), Fraction(0)) for cfg, cells in rows.items()}
                  for task, rows in PAPER_ENERGY_PRINTED.items()}
# The paper's table of network structures: "Total Model Size (KB)" of its HyperSNN networks.
PAPER_SIZE_KB = {"CartPole-v1": 0.051, "Acrobot-v1": 0.461, "MountainCar-v0": 0.047, "LunarLander-v3": 4.88}
# The configuration the paper's text quotes for each task (its headline).
PAPER_HEADLINE = {"CartPole-v1": "snn8-hdc", "Acrobot-v1": "snn8-hdc", "MountainCar-v0": "snn8-hdc",
                  "LunarLander-v3": "snn8-T4"}


# ----------------------------------------------------------------------------- energy table

def _exact(value, field: str, where: str) -> Fraction:
    if isinstance(value, bool) or not isinstance(value, (int, float, Decimal)):
        raise HypersnnError(f"{where}: '{field}' must be a number, got {type(value).__name__}")
    try:
        f = Fraction(value) if not isinstance(value, float) else Fraction(Decimal(repr(value)))
    except (InvalidOperation, ValueError, OverflowError):
        raise HypersnnError(f"{where}: '{field}' must be a finite number") from None
    if f < 0:
        raise HypersnnError(f"{where}: '{field}' must be >= 0, got {float(f)}")
    return f


def parse_energy_table(obj, where: str) -> dict:
    """{name, source, energy_pj: {kind: Fraction}} from a JSON object; one error per problem."""
    if not isinstance(obj, dict):
        raise HypersnnError(f"{where}: an energy table is a JSON object with 'source' and 'energy_pj'")
    for key in ("source", "energy_pj"):
        if key not in obj:
            raise HypersnnError(f"{where}: missing field '{key}'")
    if not isinstance(obj["source"], str) or not obj["source"].strip():
        raise HypersnnError(f"{where}: 'source' must say where the figures come from")
    pj = obj["energy_pj"]
    if not isinstance(pj, dict):
        raise HypersnnError(f"{where}: 'energy_pj' must map operation kinds to pJ")
    unknown = sorted(set(pj) - set(OP_KINDS))
    if unknown:
        raise HypersnnError(f"{where}: unknown operation kind 'energy_pj.{unknown[0]}' "
                            f"(expected {', '.join(OP_KINDS)})")
    missing = [k for k in OP_KINDS if k not in pj]
    if missing:
        raise HypersnnError(f"{where}: missing field 'energy_pj.{missing[0]}'")
    return {"name": str(obj.get("name", where)), "source": obj["source"],
            "energy_pj": {k: _exact(pj[k], f"energy_pj.{k}", where) for k in OP_KINDS}}


ENERGY_TABLE_MAX_BYTES = 1 << 20  # a table is a few hundred bytes


def load_energy_table(path: str | None = None) -> dict:
    if path is None:
        text = resources.files("hypersnn_codegen").joinpath("energy", DEFAULT_TABLE).read_text()
        where = f"built-in energy table {DEFAULT_TABLE}"
    else:
        where = str(path)
        try:
            text = read_regular_file(path, ENERGY_TABLE_MAX_BYTES, "energy table").decode("utf-8")
        except UnicodeDecodeError:
            raise HypersnnError(f"{where}: cannot read the energy table (not UTF-8 text)") from None

    def no_constants(name):
        raise ValueError(f"{name} is not a number")

    try:
        obj = json.loads(text, parse_float=Decimal, parse_constant=no_constants)
    except (json.JSONDecodeError, ValueError) as e:
        raise HypersnnError(f"{where}: not valid JSON ({str(e).splitlines()[0][:100]})") from None
    except RecursionError:  # "[[[[...]]]]" deeper than the parser's stack: no table nests at all
        raise HypersnnError(f"{where}: not an energy table (JSON nested too deeply)") from None
    return parse_energy_table(obj, where)


def energy_pj(ops: dict, table: dict) -> Fraction:
    return sum((Fraction(ops[k]) * table["energy_pj"][k] for k in OP_KINDS), Fraction(0))


# ----------------------------------------------------------------------------- per model

def _layer_name(layer) -> str:
    return layer.label()


def _groups(model) -> list[str]:
    """The paper's table columns: input layer (with the input scaling), intermediate, output."""
    layers = model.layers
    first = next((k for k, layer in enumerate(layers) if not layer.prepares_input), 0)
    return ["input" if k <= first else "output" if k == len(layers) - 1 else "intermediate"
            for k in range(len(layers))]


def _input_spike_rate(layer, activity: dict):
    return layer.input_spike_rate(activity)


def structure(model) -> str:
    """Table 5's 'model structure': Fc(in, out) per layer, HDC(kept of D)."""
    return ", ".join(part for part in (layer.structure() for layer in model.layers) if part is not None)


def _activity_meter(model):
    """(policy, mean activity so far): the policy acts like the reference and tallies each
    layer's activity per inference."""
    totals = [dict() for _ in model.layers]
    count = [0]

    def policy(obs):
        tr = model.trace_batch(obs)
        n = obs.shape[0]
        for total, act in zip(totals, model.activity(tr)):
            for k, v in act.items():
                total[k] = total.get(k, 0.0) + v * n
        count[0] += n
        return tr["action"]

    return policy, lambda: [{k: v / max(count[0], 1) for k, v in t.items()} for t in totals]


def measure_activity(model, env_id: str, episodes: int, seed: int, max_steps: int) -> tuple[list[dict], dict]:
    """Mean activity per inference over `episodes` reference episodes, and their rewards."""
    from hypersnn_codegen.envs.rollout import run_episodes

    policy, activity = _activity_meter(model)
    rewards, steps = run_episodes(policy, env_id, episodes, seed, max_steps)
    return activity(), {"mean": float(rewards.mean()), "std": float(rewards.std()), "episodes": episodes,
                        "seed": seed, "max_steps": max_steps, "inferences": int(steps)}


def measure_classifier_activity(model, ds) -> tuple[list[dict], dict]:
    """Mean activity per inference over a classifier's test set, and its accuracy there."""
    policy, activity = _activity_meter(model)
    predicted = np.concatenate([policy(ds.x_test[i:i + 4096]) for i in range(0, len(ds.y_test), 4096)])
    return activity(), {"accuracy": percent_correct(ds.y_test, predicted), "samples": int(len(ds.y_test)),
                        "inferences": int(len(ds.y_test))}


def model_cost(model, table: dict, activity: list[dict] | None = None) -> dict:
    """The cost of one inference, layer by layer. activity None: worst case."""
    layers = []
    groups = _groups(model)
    for i, layer in enumerate(model.layers):
        worst = layer.worst_activity()
        act = worst if activity is None else activity[i]
        ops, worst_ops = layer.op_counts(act), layer.op_counts(worst)
        rate = _input_spike_rate(layer, act)
        layers.append({
            "index": i, "layer": _layer_name(layer), "group": groups[i],
            "ops": {k: float(v) for k, v in ops.items()},
            "energy_pj": float(energy_pj(ops, table)),
            "worst_ops": {k: float(v) for k, v in worst_ops.items()},
            "worst_energy_pj": float(energy_pj(worst_ops, table)),
            "input_spike_rate": None if rate is None else float(rate),
            "activity": {k: float(v) for k, v in act.items()},
            "param_bytes": layer.param_bytes, "table_bytes": layer.table_bytes,
            "_energy": energy_pj(ops, table), "_worst": energy_pj(worst_ops, table),
        })
    total = sum((l["_energy"] for l in layers), Fraction(0))
    worst_total = sum((l["_worst"] for l in layers), Fraction(0))
    return {"layers": layers, "total_energy_pj": float(total), "worst_total_energy_pj": float(worst_total),
            "param_bytes": sum(l["param_bytes"] for l in layers),
            "table_bytes": sum(l["table_bytes"] for l in layers),
            "_total": total, "_worst_total": worst_total}


def config_label(ck: dict) -> str:
    """The configuration as the paper's table rows name it: with its time steps when there
    are more than one (the paper's LunarLander rows differ by T)."""
    return f"{ck['config']}-T{ck['T']}" if ck["T"] > 1 else ck["config"]


def report(paths: list[str], spike_rate: str = "worst", episodes: int = 100, seed: int = 0,
           max_steps: int | None = None, energy_table: str | None = None) -> dict:
    if spike_rate not in SPIKE_RATES:
        raise HypersnnError(f"--spike-rate {spike_rate!r}: expected one of {', '.join(SPIKE_RATES)}")
    if episodes < 1:
        raise HypersnnError(f"--episodes {episodes}: expected >= 1")
    table = load_energy_table(energy_table)
    models = []
    for path in paths:
        ck = read(path)
        model = build_model(ck)
        entry = {"path": str(path), "task": ck["task"], "config": ck["config"], "T": ck["T"],
                 "label": config_label(ck), "structure": structure(model), "spike_rate": spike_rate}
        activity = None
        meta = ck.get("metadata", {})
        if is_classifier(ck["task"]):
            if spike_rate == "measured":
                activity, acc = measure_classifier_activity(model, classifier_data(ck, where=str(path)))
                entry["accuracy"] = dict(acc, source="measured by this report on the test set (reference)")
            elif "test_accuracy" in meta:
                entry["accuracy"] = {"accuracy": meta["test_accuracy"], "samples": meta.get("test_samples"),
                                     "source": "checkpoint metadata (train-classifier's test set)"}
        elif spike_rate == "measured":
            cap = default_max_steps(ck["task"], ck["metadata"]) if max_steps is None else max_steps
            activity, reward = measure_activity(model, ck["task"], episodes, seed, cap)
            entry["reward"] = dict(reward, source="measured by this report (reference)")
        else:
            if "eval_reward_mean" in meta:
                entry["reward"] = {"mean": meta["eval_reward_mean"], "std": meta.get("eval_reward_std"),
                                   "episodes": meta.get("eval_episodes"), "seed": meta.get("eval_seed"),
                                   "max_steps": meta.get("eval_max_steps"),
                                   "source": "checkpoint metadata (train's test episodes)"}
        entry.update(model_cost(model, table, activity))
        paper = PAPER_TOTAL_PJ.get(ck["task"], {}).get(entry["label"])
        entry["paper_total_energy_pj"] = None if paper is None else float(paper)
        printed = PAPER_ENERGY_PRINTED.get(ck["task"], {}).get(entry["label"])
        entry["paper_energy_printed"] = None if printed is None else list(printed)  # as JSON reads it back
        models.append(entry)
    # energy relative to the mlp-fp32 model of the same task, when one is in the list
    for m in models:
        base = next((b for b in models if b["task"] == m["task"] and b["config"] == BASELINE), None)
        m["baseline"] = None if base is None else base["path"]
        m["energy_vs_baseline"] = None if base is None else float(m["_total"] / base["_total"])
        m["worst_energy_vs_baseline"] = None if base is None else float(m["_worst_total"] / base["_worst_total"])
    out = {"schema": SCHEMA, "spike_rate": spike_rate,
           "energy_table": {"name": table["name"], "source": table["source"],
                            "energy_pj": {k: float(v) for k, v in table["energy_pj"].items()}},
           "models": models}
    if spike_rate == "measured":
        out["measurement"] = {"episodes": episodes, "seed": seed, "max_steps": max_steps}
    return out


def public(result: dict) -> dict:
    """The result without the exact-fraction helper fields (what --format json writes)."""
    def strip(d):
        if isinstance(d, dict):
            return {k: strip(v) for k, v in d.items() if not k.startswith("_")}
        if isinstance(d, list):
            return [strip(v) for v in d]
        return d
    return strip(result)


# ----------------------------------------------------------------------------- markdown

def fmt_pj(v: float) -> str:
    """pJ with enough digits to show fJ-scale XOR costs, no float noise."""
    if v == 0:
        return "0"
    if abs(v) >= 1000:
        return f"{v / 1000:.4g} nJ"
    if abs(v) < 0.01:
        return f"{v * 1000:.3g} fJ"
    return f"{v:.6g} pJ"


def exact_pj(v: Fraction) -> str:
    """A paper figure in pJ with every digit it has (the printed cells are short decimals)."""
    text = f"{Decimal(v.numerator) / Decimal(v.denominator):f}"
    return (text.rstrip("0").rstrip(".") if "." in text else text) + " pJ"


def _num(v: float) -> str:
    if v == int(v):
        return str(int(v))
    return f"{v:.1f}"


_DISPLAY_ORDER = ("int8", "int32", "fp32", "xor")  # as the paper writes "40+4": integer, then FP32


def _sum_kinds(ops: dict, suffix: str) -> str:
    kinds = sorted((k for k in OP_KINDS if k.endswith(suffix)), key=lambda k: _DISPLAY_ORDER.index(k.split("_")[0]))
    parts = [_num(ops[k]) for k in kinds if ops[k]]
    return "+".join(parts) if parts else "0"


def layer_table(m: dict) -> str:
    kinds = [k for k in OP_KINDS if any(l["ops"][k] for l in m["layers"])]
    head = ["layer", *[k.replace("_", " ") for k in kinds], "input spike rate", "energy"]
    if m["spike_rate"] == "measured":
        head.append("worst-case energy")
    head += ["param bytes", "C table bytes"]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for l in m["layers"]:
        r = l["input_spike_rate"]
        cells = [l["layer"], *[_num(l["ops"][k]) for k in kinds], "-" if r is None else f"{r:.3f}",
                 fmt_pj(l["energy_pj"])]
        if m["spike_rate"] == "measured":
            cells.append(fmt_pj(l["worst_energy_pj"]))
        cells += [str(l["param_bytes"]), str(l["table_bytes"])]
        rows.append("| " + " | ".join(cells) + " |")
    total = ["**total**", *[_num(sum(l["ops"][k] for l in m["layers"])) for k in kinds], "",
             f"**{fmt_pj(m['total_energy_pj'])}**"]
    if m["spike_rate"] == "measured":
        total.append(fmt_pj(m["worst_total_energy_pj"]))
    total += [str(m["param_bytes"]), str(m["table_bytes"])]
    rows.append("| " + " | ".join(total) + " |")
    return "\n".join(rows)


def comparison_table(models: list[dict]) -> str:
    """The layout of the paper's Tables 1-4: per group adds, mults, XOR, energy."""
    groups = ("input", "intermediate", "output")
    head = ["configuration"]
    for g in groups:
        head += [f"{g} adds", f"{g} mults", f"{g} XOR", f"{g} energy"]
    measured = any(m["spike_rate"] == "measured" for m in models)
    classifiers = any("accuracy" in m for m in models)
    head += ["total", "worst case" if measured else "", "% of mlp-fp32", "paper total",
             "accuracy" if classifiers else "reward"]
    head = [h for h in head if h]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m in models:
        cells = [m["label"]]
        for g in groups:
            ls = [l for l in m["layers"] if l["group"] == g]
            if not ls:
                cells += ["-"] * 4
                continue
            ops = {k: sum(l["ops"][k] for l in ls) for k in OP_KINDS}
            cells += [_sum_kinds(ops, "_add"), _sum_kinds(ops, "_mult"), _num(ops["xor"]),
                      fmt_pj(sum(l["energy_pj"] for l in ls))]
        cells.append(f"**{fmt_pj(m['total_energy_pj'])}**")
        if measured:
            cells.append(fmt_pj(m["worst_total_energy_pj"]))
        ratio = m["energy_vs_baseline"]
        cells.append("-" if ratio is None else f"{100 * ratio:.2f}%")
        paper = PAPER_TOTAL_PJ.get(m["task"], {}).get(m["label"])
        cells.append("-" if paper is None else exact_pj(paper))
        rw, acc = m.get("reward"), m.get("accuracy")
        cells.append(f"{acc['accuracy']:.2f}%" if acc else "-" if not rw else f"{rw['mean']:.2f}")
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def size_table(models: list[dict]) -> str:
    rows = ["| task | configuration | structure | param bytes | KB (1024 B) | paper (Table 5) | C table bytes |",
            "|---|---|---|---|---|---|---|"]
    for m in models:
        # Table 5 gives the size of the paper's HyperSNN network only (its headline configuration)
        paper = PAPER_SIZE_KB.get(m["task"]) if m["label"] == PAPER_HEADLINE.get(m["task"]) else None
        rows.append(f"| {m['task']} | {m['label']} | {m['structure']} | {m['param_bytes']} | "
                    f"{m['param_bytes'] / 1024:.3f} | {'-' if paper is None else f'{paper} KB'} | "
                    f"{m['table_bytes']} |")
    return "\n".join(rows)


def markdown(result: dict, details: bool = True) -> str:
    out = []
    rate = result["spike_rate"]
    where = ""
    if rate == "measured":
        if not all("accuracy" in m for m in result["models"]):
            where = f"{result['measurement']['episodes']} episodes from seed {result['measurement']['seed']}"
        if any("accuracy" in m for m in result["models"]):
            where += ("; " if where else "") + "classifiers: every sample of their test set"
    out.append(f"Energy table: {result['energy_table']['name']}. Spike rate: {rate}"
               + (f" ({where})" if rate == "measured" else " (every neuron fires at every step)") + ".")
    if details:
        for m in result["models"]:
            out += ["", f"### {m['path']} ({m['task']}, {m['label']}, T={m['T']})", "", layer_table(m)]
    tasks = list(dict.fromkeys(m["task"] for m in result["models"]))
    for task in tasks:
        ms = [m for m in result["models"] if m["task"] == task]
        out += ["", f"### {task}: energy per action", "", comparison_table(ms)]
    out += ["", "### Model size (Table 5)", "", size_table(result["models"])]
    return "\n".join(out) + "\n"
