"""Classification data sets, read from local files in their published formats.

Nothing is downloaded: fetch the files yourself and point ``load()`` at the folder.
A spec is one of:

    digits                  scikit-learn's bundled 8x8 digits (offline); fixed split,
                            25 % test, stratified, random_state 0: 1347 train / 450 test
    uci-har:DIR             UCI "Human Activity Recognition Using Smartphones"
    isolet:DIR              UCI ISOLET (spoken letters)
    fashion-mnist:DIR       Fashion-MNIST (Zalando), idx format

The name is split from DIR at the first colon only, so DIR may itself contain colons and
spaces (``uci-har:/data/UCI HAR Dataset``); a leading ``~`` in DIR is expanded, since a
shell does not expand it after ``NAME:``.

Expected files in DIR:

    uci-har         DIR is the unzipped "UCI HAR Dataset" folder:
                      train/X_train.txt  train/y_train.txt  test/X_test.txt  test/y_test.txt
                      activity_labels.txt  (optional: "1 WALKING" ... "6 LAYING" give the
                                            class names; without it they are "1".."6")
                    X: one sample a line, 561 whitespace-separated numbers (the published
                    " 2.8858451e-001 -2.0294171e-002 ..." layout is fine); y: one label
                    1..6 a line, row for row with X. 7352 train / 2947 test.
    isolet          isolet1+2+3+4.data (train, 6238 rows) and isolet5.data (test, 1559 rows),
                    each optionally gzip-compressed with ".gz" appended. One sample a line:
                    617 comma-separated numbers, then the letter as "1." .. "26." (A..Z).
                    The UCI archive ships them as ".Z" (Unix compress), which Python cannot
                    read: run "gzip -d" (or "uncompress") on them first.
    fashion-mnist   train-images-idx3-ubyte.gz  train-labels-idx1-ubyte.gz
                    t10k-images-idx3-ubyte.gz   t10k-labels-idx1-ubyte.gz
                    (each may also be uncompressed, without ".gz"; the ".gz" file wins if
                    both exist). 60000 train / 10000 test images of 28x28, labels 0..9.

Features come back as float32 in the files' own units (HAR and ISOLET are already scaled
to [-1, 1], digits are 0..16, Fashion-MNIST pixels 0..255); labels as int64 0..n_classes-1.
Blank lines in the text formats are skipped; line numbers in messages count them.

Every problem with the files raises HypersnnError with a one-line message naming the file
(and the line for text formats), so the CLI can print it instead of a traceback.

The files are untrusted. Only regular files are read (a FIFO, a device such as /dev/zero, a
socket or a directory, also behind a symbolic link, is refused without being opened in a
way that could block); at most MAX_FILE_BYTES of each, after decompression, and a gzip
stream is inflated piece by piece so that a small bomb stops at the cap. Parsing holds at
most a few times a file's size in memory and builds no array from a declared size that the
file's length does not back.
"""

from __future__ import annotations

import gzip
import os
import re
import stat
import zlib
from array import array
from collections.abc import Iterator
from dataclasses import dataclass
from typing import NoReturn

import numpy as np

from hypersnn_codegen import limits
from hypersnn_codegen.envs.interface import Interface
from hypersnn_codegen.errors import HypersnnError

SOURCES = ("digits", "uci-har", "isolet", "fashion-mnist")

_FORMS = "digits, uci-har:DIR, isolet:DIR or fashion-mnist:DIR"

HAR_FEATURES = 561
HAR_CLASSES = 6
ISOLET_FEATURES = 617
ISOLET_CLASSES = 26
FASHION_CLASSES = ("T-shirt/top", "Trouser", "Pullover", "Dress", "Coat",
                   "Sandal", "Shirt", "Sneaker", "Bag", "Ankle boot")

# The bundled data set's inputs for the exported examples' comments (envs/interface.py):
# scikit-learn's load_digits, 8x8 images row by row, grey levels 0..16.
INTERFACES = {
    "digits": Interface(
        inputs=None, order="obs[8 * row + column] = grey level 0..16 of that pixel of the 8x8 image "
                           "(scikit-learn's digits: rows top to bottom, columns left to right)",
        actions=tuple(f"the digit {k}" for k in range(10)),
        period_ms=1000, period_why="a classifier has no control period; one result a second is easy to read"),
}

