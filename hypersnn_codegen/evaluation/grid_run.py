"""Running a sweep's cells (grid.py makes them): one cell function, two executors.

`run_cell` runs one cell wherever it is called: it empties the cell's directory
DIR/cells/<id>/, writes `command.txt` (the command shell-quoted, runnable by hand from that
directory), runs `python -m hypersnn_codegen <command> ...` there with its stdout and
stderr in `stdout.txt` and `stderr.txt`, and last writes `done.json` atomically (status,
exit status, wall time, tool version, git commit, host). A directory without done.json is
a cell in flight or killed; a cell whose command was interrupted (exit 130, or ended by a
signal) gets no done.json either, so a resume runs it again.

Executors, each given the cells to run in dependency order:
- `run_local`: a pool of `jobs` threads with a ready queue, each running run_cell (so each
  running cell is one local process, the command's);
- `run_ray`: one `ray.remote` task (1 CPU) per cell, taking the results of the cells it
  needs as arguments so that Ray orders them; Ray is imported here only.
A cell whose upstream cell failed is "blocked" and not run. Both stop on Ctrl-C: nothing
more is started and the running commands are ended (no done.json: a resume reruns them).

`schedule` decides what a (resumed) sweep runs: a cell is kept when its done.json is
readable, records the same command, says ok (or failed, unless retry_failed) and every
cell it needs is kept too; everything else is run, its directory emptied first.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from pathlib import Path
from typing import Callable

from hypersnn_codegen import __version__
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.fileio import os_error, read_regular_file, write_file, write_json
from hypersnn_codegen.source_tree import commit

try:
    import fcntl
except ImportError:  # no flock (Windows): the sweep runs without its lock
    fcntl = None

DONE = "done.json"
EXIT_INTERRUPTED = 130  # what the tool exits with on Ctrl-C (cli.py)
MAX_DONE_BYTES = 1 << 20
LOCK = ".sweep.lock"
STOP_GRACE_S = 5.0  # after SIGTERM, how long a stopped command may take before SIGKILL


def cell_dir(out_dir: str | os.PathLike, cell_id: str) -> Path:
    return Path(out_dir) / "cells" / cell_id


def argv(cell) -> list[str]:
    """The command a cell runs, with this machine's Python. -P (-I before 3.11): the cell's
    directory is not put on sys.path, so nothing in it can stand in for the installed tool."""
    safe_path = "-P" if sys.version_info >= (3, 11) else "-I"
    return [sys.executable, safe_path, "-m", "hypersnn_codegen", *cell.args]


# ----------------------------------------------------------------------------- one cell

def run_cell(out_dir: str, cell, group: dict | None = None, stop: threading.Event | None = None) -> dict:
    """Run one cell (module docstring) and return its record: done.json's contents, or
    {"id", "status": "interrupted"} when the command was interrupted. group: the sweep's
    process group ({"host", "session", "pgid"}): a command started on the sweep's machine
    and session joins it, so that a signal to the sweep's group (Ctrl-C, kill -- -PGID)
    reaches the commands Ray's workers started too. stop: set when the sweep stops; the
    running command is then ended."""
    out = Path(out_dir)
    d = cell_dir(out, cell.id)
    _empty(out, d)
    for rel in cell.clear:
        _remove(out / rel)
    command = argv(cell)
    write_file(d / "command.txt", shlex.join(command) + "\n")
    t0 = time.monotonic()
    kwargs = _group_kwargs(group)
    try:
        with open(d / "stdout.txt", "wb") as so, open(d / "stderr.txt", "wb") as se:
            child = subprocess.Popen(command, cwd=d, stdin=subprocess.DEVNULL, stdout=so, stderr=se, **kwargs)
    except OSError as e:
        raise os_error(e, d, "sweep: cell") from None
    try:
        status = _wait(child, stop)
    except BaseException:  # Ctrl-C, ray.cancel: end the command with us
        _end(child)
        raise
    wall = round(time.monotonic() - t0, 2)
    if status == EXIT_INTERRUPTED or status < 0:
        return {"id": cell.id, "status": "interrupted", "exit_status": status}
    record = {"id": cell.id, "command": list(cell.args), "status": "ok" if status == 0 else "failed",
              "exit_status": status, "wall_time_s": wall, "hypersnn_codegen": __version__, "commit": commit(),
              "host": socket.gethostname()}
    write_json(d / DONE, record)
    return record


def _group_kwargs(group: dict | None) -> dict:
    if not group or group.get("host") != socket.gethostname() or group.get("session") != os.getsid(0):
        return {}
    if sys.version_info >= (3, 11):
        return {"process_group": group["pgid"]}
    pgid = group["pgid"]
    return {"preexec_fn": lambda: os.setpgid(0, pgid)}


def _wait(child: subprocess.Popen, stop: threading.Event | None) -> int:
    while True:
        try:
            return child.wait(timeout=0.25)
        except subprocess.TimeoutExpired:
            if stop is not None and stop.is_set():
                _end(child)
                return child.wait()


def _end(child: subprocess.Popen) -> None:
    """SIGTERM, then SIGKILL after STOP_GRACE_S; reaped either way."""
    if child.poll() is not None:
        return
    try:
        child.send_signal(signal.SIGTERM)
        child.wait(timeout=STOP_GRACE_S)
    except subprocess.TimeoutExpired:
        child.kill()
        child.wait()
    except BaseException:
        child.kill()
        child.wait()
        raise


def _empty(out: Path, d: Path) -> None:
    """Empty (or create) a cell's directory, refusing one reached through a symbolic link
    out of DIR/cells."""
    cells = out / "cells"
    try:
        if os.path.lexists(d):
            if os.path.islink(d) or not os.path.realpath(d).startswith(os.path.realpath(cells) + os.sep):
                raise HypersnnError(f"{d}: is a symbolic link or lies outside {cells}; refusing to empty it")
            shutil.rmtree(d)
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise os_error(e, d, "sweep: cell") from None


def _remove(path: Path) -> None:
    try:
        if os.path.isfile(path) or os.path.islink(path):
            os.unlink(path)
    except OSError as e:
        raise os_error(e, path, "sweep:") from None


def read_done(out_dir: str | os.PathLike, cell_id: str) -> dict | None:
    """A cell's done.json, or None when it is missing or not one we wrote."""
    path = cell_dir(out_dir, cell_id) / DONE
    if not os.path.isfile(path):
        return None
    try:
        rec = json.loads(read_regular_file(path, MAX_DONE_BYTES, "done.json"))
    except (HypersnnError, ValueError):
        return None
    if not isinstance(rec, dict) or rec.get("status") not in ("ok", "failed") or rec.get("id") != cell_id:
        return None
    return rec


