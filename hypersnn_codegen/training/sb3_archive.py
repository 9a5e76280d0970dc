"""The hostile-file part of reading a Stable-Baselines3 model (training/sb3.py): its zip
archive, bounded before anything is listed or inflated, and the names of the classes a
pickle refers to, read from its opcodes without building anything.

Bounds (limits.MAX_SB3_*): the size of the central directory, read from the end record
before zipfile lists it (zipfile makes one object per entry: a 256 MiB directory of empty
entries would cost gigabytes); the member count; each member's declared size, their
total, the inflation ratio of a compressed member; a member is read no further than its
declared size.
"""

from __future__ import annotations

import io
import pickletools
import struct
import zipfile

from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.limits import (MAX_SB3_COMPRESSION_RATIO, MAX_SB3_DIRECTORY_BYTES, MAX_SB3_MEMBER_BYTES,
                                     MAX_SB3_MEMBERS, MAX_SB3_TOTAL_BYTES)

_EOCD = b"PK\x05\x06"
_ZIP64_LOCATOR = b"PK\x06\x07"
_ZIP64_END = b"PK\x06\x06"

def short(text, limit: int = 60) -> str:
    """`text` quoted for a one-line message, cut to `limit` characters."""
    text = str(text)
    return repr(text if len(text) <= limit else text[:limit] + "...")


def directory_bytes(raw: bytes, where: str) -> int:
    """The size of the zip's central directory, from its end record, found the way zipfile
    finds it (the last 22 bytes, else the last signature in the final 64 KiB): zipfile
    builds one object per directory entry, so a 256 MiB directory would cost gigabytes."""
    tail = raw[-22:]
    if len(tail) == 22 and tail[:4] == _EOCD and tail[-2:] == b"\x00\x00":
        end = len(raw) - 22
    else:
        end = raw.rfind(_EOCD, max(0, len(raw) - (1 << 16) - 22))
    if end < 0 or end + 22 > len(raw):
        raise HypersnnError(f"{where}: not a zip archive (no end-of-directory record)")
    size = struct.unpack("<I", raw[end + 12:end + 16])[0]
    if end >= 76 and raw[end - 20:end - 16] == _ZIP64_LOCATOR:
        # torch.save writes ZIP64 records; zipfile then takes the size from the ZIP64 end
        # record it expects right before the locator
        record = end - 20 - 56
        if raw[record:record + 4] != _ZIP64_END:
            raise HypersnnError(f"{where}: not a readable zip archive (a ZIP64 locator without its record)")
        size = struct.unpack("<Q", raw[record + 40:record + 48])[0]
    if size > MAX_SB3_DIRECTORY_BYTES:
        raise HypersnnError(f"{where}: refused: its zip directory declares {size} bytes; "
                            f"at most {MAX_SB3_DIRECTORY_BYTES}")
    return size


def open_zip(raw: bytes, where: str) -> zipfile.ZipFile:
    directory_bytes(raw, where)
    try:
        return zipfile.ZipFile(io.BytesIO(raw))
    except (zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, EOFError, OSError, struct.error) as e:
        raise HypersnnError(f"{where}: not a readable zip archive ({type(e).__name__})") from None


def archive_names(raw: bytes, where: str) -> set[str]:
    """The member names of a zip archive (its directory bounded first); raises if `raw` is a
    zip beyond the bounds, returns an empty set if it is no zip at all."""
    if raw[:2] != b"PK":
        return set()
    with open_zip(raw, where) as z:
        return {i.filename for i in z.infolist()}


