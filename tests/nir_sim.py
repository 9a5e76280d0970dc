"""Running an exported NAME.nir with other semantics than ours: NIR's literal definitions
(an independent simulator written from the nir package's node docstrings, not from our
reference) and snnTorch's NIR import. Used by tests/test_format_nir.py and
benchmarks/bench_nir.py.

NIR's literal semantics, forward Euler with dt = 1, one step per call:
- Input: x_q (the quantizer, outside the graph, is done here from the graph's metadata);
- Affine: y = W x + b;  Delay: y[t] = x[t - d] (0 before);  Output: y = x;
- IF: v += r * I; z = (v > v_threshold); where z, v = v_reset;
- a node with several incoming edges gets their sum.
All arithmetic in the graph's stored dtype (metadata "dtype").
"""

from __future__ import annotations

import contextlib
import io

import numpy as np


def quantize(meta: dict, obs: np.ndarray) -> np.ndarray:
    """The input rule of metadata "input.rule", written from its text: t = float32(x) * scale;
    qmax if t >= qmax, -qmax if t <= -qmax, 0 if NaN, else floor(t)."""
    scale = np.asarray(meta["input.scale"], dtype=np.float32)
    qmax = int(meta["input.qmax"])
    with np.errstate(invalid="ignore", over="ignore"):
        t = np.asarray(obs, dtype=np.float32) * scale
    out = np.zeros(t.shape, dtype=np.int64)
    finite = np.isfinite(t) & (t > -qmax) & (t < qmax)
    out[finite] = np.floor(t[finite].astype(np.float64)).astype(np.int64)
    out[t >= qmax] = qmax
    out[t <= -qmax] = -qmax
    return out  # NaN stays 0


def _order(graph) -> list[str]:
    """The nodes in an order where each comes after everything feeding it (Kahn)."""
    preds = {k: [a for a, b in graph.edges if b == k] for k in graph.nodes}
    done: list[str] = []
    while len(done) < len(graph.nodes):
        ready = sorted(k for k in graph.nodes if k not in done and all(p in done for p in preds[k]))
        assert ready, "the graph has a cycle"
        done += ready
    return done


