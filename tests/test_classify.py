"""Classifiers (the paper's section 5.2) through the control pipeline: train-classifier on
scikit-learn's digits, the shipped examples/digits models against the targets docs/classification.md states, the
C bit-exact on the whole test set and random inputs, on the host and on a Cortex-M core,
evaluate's accuracy and confusion matrix, report's energy ratio, and the errors."""

import json
import shutil
import subprocess

import numpy as np
import pytest
import torch

import hypersnn_codegen
from conftest import ROOT, run_cli
from hypersnn_codegen.model import checkpoint
from hypersnn_codegen.codegen.render import render
from hypersnn_codegen.evaluation.evaluate import classifier_data, evaluate_model
from hypersnn_codegen.evaluation.report import report
from hypersnn_codegen.training.train_classifier import validation_split
from hypersnn_codegen.evaluation.verify import verify

DIGITS = ROOT / "examples" / "digits"
SNN = DIGITS / "snn8-hdc.pt"
MLP = DIGITS / "mlp-fp32.pt"
STRICT = ["-Wall", "-Wextra", "-Wpedantic", "-Werror"]


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """Two quick trainings with the same seed, and one with another."""
    d = tmp_path_factory.mktemp("classify")
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        r = run_cli("train-classifier", "--data", "digits", "--config", "snn8-hdc", "--T", "2", "--hidden", "32",
                    "--seed", seed, "--quick", "--quiet", "--out", d / f"{name}.pt")
        assert r.returncode == 0, r.stderr
    return d


def _same(x, y) -> bool:
    if isinstance(x, dict):
        return x.keys() == y.keys() and all(_same(x[k], y[k]) for k in x if k != "metadata")
    if isinstance(x, list):
        return len(x) == len(y) and all(_same(i, j) for i, j in zip(x, y))
    if isinstance(x, torch.Tensor):
        return x.dtype == y.dtype and torch.equal(x, y)
    return x == y


def test_train_classifier_writes_the_control_checkpoint_format(quick, tmp_path):
    ck = checkpoint.read(quick / "a.pt")  # validates every field
    assert ck["task"] == "classify:digits" and ck["config"] == "snn8-hdc" and ck["T"] == 2
    assert ck["architecture"] == {"n_inputs": 64, "hidden": [32], "n_actions": 10, "output": "hdc"}
    meta = ck["metadata"]
    assert meta["data"] == "digits" and meta["test_samples"] == 450
    assert [s["name"] for s in meta["stages"]] == ["student", "snn", "hdc"]
    assert all(0 <= s["val_accuracy"] <= 100 for s in meta["stages"])
    # export takes it unchanged
    r = run_cli("export", quick / "a.pt", "--out", tmp_path / "c")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "c" / "a.h").exists()


def test_same_seed_same_classifier(quick):
    a, b, c = (torch.load(quick / f"{n}.pt", weights_only=True) for n in "abc")
    assert _same(a, b)
    assert not _same(a, c)


def test_validation_split_is_stratified_disjoint_and_seeded():
    y = np.repeat(np.arange(5), [10, 20, 3, 1, 7])
    fit, val = validation_split(y, 0.2, seed=1)
    assert np.intersect1d(fit, val).size == 0 and fit.size + val.size == y.size
    assert set(y[val]) == {0, 1, 2, 4}  # a class with one sample stays in the fit part
    assert np.array_equal(val, validation_split(y, 0.2, seed=1)[1])
    assert not np.array_equal(val, validation_split(y, 0.2, seed=2)[1])


def test_shipped_digits_models_meet_the_accuracy_targets():
    """snn8-hdc >= 95% on the test set and within 2 points of the same network in mlp-fp32;
    evaluate reproduces the accuracy train-classifier recorded."""
    snn, mlp = checkpoint.read(SNN), checkpoint.read(MLP)
    assert snn["architecture"]["hidden"] == mlp["architecture"]["hidden"]
    acc_snn, acc_mlp = snn["metadata"]["test_accuracy"], mlp["metadata"]["test_accuracy"]
    assert acc_snn >= 95.0 and acc_snn >= acc_mlp - 2.0
    for path, acc in ((SNN, acc_snn), (MLP, acc_mlp)):
        r = evaluate_model(str(path))
        assert r["accuracy"] == acc and r["samples"] == 450
        confusion = np.asarray(r["confusion"])
        assert confusion.sum() == 450 and 100 * np.trace(confusion) / 450 == pytest.approx(acc, abs=1e-9)
        # the test set is disjoint from the training set
        ds = classifier_data(checkpoint.read(path))
        train_rows = {row.tobytes() for row in ds.x_train}
        assert sum(row.tobytes() in train_rows for row in ds.x_test) < 0.05 * len(ds.x_test)  # digits has duplicates


