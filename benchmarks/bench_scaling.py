"""Cost curves: how instructions per action, flash and stack grow with the hidden width, for
synthetic models of every shipped family on Cortex-M0+ and Cortex-M4F (issue 21, item 3):

    nice -n 10 .venv/bin/python benchmarks/bench_scaling.py [--quick] [--jobs 2]

The models. One random float network per shape -- 8 inputs, hidden widths 16, 32, 64, 128,
256, one or two hidden layers, 4 actions (LunarLander's inputs and actions) -- seeded by its
shape, is made into every family the way training makes them: `snn8` and `snn8-hdc` at
T = 1, 2, 4 by training/convert.py's conversion (8-bit input and weights, per-neuron
thresholds; the readout by convert_readout, the HDC labels by hamming_layer from the last
layer's spikes and the float network's actions on the calibration inputs), `mlp-fp32` as
the float network itself, and `mlp-int8` by training/quantize_int8.quantize calibrated on the
same inputs. The inputs are uniform in [-1, 1] (the issue's CMSIS-NN figures' distribution),
which is also each model's input range. Spike activity like a trained model's: each hidden
neuron's current is scaled to unit spread over the calibration inputs and offset so that the
layer's mean clamp-and-quantize activation at T = 2 is RATE (with a random spread per
neuron); the spike rate each model then has on the measured inputs is recorded.

The measurement is the project's own: `hypersnn-codegen mcu` on each model (its checkpoint
in benchmarks/out/scaling/, not committed), with the closed-loop "trace" inputs of
benchmarks/scaling_env.py's environment (500 observations uniform in [-1, 1], each checked
bit-exact against the reference on the target), -Os. Per action it reports what `mcu`
reports: the mean and maximum over its measurement inputs where `mcu` gives them
(instructions_mean / instructions_max), else the one call of `instructions_per_inference`
(recorded as "single call"); the integer entry (act_q) where the model has one, the float
entry (act) otherwise. Flash is the model's flash less a firmware without it, stack the
deepest entry's.

Writes benchmarks/results/scaling.json (every run, its command, its provenance),
benchmarks/results/scaling.md (the table and, from a least-squares slope of log instructions
on log width per family, depth and T, a sentence on how each grows) and the log-log plots
docs/mcu/scaling-cortex-m4f.png and docs/mcu/scaling-cortex-m0plus.png. --quick runs a small
subset (widths 16 and 32, one hidden layer, T 1 and 2) into benchmarks/out/scaling-quick/
unless --out says otherwise.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = "benchmarks/bench_scaling.py"
sys.path.insert(0, str(ROOT / "benchmarks"))
import scaling_env  # noqa: E402  (registers the environment of the measured inputs)
from provenance import CLI, provenance, show  # noqa: E402

from hypersnn_codegen.configs import CONFIGS  # noqa: E402
from hypersnn_codegen.model.checkpoint import FORMAT, FORMAT_VERSION, build_model, save, validate  # noqa: E402
from hypersnn_codegen.model.layers import InputQuantizer  # noqa: E402
from hypersnn_codegen.model.reference import IntegerModel  # noqa: E402
from hypersnn_codegen.training.convert import convert_hidden, convert_readout, hamming_layer, input_scale  # noqa: E402
from hypersnn_codegen.training.quantize_int8 import int8_checkpoint, quantize  # noqa: E402

ENV = f"benchmarks.scaling_env:{scaling_env.ENV_ID}"
WIDTHS = (16, 32, 64, 128, 256)
DEPTHS = (1, 2)
TIME_STEPS = (1, 2, 4)
FAMILIES = ("snn8", "snn8-hdc", "mlp-int8", "mlp-fp32")
TARGETS = ("cortex-m0plus", "cortex-m4f")
QUICK = {"widths": (16, 32), "depths": (1,), "time_steps": (1, 2)}
RATE = 0.35  # the mean clamp-and-quantize activation each hidden layer is set to, at T = 2
RATE_T = 2
CALIBRATION = 2000  # inputs the activity, the HDC labels and the int8 ranges are fitted on
SEED = 21
OUT = ROOT / "benchmarks" / "out" / "scaling"
RESULTS = ROOT / "benchmarks" / "results"
PLOTS = ROOT / "docs" / "mcu"


# --------------------------------------------------------------------------- the models

def calibration_inputs(seed: int = SEED) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (CALIBRATION, scaling_env.N_INPUTS)).astype(np.float32)


def cq(z: np.ndarray, T: int) -> np.ndarray:
    """The clamp-and-quantize activation a T-step integrate-and-fire neuron computes on the
    current z (in units of its threshold): its spike count over T, clamp(floor(T z), 0, T) / T."""
    return np.clip(np.floor(T * z), 0, T) / T


def float_network(widths: tuple[int, ...], seed: int = SEED) -> list[tuple[np.ndarray, np.ndarray]]:
    """(W, b) float64 of each hidden layer then the output layer, the first acting on the
    observation. Seeded by the shape, so a family's models of one shape share one network."""
    rng = np.random.default_rng([seed, *widths])
    x = calibration_inputs(seed).astype(np.float64)
    layers, a = [], x
    for width in widths:
        w = rng.normal(0, 1, (width, a.shape[1])) / math.sqrt(a.shape[1])
        u = a @ w.T
        mean, spread = u.mean(axis=0), u.std(axis=0) + 1e-12
        offsets = rng.normal(0, 0.3, width)  # neurons of a layer fire at different rates

        def activity(shift: float) -> float:
            return float(cq((u - mean) / spread * 0.5 + shift + offsets, RATE_T).mean())

        lo, hi = -2.0, 2.0  # activity grows with the shift: bisect for RATE
        for _ in range(40):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if activity(mid) < RATE else (lo, mid)
        w = w / spread[:, None] * 0.5
        b = -mean / spread * 0.5 + (lo + hi) / 2 + offsets
        layers.append((w, b))
        a = np.clip(a @ w.T + b, 0, 1)  # the float network's CQ activation feeds the next layer
    w = rng.normal(0, 1, (scaling_env.N_ACTIONS, a.shape[1])) / math.sqrt(a.shape[1])
    layers.append((w, rng.normal(0, 0.1, scaling_env.N_ACTIONS)))
    return layers


