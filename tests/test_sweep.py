"""sweep: grid files checked and expanded (bad ones: one line, exit 2, nothing written); a
CartPole grid run on a local Ray instance, killed mid-run and resumed, giving the summary
that running each cell's command.txt by hand gives, and that local processes give; the
fallback without Ray; a failed cell, kept on resume unless --retry-failed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from hypersnn_codegen.commands.cli import main
from hypersnn_codegen.commands.sweep import command_parsers
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.evaluation import grid
from hypersnn_codegen.evaluation.grid import compared, parse_grid, read_grid, summary
from hypersnn_codegen.limits import MAX_GRID_BYTES, MAX_SWEEP_CELLS
from conftest import git_commit

# Two configurations x two seeds of CartPole, every command, each as small as it goes
SMALL = """
[grid]
tasks = ["CartPole-v1"]
configs = ["mlp-fp32", "snn8"]
seeds = [0, 1]
[train]
quick = true
timesteps = 1000
[evaluate]
episodes = 2
max_steps = 200
[verify]
episodes = 1
max_steps = 200
random_inputs = 1000
[robustness]
noise = ["gaussian"]
levels = "0,0.1"
episodes = 2
max_steps = 200
"""

# The suggested shape, with every axis (train_noise only parsed here: the train option is
# checked when a cell runs)
FULL = """
[grid]
tasks = ["CartPole-v1"]
configs = ["snn8-hdc", "mlp-fp32"]
T = [1, 2]
seeds = [0, 1]
train_noise = ["", "gaussian:0.05"]
[train]
quick = true
timesteps = 20000
[evaluate]
episodes = 100
seed = 1000
[verify]
episodes = 10
[robustness]
noise = ["gaussian", "poisson"]
levels = "0:0.09:0.01"
episodes = 100
"""


def _write(tmp_path: Path, text: str | bytes, name: str = "grid.toml") -> Path:
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else textwrap.dedent(text).encode())
    return p


def _env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env.update(extra)
    return env


def _sweep(*args, env=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hypersnn_codegen", "sweep", *map(str, args)],
                          capture_output=True, text=True, env=env or _env())


def _imported_tree() -> Path:
    """The tree `python -m hypersnn_codegen` imports the package from here: -m (like -c) puts
    the working directory first, so from a checkout the checkout, else the installed copy."""
    out = subprocess.run([sys.executable, "-c", "import hypersnn_codegen; print(hypersnn_codegen.__file__)"],
                         capture_output=True, text=True, env=_env(), check=True).stdout.strip()
    return Path(out).resolve().parents[1]


def _session(sid: int) -> list[str]:
    """The live (not zombie) processes of session `sid`, as 'pid comm'."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            text = (d / "stat").read_text()
        except OSError:
            continue
        comm, rest = text[text.index("(") + 1:text.rindex(")")], text[text.rindex(")") + 2:].split()
        if rest[0] != "Z" and int(rest[3]) == sid:  # state, ppid, pgrp, session
            out.append(f"{d.name} {comm}")
    return out


def _no_processes_left(sid: int, timeout: float = 60.0) -> None:
    """Every process of the session is gone within timeout (Ray's workers exit once their
    raylet is gone); any left is killed and fails the test."""
    deadline = time.monotonic() + timeout
    while (left := _session(sid)) and time.monotonic() < deadline:
        time.sleep(0.5)
    for line in left:
        try:
            os.kill(int(line.split()[0]), signal.SIGKILL)
        except OSError:
            pass
    assert not left, f"processes left by the sweep: {left}"


def _done(d: Path) -> dict[str, tuple[int, bytes]]:
    return {str(p.parent.relative_to(d / "cells")): (p.stat().st_mtime_ns, p.read_bytes())
            for p in sorted((d / "cells").glob("*/*/done.json"))}


# ----------------------------------------------------------------------------- 1. grid files

