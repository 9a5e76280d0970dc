"""The `mcu` command's logic: one model checked and measured on one target.

The check compares the firmware's trace and actions with the Python reference on closed-loop
("trace"), random and edge inputs; the measurements are the instructions (or AVR cycles) of
one call per measurement input (MEASURE_INPUTS: their mean and maximum), the stack, and the
flash and static RAM the model adds (targets.base.Firmware).
"""

from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from hypersnn_codegen.codegen.render import default_name
from hypersnn_codegen.envs.problem import classifier_data, is_classifier
from hypersnn_codegen.envs.rollout import run_episodes
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.limits import MEASURE_INPUTS
from hypersnn_codegen.evaluation.verify import edge_observations, random_observations
from hypersnn_codegen.model.checkpoint import build_model, read
from hypersnn_codegen.targets.registry import check_tools, firmware

INPUT_KINDS = ("trace", "random", "edge")


def parse_list(option: str, text: str, allowed) -> list[str]:
    """A comma-separated --target or --inputs: at least one name, each one allowed, none
    empty ("a,,b" is a typo, not two names) and none twice."""
    names = [part.strip() for part in text.split(",")]
    if names == [""]:
        raise HypersnnError(f"{option} is empty: expected one or more of {', '.join(allowed)}")
    seen: set[str] = set()
    for name in names:
        if not name:
            raise HypersnnError(f"{option} {text!r}: an empty name between commas")
        if name not in allowed:
            raise HypersnnError(f"{option} {name!r}: expected one of {', '.join(allowed)}")
        if name in seen:
            raise HypersnnError(f"{option} {text!r}: {name} given twice")
        seen.add(name)
    return names


def observations(model, kind: str, episodes_steps: int = 500, random_count: int = 10_000, seed: int = 0,
                 env_id: str | None = None, samples: np.ndarray | None = None) -> np.ndarray:
    """The inputs of one check: "trace" `episodes_steps` closed-loop observations of the
    reference from consecutive episodes (a classifier: the first of `samples`, its test
    set), "random", or "edge"."""
    if kind == "random":
        return random_observations(model, np.random.default_rng(seed), random_count)
    if kind == "edge":
        return edge_observations(model, np.random.default_rng(seed))
    if kind == "trace" and samples is not None:
        return np.ascontiguousarray(samples[:episodes_steps], dtype=np.float32)
    if kind == "trace":
        # closed-loop observations: the seed's episode (evaluate's), continued with the
        # episodes of seed + 1, seed + 2, ... until there are episodes_steps of them (a good
        # Acrobot or MountainCar policy ends its episode within about 100 steps)
        seen: list[np.ndarray] = []
        k = 0
        while sum(len(o) for o in seen) < episodes_steps:
            run_episodes(model.act_batch, env_id, 1, seed + k, episodes_steps, on_step=lambda o, a: seen.append(o))
            k += 1
        return np.concatenate(seen)[:episodes_steps]
    raise HypersnnError(f"--inputs {kind!r}: expected trace, random or edge")


# The inputs each entry's instructions (AVR: cycles) are measured on, one call each: the start
# of the closed-loop trace (a classifier: of its test set), random observations and edge rows.
# 64 calls in one emulator run keep a shipped spiking model at a few seconds per target on
# Cortex-M (LunarLander snn8 T=4: about 1.5 million instructions per entry).


def _range_limits(model) -> np.ndarray:
    """Each input's range limit m (what the quantizer maps to its largest step)."""
    if "input_range" in model.info:
        return np.asarray(model.info["input_range"], dtype=np.float32)
    return (model.quantizer.qmax / model.quantizer.scale).astype(np.float32)