_IDX_IMAGES = 0x00000803  # unsigned byte, 3 dimensions
_IDX_LABELS = 0x00000801  # unsigned byte, 1 dimension

# The most bytes read from one data file, after decompression. The largest published file,
# UCI-HAR's train/X_train.txt, is 66 MB (Fashion-MNIST's training images inflate to 47 MB,
# ISOLET's training file to 40 MB); 4x that leaves room for variants and bounds what a small
# hostile file (a gzip bomb, a link to /dev/zero) can cost. A text file parses into at most
# about 6x its size (float64 values, then float32), so a file at the cap costs ~2 GB at peak.
MAX_FILE_BYTES = 256 << 20
_READ_CHUNK = 1 << 20  # a gzip stream is inflated this much at a time
# The longest line a text format accepts, per field: the published values take 8 to 16
# characters. A bound is needed because splitting one huge line costs ~50 bytes per token.
_FIELD_CHARS = 64


@dataclass(frozen=True)
class Dataset:
    name: str                 # "digits" | "uci-har" | "isolet" | "fashion-mnist"
    source: str               # the spec string as given to load()
    x_train: np.ndarray       # float32 [n_train, n_features], C-contiguous
    y_train: np.ndarray       # int64 [n_train], values 0..n_classes-1
    x_test: np.ndarray        # float32 [n_test, n_features]
    y_test: np.ndarray        # int64 [n_test]
    class_names: tuple[str, ...]
    description: str          # one line, e.g. "UCI-HAR: 561 features, 6 classes, 7352 train / 2947 test"

    @property
    def n_features(self) -> int:
        return int(self.x_train.shape[1])

    @property
    def n_classes(self) -> int:
        return len(self.class_names)


def load(spec: str) -> Dataset:
    """Load a data set from a spec (see the module docstring for the forms and files)."""
    if not isinstance(spec, str):
        raise HypersnnError(f"data source must be a string, got {type(spec).__name__}; "
                            f"accepted: {_FORMS}")
    name, colon, path = spec.partition(":")
    name = name.strip().lower()
    if name == "digits":
        if colon:
            raise HypersnnError(f"data source {spec!r}: digits is bundled with scikit-learn and "
                                f"takes no directory; accepted: {_FORMS}")
        return _load_digits(spec)
    if name not in SOURCES:
        raise HypersnnError(f"unknown data source {spec!r}; accepted: {_FORMS}")
    if not colon or not path.strip():
        raise HypersnnError(f"data source {spec!r}: {name} needs the directory holding its "
                            f"files, as {name}:DIR; accepted: {_FORMS}")
    path = os.path.expanduser(path)
    if not os.path.exists(path):
        raise _err(path, f"no such directory (data source {spec!r}; accepted: {_FORMS})")
    if not os.path.isdir(path):
        raise _err(path, f"is not a directory (data source {spec!r} wants the folder holding "
                         f"the files, unpacked; accepted: {_FORMS})")
    loader = {"uci-har": _load_har, "isolet": _load_isolet, "fashion-mnist": _load_fashion}[name]
    return loader(spec, path)


# --- messages -----------------------------------------------------------------------------

def _show(path: str) -> str:
    # The CLI promises a one-line message; a path with a newline (or other control
    # characters) is shown escaped rather than breaking that.
    return path if path.isprintable() else repr(path)[1:-1]


def _err(path: str, problem: str) -> HypersnnError:
    return HypersnnError(f"{_show(path)}: {problem}")


def _token(tok: str) -> str:
    # Quote the offending text so that empty fields and stray spaces are visible; cap it
    # because a binary file can produce one enormous "value".
    tok = tok.strip()
    return repr(tok if len(tok) <= 40 else tok[:40] + "...")


# --- reading files ------------------------------------------------------------------------

