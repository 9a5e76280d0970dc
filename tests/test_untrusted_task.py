"""What a checkpoint names is data (issue 17, items 1, 5, 6 and 11).

A task id read from a file must never make the tool import a module; a folder or module in
the working directory must never stand in for the installed tool (the sanitizer re-run
included); bfloat16 parameters load; verifying a wide model keeps memory flat; and options
that would be ignored are refused.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import ROOT

EXAMPLE = ROOT / "examples" / "cartpole" / "snn8-hdc.pt"
TOOL = Path(sys.executable).parent / "hypersnn-codegen"  # the installed console script


def _tool(*args, cwd):
    return subprocess.run([str(TOOL), *map(str, args)], capture_output=True, text=True, cwd=cwd)


def _one_line_error(r, *needles):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


@pytest.fixture
def trap(tmp_path):
    """A working directory with an importable module and a fake hypersnn_codegen package,
    each of which writes a marker file when imported."""
    marker = tmp_path / "imported"
    payload = f"open({str(marker)!r}, 'a').write(__name__ + '\\n')\n"
    (tmp_path / "evil_env.py").write_text(payload + "import gymnasium\n"
                                          "gymnasium.register('CartPole-v1', entry_point="
                                          "'gymnasium.envs.classic_control:CartPoleEnv')\n")
    fake = tmp_path / "hypersnn_codegen"
    fake.mkdir()
    (fake / "__init__.py").write_text(payload)
    (fake / "__main__.py").write_text(payload)
    return tmp_path, marker


def _with_task(tmp_path, task):
    ck = torch.load(EXAMPLE, weights_only=True)
    ck["task"] = task
    path = tmp_path / "policy.pt"
    torch.save(ck, path)
    return path


@pytest.mark.parametrize("command", [
    ["verify", "--sanitize", "--episodes", "1", "--max-steps", "5", "--random-inputs", "10", "--quiet"],
    ["evaluate", "--episodes", "1", "--max-steps", "5"],
    ["mcu", "--target", "cortex-m4f", "--inputs", "trace"],
    ["report", "--spike-rate", "measured", "--episodes", "1", "--max-steps", "5"],
    ["robustness", "--episodes", "1", "--max-steps", "5", "--levels", "0", "--quiet"],
])
@pytest.mark.parametrize("task", ["evil_env:CartPole-v1", "json:CartPole-v1"])
def test_a_task_naming_a_module_is_refused_and_nothing_is_imported(command, task, trap):
    cwd, marker = trap
    model = _with_task(cwd, task)
    r = _tool(command[0], model, *command[1:], cwd=cwd)
    _one_line_error(r, "'task'", "never imported")
    assert not marker.exists(), marker.read_text()


def test_sanitizer_rerun_does_not_import_from_the_working_directory(trap, gcc):
    """verify --sanitize starts itself again with the ASan runtime preloaded; that second
    process must run the installed tool, not a hypersnn_codegen/ folder it finds in the
    working directory."""
    cwd, marker = trap
    r = _tool("verify", EXAMPLE, "--sanitize", "--episodes", "1", "--max-steps", "5",
              "--random-inputs", "10", "--quiet", cwd=cwd)
    assert r.returncode == 0, r.stderr
    assert "OK: the C is bit-exact" in r.stdout
    assert not marker.exists(), marker.read_text()


def test_a_task_that_is_not_registered_is_one_line_for_commands_that_run_it(tmp_path):
    model = _with_task(tmp_path, "NoSuchEnv-v0")
    # export needs no environment: the id is only data
    r = _tool("export", model, "--out", tmp_path / "out", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = _tool("evaluate", model, "--episodes", "1", cwd=tmp_path)
    _one_line_error(r, "'NoSuchEnv-v0' is not a registered Gymnasium environment")


def test_bfloat16_parameters_load_export_and_verify(tmp_path):
    """bfloat16 passed validation and then crashed (numpy has no bfloat16): its values are
    exact in float32, so such a checkpoint works like any other."""
    ck = torch.load(ROOT / "examples" / "cartpole" / "mlp-fp32.pt", weights_only=True)
    for layer in [*ck["float_params"]["hidden"], ck["float_params"]["output"]]:
        for key in ("weight", "bias"):
            layer[key] = layer[key].to(torch.bfloat16)
    path = tmp_path / "bf16.pt"
    torch.save(ck, path)
    r = _tool("export", path, "--out", tmp_path / "out", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = _tool("verify", path, "--episodes", "1", "--max-steps", "20", "--random-inputs", "1000", "--quiet",
              cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "OK: the C is bit-exact" in r.stdout


def _wide_checkpoint(path, width, T=4):
    """The shipped CartPole snn8 policy widened to `width` hidden neurons (random 8-bit
    weights, a readout), at T steps: a valid checkpoint whose trace is about 4 * width
    values per observation."""
    ck = torch.load(ROOT / "examples" / "cartpole" / "snn8.pt", weights_only=True)
    rng = np.random.default_rng(0)
    n_in, n_act = ck["architecture"]["n_inputs"], ck["architecture"]["n_actions"]
    ck["architecture"]["hidden"] = [width]
    ck["T"] = T
    ints = lambda *shape: torch.from_numpy(rng.integers(-127, 128, shape))  # noqa: E731
    floats = lambda *shape: torch.from_numpy(rng.normal(0, 1, shape).astype(np.float32))  # noqa: E731
    ck["float_params"] = {"hidden": [{"weight": floats(width, n_in), "bias": floats(width)}],
                          "output": {"weight": floats(n_act, width), "bias": floats(n_act)}}
    ck["int_params"] = {"hidden": [{"weight": ints(width, n_in), "bias": ints(width),
                                    "threshold": torch.from_numpy(rng.integers(1, 20000, width))}],
                        "readout": {"weight": ints(n_act, width), "bias": ints(n_act)}}
    torch.save(ck, path)
    return path


def test_verify_of_a_wide_model_keeps_memory_flat(tmp_path):
    """hidden=[4096] at T=4: one batch of the 23,188 edge inputs used to be traced at once
    (about 24,600 int64 values each, 4.6 GB per side). Every batch is now chunked."""
    model = _wide_checkpoint(tmp_path / "wide.pt", 4096)
    # VmHWM, this process's own peak: ru_maxrss is not, as Linux carries the parent's peak
    # across fork and exec (a pytest worker that held 1.6 GB made every child "peak" there)
    script = ("import sys\n"
              "from hypersnn_codegen.commands.cli import main\n"
              f"rc = main(['verify', {str(model)!r}, '--episodes', '1', '--max-steps', '20',\n"
              "           '--random-inputs', '2000', '--quiet'])\n"
              "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM:')][0].split()[1]\n"
              "print('maxrss_kb', hwm)\n"
              "sys.exit(rc)\n")
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "23188 edge values; 0 mismatches" in r.stdout
    rss_mb = int(r.stdout.split("maxrss_kb")[1].split()[0]) / 1024
    assert rss_mb < 1500, f"verify peaked at {rss_mb:.0f} MB"


@pytest.mark.parametrize("command", ["verify", "evaluate"])
def test_data_option_on_a_control_policy_is_refused(command, tmp_path):
    r = _tool(command, EXAMPLE, "--data", "digits", "--episodes", "1", cwd=tmp_path)
    _one_line_error(r, "--data digits", "control policy")