def test_a_grid_expands_to_its_cells_and_commands(tmp_path):
    plan = read_grid(_write(tmp_path, FULL), command_parsers())
    # snn8-hdc: 2 T x 2 seeds x 2 noises; mlp-fp32 has no time steps: trained with T 1 only
    assert len(plan.rows) == 8 + 4 and len(plan.cells) == 4 * len(plan.rows)
    cells = {c.id: c for c in plan.cells}
    first = cells["cartpole-v1-snn8-hdc-T1-s0-clean/train"]
    assert first.args == ("train", "--env", "CartPole-v1", "--config", "snn8-hdc", "--T", "1", "--seed", "0",
                          "--teacher", "../../../teachers/CartPole-v1-s0.pt", "--out", "model.pt", "--quiet",
                          "--quick", "--timesteps=20000")
    assert first.deps == () and first.clear == ("teachers/CartPole-v1-s0.pt",)  # it trains the shared teacher
    noisy = cells["cartpole-v1-mlp-fp32-T1-s1-gaussian-0.05/train"]
    assert noisy.args[-1] == "--train-noise=gaussian:0.05"
    assert noisy.args[7:11] == ("--seed", "1", "--teacher", "../../../teachers/CartPole-v1-s1.pt")
    assert noisy.deps == ("cartpole-v1-snn8-hdc-T1-s1-clean/train",) and noisy.clear == ()
    assert "cartpole-v1-mlp-fp32-T2-s0-clean/train" not in cells
    assert cells["cartpole-v1-snn8-hdc-T2-s1-gaussian-0.05/evaluate"].args == (
        "evaluate", "../train/model.pt", "--json", "result.json", "--quiet", "--episodes=100", "--seed=1000")
    assert cells["cartpole-v1-snn8-hdc-T2-s0-clean/verify"].args == (
        "verify", "../train/model.pt", "--json", "result.json", "--quiet", "--episodes=10")
    rb = cells["cartpole-v1-snn8-hdc-T1-s0-clean/robustness"]
    assert rb.args == ("robustness", "../train/model.pt", "--out", "robustness", "--quiet", "--jobs", "1",
                       "--noise=gaussian,poisson", "--levels=0:0.09:0.01", "--episodes=100")
    assert rb.deps == ("cartpole-v1-snn8-hdc-T1-s0-clean/train",)
    seen = set()
    for c in plan.cells:  # dependency order: a hand run in this order works
        assert set(c.deps) <= seen, c.id
        seen.add(c.id)
    assert [r.model for r in plan.rows][:2] == ["cartpole-v1-snn8-hdc-T1-s0-clean",
                                                "cartpole-v1-snn8-hdc-T1-s0-gaussian-0.05"]
    # the same file gives the same plan (cell ids derive from the grid's values only)
    assert read_grid(_write(tmp_path, FULL, "again.toml"), command_parsers()) == plan


BAD = [
    ("unknown top-level key", '[grid]\ntasks = ["CartPole-v1"]\nconfigs = ["snn8"]\nseeds = [0]\n[plot]\nx = 1\n',
     "unknown key 'plot'"),
    ("unknown grid key", '[grid]\ntasks = ["CartPole-v1"]\nconfigs = ["snn8"]\nseeds = [0]\ncolours = [1]\n',
     "[grid] 'colours': unknown key"),
    ("no grid", '[train]\nquick = true\n', "no [grid] table"),
    ("missing axis", '[grid]\ntasks = ["CartPole-v1"]\nseeds = [0]\n', "[grid] configs: missing"),
    ("axis not a list", '[grid]\ntasks = ["CartPole-v1"]\nconfigs = ["snn8"]\nseeds = 0\n', "seeds: expected a list"),
    ("wrong element type", '[grid]\ntasks = ["CartPole-v1"]\nconfigs = ["snn8"]\nseeds = [0.5]\n',
     "seeds: 0.5: expected whole numbers"),
    ("boolean seed", '[grid]\ntasks = ["CartPole-v1"]\nconfigs = ["snn8"]\nseeds = [true]\n', "seeds: True"),
    ("T out of range", '[grid]\ntasks = ["CartPole-v1"]\nconfigs = ["snn8"]\nseeds = [0]\nT = [0]\n', "T: 0"),
    ("empty axis", '[grid]\ntasks = ["CartPole-v1"]\nconfigs = ["snn8"]\nseeds = []\n', "seeds: empty list"),
    ("listed twice", '[grid]\ntasks = ["CartPole-v1"]\nconfigs = ["snn8", "snn8"]\nseeds = [0]\n', "listed twice"),
    ("unknown config", '[grid]\ntasks = ["CartPole-v1"]\nconfigs = ["snn7"]\nseeds = [0]\n', "configs: 'snn7'"),
    ("module:EnvId", '[grid]\ntasks = ["byo_envs:Plant-v0"]\nconfigs = ["snn8"]\nseeds = [0]\n',
     "imports a module"),
    ("unregistered task", '[grid]\ntasks = ["NoSuchTask-v0"]\nconfigs = ["snn8"]\nseeds = [0]\n',
     "not a registered Gymnasium id"),
    ("too many cells", '[grid]\ntasks = ["CartPole-v1"]\nconfigs = ["snn8"]\nT = [' + ", ".join(map(str, range(1, 65)))
     + ']\nseeds = [' + ", ".join(map(str, range(200))) + "]\n", f"at most {MAX_SWEEP_CELLS}"),
    ("unknown option", '[grid]\ntasks = ["CartPole-v1"]\nconfigs = ["snn8"]\nseeds = [0]\n[evaluate]\nepisode = 3\n',
     "`hypersnn-codegen evaluate` has no option --episode"),
    ("option the sweep sets", '[grid]\ntasks = ["CartPole-v1"]\nconfigs = ["snn8"]\nseeds = [0]\n[train]\nseed = 3\n',
     "[train] seed: --seed is set by [grid] seeds"),
    ("option that imports code", '[grid]\ntasks = ["CartPole-v1"]\nconfigs = ["snn8"]\nseeds = [0]\n[verify]\n'
     'env = ["m:E-v0"]\n', "--env is refused"),
    ("flag with a number", '[grid]\ntasks = ["CartPole-v1"]\nconfigs = ["snn8"]\nseeds = [0]\n[train]\nquick = 1\n',
     "--quick is a flag"),
    ("table option value", '[grid]\ntasks = ["CartPole-v1"]\nconfigs = ["snn8"]\nseeds = [0]\n[train]\n'
     'timesteps = {a = 1}\n', "[train] timesteps: expected a string, a number or a list"),
    ("table not a table", 'verify = 3\n[grid]\ntasks = ["CartPole-v1"]\nconfigs = ["snn8"]\nseeds = [0]\n',
     "verify: expected a table"),
    ("not TOML", '[grid\ntasks = 1\n', "not a TOML grid file"),
    ("not UTF-8", b'[grid]\ntasks = ["\xff"]\n', "not UTF-8"),
    ("too large", b"# " + b"x" * MAX_GRID_BYTES + b"\n", f"at most {MAX_GRID_BYTES}"),
]


