"""Every file the tool writes goes through here: whole or not at all, on any file system.
(And `read_regular_file`, the bounded read of a user's input file.)

One file (`write_file`): the bytes go to a temporary file in the target's own directory
(so the final rename never crosses a file system, even when the target sits on a mount
point), are flushed and fsynced, optionally checked (a checkpoint must load), then
renamed over the target with os.replace and the directory is fsynced. Readers see the old
file or the new one, never a part. The temporary name is short and fixed-length
(`.hypersnn-tmp-XXXXXXXX`), so a legal target name of up to NAME_MAX characters works.
New files are created with mode 0o666, so they get 0o666 & ~umask like any other
program's files (mkstemp's 0o600 is not used). A target that exists and is neither a
regular file nor a directory (/dev/null, /dev/stdout, a FIFO) is written into instead:
renaming over it would replace the device node. A symbolic link to a file is followed
(the file it names is replaced, the link stays); a dangling one is refused.

A set of files (`write_set`, the exported NAME.h with its runtime header, an export format's
tree in subdirectories; robustness's results): a sequence of renames cannot replace two
files atomically, so the set has one *commit file*, renamed last, and *support files*,
renamed before it (a directory a rename needs is created then, and recorded in `.added/` as
`DIR/.hypersnn-dir`, so an undo removes it again):

1. every file is written and fsynced into a staging directory `.hypersnn-stage-XXXXXXXX`
   *inside* the target directory (same file system, so the renames are atomic);
2. each support file that differs from the one in place is renamed into place (the
   runtime header is the same file for every model of one tool version, so usually
   nothing is renamed here); the file it replaces is first hard-linked into the stage's
   `.old/` (a new name is recorded in `.added/`), so that it can be put back;
3. the commit file is renamed into place: from this rename on, the new set is there;
4. the staging directory is removed.

Guarantee. A failure that raises (a full disk, a read-only file system, Ctrl-C) before
the commit rename leaves the directory as it was: the renamed support files are put back
from `.old/` (or removed, when `.added/` says they were new) and the stage is removed;
after it, the new set stays. A crash (kill -9, power loss) leaves the commit file either
old or new, whole; a new commit file always has its new support files beside it (they
were renamed, and fsynced, first). Only during step 2 - which renames something only when
the support files differ, i.e. after a tool upgrade - can a reader, or a crash, see the
old commit file beside new support files. The next writer into that directory
(write_set or write_file) first undoes such a crash: a stale stage that still holds files
other than `.old/` and `.added/` was not committed, so its `.old/` files go back and its
`.added/` names are removed; then every stale stage and temporary file is deleted. A stage
is stale when nobody holds the directory's lock: every writer holds an flock on the
target directory while it has a temporary file or stage there (the kernel drops the lock
of a killed process), so writers into one directory take turns and never clean up each
other's work. Where a file system has no flock, the writer works without the lock and
leaves stale files alone.

Errors: every OSError becomes one HypersnnError naming the user's path and the system's
reason (strerror), via `os_error`; nothing is left behind (the temporary file, the stage
and any directories this write created are removed).
"""

from __future__ import annotations

import errno
import io
import json
import os
import secrets
import shutil
import stat
import sys
import tempfile
import time
from pathlib import Path
from typing import BinaryIO, Callable, Union

from hypersnn_codegen.errors import HypersnnError

try:
    import fcntl
except ImportError:  # no flock (Windows): writers work unlocked and leave stale files alone
    fcntl = None

TEMP_PREFIX = ".hypersnn-tmp-"
STAGE_PREFIX = ".hypersnn-stage-"
_OLD, _ADDED = ".old", ".added"  # in a stage: what the renamed support files replaced
# Test hook: "STEP" makes the writer announce "hypersnn-test: paused at STEP" on stderr and
# sleep at that step, so a test can kill it there (steps: "staged", "support", "written").
PAUSE_ENV = "HYPERSNN_TEST_PAUSE_AT"

_O_DIRECTORY = getattr(os, "O_DIRECTORY", 0)
_O_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
Data = Union[bytes, str, Callable[[BinaryIO], None]]


