"""`--format header` (the default): NAME.h and the runtime header it includes."""

from __future__ import annotations


def commit(ex) -> str:
    return ex.header_file  # renamed after the runtime header it includes


def check(model) -> None:
    pass


def files(ex) -> dict[str, str]:
    return dict(ex.header)  # NAME.h, then hypersnn_runtime.h: the paths export returns, in that order
