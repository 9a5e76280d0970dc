"""The export formats: what `export --format F` writes around the header.

Every format starts from the same rendered header set (`render.render`: NAME.h and the
runtime header) and contains those bytes unchanged; a format adds the files a build system
or another tool needs. One module per format, registered in FORMATS, each with:

- `HELP`: one line for `export --help`;
- `commit(ex) -> str`: the file renamed last when the set is written (fileio.write_set):
  the one whose new version says "this export is complete" (the build system's manifest);
- `files(ex) -> {relative POSIX path: str | bytes}`: the whole tree, deterministic (same
  model in, same bytes out: no time, no absolute path, sorted where order is free);
- optionally `folder(ex) -> str`: the folder a `--zip` puts the tree in (default: the name);
- `check(model)`: raises HypersnnError (one line) when the format cannot hold the model
  (NIR for a non-spiking model), before anything is rendered.

Add a format: a module here, its entry in FORMATS, its templates under
templates/formats/<format>/, tests/test_format_<format>.py (docs/development.md).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from types import ModuleType

from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.model.reference import Model


@dataclass(frozen=True)
class Export:
    """What every format is made from."""

    model: Model
    name: str  # the C prefix of every symbol (render.check_name)
    source: str  # the checkpoint's file name, for comments
    header: dict[str, str]  # render.render(model, name, source): {"NAME.h": ..., "hypersnn_runtime.h": ...}
    version: str  # the tool's version (a library's version)

    @property
    def header_file(self) -> str:
        return f"{self.name}.h"


# {format: what it writes (for --help)}, header (the default) first. Format F is the module
# hypersnn_codegen.codegen.formats.F, imported on use, so --help and a wrong --format need none.
FORMATS = {
    "header": "NAME.h and hypersnn_runtime.h: the directory alone compiles",
    "arduino": "an Arduino library: library.properties, src/, examples/NAME/NAME.ino",
    "platformio": "a PlatformIO library: library.json, src/, an example with platformio.ini",
    "cmake": "a CMake INTERFACE library hypersnn::NAME, and an example firmware project",
    "nir": "NAME.nir: the spiking network as a NIR graph (spiking models only)",
}
DEFAULT = "header"


def module(fmt: str) -> ModuleType:
    if fmt not in FORMATS:
        raise HypersnnError(f"unknown format {fmt!r}: expected one of {', '.join(FORMATS)}")
    return importlib.import_module(f"{__name__}.{fmt}")


def _prepared(model: Model, name: str, source: str, fmt: str) -> tuple[ModuleType, Export]:
    from hypersnn_codegen import __version__
    from hypersnn_codegen.codegen.render import check_name, render

    fm = module(fmt)
    check_name(name)
    fm.check(model)
    return fm, Export(model=model, name=name, source=source, header=render(model, name, source), version=__version__)


def _tree(fm: ModuleType, ex: Export, fmt: str) -> dict[str, str | bytes]:
    files = fm.files(ex)
    for f, text in ex.header.items():  # every format holds the header bytes unchanged
        assert any(path.split("/")[-1] == f and body == text for path, body in files.items()), (fmt, f)
    return files


def package(model: Model, name: str, source: str, fmt: str = DEFAULT) -> tuple[dict[str, str | bytes], str]:
    """(files, commit file) of `model` exported as `fmt`; files: {relative path: contents}."""
    fm, ex = _prepared(model, name, source, fmt)
    return _tree(fm, ex, fmt), fm.commit(ex)


# A ZIP's entries carry a date: a fixed one (ZIP's earliest), so the same model gives the same bytes.
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def zip_bytes(files: dict[str, str | bytes], top: str) -> bytes:
    """The set as a ZIP archive whose entries sit in the folder `top/` (what the Arduino
    IDE's "Add .ZIP Library" and CMake's FetchContent(URL) expect), in sorted order."""
    import io
    import zipfile

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for path in sorted(files):
            info = zipfile.ZipInfo(f"{top}/{path}", date_time=_ZIP_DATE)
            info.external_attr = 0o644 << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            body = files[path]
            z.writestr(info, body.encode("utf-8") if isinstance(body, str) else body)
    return buf.getvalue()


def export(model_path, out: str, name: str | None = None, fmt: str = DEFAULT, as_zip: bool = False) -> list:
    """`hypersnn-codegen export`: write the checkpoint as `fmt` into the directory `out`
    (all or nothing: fileio.write_set), or with as_zip into the ZIP file `out` (its entries
    in the format's folder: NAME/, or the library's name). Returns the paths written."""
    from pathlib import Path

    from hypersnn_codegen.codegen.render import check_name, default_name
    from hypersnn_codegen.fileio import write_file, write_set

    module(fmt)  # a wrong --format fails before the checkpoint is read
    if as_zip and not str(out).endswith(".zip"):
        raise HypersnnError(f"--out {out}: with --zip, --out names the ZIP file to write (NAME.zip)")
    name = check_name(name) if name is not None else default_name(model_path)
    from hypersnn_codegen.model.checkpoint import load  # late: checkpoint pulls in torch

    model = load(model_path)
    fm, ex = _prepared(model, name, Path(model_path).name, fmt)
    files = _tree(fm, ex, fmt)
    if as_zip:
        folder = fm.folder(ex) if hasattr(fm, "folder") else name
        return [write_file(out, zip_bytes(files, folder), what="--out")]
    return write_set(files, out, commit=fm.commit(ex))
