"""Hostile and broken inputs to the command line (issue 7, items 1 and 5).

Every bad checkpoint or model name must give exit status 2, exactly one line on stderr that
names the problem (for a field: its dotted name) and write nothing. Each case builds its file
in tmp_path: a shipped checkpoint loaded with weights_only=True, mutated and saved again, or
raw bytes. Text from a checkpoint that reaches the header must stay inside its comment.
"""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest
import torch

from conftest import ROOT, run_cli

EXAMPLES = ROOT / "examples"


def _shipped(rel: str) -> dict:
    return torch.load(EXAMPLES / rel, weights_only=True)


def _mutated(source: str, mutate):
    """A case builder: the shipped checkpoint `source`, changed by mutate(ck) in place."""
    def build(d, name="bad.pt"):
        ck = _shipped(source)
        mutate(ck)
        path = d / name
        torch.save(ck, path)
        return path
    return build


def _raw(data: bytes):
    def build(d, name="bad.pt"):
        path = d / name
        path.write_bytes(data)
        return path
    return build


def _saved(obj):
    def build(d, name="bad.pt"):
        path = d / name
        torch.save(obj() if callable(obj) else obj, path)
        return path
    return build


def _set(path: str, value):
    """mutate(ck): set the field at a dotted path ("int_params.hidden[0].weight") to value,
    or delete it when value is _DELETE; value may be a function of the old value."""
    def mutate(ck):
        *parents, last = re.findall(r"[^.\[\]]+", path)
        node = ck
        for key in parents:
            node = node[int(key)] if key.isdigit() else node[key]
        key = int(last) if last.isdigit() else last
        if value is _DELETE:
            del node[key]
        else:
            node[key] = value(node[key]) if callable(value) else value
    return mutate


_DELETE = object()


def _both(*mutations):
    def mutate(ck):
        for m in mutations:
            m(ck)
    return mutate


def _at(index, v):
    """A tensor mutation: a copy with tensor[index] = v."""
    def change(t):
        t = t.clone()
        t[index] = v
        return t
    return change


def _missing_file(d, name="bad.pt"):
    return d / "no-such-model.pt"


def _directory(d, name="bad.pt"):
    (d / "model.pt").mkdir()
    return d / "model.pt"


