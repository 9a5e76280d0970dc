"""benchmarks/bench_scaling.py: its synthetic models are valid checkpoints whose C is bit-exact
with the reference, its small run writes every field, and its growth figures are the slopes
of the data."""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_scaling  # noqa: E402
from provenance import FIELDS  # noqa: E402

from hypersnn_codegen import api  # noqa: E402
from hypersnn_codegen.model.checkpoint import build_model, read, save  # noqa: E402
from hypersnn_codegen.model.reference import IntegerModel  # noqa: E402


@pytest.mark.parametrize("family,widths,T", [("snn8", (16, 16), 2), ("snn8-hdc", (16,), 4),
                                             ("mlp-int8", (16, 16), 1), ("mlp-fp32", (16,), 1)])
def test_synthetic_models_export_and_verify_bit_exact_on_the_host(tmp_path, family, widths, T):
    net = bench_scaling.float_network(widths)
    path = tmp_path / f"{family}.pt"
    save(bench_scaling.checkpoint(net, family, T), path)
    ck = read(path)  # what every command reads: validated
    assert (ck["config"], ck["architecture"]["hidden"], ck["T"]) == (family, list(widths), T)
    model = build_model(ck)
    assert isinstance(model, IntegerModel) == family.startswith("snn")
    files = api.export(path, tmp_path / "c")
    assert (tmp_path / "c" / f"{family.replace('-', '_')}.h") in files
    r = api.verify(path, episodes=1, max_steps=200, random_inputs=2000, env=bench_scaling.ENV)
    assert r["steps"] == 200  # the environment's uniform inputs, run closed loop
    assert r["mismatches"] == r["random_mismatches"] == r["edge_mismatches"] == 0
    if isinstance(model, IntegerModel):  # activity like a trained model's, not silent or saturated
        rate = bench_scaling.spike_rate(model, bench_scaling.calibration_inputs(1))
        assert 0.15 < rate < 0.6, rate


def test_a_family_shares_one_network_per_shape_and_the_seed_decides_it():
    a, b = bench_scaling.float_network((32,)), bench_scaling.float_network((32,))
    assert all(np.array_equal(x, y) for (wa, ba), (wb, bb) in zip(a, b) for x, y in ((wa, wb), (ba, bb)))
    assert not np.array_equal(bench_scaling.float_network((32,), seed=1)[0][0], a[0][0])
    spiking = [build_model(bench_scaling.checkpoint(a, "snn8", T)) for T in (1, 2, 4)]
    rates = [bench_scaling.spike_rate(m, bench_scaling.calibration_inputs(1)) for m in spiking]
    assert rates == sorted(rates)  # more steps resolve more of the clamp-and-quantize activation


def test_quick_run_writes_every_field(tmp_path):
    """Two tiny models measured on the Cortex-M4F by the mcu command (arm-none-eabi-gcc and
    qemu-system-arm: bash scripts/setup-env.sh installs them)."""
    code = bench_scaling.main(["--quick", "--widths", "16,32", "--T", "1", "--families", "snn8-hdc",
                               "--targets", "cortex-m4f", "--out", str(tmp_path)])
    record = json.loads((tmp_path / "scaling.json").read_text())
    errors = [r["error"] for r in record["rows"] if "error" in r]
    assert not errors, errors  # e.g. "arm-none-eabi-gcc not found: ... (bash scripts/setup-env.sh installs them)"
    assert code == 0 and record["mismatches"] == 0 and record["checked_inputs"] == 2 * 500
    assert set(FIELDS) <= set(record["provenance"])
    assert all(c.startswith("hypersnn-codegen mcu ") for c in record["provenance"]["command"])
    assert [(r["name"], r["target"]) for r in record["rows"]] == [("snn8-hdc-w32x1-T1", "cortex-m4f"),
                                                                  ("snn8-hdc-w16x1-T1", "cortex-m4f")]
    for r in record["rows"]:
        assert r["entry"] == "act_q" and r["instructions"] > 0 and r["flash_bytes"] > 0 and r["stack_bytes"] > 0
        assert r["instructions_kind"] in ("max", "single call")
        if r["instructions_kind"] == "max":
            assert r["instructions"] == r["instructions_max"] >= r["instructions_mean"]
        else:
            assert r["instructions"] == r["instructions_single"] == r["mcu"]["instructions_per_inference_q"]
        assert 0.1 < r["spike_rate"] < 0.6
    (slope,) = record["slopes"]
    assert slope["widths"] == [16, 32]
    assert slope["slope"] == pytest.approx(math.log2(slope["values"][1] / slope["values"][0]))
    assert record["growth"] and record["growth"][0].startswith("On cortex-m4f, snn8-hdc's instructions")
    md = (tmp_path / "scaling.md").read_text()
    assert "| snn8-hdc T=1 (act_q), 1 hidden |" in md and record["growth"][0] in md
    assert (tmp_path / "scaling-cortex-m4f.png").read_bytes()[:4] == b"\x89PNG"