def os_error(e: OSError, path, what: str | None = None) -> HypersnnError:
    """The one-line error for an OSError while writing `path` (the user's name for it)."""
    where = f"{what} {path}" if what else str(path)
    reason = e.strerror or str(e)
    culprit = e.filename
    if culprit is not None and str(culprit) != str(path) and not _is_ours(culprit):
        reason = f"{culprit}: {reason}"  # a parent directory, a symbolic link's target
    return HypersnnError(f"{where}: cannot write: {reason}")


def read_regular_file(path: str | os.PathLike, max_bytes: int, kind: str) -> bytes:
    """The bytes of a user's input file (a checkpoint, an energy table): a regular file of
    1..max_bytes bytes, else one line naming the problem. Opened without blocking (an
    ordinary open of a FIFO blocks) and checked on the open descriptor, so what was checked
    is what is read (no race with a rename in between)."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | _O_CLOEXEC)
    except FileNotFoundError:
        raise HypersnnError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise HypersnnError(f"{path}: is a directory, not a {kind} file") from None
    except OSError as e:
        raise HypersnnError(f"{path}: cannot be opened ({e.strerror or type(e).__name__})") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise HypersnnError(f"{path}: is a directory, not a {kind} file")
        if not stat.S_ISREG(st.st_mode):
            raise HypersnnError(f"{path}: is not a regular file (a device, FIFO or socket), not a {kind}")
        if st.st_size == 0:
            raise HypersnnError(f"{path}: file is empty, not a {kind}")
        if st.st_size > max_bytes:
            raise HypersnnError(f"{path}: {st.st_size} bytes; a {kind} may have at most {max_bytes}")
        chunks, left = [], st.st_size
        while left > 0:
            chunk = os.read(fd, min(left, 1 << 20))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
        return b"".join(chunks)
    except OSError as e:
        raise HypersnnError(f"{path}: cannot be read ({e.strerror or type(e).__name__})") from None
    finally:
        os.close(fd)


def write_file(path: str | os.PathLike, data: Data, what: str | None = None,
               check: Callable[[str], object] | None = None) -> Path:
    """Write one file atomically (module docstring). `data`: bytes, text (UTF-8) or a
    function writing to a binary file object. `check(temporary path)` may raise to refuse
    what was written before it replaces anything. `what` names the option in errors."""
    created: list[Path] = []
    tmp = None
    try:
        if _is_stream(path):
            _write_stream(path, data, check)
            return Path(path)
        target = _target(Path(path))
        created = _make_dirs(target.parent, output=False)
        with _DirLock(target.parent) as locked:
            if locked:
                _clean_stale(target.parent)
            tmp, fh = _create_temp(target.parent)
            with fh:
                _write(fh, data)
            if check is not None:
                check(str(tmp))
            _pause("written")
            os.replace(tmp, target)
            tmp = None
            _fsync_dir(target.parent)
        return Path(path)
    except BaseException as e:
        if tmp is not None:
            _unlink_quiet(tmp)
        _remove_dirs(created)
        if isinstance(e, OSError):
            raise os_error(e, path, what) from None
        raise


def write_json(path, data, what: str | None = None) -> Path:
    """`data` as JSON (indented, keys sorted, a final newline), written by write_file."""
    return write_file(path, json.dumps(data, indent=2, sort_keys=True) + "\n", what)


def write_set(files: dict[str, bytes | str], out_dir: str | os.PathLike, commit: str,
              what: str | None = "--out") -> list[Path]:
    """Write `files` ({relative path: contents}) into out_dir as one set whose commit
    file is renamed last (module docstring). A path may name a subdirectory
    ("src/policy.h"): it is staged at the same path inside the stage, and the directories
    the renames need are created then and recorded, so that an undo removes them again.
    Returns the paths, in the order of `files`."""
    if commit not in files or any(not _relative(n) for n in files):
        raise ValueError("write_set: relative file names (no '.', '..' or empty parts), the commit file among them")
    out = Path(out_dir)
    created: list[Path] = []
    stage = None
    staged = renamed = committed = False
    try:
        created = _make_dirs(out, output=True)
        with _DirLock(out) as locked:
            if locked:
                _clean_stale(out)
            stage = _create_stage(out)
            for name, text in files.items():
                (stage / name).parent.mkdir(parents=True, exist_ok=True)
                with _open_new(stage / name) as fh:
                    _write(fh, text)
            for d in sorted({(stage / n).parent for n in files}, key=lambda p: -len(p.parts)):
                _fsync_dir(d)
            staged = True
            _pause("staged")
            for name in [n for n in files if n != commit]:
                if _same_file_contents(out / name, stage / name):
                    os.unlink(stage / name)  # already in place: nothing to replace
                    continue
                _keep_old(out, name, stage)  # recorded before the rename, so _undo finds it
                os.replace(stage / name, out / name)
                renamed = True
                _pause("support")
            if renamed:
                for d in sorted({(out / n).parent for n in files if n != commit}, key=lambda p: -len(p.parts)):
                    _fsync_dir(d)  # the support files are durable before the commit file moves
            _keep_dirs(out, commit, stage)
            os.replace(stage / commit, out / commit)
            committed = True
            _fsync_dir((out / commit).parent)
            _fsync_dir(out)
            shutil.rmtree(stage, ignore_errors=True)
        return [out / n for n in files]
    except BaseException as e:
        # an interrupt right after the commit rename: the staged commit file is gone
        committed = committed or (staged and not os.path.lexists(stage / commit))
        if stage is not None:
            if committed or _undo(out, stage):
                shutil.rmtree(stage, ignore_errors=True)  # else it stays for the next writer to undo
        if not committed:
            _remove_dirs(created)
        if isinstance(e, OSError):
            raise os_error(e, e.filename if _bare_in(e.filename, out) else out, what) from None
        raise


# ----------------------------------------------------------------------- helpers

def _is_ours(name) -> bool:
    return any(part.startswith((TEMP_PREFIX, STAGE_PREFIX)) for part in Path(str(name)).parts)


def _bare(name: str) -> bool:
    return bool(name) and name not in (".", "..") and "/" not in name and "\0" not in name


def _relative(name: str) -> bool:
    """A file of a set: a relative POSIX path of bare parts ("NAME.h", "src/NAME.h")."""
    return isinstance(name, str) and not name.startswith("/") and all(_bare(p) for p in name.split("/"))


def _bare_in(filename, out: Path) -> bool:
    """Whether an error's file name is one of the set's files in out (name it then)."""
    if filename is None or _is_ours(filename):
        return False
    try:
        Path(str(filename)).relative_to(out)
    except ValueError:
        return False
    return True


def _target(path: Path) -> Path:
    """Where to write: through a symbolic link to the file it names; refuse a dangling
    link and a directory."""
    if os.path.islink(path):
        if not os.path.exists(path):
            raise OSError(errno.ENOENT, "is a dangling symbolic link", str(path))
        path = Path(os.path.realpath(path))
    if os.path.isdir(path):
        raise OSError(errno.EISDIR, os.strerror(errno.EISDIR), str(path))
    return path


def _missing_dirs(d: Path, output: bool) -> list[Path]:
    """The directories to create for d (d first, then its parents); OSError when d or its
    nearest existing ancestor is not a directory (a file, a dangling symbolic link).
    output: d is the output directory itself (not the parent of an output file)."""
    missing = []
    p = d
    while not os.path.lexists(p) and p != p.parent:
        missing.append(p)
        p = p.parent
    if os.path.lexists(p) and not os.path.isdir(p):
        if os.path.islink(p) and not os.path.exists(p):
            raise OSError(errno.ENOENT, "is a dangling symbolic link", str(p))
        if output and p == d:
            raise OSError(errno.ENOTDIR, "exists and is not a directory", str(p))
        raise OSError(errno.ENOTDIR, os.strerror(errno.ENOTDIR), str(p))
    return missing


def check_directory(path: str | os.PathLike, what: str | None = "--out") -> None:
    """Refuse now, before a long run, an output directory that write_set would refuse
    (it, or its nearest existing ancestor, is a file or a dangling symbolic link)."""
    try:
        _missing_dirs(Path(path), output=True)
    except OSError as e:
        raise os_error(e, path, what) from None


def check_file(path: str | os.PathLike, what: str | None = None) -> None:
    """Refuse now, before a long run, an output file that write_file would refuse (a
    directory, a dangling symbolic link, a parent that is not a directory)."""
    if _is_stream(path):  # /dev/null, a FIFO: written into (write_file)
        return
    try:
        _missing_dirs(_target(Path(path)).parent, output=False)
    except OSError as e:
        raise os_error(e, path, what) from None


def _make_dirs(d: Path, output: bool) -> list[Path]:
    """Create d and its missing parents; return the directories created, outermost first."""
    missing = _missing_dirs(d, output)
    created = []
    try:
        for q in reversed(missing):
            try:
                os.mkdir(q)
            except FileExistsError:
                if not q.is_dir():
                    raise
                continue  # made by someone else meanwhile: not ours to remove
            created.append(q)
    except BaseException:
        _remove_dirs(created)
        raise
    return created


def _remove_dirs(created: list[Path]) -> None:
    for q in reversed(created):
        try:
            os.rmdir(q)  # only if still empty
        except OSError:
            pass


class _DirLock:
    """flock on a directory for the duration of a write; `with` gives whether it is held."""

    def __init__(self, directory: Path):
        self.directory, self.fd = directory, None

    def __enter__(self) -> bool:
        if fcntl is None:
            return False
        try:
            self.fd = os.open(self.directory, os.O_RDONLY | _O_DIRECTORY | _O_CLOEXEC)
        except OSError:
            return False
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX)
        except OSError:  # no flock on this file system: work unlocked, clean nothing
            os.close(self.fd)
            self.fd = None
            return False
        return True

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            os.close(self.fd)  # releases the lock


def _clean_stale(directory: Path) -> None:
    """Remove what killed writers left (we hold the directory's lock, so nobody else is
    writing here): temporary files, and stages, after undoing an uncommitted one."""
    try:
        names = os.listdir(directory)
    except OSError:
        return
    for name in names:
        p = directory / name
        if name.startswith(TEMP_PREFIX):
            _unlink_quiet(p)
        elif name.startswith(STAGE_PREFIX) and p.is_dir() and not p.is_symlink():
            if _stage_committed(p) or _undo(directory, p):
                shutil.rmtree(p, ignore_errors=True)


def _stage_committed(stage: Path) -> bool:
    """A stage holding no file but its records of replaced files had its commit file
    renamed (the subdirectories its renamed files were staged in stay behind, empty)."""
    try:
        for root, _dirs, names in os.walk(stage):
            rel = Path(root).relative_to(stage).parts
            if names and not (rel and rel[0] in (_OLD, _ADDED)):
                return False
        return True
    except OSError:
        return True


_DIR_MARK = ".hypersnn-dir"  # in .added/: a directory the set's renames created


def _undo(out: Path, stage: Path) -> bool:
    """Put back the support files an uncommitted stage replaced, from its records (a record
    whose rename did not happen puts back the same file), and remove the files and then the
    directories it added; True when all went back."""
    old, added = stage / _OLD, stage / _ADDED
    ok = True
    for name in sorted(set(_walk(old)) | set(_walk(added))):
        if name.split("/")[-1] == _DIR_MARK:
            continue
        try:
            if os.path.lexists(old / name):
                os.replace(old / name, out / name)
            elif os.path.lexists(added / name):
                _unlink_quiet(out / name)
        except OSError:
            ok = False
    dirs = [n[: -len(_DIR_MARK) - 1] for n in _walk(added) if n.split("/")[-1] == _DIR_MARK]
    for d in sorted(dirs, key=lambda n: -n.count("/")):  # deepest first
        try:
            os.rmdir(out / d)
        except FileNotFoundError:
            pass
        except OSError:
            ok = False
    return ok


def _walk(d: Path) -> list[str]:
    """Every file under d, as a relative POSIX path (records may sit in subdirectories)."""
    found = []
    try:
        for root, _dirs, names in os.walk(d):
            rel = Path(root).relative_to(d)
            found += [(rel / n).as_posix() for n in names if _bare(n)]
    except OSError:
        return []
    return found


def _record(stage: Path, kind: str, name: str) -> Path:
    """The record path stage/kind/name, its directories made."""
    p = stage / kind / name
    p.parent.mkdir(parents=True, exist_ok=True)
    return p


def _keep_dirs(out: Path, name: str, stage: Path) -> None:
    """Create the directories out/name needs, each recorded in .added/ (before it is made,
    so an undo after a crash finds it)."""
    missing = []
    p = (out / name).parent
    while p != out and not os.path.lexists(p):
        missing.append(p)
        p = p.parent
    for d in reversed(missing):
        rel = d.relative_to(out).as_posix()
        with _open_new(_record(stage, _ADDED, f"{rel}/{_DIR_MARK}")):
            pass
        os.mkdir(d)


def _keep_old(out: Path, name: str, stage: Path) -> None:
    """Record what renaming over out/name replaces: a hard link to it (a copy where the
    file system has no hard links), or a note that the name is new (its directories made)."""
    path = out / name
    _keep_dirs(out, name, stage)
    if not os.path.lexists(path):
        with _open_new(_record(stage, _ADDED, name)):
            pass
        return
    keep = _record(stage, _OLD, name)
    try:
        os.link(path, keep, follow_symlinks=False)
    except OSError as e:
        if e.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EXDEV, errno.EMLINK):
            raise
        shutil.copy2(path, keep, follow_symlinks=False)
    _fsync_dir(keep.parent)


def _same_file_contents(a: Path, b: Path) -> bool:
    try:
        if not a.is_file() or a.is_symlink() or a.stat().st_size != b.stat().st_size:
            return False
        return a.read_bytes() == b.read_bytes()
    except OSError:
        return False


def _random_name(prefix: str) -> str:
    return prefix + secrets.token_hex(4)


def _create_temp(directory: Path) -> tuple[Path, BinaryIO]:
    while True:
        tmp = directory / _random_name(TEMP_PREFIX)
        try:
            return tmp, _open_new(tmp)
        except FileExistsError:
            continue


def _create_stage(directory: Path) -> Path:
    while True:
        stage = directory / _random_name(STAGE_PREFIX)
        try:
            os.mkdir(stage, 0o700)
            return stage
        except FileExistsError:
            continue


def _open_new(path: Path) -> BinaryIO:
    """A new file, mode 0o666 before the umask (as any program creates files)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _O_CLOEXEC, 0o666)
    return os.fdopen(fd, "wb")


