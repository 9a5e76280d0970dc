"""`--format nir`: NAME.nir, the integer spiking network as a NIR graph (nir 1.0.x, HDF5).

The graph is Input -> per spiking layer Affine(W, b) -> IF(r = 1, v_threshold = theta - 1/2,
v_reset = 0) -> the readout Affine(W, b), or for HDC Affine(2H, -|h|) -> Output. Each layer
kind says what it is in NIR (its `nir_form`, plain data: model/ does not import nir); this
module turns that into nir nodes, joins them and adds what NIR cannot express as metadata
(the input quantizer, `>=`, subtraction reset, averaging, T, how the Output is read,
tie-breaking) with test vectors computed by the reference. docs/nir.md says where a
simulator following NIR's own IF reproduces our spike counts (every T = 1 model) and why
it cannot at T > 1.

Numbers are stored as float32 when every stored value and every partial sum a simulator
forms is an exact float32 (the 8-bit models), else as float64 (the 32-bit models), and the
model is refused when float64 cannot hold them either. NAME.h and the runtime header go
beside the graph (every format holds the header bytes).
"""

from __future__ import annotations

import io

import numpy as np

from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.model.layers import SPIKES

HELP = "NAME.nir: the spiking network as a NIR graph (spiking models only)"
FORMAT = "hypersnn-codegen nir 1"  # metadata "format": what this module writes (bump on a change of meaning)
# (dtype, significand bits): a float holds every integer and half-integer below 2**(bits - 1)
DTYPES = ((np.float32, 24), (np.float64, 53))
TEST_ROWS = 16  # test vectors stored in the graph's metadata


def check(model) -> None:
    """Refuse a model NIR cannot describe: one without spiking layers (the MLP baselines) or
    with integers no float64 holds exactly."""
    layers = model.layers
    if not any(layer.gives == SPIKES for layer in layers) or not all(hasattr(layer, "nir_form") for layer in layers):
        raise HypersnnError(f"--format nir: {model.info.get('config', 'this model')} is not a spiking network "
                            "(NIR describes spiking neurons); export it as header, arduino, platformio or cmake")
    storage_dtype(model)


def forms(model) -> list[dict]:
    return [layer.nir_form(model.T) for layer in model.layers]


def storage_dtype(model) -> type:
    """float32 if every number the graph holds and every sum a simulator forms is an exact
    float32 (thresholds are half-integers: one bit more), else float64, else refused."""
    largest = max(2 * int(f["largest"]) for f in forms(model))
    for dtype, bits in DTYPES:
        if largest < 2 ** bits:
            return dtype
    raise HypersnnError(f"--format nir: this model's integers reach {largest // 2}, beyond what float64 holds "
                        "exactly (2^52 with half-integer thresholds)")


def exact(values: np.ndarray, dtype) -> np.ndarray:
    """values as dtype, asserting that nothing was rounded (storage_dtype's bound ensures it)."""
    out = np.asarray(values).astype(dtype)
    assert np.array_equal(out.astype(np.float64), np.asarray(values, dtype=np.float64)), "inexact NIR value"
    return out


def exact_up_to(layer_forms: list[dict]) -> int | float:
    """The largest T at which a simulator of NIR's literal IF reproduces every layer."""
    return min((f["exact_up_to"] for f in layer_forms if f["exact_up_to"] is not None), default=float("inf"))


def metadata(model, layer_forms: list[dict], dtype) -> dict:
    """What NIR leaves open, as the graph's metadata (flat keys: nir.read keeps them)."""
    T = model.T
    meta: dict = {
        "format": FORMAT, "task": str(model.info.get("task", "")), "config": str(model.info.get("config", "")),
        "time_steps": T, "dtype": np.dtype(dtype).name,
        "dtype_reason": ("every weight, bias, threshold and partial sum is an integer (a half-integer for "
                         "v_threshold) of magnitude below 2^23, exact in float32" if dtype is np.float32 else
                         "32-bit integers: float32 would round them; float64 holds every weight, bias, "
                         "threshold and partial sum of this model exactly"),
        "neuron": ("integrate-and-fire, dt = 1, r = 1: the membrane starts at 0 and u += I each step; our "
                   "neuron spikes when u >= theta (integers), which is NIR's u > v_threshold with "
                   "v_threshold = theta - 1/2"),
        "reset": ("subtract: after a spike u -= theta (NIR's IF resets to v_reset = 0; the two agree "
                  "when T = 1, where no membrane is read after a reset)"),
        "steps": (f"run the graph for T = {T} steps, feeding x_q at every step" +
                  ("" if T == 1 else "; layers fed spikes integrate the average of all T input steps "
                   "(averaging IF), which a step-by-step simulator does not have")),
        "exact_with_nir_if": int(T <= exact_up_to(layer_forms)),
        "action": "argmax of the Output, ties to the lowest index",
    }
    numbered = 0
    for layer, form in zip(model.layers, layer_forms):
        key = f"layer{numbered}" if layer.numbered else ("input" if not form["nodes"] else "output")
        numbered += layer.numbered
        for k, v in form["metadata"].items():
            meta[f"{key}.{k}"] = exact(v, np.int64) if isinstance(v, np.ndarray) and v.dtype.kind in "iub" else v
    meta.update({f"test.{k}": v for k, v in test_vectors(model).items()})
    return meta


