"""The Python API (issue 19, item 4): docs/api.md's example runs as written, and the API
gives the CLI's checks and one-line errors as HypersnnError."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

import hypersnn_codegen as hs
from hypersnn_codegen.errors import HypersnnError

from conftest import ROOT

EXAMPLE = ROOT / "examples" / "cartpole" / "snn8-hdc.pt"


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_the_documented_example_runs_as_written(tmp_path):
    blocks = _python_blocks((ROOT / "docs" / "api.md").read_text())
    assert len(blocks) == 1, "docs/api.md: the example is its one python block"
    script = tmp_path / "example.py"
    script.write_text(f"EXAMPLES = {str(ROOT / 'examples')!r}\n" + blocks[0])
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr
    out = r.stdout.splitlines()
    assert re.fullmatch(r"action [01]", out[0]), out
    assert out[1] == "['policy.h', 'hypersnn_runtime.h']"
    float(out[2])  # the quick model's mean reward
    assert out[3].startswith("refused: ") and "Discrete" in out[3], out[3]
    assert (tmp_path / "firmware" / "policy" / "policy.h").is_file()
    assert (tmp_path / "cartpole-v0.pt").is_file() and not (tmp_path / "pendulum.pt").exists()


def test_the_functions_are_the_package_attributes_and_importing_is_lazy():
    code = ("import sys, hypersnn_codegen as hs; assert 'torch' not in sys.modules; "
            "assert {'train', 'export', 'verify', 'evaluate', 'load', 'HypersnnError'} <= set(dir(hs)); "
            "hs.load; assert hs.HypersnnError is __import__('hypersnn_codegen.errors').errors.HypersnnError")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    with pytest.raises(AttributeError):
        hs.no_such_function  # noqa: B018


def test_a_loaded_model_exports_the_bytes_the_cli_writes(tmp_path):
    model = hs.load(EXAMPLE)
    files = hs.export(model, tmp_path / "api", name="policy")
    r = subprocess.run([sys.executable, "-m", "hypersnn_codegen", "export", str(EXAMPLE), "--out",
                        str(tmp_path / "cli"), "--name", "policy"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    for f in files:
        assert f.read_bytes() == (tmp_path / "cli" / f.name).read_bytes()


def _a_file(tmp):
    (tmp / "plain").write_text("")
    return tmp / "plain"


@pytest.mark.parametrize("call, needle", [
    (lambda tmp: hs.train(env="CartPole-v1", out=tmp / "p.pt", seed=-1, quick=True), "seed=-1"),
    (lambda tmp: hs.train(env="CartPole-v1", out=tmp / "p.pt", T=65, quick=True), "T=65"),
    (lambda tmp: hs.train(env="CartPole-v1", out=tmp / "p.pt", config="snn7", quick=True), "snn7"),
    (lambda tmp: hs.train(env="NoSuchEnv-v0", out=tmp / "p.pt", quick=True), "NoSuchEnv-v0"),
    (lambda tmp: hs.train(env="CartPole-v1", out=_a_file(tmp) / "p.pt", quick=True), "p.pt"),  # its parent is a file
    (lambda tmp: hs.verify(EXAMPLE, episodes=-1), "episodes=-1"),
    (lambda tmp: hs.verify(object()), "verify(model)"),
    (lambda tmp: hs.export(EXAMPLE, tmp, name="1bad"), "1bad"),
    (lambda tmp: hs.load(tmp / "missing.pt"), "missing.pt"),
    (lambda tmp: hs.evaluate(EXAMPLE, backend="gpu"), "gpu"),
])
def test_errors_are_the_clis_one_line_messages(tmp_path, call, needle):
    with pytest.raises(HypersnnError) as e:
        call(tmp_path)
    message = str(e.value)
    assert needle in message and "\n" not in message, message
    assert not (tmp_path / "p.pt").exists()