def _pick(directory: str, names: list[str], wants: str) -> str:
    """The first of `names` present in `directory`; else an error naming the first one (the
    published name) and everything the source wants."""
    for n in names:
        p = os.path.join(directory, n)
        if os.path.exists(p):
            return p
    primary = os.path.join(directory, names[0])
    hint = ""
    base = names[0][:-3] if names[0].endswith(".gz") else names[0]
    if os.path.exists(os.path.join(directory, base + ".Z")):
        hint = f"; found {base}.Z (Unix compress), which Python cannot read: run 'gzip -d' on it"
    _missing(primary, wants, hint)


def _missing(path: str, wants: str, hint: str = "") -> NoReturn:
    raise _err(path, f"no such file ({wants}){hint}")


_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"))


def _not_regular(path: str, mode: int) -> HypersnnError:
    kind = next((k for is_kind, k in _KINDS if is_kind(mode)), "not a regular file")
    link = f" (a symbolic link to {_show(os.path.realpath(path))})" if os.path.islink(path) else ""
    return _err(path, f"is {kind}{link}, expected a regular file")


def _mib(n: int) -> str:
    return f"{n} bytes ({n / (1 << 20):g} MiB)"


def _read_bytes(path: str) -> bytes | bytearray:
    """The file's content, gunzipped when the name ends in .gz: at most MAX_FILE_BYTES of
    it (after decompression), from a regular file only."""
    cap = MAX_FILE_BYTES  # read at call time, so that tests can lower it
    gz = path.endswith(".gz")
    try:
        # stat before opening: an ordinary open of a FIFO blocks until a writer appears.
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            raise _not_regular(path, st.st_mode)
        if not gz and st.st_size > cap:
            raise _err(path, f"{_mib(st.st_size)}; a data file may have at most {_mib(cap)}")
        # O_NONBLOCK and the fstat below: the path may have been swapped for a FIFO or a
        # device since the stat; what is read is what was checked.
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
                     | getattr(os, "O_CLOEXEC", 0))
        with open(fd, "rb") as f:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode):
                raise _not_regular(path, st.st_mode)
            if gz:
                with gzip.GzipFile(fileobj=f, mode="rb") as g:
                    data = _read_capped(path, g, cap, "inflates to more than")
            else:  # capped too: the file may have grown since the stat
                data = _read_capped(path, f, cap, "holds more than")
    except FileNotFoundError:
        raise _err(path, "no such file") from None
    except IsADirectoryError:
        raise _err(path, "is a directory, expected a regular file") from None
    except PermissionError:
        raise _err(path, "cannot read it: permission denied") from None
    except gzip.BadGzipFile as e:
        raise _err(path, f"not a valid gzip file ({e}); if it is not compressed, drop the "
                         f"'.gz' from its name") from None
    except (EOFError, zlib.error) as e:
        # EOFError: the compressed stream stops early (a cut-off download);
        # zlib.error: the deflate data itself is damaged.
        raise _err(path, f"truncated or corrupt gzip data ({e})") from None
    except OSError as e:
        raise _err(path, f"cannot read it ({e.strerror or e})") from None
    if not gz:
        # A compressed file under the uncompressed name would otherwise surface as an
        # obscure parse error on line 1.
        if data[:2] == b"\x1f\x8b":
            raise _err(path, "is gzip-compressed; add '.gz' to its name or decompress it (gzip -d)")
        if data[:2] == b"\x1f\x9d":
            raise _err(path, "is compressed with Unix compress (.Z); decompress it first (gzip -d)")
    return data


def _read_capped(path: str, f, cap: int, over: str) -> bytearray:
    """What `f` reads, a chunk at a time, refused as soon as it exceeds `cap`: a few
    kilobytes of gzip inflate to gigabytes, and one read(cap) would allocate all of cap."""
    out = bytearray()
    while chunk := f.read(_READ_CHUNK):
        if len(out) + len(chunk) > cap:
            raise _err(path, f"{over} {_mib(cap)}; a data file may have at most that"
                             + (" after decompression" if isinstance(f, gzip.GzipFile) else ""))
        out += chunk
    return out


# A non-blank line from its first non-space character: a stray leading space changes no
# field count. Linear (no backtracking), and finditer skips runs of blank lines in C.
_NONBLANK = re.compile(r"\S[^\n]*")