@pytest.mark.parametrize("path", [SNN, MLP], ids=lambda p: p.stem)
def test_shipped_digits_c_bit_exact_on_test_set_and_random_inputs(path, gcc):
    r = verify(str(path), random_inputs=50_000, progress=False, log=lambda *a: None)
    assert r["test_samples"] == 450 and r["mismatches"] == 0
    assert r["random_mismatches"] == 0 and r["edge_mismatches"] == 0 and r["edge_inputs"] > 1000
    assert r["test_accuracy"] == checkpoint.read(path)["metadata"]["test_accuracy"]


def test_a_changed_weight_is_caught_on_the_test_set(tmp_path, gcc):
    ck = checkpoint.read(SNN)
    model = checkpoint.build_model(ck)
    from hypersnn_codegen.backends.host_c import CompiledModel
    from hypersnn_codegen.evaluation.verify import Comparison, compare

    compiled = CompiledModel(model, "digits")
    model.hidden[0].weight[3, 20] += 1 if model.hidden[0].weight[3, 20] < 127 else -1
    cmp = Comparison()
    compare(model, compiled, classifier_data(ck).x_test, cmp)
    assert cmp.mismatches > 0


def test_evaluate_c_backend_prints_confusion_and_writes_png(tmp_path):
    out = tmp_path / "eval.json"
    r = run_cli("evaluate", SNN, MLP, "--backend", "c", "--plots", tmp_path / "plots", "--json", out)
    assert r.returncode == 0, r.stderr
    assert "confusion matrix on 450 test samples" in r.stdout and "| true \\ predicted |" in r.stdout
    results = json.loads(out.read_text())["results"]
    for res, path in zip(results, (SNN, MLP)):
        assert res["backend"] == "c" and res["accuracy"] == checkpoint.read(path)["metadata"]["test_accuracy"]
        png = tmp_path / "plots" / f"{path.stem}-c-confusion.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_gives_the_energy_ratio_to_mlp_fp32():
    result = report([str(SNN), str(MLP)])
    snn, mlp = result["models"]
    assert mlp["energy_vs_baseline"] == 1.0
    assert 0 < snn["energy_vs_baseline"] < 0.5
    assert snn["energy_vs_baseline"] == pytest.approx(snn["total_energy_pj"] / mlp["total_energy_pj"])
    assert snn["accuracy"]["accuracy"] == checkpoint.read(SNN)["metadata"]["test_accuracy"]
    measured = report([str(SNN), str(MLP)], spike_rate="measured")
    assert measured["models"][0]["accuracy"]["samples"] == 450
    assert measured["models"][0]["total_energy_pj"] <= measured["models"][0]["worst_total_energy_pj"]


