"""Noise-aware training (`train --train-noise`, issue 22 item 1): the spec, the noisy fit data
and episodes, the checkpoint's record, and how evaluate and robustness show it.

One teacher (quick budget, CartPole) is trained once for the module and reused by every run."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import hypersnn_codegen as hs
from conftest import ROOT, checkpoint_values, run_cli
from hypersnn_codegen.envs.tasks import task_for
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.training import noise as train_noise
from hypersnn_codegen.training.budget import QUICK
from hypersnn_codegen.training.noise import TrainNoise, parse

SEED = 4
SPEC = "gaussian:0.05,poisson:0.03"


# ---------------------------------------------------------------------------- the spec

@pytest.mark.parametrize("text,items", [
    ("gaussian:0.05", (("gaussian", 0.05),)),
    ("gaussian:0.05,poisson:0.03", (("gaussian", 0.05), ("poisson", 0.03))),
    ("poisson:0.03,gaussian:0.05", (("gaussian", 0.05), ("poisson", 0.03))),  # canonical order
    (" uniform : 0.1 , jitter:1", (("uniform", 0.1), ("jitter", 1.0))),
    ("jitter:1e-3,uniform:0.2,poisson:0.5,gaussian:1.0",
     (("gaussian", 1.0), ("uniform", 0.2), ("poisson", 0.5), ("jitter", 0.001))),
])
def test_spec_accepted(text, items):
    noise = parse(text)
    assert noise.items == items
    assert parse(noise.text) == noise
    assert noise.metadata() == [{"kind": k, "level": v} for k, v in items]


def test_canonical_text():
    assert parse("poisson:0.03,gaussian:0.050").text == "gaussian:0.05,poisson:0.03"


@pytest.mark.parametrize("text,needle", [
    ("", "expected KIND:LEVEL"),
    ("gaussian", "expected KIND:LEVEL"),
    (":0.05", "expected KIND:LEVEL"),
    ("gaussian:0.05,", "expected KIND:LEVEL"),
    ("gaussian:0.05;poisson:0.03", "level"),
    ("pink:0.05", "noise 'pink'"),
    ("Gaussian:0.05", "noise 'Gaussian'"),
    ("gaussian:0.05,gaussian:0.1", "gaussian given twice"),
    ("gaussian:0", "0 < level <= 10"),
    ("gaussian:-0.1", "0 < level <= 10"),
    ("gaussian:10.5", "0 < level <= 10"),
    ("gaussian:nan", "0 < level <= 10"),
    ("gaussian:inf", "0 < level <= 10"),
    ("gaussian:high", "0 < level <= 10"),
    ("gaussian:0.05:1", "0 < level <= 10"),
])
def test_spec_refused(text, needle):
    with pytest.raises(HypersnnError, match="--train-noise") as e:
        parse(text)
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_cli_refuses_a_bad_spec_in_one_line(tmp_path):
    r = run_cli("train", "--env", "CartPole-v1", "--out", tmp_path / "m.pt", "--train-noise", "gaussian:5")
    assert r.returncode == 2
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "--train-noise gaussian:5: above 0.09" in lines[0], r.stderr
    assert not (tmp_path / "m.pt").exists()


def test_api_refuses_a_bad_spec(tmp_path):
    for bad, needle in ((0.05, "expected a string"), ("uniform:12", "train_noise='uniform:12'")):
        with pytest.raises(HypersnnError, match=needle):
            hs.train(env="CartPole-v1", out=tmp_path / "m.pt", quick=True, train_noise=bad)
    assert not (tmp_path / "m.pt").exists()


# ---------------------------------------------------------------------------- the noisy data

class StubTeacher:
    """act: the sign of the first input; margins: |second input| + 0.1."""

    def act(self, obs):
        return (np.asarray(obs)[:, 0] > 0).astype(np.int64)

    def margins(self, obs):
        return np.abs(np.asarray(obs)[:, 1]) + 0.1


def _source(spec: str, env: str = "CartPole-v1", n: int = 20_000):
    from hypersnn_codegen.training.train import DaggerData, dagger_source

    task = task_for(env)
    rng = np.random.default_rng(0)
    width = 4 if env == "CartPole-v1" else 6
    data = DaggerData()
    data.add(rng.uniform(-0.5, 0.5, (n, width)))
    noise = parse(spec) if spec else None
    return dagger_source(StubTeacher(), data, task, SEED, np.random.default_rng(1), QUICK, 2, noise), data, task


def _is_multiple(x, step):
    return np.abs(x / step - np.round(x / step)) < 1e-3


def test_fit_data_inputs_are_noisy_and_the_teacher_labels_them():
    source, data, _ = _source(SPEC)
    clean = np.concatenate(data.obs)
    x, y, w = source.fit_data()
    # the teacher's action and weight on what the sensors show, not on the clean state
    shown = x.numpy()
    want_y, want_w = StubTeacher().act(shown), StubTeacher().margins(shown)
    assert np.array_equal(y.numpy(), want_y) and not np.array_equal(y.numpy(), StubTeacher().act(clean))
    assert np.allclose(w.numpy(), np.clip(want_w / want_w.mean(), 0, 10))
    diff = shown.astype(np.float64) - clean
    # every state but the few whose four Poisson draws were all 0 (e^-4 of them)
    assert x.dtype == torch.float32 and np.mean(np.abs(diff).max(axis=1) > 0) > 0.98
    # each state got one kind: Poisson's noise is >= 0 and a multiple of 0.03, Gaussian's is not
    poisson = np.all(_is_multiple(diff, 0.03) & (diff > -1e-6), axis=1)
    assert 0.45 < poisson.mean() < 0.55
    assert np.allclose(diff[~poisson].std(axis=0), 0.05, rtol=0.05)
    x2, y2, _ = source.fit_data()  # fresh noise at every call, labelled again
    assert not np.array_equal(x.numpy(), x2.numpy())
    assert np.array_equal(y2.numpy(), StubTeacher().act(x2.numpy()))
    assert np.array_equal(np.concatenate(data.obs), clean)  # the stored states stay clean
    xl, yl, wl = source.labelled()  # the HDC stage's labelled states: noisy and labelled the same way
    assert isinstance(xl, np.ndarray) and np.array_equal(yl, StubTeacher().act(xl))
    assert np.allclose(wl, np.clip(StubTeacher().margins(xl) / StubTeacher().margins(xl).mean(), 0, 10))
    assert not np.array_equal(xl, clean.astype(np.float32)) and not np.array_equal(xl, x2.numpy())


@pytest.mark.parametrize("kind", ["gaussian", "uniform", "poisson", "jitter"])
def test_each_kind_is_the_robustness_definition(kind):
    level = 0.1
    source, data, _ = _source(f"{kind}:{level}")
    diff = source.fit_data()[0].numpy().astype(np.float64) - np.concatenate(data.obs)
    if kind == "gaussian":
        assert np.allclose(diff.std(axis=0), level, rtol=0.05) and np.allclose(diff.mean(axis=0), 0, atol=0.005)
    elif kind == "uniform":
        assert np.all(np.abs(diff) <= level + 1e-6) and np.allclose(np.abs(diff).max(axis=0), level, rtol=0.01)
    elif kind == "poisson":
        assert np.all(diff > -1e-6) and np.all(_is_multiple(diff, level))
        assert np.allclose(diff.mean(axis=0), level, rtol=0.05)
    else:  # the cumulative sum over the vector: input j's variance is (j + 1) level^2
        assert np.allclose(diff.std(axis=0), level * np.sqrt(np.arange(1, 5)), rtol=0.05)


def test_acrobot_noise_uses_its_relative_scale():
    source, data, task = _source("gaussian:0.5", "Acrobot-v1")
    diff = source.fit_data()[0].numpy().astype(np.float64) - np.concatenate(data.obs)
    assert task.noise_scale == (0.1, 0.1, 0.1, 0.1, 0.4, 0.9)
    assert np.allclose(diff.std(axis=0), 0.5 * np.array(task.noise_scale), rtol=0.05)


def test_student_acts_on_noisy_observations_and_the_clean_states_are_stored():
    source, data, _ = _source("poisson:0.2", n=10)
    seen = []

    def policy(obs):
        seen.append(obs.copy())
        return np.zeros(len(obs), dtype=np.int64)

    source.grow(policy)
    stored, shown = data.obs[-1], np.concatenate(seen)
    assert stored.shape == shown.shape
    diff = shown.astype(np.float64) - stored
    assert np.any(diff != 0) and np.all(diff > -1e-6) and np.all(_is_multiple(diff, 0.2))


def test_validation_runs_clean_and_under_the_same_noise_in_every_run():
    from hypersnn_codegen.training.episodes import validate

    source, _, task = _source("poisson:0.2", n=10)
    runs = []

    def recording(obs):
        runs[-1].append(obs.copy())
        return (obs[:, 2] > 0).astype(np.int64)

    for validation in (source.validate, source.validate, lambda p: validate(p, task, SEED, QUICK.validation)):
        runs.append([])
        validation(recording)
    both, again, clean = (np.concatenate(r) for r in runs)
    assert np.array_equal(both, again)
    n = QUICK.validation
    first_both, first_clean = runs[0][0].astype(np.float64), runs[2][0]
    assert first_both.shape == (2 * n, first_clean.shape[1])
    # the clean episodes are exactly clean validation's; the noisy ones start from the same states
    assert np.array_equal(first_both[:n], first_clean)
    first = first_both[n:] - first_clean
    assert np.any(first != 0) and np.all(first > -1e-6) and np.all(_is_multiple(first, 0.2))


# ---------------------------------------------------------------------------- whole runs


def _same(a: dict, b: dict, ignore=()) -> bool:
    fa, fb = checkpoint_values(a), checkpoint_values(b)
    for k in ignore:
        fa.pop(k, None), fb.pop(k, None)
    return fa.keys() == fb.keys() and all(
        torch.equal(fa[k], fb[k]) if isinstance(fa[k], torch.Tensor) else fa[k] == fb[k] for k in fa)


def _train(out, teacher, **kw):
    from hypersnn_codegen.training.train import train

    kw.setdefault("config", "snn8-hdc")
    kw.setdefault("log", lambda *_: None)
    return train("CartPole-v1", str(out), seed=SEED, teacher_path=str(teacher), progress=False,
                 budget=QUICK, **kw)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("train_noise")
    teacher = d / "teacher.pt"
    _train(d / "clean.pt", teacher)  # trains and stores the teacher
    r = run_cli("train", "--env", "CartPole-v1", "--quick", "--seed", SEED, "--teacher", teacher, "--quiet",
                "--train-noise", SPEC, "--out", d / "noisy.pt")
    assert r.returncode == 0, r.stderr
    return {"dir": d, "teacher": teacher, "clean": d / "clean.pt", "noisy": d / "noisy.pt"}


def test_a_validation_run_tells_nothing_when_every_noisy_episode_fails_alike():
    from hypersnn_codegen.training.episodes import NoisySignal

    signal = NoisySignal()
    signal.see(np.array([-110.0, -120.0]), np.array([-200.0, -200.0]))  # all at the cap: no signal
    assert signal.warning(SPEC) is not None and "1 of 1" in signal.warning(SPEC)
    signal.see(np.array([-110.0, -120.0]), np.array([-150.0, -200.0]))  # noisy rewards differ
    signal.see(np.array([2000.0, 2000.0]), np.array([2000.0, 2000.0]))  # all solved: no failure
    signal.see(np.array([-200.0, -200.0]), np.array([-200.0, -200.0]))  # clean as bad: a bad round
    assert (signal.runs, signal.flat) == (4, 1) and signal.warning(SPEC) is None  # under half
    signal.see(np.array([-90.0, -100.0]), np.array([-500.0, -500.0]))
    assert (signal.runs, signal.flat) == (5, 2) and signal.warning(SPEC) is None
    assert NoisySignal().warning(SPEC) is None  # no run yet
    signal.see(np.array([-90.0, -100.0]), np.array([-500.0, -500.0]))
    line = signal.warning(SPEC)
    assert line.startswith("warning: under the training noise gaussian:0.05,poisson:0.03, 3 of 6 ")
    assert "(-500.0," in line and "\n" not in line and "Choosing the level" in line


def test_train_warns_when_the_noisy_validation_told_nothing(runs, tmp_path, monkeypatch):
    """Every noisy validation episode made to score 0 (below the clean ones): train says so
    in one line; with the real rewards (the module's noisy run) it does not."""
    from hypersnn_codegen.training import episodes

    real = episodes.run_groups

    def flat(policy, env_id, groups, *a, **kw):
        rewards, steps = real(policy, env_id, groups, *a, **kw)
        return [rewards[0], *(np.zeros_like(r) for r in rewards[1:])], steps

    monkeypatch.setattr(episodes, "run_groups", flat)
    lines = []
    _train(tmp_path / "flat.pt", runs["teacher"], train_noise=SPEC, log=lines.append)
    warned = [line for line in lines if line.startswith("warning:")]
    assert len(warned) == 1 and "(0.0, below the clean episodes)" in warned[0]
    monkeypatch.setattr(episodes, "run_groups", real)
    lines = []
    _train(tmp_path / "real.pt", runs["teacher"], train_noise=SPEC, log=lines.append)
    assert lines and not [line for line in lines if line.startswith("warning:")]


def _load(path):
    return torch.load(path, weights_only=True)


def test_same_seed_and_spec_give_the_same_checkpoint(runs, tmp_path):
    again = tmp_path / "again.pt"
    hs.train(env="CartPole-v1", out=again, seed=SEED, teacher=runs["teacher"], quick=True,
             train_noise="poisson:0.03,gaussian:0.05")  # another spelling of SPEC
    assert _same(_load(runs["noisy"]), _load(again))


def test_noise_trained_checkpoint_differs_and_records_the_noise(runs):
    clean, noisy = _load(runs["clean"]), _load(runs["noisy"])
    assert "train_noise" not in clean["metadata"]
    assert noisy["metadata"]["train_noise"] == [{"kind": "gaussian", "level": 0.05},
                                                {"kind": "poisson", "level": 0.03}]
    assert "distilled under sensor noise gaussian:0.05,poisson:0.03" in noisy["metadata"]["stages"][1]["description"]
    teacher = [{k: v for k, v in ck["metadata"]["stages"][0].items() if k not in ("cached", "wall_time_s")}
               for ck in (clean, noisy)]
    assert teacher[0] == teacher[1]  # the same teacher
    assert not torch.equal(clean["float_params"]["hidden"][0]["weight"], noisy["float_params"]["hidden"][0]["weight"])


def test_clean_training_draws_no_training_noise(runs, tmp_path, monkeypatch):
    """Without train_noise no noise-aware code runs (not one generator is made), so a clean run is
    the run it was before the option existed: the same checkpoint as the module's clean run."""
    from hypersnn_codegen.training import episodes, train

    def refuse(*_):
        raise AssertionError("clean training made a training-noise generator")

    for module in (train_noise, train, episodes):
        monkeypatch.setattr(module, "generator", refuse)
    monkeypatch.setattr(TrainNoise, "apply", refuse)
    ck = _train(tmp_path / "clean.pt", runs["teacher"])
    # (the module's clean run trained the teacher this one reuses, which is all they record differently)
    assert _same(ck, _load(runs["clean"]), ignore=("metadata.teacher_reused", "metadata.stages.0.cached"))


def test_mlp_int8_keeps_the_record(runs, tmp_path):
    from hypersnn_codegen.training.quantize_int8 import quantize_file

    ck = _train(tmp_path / "int8.pt", runs["teacher"], config="mlp-int8", train_noise="uniform:0.1")
    assert ck["config"] == "mlp-int8" and ck["metadata"]["train_noise"] == [{"kind": "uniform", "level": 0.1}]
    source = _load(ROOT / "examples/cartpole/mlp-fp32.pt")  # `quantize` of a noise-trained mlp-fp32
    source["metadata"]["train_noise"] = [{"kind": "jitter", "level": 0.02}]
    torch.save(source, tmp_path / "fp32.pt")
    out = quantize_file(tmp_path / "fp32.pt", tmp_path / "q.pt", episodes=2, log=lambda *_: None)
    assert out["metadata"]["train_noise"] == [{"kind": "jitter", "level": 0.02}]
    assert _load(tmp_path / "q.pt")["metadata"]["train_noise"] == [{"kind": "jitter", "level": 0.02}]


def test_evaluate_says_what_each_model_was_trained_with(runs, tmp_path):
    out = tmp_path / "e.json"
    r = run_cli("evaluate", runs["noisy"], runs["clean"], "--episodes", "2", "--max-steps", "20", "--quiet",
                "--json", out)
    assert r.returncode == 0, r.stderr
    head, _, noisy, clean = r.stdout.strip().splitlines()
    assert "| trained with " in head
    assert "| gaussian:0.05,poisson:0.03 |" in noisy and "| clean " in clean and "gaussian" not in clean
    results = json.loads(out.read_text())["results"]
    assert results[0]["train_noise"] == [{"kind": "gaussian", "level": 0.05}, {"kind": "poisson", "level": 0.03}]
    assert results[1]["train_noise"] is None


def test_robustness_labels_only_noise_trained_models(runs, tmp_path):
    from hypersnn_codegen.evaluation.robustness import csv_text, line_label, summary_table

    out = tmp_path / "rb"
    r = run_cli("robustness", runs["noisy"], runs["clean"], "--noise", "gaussian", "--levels", "0,0.05",
                "--episodes", "2", "--max-steps", "20", "--jobs", "1", "--quiet", "--out", out)
    assert r.returncode == 0, r.stderr
    suffix = " [noise-trained gaussian:0.05,poisson:0.03]"
    rows = [line for line in r.stdout.splitlines() if "CartPole-v1 |" in line]
    assert len(rows) == 2 and f"noisy.pt{suffix} |" in rows[0] and "noise-trained" not in rows[1]
    data = json.loads((out / "results.json").read_text())
    for cell in data["results"]:
        if cell["model"].endswith("noisy.pt"):
            assert cell["train_noise"][0] == {"kind": "gaussian", "level": 0.05}
            assert cell["label"].endswith(suffix) and line_label(cell) == f"noisy.pt (8-bit input + 8-bit SNN + HDC, T = 1){suffix}"
        else:
            assert "train_noise" not in cell and "noise-trained" not in cell["label"] + line_label(cell)
    assert [("train_noise" in row) for row in data["summary"]] == [True, False]
    lines = (out / "results.csv").read_text().splitlines()
    assert lines[0].endswith(",train_noise") and lines[1].endswith(',"gaussian:0.05,poisson:0.03"')
    assert lines[-1].endswith(",clean")
    # a stored sweep of clean models (no train_noise anywhere): the outputs it always had
    stored = ROOT / "docs/robustness/cartpole"
    old = json.loads((stored / "results.json").read_text())
    assert csv_text(old) == (stored / "results.csv").read_text() and "noise-trained" not in summary_table(old)


@pytest.mark.parametrize("command", ["evaluate", "robustness"])
def test_commands_refuse_a_hostile_record_in_one_line(command, tmp_path):
    ck = _load(ROOT / "examples/cartpole/snn8-hdc.pt")
    ck["metadata"]["train_noise"] = [{"kind": "gaussian", "level": 0.05}, {"kind": "gaussian", "level": 0.05}]
    bad = tmp_path / "bad.pt"
    torch.save(ck, bad)
    args = ["--episodes", "1", "--max-steps", "5", "--quiet"]
    r = run_cli(command, bad, *args, *(["--out", tmp_path / "rb"] if command == "robustness" else []))
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "'metadata.train_noise[1].kind'" in lines[0] and "at most once" in lines[0]
    assert not (tmp_path / "rb").exists()


def test_levels_are_bounded_by_the_tasks_own_sweep():
    """A level is in the task's noise units: Acrobot trains at its relative k = 5, CartPole
    refuses 0.5 (its sweep goes to 0.09 for gaussian, 0.11 for uniform)."""
    from hypersnn_codegen.envs.tasks import TASKS
    from hypersnn_codegen.training.noise import check_task

    acrobot, cartpole = TASKS["Acrobot-v1"], TASKS["CartPole-v1"]
    check_task(parse("gaussian:5,jitter:9"), "Acrobot-v1", acrobot.noise_levels)
    check_task(parse("uniform:0.11,gaussian:0.09"), "CartPole-v1", cartpole.noise_levels)
    with pytest.raises(HypersnnError, match="gaussian:0.5: above 0.09"):
        check_task(parse("gaussian:0.5"), "CartPole-v1", cartpole.noise_levels)
    with pytest.raises(HypersnnError, match="jitter:9.5: above 9"):
        check_task(parse("jitter:9.5"), "Acrobot-v1", acrobot.noise_levels)
