"""A short training run end to end: the checkpoint loads with weights_only=True, validates,
records its stages, and its model exports and acts."""

import pytest
import torch

import hypersnn_codegen
from hypersnn_codegen.checkpoint import validate
from hypersnn_codegen.codegen import render


def _short_run(path, seed=3):
    from hypersnn_codegen.train import train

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


def _tensors(obj, prefix=""):
    """Every tensor and scalar of a checkpoint, by dotted path, except measured times."""
    out = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            if "wall_time" in str(k) or str(k) in ("seconds", "command"):
                continue
            out.update(_tensors(v, f"{prefix}{k}."))
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            out.update(_tensors(v, f"{prefix}{i}."))
    else:
        out[prefix.rstrip(".")] = obj
    return out


def test_same_seed_same_checkpoint(short_run, tmp_path):
    """A second short run with the same seed on CPU: every tensor bit for bit, every
    recorded number the same (only wall times differ), and so the same exported C."""
    paths = [short_run, _short_run(tmp_path / "again.pt")]
    a, b = (_tensors(torch.load(p, weights_only=True)) for p in paths)
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], torch.Tensor):
            assert a[k].dtype == b[k].dtype and torch.equal(a[k], b[k]), k
        else:
            assert a[k] == b[k], k
    assert render(hypersnn_codegen.load(paths[0]), "m") == render(hypersnn_codegen.load(paths[1]), "m")
