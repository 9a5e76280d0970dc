"""`export --format nir`: NAME.nir checked with other people's code.

- nir.read (nir 1.0.8) reads the file back with every weight, bias and threshold equal to
  the model's integers, and the metadata's test vectors equal to the reference's;
- an independent simulator of NIR's literal definitions (tests/nir_sim.py: IF spikes when
  v > v_threshold and resets to v_reset, dt = 1) gives the reference's actions, spike counts
  and scores on verify's inputs (closed loop, edges incl. NaN/inf, random) for every
  shipped model where that is mathematically possible (T = 1; T = 2 without a layer fed
  spikes), and metadata "exact_with_nir_if" says which;
- snnTorch's NIR import (snnTorch 1.0.0 + nirtorch 2.6) simulating the graph (one threshold
  per layer: formats.nir.uniform_thresholds) gives the reference's actions, spike counts and
  scores for every T = 1 8-bit model.
The counts where the semantics differ (T > 1, 32-bit under float32) are in
benchmarks/results/nir.json (benchmarks/bench_nir.py) and docs/nir.md.
"""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hypersnn_codegen.codegen import formats
from hypersnn_codegen.codegen.formats import nir as nir_format
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.model.checkpoint import load

sys.path.insert(0, str(Path(__file__).resolve().parent))
import nir_sim  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CLI = str(ROOT / ".venv" / "bin" / "hypersnn-codegen") if (ROOT / ".venv" / "bin" / "hypersnn-codegen").exists() \
    else "hypersnn-codegen"
SPIKING = sorted(str(p.relative_to(ROOT)) for p in ROOT.glob("examples/*/snn*.pt"))
NOT_SPIKING = ["examples/cartpole/mlp-fp32.pt", "examples/acrobot/mlp-int8.pt"]