@pytest.mark.parametrize("text,needle", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_a_bad_grid_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, text, needle):
    path = _write(tmp_path, text)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--local"]) == 2
    err = capsys.readouterr().err
    lines = [l for l in err.splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("hypersnn-codegen: error: ") and needle in lines[0], err
    assert not out.exists()


def test_the_cell_count_is_bounded_before_the_grid_is_expanded(monkeypatch):
    def no(*a, **k):
        raise AssertionError("expanded")

    monkeypatch.setattr(grid, "expand", no)
    huge = {"grid": {"tasks": ["not checked yet"] * 10, "configs": ["x"] * 10, "T": list(range(100)),
                     "seeds": list(range(1000)), "train_noise": [""]}}
    with pytest.raises(HypersnnError, match=r"makes 10000000 cells .* at most"):
        parse_grid(huge, command_parsers())


def test_a_bad_grid_through_the_command_line(tmp_path):
    r = _sweep(_write(tmp_path, BAD[0][1]), "--out", tmp_path / "out", "--local")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "unknown key 'plot'" in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------------- 2. the acceptance run

def test_ray_run_killed_and_resumed_equals_hand_run_and_local_processes(tmp_path):
    grid_file = _write(tmp_path, SMALL)
    plan = read_grid(grid_file, command_parsers())
    ray_dir, hand_dir, local_dir = tmp_path / "ray", tmp_path / "hand", tmp_path / "local"

    # a Ray run (ray.init() here), killed with its whole process group once a cell has
    # finished and another is in flight
    log = open(tmp_path / "killed.log", "w")
    p = subprocess.Popen([sys.executable, "-m", "hypersnn_codegen", "sweep", str(grid_file), "--out", str(ray_dir)],
                         start_new_session=True, stdout=log, stderr=subprocess.STDOUT, env=_env())
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and p.poll() is None:
            started = [d for d in (ray_dir / "cells").glob("*/*") if d.is_dir()]
            finished = [d for d in started if (d / "done.json").exists()]
            if finished and len(started) > len(finished):
                break
            time.sleep(0.2)
        assert p.poll() is None, (tmp_path / "killed.log").read_text()
    finally:
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        p.wait()
        log.close()
    _no_processes_left(p.pid)
    before = _done(ray_dir)
    in_flight = [d for d in (ray_dir / "cells").glob("*/*") if d.is_dir() and not (d / "done.json").exists()]
    assert before and in_flight and len(before) < len(plan.cells)
    assert "(Ray)" in (tmp_path / "killed.log").read_text()

    # resumed on Ray, while the same grid runs in local processes and each cell's
    # command.txt (the resumed run's, once that cell is done) runs by hand, one by one in
    # dependency order, into a fresh directory: the three side by side, on both cores
    logs = {name: open(tmp_path / f"{name}.log", "w+") for name in ("resumed", "local")}
    resumed = subprocess.Popen([sys.executable, "-m", "hypersnn_codegen", "sweep", str(grid_file), "--out",
                                str(ray_dir), "--quiet"], start_new_session=True, stdout=logs["resumed"],
                               stderr=subprocess.STDOUT, env=_env())
    local = subprocess.Popen([sys.executable, "-m", "hypersnn_codegen", "sweep", str(grid_file), "--out",
                              str(local_dir), "--local", "--jobs", "1", "--quiet"], stdout=logs["local"],
                             stderr=subprocess.STDOUT, env=_env())
    try:
        records = {}
        for cell in plan.cells:
            while not (ray_dir / "cells" / cell.id / "done.json").exists():
                assert resumed.poll() is None, f"the resumed sweep ended before {cell.id}"
                time.sleep(0.2)
            d = hand_dir / "cells" / cell.id
            d.mkdir(parents=True)
            command = (ray_dir / "cells" / cell.id / "command.txt").read_text()
            r = subprocess.run(command, shell=True, cwd=d, capture_output=True, text=True, env=_env())
            assert r.returncode == 0, (command, r.stderr)
            records[cell.id] = {"status": "ok", "exit_status": 0}
        hand_summary = summary(plan, str(hand_dir), records)
        assert resumed.wait(timeout=600) == 0 and local.wait(timeout=600) == 0
    finally:
        for child in (resumed, local):
            if child.poll() is None:
                child.kill()
                child.wait()
        text = {name: (f.seek(0), f.read())[1] for name, f in logs.items()}
        for f in logs.values():
            f.close()
    _no_processes_left(resumed.pid)
    assert f"{len(before)} finished before" in text["resumed"], text["resumed"]
    after = _done(ray_dir)
    assert set(after) == {c.id for c in plan.cells}
    assert {k: after[k] for k in before} == before  # not rerun: same mtime, same bytes
    ray_summary = json.loads((ray_dir / "summary.json").read_text())
    assert ray_summary["timing"]["executor"] == "ray" and (ray_dir / "summary.md").exists()
    local_summary = json.loads((local_dir / "summary.json").read_text())

    assert compared(ray_summary) == json.loads(json.dumps(compared(hand_summary))) == compared(local_summary)
    for cell in plan.cells:  # the same commands, whoever ran them
        assert (ray_dir / "cells" / cell.id / "command.txt").read_text() == \
            (local_dir / "cells" / cell.id / "command.txt").read_text()
    rows = ray_summary["rows"]
    assert len(rows) == 4 and all(r[c]["status"] == "ok" for r in rows for c in ("train", "evaluate", "verify",
                                                                                "robustness"))
    assert all(r["verify"]["mismatches"] == 0 and r["verify"]["comparisons"] > 1000 for r in rows)
    assert ray_summary["robustness_kinds"] == ["gaussian"]
    assert all(isinstance(r["robustness"]["mean_reward"]["gaussian"], float) and
               isinstance(r["train"]["test_reward_mean"], float) and r["evaluate"]["episodes"] == 2 for r in rows)
    assert sorted(p.name for p in (ray_dir / "teachers").iterdir()) == ["CartPole-v1-s0.pt", "CartPole-v1-s1.pt"]


# ----------------------------------------------------------------------------- 3. without Ray

FAILING = """
[grid]
tasks = ["CartPole-v1"]
configs = ["snn8-hdc"]
seeds = [0]
[train]
timesteps = 0
[evaluate]
episodes = 1
"""


@pytest.fixture
def no_ray(tmp_path):
    """An environment in which `import ray` fails, as where Ray is not installed."""
    shim = tmp_path / "shim" / "ray"
    shim.mkdir(parents=True)
    (shim / "__init__.py").write_text("raise ImportError('No module named ray (simulated)')\n")
    return _env(PYTHONPATH=os.pathsep.join([str(shim.parent), os.environ.get("PYTHONPATH", "")]))


def test_without_ray_the_cells_run_in_local_processes(tmp_path, no_ray):
    r = _sweep(_write(tmp_path, FAILING), "--out", tmp_path / "out", env=no_ray)
    assert r.returncode == 1, r.stderr  # its one cell fails (timesteps 0): it ran
    assert "Ray is not installed" in r.stderr and "local processes" in r.stderr, r.stderr
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["timing"]["executor"] == "local"


def test_ray_address_without_ray_is_one_line(tmp_path, no_ray):
    r = _sweep(_write(tmp_path, FAILING), "--out", tmp_path / "out", "--ray-address", "127.0.0.1:6379", env=no_ray)
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "--ray-address: Ray is not installed" in lines[0], r.stderr
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------------- 4. a failed cell

def test_a_failed_cell_is_marked_and_kept_unless_retry_failed(tmp_path):
    grid_file, out = _write(tmp_path, FAILING), tmp_path / "out"
    r = _sweep(grid_file, "--out", out, "--local")
    assert r.returncode == 1, r.stderr
    s = json.loads((out / "summary.json").read_text())
    train, evaluate = "cartpole-v1-snn8-hdc-T1-s0-clean/train", "cartpole-v1-snn8-hdc-T1-s0-clean/evaluate"
    assert s["cells"][train]["status"] == "failed (exit 2)" and "--timesteps" in s["cells"][train]["message"]
    assert s["cells"][evaluate]["status"] == "blocked" and s["not_ok"] == [evaluate, train]
    assert s["rows"][0]["train"]["status"] == "failed (exit 2)"
    md = (out / "summary.md").read_text()
    assert "failed (exit 2)" in md and "--timesteps" in md and "failed (exit 2)" in r.stdout
    done = json.loads((out / "cells" / train / "done.json").read_text())
    assert done["status"] == "failed" and done["exit_status"] == 2 and done["hypersnn_codegen"]
    assert done["commit"] == git_commit(_imported_tree())
    command = (out / "cells" / train / "command.txt").read_text().split()
    assert command[0] == sys.executable and command[2:6] == ["-m", "hypersnn_codegen", "train", "--env"]
    kept = _done(out)

    r = _sweep(grid_file, "--out", out, "--local")
    assert r.returncode == 1 and _done(out) == kept  # not rerun
    assert "1 finished before, 0 run now" in r.stdout

    r = _sweep(grid_file, "--out", out, "--local", "--retry-failed")
    assert r.returncode == 1 and "0 finished before, 1 run now" in r.stdout, r.stdout
    assert _done(out)[train][0] != kept[train][0]  # rerun (and failed again)


# ----------------------------------------------------------------------------- resuming: what runs again

def test_a_resume_reruns_the_cells_whose_command_changed_and_those_after_them(tmp_path):
    from hypersnn_codegen.evaluation.grid_run import schedule

    plan = read_grid(_write(tmp_path, SMALL), command_parsers())
    out = tmp_path / "out"

    def finish(cell, status="ok", args=None):
        d = out / "cells" / cell.id
        d.mkdir(parents=True, exist_ok=True)
        (d / "done.json").write_text(json.dumps({"id": cell.id, "status": status, "exit_status": 0 if status == "ok"
                                                 else 2, "command": list(args or cell.args)}))

    for cell in plan.cells:
        finish(cell)
    kept, to_run, blocked = schedule(plan.cells, str(out))
    assert len(kept) == len(plan.cells) and not to_run and not blocked

    owner = plan.cells[0]  # mlp-fp32 seed 0's train cell: it trains the teacher snn8 seed 0 reuses
    finish(owner, args=[*owner.args, "--solved=100"])  # its command was another
    kept, to_run, blocked = schedule(plan.cells, str(out))
    assert sorted(c.id for c in to_run) == sorted(c.id for c in plan.cells if c.id.startswith(
        ("cartpole-v1-mlp-fp32-T1-s0-clean/", "cartpole-v1-snn8-T1-s0-clean/")))

    finish(owner, status="failed")
    kept, to_run, blocked = schedule(plan.cells, str(out))
    assert owner.id in kept and not to_run and len(blocked) == 7  # its 3 cells, and snn8 seed 0's 4
    kept, to_run, blocked = schedule(plan.cells, str(out), retry_failed=True)
    assert len(to_run) == 8 and not blocked

    finish(owner)
    (out / "cells" / plan.cells[1].id / "done.json").write_text("{not json")  # not one the sweep wrote
    kept, to_run, blocked = schedule(plan.cells, str(out))
    assert to_run == [plan.cells[1]]


def test_a_second_sweep_into_a_running_ones_directory_is_refused(tmp_path, capsys):
    from hypersnn_codegen.evaluation.grid_run import SweepLock

    out = tmp_path / "out"
    out.mkdir()
    with SweepLock(out):
        assert main(["sweep", str(_write(tmp_path, FAILING)), "--out", str(out), "--local"]) == 2
    assert "another sweep is running in it" in capsys.readouterr().err
    assert not (out / "summary.json").exists()
