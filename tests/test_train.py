"""A short training run end to end: the checkpoint loads with weights_only=True, validates,
records its stages, and its model exports and acts."""

from pathlib import Path

import pytest
import torch

import hypersnn_codegen
from hypersnn_codegen.model.checkpoint import validate
from hypersnn_codegen.codegen.render import render
from conftest import checkpoint_values, git_commit


def _short_run(path, seed=3):
    from hypersnn_codegen.training.train import train

    train("CartPole-v1", str(path), seed=seed, timesteps=2500, progress=False, log=lambda *_: None)
    return path


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    return _short_run(tmp_path_factory.mktemp("train") / "short.pt")


def test_short_train_run_writes_a_valid_checkpoint(short_run):
    out = short_run
    loaded = torch.load(out, weights_only=True)
    validate(loaded)
    meta = loaded["metadata"]
    assert meta["seed"] == 3 and meta["timesteps"] == 2500
    assert [s["name"] for s in meta["stages"]] == ["teacher", "student", "snn", "hdc"]
    assert meta["eval_episodes"] == 100 and meta["eval_max_steps"] == 2000
    model = hypersnn_codegen.load(out)
    assert model.act([0.0, 0.0, 0.0, 0.0]) in (0, 1)
    assert "brief_act" in render(model, "brief")["brief.h"]
    for layer in loaded["int_params"]["hidden"]:
        assert layer["weight"].abs().max() <= 127


def test_a_checkpoint_records_the_commit_that_trained_it(short_run):
    """Imported from a git checkout, metadata.versions.commit is its HEAD, with '-dirty' when
    tracked files differ from it; an installed copy (scripts/test.sh's) records none."""
    versions = torch.load(short_run, weights_only=True)["metadata"]["versions"]
    assert versions.get("commit") == git_commit(Path(hypersnn_codegen.__file__).resolve().parents[1])
    assert versions["cpu"] and versions["torch"] and versions["hypersnn_codegen"]


def test_same_seed_same_checkpoint(short_run, tmp_path):
    """A second short run with the same seed on CPU: every tensor bit for bit, every
    recorded number the same (only wall times differ), and so the same exported C."""
    paths = [short_run, _short_run(tmp_path / "again.pt")]
    a, b = (checkpoint_values(torch.load(p, weights_only=True)) for p in paths)
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], torch.Tensor):
            assert a[k].dtype == b[k].dtype and torch.equal(a[k], b[k]), k
        else:
            assert a[k] == b[k], k
    assert render(hypersnn_codegen.load(paths[0]), "m") == render(hypersnn_codegen.load(paths[1]), "m")


def _bar_ends(stderr: str) -> dict[str, str]:
    """The last state each progress bar printed, by its label (tqdm redraws with \\r)."""
    ends = {}
    for part in stderr.replace("\r", "\n").splitlines():
        label, sep, rest = part.partition(":")
        if sep and "%|" in rest:
            ends[label.strip()] = rest
    return ends


def test_quick_run_is_bounded_says_smoke_test_and_each_stage_bar_ends_at_100(tmp_path):
    """--quick caps the teacher (it used to train CartPole's whole 100,000-step budget: its
    early stop waits for a reward the quick episode cap cannot reach), says its model is a
    smoke test and records the budget; every stage has its own labelled bar, finished."""
    from conftest import run_cli
    from hypersnn_codegen.training.train import QUICK

    out = tmp_path / "q.pt"
    r = run_cli("train", "--env", "CartPole-v1", "--quick", "--out", out)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "smoke test" in r.stdout and "not a policy to deploy" in r.stdout  # with the stage reports
    meta = torch.load(out, weights_only=True)["metadata"]
    assert meta["budget"] == "quick"
    assert meta["timesteps"] == QUICK.teacher_timesteps < 100_000
    assert meta["teacher_env_steps"] < QUICK.teacher_timesteps + 256  # a last rollout of 4 x 64 steps
    ends = _bar_ends(r.stderr)
    for label in ("teacher DQN", "student", "snn", "hdc (rates target)"):
        assert label in ends and ends[label].lstrip().startswith("100%"), (label, ends)


@pytest.mark.parametrize("config", ["mlp-fp32", "snn8"])
def test_quick_runs_with_one_seed_give_the_identical_checkpoint(config, tmp_path):
    """Two quick runs of one seed, for the configurations the short run above does not
    train (the float student validated as its checkpoint acts; the integer readout): the
    same tensors bit for bit and the same recorded numbers."""
    from hypersnn_codegen.training.train import QUICK, train

    paths = [tmp_path / f"{n}.pt" for n in "ab"]
    for p in paths:
        train("CartPole-v1", str(p), config=config, seed=3, progress=False, log=lambda *_: None, budget=QUICK)
    a, b = (checkpoint_values(torch.load(p, weights_only=True)) for p in paths)
    assert a.keys() == b.keys() and a["config"] == config
    for k in a:
        if isinstance(a[k], torch.Tensor):
            assert a[k].dtype == b[k].dtype and torch.equal(a[k], b[k]), k
        else:
            assert a[k] == b[k], k


def test_checkpoint_dict_has_hdc_labels_exactly_for_an_hdc_configuration():
    """The architecture's output is the configuration's (configs.py), so HDC labels for a
    readout configuration, or none for an HDC one, would write a checkpoint that says one
    thing and holds another: refused."""
    import numpy as np

    from hypersnn_codegen.configs import get_config
    from hypersnn_codegen.envs.tasks import get_task
    from hypersnn_codegen.training.snn import checkpoint_dict
    from hypersnn_codegen.training.student import PolicyNet

    task = get_task("CartPole-v1")
    net = PolicyNet(4, task.hidden, 2, 1)
    scale = np.ones(4, dtype=np.float32)
    labels = (np.zeros((2, task.hidden[-1]), np.uint8), np.ones(task.hidden[-1], np.uint8))
    assert checkpoint_dict(net, task, scale, 1, get_config("snn8-hdc"), labels)["architecture"]["output"] == "hdc"
    assert checkpoint_dict(net, task, scale, 1, get_config("snn8"))["architecture"]["output"] == "readout"
    with pytest.raises(ValueError):
        checkpoint_dict(net, task, scale, 1, get_config("snn8"), labels)
    with pytest.raises(ValueError):
        checkpoint_dict(net, task, scale, 1, get_config("snn8-hdc"))


def test_a_configuration_no_stage_writes_is_refused_before_training(tmp_path, monkeypatch):
    """A configuration in the table whose output the training stages do not write (a
    post-training quantized model, say) is one user error before the teacher or the data
    set is touched, not a failure after minutes of training."""
    from hypersnn_codegen import configs
    from hypersnn_codegen.errors import HypersnnError
    from hypersnn_codegen.training.train import train
    from hypersnn_codegen.training.train_classifier import train_classifier

    odd = configs.Config("odd", "a made-up output", 8, "odd-output", "relu", spiking=False)
    monkeypatch.setitem(configs.CONFIGS, "odd", odd)
    out = tmp_path / "m.pt"
    for run in (lambda: train("CartPole-v1", str(out), config="odd", progress=False, log=lambda *_: None),
                lambda: train_classifier(str(tmp_path / "no-such-data"), str(out), config="odd", progress=False,
                                         log=lambda *_: None)):
        with pytest.raises(HypersnnError, match="--config odd: not trained by this command yet"):
            run()
    assert not out.exists()