def _read_text(path: str) -> Iterator[tuple[int, str]]:
    """The non-blank lines of a text file with their 1-based line numbers, one at a time
    (a list of every line would cost ~50 bytes a line: 10x a file of short lines)."""
    data = _read_bytes(path)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        raise _err(path, f"line {line}: not a text file (byte 0x{data[e.start]:02x} at offset "
                         f"{e.start} is not UTF-8)") from None
    del data
    if _NONBLANK.search(text) is None:
        raise _err(path, "is empty")
    return _numbered_lines(text)


def _numbered_lines(text: str) -> Iterator[tuple[int, str]]:
    # Lines end at "\n" only (splitlines() would also break at \x0b, \x1c etc. and make the
    # line numbers disagree with an editor's); a trailing \r is whitespace.
    lineno, pos = 1, 0
    for m in _NONBLANK.finditer(text):
        lineno += text.count("\n", pos, m.start())
        pos = m.start()
        yield lineno, m.group()


def _table(path: str, lines: Iterator[tuple[int, str]], n_fields: int, sep: str | None,
           noun: str, label_field: int | None = None, detail: str = "",
           max_rows: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Parse lines of exactly `n_fields` numbers into float64 [rows, n_fields]; return it
    and the rows' line numbers. Reads at most `max_rows` rows when given (the rest of the
    file is not looked at).

    One pass, line by line, so that the first bad line is the one named: row-wise
    float() on split tokens loads UCI-HAR's 4M values in about a second, and unlike
    np.loadtxt it can say which line and which field went wrong. The values grow in an
    array("d"), 8 bytes each: no size is allocated before lines back it."""
    values, linenos = array("d"), array("q")
    longest = n_fields * _FIELD_CHARS
    for lineno, line in lines:
        if max_rows is not None and len(linenos) == max_rows:
            break
        if len(line) > longest:
            raise _err(path, f"line {lineno} is {len(line)} characters long; {n_fields} {noun} "
                             f"take at most {longest}{detail}")
        tokens = line.split(sep)
        if len(tokens) != n_fields:
            raise _err(path, f"line {lineno} has {len(tokens)} {noun}, expected {n_fields}{detail}")
        try:
            values.extend(map(float, tokens))
        except ValueError:
            for c, tok in enumerate(tokens):
                try:
                    float(tok)
                except ValueError:
                    what = "the label" if c == label_field else f"value {c + 1}"
                    raise _err(path, f"line {lineno}: {what} {_token(tok)} is not a number") from None
            raise  # unreachable: some token failed above
        linenos.append(lineno)
    out = np.frombuffer(values, dtype=np.float64).reshape(-1, n_fields)
    rows = np.frombuffer(linenos, dtype=np.int64)
    # float() accepts "nan" and "inf"; a model cannot train on them, so name the first.
    bad = ~np.isfinite(out)
    if label_field is not None:
        bad[:, label_field] = False  # the label check reports these with a better message
    if bad.any():
        r, c = (int(v) for v in np.argwhere(bad)[0])
        raise _err(path, f"line {rows[r]}: value {c + 1} is {out[r, c]} (not finite)")
    return out, rows


def _to_float32(path: str, x: np.ndarray, linenos: np.ndarray) -> np.ndarray:
    # A finite float64 can still overflow float32; catch it here rather than as an inf
    # appearing in training.
    with np.errstate(over="ignore"):
        x32 = np.ascontiguousarray(x, dtype=np.float32)
    bad = ~np.isfinite(x32)
    if bad.any():
        r, c = (int(v) for v in np.argwhere(bad)[0])
        raise _err(path, f"line {linenos[r]}: value {c + 1} is {x[r, c]:g}, outside float32's range")
    return x32


def _labels(path: str, values: np.ndarray, linenos: np.ndarray, hi: int) -> np.ndarray:
    """Labels written 1..hi (possibly as "3." or "3.0") -> int64 0..hi-1, naming the first
    line that is not an integer in range."""
    ok = np.isfinite(values) & (values == np.round(values)) & (values >= 1) & (values <= hi)
    if not ok.all():
        r = int(np.argmin(ok))
        v = float(values[r])
        if np.isfinite(v) and v == round(v):
            raise _err(path, f"line {linenos[r]}: label {int(v)} is outside 1..{hi}")
        raise _err(path, f"line {linenos[r]}: label {v:g} is not an integer (expected 1..{hi})")
    return values.astype(np.int64) - 1


def _rows_match(x_path: str, n_x: int, y_path: str, n_y: int) -> None:
    """The label file was read up to n_x + 1 rows (no further: a file of short lines is
    cheap to write and costly to hold), so n_y > n_x means "more than n_x"."""
    if n_x != n_y:
        has = f"more than {n_x}" if n_y > n_x else f"{n_y}"
        raise HypersnnError(f"{_show(x_path)} has {n_x} rows but {_show(y_path)} has {has} "
                            f"labels; they must match row for row")


def _finish(name: str, title: str, spec: str, x_train: np.ndarray, y_train: np.ndarray,
            x_test: np.ndarray, y_test: np.ndarray, class_names: tuple[str, ...],
            train_labels: str, test_x: str) -> Dataset:
    """Checks every source shares, then the Dataset."""
    if x_train.shape[1] != x_test.shape[1]:
        raise _err(test_x, f"{x_test.shape[1]} features per sample, but the training set has "
                           f"{x_train.shape[1]}")
    # A class with no training samples gets no prototype / output unit worth having and
    # silently skews accuracy; almost always a wrong or partial file.
    present = np.bincount(y_train, minlength=len(class_names)) > 0
    if not present.all():
        k = int(np.argmin(present))
        missing = int((~present).sum())
        more = f" (and {missing - 1} more)" if missing > 1 else ""
        raise _err(train_labels, f"class {class_names[k]!r} (label index {k}) never occurs{more}; "
                                 f"every class needs at least one training sample")
    description = (f"{title}: {x_train.shape[1]} features, {len(class_names)} classes, "
                   f"{len(y_train)} train / {len(y_test)} test")
    return Dataset(name=name, source=spec,
                   x_train=np.ascontiguousarray(x_train, dtype=np.float32),
                   y_train=np.ascontiguousarray(y_train, dtype=np.int64),
                   x_test=np.ascontiguousarray(x_test, dtype=np.float32),
                   y_test=np.ascontiguousarray(y_test, dtype=np.int64),
                   class_names=tuple(class_names), description=description)


# --- digits -------------------------------------------------------------------------------

def _load_digits(spec: str) -> Dataset:
    try:
        from sklearn.datasets import load_digits
        from sklearn.model_selection import train_test_split
    except ImportError:
        raise HypersnnError("the digits data set needs scikit-learn (pip install scikit-learn)") from None
    d = load_digits()
    # A fixed split, independent of any training seed, so that every model trained on
    # "digits" is scored on the same 450 images.
    x_tr, x_te, y_tr, y_te = train_test_split(d.data, d.target, test_size=0.25, random_state=0,
                                              stratify=d.target)
    return _finish("digits", "digits (scikit-learn)", spec, x_tr, y_tr, x_te, y_te,
                   tuple(str(i) for i in range(10)), "sklearn.datasets.load_digits", "")


# --- UCI-HAR ------------------------------------------------------------------------------

def _load_har(spec: str, root: str) -> Dataset:
    wants = (f"UCI-HAR wants train/X_train.txt, train/y_train.txt, test/X_test.txt and "
             f"test/y_test.txt in {_show(root)}")
    nested = os.path.join(root, "UCI HAR Dataset")
    if not os.path.exists(os.path.join(root, "train")) and os.path.isdir(nested):
        # The published zip unpacks into "UCI HAR Dataset/"; pointing at its parent is the
        # usual slip.
        wants += f"; did you mean {_show(nested)}?"
    paths = {}
    for split in ("train", "test"):
        for kind in ("X", "y"):
            p = os.path.join(root, split, f"{kind}_{split}.txt")
            if not os.path.exists(p):  # anything else that is not a regular file: _read_bytes
                _missing(p, wants)
            paths[kind, split] = p

    class_names = _har_class_names(os.path.join(root, "activity_labels.txt"))
    parts = {}
    for split in ("train", "test"):
        xp, yp = paths["X", split], paths["y", split]
        x, linenos = _table(xp, _read_text(xp), HAR_FEATURES, None, "values")
        x = _to_float32(xp, x, linenos)
        y, linenos = _table(yp, _read_text(yp), 1, None, "values", label_field=0, max_rows=len(x) + 1)
        y = _labels(yp, y[:, 0], linenos, HAR_CLASSES)
        _rows_match(xp, len(x), yp, len(y))
        parts[split] = (x, y)
    return _finish("uci-har", "UCI-HAR", spec, *parts["train"], *parts["test"], class_names,
                   paths["y", "train"], paths["X", "test"])


def _har_class_names(path: str) -> tuple[str, ...]:
    if not os.path.exists(path):
        return tuple(str(i) for i in range(1, HAR_CLASSES + 1))
    names: dict[int, str] = {}
    for n, line in _read_text(path):
        parts = line.split(None, 1)
        if len(parts) != 2:
            raise _err(path, f"line {n}: expected 'ID NAME' (e.g. '1 WALKING'), got {_token(line)}")
        try:
            k = int(parts[0])
        except ValueError:
            raise _err(path, f"line {n}: activity id {_token(parts[0])} is not an integer") from None
        if not 1 <= k <= HAR_CLASSES:
            raise _err(path, f"line {n}: activity id {k} is outside 1..{HAR_CLASSES}")
        if k in names:
            raise _err(path, f"line {n}: activity id {k} appears twice")
        name = parts[1].strip()
        # The names go into the checkpoint's metadata and onto evaluate's terminal output.
        if len(name) > limits.MAX_STRING:
            raise _err(path, f"line {n}: activity name of {len(name)} characters; at most "
                             f"{limits.MAX_STRING}")
        if not name.isprintable():
            raise _err(path, f"line {n}: activity name {_token(name)} holds control characters")
        names[k] = name
    absent = [k for k in range(1, HAR_CLASSES + 1) if k not in names]
    if absent:
        raise _err(path, f"no name for activity id {absent[0]}; expected ids 1..{HAR_CLASSES}")
    return tuple(names[k] for k in range(1, HAR_CLASSES + 1))


# --- ISOLET -------------------------------------------------------------------------------

def _load_isolet(spec: str, root: str) -> Dataset:
    wants = f"ISOLET wants isolet1+2+3+4.data and isolet5.data in {_show(root)}"
    parts, paths = [], []
    for base in ("isolet1+2+3+4.data", "isolet5.data"):
        p = _pick(root, [base, base + ".gz"], wants)
        table, linenos = _table(p, _read_text(p), ISOLET_FEATURES + 1, ",",
                                "fields", label_field=ISOLET_FEATURES,
                                detail=f" ({ISOLET_FEATURES} features, then the class label)")
        x = _to_float32(p, table[:, :ISOLET_FEATURES], linenos)
        y = _labels(p, table[:, ISOLET_FEATURES], linenos, ISOLET_CLASSES)
        parts += [x, y]
        paths.append(p)
    names = tuple(chr(ord("A") + i) for i in range(ISOLET_CLASSES))
    return _finish("isolet", "ISOLET", spec, *parts, names, paths[0], paths[1])


# --- Fashion-MNIST ------------------------------------------------------------------------

def _load_fashion(spec: str, root: str) -> Dataset:
    wants = (f"Fashion-MNIST wants train-images-idx3-ubyte.gz, train-labels-idx1-ubyte.gz, "
             f"t10k-images-idx3-ubyte.gz and t10k-labels-idx1-ubyte.gz in {_show(root)}, "
             f"each optionally uncompressed")
    parts, shapes, paths = [], [], {}
    for split in ("train", "t10k"):
        ip = _pick(root, [f"{split}-images-idx3-ubyte.gz", f"{split}-images-idx3-ubyte"], wants)
        lp = _pick(root, [f"{split}-labels-idx1-ubyte.gz", f"{split}-labels-idx1-ubyte"], wants)
        x, shape = _idx_images(ip)
        y = _idx_labels(lp)
        if len(x) != len(y):
            raise HypersnnError(f"{_show(ip)} holds {len(x)} images but {_show(lp)} holds "
                                f"{len(y)} labels; they must match one for one")
        parts += [x, y]
        shapes.append(shape)
        paths[split] = (ip, lp)
    if shapes[0] != shapes[1]:
        raise HypersnnError(f"{_show(paths['t10k'][0])} holds {shapes[1][0]}x{shapes[1][1]} images "
                            f"but {_show(paths['train'][0])} holds {shapes[0][0]}x{shapes[0][1]}; "
                            f"train and test must have the same size")
    return _finish("fashion-mnist", "Fashion-MNIST", spec, *parts, FASHION_CLASSES,
                   paths["train"][1], paths["t10k"][0])


def _idx_header(path: str, data: bytes, magic: int, n_dims: int) -> list[int]:
    """Check an idx file's magic and length prefix; return its dimensions."""
    kinds = {_IDX_IMAGES: "an idx3-ubyte image file", _IDX_LABELS: "an idx1-ubyte label file"}
    header = 4 + 4 * n_dims
    if len(data) == 0:
        raise _err(path, "is empty")
    if len(data) < 4:
        raise _err(path, f"truncated: {len(data)} bytes, shorter than the {header}-byte idx header")
    found = int.from_bytes(data[:4], "big")
    if found != magic:
        hint = f", which is {kinds[found]}" if found in kinds else ""
        raise _err(path, f"wrong magic number 0x{found:08x}{hint}; expected 0x{magic:08x} ({kinds[magic]})")
    if len(data) < header:
        raise _err(path, f"truncated: {len(data)} bytes, shorter than the {header}-byte idx header")
    return [int.from_bytes(data[4 + 4 * i:8 + 4 * i], "big") for i in range(n_dims)]


