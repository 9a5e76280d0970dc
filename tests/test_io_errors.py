"""Writing outputs (issue 17, items 5, 7, 18): every write is all-or-nothing on any file
system, honours the umask, and a file-system problem is one line, exit 2, nothing left
behind. Closed pipes, Ctrl-C and stale robustness plots too."""

import errno
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from conftest import EXAMPLE, ROOT
from hypersnn_codegen import fileio
from hypersnn_codegen.commands.cli import main
from hypersnn_codegen.codegen.render import RUNTIME_HEADER
from hypersnn_codegen.errors import HypersnnError

CLI = [sys.executable, "-m", "hypersnn_codegen"]


def run_main(capsys, *args):
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line_error(rc, err, *needles):
    assert rc == 2, (rc, err)
    assert "Traceback" not in err, err
    lines = [l for l in err.splitlines() if l.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("hypersnn-codegen: error: "), lines[0]
    for needle in needles:
        assert needle in lines[0], lines[0]


def tree(root: Path) -> dict:
    """Every entry under root (not following links): its bytes, link target or 'dir'."""
    entries = {}
    for base, dirs, files in os.walk(root):
        for name in dirs + files:
            p = Path(base) / name
            rel = str(p.relative_to(root))
            if p.is_symlink():
                entries[rel] = ("link", os.readlink(p))
            elif p.is_dir():
                entries[rel] = "dir"
            else:
                entries[rel] = p.read_bytes()
    return entries


# ----------------------------------------------------------------------- one line per failure

# each writer: the command writing `target`, and whether target is a file or a directory
def _evaluate_json(t):
    return ["evaluate", EXAMPLE, "--episodes", "1", "--max-steps", "5", "--quiet", "--json", t]


def _report_out(t):
    return ["report", EXAMPLE, "--summary", "--out", t]


def _export_out(t):
    return ["export", EXAMPLE, "--out", t]


def _robustness_out(t):
    return ["robustness", EXAMPLE, "--noise", "gaussian", "--levels", "0", "--episodes", "1", "--max-steps", "5",
            "--jobs", "1", "--quiet", "--out", t]


FILE_WRITERS = {"evaluate --json": _evaluate_json, "report --out": _report_out}
DIR_WRITERS = {"export --out": _export_out, "robustness --out": _robustness_out}


def _fail_replace(monkeypatch, err):
    real = os.replace

    def replace(src, dst, *a, **k):
        if ".hypersnn-" in str(src):  # only fileio's renames (matplotlib has its own)
            raise OSError(err, os.strerror(err), str(src), str(dst))
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", replace)


def _fail_fsync(monkeypatch, err):
    def fsync(fd):
        raise OSError(err, os.strerror(err))

    monkeypatch.setattr(os, "fsync", fsync)


def _setup(case, tmp_path, monkeypatch, is_dir):
    """The target path for `case`, after creating what it needs (an old output to keep)."""
    name = "out" if is_dir else "out.json"
    if case in ("read-only", "full disk"):
        target = tmp_path / name
        if is_dir:
            target.mkdir()
            (target / "old.txt").write_text("old")
        else:
            target.write_text("old")
        if case == "read-only":
            _fail_replace(monkeypatch, errno.EROFS)
        else:
            _fail_fsync(monkeypatch, errno.ENOSPC)
        return target, "Read-only file system" if case == "read-only" else "No space left on device"
    if case == "parent is a file":
        (tmp_path / "file").write_text("x")
        return tmp_path / "file" / name, "Not a directory"
    if case == "dangling symlink target":
        (tmp_path / name).symlink_to(tmp_path / "nowhere" / name)
        return tmp_path / name, "dangling symbolic link"
    if case == "dangling symlink parent":
        (tmp_path / "link").symlink_to(tmp_path / "nowhere")
        return tmp_path / "link" / name, "dangling symbolic link"
    if case == "names the other kind":  # a file output naming a directory, and the reverse
        target = tmp_path / name
        if is_dir:
            target.write_text("x")
            return target, "not a directory"
        target.mkdir()
        return target, "Is a directory"
    if case == "name too long":
        return tmp_path / ("n" * 256), "File name too long"
    raise AssertionError(case)


CASES = ["read-only", "full disk", "parent is a file", "dangling symlink target", "dangling symlink parent",
         "names the other kind", "name too long"]


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("writer", [*FILE_WRITERS, *DIR_WRITERS])
def test_file_system_errors_are_one_line_and_leave_nothing(tmp_path, monkeypatch, capsys, writer, case):
    is_dir = writer in DIR_WRITERS
    target, reason = _setup(case, tmp_path, monkeypatch, is_dir)
    before = tree(tmp_path)
    rc, _, err = run_main(capsys, *(FILE_WRITERS | DIR_WRITERS)[writer](target))
    assert_one_line_error(rc, err, str(target) if case != "name too long" else "n" * 200, reason)
    assert tree(tmp_path) == before  # the old output intact, no temporary file, no stage


@pytest.mark.parametrize("case", ["read-only", "full disk", "parent is a file", "name too long"])
def test_checkpoint_save_errors(tmp_path, monkeypatch, case):
    from hypersnn_codegen.model.checkpoint import save

    ck = torch.load(EXAMPLE, weights_only=True)
    target, reason = _setup(case, tmp_path, monkeypatch, is_dir=False)
    before = tree(tmp_path)
    with pytest.raises(HypersnnError) as e:
        save(ck, target)
    assert reason in str(e.value) and "\n" not in str(e.value)
    assert tree(tmp_path) == before


@pytest.mark.parametrize("writer", [*FILE_WRITERS, *DIR_WRITERS])
def test_a_legal_long_name_is_written(tmp_path, capsys, writer):
    """NAME_MAX is 255: a 250-character output name works (the temporary names are short)."""
    target = tmp_path / ("n" * 245 + ".json")
    rc, _, err = run_main(capsys, *(FILE_WRITERS | DIR_WRITERS)[writer](target))
    assert rc == 0, err
    assert target.exists() and sorted(os.listdir(tmp_path)) == [target.name]
    if writer in DIR_WRITERS:
        assert not [n for n in os.listdir(target) if n.startswith(".")]


def test_writes_through_a_symlink_to_a_file(tmp_path, capsys):
    real = tmp_path / "real.json"
    real.write_text("old")
    (tmp_path / "link.json").symlink_to(real)
    rc, _, err = run_main(capsys, *_evaluate_json(tmp_path / "link.json"))
    assert rc == 0, err
    assert (tmp_path / "link.json").is_symlink() and json.loads(real.read_text())["results"]


def test_a_created_parent_is_removed_on_failure(tmp_path, monkeypatch, capsys):
    _fail_fsync(monkeypatch, errno.ENOSPC)
    rc, _, err = run_main(capsys, *_export_out(tmp_path / "a" / "b" / "c"))
    assert_one_line_error(rc, err, "No space left on device")
    assert os.listdir(tmp_path) == []


# ----------------------------------------------------------------------- modes

@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_written_files_honour_the_umask(tmp_path, capsys, umask):
    from hypersnn_codegen.model.checkpoint import save

    want = 0o666 & ~umask
    old = os.umask(umask)
    try:
        save(torch.load(EXAMPLE, weights_only=True), tmp_path / "ck.pt")
        assert run_main(capsys, *_evaluate_json(tmp_path / "e.json"))[0] == 0
        assert run_main(capsys, *_robustness_out(tmp_path / "rb"))[0] == 0
        assert run_main(capsys, *_export_out(tmp_path / "c"))[0] == 0
    finally:
        os.umask(old)
    files = [tmp_path / "ck.pt", tmp_path / "e.json", tmp_path / "rb/CartPole-v1-gaussian.png",
             tmp_path / "rb/results.json", tmp_path / "c/snn8_hdc.h", tmp_path / "c" / RUNTIME_HEADER]
    assert {str(f): oct(f.stat().st_mode & 0o777) for f in files} == {str(f): oct(want) for f in files}


# ----------------------------------------------------------------------- the exported set

OLD_SET = {"snn8_hdc.h": b"/* old model */\n", RUNTIME_HEADER: b"/* old runtime */\n"}


def _old_set(d: Path, runtime_differs: bool = True) -> dict:
    d.mkdir()
    (d / "snn8_hdc.h").write_bytes(OLD_SET["snn8_hdc.h"])
    runtime = OLD_SET[RUNTIME_HEADER] if runtime_differs else (ROOT / "runtime" / RUNTIME_HEADER).read_bytes()
    (d / RUNTIME_HEADER).write_bytes(runtime)
    (d / "notes.txt").write_bytes(b"the user's")
    return tree(d)


def _new_set(capsys, d: Path) -> dict:
    assert run_main(capsys, *_export_out(d))[0] == 0
    return tree(d)


def _is_new_set(t: dict) -> bool:
    """An export's files (compared by what they are, not byte for byte with an earlier
    export: the templates may change while the tests run)."""
    return (t.get("snn8_hdc.h", b"").startswith(b"/*\n * snn8_hdc.h -- generated by hypersnn-codegen")
            and b"hypersnn" in t.get(RUNTIME_HEADER, b"") and t[RUNTIME_HEADER] != OLD_SET[RUNTIME_HEADER])


@pytest.mark.parametrize("runtime_differs", [True, False])
def test_a_failed_rename_at_any_step_leaves_the_old_set(tmp_path, monkeypatch, capsys, runtime_differs):
    real = os.replace
    calls = []

    def counting(src, dst, *a, **k):
        calls.append(1)
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", counting)
    old = _old_set(tmp_path / "count", runtime_differs)
    assert run_main(capsys, *_export_out(tmp_path / "count"))[0] == 0
    renames = len(calls)
    assert renames == (2 if runtime_differs else 1)  # an identical runtime header is not replaced
    for k in range(1, renames + 1):
        d = tmp_path / f"fail{k}"
        old = _old_set(d, runtime_differs)
        calls.clear()

        def failing(src, dst, *a, **kw):
            calls.append(1)
            if len(calls) == k:
                raise OSError(errno.EIO, os.strerror(errno.EIO), str(src), str(dst))
            return real(src, dst, *a, **kw)

        monkeypatch.setattr(os, "replace", failing)
        rc, _, err = run_main(capsys, *_export_out(d))
        assert_one_line_error(rc, err, str(d), "Input/output error")
        assert tree(d) == old, k
    monkeypatch.setattr(os, "replace", real)
    d = tmp_path / "fail1"
    after = _new_set(capsys, d)
    assert _is_new_set(after) and sorted(after) == sorted(old) and after["notes.txt"] == b"the user's"


def test_an_interrupt_between_the_renames_puts_the_old_runtime_back(tmp_path, monkeypatch, capsys):
    d = tmp_path / "c"
    old = _old_set(d)
    real = os.replace

    def interrupted(src, dst, *a, **k):
        if Path(dst).name == "snn8_hdc.h" and ".hypersnn-stage-" in str(src):
            raise KeyboardInterrupt
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", interrupted)
    assert run_main(capsys, *_export_out(d))[0] == 130
    assert tree(d) == old


def test_an_interrupt_just_after_the_commit_keeps_the_new_set(tmp_path, monkeypatch, capsys):
    """Ctrl-C once NAME.h is renamed: undoing the runtime header then would pair the new
    NAME.h with the old runtime; the new set stays."""
    d = tmp_path / "c"
    _old_set(d)
    real = os.replace

    def interrupted_after(src, dst, *a, **k):
        real(src, dst, *a, **k)
        if Path(dst).name == "snn8_hdc.h":
            raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", interrupted_after)
    assert run_main(capsys, *_export_out(d))[0] == 130
    assert _is_new_set(tree(d)) and not [n for n in os.listdir(d) if n.startswith(".")]


def _paused_export(d: Path, step: str) -> subprocess.Popen:
    env = dict(os.environ, **{fileio.PAUSE_ENV: step})
    p = subprocess.Popen([*CLI, "export", str(EXAMPLE), "--out", str(d)], env=env, stderr=subprocess.PIPE,
                         stdout=subprocess.DEVNULL, text=True)
    seen = []
    while f"paused at {step}" not in (line := p.stderr.readline()):
        seen.append(line)
        assert line and len(seen) < 50, seen  # the writer reached the step and waits there
    return p


def _kill(p: subprocess.Popen) -> None:
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    p.stderr.close()


@pytest.mark.parametrize("step", ["staged", "support"])
def test_kill_9_leaves_a_consistent_set_and_the_next_export_cleans_up(tmp_path, capsys, step):
    d = tmp_path / "c"
    old = _old_set(d)
    _kill(_paused_export(d, step))
    left = tree(d)
    stages = [n for n in os.listdir(d) if n.startswith(fileio.STAGE_PREFIX)]
    assert len(stages) == 1
    assert left["snn8_hdc.h"] == old["snn8_hdc.h"]  # not committed: the old model header
    if step == "staged":
        assert left[RUNTIME_HEADER] == old[RUNTIME_HEADER]
    else:  # the runtime header was replaced first (the only window a crash can show)
        assert left[RUNTIME_HEADER] != old[RUNTIME_HEADER] and b"hypersnn" in left[RUNTIME_HEADER]
    after = _new_set(capsys, d)
    assert not [n for n in os.listdir(d) if n.startswith(".")]
    assert _is_new_set(after) and sorted(after) == sorted(old)


def test_a_live_writers_stage_is_not_cleaned_up(tmp_path):
    """Two exports into one directory take turns (the directory's flock): the second waits
    and leaves the first one's stage alone; once the first is gone, it cleans up and writes."""
    d = tmp_path / "c"
    _old_set(d)
    first = _paused_export(d, "staged")
    (stage,) = [n for n in os.listdir(d) if n.startswith(fileio.STAGE_PREFIX)]
    second = subprocess.Popen([*CLI, "export", str(EXAMPLE), "--out", str(d)], stderr=subprocess.PIPE, text=True,
                              stdout=subprocess.DEVNULL)
    try:
        with pytest.raises(subprocess.TimeoutExpired):
            second.wait(timeout=20)  # waits for the lock (the import takes a few seconds)
        assert stage in os.listdir(d)
        _kill(first)
        assert second.wait(timeout=120) == 0, second.stderr.read()
    finally:
        if second.poll() is None:
            second.kill()
        second.wait()
        second.stderr.close()
    assert _is_new_set(tree(d)) and not [n for n in os.listdir(d) if n.startswith(".")]


def test_recovery_restores_the_old_runtime_before_anything_else(tmp_path, monkeypatch, capsys):
    """After a kill between the renames, the next export undoes the stale stage first: if it
    fails too, the directory holds the complete old set again."""
    d = tmp_path / "c"
    old = _old_set(d)
    _kill(_paused_export(d, "support"))
    assert tree(d)[RUNTIME_HEADER] != old[RUNTIME_HEADER]
    _fail_fsync(monkeypatch, errno.ENOSPC)
    rc, _, err = run_main(capsys, *_export_out(d))
    assert_one_line_error(rc, err, "No space left on device")
    assert tree(d) == old


def test_a_first_export_killed_leaves_no_lone_runtime_after_recovery(tmp_path, monkeypatch, capsys):
    d = tmp_path / "c"
    d.mkdir()
    _kill(_paused_export(d, "support"))
    assert RUNTIME_HEADER in os.listdir(d) and "snn8_hdc.h" not in os.listdir(d)
    _fail_fsync(monkeypatch, errno.ENOSPC)
    assert run_main(capsys, *_export_out(d))[0] == 2
    assert os.listdir(d) == []


def test_a_killed_single_write_leaves_a_temporary_the_next_write_removes(tmp_path, capsys):
    target = tmp_path / "r.md"
    env = dict(os.environ, **{fileio.PAUSE_ENV: "written"})
    p = subprocess.Popen([*CLI, *map(str, _report_out(target))], env=env, stderr=subprocess.PIPE,
                         stdout=subprocess.DEVNULL, text=True)
    while "paused at written" not in (line := p.stderr.readline()):
        assert line, "the writer never reached the step"
    _kill(p)
    assert [n for n in os.listdir(tmp_path) if n.startswith(fileio.TEMP_PREFIX)]
    assert run_main(capsys, *_report_out(target))[0] == 0
    assert os.listdir(tmp_path) == ["r.md"]


# ----------------------------------------------------------------------- pipes and Ctrl-C

def test_a_closed_stdout_exits_141_without_a_traceback(tmp_path):
    """`verify ... | head -1`: not 1 (a mismatch), not a traceback."""
    p = subprocess.Popen([*CLI, "verify", str(EXAMPLE), "--episodes", "2", "--max-steps", "50",
                          "--random-inputs", "100", "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()  # the reader goes away before the command prints
    err = p.stderr.read().decode()
    assert p.wait(timeout=300) == 141, err
    assert "Traceback" not in err and "Exception ignored" not in err, err


def test_ctrl_c_in_robustness_is_one_line_and_writes_nothing(tmp_path):
    out = tmp_path / "rb"
    # four models: jobs (one per model and noise kind) long after the first one has finished,
    # which is when the signal is sent; on a loaded machine a one-model run could end first,
    # and a signal to an exited process says nothing about Ctrl-C
    models = [EXAMPLE.parent / f"{c}.pt" for c in ("snn8-hdc", "snn8", "snn32", "mlp-fp32")]
    p = subprocess.Popen([*CLI, "robustness", *map(str, models), "--episodes", "300", "--jobs", "2",
                          "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
                         env=dict(os.environ, PYTHONFAULTHANDLER="1"),  # SIGABRT dumps its threads
                         # as a shell starts a foreground job: SIGINT at its default. An ignored
                         # signal stays ignored across exec, and the test process may ignore it
                         # (a pytest-xdist worker did: the tool then never saw Ctrl-C, and its
                         # stacks showed it still polling its workers 60 s later)
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    os.set_blocking(p.stderr.fileno(), False)
    err = b""
    deadline = time.monotonic() + 240
    while not re.search(rb"\| *[1-9]\d*/\d+", err):  # an episode finished: the workers are running
        assert p.poll() is None and time.monotonic() < deadline, err.decode(errors="replace")
        time.sleep(0.1)
        err += p.stderr.read() or b""
    assert p.poll() is None, err.decode(errors="replace")  # still running when Ctrl-C comes
    os.killpg(p.pid, signal.SIGINT)  # what Ctrl-C does: SIGINT to the whole process group
    hung = False
    try:
        p.wait(timeout=60)
    except subprocess.TimeoutExpired:
        # seen once under load (issue 17's follow-up): keep where every thread of the tool was
        hung = True
        os.kill(p.pid, signal.SIGABRT)
        time.sleep(3)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    os.set_blocking(p.stderr.fileno(), True)
    err = (err + p.stderr.read()).decode(errors="replace")
    assert not hung, "no exit 60 s after Ctrl-C; the tool's threads then:\n" + \
        "\n".join(l for l in err.replace("\r", "\n").splitlines() if not l.startswith("robustness:"))
    assert p.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    lines = [l for l in err.replace("\r", "\n").splitlines() if l.strip() and not l.startswith("robustness:")]
    assert lines == ["hypersnn-codegen: interrupted"], err
    assert not out.exists()


# ----------------------------------------------------------------------- robustness outputs

def _cell(model, config, noise, level=0.0):
    return {"model": model, "task": "CartPole-v1", "config": config, "T": 1, "label": config, "noise": noise,
            "level": level, "reward_mean": 10.0, "reward_std": 1.0, "reward_min": 9.0, "reward_max": 11.0,
            "rewards": [9.0, 11.0]}


def _result(cells):
    return {"schema": "hypersnn-codegen/robustness/1", "backend": "reference", "episodes": 2, "seed": 0,
            "noise": sorted({c["noise"] for c in cells}), "levels": None, "results": cells, "timing": [],
            "jobs": 1, "wall_time_s": 0.0}


def test_plot_lines_are_labelled_by_model(monkeypatch):
    from matplotlib.axes import Axes

    from hypersnn_codegen.evaluation.robustness import figures

    labels = []
    real = Axes.plot

    def plot(self, *a, **k):
        labels.append(k.get("label"))
        return real(self, *a, **k)

    monkeypatch.setattr(Axes, "plot", plot)
    cells = [_cell(f"runs/{m}", "snn8-hdc", "gaussian", lv) for m in ("seed0.pt", "seed1.pt") for lv in (0.0, 0.1)]
    figures(_result(cells))
    assert len(labels) == 2 and labels[0] != labels[1]
    assert all("seed" in l and "8-bit input + 8-bit SNN + HDC" in l and "T = 1" in l for l in labels), labels


def test_a_reused_out_loses_only_the_plots_the_previous_run_wrote(tmp_path):
    from hypersnn_codegen.evaluation.robustness import write_outputs

    out = tmp_path / "rb"
    write_outputs(_result([_cell("a.pt", "snn8", "gaussian"), _cell("a.pt", "snn8", "uniform")]), out)
    assert {"CartPole-v1-gaussian.png", "CartPole-v1-uniform.png"} <= set(os.listdir(out))
    (out / "mine.png").write_bytes(b"the user's")  # not written by robustness: stays
    (tmp_path / "outside.png").write_bytes(b"x")
    write_outputs(_result([_cell("a.pt", "snn8", "poisson")]), out)
    assert sorted(os.listdir(out)) == ["CartPole-v1-poisson.png", "mine.png", "results.csv", "results.json"]
    # a results.json that lists other files (hostile, or not ours) never makes us delete them
    data = json.loads((out / "results.json").read_text())
    data["plots"] = ["../outside.png", "mine.png/", "/etc/passwd", ".hidden.png", 7]
    (out / "results.json").write_text(json.dumps(data))
    write_outputs(_result([_cell("a.pt", "snn8", "jitter")]), out)
    assert (tmp_path / "outside.png").exists() and (out / "mine.png").exists()
    (out / "results.json").write_text("[" * 100000)  # unreadable: nothing is removed
    write_outputs(_result([_cell("a.pt", "snn8", "gaussian")]), out)
    assert (out / "CartPole-v1-jitter.png").exists() and (out / "mine.png").exists()


def test_levels_and_steps_are_bounded_before_they_are_made(capsys):
    for spec, needle in [("0:inf:1", "finite"), ("0:1e9:1e-9", "at most 1000"), ("0:1e308:1e-308", "at most 1000"),
                         (",".join(["0.1"] * 1001), "at most 1000")]:
        rc, _, err = run_main(capsys, "robustness", EXAMPLE, "--levels", spec)
        assert_one_line_error(rc, err, "--levels", needle)
    from hypersnn_codegen.evaluation.robustness import parse_levels

    assert len(parse_levels("0:999:1")) == 1000
    for spec in ("1..1000000000000", "0..65", "-1..3", "1,2,99"):
        rc, _, err = run_main(capsys, "mpc", EXAMPLE, f"--steps={spec}")
        assert_one_line_error(rc, err, "--steps", "0..64")
    rc, _, err = run_main(capsys, "mpc", EXAMPLE, "--steps=5..3")
    assert_one_line_error(rc, err, "--steps", "empty")


def test_mpc_prints_the_policy_alone_by_default(tmp_path, capsys):
    rc, out, err = run_main(capsys, "mpc", EXAMPLE, "--episodes", "2", "--max-steps", "20", "--quiet",
                            "--json", tmp_path / "m.json")
    assert rc == 0, err
    rows = json.loads((tmp_path / "m.json").read_text())["rows"]
    assert [r["lookahead"] for r in rows] == list(range(9))
    assert "| 0 (no MPC) |" in out and rows[0]["inferences_per_step"] == 1


# ----------------------------------------------------------------------- real mounts

def _in_mount_namespace(script: str) -> subprocess.CompletedProcess:
    """Run a shell script in a private mount namespace (root: tmpfs mounts vanish with it)."""
    import shutil

    if shutil.which("unshare") is None or subprocess.run(["unshare", "-m", "true"]).returncode != 0:
        pytest.skip("no mount namespaces here (unshare -m)")
    return subprocess.run(["unshare", "-m", "sh", "-euc", script], capture_output=True, text=True)


def test_export_to_a_mount_point_and_to_a_read_only_file_system(tmp_path):
    """--out naming a mount point works (the stage is inside it, so no rename crosses file
    systems); a read-only file system is one line, exit 2, the old files intact."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    cli = " ".join([sys.executable, "-m", "hypersnn_codegen"])
    r = _in_mount_namespace(f"""
        mount -t tmpfs tmpfs {mnt}
        {cli} export {EXAMPLE} --out {mnt} > /dev/null
        ls -A {mnt}
        echo old > {mnt}/e.json
        mount -o remount,ro {mnt}
        set +e
        {cli} export {EXAMPLE} --out {mnt} --name other; echo "export rc=$?"
        {cli} evaluate {EXAMPLE} --episodes 1 --max-steps 5 --quiet --json {mnt}/e.json > /dev/null
        echo "evaluate rc=$?"
        ls -A {mnt}; cat {mnt}/e.json
    """)
    lines = r.stdout.splitlines()
    assert sorted(lines[:2]) == [RUNTIME_HEADER, "snn8_hdc.h"], (r.stdout, r.stderr)
    assert "export rc=2" in lines and "evaluate rc=2" in lines, (r.stdout, r.stderr)
    assert sorted(lines[-4:-1]) == ["e.json", RUNTIME_HEADER, "snn8_hdc.h"] and lines[-1] == "old", r.stdout
    errors = r.stderr.strip().splitlines()
    assert len(errors) == 2 and all("Read-only file system" in e and "Traceback" not in e for e in errors), r.stderr
    assert errors[0].startswith(f"hypersnn-codegen: error: --out {mnt}")
    assert errors[1].startswith(f"hypersnn-codegen: error: --json {mnt}/e.json")


def test_a_confusion_plot_that_cannot_be_written(tmp_path, monkeypatch, capsys):
    plots = tmp_path / "plots"
    _fail_fsync(monkeypatch, errno.ENOSPC)
    rc, _, err = run_main(capsys, "evaluate", ROOT / "examples/digits/snn8-hdc.pt", "--plots", plots, "--quiet")
    assert_one_line_error(rc, err, f"--plots {plots}/snn8-hdc-reference-confusion.png", "No space left on device")
    assert os.listdir(tmp_path) == []


# ----------------------------------------------------------------------- devices and FIFOs

def test_a_device_or_fifo_is_written_into_not_replaced(tmp_path, capsys):
    """--json /dev/null must not turn the device into a file (renaming over it would, as
    root); a FIFO gets the JSON. Both made in tmp_path, so a failure breaks nothing else."""
    import stat
    import threading

    null = tmp_path / "null"
    os.mknod(null, stat.S_IFCHR | 0o666, os.makedev(1, 3))  # a second /dev/null
    assert run_main(capsys, *_evaluate_json(null))[0] == 0
    from hypersnn_codegen.model.checkpoint import save

    save(torch.load(EXAMPLE, weights_only=True), null)  # checked (it must load) in a private copy
    assert stat.S_ISCHR(null.stat().st_mode)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    assert run_main(capsys, *_evaluate_json(fifo))[0] == 0
    reader.join(timeout=60)
    assert stat.S_ISFIFO(fifo.stat().st_mode) and json.loads(got[0])["results"]
    assert sorted(os.listdir(tmp_path)) == ["fifo", "null"]
