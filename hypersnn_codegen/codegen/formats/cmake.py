"""`--format cmake`: the header as a CMake INTERFACE library, and a firmware project using it.

    CMakeLists.txt            the library hypersnn::NAME (target hypersnn_NAME), nothing else
    include/NAME.h, include/hypersnn_runtime.h   the header set, unchanged
    README.md                 add_subdirectory and FetchContent (a folder or the --zip file)
    example/                  main.c's control loop, board.h, a host stub board, its own
                              CMakeLists.txt and a Cortex-M4F toolchain file (cmake/)

The files are templates/formats/cmake/: a name ending in .j2 is rendered (dropping .j2),
any other file is copied as it is.
"""

from __future__ import annotations

import jinja2

from hypersnn_codegen.codegen.render import comment_text, macro_prefix
from hypersnn_codegen.codegen.resources import formats_template_dir

HELP = "a CMake INTERFACE library hypersnn::NAME, and an example firmware project"
INCLUDE = "include"  # the library's include directory, beside CMakeLists.txt


def commit(ex) -> str:
    return "CMakeLists.txt"  # the library's manifest: renamed after the headers it names


def check(model) -> None:
    pass  # every model has a header, and the header is the whole library


def files(ex) -> dict[str, str]:
    root = formats_template_dir() / "cmake"
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(root)), undefined=jinja2.StrictUndefined,
                             keep_trailing_newline=True, autoescape=False)
    m = ex.model
    # text from the checkpoint goes into comments: printable ASCII only (comment_text)
    view = {"name": ex.name, "prefix": macro_prefix(ex.name), "source": comment_text(ex.source),
            "version": ex.version, "task": comment_text(m.info.get("task", "?")),
            "config": comment_text(m.info.get("config", "?")),
            "n_inputs": m.n_inputs, "n_actions": m.n_actions}
    out = {f"{INCLUDE}/{f}": text for f, text in sorted(ex.header.items())}
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        rel = path.relative_to(root).as_posix()
        if rel.endswith(".j2"):
            out[rel[:-3]] = env.get_template(rel).render(**view)
        else:
            out[rel] = path.read_text()
    return out
