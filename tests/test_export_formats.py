"""`export --format F` and `--zip`, for every format: the same header bytes in each, a wrong
--format, an --out that exists, all or nothing (a set in subdirectories included), the same
bytes twice. What each format's files mean and build: tests/test_format_<format>.py."""

import os
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from conftest import ROOT, run_cli

from hypersnn_codegen import fileio
from hypersnn_codegen.commands.cli import main
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.codegen.formats import FORMATS

SPIKING = ROOT / "examples" / "cartpole" / "snn8-hdc.pt"
FLOAT = ROOT / "examples" / "cartpole" / "mlp-fp32.pt"
HEADERS = ("snn8_hdc.h", "hypersnn_runtime.h")


def cli(*args):
    """The command in this process (a subprocess would import torch again: seconds a run),
    as subprocess.run's result: returncode, stdout, stderr."""
    import contextlib
    import io
    import types

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in args])
    return types.SimpleNamespace(returncode=rc, stdout=out.getvalue(), stderr=err.getvalue())


def tree(d: Path) -> dict[str, bytes]:
    return {p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def assert_one_line_error(r, needle):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    """{format: its tree} of the shipped CartPole snn8-hdc, each exported once."""
    base = tmp_path_factory.mktemp("formats")
    found = {}
    for fmt in FORMATS:
        r = cli("export", SPIKING, "--format", fmt, "--out", base / fmt)
        assert r.returncode == 0, (fmt, r.stderr)
        found[fmt] = tree(base / fmt)
    return found


@pytest.mark.parametrize("fmt", [f for f in FORMATS if f != "nir"])
def test_every_c_format_holds_the_header_bytes_unchanged(exports, fmt):
    header = exports["header"]
    assert sorted(header) == sorted(HEADERS)
    for name in HEADERS:
        holders = [p for p in exports[fmt] if p.split("/")[-1] == name]
        assert holders, (fmt, name, sorted(exports[fmt]))
        assert all(exports[fmt][p] == header[name] for p in holders), (fmt, name)


def test_the_formats_are_listed_in_help():
    r = run_cli("export", "--help")
    assert r.returncode == 0
    for fmt in FORMATS:
        assert fmt in r.stdout


@pytest.mark.parametrize("bad", ["bogus", "", "HEADER", "../header", "nir;rm"])
def test_a_wrong_format_is_one_line_and_writes_nothing(tmp_path, bad):
    out = tmp_path / "out"
    r = cli("export", SPIKING, "--format", bad, "--out", out)
    assert_one_line_error(r, "unknown format")
    assert "header, arduino, platformio, cmake, nir" in r.stderr
    assert not out.exists()


def test_a_wrong_format_fails_before_the_checkpoint_is_read(tmp_path):
    r = run_cli("export", tmp_path / "missing.pt", "--format", "tflite", "--out", tmp_path / "o")
    assert_one_line_error(r, "unknown format 'tflite'")


def test_nir_refuses_a_model_that_does_not_spike(tmp_path):
    out = tmp_path / "o"
    r = cli("export", FLOAT, "--format", "nir", "--out", out)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not out.exists()


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_same_model_same_bytes(tmp_path, exports, fmt):
    r = cli("export", SPIKING, "--format", fmt, "--out", tmp_path / "again")
    assert r.returncode == 0, r.stderr
    assert tree(tmp_path / "again") == exports[fmt]


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_an_existing_out_is_written_into_and_the_users_files_stay(tmp_path, exports, fmt):
    out = tmp_path / "lib"
    (out / "src").mkdir(parents=True)
    (out / "notes.txt").write_text("mine")
    (out / "src" / "mine.c").write_text("int x;")
    r = cli("export", SPIKING, "--format", fmt, "--out", out)
    assert r.returncode == 0, r.stderr
    got = tree(out)
    assert got.pop("notes.txt") == b"mine" and got.pop("src/mine.c") == b"int x;"
    assert got == exports[fmt]
    assert not [p for p in out.rglob(".hypersnn*")]


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_an_out_that_is_a_file_is_one_line_and_stays(tmp_path, fmt):
    out = tmp_path / "lib"
    out.write_text("a file")
    r = cli("export", SPIKING, "--format", fmt, "--out", out)
    assert_one_line_error(r, str(out))
    assert out.read_text() == "a file"


def test_a_tree_whose_file_is_in_the_way_is_one_line_and_nothing_changes(tmp_path, exports):
    """A directory where the set needs a file: the error names it, and the export leaves
    the tree as it was (files and directories it had put in place are taken back)."""
    fmt = next(f for f in FORMATS if any("/" in p for p in exports[f]))
    out = tmp_path / "lib"
    deepest = max(exports[fmt], key=lambda p: p.count("/"))
    (out / deepest).mkdir(parents=True)  # a directory named like one of its files
    before = sorted(p.relative_to(out).as_posix() for p in out.rglob("*"))
    r = cli("export", SPIKING, "--format", fmt, "--out", out)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == before


@pytest.mark.parametrize("fmt", [f for f in FORMATS if f != "nir"])
def test_zip_holds_the_tree_in_one_folder(tmp_path, exports, fmt):
    """In the folder NAME/, or the library's name for the Arduino and PlatformIO libraries."""
    z = tmp_path / "snn8_hdc.zip"
    r = cli("export", SPIKING, "--format", fmt, "--zip", "--out", z)
    assert r.returncode == 0, r.stderr
    top = "HyperSNN_snn8_hdc" if fmt in ("arduino", "platformio") else "snn8_hdc"
    with zipfile.ZipFile(z) as f:
        assert f.testzip() is None
        got = {n.removeprefix(f"{top}/"): f.read(n) for n in f.namelist()}
        assert all(n.startswith(f"{top}/") for n in f.namelist())
    assert got == exports[fmt]
    first = z.read_bytes()
    assert cli("export", SPIKING, "--format", fmt, "--zip", "--out", z).returncode == 0
    assert z.read_bytes() == first  # no dates: the same bytes


def test_zip_wants_a_zip_file_name(tmp_path):
    r = cli("export", SPIKING, "--format", "arduino", "--zip", "--out", tmp_path / "lib")
    assert_one_line_error(r, "--zip")
    assert not (tmp_path / "lib").exists()


# --------------------------------------------------- a set in subdirectories, killed midway

_WRITER = """
import sys
from hypersnn_codegen.fileio import write_set
write_set({"src/a/x.h": "new x", "src/y.h": "new y", "examples/e/e.ino": "new e", "manifest": "new"},
          sys.argv[1], commit="manifest")
"""


def _old_tree(d: Path) -> dict[str, bytes]:
    fileio.write_set({"src/y.h": "old y", "manifest": "old"}, d, commit="manifest")
    return tree(d)


def test_a_nested_set_killed_between_its_renames_is_undone_by_the_next_writer(tmp_path):
    d = tmp_path / "lib"
    old = _old_tree(d)
    env = dict(os.environ, **{fileio.PAUSE_ENV: "support"})
    p = subprocess.Popen([sys.executable, "-c", _WRITER, str(d)], env=env, stderr=subprocess.PIPE, text=True)
    try:
        assert "paused at support" in p.stderr.readline()
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
        p.stderr.close()
    mid = tree(d)
    assert mid["manifest"] == b"old"  # not committed
    assert any(k.startswith(fileio.STAGE_PREFIX) for k in mid)
    # the next writer into the directory undoes the killed one first: files and directories
    fileio.write_set({"other": "o"}, d, commit="other")
    assert tree(d) == dict(old, other=b"o")
    assert sorted(p.name for p in d.iterdir()) == ["manifest", "other", "src"]
    assert sorted(p.name for p in (d / "src").iterdir()) == ["y.h"]


def test_a_nested_set_that_fails_before_its_commit_leaves_the_old_tree(tmp_path, monkeypatch):
    d = tmp_path / "lib"
    old = _old_tree(d)
    real = os.replace

    def fail_on_commit(src, dst, *a, **k):
        if Path(dst).name == "manifest":
            raise OSError(28, "No space left on device", str(dst))
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", fail_on_commit)
    with pytest.raises(HypersnnError, match="No space left on device"):
        fileio.write_set({"src/a/x.h": "x", "src/y.h": "new y", "manifest": "new"}, d, commit="manifest")
    assert tree(d) == old
    assert sorted(p.relative_to(d).as_posix() for p in d.rglob("*")) == ["manifest", "src", "src/y.h"]


@pytest.mark.parametrize("bad", ["/abs", "a/../b", "a//b", "./a", "a/", ""])
def test_write_set_takes_only_plain_relative_paths(tmp_path, bad):
    with pytest.raises(ValueError):
        fileio.write_set({bad: "x", "m": "m"}, tmp_path / "o", commit="m")
    assert not (tmp_path / "o").exists()