def measurement_inputs(model, counts: dict[str, int] = MEASURE_INPUTS, seed: int = 0, env_id: str | None = None,
                       samples: np.ndarray | None = None, edge: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The observations the entries are measured on, by kind: "trace" the first of the
    closed-loop observations (observations(..., "trace")), "random" random observations
    (seeded apart from the check's), "edge" every input at once at +-m, 0, NaN, +-inf and
    +-10 m (m: its range limit), then the check's mixed edge rows (each input a different
    edge value). edge: the check's edge observations, if already made."""
    out = {}
    if counts.get("trace"):
        out["trace"] = observations(model, "trace", episodes_steps=counts["trace"], seed=seed, env_id=env_id,
                                    samples=samples)
    if counts.get("random"):
        out["random"] = random_observations(model, np.random.default_rng([seed, 1]), counts["random"])
    if counts.get("edge"):
        m = _range_limits(model)
        corners = np.stack([v * np.ones_like(m) if np.isscalar(v) else v
                            for v in (m, -m, 0.0, np.nan, np.inf, -np.inf, 10 * m, -10 * m)]).astype(np.float32)
        mixed = edge if edge is not None else edge_observations(model, np.random.default_rng(seed))
        out["edge"] = np.concatenate([corners, mixed[len(mixed) - max(0, counts["edge"] - len(corners)):]])[
            :counts["edge"]]
    return out


def summarize_calls(counts: list[int], kinds: list[tuple[str, int]], obs: np.ndarray) -> dict:
    """mean and max of the calls' counts, and the input that gave the max (the first such):
    its kind, its index among that kind's measurement inputs, and its float32 bit patterns
    (JSON has no NaN or infinity, and the bits are exact)."""
    k = int(np.argmax(counts))
    kind, index = kinds[k]
    bits = np.asarray(obs[k], dtype=np.float32).view(np.uint32)
    return {"mean": round(float(np.mean(counts)), 2), "max": int(counts[k]),
            "max_input": {"kind": kind, "index": index, "observation_bits": [f"0x{int(b):08x}" for b in bits]}}


def observation_from_bits(bits: list[str]) -> np.ndarray:
    """[1, inputs] float32: a max_input's observation_bits as the observation."""
    return np.array([[int(b, 16) for b in bits]], dtype=np.uint32).view(np.float32)


def run_mcu(path: str, target: str, inputs: list[str], opt: str = "-Os", random_count: int = 10_000,
            seed: int = 0, progress: bool = False, keep: Path | None = None,
            measure: dict[str, int] = MEASURE_INPUTS, defines: list[str] | tuple = ()) -> dict:
    """Check and measure one model on one target. progress: a bar on stderr over the
    firmware builds and emulator runs; keep: the directory to keep the builds in
    (Firmware's keep); measure: how many measurement inputs of each kind
    (measurement_inputs; at least one "trace"); defines: preprocessor definitions for every
    build (another form of the header), recorded in the result.

    Per action, `unit` says what is counted: "instructions" on Cortex-M, "cycles" on AVR.
    For the float entry act: <unit>_per_inference is one call on the first closed-loop
    observation (a classifier's: its first test sample), <unit>_mean and <unit>_max are
    over every measurement input, <unit>_max_input says which gave the max; an integer
    model's act_q entry has the same with the suffix _q. stack_bytes_act / stack_bytes_q
    are the most any measured call of the entry used, stack_bytes the larger."""
    if not measure.get("trace"):
        raise HypersnnError("the measurement inputs need at least one trace observation (the first is "
                            "<unit>_per_inference's)")
    check_tools(target)
    ck = read(path)
    model = build_model(ck)
    # a classifier's "trace" is the start of its test set (there is no episode to run)
    samples = classifier_data(ck, where=str(path)).x_test if is_classifier(ck["task"]) else None
    fw = firmware(model, default_name(path), target, opt, keep=keep)
    fw.defines = tuple(defines)
    t0 = time.perf_counter()
    result = {"model": str(path), "target": target, "opt": opt, "config": ck["config"], "task": ck["task"],
              "firmware_sha256": fw.sources_digest()}
    if defines:
        result["defines"] = list(defines)
    obs = {kind: observations(model, kind, random_count=random_count, seed=seed, env_id=ck["task"], samples=samples)
           for kind in inputs}
    timed = measurement_inputs(model, measure, seed=seed, env_id=ck["task"], samples=samples, edge=obs.get("edge"))
    timed_obs = np.concatenate(list(timed.values()))
    kinds = [(kind, k) for kind, o in timed.items() for k in range(len(o))]
    integer = model.integer_entry
    unit = fw.unit  # instructions on Cortex-M; AVR: CPU cycles, with a calibration build per call
    entries = ["act", "act_q"] if integer else ["act"]
    builds = (sum(fw.batches(len(o)) for o in obs.values()) + 2  # + 2 size builds
              + len(entries) * fw.builds_per_measure * fw.batches(len(timed_obs)))
    with tqdm(total=builds, desc=f"{Path(path).name} on {target}", unit="build", disable=not progress,
              leave=False, dynamic_ncols=True, file=sys.stderr) as bar:
        checks = {kind: fw.check(o, label=f"check-{kind}", on_batch=lambda: bar.update(1)) for kind, o in obs.items()}
        result["inputs"] = {k: v["inputs"] for k, v in checks.items()}
        result["mismatches"] = sum(v["mismatches"] for v in checks.values())
        result["mismatched_fields"] = sorted({f for v in checks.values() for f in v["fields"]})
        bar.set_postfix_str("flash and RAM")
        result.update(fw.sizes(timed["trace"][:1]))
        bar.update(2)
        bar.set_postfix_str(unit)
        result["unit"] = unit
        result["measured_inputs"] = {kind: int(len(o)) for kind, o in timed.items()}
        want = [int(a) for a in model.act_batch(timed_obs)]
        for entry in entries:
            calls = fw.calls(timed_obs, entry)
            bar.update(fw.builds_per_measure * fw.batches(len(timed_obs)))
            if calls["actions"] != want:
                raise HypersnnError(f"{target}: the measured calls of {entry} returned other actions than the "
                                    "reference (the check compares the same entries: a harness fault)")
            suffix = "_q" if entry == "act_q" else ""
            summary = summarize_calls(calls["counts"], kinds, timed_obs)
            result[f"{unit}_per_inference{suffix}"] = calls["counts"][0]
            result[f"{unit}_mean{suffix}"] = summary["mean"]
            result[f"{unit}_max{suffix}"] = summary["max"]
            result[f"{unit}_max_input{suffix}"] = summary["max_input"]
            result["stack_bytes_act" if entry == "act" else "stack_bytes_q"] = max(calls["stack_bytes"])
        result["stack_bytes"] = max(result["stack_bytes_act"], result.get("stack_bytes_q", 0))
    if keep is not None:
        result["kept"] = {"dir": str(keep), "builds": sorted(fw.kept)}
    result["wall_time_s"] = round(time.perf_counter() - t0, 2)
    return result


def per_action(result: dict, entry: str = "act", stat: str = "per_inference") -> float | None:
    """One result's count per action of the entry ("act" or "act_q"), in result["unit"]:
    stat "per_inference" (one call on the first closed-loop observation), "mean" or "max"
    (over the measurement inputs; None in results written before they were measured). Also
    from results written before the AVR count had its own key (it was under
    instructions_per_inference whatever the unit)."""
    suffix = "_q" if entry == "act_q" else ""
    return result.get(f"{result.get('unit', 'instructions')}_{stat}{suffix}",
                      result.get(f"instructions_{stat}{suffix}"))


KEEP_MARK = ".hypersnn-mcu-keep"  # marks a directory `mcu --keep` made, which a later run may replace


def prepare_keep(where: Path) -> None:
    """An empty directory for one run's kept builds: made, or emptied if an earlier
    `mcu --keep` made it; anything else there is the user's and is refused."""
    if where.is_symlink() or (where.exists() and not where.is_dir()):
        raise HypersnnError(f"--keep: {where} exists and is not a directory")
    if where.exists() and any(where.iterdir()):
        if not (where / KEEP_MARK).is_file():
            raise HypersnnError(f"--keep: {where} is not empty and was not made by mcu --keep; "
                                "give another directory")
        shutil.rmtree(where)
    where.mkdir(parents=True, exist_ok=True)
    (where / KEEP_MARK).write_text("made by hypersnn-codegen mcu --keep; a later run replaces this directory\n")