def _rows(family, depth, T, widths, values, target="cortex-m4f"):
    return [{"target": target, "family": family, "depth": depth, "T": T, "width": w, "instructions": v,
             "instructions_kind": "max"} for w, v in zip(widths, values)]


def test_slopes_of_known_curves():
    w = [16, 32, 64, 128, 256]
    assert bench_scaling.loglog_slope(w, [3 * x**2 for x in w]) == pytest.approx(2.0)
    assert bench_scaling.loglog_slope(w, [7 * x for x in w]) == pytest.approx(1.0)
    assert bench_scaling.loglog_slope([1, 10], [5, 50]) == pytest.approx(1.0)
    rows = (_rows("mlp-int8", 1, 1, w, [100 + 8 * x for x in w])
            + _rows("snn8", 2, 4, w, [x**2 for x in w])  # quadratic
            + _rows("mlp-int8", 2, 1, w, [x**2 * 2 for x in w])
            + _rows("snn8", 1, 1, w, [x**0.5 for x in w], target="cortex-m0plus"))
    c = bench_scaling.curves(rows)
    assert c[("cortex-m4f", "snn8", 2, 4)]["slope"] == pytest.approx(2.0)
    end = c[("cortex-m4f", "mlp-int8", 1, 1)]
    assert end["end_slope"] == pytest.approx(math.log2((100 + 8 * 256) / (100 + 8 * 128)))
    assert end["slope"] < end["end_slope"] < 1  # the fixed cost flattens the narrow end
    assert [bench_scaling.growth_word(s) for s in (0.5, 1.0, 1.5, 2.0, 2.5)] == [
        "slower than linearly", "about linearly", "between linearly and quadratically", "about quadratically",
        "faster than quadratically"]
    said = bench_scaling.growth_sentences(rows, ["cortex-m0plus", "cortex-m4f"], ["snn8", "mlp-int8"])
    assert said[0] == ("On cortex-m0plus, snn8's instructions per action grow slower than linearly with one "
                       "hidden layer (log-log slope 0.50 over T = 1).")
    assert said[1] == ("On cortex-m4f, snn8's instructions per action grow about quadratically with 2 hidden "
                       "layers (log-log slope 2.00 over T = 4, mlp-int8's 2.00).")
    slope = math.log((100 + 8 * 256) / (100 + 8 * 16)) / math.log(16)
    assert said[2].startswith(f"On cortex-m4f, mlp-int8's instructions per action grow about linearly with one "
                              f"hidden layer (log-log slope {slope:.2f}); about quadratically with 2")
    # a width that did not build (too large for the flash) is named, not fitted
    short = _rows("mlp-fp32", 2, 1, w[:4], [x**2 for x in w[:4]]) + [
        {"target": "cortex-m4f", "family": "mlp-fp32", "depth": 2, "T": 1, "width": 256, "error": "no room"}]
    assert bench_scaling.growth_sentences(rows + short, ["cortex-m4f"], ["mlp-fp32"]) == [
        "On cortex-m4f, mlp-fp32's instructions per action grow about quadratically with 2 hidden layers "
        "(log-log slope 2.00, widths 16-128, mlp-int8's 2.00)."]


def test_the_cost_of_one_more_neuron_decides_the_growth():
    """A curve with a large fixed cost has the lower log-log slope and still grows faster:
    the sentence gives each family's added instructions per hidden neuron at the wide end."""
    w = [16, 32, 64, 128, 256]
    rows = (_rows("mlp-int8", 1, 1, w, [10_000 + 8 * x for x in w])
            + _rows("snn8", 1, 1, w, [20 + 2 * x for x in w]) + _rows("snn8", 1, 4, w, [20 + 3 * x for x in w]))
    c = bench_scaling.curves(rows)
    assert c[("cortex-m4f", "snn8", 1, 1)]["slope"] > c[("cortex-m4f", "mlp-int8", 1, 1)]["slope"]
    assert bench_scaling.marginal_sentences(rows, ["cortex-m4f"], ["snn8", "mlp-int8"]) == [
        "On cortex-m4f with one hidden layer, one more hidden neuron between widths 128 and 256 costs "
        "(instructions per action) snn8 2-3 (T = 1, 4), mlp-int8 8: every spiking family's below mlp-int8's."]
    worse = rows + _rows("snn8-hdc", 1, 2, w, [9 * x for x in w])
    assert bench_scaling.marginal_sentences(worse, ["cortex-m4f"], ["snn8", "snn8-hdc", "mlp-int8"])[0].endswith(
        "snn8-hdc 9 (T = 2), mlp-int8 8: above mlp-int8's: snn8-hdc.")
    short = worse + _rows("mlp-fp32", 1, 1, w[:4], [50 * x for x in w[:4]])  # did not build at 256
    assert "mlp-fp32 50 (widths 64-128)" in bench_scaling.marginal_sentences(
        short, ["cortex-m4f"], ["snn8", "mlp-int8", "mlp-fp32"])[0]