def test_inputs(model, rows: int = TEST_ROWS) -> np.ndarray:
    """Observations for the stored test vectors: the edges the quantizer handles outside the
    graph (0, +-range, beyond it, NaN, +-inf), then uniform draws within +-range (seed 0)."""
    q = model.layers[0]
    span = (q.qmax / q.scale.astype(np.float64)).astype(np.float32)
    n = q.n_inputs
    edges = np.stack([np.zeros(n), span, -span, 2 * span, np.full(n, np.nan), np.full(n, np.inf),
                      np.full(n, -np.inf)]).astype(np.float32)
    rng = np.random.default_rng(0)
    drawn = (rng.uniform(-1.0, 1.0, (rows - len(edges), n)) * span).astype(np.float32)
    return np.concatenate([edges, drawn])


def scores(model, trace: dict) -> np.ndarray:
    """The Output's value (summed or at the last step, as metadata output.read says) from a
    reference trace: A for the readout; |s| - d_c over the kept positions for HDC."""
    if "output_current" in trace:
        return trace["output_current"]
    query = np.bitwise_count(trace["query"]).sum(axis=1, dtype=np.int64)
    return query[:, None] - trace["distances"].astype(np.int64)


def test_vectors(model) -> dict:
    x = test_inputs(model)
    tr = model.trace_batch(x)
    out = {"inputs": x, "input_q": tr["input_q"]}
    out.update({k.replace("_counts", ".counts"): v for k, v in tr.items() if k.endswith("_counts")})
    out["scores"] = scores(model, tr)
    out["actions"] = tr["action"]
    return {k: np.asarray(v) if np.asarray(v).dtype.kind == "f" else exact(v, np.int64) for k, v in out.items()}


def graph(model):
    """The model as a nir.NIRGraph (nir imported here: --help and other formats need none)."""
    import nir

    check(model)
    dtype = storage_dtype(model)
    layer_forms = forms(model)
    nodes = {"input": nir.Input(input_type={"input": np.array([model.n_inputs])})}
    edges: list[tuple[str, str]] = []
    previous = ["input"]
    numbered = 0
    for layer, form in zip(model.layers, layer_forms):
        prefix = f"layer{numbered}_" if layer.numbered else ""
        numbered += layer.numbered
        if not form["nodes"]:
            continue
        for local, kind, params in form["nodes"]:
            nodes[prefix + local] = getattr(nir, kind)(**{k: exact(v, dtype) for k, v in params.items()})
        edges += [(prefix + a, prefix + b) for a, b in form["edges"]]
        edges += [(p, prefix + i) for p in previous for i in form["inputs"]]
        previous = [prefix + o for o in form["outputs"]]
    nodes["output"] = nir.Output(output_type={"output": np.array([model.n_actions])})
    edges += [(p, "output") for p in previous]
    return nir.NIRGraph(nodes=nodes, edges=edges, metadata=metadata(model, layer_forms, dtype))


def nir_bytes(model) -> bytes:
    """The graph as nir.write writes it: HDF5, into memory (no file name, no time stored:
    h5py records no object times unless asked, so the same model gives the same bytes)."""
    import nir

    buf = io.BytesIO()
    nir.write(buf, graph(model))
    return buf.getvalue()


def uniform_thresholds(g):
    """An equivalent graph for importers that need one threshold per IF layer (snnTorch,
    Lava-DL), for T = 1: neuron j's bias gains theta* - theta_j (theta* the layer's largest),
    so with one step from a membrane of 0, W x + b_j >= theta_j becomes W x + b'_j > theta* - 1/2.
    At T > 1 the offset is added at every step, and the graph is no longer equivalent."""
    import nir

    nodes = dict(g.nodes)
    for pre, post in g.edges:
        node = nodes[post]
        if isinstance(node, nir.IF) and isinstance(nodes[pre], nir.Affine):
            top = node.v_threshold.max()
            nodes[pre] = nir.Affine(weight=nodes[pre].weight, bias=nodes[pre].bias + (top - node.v_threshold))
            nodes[post] = nir.IF(r=node.r, v_threshold=np.full_like(node.v_threshold, top), v_reset=node.v_reset)
    return nir.NIRGraph(nodes=nodes, edges=list(g.edges), metadata=dict(g.metadata))


def commit(ex) -> str:
    return f"{ex.name}.nir"


def files(ex) -> dict[str, str | bytes]:
    """NAME.nir, and the verified C beside it (NAME.h, hypersnn_runtime.h)."""
    return {**ex.header, f"{ex.name}.nir": nir_bytes(ex.model)}