def need(module: str):
    """Import a tool the check needs, or fail saying what to install (CI installs it)."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        pytest.fail(f"{module} is not installed ({e}): pip install -c requirements-lock.txt -e '.[test]' "
                    "(nir, snntorch, nirtorch)")


def written(model_path: str, out: Path):
    """The model exported as nir by the command into `out`, and read back by nir.read."""
    nir = need("nir")
    r = subprocess.run([CLI, "export", model_path, "--format", "nir", "--out", str(out), "--name", "policy"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return nir.read(out / "policy.nir"), out


def test_spiking_models_exist():
    assert len(SPIKING) == 20, SPIKING  # the benchmark and docs/nir.md count these 20


def test_export_writes_the_graph_beside_the_same_header_and_is_byte_deterministic(tmp_path):
    model = "examples/cartpole/snn8-hdc.pt"
    _, a = written(model, tmp_path / "a")
    _, b = written(model, tmp_path / "b")  # another process, later: no time or path in the bytes
    assert sorted(p.name for p in a.iterdir()) == ["hypersnn_runtime.h", "policy.h", "policy.nir"]
    assert (a / "policy.nir").read_bytes() == (b / "policy.nir").read_bytes()
    header, _ = formats.package(load(ROOT / model), "policy", "snn8-hdc.pt", "header")
    assert (a / "policy.h").read_text() == header["policy.h"]


@pytest.mark.parametrize("model_path", NOT_SPIKING)
def test_a_model_without_spiking_layers_is_refused_in_one_line_and_nothing_is_written(model_path, tmp_path):
    out = tmp_path / "out"
    r = subprocess.run([CLI, "export", model_path, "--format", "nir", "--out", str(out)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "not a spiking network" in lines[0] and "Traceback" not in r.stderr, r.stderr
    assert not out.exists()


def test_integers_beyond_float64_are_refused():
    """A threshold of 2^60 (the checkpoint admits up to int64): no float holds theta - 1/2."""
    from hypersnn_codegen.model.layers import InputQuantizer, IntegerReadout, SpikingLinear
    from hypersnn_codegen.model.reference import model_of

    q = InputQuantizer(scale=np.full(2, 127.0, dtype=np.float32), bits=8)
    hidden = SpikingLinear(weight=np.ones((3, 2), dtype=np.int64), bias=np.zeros(3, dtype=np.int64),
                           threshold=np.array([1, 2, 2 ** 60], dtype=np.int64), T=1, input_kind="integer",
                           input_max=127, weight_bits=8)
    out = IntegerReadout(weight=np.ones((2, 3), dtype=np.int64), bias=np.zeros(2, dtype=np.int64), T=1, weight_bits=8)
    with pytest.raises(HypersnnError, match="beyond what float64 holds"):
        nir_format.check(model_of([q, hidden, out], {"config": "snn8"}))


def _layers(model):
    spiking = [layer for layer in model.layers if hasattr(layer, "threshold")]
    return spiking, model.layers[-1]


@pytest.mark.parametrize("model_path", SPIKING)
def test_reads_back_with_every_integer_intact(model_path):
    """In process (the command's file is the same bytes: the test above), nir.read from memory."""
    import io

    nir = need("nir")
    model = load(ROOT / model_path)
    files, _ = formats.package(model, "policy", Path(model_path).name, "nir")
    g = nir.read(io.BytesIO(files["policy.nir"]))
    meta = g.metadata
    wide = model.layers[0].bits > 8
    assert meta["dtype"] == ("float64" if wide else "float32")
    spiking, output = _layers(model)
    for k, layer in enumerate(spiking):
        affine, neuron = g.nodes[f"layer{k}_affine"], g.nodes[f"layer{k}_if"]
        assert affine.weight.dtype == np.dtype(meta["dtype"])
        assert np.array_equal(affine.weight, layer.weight) and np.array_equal(affine.bias, layer.bias)
        assert np.array_equal(neuron.v_threshold + 0.5, layer.threshold)  # exact: + 0.5 rounds nothing
        assert np.all(neuron.r == 1) and np.all(neuron.v_reset == 0)
        assert np.array_equal(meta[f"layer{k}.threshold"], layer.threshold)
        assert ((f"layer{k}_if", f"layer{k + 1}_affine") in g.edges) == (k + 1 < len(spiking))
    if hasattr(output, "labels"):
        kept = (output.labels * output.mask).astype(np.int64)
        hdc = [g.nodes[f"hdc_t{t}"] for t in range(model.T)] if model.T > 1 else [g.nodes["hdc"]]
        assert np.array_equal(np.concatenate([a.weight for a in hdc], axis=1), 2 * kept)
        assert np.array_equal(sum(a.bias for a in hdc), -kept.sum(axis=1))
        assert [g.nodes[f"hdc_t{t}_delay"].delay[0] for t in range(model.T - 1)] == list(range(model.T - 1, 0, -1))
    else:
        assert np.array_equal(g.nodes["readout"].weight, output.weight)
        assert np.array_equal(g.nodes["readout"].bias, output.bias)
    assert np.array_equal(meta["input.scale"], model.layers[0].scale)
    tr = model.trace_batch(meta["test.inputs"])
    assert np.array_equal(meta["test.input_q"], tr["input_q"]) and np.array_equal(meta["test.actions"], tr["action"])
    for k in range(len(spiking)):
        assert np.array_equal(meta[f"test.layer{k}.counts"], tr[f"layer{k}_counts"])
    assert np.array_equal(meta["test.scores"], nir_format.scores(model, tr))
    assert np.isnan(meta["test.inputs"]).any() and np.isinf(meta["test.inputs"]).any()


def _inputs(model_path: str):
    """verify's kinds of input, fewer of them: 3 episodes (a classifier: its test set),
    every edge value, 20,000 random."""
    return np.concatenate(list(nir_sim.verify_inputs(model_path, episodes=3, random=20_000).values()))


def _compare(model, meta, obs, run) -> dict:
    """Rows where the run's actions, scores or spike counts differ from the reference."""
    tr = model.trace_batch(obs)
    xq = nir_sim.quantize(meta, obs)
    assert np.array_equal(xq, tr["input_q"])  # the quantizer, outside the graph, follows the metadata's rule
    scores, counts = run(xq)
    diff = {"actions": int(np.count_nonzero(nir_sim.actions(scores) != tr["action"])),
            "scores": int(np.count_nonzero((scores != nir_format.scores(model, tr)).any(axis=1)))}
    for k, c in enumerate(counts.values()):  # the IF nodes, in layer order
        diff[f"layer{k}"] = int(np.count_nonzero((c != tr[f"layer{k}_counts"]).any(axis=1)))
    return diff


@pytest.mark.parametrize("model_path", SPIKING)
def test_nir_literal_if_reproduces_the_reference_where_it_can(model_path):
    nir = need("nir")
    model = load(ROOT / model_path)
    g = nir_format.graph(model)
    exact = bool(g.metadata["exact_with_nir_if"])
    # every T = 1 model, and T = 2 when no layer is fed spikes (the digits classifier)
    assert exact == (model.T == 1 or (model.T == 2 and len(_layers(model)[0]) == 1))
    if not exact:
        return  # counted by benchmarks/bench_nir.py (docs/nir.md)
    g = nir.read(_roundtrip(g))
    diff = _compare(model, g.metadata, _inputs(model_path), lambda xq: nir_sim.simulate(g, xq))
    assert set(diff.values()) == {0}, diff


def _roundtrip(g):
    import io

    import nir

    buf = io.BytesIO()
    nir.write(buf, g)
    buf.seek(0)
    return buf


def test_the_literal_simulator_catches_a_changed_weight():
    """The comparison can fail: one weight changed by 1 changes some spike counts."""
    model = load(ROOT / "examples/cartpole/snn8.pt")
    g = nir_format.graph(model)
    g.nodes["layer0_affine"].weight[0, 0] += 1
    diff = _compare(model, g.metadata, _inputs("examples/cartpole/snn8.pt"), lambda xq: nir_sim.simulate(g, xq))
    assert diff["layer0"] > 0, diff


T1_8BIT = [m for m in SPIKING if "snn8" in m and load(ROOT / m).T == 1]


@pytest.mark.parametrize("model_path", T1_8BIT)
def test_snntorch_import_reproduces_the_reference_for_t1_8bit_models(model_path):
    need("snntorch")
    need("nirtorch")
    model = load(ROOT / model_path)
    g = nir_format.graph(model)
    with pytest.raises(AssertionError, match="v_threshold must be same"):
        nir_sim.snntorch_module(g)  # per-neuron thresholds: snnTorch wants one per layer
    shared = nir_format.uniform_thresholds(g)
    diff = _compare(model, g.metadata, _inputs(model_path), lambda xq: nir_sim.snntorch_run(shared, xq))
    assert set(diff.values()) == {0}, diff


def test_snntorch_1_0_0_as_released_cannot_run_an_if_graph():
    """docs/nir.md's statement: the released import builds Leaky(init_hidden=False), whose
    (spikes, membrane) tuple nirtorch 2.6 passes to the next layer. When a release fixes it
    (snnTorch PRs 395, 452), this fails: then use the release and update docs/nir.md."""
    need("snntorch")
    model = load(ROOT / "examples/cartpole/snn8.pt")
    shared = nir_format.uniform_thresholds(nir_format.graph(model))
    with pytest.raises(TypeError, match="must be Tensor, not tuple"):
        nir_sim.snntorch_run(shared, np.zeros((1, model.n_inputs), dtype=np.int64), released=True)
