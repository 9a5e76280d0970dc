"""A short training run end to end: the checkpoint loads with weights_only=True, validates,
records its stages, and its model exports and acts."""

import torch

import hypersnn_codegen
from hypersnn_codegen.checkpoint import validate
from hypersnn_codegen.codegen import render


def test_short_train_run_writes_a_valid_checkpoint(tmp_path):
    out = tmp_path / "short.pt"
    from hypersnn_codegen.train import train

    train("CartPole-v1", str(out), seed=3, timesteps=2500, progress=False, log=lambda *_: None)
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