def _t32(a):
    import torch
    return torch.as_tensor(np.asarray(a, dtype=np.float32))


def _t64(a):
    import torch
    return torch.as_tensor(np.asarray(a, dtype=np.int64))


def base_checkpoint(net, family: str, T: int) -> dict:
    """The checkpoint fields every family has (model/checkpoint.py's layout), for `family`
    (one of configs.py's names) at T time steps."""
    config = CONFIGS[family]
    hidden = [w.shape[0] for w, _ in net[:-1]]
    m = np.ones(scaling_env.N_INPUTS)
    settings = {"eval_max_steps": 500, "solved_reward": None, "noise_scale": [1.0] * scaling_env.N_INPUTS,
                "noise_levels": {}}  # what commands read of a task that is not a preset
    return {
        "format": FORMAT, "format_version": FORMAT_VERSION, "task": scaling_env.ENV_ID, "config": family,
        "architecture": {"n_inputs": scaling_env.N_INPUTS, "hidden": hidden, "n_actions": scaling_env.N_ACTIONS,
                         "output": config.output},
        "activation": config.activation, "T": T, "input_bits": config.bits, "weight_bits": config.bits,
        "input_range": _t32(m), "input_scale": _t32(input_scale(m, config.bits)),
        "float_params": {"hidden": [{"weight": _t32(w), "bias": _t32(b)} for w, b in net[:-1]],
                         "output": {"weight": _t32(net[-1][0]), "bias": _t32(net[-1][1])}},
        "int_params": None, "hdc": None,
        "metadata": {"task_settings": settings, "synthetic": f"{SCRIPT}: random network, seed {SEED}, "
                                                             f"activity {RATE} at T={RATE_T}"},
    }


