"""Bring your own environment (issue 19, items 1, 2 and 5): any Gymnasium environment with
a 1-D float Box observation and Discrete actions, named as a registered id or as
`module:EnvId`; task settings (--hidden, --input-range, --max-steps, --solved) for it; the
checkpoint records the settings and the module, and nothing that reads a checkpoint imports.

The environments of the tests are tests/byo_envs.py, named `byo_envs:ByoCart-v0` with
tests/ on PYTHONPATH. Everything runs through the installed console script, as a user does.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

TESTS = Path(__file__).resolve().parent
TOOL = Path(sys.executable).parent / "hypersnn-codegen"  # the installed console script
BYO = "byo_envs:ByoCart-v0"


def _tool(*args, cwd, marker: Path | None = None):
    env = dict(os.environ, PYTHONPATH=str(TESTS))
    env.pop("BYO_ENVS_MARKER", None)
    if marker is not None:
        env["BYO_ENVS_MARKER"] = str(marker)
    return subprocess.run([str(TOOL), *map(str, args)], capture_output=True, text=True, cwd=cwd, env=env)


def _ok(r):
    assert r.returncode == 0, (r.returncode, r.stdout[-2000:], r.stderr[-4000:])
    return r


def _one_line_error(r, *needles):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = [line for line in r.stderr.splitlines() if line.strip() and "Warn" not in line and "logger" not in line]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def _verify_bit_exact(model: Path, tmp: Path, *env_args):
    _ok(_tool("export", model, "--out", tmp / "c", cwd=tmp))
    assert any((tmp / "c").glob("*.h"))
    out = tmp / "verify.json"
    r = _ok(_tool("verify", model, *env_args, "--episodes", "5", "--random-inputs", "2000", "--quiet",
                  "--json", out, cwd=tmp))
    v = json.loads(out.read_text())
    assert v["mismatches"] == 0 and v["random_mismatches"] == 0 and v["edge_mismatches"] == 0, v
    assert v["steps"] > 0
    return v, r


@pytest.fixture(scope="module")
def byo_model(tmp_path_factory):
    """A quick snn8-hdc model of the tests' own environment, with its own widths and auto
    input ranges (trained once for this module)."""
    tmp = tmp_path_factory.mktemp("byo")
    model = tmp / "byo.pt"
    r = _ok(_tool("train", "--env", BYO, "--hidden", "16,8", "--input-range", "auto", "--quick", "--quiet",
                  "--out", model, cwd=tmp))
    return model, r.stdout + r.stderr


def test_own_environment_trains_exports_and_verifies_bit_exact(byo_model, tmp_path):
    model, log = byo_model
    ck = torch.load(model, weights_only=True)
    assert ck["task"] == "ByoCart-v0" and ck["architecture"]["hidden"] == [16, 8]
    assert ck["architecture"]["n_inputs"] == 4 and ck["architecture"]["n_actions"] == 3
    meta = ck["metadata"]
    assert meta["env_module"] == "byo_envs"
    ts = meta["task_settings"]
    # the cap is the environment's max_episode_steps (150), not the quick budget's 200
    assert ts["eval_max_steps"] == 150 and ts["eval_max_steps_from"] == "max_episode_steps"
    assert ts["solved_reward"] is None and ts["solved_reward_from"] == "none"
    rule = ts["input_range"]
    assert rule["rule"] == "auto" and rule["percentile"] == 99.5 and rule["margin"] == 1.1
    assert rule["states"] > 0 and 0.0 <= rule["saturated_fraction"] <= 0.01
    ranges = np.asarray(rule["ranges"])
    np.testing.assert_allclose(ck["input_range"].numpy(), ranges.astype(np.float32))
    assert ranges[2] == 1.0  # the input that never leaves 0 takes the floor
    assert 0 < ranges[0] <= 1.1 * 1.0 + 1e-9  # |x| <= 1 while the episode runs
    # the noise of robustness is relative to each input's range
    assert ts["noise_scale"] == rule["ranges"]
    assert "saturate" in log and "no early stop" in log and "evaluation cap 150" in log
    v, _ = _verify_bit_exact(model, tmp_path, "--env", BYO)
    assert v["max_steps"] == 150  # the cap the checkpoint recorded


def test_a_model_of_an_unregistered_env_names_the_env_to_pass_and_imports_nothing(byo_model, tmp_path):
    model, _ = byo_model
    marker = tmp_path / "imported"
    for command in (["verify", model, "--episodes", "1", "--random-inputs", "10", "--quiet"],
                    ["evaluate", model, "--episodes", "1"],
                    ["robustness", model, "--episodes", "1", "--levels", "0", "--quiet", "--out", tmp_path / "rb"],
                    ["report", model, "--spike-rate", "measured", "--episodes", "1"]):
        r = _tool(*command, cwd=tmp_path, marker=marker)
        _one_line_error(r, f"--env {BYO}", "'ByoCart-v0' is not a registered Gymnasium environment here")
        assert not marker.exists(), (command, marker.read_text())
    # exporting and the worst-case report run no episode: no --env needed, nothing imported
    _ok(_tool("export", model, "--out", tmp_path / "c", cwd=tmp_path, marker=marker))
    _ok(_tool("report", model, "--summary", cwd=tmp_path, marker=marker))
    code = ("import sys, hypersnn_codegen; from hypersnn_codegen.model.checkpoint import read; "
            f"ck = read({str(model)!r}); hypersnn_codegen.load({str(model)!r}); "
            "assert 'byo_envs' not in sys.modules")
    env = dict(os.environ, PYTHONPATH=str(TESTS), BYO_ENVS_MARKER=str(marker))
    subprocess.run([sys.executable, "-c", code], check=True, cwd=tmp_path, env=env)
    assert not marker.exists(), marker.read_text()
    # with --env the module is imported because the user asked for it
    out = tmp_path / "e.json"
    _ok(_tool("evaluate", model, "--env", BYO, "--episodes", "3", "--json", out, cwd=tmp_path, marker=marker))
    assert marker.exists()
    assert json.loads(out.read_text())["results"][0]["max_steps"] == 150


def test_robustness_of_an_own_environment_uses_its_recorded_noise_settings(byo_model, tmp_path):
    """Two worker processes (spawned: each imports the --env module again)."""
    model, _ = byo_model
    r = _ok(_tool("robustness", model, "--env", BYO, "--noise", "gaussian,uniform", "--episodes", "2",
                  "--jobs", "2", "--quiet", "--out", tmp_path / "rb", cwd=tmp_path))
    data = json.loads((tmp_path / "rb" / "results.json").read_text())
    levels = sorted({c["level"] for c in data["results"] if c["noise"] == "gaussian"})
    assert levels == [round(k * 0.01, 10) for k in range(10)], levels  # the non-preset default levels
    assert "ByoCart-v0" in r.stdout


def test_mlp_fp32_of_an_own_env_quantizes_with_its_recorded_cap_and_solved(tmp_path):
    """--max-steps and --solved replace the environment's; quantize (a separate command)
    calibrates and tests at the recorded cap."""
    fp32 = tmp_path / "fp32.pt"
    r = _ok(_tool("train", "--env", BYO, "--config", "mlp-fp32", "--hidden", "12", "--input-range", "1,0.1,1,1",
                  "--max-steps", "60", "--solved", "55", "--quick", "--quiet", "--out", fp32, cwd=tmp_path))
    assert "evaluation cap 60 steps (--max-steps)" in r.stdout + r.stderr
    assert "early stop at validation reward 55 (--solved)" in r.stdout + r.stderr
    ts = torch.load(fp32, weights_only=True)["metadata"]["task_settings"]
    assert ts["eval_max_steps"] == 60 and ts["solved_reward"] == 55.0 and ts["input_range"]["rule"] == "given"
    assert ts["input_range"]["ranges"] == [1.0, 0.1, 1.0, 1.0]
    int8 = tmp_path / "int8.pt"
    _ok(_tool("quantize", fp32, "--env", BYO, "--calibration-episodes", "3", "--out", int8, cwd=tmp_path))
    meta = torch.load(int8, weights_only=True)["metadata"]
    assert meta["eval_max_steps"] == 60
    _verify_bit_exact(int8, tmp_path, "--env", BYO)


def test_cartpole_v0_trains_exports_and_verifies_bit_exact(tmp_path):
    """A registered Gymnasium environment outside the presets: its max_episode_steps (200)
    and reward_threshold (195) are the cap and the early-stop reward."""
    model = tmp_path / "cp0.pt"
    r = _ok(_tool("train", "--env", "CartPole-v0", "--hidden", "12", "--input-range", "auto", "--quick", "--quiet",
                  "--out", model, cwd=tmp_path))
    assert "early stop at validation reward 195 (the environment's reward_threshold)" in r.stdout + r.stderr
    ck = torch.load(model, weights_only=True)
    assert ck["task"] == "CartPole-v0" and ck["architecture"]["hidden"] == [12]
    assert "env_module" not in ck["metadata"]  # one of Gymnasium's own: always registered
    assert ck["metadata"]["task_settings"]["eval_max_steps"] == 200
    v, _ = _verify_bit_exact(model, tmp_path)
    assert v["max_steps"] == 200


def test_a_third_party_environment_from_pypi_trains_exports_and_verifies_bit_exact(tmp_path):
    """flappy-bird-gymnasium (a test dependency, pure Python): 180 float64 lidar inputs,
    Discrete(2), no max_episode_steps (so the documented default cap of 1000) and no
    reward_threshold (so no early stop); named as module:EnvId, imported because typed."""
    env = "flappy_bird_gymnasium:FlappyBird-v0"
    model = tmp_path / "flappy.pt"
    _ok(_tool("train", "--env", env, "--hidden", "16", "--input-range", "auto", "--quick", "--quiet",
              "--out", model, cwd=tmp_path))
    ck = torch.load(model, weights_only=True)
    assert ck["task"] == "FlappyBird-v0" and ck["architecture"]["n_inputs"] == 180
    assert ck["metadata"]["env_module"] == "flappy_bird_gymnasium"
    assert ck["metadata"]["task_settings"]["eval_max_steps"] == 1000
    _one_line_error(_tool("verify", model, "--episodes", "1", cwd=tmp_path), f"--env {env}")
    v, _ = _verify_bit_exact(model, tmp_path, "--env", env)
    assert v["max_steps"] == 1000


@pytest.mark.parametrize("env,space", [
    ("Pendulum-v1", "action space Box"),  # continuous actions
    ("byo_envs:ByoImage-v0", "observation space Box(0.0, 1.0, (8, 8)"),  # an image: a 2-D Box
    ("byo_envs:ByoDict-v0", "observation space Dict"),
    ("byo_envs:ByoStartOne-v0", "action space Discrete(2, start=1)"),
    ("byo_envs:ByoIntBox-v0", "observation space Box(0, 9, (3,), int64)"),
])
def test_unsupported_spaces_are_refused_in_one_line(env, space, tmp_path):
    r = _tool("train", "--env", env, "--quick", "--out", tmp_path / "m.pt", cwd=tmp_path)
    _one_line_error(r, space, "supported: a 1-D float Box observation and a Discrete action space")
    assert not (tmp_path / "m.pt").exists()


def test_bad_env_names_and_settings_are_one_line_user_errors(tmp_path, capsys):
    from hypersnn_codegen.commands.cli import main

    sys.path.insert(0, str(TESTS))
    try:
        cases = [
            (["--env", "no_such_module_xyz:Foo-v0"], "cannot import module 'no_such_module_xyz'"),
            (["--env", "byo_envs:Nothing-v0"], "module 'byo_envs' registered no environment 'Nothing-v0'"),
            (["--env", "os.path;x:Foo-v0"], "expected a Gymnasium id"),
            (["--env", BYO, "--input-range", "1,2"], "2 values; the environment has 4 inputs"),
            (["--env", BYO, "--input-range", "1,2,nan,1"], "out of range"),
            (["--env", BYO, "--input-range", "1,2,0,1"], "out of range"),
            (["--env", BYO, "--input-range", "wide"], "expected auto or numbers"),
            (["--env", BYO, "--hidden", "16,0"], "expected a whole number in 1.."),
            (["--env", BYO, "--hidden", "4000,4000"], "weights and biases; at most"),
            (["--env", BYO, "--solved", "inf"], "expected a finite reward"),
        ]
        for args, needle in cases:
            rc = main(["train", *args, "--quick", "--out", str(tmp_path / "m.pt")])
            err = capsys.readouterr().err.strip()
            assert rc == 2 and len(err.splitlines()) == 1 and needle in err, (args, err)
            assert not (tmp_path / "m.pt").exists()
    finally:
        sys.path.remove(str(TESTS))


def test_auto_input_range_rule():
    """1.1 x the 99.5th percentile of |obs|; an input zero on more than 99.5 % of the states
    takes 1.1 x its largest |value|; one that never leaves zero takes 1."""
    from hypersnn_codegen.envs.tasks import auto_input_range, saturation

    rng = np.random.default_rng(0)
    obs = np.zeros((2000, 3))
    obs[:, 0] = rng.uniform(-2.0, 2.0, 2000)
    obs[:3, 1] = [0.5, -0.7, 0.2]  # 3 of 2000 states: 0.15 %
    m, rule = auto_input_range(obs)
    np.testing.assert_allclose(m[0], 1.1 * np.percentile(np.abs(obs[:, 0]), 99.5))
    assert m[1] == pytest.approx(1.1 * 0.7) and m[2] == 1.0
    assert rule == {"rule": "auto", "percentile": 99.5, "margin": 1.1, "states": 2000}
    assert saturation(obs, m) == pytest.approx(np.mean(np.abs(obs) > m))
    assert saturation(obs, m) == 0.0  # 1.1 x the percentile of a uniform spread: past its end


def test_hostile_task_settings_in_metadata_are_refused(byo_model, tmp_path):
    from hypersnn_codegen.errors import HypersnnError
    from hypersnn_codegen.model.checkpoint import read

    model, _ = byo_model
    for key, value, needle in [
        ("env_module", "os; rm -rf /", "metadata.env_module"),
        ("task_settings", {"eval_max_steps": -1}, "eval_max_steps"),
        ("task_settings", {"eval_max_steps": 10, "solved_reward": float("nan"), "noise_scale": [1.0] * 4,
                           "noise_levels": {}}, "solved_reward"),
        ("task_settings", {"eval_max_steps": 10, "solved_reward": None, "noise_scale": [1.0],
                           "noise_levels": {}}, "noise_scale"),
        ("task_settings", {"eval_max_steps": 10, "solved_reward": None, "noise_scale": [1.0] * 4,
                           "noise_levels": {"gaussian": [-1.0]}}, "noise_levels"),
    ]:
        ck = torch.load(model, weights_only=True)
        ck["metadata"][key] = value
        path = tmp_path / "hostile.pt"
        torch.save(ck, path)
        with pytest.raises(HypersnnError, match=needle):
            read(path)