# ----------------------------------------------------------------------------- what to run

def schedule(cells, out_dir: str, retry_failed: bool = False) -> tuple[dict[str, dict], list, dict[str, dict]]:
    """(kept: {id: done record}, to_run: cells in dependency order, blocked: {id: record})
    for a sweep into out_dir (module docstring)."""
    kept, blocked, to_run = {}, {}, []
    for cell in cells:
        rec = read_done(out_dir, cell.id)
        deps_kept = all(d in kept for d in cell.deps)
        if any(d in blocked or kept.get(d, {}).get("status") == "failed" for d in cell.deps):
            blocked[cell.id] = blocked_record(cell.id)
        elif (rec is not None and deps_kept and rec.get("command") == list(cell.args)
              and (rec["status"] == "ok" or not retry_failed)):
            kept[cell.id] = rec
        else:
            to_run.append(cell)
    return kept, to_run, blocked


def blocked_record(cell_id: str) -> dict:
    return {"id": cell_id, "status": "blocked"}


# ----------------------------------------------------------------------------- executors

def run_local(out_dir: str, cells, jobs: int, on_result: Callable[[dict], None]) -> None:
    """Run `cells` (dependency order) with at most `jobs` at a time on this machine."""
    index = {c.id: c for c in cells}
    order = {cell_id: i for i, cell_id in enumerate(index)}
    waiting = {c.id: {d for d in c.deps if d in index} for c in cells}
    dependents: dict[str, list[str]] = {}
    for c in cells:
        for d in waiting[c.id]:
            dependents.setdefault(d, []).append(c.id)
    ready = [c.id for c in cells if not waiting[c.id]]
    stop = threading.Event()
    running = {}
    pool = ThreadPoolExecutor(max_workers=max(1, jobs), thread_name_prefix="sweep-cell")
    try:
        while ready or running:
            while ready and len(running) < jobs:
                cell_id = ready.pop(0)
                running[pool.submit(run_cell, out_dir, index[cell_id], None, stop)] = cell_id
            done, _ = wait(list(running), timeout=0.5, return_when=FIRST_COMPLETED)
            for future in done:
                cell_id = running.pop(future)
                rec = future.result()
                on_result(rec)
                for later in dependents.get(cell_id, []):
                    if later not in waiting:  # blocked already, by another cell it needs
                        continue
                    if rec["status"] == "ok":
                        waiting[later].discard(cell_id)
                        if not waiting[later]:
                            ready.append(later)
                    else:
                        _block(later, waiting, dependents, on_result)
                ready.sort(key=order.__getitem__)  # the grid's order among the cells ready
    except BaseException:
        stop.set()  # the running cells end their commands (no done.json) and return
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _block(cell_id: str, waiting: dict, dependents: dict, on_result) -> None:
    if cell_id not in waiting:
        return
    del waiting[cell_id]
    on_result(blocked_record(cell_id))
    for later in dependents.get(cell_id, []):
        _block(later, waiting, dependents, on_result)