def checkpoint(net, family: str, T: int = 1) -> dict:
    """The validated checkpoint of the float network `net` made into `family` (T: spiking only)."""
    config = CONFIGS[family]
    ck = base_checkpoint(net, family, T if config.spiking else 1)
    x = calibration_inputs()
    if family == "mlp-int8":
        source = base_checkpoint(net, config.quantizes, 1)
        validate(source, f"synthetic {config.quantizes}")
        return int8_checkpoint(source, quantize(source, x), dict(source["metadata"]))
    if config.spiking:
        scale = np.asarray(ck["input_scale"].numpy())
        hidden = convert_hidden(net[:-1], scale, T, config.bits, config.bits)
        ck["int_params"] = {"hidden": [{"weight": _t64(l.weight), "bias": _t64(l.bias),
                                        "threshold": _t64(l.threshold)} for l in hidden], "readout": None}
        if config.hdc:
            import torch
            # the last layer's spikes on the calibration inputs (the readout is not used)
            spiking = IntegerModel(InputQuantizer(scale=scale, bits=config.bits), hidden,
                                   convert_readout(net[-1][0], net[-1][1], T, config.bits))
            queries = spiking.trace_batch(x)[f"layer{len(hidden) - 1}_spikes"]
            layer = hamming_layer(queries, float_actions(net, x), scaling_env.N_ACTIONS)
            ck["hdc"] = {"labels": torch.as_tensor(layer.labels, dtype=torch.uint8),
                         "mask": torch.as_tensor(layer.mask, dtype=torch.uint8)}
        else:
            ck["int_params"]["readout"] = _readout(net, T, config.bits)
    validate(ck, f"synthetic {family}")
    return ck


def _readout(net, T: int, bits: int) -> dict:
    ro = convert_readout(net[-1][0], net[-1][1], T, bits)
    return {"weight": _t64(ro.weight), "bias": _t64(ro.bias)}


def float_actions(net, x: np.ndarray) -> np.ndarray:
    """The float (CQ) network's actions: the classes the HDC labels are fitted to, as the
    HDC stage fits them to the teacher's."""
    a = x.astype(np.float64)
    for w, b in net[:-1]:
        a = np.clip(a @ w.T + b, 0, 1)
    return np.argmax(a @ net[-1][0].T + net[-1][1], axis=1)


def spike_rate(model, obs: np.ndarray) -> float | None:
    """The fraction of (hidden neuron, time step) pairs that spiked, over obs; None for an MLP."""
    if not isinstance(model, IntegerModel):
        return None
    tr = model.trace_batch(obs)
    fired = sum(int(np.count_nonzero(tr[f"layer{k}_spikes"])) for k in range(len(model.hidden)))
    total = obs.shape[0] * sum(l.T * l.n_out for l in model.hidden)
    return fired / total


def validated(ck: dict):
    """(the model, its spike rate on the calibration inputs), for a quick look."""
    model = build_model(ck)
    return model, spike_rate(model, calibration_inputs(SEED + 1))


# --------------------------------------------------------------------------- the grid

def model_name(family: str, widths: tuple[int, ...], T: int) -> str:
    """e.g. snn8-hdc-w64x2-T4 (width 64, two hidden layers), mlp-int8-w16x1."""
    shape = f"w{widths[0]}x{len(widths)}"
    return f"{family}-{shape}-T{T}" if CONFIGS[family].spiking else f"{family}-{shape}"


def grid(widths=WIDTHS, depths=DEPTHS, time_steps=TIME_STEPS, families=FAMILIES) -> list[dict]:
    """Every model of the run: {name, family, width, depth, T}, widest first (the longest
    runs start first, so the last ones running in parallel are short)."""
    out = []
    for width in sorted(widths, reverse=True):
        for depth in depths:
            for family in families:
                for T in (time_steps if CONFIGS[family].spiking else (1,)):
                    widths_ = (width,) * depth
                    out.append({"name": model_name(family, widths_, T), "family": family, "width": width,
                                "depth": depth, "T": T})
    return out


def write_models(models: list[dict], where: Path) -> None:
    """Each model's checkpoint into where/NAME.pt, and its spike rate on the inputs `mcu`
    checks and measures (its "trace": the environment's seed-0 episode) into the entry."""
    from hypersnn_codegen.evaluation.on_target import observations

    where.mkdir(parents=True, exist_ok=True)
    nets: dict[tuple, list] = {}
    for m in models:
        shape = (m["width"],) * m["depth"]
        net = nets.setdefault(shape, float_network(shape))
        ck = checkpoint(net, m["family"], m["T"])
        path = where / f"{m['name']}.pt"
        save(ck, path)
        model = build_model(ck)
        obs = observations(model, "trace", env_id=scaling_env.ENV_ID)
        m["checkpoint"] = str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path)
        m["spike_rate"] = spike_rate(model, obs)
        m["spike_rate_first_input"] = spike_rate(model, obs[:1])  # the input a single-call count is of


