"""Where a record under benchmarks/results/ came from: the commit, the versions, the command.

Every benchmark script stamps each JSON record it writes with

    "provenance": {"commit": "<git rev-parse HEAD>[-dirty]", "command": "...",
                   "versions": {"python": ..., "torch": ..., "gcc": ..., ...},
                   "recorded": "when written, by <script>"}

"-dirty" means tracked files differed from that commit when the record was written (the
figures then come from the working tree, not from the commit alone). Records written
before this existed carry the same fields filled in afterwards from `git log` of the file
(`backfill`), and say so in "recorded".
"""

from __future__ import annotations

import json
import platform
import shlex
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FIELDS = ("commit", "command", "versions", "recorded")
# The Python packages whose versions decide a result (sb3 trains the DQN teacher).
PACKAGES = ("hypersnn-codegen", "torch", "numpy", "gymnasium", "stable-baselines3", "box2d", "jinja2", "cffi")
# The external tools a script may run, by the name the record uses.
TOOLS = {"gcc": ["gcc", "--version"], "clang": ["clang", "--version"],
         "arm-none-eabi-gcc": ["arm-none-eabi-gcc", "--version"], "avr-gcc": ["avr-gcc", "--version"],
         "qemu-system-arm": ["qemu-system-arm", "--version"],
         # simavr has no --version; its Debian package has one
         "simavr": ["dpkg-query", "-W", "-f=simavr ${Version}\n", "simavr"]}


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()


def commit() -> str:
    """HEAD, with "-dirty" when a tracked file differs from it."""
    dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--"], cwd=ROOT).returncode != 0
    return _git("rev-parse", "HEAD") + ("-dirty" if dirty else "")


def _tool_version(argv: list[str]) -> str | None:
    try:
        r = subprocess.run(argv, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None
    if r.returncode != 0:
        return None  # not installed, or no way to ask: recorded as unknown rather than as an error text
    lines = (r.stdout or r.stderr).strip().splitlines()
    return lines[0].strip() if lines else None


def versions(tools: tuple[str, ...] = ()) -> dict:
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    for name in tools:
        out[name] = _tool_version(TOOLS[name])
    return out


def provenance(command: str | list[str], script: str, tools: tuple[str, ...] = ()) -> dict:
    """The provenance of a record written now by `script` running `command` (one command
    line, or the list of them when several commands fed the record)."""
    return {"commit": commit(), "command": command, "versions": versions(tools),
            "recorded": f"when the record was written, by {script}"}


def stamp(path: Path, command: str | list[str], script: str, tools: tuple[str, ...] = ()) -> None:
    """Add the provenance to the JSON record at `path` (written by a hypersnn-codegen command)."""
    record = json.loads(path.read_text())
    record["provenance"] = provenance(command, script, tools)
    path.write_text(json.dumps(record, indent=2) + "\n")


def backfill(path: Path, command: str | list[str], script: str) -> dict:
    """The provenance of a record committed before records carried one: the commit that last
    changed the file and the command its script documents. Versions were not recorded."""
    rel = str(path.resolve().relative_to(ROOT))
    last = _git("log", "-1", "--format=%H %cI", "--", rel).split()
    return {"commit": last[0], "command": command, "versions": None,
            "recorded": f"afterwards from git log of {rel} (last changed {last[1]}); the command is the one "
                        f"{script} documents; versions were not recorded"}


CLI = [sys.executable, "-m", "hypersnn_codegen"]  # the tool of this checkout's environment


def show(args: list[str]) -> str:
    """A hypersnn-codegen command as a user would type it (what a record names)."""
    return "hypersnn-codegen " + " ".join(shlex.quote(a) for a in args)


def run_cli(args: list[str]) -> float:
    """Run `hypersnn-codegen ARGS` from the repository root; print it with its wall time and
    return that, or stop the benchmark with the command's output if it fails."""
    t0 = time.perf_counter()
    r = subprocess.run([*CLI, *args], cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"failed (exit {r.returncode}): {show(args)}\n{r.stderr[-3000:]}{r.stdout[-2000:]}")
    print(f"[{wall:6.1f} s] {show(args)}", flush=True)
    return wall

