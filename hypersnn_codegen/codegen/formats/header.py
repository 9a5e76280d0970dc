"""`--format header` (the default): NAME.h and the runtime header it includes."""

from __future__ import annotations

HELP = "NAME.h and hypersnn_runtime.h (the directory alone compiles)"


def commit(ex) -> str:
    return ex.header_file  # renamed after the runtime header it includes


def check(model) -> None:
    pass


def files(ex) -> dict[str, str]:
    runtime = [f for f in ex.header if f != ex.header_file]
    return {f: ex.header[f] for f in runtime + [ex.header_file]}