def firmware_changed(record: dict) -> list[str]:
    """The runs of a record whose firmware today's code writes differently: each model of its
    grid rebuilt (the same seeded checkpoints) and its firmware digest compared with the one
    its mcu result carries (targets.base.Firmware.sources_digest). A record is then the
    current C's figures exactly when this is empty, whatever else moved in the code."""
    import tempfile

    from hypersnn_codegen.codegen.render import default_name
    from hypersnn_codegen.targets.registry import firmware

    from hypersnn_codegen.model.checkpoint import read

    models = grid(record["widths"], record["depths"], record["time_steps"], record["families"])
    changed = []
    with tempfile.TemporaryDirectory(prefix="hsnn-scaling-") as tmp:
        write_models(models, Path(tmp) / "models")  # as the run made them, in the run's order
        for r in record["rows"]:
            if "mcu" not in r or "firmware_sha256" not in r["mcu"]:
                changed += [] if "error" in r else [f"{r['name']} on {r['target']}"]
                continue
            model = build_model(read(str(Path(tmp) / "models" / f"{r['name']}.pt")))
            fw = firmware(model, default_name(r["mcu"]["model"]), r["target"], r["mcu"].get("opt", "-Os"))
            if fw.sources_digest() != r["mcu"]["firmware_sha256"]:
                changed.append(f"{r['name']} on {r['target']}")
    return changed


# --------------------------------------------------------------------------- measuring

def mcu_args(checkpoint: str, targets, json_path: Path) -> list[str]:
    return ["mcu", checkpoint, "--target", ",".join(targets), "--inputs", "trace", "--env", ENV,
            "--json", str(json_path.relative_to(ROOT) if json_path.is_relative_to(ROOT) else json_path), "--quiet"]


def run_mcu_cli(args: list[str]) -> tuple[dict | None, str]:
    """Run `hypersnn-codegen ARGS` from the root; (its JSON, "") or (None, its error line)."""
    json_path = ROOT / args[args.index("--json") + 1]
    json_path.unlink(missing_ok=True)
    r = subprocess.run([*CLI, *args], cwd=ROOT, capture_output=True, text=True, stdin=subprocess.DEVNULL)
    if r.returncode == 0 and json_path.exists():
        return json.loads(json_path.read_text()), ""
    lines = (r.stderr or r.stdout).strip().splitlines()
    return None, (lines[-1] if lines else f"exit {r.returncode}")


def figures(r: dict) -> dict:
    """What the curves use of one mcu result: the entry measured (act_q where the model has
    an integer entry), its instructions per action -- the maximum over mcu's measurement
    inputs where mcu reports it, else its one call -- the mean likewise, flash and stack."""
    entry = "act_q" if "instructions_per_inference_q" in r else "act"
    q = "_q" if entry == "act_q" else ""
    mean, worst = r.get(f"instructions_mean{q}"), r.get(f"instructions_max{q}")
    single = r[f"instructions_per_inference{q}"]
    return {"entry": entry, "instructions_mean": mean, "instructions_max": worst, "instructions_single": single,
            "instructions": worst if worst is not None else single,
            "instructions_kind": "max" if worst is not None else "single call",
            "flash_bytes": r["flash_bytes"], "library_flash_bytes": r["library_flash_bytes"],
            "measured_inputs": r.get("measured_inputs"),  # by kind, where mcu measures over several
            "stack_bytes": r["stack_bytes"], "mismatches": r["mismatches"], "inputs": sum(r["inputs"].values())}


def measure(m: dict, targets, runs_dir: Path) -> list[dict]:
    """The model on every target with one mcu command; a target that fails (a model too
    large for its flash) is run alone, so that the others still give figures."""
    runs_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    args = mcu_args(m["checkpoint"], targets, runs_dir / f"{m['name']}.json")
    record, error = run_mcu_cli(args)
    if record is not None:
        out = [{"target": r["target"], "command": show(args), **figures(r), "mcu": r} for r in record["results"]]
    elif len(targets) > 1:
        out = [row for t in targets for row in measure(m, [t], runs_dir)]
    else:
        out = [{"target": targets[0], "command": show(args), "error": error}]
    print(f"[{time.perf_counter() - t0:6.1f} s] {m['name']}: " + "; ".join(
        f"{row['target']} {row.get('instructions', row.get('error'))}" for row in out[-len(targets):]), flush=True)
    return out