def load_ray():
    """The ray module (ImportError when it is not installed). Ray sends usage statistics
    unless told not to; nothing here talks to the network."""
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    import ray

    return ray


def ray_cell(out_dir: str, cell, group: dict | None, *upstream: dict) -> dict:
    """The remote task: run_cell, unless a cell it needs did not finish ok."""
    if any(u.get("status") != "ok" for u in upstream):
        return blocked_record(cell.id)
    return run_cell(out_dir, cell, group)


def run_ray(out_dir: str, cells, address: str | None, jobs: int | None, on_result: Callable[[dict], None]) -> dict:
    """Run `cells` as Ray tasks: on a Ray instance started here (`jobs` CPUs, default all)
    or on the cluster at `address`. Returns what the summary's timing records of Ray."""
    import logging

    ray = load_ray()
    options = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.WARNING}
    if address:
        options["address"] = address
    elif jobs:
        options["num_cpus"] = jobs
    try:
        ray.init(**options)
    except Exception as e:  # noqa: BLE001 - any failure to start or reach Ray is one line
        where = f"--ray-address {address}" if address else "ray.init()"
        raise HypersnnError(f"{where}: Ray did not start ({type(e).__name__}: {_first_line(str(e))})") from None
    pending = {}
    try:
        cpus = ray.cluster_resources().get("CPU")
        group = {"host": socket.gethostname(), "session": os.getsid(0), "pgid": os.getpgid(0)}
        task = ray.remote(num_cpus=1, max_retries=0)(ray_cell)
        refs = {}
        for cell in cells:
            refs[cell.id] = task.remote(out_dir, cell, group, *(refs[d] for d in cell.deps if d in refs))
        pending = {ref: cell_id for cell_id, ref in refs.items()}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            for ref in done:
                pending.pop(ref)
                try:
                    rec = ray.get(ref)
                except ray.exceptions.RayTaskError as e:
                    cause = getattr(e, "cause", None)
                    if isinstance(cause, HypersnnError):
                        raise cause from None
                    raise HypersnnError(f"sweep: a Ray task failed ({_first_line(str(cause or e))})") from None
                except ray.exceptions.RayError as e:
                    raise HypersnnError(f"sweep: Ray lost a cell ({type(e).__name__}: {_first_line(str(e))})") from None
                on_result(rec)
        return {"ray_cpus": cpus}
    except BaseException:
        for ref in pending:  # a running task gets KeyboardInterrupt: run_cell ends its command
            try:
                ray.cancel(ref)
            except Exception:  # noqa: BLE001 - Ray may be going down already (Ctrl-C reached it too)
                pass
        raise
    finally:
        try:
            ray.shutdown()
        except Exception:  # noqa: BLE001
            pass


def _first_line(text: str) -> str:
    text = text.strip()
    return text.splitlines()[0][:300] if text else ""


# ----------------------------------------------------------------------------- one sweep per directory

class SweepLock:
    """An flock on DIR/.sweep.lock while a sweep runs there: a second sweep into the same
    directory is refused instead of emptying the first one's cells."""

    def __init__(self, out_dir: str | os.PathLike):
        self.path, self.fd = Path(out_dir) / LOCK, None

    def __enter__(self):
        if fcntl is None:
            return self
        try:
            self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o666)
        except OSError as e:
            raise os_error(e, self.path.parent, "--out") from None
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self.fd)
            self.fd = None
            raise HypersnnError(f"--out {self.path.parent}: another sweep is running in it") from None
        except OSError:  # no flock on this file system
            pass
        return self

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            os.close(self.fd)