def simulate(graph, xq: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(the Output read as metadata "output.read" says [N, C], {IF node: spike counts [N, n]})
    of NIR's literal semantics for T = metadata "time_steps" steps, x_q fed at every step."""
    import nir

    meta = graph.metadata
    dtype = np.dtype(str(meta["dtype"]))
    T = int(meta["time_steps"])
    summed = str(meta["output.read"]).startswith("sum")
    order = _order(graph)
    preds = {k: [a for a, b in graph.edges if b == k] for k in graph.nodes}
    x = xq.astype(dtype)
    n = x.shape[0]
    state: dict[str, object] = {}
    counts: dict[str, np.ndarray] = {}
    total = None
    for t in range(T):
        out: dict[str, np.ndarray] = {}
        for k in order:
            node = graph.nodes[k]
            i = x if isinstance(node, nir.Input) else sum(out[p] for p in preds[k])
            if isinstance(node, (nir.Input, nir.Output)):
                y = i
            elif isinstance(node, nir.Affine):
                y = i @ node.weight.astype(dtype).T + node.bias.astype(dtype)
            elif isinstance(node, nir.IF):
                v = state.get(k, np.zeros((n,) + node.v_threshold.shape, dtype=dtype))
                v = v + node.r.astype(dtype) * i
                z = v > node.v_threshold.astype(dtype)
                state[k] = np.where(z, node.v_reset.astype(dtype), v)
                counts[k] = counts.get(k, 0) + z.astype(np.int64)
                y = z.astype(dtype)
            elif isinstance(node, nir.Delay):
                d = node.delay.astype(np.int64)
                assert np.all(d == d[0]), "one delay per node"
                past = state.setdefault(k, [])
                past.append(i)
                y = past[t - int(d[0])] if t >= d[0] else np.zeros_like(i)
            else:
                raise AssertionError(f"node {k}: {type(node).__name__} is not simulated")
            out[k] = y
        o = out["output"]
        total = o if total is None or not summed else total + o
    return total, counts


def actions(scores: np.ndarray) -> np.ndarray:
    return np.argmax(scores, axis=1)  # numpy's argmax: the lowest index of a tie, as the metadata says


def snntorch_module(graph, released: bool = False):
    """The graph as snnTorch 1.0.0 imports it. released=True: `snntorch.import_nir.import_from_nir`
    as released, whose nir.IF module (Leaky(beta=0.9, init_hidden=False)) returns a (spikes,
    membrane) tuple that nirtorch 2.6's interpreter hands to the next layer, so it cannot run
    (snnTorch issue 416; fixed upstream by PR 395, init_hidden, and PR 452, beta = 1, not in
    1.0.0). released=False: the same import with its IF mapping as those PRs make it,
    Leaky(beta=1, threshold=v_threshold, subtract reset, reset_delay=False, init_hidden=True);
    every other node through snnTorch's own mapping. Either needs one threshold per IF node."""
    import nirtorch
    import snntorch
    from snntorch import import_nir

    with contextlib.redirect_stdout(io.StringIO()):  # it prints its progress
        if released:
            return import_nir.import_from_nir(graph)
        import nir

        def if_node(node):
            assert np.unique(node.v_threshold).size == 1, "v_threshold must be same for all neurons"
            assert np.all(node.r == 1), "r != 1 not supported"
            return snntorch.Leaky(beta=1.0, threshold=float(node.v_threshold.flat[0]), init_hidden=True,
                                  reset_delay=False)

        node_map = {nir.Affine: lambda n: import_nir._nir_to_snntorch_module(n, init_hidden=True), nir.IF: if_node}
        return nirtorch.nir_to_torch(import_nir._replace_rnn_subgraph_with_nirgraph(graph), node_map)


def snntorch_run(graph, xq: np.ndarray, released: bool = False) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(Output summed or last as output.read says, {spiking module: counts}) of the graph
    imported by snnTorch (snntorch_module), stepped T times on x_q in float32 (torch's
    default, what the import builds). Raises whatever the import or a step raises."""
    import snntorch
    import torch

    meta = graph.metadata
    T = int(meta["time_steps"])
    summed = str(meta["output.read"]).startswith("sum")
    net = snntorch_module(graph, released)
    neurons = {name: m for name, m in net.named_modules() if isinstance(m, snntorch.SpikingNeuron)}
    counts: dict[str, np.ndarray] = {}

    def count(name, out):  # the released IF module returns (spikes, membrane)
        spk = out[0] if isinstance(out, tuple) else out
        counts[name] = counts.get(name, 0) + spk.detach().numpy().astype(np.int64)

    hooks = [m.register_forward_hook(lambda mod, args, out, name=name: count(name, out))
             for name, m in neurons.items()]
    for m in neurons.values():
        m.reset_mem()  # a Leaky keeps its membrane between calls
    x = torch.tensor(xq, dtype=torch.float32)
    state = None
    total = None
    try:
        with torch.no_grad():
            for _ in range(T):
                o, state = net(x, state)
                o = o.numpy().astype(np.float64)
                total = o if total is None or not summed else total + o
    finally:
        for h in hooks:
            h.remove()
    return total, counts


def verify_inputs(model_path: str, episodes: int, random: int, seed: int = 0) -> dict[str, np.ndarray]:
    """The observations `hypersnn-codegen verify` compares on, as {part: [N, n_inputs]}:
    "closed loop" (the states the reference policy visits in `episodes` episodes from `seed`
    at the task's cap; a classifier: its test set), "edge" (verify's edge values: 0, the
    range, 10x, NaN, +-inf, FLT_MAX, denormals, every quantization step +-1 ulp) and "random"
    (verify's random mix, incl. arbitrary float32 bit patterns)."""
    from hypersnn_codegen.envs.problem import classifier_data, default_max_steps, is_classifier
    from hypersnn_codegen.envs.rollout import run_episodes
    from hypersnn_codegen.evaluation.verify import edge_observations, random_observations
    from hypersnn_codegen.model.checkpoint import build_model, read

    ck = read(model_path)
    model = build_model(ck)
    if is_classifier(ck["task"]):
        loop = classifier_data(ck, None, str(model_path)).x_test.astype(np.float32)
    else:
        seen: list[np.ndarray] = []
        if episodes:
            run_episodes(model.act_batch, ck["task"], episodes, seed, default_max_steps(ck["task"], ck["metadata"]),
                         on_step=lambda obs, act: seen.append(np.asarray(obs, dtype=np.float32)))
        loop = np.concatenate(seen) if seen else np.zeros((0, model.n_inputs), dtype=np.float32)
    rng = np.random.default_rng(seed)
    return {"closed loop": loop, "edge": edge_observations(model, rng),
            "random": random_observations(model, rng, random)}