# --------------------------------------------------------------------------- growth

def loglog_slope(x, y) -> float:
    """The least-squares slope of log y on log x: y grows as x to this power."""
    x, y = np.log(np.asarray(x, dtype=np.float64)), np.log(np.asarray(y, dtype=np.float64))
    if len(x) < 2:
        raise ValueError("a slope needs two points")
    return float(np.polyfit(x, y, 1)[0])


def growth_word(slope: float) -> str:
    """How a log-log slope reads: about linear near 1, about quadratic near 2."""
    if slope < 0.8:
        return "slower than linearly"
    if slope < 1.2:
        return "about linearly"
    if slope < 1.8:
        return "between linearly and quadratically"
    if slope < 2.2:
        return "about quadratically"
    return "faster than quadratically"


def curves(rows: list[dict], key: str = "instructions") -> dict[tuple, dict]:
    """{(target, family, depth, T): {"widths", "values", "slope", "end_slope"}} over the rows
    that have `key`; slope: over every width, end_slope: between the two widest."""
    lines: dict[tuple, list] = {}
    for r in rows:
        if r.get(key) is not None:
            lines.setdefault((r["target"], r["family"], r["depth"], r["T"]), []).append((r["width"], r[key]))
    out = {}
    for k, pts in sorted(lines.items()):
        pts.sort()
        w, v = [p[0] for p in pts], [p[1] for p in pts]
        out[k] = {"widths": w, "values": v, "slope": loglog_slope(w, v) if len(w) > 1 else None,
                  "end_slope": loglog_slope(w[-2:], v[-2:]) if len(w) > 1 else None}
    return out


def growth_sentences(rows: list[dict], targets, families, baseline: str = "mlp-int8") -> list[str]:
    """One sentence per target and family, from the fitted slopes of its instruction curves
    (for another family, beside the slope of `baseline` at the same depth)."""
    c = curves(rows)
    everywhere = tuple(sorted({r["width"] for r in rows}))
    out = []
    for target in targets:
        for family in families:
            parts = []
            for depth in sorted({k[2] for k in c if k[:2] == (target, family)}):
                slopes = sorted((k[3], v["slope"]) for k, v in c.items()
                                if k[:3] == (target, family, depth) and v["slope"] is not None)
                if not slopes:
                    continue
                lo, hi = min(s for _, s in slopes), max(s for _, s in slopes)
                span = f"{lo:.2f}" if hi - lo < 0.005 else f"{lo:.2f} to {hi:.2f}"
                over = f" over T = {', '.join(str(t) for t, _ in slopes)}" if CONFIGS[family].spiking else ""
                spans = {tuple(v["widths"]) for k, v in c.items() if k[:3] == (target, family, depth)}
                if spans != {everywhere}:  # a width that did not build (too large for the flash)
                    over += ", widths " + " and ".join(f"{w[0]}-{w[-1]}" for w in sorted(spans))
                base = c.get((target, baseline, depth, 1))
                versus = f", {baseline}'s {base['slope']:.2f}" if (
                    family != baseline and base is not None and base["slope"] is not None) else ""
                layers = "one hidden layer" if depth == 1 else f"{depth} hidden layers"
                parts.append(f"{growth_word((lo + hi) / 2)} with {layers} (log-log slope {span}{over}{versus})")
            if parts:
                out.append(f"On {target}, {family}'s instructions per action grow {'; '.join(parts)}.")
    return out