def _write(fh: BinaryIO, data: Data) -> None:
    _put(fh, data)
    fh.flush()
    os.fsync(fh.fileno())


def _put(fh: BinaryIO, data: Data) -> None:
    if isinstance(data, str):
        fh.write(data.encode("utf-8"))
    elif isinstance(data, (bytes, bytearray, memoryview)):
        fh.write(data)
    else:
        data(fh)


def _is_stream(path) -> bool:
    """An existing target that is neither a regular file nor a directory: /dev/null,
    /dev/stdout, a FIFO. Renaming over it would replace the device node itself (as root,
    --json /dev/null would turn /dev/null into a file), so it is written into instead."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return not (stat.S_ISREG(mode) or stat.S_ISDIR(mode))


def _write_stream(path, data: Data, check) -> None:
    """Write into a device or FIFO (there is nothing to be atomic about): the bytes are
    made, and checked in a private temporary file, before anything is written."""
    buf = io.BytesIO()
    _put(buf, data)
    if check is not None:
        with tempfile.TemporaryDirectory() as d:
            copy = Path(d) / "check"
            copy.write_bytes(buf.getvalue())
            check(str(copy))
    with open(path, "wb") as fh:
        fh.write(buf.getvalue())


def _fsync_dir(directory: Path) -> None:
    """Make renames in `directory` durable; file systems that cannot fsync a directory
    are skipped."""
    try:
        fd = os.open(directory, os.O_RDONLY | _O_DIRECTORY | _O_CLOEXEC)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError as e:
        if e.errno not in (errno.EINVAL, errno.EBADF, errno.EROFS, errno.ENOTSUP, errno.EOPNOTSUPP):
            raise
    finally:
        os.close(fd)


def _unlink_quiet(path) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


def _pause(step: str) -> None:
    if os.environ.get(PAUSE_ENV) == step:
        print(f"hypersnn-test: paused at {step}", file=sys.stderr, flush=True)
        time.sleep(3600)