def _truncated(d, name="bad.pt"):
    data = (EXAMPLES / "cartpole" / "snn8-hdc.pt").read_bytes()
    return _raw(data[: len(data) // 2])(d, name)


def _linear_module():
    torch.manual_seed(0)
    return torch.nn.Linear(4, 2)


def _uint64_weight(t):
    a = np.zeros(tuple(t.shape), dtype=np.uint64)
    a[0, 0] = 2**64 - 1  # -1 once cast to int64: must not slip through as a small weight
    return torch.from_numpy(a)


def _overflowing(ck):
    """32-bit weights at their maximum, 32-bit inputs, T = 64 and big thresholds: the
    embedding layer's worst case is about 2^69."""
    layer = ck["int_params"]["hidden"][0]
    layer["weight"] = torch.full_like(layer["weight"], 2**31 - 1)
    layer["threshold"] = torch.full_like(layer["threshold"], 2**40)
    ck["T"] = 64


def _recompressed(d, name="bad.pt"):
    """The shipped checkpoint with its records DEFLATE-compressed (torch.save stores them):
    a compressed record could inflate to gigabytes inside the reader."""
    import zipfile

    path = d / name
    with zipfile.ZipFile(EXAMPLES / "cartpole" / "snn8-hdc.pt") as src, \
            zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            dst.writestr(info.filename, src.read(info.filename))
    return path


def _shared_layers(ck):
    """2,000 hidden layers that are one dict shared through the pickle memo (a 17 KB file
    that would make gcc compile 2,000 layers)."""
    layer = ck["int_params"]["hidden"][0]
    ck["architecture"]["hidden"] = [10] * 2000
    ck["int_params"]["hidden"] = [layer] * 2000
    ck["float_params"]["hidden"] = [ck["float_params"]["hidden"][0]] * 2000


def _dag(depth, width):
    node = [0]
    for _ in range(depth):
        node = [node] * width  # each level shares the one below: width**depth leaves
    return node


def _link(target):
    def build(d, name="bad.pt"):
        path = d / name
        path.symlink_to(target)
        return path
    return build


def _fifo(d, name="bad.pt"):
    import os

    path = d / name
    os.mkfifo(path)
    return path


# id: (builder, substrings the one stderr line must contain)
CASES = {
    # work out of proportion to the file (issue 17, item 4)
    "stride-0-tensor-of-4e7-elements": (_mutated("cartpole/snn8-hdc.pt", _set(
        "float_params.hidden.0.weight", torch.zeros(1).expand(10**7, 4))),
        ["float_params.hidden[0].weight", "40000000 elements", "at most"]),
    "stride-0-view": (_mutated("cartpole/snn8-hdc.pt", _set(
        "float_params.hidden.0.weight", torch.zeros(1).expand(10, 4))),
        ["float_params.hidden[0].weight", "strided view"]),
    "compressed-record": (_recompressed, ["refused", "is compressed"]),
    "2000-shared-layers": (_mutated("cartpole/snn8-hdc.pt", _shared_layers),
                           ["2000 hidden layers", "at most 64"]),
    "metadata-dag-2^40-leaves": (_mutated("cartpole/snn8-hdc.pt", _set("metadata.notes", _dag(40, 2))),
                                 ["metadata.notes", "nests more than"]),
    "metadata-dag-4^12-leaves": (_mutated("cartpole/snn8-hdc.pt", _set("metadata.notes", _dag(12, 4))),
                                 ["more than 100000 objects"]),
    "string-of-10000-characters": (_mutated("cartpole/snn8-hdc.pt", _set("metadata.command", "x" * 10000)),
                                   ["metadata.command", "10000 characters"]),
    "symlink-to-dev-zero": (_link("/dev/zero"), ["not a regular file"]),
    "fifo": (_fifo, ["not a regular file"]),
    # metadata that commands echo (report: eval_reward_*, test_accuracy)
    "string-eval-reward": (_mutated("cartpole/snn8-hdc.pt", _set("metadata.eval_reward_mean", "high")),
                           ["'metadata.eval_reward_mean'", "expected a finite number"]),
    "nan-eval-reward": (_mutated("cartpole/snn8-hdc.pt", _set("metadata.eval_reward_mean", float("nan"))),
                        ["'metadata.eval_reward_mean'", "expected a finite number"]),
    "accuracy-above-100": (_mutated("digits/snn8-hdc.pt", _set("metadata.test_accuracy", 1e9)),
                           ["'metadata.test_accuracy'", "0..100"]),
    "data-not-a-string": (_mutated("digits/snn8-hdc.pt", _set("metadata.data", ["digits"])),
                          ["'metadata.data'", "expected str"]),
    # the sensor noise a model was trained under (evaluate and robustness print it; issue 22, item 1)
    "train-noise-not-a-list": (_mutated("cartpole/snn8-hdc.pt", _set("metadata.train_noise", "gaussian:0.05")),
                               ["'metadata.train_noise'", "expected a list"]),
    "train-noise-empty": (_mutated("cartpole/snn8-hdc.pt", _set("metadata.train_noise", [])),
                          ["'metadata.train_noise'", "expected a list of 1 to 4"]),
    "train-noise-five-entries": (_mutated("cartpole/snn8-hdc.pt", _set("metadata.train_noise",
                                                                       [{"kind": "gaussian", "level": 0.1}] * 5)),
                                 ["'metadata.train_noise'", "expected a list of 1 to 4"]),
    "train-noise-unknown-kind": (_mutated("cartpole/snn8-hdc.pt", _set("metadata.train_noise",
                                                                       [{"kind": "pink", "level": 0.1}])),
                                 ["'metadata.train_noise[0].kind'", "'pink'", "expected one of"]),
    "train-noise-kind-twice": (_mutated("cartpole/snn8-hdc.pt", _set("metadata.train_noise", [
        {"kind": "uniform", "level": 0.1}, {"kind": "uniform", "level": 0.2}])),
        ["'metadata.train_noise[1].kind'", "at most once"]),
    "train-noise-level-above-10": (_mutated("cartpole/snn8-hdc.pt", _set("metadata.train_noise",
                                                                         [{"kind": "jitter", "level": 10.5}])),
                                   ["'metadata.train_noise[0].level'", "(0, 10]"]),
    "train-noise-nan-level": (_mutated("cartpole/snn8-hdc.pt", _set("metadata.train_noise",
                                                                    [{"kind": "jitter", "level": float("nan")}])),
                              ["'metadata.train_noise[0].level'", "finite"]),
    "train-noise-level-is-a-string": (_mutated("cartpole/snn8-hdc.pt", _set("metadata.train_noise",
                                                                            [{"kind": "jitter", "level": "0.1"}])),
                                      ["'metadata.train_noise[0].level'", "(0, 10]"]),
    "train-noise-extra-key": (_mutated("cartpole/snn8-hdc.pt", _set("metadata.train_noise",
                                                                    [{"kind": "jitter", "level": 0.1, "x": 1}])),
                              ["'metadata.train_noise[0]'", "expected {'kind'"]),
    # a task id is data: never "module:EnvId", which Gymnasium would import (issue 17, item 1)
    "task-with-module-prefix": (_mutated("cartpole/snn8-hdc.pt", _set("task", "evil_env:CartPole-v1")),
                                ["'task'", "never imported"]),
    "task-path": (_mutated("cartpole/snn8-hdc.pt", _set("task", "../evil:x")), ["'task'"]),
    # the file itself
    "missing-file": (_missing_file, ["no-such-model.pt", "no such file"]),
    "empty-file": (_raw(b""), ["empty"]),
    "truncated-file": (_truncated, ["not a readable checkpoint"]),
    "random-bytes": (_raw(np.random.default_rng(17).bytes(4096)), ["not a readable checkpoint"]),
    "directory": (_directory, ["is a directory"]),
    # other things torch can save
    "other-tool-state-dict": (_saved(lambda: _linear_module().state_dict()),
                              ["not a hypersnn-codegen checkpoint", "'format'"]),
    "other-tool-whole-module": (_saved(_linear_module), ["refused"]),
    "other-tool-list": (_saved([torch.zeros(3)]), ["not a hypersnn-codegen checkpoint", "list"]),
    "format-is-a-tensor": (_mutated("cartpole/snn8-hdc.pt", _set("format", torch.zeros(40, 40))),
                           ["not a hypersnn-codegen checkpoint", "tensor of shape (40, 40)"]),
    # the schema
    "format-version-2": (_mutated("cartpole/snn8-hdc.pt", _set("format_version", 2)),
                         ["'format_version' is 2", "version 1"]),
    "format-version-string": (_mutated("cartpole/snn8-hdc.pt", _set("format_version", "1")),
                              ["'format_version' has type str, expected int"]),
    "missing-T": (_mutated("cartpole/snn8-hdc.pt", _set("T", _DELETE)), ["'T' is missing"]),
    "missing-int_params": (_mutated("cartpole/snn8-hdc.pt", _set("int_params", _DELETE)),
                           ["'int_params' is missing"]),
    "missing-threshold": (_mutated("cartpole/snn8-hdc.pt", _set("int_params.hidden[0].threshold", _DELETE)),
                          ["'int_params.hidden[0].threshold' is missing"]),
    "config-output-mismatch": (_mutated("cartpole/snn8-hdc.pt", _set("architecture.output", "linear")),
                               ["'architecture.output' is 'linear'", "snn8-hdc"]),
    # dtypes and values
    "float-integer-weight": (_mutated("cartpole/snn8-hdc.pt",
                                      _set("int_params.hidden[0].weight", lambda t: t.float())),
                             ["'int_params.hidden[0].weight' has dtype torch.float32, expected an integer"]),
    "int-float-weight": (_mutated("cartpole/snn8-hdc.pt",
                                  _set("float_params.hidden[0].weight", lambda t: t.long())),
                         ["'float_params.hidden[0].weight' has dtype torch.int64, expected a float"]),
    "sparse-float-weight": (_mutated("cartpole/snn8-hdc.pt",
                                     _set("float_params.hidden[0].weight", lambda t: t.to_sparse())),
                            ["'float_params.hidden[0].weight' is not a plain dense tensor"]),
    "nan-float-weight": (_mutated("cartpole/snn8-hdc.pt", _set("float_params.hidden[0].weight",
                                                               _at((2, 1), float("nan")))),
                         ["'float_params.hidden[0].weight' contains NaN at [2, 1]"]),
    "inf-float-bias": (_mutated("cartpole/mlp-fp32.pt", _set("float_params.output.bias",
                                                             _at(1, float("inf")))),
                       ["'float_params.output.bias' contains infinity at [1]"]),
    "float64-beyond-float32": (_mutated("cartpole/mlp-fp32.pt", _set("float_params.output.weight",
                                                                     lambda t: _at((0, 0), 1e300)(t.double()))),
                               ["'float_params.output.weight' contains a value beyond the float32 range"]),
    "input-scale-not-from-range": (_mutated("cartpole/snn8-hdc.pt", _set("input_scale", lambda t: t * 2)),
                                   ["'input_scale' has", "/ input_range"]),
    "weight-outside-8-bits": (_mutated("cartpole/snn8-hdc.pt", _set("int_params.hidden[0].weight",
                                                                    _at((9, 3), 128))),
                              ["'int_params.hidden[0].weight' has 128 at [9, 3], outside the 8-bit range"]),
    "weight-int64-min": (_mutated("cartpole/snn32.pt", _set("int_params.hidden[0].weight",
                                                            _at((0, 0), -2**63))),
                         ["'int_params.hidden[0].weight' has -9223372036854775808", "32-bit range"]),
    "weight-uint64-wraps": (_mutated("cartpole/snn8.pt", _set("int_params.hidden[0].weight", _uint64_weight)),
                            ["'int_params.hidden[0].weight' has 18446744073709551615", "64-bit"]),
    "bias-outside-8-bits": (_mutated("cartpole/snn8-hdc.pt", _set("int_params.hidden[0].bias", _at(0, -200))),
                            ["'int_params.hidden[0].bias' has -200 at [0], outside the 8-bit range"]),
    "readout-weight-outside-8-bits": (_mutated("cartpole/snn8.pt", _set("int_params.readout.weight",
                                                                        _at((1, 2), 1000))),
                                      ["'int_params.readout.weight' has 1000 at [1, 2], outside the 8-bit"]),
    "threshold-zero": (_mutated("cartpole/snn8-hdc.pt", _set("int_params.hidden[0].threshold", _at(4, 0))),
                       ["'int_params.hidden[0].threshold' has 0 at [4], expected >= 1"]),
    # shapes
    "shapes-mismatch-between-layers": (_mutated("lunarlander/snn8-T4.pt", _set(
        "int_params.hidden[1].weight", torch.zeros(64, 32, dtype=torch.int64))),
        ["'int_params.hidden[1].weight' has shape (64, 32), expected (64, 64)"]),
    "hdc-labels-wrong-length": (_mutated("cartpole/snn8-hdc.pt", _set("hdc.labels",
                                                                      torch.zeros(2, 11, dtype=torch.uint8))),
                                ["'hdc.labels' has shape (2, 11), expected (2, 10)"]),
    "hdc-labels-hold-a-2": (_mutated("cartpole/snn8-hdc.pt", _set("hdc.labels", _at((1, 3), 2))),
                            ["'hdc.labels' has 2 at [1, 3], expected only 0 and 1"]),
    # ranges of the scalars
    "input-bits-1": (_mutated("cartpole/snn8-hdc.pt", _set("input_bits", 1)), ["'input_bits' is 1, expected 2..32"]),
    "input-bits-33": (_mutated("cartpole/snn8-hdc.pt", _set("input_bits", 33)),
                      ["'input_bits' is 33, expected 2..32"]),
    "weight-bits-1": (_mutated("cartpole/snn8-hdc.pt", _set("weight_bits", 1)),
                      ["'weight_bits' is 1, expected 2..32"]),
    "weight-bits-33": (_mutated("cartpole/snn8-hdc.pt", _set("weight_bits", 33)),
                       ["'weight_bits' is 33, expected 2..32"]),
    "T-0": (_mutated("cartpole/snn8-hdc.pt", _set("T", 0)), ["'T' is 0, expected 1..64"]),
    "T-65": (_mutated("cartpole/snn8-hdc.pt", _set("T", 65)), ["'T' is 65, expected 1..64"]),
    # accumulators the C could not hold
    "accumulator-overflows-64-bits": (_mutated("cartpole/snn32.pt", _overflowing),
                                      ["'int_params.hidden[0]' has a worst-case accumulator", "overflows 64 bits"]),
    "threshold-times-T-overflows": (_mutated("lunarlander/snn32-T4.pt", _set(
        "int_params.hidden[1].threshold", lambda t: torch.full_like(t, 2**62))),
        ["'int_params.hidden[1]' has a worst-case accumulator", "overflows 64 bits"]),
}


def _assert_one_line_error(r, work, needles, bad=None):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert len(lines) == 1, r.stderr
    line = lines[0]
    assert line.startswith("hypersnn-codegen: error: "), line
    assert "Traceback" not in r.stderr
    for needle in needles:
        assert needle in line, line
    if bad is not None:
        assert str(bad) in line, line  # which file
    assert list(work.iterdir()) == [], list(work.iterdir())  # no output, no stray temporary


@pytest.fixture
def dirs(tmp_path):
    (tmp_path / "in").mkdir()
    (tmp_path / "work").mkdir()
    return tmp_path / "in", tmp_path / "work"


@pytest.mark.parametrize("case", list(CASES))
def test_export_refuses_bad_checkpoint(case, dirs):
    src, work = dirs
    build, needles = CASES[case]
    bad = build(src)
    r = run_cli("export", bad, "--out", work / "out")
    _assert_one_line_error(r, work, needles, bad)


@pytest.mark.parametrize("case", ["truncated-file", "missing-threshold", "accumulator-overflows-64-bits",
                                  "metadata-dag-4^12-leaves", "string-eval-reward", "task-with-module-prefix",
                                  "compressed-record"])
@pytest.mark.parametrize("command", ["verify", "report"])
def test_other_commands_refuse_bad_checkpoint(command, case, dirs):
    src, work = dirs
    build, needles = CASES[case]
    bad = build(src)
    if command == "verify":
        args = ["verify", bad, "--episodes", "1", "--max-steps", "5", "--random-inputs", "10", "--quiet",
                "--json", work / "v.json"]
    else:
        args = ["report", bad, "--out", work / "report.md"]
    _assert_one_line_error(run_cli(*args), work, needles, bad)


class _RunsCode:
    """Unpickling this (full pickle, not weights_only) creates the marker file."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_pickle_that_would_run_code_is_refused_and_not_run(dirs):
    src, work = dirs
    marker = src / "payload-ran"
    ck = _shipped("cartpole/snn8-hdc.pt")
    ck["metadata"]["note"] = _RunsCode(marker)  # otherwise a valid checkpoint
    bad = src / "evil.pt"
    torch.save(ck, bad)
    assert not marker.exists()
    r = run_cli("export", bad, "--out", work / "out")
    _assert_one_line_error(r, work, ["refused", "would run code"], bad)
    assert not marker.exists()  # the payload did not run
    # and it is a real payload: full unpickling does run it
    loaded = torch.load(bad, weights_only=False)
    loaded["metadata"]["note"].close()
    assert marker.exists()


NAMES = {
    "int": ("int", "keyword"),
    "class": ("class", "keyword"),
    "_Bool": ("_Bool", "keyword"),
    "1abc": ("1abc", "C identifier"),
    "a-b": ("a-b", "C identifier"),
    "space": ("a b", "C identifier"),
    "empty": ("", "C identifier"),
    "non-ascii": ("caf\u00e9", "C identifier"),
    "hsnn_x": ("hsnn_x", "reserved"),
    "HSNN_x": ("HSNN_x", "reserved"),
    "_x": ("_x", "'_'"),
    "100-characters": ("n" * 100, "at most 48"),
}


@pytest.mark.parametrize("case", list(NAMES))
def test_export_refuses_bad_name(case, dirs, example_model_path):
    _, work = dirs
    name, needle = NAMES[case]
    r = run_cli("export", example_model_path, "--out", work / "out", "--name", name)
    _assert_one_line_error(r, work, ["invalid --name", needle])


HOSTILE_TASK = "CartPole-v1 */ int evil; /* x\n#define evil_macro 1\n*/ evil(); // ??/ \\"


def _code_only(text: str) -> str:
    """The C with its comments removed (the header has no string or character literals)."""
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    return re.sub(r"//[^\n]*", " ", text)


@pytest.mark.parametrize("source", ["cartpole/snn8-hdc.pt", "cartpole/mlp-fp32.pt"])
def test_checkpoint_text_cannot_leave_the_comment(source, tmp_path, gcc):
    """The file name is free text that reaches the header's comment (the task id cannot:
    the validator admits only Gymnasium ids, test_export_refuses_bad_checkpoint); and the
    comment filter holds for any text, the hostile task's included."""
    from hypersnn_codegen.codegen.render import comment_text

    filtered = comment_text(HOSTILE_TASK)
    assert "*/" not in filtered and "/*" not in filtered and "\n" not in filtered
    ck = _shipped(source)
    bad = tmp_path / "hostile *_ int evil; _* x\n#error injected.pt"  # a file name cannot hold '/'
    torch.save(ck, bad)
    out = tmp_path / "out"
    r = run_cli("export", bad, "--out", out, "--name", "pole")
    assert r.returncode == 0, r.stderr
    text = (out / "pole.h").read_text()
    model_lines = [l for l in text.splitlines() if l.startswith(" * Model: ")]
    assert len(model_lines) == 1 and "int evil;" in model_lines[0]  # the text arrived, on one line
    code = _code_only(text)
    assert "evil" not in code and "injected" not in code
    assert not re.search(r"^\s*#\s*(error\s+injected|define\s+evil)", text, re.M)
    src = tmp_path / "use.c"
    src.write_text('#include "pole.h"\nint main(void) { float o[POLE_N_INPUTS] = {0}; return pole_act(o); }\n')
    cc = subprocess.run([gcc, "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-I", str(out),
                         "-c", str(src), "-o", str(tmp_path / "use.o")], capture_output=True, text=True)
    assert cc.returncode == 0, cc.stderr


def test_every_shipped_checkpoint_passes_the_stricter_checks():
    from hypersnn_codegen.model.checkpoint import load

    paths = sorted(EXAMPLES.glob("*/*.pt"))
    assert len(paths) >= 20
    for path in paths:
        load(path)  # validates, builds the model and proves its accumulators