def marginal_sentences(rows: list[dict], targets, families, baseline: str = "mlp-int8") -> list[str]:
    """Per target and depth, what one more hidden neuron costs between the two widest widths
    every family built at, family by family: the growth that decides whether two curves cross.
    A log-log slope alone does not, since it also counts how small a model's fixed cost is
    (mlp-int8 on the M0+ spends most of a narrow model's instructions on its input and
    requantization: its slope is the lowest while each neuron costs the most)."""
    c = curves(rows)
    out = []
    for target in targets:
        for depth in sorted({k[2] for k in c if k[0] == target}):
            lines = {k: v for k, v in c.items() if k[0] == target and k[2] == depth and k[1] in families}
            # the two widest widths the spiking families and the baseline all built at; a family
            # that did not build at those (too large for the flash) gives its own, named
            core = [set(v["widths"]) for k, v in lines.items() if CONFIGS[k[1]].spiking or k[1] == baseline]
            common = sorted(set.intersection(*core)) if core else []
            if len(common) < 2:
                continue
            a, b = common[-2:]
            cost: dict[str, list[tuple]] = {}
            span_of: dict[str, tuple] = {}
            for (_, family, _, T), v in lines.items():
                at = dict(zip(v["widths"], v["values"]))
                lo, hi = (a, b) if a in at and b in at else tuple(v["widths"][-2:])
                span_of[family] = (lo, hi)
                cost.setdefault(family, []).append((T, (at[hi] - at[lo]) / (hi - lo)))
            parts = []
            for family in families:
                if family not in cost:
                    continue
                vals = [x for _, x in cost[family]]
                span = f"{min(vals):,.0f}" if len(vals) == 1 else f"{min(vals):,.0f}-{max(vals):,.0f}"
                notes = [f"T = {', '.join(str(t) for t, _ in sorted(cost[family]))}"] if CONFIGS[family].spiking else []
                if span_of[family] != (a, b):
                    notes.append(f"widths {span_of[family][0]}-{span_of[family][1]}")
                parts.append(f"{family} {span}" + (f" ({'; '.join(notes)})" if notes else ""))
            verdict = ""
            if baseline in cost:
                base = max(x for _, x in cost[baseline])
                spiking = [f for f in families if f in cost and CONFIGS[f].spiking]
                above = [f for f in spiking if max(x for _, x in cost[f]) > base]
                verdict = (f": every spiking family's below {baseline}'s" if spiking and not above else
                           f": above {baseline}'s: {', '.join(above)}" if above else "")
            layers = "one hidden layer" if depth == 1 else f"{depth} hidden layers"
            out.append(f"On {target} with {layers}, one more hidden neuron between widths {a} and {b} costs "
                       f"(instructions per action) {', '.join(parts)}{verdict}.")
    return out


# --------------------------------------------------------------------------- outputs

STYLE = {"snn8": "tab:blue", "snn8-hdc": "tab:green", "mlp-int8": "tab:red", "mlp-fp32": "tab:gray"}
MARKERS = {1: "o", 2: "s", 4: "^"}


