"""How an environment may be named, without importing Gymnasium (the checkpoint reader
checks the names a file holds with these, and loads no environment code to do it).

A Gymnasium id is "[namespace/]Name-vN"; "module:EnvId" is Gymnasium's "import module
first", so a colon is never part of an id read from a file. A module recorded in a
checkpoint's metadata (`env_module`) is a dotted Python name, only ever printed.
"""

from __future__ import annotations

import re

ENV_ID = re.compile(r"(?:[A-Za-z0-9_.\-]+/)?[A-Za-z0-9_.\-]+\Z")
MODULE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*\Z")
MAX_NAME = 200  # characters of an id or a module name


def is_module_name(text) -> bool:
    """Whether `text` is a dotted Python module name (and so safe to print in an --env hint)."""
    return isinstance(text, str) and len(text) <= MAX_NAME and bool(MODULE.match(text))
