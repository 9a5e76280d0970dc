"""Verification: the exported C, compiled on the host (backends.host_c), against the Python
reference.

The C is compiled with gcc (-std=c99 -O2 -Wall -Wextra -Wpedantic -Werror) into a shared
library with a small batch shim and loaded through cffi. In the closed loop the C chooses
every action; at every step its action entries and its whole trace are compared with the
reference. Then both see random and edge-value observations. Equal means equal integers.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np
from tqdm.auto import tqdm

from hypersnn_codegen.backends.host_c import SANITIZE_FLAGS, CompiledModel, sanitizer_loaded
from hypersnn_codegen.backends.trace import as_integers, flatten
from hypersnn_codegen.codegen.render import default_name
from hypersnn_codegen.envs.problem import classifier_data, default_max_steps, is_classifier, percent_correct
from hypersnn_codegen.envs.rollout import run_episodes
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.model.checkpoint import build_model, read
from hypersnn_codegen.model.reference import FloatModel, IntegerModel


@dataclass
class Comparison:
    """Mismatch bookkeeping: a sample mismatches if any field or action entry differs."""

    samples: int = 0
    mismatches: int = 0
    fields: dict[str, int] = field(default_factory=dict)
    first: dict | None = None

    def add(self, ref: np.ndarray, got: np.ndarray, obs: np.ndarray, columns) -> None:
        """ref, got: [N, L] integer matrices whose columns are named by `columns`, a list of
        (name, first column, end column)."""
        n = obs.shape[0]
        bad = (ref != got).any(axis=1)
        if bad.any():
            for name, a, b in columns:
                diff = (ref[:, a:b] != got[:, a:b]).any(axis=1)
                if diff.any():
                    self.fields[name] = self.fields.get(name, 0) + int(diff.sum())
            if self.first is None:
                k = int(np.flatnonzero(bad)[0])
                self.first = {"obs": [float(v) for v in obs[k]],
                              "fields": [name for name, a, b in columns if np.any(ref[k, a:b] != got[k, a:b])]}
        self.samples += n
        self.mismatches += int(bad.sum())


def _columns(fields) -> list[tuple[str, int, int]]:
    edges = np.cumsum([0] + [f.size for f in fields])
    return [(f.name, int(a), int(b)) for f, a, b in zip(fields, edges[:-1], edges[1:])]


TRACE_BATCH_BYTES = 64 << 20  # one comparison batch's trace, per side, at most


def rows_per_batch(trace_len: int) -> int:
    """Observations compared at once: as many as keep one batch's int64 trace (and the
    reference's intermediates, of the same size) within TRACE_BATCH_BYTES, so memory stays
    flat in the number of inputs however wide the model."""
    return max(1, TRACE_BATCH_BYTES // (8 * max(1, trace_len)))


def compare(model: IntegerModel | FloatModel, compiled: CompiledModel, obs: np.ndarray,
            cmp: Comparison) -> np.ndarray:
    """Compare the C's trace and action entries (act, and act_q for integer models) with the
    reference on a batch (one sample counts once however many entries differ); returns the
    C's actions."""
    step = rows_per_batch(compiled.trace_len)
    if obs.shape[0] > step:  # a wide model's trace of a large batch would not fit in memory
        return np.concatenate([compare(model, compiled, obs[i:i + step], cmp)
                               for i in range(0, obs.shape[0], step)])
    ref = as_integers(model.trace_batch(obs), compiled.fields)
    c_flat = compiled.trace_flat(obs)
    entries = [compiled.act_batch(obs)]
    names = ["act"]
    if isinstance(model, IntegerModel):
        entries.append(compiled.act_q_batch(ref["input_q"]))
        names.append("act_q")
    entries = np.stack(entries, axis=1)
    expected = ref["action"][:, None]
    n = obs.shape[0]
    columns = _columns(compiled.fields)
    differs = any((c_flat[:, a:b] != ref[name].reshape(n, -1)).any() for name, a, b in columns)
    if differs or (entries != expected).any():
        # rare, so only now join the columns to attribute each mismatch to its fields
        width = c_flat.shape[1]
        cmp.add(np.concatenate([flatten(ref, compiled.fields), np.repeat(expected, len(names), axis=1)], axis=1),
                np.concatenate([c_flat, entries], axis=1), obs,
                columns + [(nm, width + k, width + k + 1) for k, nm in enumerate(names)])
    else:
        cmp.samples += n
    return c_flat[:, -1].copy()  # not a view: it would keep the whole trace batch alive


# ------------------------------------------------------------------ test observations

def _input_grid(model) -> tuple[np.ndarray, int]:
    """(scale, qmax) of the model's input quantizer; float models have none, so the 8-bit
    grid of their input range stands in (its steps are just more test points)."""
    if isinstance(model, IntegerModel):
        return model.quantizer.scale.astype(np.float32), model.quantizer.qmax
    m = np.asarray(model.info["input_range"], dtype=np.float64)
    return (127.0 / m).astype(np.float32), 127