@pytest.mark.parametrize("compiler,std", [("gcc", "-std=c99"), ("clang", "-std=c99"), ("g++", "-std=c++17")])
def test_digits_headers_compile_strictly_two_tus_and_agree(compiler, std, tmp_path):
    """The control policies' compile checks for the digits models: strict warnings, two
    translation units and two models in one program; the program's action on a test
    sample is the reference's."""
    if shutil.which(compiler) is None:
        pytest.fail(f"{compiler} is required (the README's test command installs it)")
    snn, mlp = hypersnn_codegen.load(SNN), hypersnn_codegen.load(MLP)
    for model, name in ((snn, "digits"), (mlp, "base")):
        (tmp_path / name).mkdir()
        for fname, text in render(model, name).items():
            (tmp_path / name / fname).write_text(text)
    x = classifier_data(checkpoint.read(SNN)).x_test[7]
    sample = ", ".join(float(v).hex() + "f" for v in x)  # exact: C99 and C++17 hex float literals
    ext = "cpp" if compiler == "g++" else "c"
    (tmp_path / f"a.{ext}").write_text('#include "digits.h"\n#include "base.h"\nint use_a(const float *x);\n'
                                       "int use_a(const float *x) { return digits_act(x) + 16 * base_act(x); }\n")
    (tmp_path / f"main.{ext}").write_text(
        '#include "digits.h"\nint use_a(const float *x);\n'
        f"static const float sample[DIGITS_N_INPUTS] = {{{sample}}};\n"
        "int main(void) { int a = use_a(sample);\n"
        f"  return (a % 16 == {snn.act(x)} && a / 16 == {mlp.act(x)} && digits_act(sample) == a % 16) ? 0 : 1; }}\n")
    flags = [std, "-O2", *STRICT]
    if ext == "c":
        flags += ["-Wconversion", "-Wsign-conversion", "-Wshadow", "-Wdouble-promotion", "-Wcast-qual",
                  "-Wstrict-prototypes"]
    exe = tmp_path / "prog"
    proc = subprocess.run([compiler, *flags, "-I", str(tmp_path / "digits"), "-I", str(tmp_path / "base"),
                           str(tmp_path / f"a.{ext}"), str(tmp_path / f"main.{ext}"), "-o", str(exe)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert subprocess.run([str(exe)]).returncode == 0


def test_digits_bit_exact_on_cortex_m0plus():
    for tool in ("arm-none-eabi-gcc", "qemu-system-arm"):
        if shutil.which(tool) is None:
            pytest.fail(f"{tool} is required (bash scripts/setup-env.sh installs it)")
    from hypersnn_codegen.evaluation.on_target import run_mcu

    r = run_mcu(str(SNN), "cortex-m0plus", ["trace", "random"], random_count=500)
    assert r["inputs"] == {"trace": 450, "random": 500}  # "trace": the whole test set
    assert r["mismatches"] == 0 and r["flash_bytes"] > 0 and r["instructions_per_inference"] > 0


def _har(tmp_path, rows=12):
    """A small UCI-HAR folder (561 features, labels 1..6) in the published layout."""
    rng = np.random.default_rng(0)
    for part in ("train", "test"):
        (tmp_path / part).mkdir(parents=True)
        x = rng.uniform(-1, 1, (rows, 561))
        (tmp_path / part / f"X_{part}.txt").write_text(
            "".join("".join(f" {v:.7e}" for v in row) + "\n" for row in x))
        (tmp_path / part / f"y_{part}.txt").write_text("".join(f"{1 + i % 6}\n" for i in range(rows)))
    return tmp_path


@pytest.mark.parametrize("args,expected", [
    (["train-classifier", "--data", "no-such-source", "--out", "{tmp}/m.pt"], "digits"),
    (["train-classifier", "--data", "uci-har:{tmp}/missing", "--out", "{tmp}/m.pt"], "missing"),
    (["train-classifier", "--data", "digits", "--hidden", "0", "--out", "{tmp}/m.pt"], "--hidden"),
    (["train-classifier", "--data", "digits", "--hidden", "a,b", "--out", "{tmp}/m.pt"], "--hidden"),
    (["train-classifier", "--data", "digits", "--config", "snn4", "--out", "{tmp}/m.pt"], "--config"),
    (["train-classifier", "--data", "digits", "--config", "mlp-fp32", "--T", "2", "--out", "{tmp}/m.pt"], "--T"),
    (["evaluate", str(SNN), "--data", "uci-har:{har}"], "561 features"),
    (["verify", str(SNN), "--data", "uci-har:{har}"], "561 features"),
    (["robustness", str(SNN), "--out", "{tmp}/rob"], "classify:digits"),
    (["mpc", str(SNN)], "classify:digits"),
])
def test_classifier_errors_are_one_line(args, expected, tmp_path):
    har = _har(tmp_path / "har")
    r = run_cli(*[a.format(tmp=tmp_path, har=har) for a in args])
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hypersnn-codegen: error:") and expected in lines[0], r.stderr
    assert not (tmp_path / "m.pt").exists()


def test_shipped_snn8_hdc_is_what_its_recorded_command_trains(tmp_path):
    """The shipped checkpoint is reproducible: its metadata's command, run again with
    another --out, gives the same tensors."""
    import shlex

    from hypersnn_codegen.training.provenance import cpu_fingerprint

    ck = torch.load(SNN, weights_only=True)
    trained_on = ck["metadata"]["versions"].get("cpu")
    if trained_on is None:
        pytest.skip("the shipped model records no CPU fingerprint (trained before they were recorded)")
    if trained_on != cpu_fingerprint():
        # float training rounds differently on another processor or kernel set (MKL and
        # torch dispatch by CPU); test_same_seed_same_classifier holds on every machine
        pytest.skip(f"the shipped model was trained on a CPU of fingerprint {trained_on!r}; "
                    f"this one is {cpu_fingerprint()!r}")
    args = shlex.split(ck["metadata"]["command"])[1:]
    args[args.index("--out") + 1] = str(tmp_path / "again.pt")
    r = run_cli(*args)
    assert r.returncode == 0, r.stderr
    assert _same(ck, torch.load(tmp_path / "again.pt", weights_only=True))
