"""Where the C templates and the hand-written runtime live.

In the source tree they are `templates/c/` and `runtime/` at the top of the repository;
a wheel carries copies under `hypersnn_codegen/_data/` (see pyproject.toml), so a regular,
non-editable install finds them without the source tree.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent.parent  # hypersnn_codegen/


def _find(name: str) -> Path:
    for candidate in (_PACKAGE / "_data" / name, _PACKAGE.parent / name):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"hypersnn-codegen installation is incomplete: no '{name}' directory")


def template_dir() -> Path:
    return _find("templates") / "c"


def formats_template_dir() -> Path:
    """templates/formats/<format>/: the files an export format writes around the header."""
    return _find("templates") / "formats"


def runtime_dir() -> Path:
    return _find("runtime")