def read_members(raw: bytes, where: str, wanted: tuple[str, ...], required: tuple[str, ...]) -> dict[str, bytes]:
    """The bytes of the `wanted` members present, each read only after the whole archive's
    declared sizes passed the bounds (and inflated no further than its declared size)."""
    with open_zip(raw, where) as z:
        infos = z.infolist()
        if len(infos) > MAX_SB3_MEMBERS:
            raise HypersnnError(f"{where}: refused: {len(infos)} members in the archive; at most {MAX_SB3_MEMBERS}")
        names = [i.filename for i in infos]
        if len(set(names)) != len(names):
            dup = next(n for n in names if names.count(n) > 1)
            raise HypersnnError(f"{where}: refused: the archive holds member {short(dup)} twice")
        total = 0
        for i in infos:
            if i.flag_bits & 0x1:
                raise HypersnnError(f"{where}: refused: member {short(i.filename)} is encrypted")
            if i.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
                raise HypersnnError(f"{where}: refused: member {short(i.filename)} uses compression method "
                                    f"{i.compress_type}; SB3 stores members (or zip deflates them)")
            if i.file_size > MAX_SB3_MEMBER_BYTES:
                raise HypersnnError(f"{where}: refused: member {short(i.filename)} declares {i.file_size} bytes; "
                                    f"at most {MAX_SB3_MEMBER_BYTES}")
            if i.compress_type == zipfile.ZIP_STORED and i.file_size > len(raw):
                raise HypersnnError(f"{where}: refused: member {short(i.filename)} declares {i.file_size} bytes, "
                                    "more than the file has")
            if i.compress_type == zipfile.ZIP_DEFLATED and i.file_size > MAX_SB3_COMPRESSION_RATIO * max(
                    i.compress_size, 1):
                raise HypersnnError(f"{where}: refused: member {short(i.filename)} would inflate "
                                    f"{i.compress_size} bytes to {i.file_size} (more than "
                                    f"{MAX_SB3_COMPRESSION_RATIO}x: a zip bomb)")
            total += i.file_size
        if total > MAX_SB3_TOTAL_BYTES:
            raise HypersnnError(f"{where}: refused: the members declare {total} bytes together; "
                                f"at most {MAX_SB3_TOTAL_BYTES}")
        missing = [n for n in required if n not in names]
        if missing:
            raise HypersnnError(f"{where}: not a Stable-Baselines3 model: no {' or '.join(missing)} in the archive")
        out = {}
        for i in infos:
            if i.filename not in wanted:
                continue
            try:
                with z.open(i) as f:
                    data = f.read(i.file_size + 1)
            except (zipfile.BadZipFile, EOFError, OSError, ValueError, NotImplementedError) as e:
                first = str(e).splitlines()[0][:80] if str(e) else ""
                raise HypersnnError(f"{where}: member {i.filename} cannot be read ({type(e).__name__}"
                                    f"{': ' + first if first else ''})") from None
            except Exception as e:  # noqa: BLE001 - zlib.error and the like: a damaged member
                raise HypersnnError(f"{where}: member {i.filename} cannot be read ({type(e).__name__})") from None
            if len(data) != i.file_size:
                raise HypersnnError(f"{where}: member {i.filename} holds {len(data)} bytes, its header "
                                    f"declares {i.file_size}")
            out[i.filename] = data
        return out


_STRING_OPS = {"STRING", "BINSTRING", "SHORT_BINSTRING", "UNICODE", "BINUNICODE", "SHORT_BINUNICODE",
               "BINUNICODE8", "BINBYTES", "SHORT_BINBYTES", "BINBYTES8"}
_NO_PUSH_OPS = {"PROTO", "FRAME", "MEMOIZE", "PUT", "BINPUT", "LONG_BINPUT", "STOP", "MARK", "POP",
                "POP_MARK", "SETITEM", "SETITEMS", "APPEND", "APPENDS", "ADDITEMS", "BUILD"}


def pickle_globals(blob: bytes) -> list[tuple[str, str]]:
    """The (module, name) of every class or function a pickle refers to, in order, read by
    scanning its opcodes (pickletools.genops parses, never builds or imports). GLOBAL names
    them in its argument; STACK_GLOBAL takes the last two strings pushed, directly or from
    the memo. A name this scan cannot follow is ("?", "?")."""
    names: list[tuple[str, str]] = []
    pushed: list = []  # the values pushed, as far as the scan follows them (strings, else None)
    memo: dict = {}
    for op, arg, _ in pickletools.genops(blob):
        name = op.name
        if name == "GLOBAL":
            module, _, attr = str(arg).partition(" ")
            names.append((module, attr))
            pushed.append(None)
        elif name == "STACK_GLOBAL":
            a, b = (pushed[-2], pushed[-1]) if len(pushed) >= 2 else (None, None)
            names.append((a, b) if isinstance(a, str) and isinstance(b, str) else ("?", "?"))
            pushed.append(None)
        elif name in _STRING_OPS:
            pushed.append(arg.decode("utf-8", "replace") if isinstance(arg, bytes) else arg)
        elif name == "MEMOIZE":
            memo[len(memo)] = pushed[-1] if pushed else None
        elif name in ("PUT", "BINPUT", "LONG_BINPUT"):
            memo[arg] = pushed[-1] if pushed else None
        elif name in ("GET", "BINGET", "LONG_BINGET"):
            pushed.append(memo.get(arg))
        elif name not in _NO_PUSH_OPS:
            pushed.append(None)
    return names