def plot(rows: list[dict], target: str, path: Path) -> None:
    """Instructions per action against hidden width, log-log: one panel per depth, one line
    per family and T."""
    import matplotlib
    import matplotlib.ticker
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = {k: v for k, v in curves(rows).items() if k[0] == target}
    depths = sorted({k[2] for k in c})
    kinds = sorted({r["instructions_kind"] for r in rows if r["target"] == target and "instructions_kind" in r})
    fig, axes = plt.subplots(1, len(depths), figsize=(5.2 * len(depths), 4.4), squeeze=False, sharey=True)
    for ax, depth in zip(axes[0], depths):
        for (_, family, d, T), v in c.items():
            if d != depth:
                continue
            label = f"{family} T={T}" if CONFIGS[family].spiking else family
            ax.plot(v["widths"], v["values"], marker=MARKERS.get(T, "o"), color=STYLE.get(family),
                    linestyle="-" if T == 1 else ("--" if T == 2 else ":"),
                    label=f"{label} (slope {v['slope']:.2f})" if v["slope"] is not None else label)
        ax.set_xscale("log", base=2)
        ticks = sorted({w for v in c.values() for w in v["widths"]})
        ax.set_xticks(ticks, [str(w) for w in ticks])
        ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        ax.set_yscale("log")
        ax.set_xlabel("hidden width (neurons per layer)")
        ax.set_title(f"{'one hidden layer' if depth == 1 else f'{depth} hidden layers'}, 8 inputs, 4 actions")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel(f"instructions per action ({' / '.join(kinds)}), -Os")
    fig.suptitle(f"{target}: synthetic models, integer entry where there is one (QEMU)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _n(v) -> str:
    """A count for the table; a mean to the nearest instruction."""
    return "-" if v is None else f"{v:,.0f}" if isinstance(v, float) else f"{v:,}"


def table(rows: list[dict], target: str, widths) -> list[str]:
    """Markdown: per family, depth and T, the instructions (mean / max where measured) and
    flash / stack at each width, and the fitted slopes."""
    c = curves(rows)
    cf = curves(rows, "flash_bytes")
    by = {(r["family"], r["depth"], r["T"], r["width"]): r for r in rows if r["target"] == target}
    lines = [f"| {target}: model | " + " | ".join(f"width {w}" for w in widths) + " | slope (end) | flash slope |",
             "|---|" + "---|" * (len(widths) + 2)]
    for key in sorted({k[:3] for k in by}, key=lambda k: (FAMILIES.index(k[0]), k[1], k[2])):
        family, depth, T = key
        cells = []
        for w in widths:
            r = by.get((*key, w))
            if r is None:
                cells.append("")
            elif "error" in r:
                cells.append("does not build")
            else:
                count = (f"{_n(r['instructions_mean'])} / {_n(r['instructions_max'])}"
                         if r["instructions_max"] is not None else f"{_n(r['instructions_single'])} (1 call)")
                cells.append(f"{count}; {_n(r['flash_bytes'])} B, stack {r['stack_bytes']} B")
        v, f = c.get((target, *key)), cf.get((target, *key))
        slope = f"{v['slope']:.2f} ({v['end_slope']:.2f})" if v and v["slope"] is not None else "-"
        fslope = f"{f['slope']:.2f}" if f and f["slope"] is not None else "-"
        name = f"{family} T={T}" if CONFIGS[family].spiking else family
        entries = {r["entry"] for w in widths if (r := by.get((*key, w))) and "entry" in r}
        name += f" ({'/'.join(sorted(entries))})" if entries else ""
        lines.append(f"| {name}, {depth} hidden | " + " | ".join(cells) + f" | {slope} | {fslope} |")
    return lines


def short_error(text: str) -> str:
    """An mcu error line without the program's prefix and the build's temporary paths."""
    text = text.removeprefix("hypersnn-codegen: error: ")
    if "/bin/ld: " in text:  # the linker's message, after the compiler's path
        text = text.split(" failed: ")[0] + " failed: " + text.split("/bin/ld: ")[-1]
    return re.sub(r"\S*/tmp/\S+ ", "", text).strip()


def markdown(record: dict) -> str:
    rows, targets, widths = record["rows"], record["targets"], record["widths"]
    rates = {}
    for m in record["models"]:
        if m["spike_rate"] is not None:
            rates.setdefault(m["T"], []).append(m["spike_rate"])
    rate_text = "; ".join(f"T={T}: {100 * min(v):.0f}-{100 * max(v):.0f} %" for T, v in sorted(rates.items()))
    kinds = sorted({r["instructions_kind"] for r in rows if "instructions_kind" in r})
    out = [f"Synthetic models (`{SCRIPT}`{' --quick' if record['quick'] else ''}): 8 inputs uniform in [-1, 1], "
           f"4 actions; each cell is instructions per action on the integer entry where the model has one "
           f"({' and '.join(kinds)}: {'mean / max over mcu' + chr(39) + 's measurement inputs' if 'max' in kinds else 'one call of mcu on the first input'}), "
           "-Os under QEMU; the model's flash; the stack of its deepest entry. "
           f"Spike rate of the hidden neurons on the 500 checked inputs: {rate_text}. "
           f"{record['checked_inputs']:,} inputs checked on the targets, {record['mismatches']} mismatches.",
           ""]
    for target in targets:
        out += table(rows, target, widths) + [""]
    out += [s for s in record["growth"] if "one more hidden neuron" not in s]
    marginal = [s for s in record["growth"] if "one more hidden neuron" in s]
    if marginal:
        out += ["", "A slope also reflects a model's fixed cost: mlp-int8 spends most of a narrow model's "
                "instructions on quantizing its input and requantizing (on the M0+ in soft float), so its "
                "slope is the lowest there while each neuron it adds costs the most. Whether two curves "
                "cross is decided by what one more neuron costs:", ""] + marginal
    failed = [r for r in rows if "error" in r]
    if failed:
        out += ["", "Not built: " + "; ".join(f"{r['name']} on {r['target']} ({short_error(r['error'])})"
                                          for r in failed) + "."]
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="a small subset: widths 16 and 32, one hidden layer, T 1, 2")
    p.add_argument("--widths", default=None, help="comma-separated hidden widths (default 16,32,64,128,256)")
    p.add_argument("--depths", default=None, help="comma-separated hidden layer counts (default 1,2)")
    p.add_argument("--T", default=None, help="comma-separated time steps of the spiking models (default 1,2,4)")
    p.add_argument("--families", default=",".join(FAMILIES))
    p.add_argument("--targets", default=",".join(TARGETS))
    p.add_argument("--jobs", type=int, default=2, help="mcu commands at once (default 2)")
    p.add_argument("--out", default=None, help="the directory of scaling.json, scaling.md and the plots "
                                               "(default: benchmarks/results and docs/mcu; --quick: benchmarks/out/scaling-quick)")
    p.add_argument("--docs-only", action="store_true",
                   help="measure nothing: write scaling.md and the plots again from scaling.json")
    a = p.parse_args(argv)
    ints = lambda text, default: tuple(int(v) for v in text.split(",")) if text else default  # noqa: E731
    q = QUICK if a.quick else {}
    widths = ints(a.widths, q.get("widths", WIDTHS))
    depths = ints(a.depths, q.get("depths", DEPTHS))
    time_steps = ints(a.T, q.get("time_steps", TIME_STEPS))
    families = tuple(a.families.split(","))
    targets = tuple(a.targets.split(","))
    for f in families:
        if f not in FAMILIES:
            p.error(f"--families {f!r}: expected some of {', '.join(FAMILIES)}")
    out = Path(a.out).resolve() if a.out else (OUT.parent / "scaling-quick" if a.quick else None)
    results, plots = (out, out) if out else (RESULTS, PLOTS)
    work = (out / "work") if out else OUT
    if a.docs_only:
        record = json.loads((results / "scaling.json").read_text())
        record["growth"] = (growth_sentences(record["rows"], record["targets"], record["families"])
                            + marginal_sentences(record["rows"], record["targets"], record["families"]))
        write_outputs(record, results, plots)
        return 0
    t0 = time.perf_counter()

    models = grid(widths, depths, time_steps, families)
    write_models(models, work / "models")
    print(f"{len(models)} models written to {work / 'models'} in {time.perf_counter() - t0:.0f} s", flush=True)
    with ThreadPoolExecutor(max(1, a.jobs)) as pool:
        measured = list(pool.map(lambda m: measure(m, targets, work / "runs"), models))
    rows = [{"name": m["name"], "family": m["family"], "width": m["width"], "depth": m["depth"], "T": m["T"],
             "spike_rate": m["spike_rate"], **r} for m, rs in zip(models, measured) for r in rs]
    record = {"quick": a.quick, "widths": list(widths), "depths": list(depths), "time_steps": list(time_steps),
              "families": list(families), "targets": list(targets), "inputs": "uniform in [-1, 1]^8 "
              f"({scaling_env.ENV_ID}, mcu's trace inputs)", "rate_target": {"T": RATE_T, "mean_activation": RATE},
              "seed": SEED, "models": models, "rows": rows,
              "checked_inputs": sum(r.get("inputs", 0) for r in rows),
              "mismatches": sum(r.get("mismatches", 0) for r in rows),
              "slopes": [{"target": k[0], "family": k[1], "depth": k[2], "T": k[3], **v}
                         for k, v in curves(rows).items()],
              "growth": growth_sentences(rows, targets, families) + marginal_sentences(rows, targets, families),
              "wall_time_s": round(time.perf_counter() - t0, 1)}
    record["provenance"] = provenance(sorted({r["command"] for r in rows}), SCRIPT,
                                      tools=("arm-none-eabi-gcc", "qemu-system-arm"))
    results.mkdir(parents=True, exist_ok=True)
    (results / "scaling.json").write_text(json.dumps(record, indent=1) + "\n")
    write_outputs(record, results, plots)
    print(f"{len(rows)} runs in {record['wall_time_s']:.0f} s")
    return 1 if record["mismatches"] else 0


def write_outputs(record: dict, results: Path, plots: Path) -> None:
    """scaling.md and one plot per target, from the record."""
    text = markdown(record)
    (results / "scaling.md").write_text(text)
    for target in record["targets"]:
        plot(record["rows"], target, plots / f"scaling-{target}.png")
    print(text)
    print(f"wrote {results / 'scaling.json'}, {results / 'scaling.md'} and "
          f"{', '.join(str(plots / f'scaling-{t}.png') for t in record['targets'])}")


if __name__ == "__main__":
    sys.exit(main())