def _idx_body(path: str, data: bytes, header: int, expected: int, says: str) -> np.ndarray:
    # Extra bytes are an error too: they mean the header and the payload disagree, i.e. a
    # wrong or damaged file, and guessing which one is right would hide that.
    held = len(data) - header
    if held < expected:
        raise _err(path, f"truncated: header says {says} ({expected} bytes), the file holds {held}")
    if held > expected:
        raise _err(path, f"header says {says} ({expected} bytes), but the file holds {held}: "
                         f"{held - expected} extra bytes at the end")
    return np.frombuffer(data, dtype=np.uint8, offset=header)


def _idx_images(path: str) -> tuple[np.ndarray, tuple[int, int]]:
    data = _read_bytes(path)
    count, rows, cols = _idx_header(path, data, _IDX_IMAGES, 3)
    if count == 0:
        raise _err(path, "holds no images (the header's count is 0)")
    if rows == 0 or cols == 0:
        raise _err(path, f"header says the images are {rows}x{cols}; both sizes must be positive")
    # Every pixel is a model input. The header's product must also equal the length read
    # (_idx_body), which MAX_FILE_BYTES bounds, before any array is built.
    if rows * cols > limits.MAX_WIDTH:
        raise _err(path, f"header says the images are {rows}x{cols} = {rows * cols} pixels; a model "
                         f"takes at most {limits.MAX_WIDTH} inputs")
    says = f"{count} images of {rows}x{cols}"
    pixels = _idx_body(path, data, 16, count * rows * cols, says)
    # Row-major flattening is the idx layout itself, so reshape is free and matches the
    # usual 784-vector convention.
    return pixels.reshape(count, rows * cols).astype(np.float32), (rows, cols)


def _idx_labels(path: str) -> np.ndarray:
    data = _read_bytes(path)
    (count,) = _idx_header(path, data, _IDX_LABELS, 1)
    if count == 0:
        raise _err(path, "holds no labels (the header's count is 0)")
    labels = _idx_body(path, data, 8, count, f"{count} labels")
    n = len(FASHION_CLASSES)
    if labels.max() >= n:
        i = int(np.argmax(labels >= n))
        raise _err(path, f"label {int(labels[i])} at item {i} (counting from 0) is outside 0..{n - 1}")
    return labels.astype(np.int64)