EDGE_BATCH_ELEMENTS = 1 << 24  # floats in one batch of edge observations (64 MB)


def edge_batches(model, rng: np.random.Generator, combos: int = 20000):
    """0, -0.0, the range limits, 10x the range, NaN, +-inf, +-FLT_MAX, denormals, and the
    observations whose scaled value lands exactly on a quantization step (and one ulp to
    either side), each alone in every component, then mixed across components; yielded in
    batches of at most EDGE_BATCH_ELEMENTS floats, so memory stays flat however many inputs
    the model has (a wide model gets fewer mixed rows: at most EDGE_BATCH_ELEMENTS / inputs)."""
    f32 = np.finfo(np.float32)
    n = model.n_inputs
    scale, qmax = _input_grid(model)
    rows = max(1, EDGE_BATCH_ELEMENTS // n)
    per_input = []
    for i in range(n):
        m = np.float32(model.info["input_range"][i]) if "input_range" in model.info else np.float32(qmax / scale[i])
        vals = [0.0, -0.0, m, -m, 10 * m, -10 * m, np.nan, -np.nan, np.inf, -np.inf, f32.max, -f32.max,
                f32.tiny, -f32.tiny, f32.smallest_subnormal, -f32.smallest_subnormal, 1e-40, -1e-40,
                f32.eps, -f32.eps]
        ks = np.unique(np.concatenate([np.arange(-min(qmax, 300) - 2, min(qmax, 300) + 3),
                                       [qmax - 1, qmax, qmax + 1, -qmax - 1, -qmax, -qmax + 1]]))
        steps = (ks.astype(np.float64) / float(scale[i])).astype(np.float32)
        # nudge to the float whose product with the scale rounds exactly onto k, if any
        exact = steps.copy()
        for d in (np.float32(np.inf), np.float32(-np.inf)):
            cand = np.nextafter(steps, d)
            hit = (cand * scale[i] == ks.astype(np.float32)) & (steps * scale[i] != ks.astype(np.float32))
            exact = np.where(hit, cand, exact)
        vals = np.concatenate([np.array(vals, dtype=np.float32), exact,
                               np.nextafter(exact, np.float32(np.inf)), np.nextafter(exact, np.float32(-np.inf))])
        per_input.append(vals.astype(np.float32))
    for i, vals in enumerate(per_input):
        for start in range(0, len(vals), rows):
            block = np.zeros((min(rows, len(vals) - start), n), dtype=np.float32)
            block[:, i] = vals[start:start + rows]
            yield block
    mixed = np.stack([rng.choice(per_input[i], size=min(combos, rows)) for i in range(n)], axis=1)
    yield mixed.astype(np.float32)


def edge_observations(model, rng: np.random.Generator, combos: int = 20000) -> np.ndarray:
    """All of edge_batches in one array (for small models: tests and the MCU firmware)."""
    return np.concatenate(list(edge_batches(model, rng, combos)))


def random_observations(model, rng: np.random.Generator, count: int) -> np.ndarray:
    """Half uniform within twice the input range, a quarter near quantization steps, a
    quarter arbitrary float32 bit patterns (NaNs with payloads, infinities, denormals)."""
    n = model.n_inputs
    scale, qmax = _input_grid(model)
    scale = scale.astype(np.float64)
    m = qmax / scale
    a = count // 2
    b = count // 4
    c = count - a - b
    uniform = rng.uniform(-2 * m, 2 * m, size=(a, n))
    k = rng.integers(-qmax - 2, qmax + 3, size=(b, n))
    near = k / scale + rng.integers(-2, 3, size=(b, n)) * 1e-7 * np.maximum(np.abs(k / scale), 1e-3)
    bits = rng.integers(0, 2**32, size=(c, n), dtype=np.uint64).astype(np.uint32).view(np.float32)
    out = np.concatenate([uniform.astype(np.float32), near.astype(np.float32), bits])
    return out[rng.permutation(count)]


# ------------------------------------------------------------------ the command

def verify(model_path: str, episodes: int = 100, max_steps: int | None = None, seed: int = 0,
           random_inputs: int = 100_000, progress: bool = True, log=print, name: str | None = None,
           sanitize: bool = False, data: str | None = None) -> dict:
    """Compare the compiled C with the reference: closed loop (a classifier: every sample of
    its test set instead), edge values, random inputs.
    sanitize: build the C with SANITIZE_FLAGS (the process must have the ASan runtime
    loaded: `hypersnn-codegen verify --sanitize` starts itself again with it).
    data: a classifier's data source, if not the one its checkpoint names."""
    if episodes < 0 or random_inputs < 0:
        raise HypersnnError("--episodes and --random-inputs must be >= 0")
    ck = read(model_path)
    model = build_model(ck)
    task = ck["task"]
    classifier = is_classifier(task)
    if data is not None and not classifier:
        raise HypersnnError(f"--data {data}: {model_path} is a control policy ({task}), not a classifier; "
                            "--data names a classifier's test set")
    ds = classifier_data(ck, data, str(model_path)) if classifier else None
    if classifier:
        episodes, max_steps = 0, 1  # no episodes: the test set is the closed loop's counterpart
    if max_steps is None:
        max_steps = default_max_steps(task, ck["metadata"])
    if max_steps < 1:
        raise HypersnnError(f"--max-steps {max_steps}: expected >= 1")
    if sanitize and not sanitizer_loaded():
        raise HypersnnError("--sanitize: the AddressSanitizer runtime is not loaded in this process "
                            "(run through the hypersnn-codegen command, which preloads it)")
    compiled = CompiledModel(model, name or default_name(model_path), extra_flags=SANITIZE_FLAGS if sanitize else ())
    log(f"verify {model_path}: {task}, {ck['config']}, T={ck['T']}; C compiled with "
        f"{os.path.basename(compiled.compiler)} {' '.join(compiled.flags)}")

    loop = Comparison()
    bar = tqdm(total=episodes * max_steps, desc="closed loop", unit="step", disable=not progress,
               dynamic_ncols=True, leave=False)

    def policy(obs):
        actions = compare(model, compiled, obs, loop)
        bar.update(obs.shape[0])
        return actions

    t0 = time.perf_counter()
    rewards, steps = run_episodes(policy, task, episodes, seed, max_steps) if episodes else (np.zeros(0), 0)
    loop_s = time.perf_counter() - t0
    bar.close()
    reward_mean = float(rewards.mean()) if episodes else 0.0
    reward_std = float(rewards.std()) if episodes else 0.0
    test = {}
    if classifier:
        chunk = 4096
        t0 = time.perf_counter()
        predicted = np.concatenate([compare(model, compiled, ds.x_test[i:i + chunk], loop)
                                    for i in range(0, len(ds.y_test), chunk)])
        loop_s, steps = time.perf_counter() - t0, int(len(ds.y_test))
        test = {"data": ds.source, "test_samples": steps,
                "test_accuracy": percent_correct(ds.y_test, predicted)}
        log(f"test set: {steps} samples ({ds.description}), {loop.mismatches} mismatches, "
            f"accuracy of the C {test['test_accuracy']:.2f}%")
    else:
        log(f"closed loop: {episodes} episodes (seeds from {seed}, cap {max_steps}), {steps} steps, "
            f"{loop.mismatches} mismatches, reward {reward_mean:.2f} +- {reward_std:.2f}")

    rng = np.random.default_rng(seed)
    edge_cmp = Comparison()
    for batch in edge_batches(model, rng):
        compare(model, compiled, batch, edge_cmp)
    rand_cmp = Comparison()
    t1 = time.perf_counter()
    chunk = max(1, min(1 << 16, EDGE_BATCH_ELEMENTS // model.n_inputs))  # bounded memory for wide inputs
    rbar = tqdm(total=random_inputs, desc="random inputs", unit="input", disable=not progress or random_inputs < 10 * chunk,
                dynamic_ncols=True, leave=False)
    for start in range(0, random_inputs, chunk):
        n = min(chunk, random_inputs - start)
        compare(model, compiled, random_observations(model, rng, n), rand_cmp)
        rbar.update(n)
    rbar.close()
    rand_s = time.perf_counter() - t1
    log(f"random inputs: {random_inputs} random, {edge_cmp.samples} edge values; "
        f"{rand_cmp.mismatches + edge_cmp.mismatches} mismatches")
    result = {
        "model": str(model_path), "task": task, "config": ck["config"], "seed": seed,
        "max_steps": max_steps, "episodes": episodes, "steps": steps, "mismatches": loop.mismatches,
        "reward_mean": reward_mean, "reward_std": reward_std,
        "random_inputs": random_inputs, "random_mismatches": rand_cmp.mismatches,
        "edge_inputs": edge_cmp.samples, "edge_mismatches": edge_cmp.mismatches,
        "mismatched_fields": {k: v for c in (loop, edge_cmp, rand_cmp) for k, v in c.fields.items()},
        "first_mismatch": loop.first or edge_cmp.first or rand_cmp.first,
        "compiler": [os.path.basename(compiled.compiler), *compiled.flags], "sanitized": sanitize,
        "closed_loop_steps_per_s": steps / loop_s if loop_s > 0 else None,
        "random_comparisons_per_s": random_inputs / rand_s if rand_s > 0 and random_inputs else None,
        **test,
    }
    total = loop.mismatches + rand_cmp.mismatches + edge_cmp.mismatches
    log("OK: the C is bit-exact with the reference" if total == 0 else
        f"FAIL: {total} mismatches (fields: {result['mismatched_fields']})")
    return result
