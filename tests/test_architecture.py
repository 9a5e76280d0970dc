"""The package's import graph, built from its sources (ast: module-level and function-level
imports alike), must have
(a) no cycle between modules,
(b) no import of another module's private (_underscore) name, nor of a private module from
    outside its package,
(c) every import pointing forward along the pipeline: a module imports from its own package or
    from an earlier stage, never a later one (PIPELINE below; docs/development.md).
Nothing here imports the package: the sources are read as text, so the test is fast and sees
imports that a run would never reach.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "hypersnn_codegen"

# stage of each top-level part of the package, earliest first; a part may import its own
# stage and earlier ones. backends and targets are one stage (both turn exported C into
# actions, on the host or on a microcontroller).
PIPELINE = (
    ("errors", "limits", "fileio", "configs", "source_tree"),
    ("envs",),
    ("model",),
    ("training",),
    ("codegen",),
    ("backends", "targets"),
    ("evaluation",),
    ("commands", "api"),
)
# the package itself (its __init__: __version__ and load()) and `python -m` are entry points
# above every stage; importing only their dunder names (__version__) is allowed everywhere
ENTRY_POINTS = (PACKAGE, f"{PACKAGE}.__main__")


def module_names(src: Path, package: str) -> dict[str, Path]:
    """{dotted module name: file} for every .py file of the package under src."""
    out = {}
    for f in sorted((src / package).rglob("*.py")):
        parts = list(f.relative_to(src).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = f
    return out


def imports(name: str, path: Path, modules: dict[str, Path]) -> list[tuple[str, str | None, int]]:
    """(imported module, imported name or None, line) for each import of a package module
    anywhere in the file; `from P import m` of a submodule m counts as importing P.m."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    is_package = path.name == "__init__.py"
    here = name if is_package else name.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name in modules:
                    found.append((alias.name, None, node.lineno))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target not in modules:
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                if sub in modules:
                    found.append((sub, None, node.lineno))
                else:
                    found.append((target, alias.name, node.lineno))
    return found


def graph(src: Path = ROOT, package: str = PACKAGE) -> tuple[dict[str, Path], list[tuple[str, str, str | None, int]]]:
    modules = module_names(src, package)
    edges = [(m, target, what, line) for m, f in modules.items() for target, what, line in imports(m, f, modules)
             if target != m]
    return modules, edges


def stage(module: str, package: str = PACKAGE) -> int | None:
    if module in (package, f"{package}.__main__"):
        return len(PIPELINE)
    part = module.split(".")[1]
    return next((i for i, parts in enumerate(PIPELINE) if part in parts), None)


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def cycles(edges) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    succ: dict[str, set[str]] = {}
    for a, b, _, _ in edges:
        succ.setdefault(a, set()).add(b)
        succ.setdefault(b, set())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(succ[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(succ):
        if v not in index:
            visit(v)
    return out


def private_imports(edges, package: str = PACKAGE) -> list[str]:
    bad = []
    for a, b, what, line in edges:
        if what is not None and _private(what):
            bad.append(f"{a}:{line} imports {b}.{what}")
        private_module = any(_private(p) for p in b.split(".")[1:])
        if private_module and a.rpartition(".")[0] != b.rpartition(".")[0]:
            bad.append(f"{a}:{line} imports the private module {b}")
    return bad


def backward_imports(edges, package: str = PACKAGE) -> list[str]:
    """One line per import statement that reaches a later stage (the names it takes)."""
    bad: dict[str, list[str]] = {}
    for a, b, what, line in edges:
        if _dunder_of_entry_point((a, b, what, line)):
            continue  # __version__
        sa, sb = stage(a, package), stage(b, package)
        if sa is None or sb is None:
            bad.setdefault(f"{a}:{line} -> {b}: not in the pipeline (add its package to PIPELINE)", [])
        elif sb > sa:
            bad.setdefault(f"{a}:{line} imports from {b}, a later stage", []).append(what or b.rpartition(".")[2])
    return [f"{k}: {', '.join(v)}" if v else k for k, v in bad.items()]


def _dunder_of_entry_point(edge) -> bool:
    """`from hypersnn_codegen import __version__`: a constant of the package, not its API
    (which the package's __init__ imports lazily from api.py)."""
    _, target, what, _ = edge
    return target in ENTRY_POINTS and what is not None and what.startswith("__")


def test_no_import_cycles():
    _, edges = graph()
    found = cycles([e for e in edges if not _dunder_of_entry_point(e)])
    assert not found, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in found)


def test_no_private_names_across_modules():
    _, edges = graph()
    found = private_imports(edges)
    assert not found, "imports of private names:\n" + "\n".join(found)


def test_imports_follow_the_pipeline():
    _, edges = graph()
    found = backward_imports(edges)
    assert not found, "imports against the pipeline order:\n" + "\n".join(found)


def test_every_part_of_the_package_has_a_stage():
    modules = module_names(ROOT, PACKAGE)
    assert not [m for m in modules if stage(m) is None]


@pytest.fixture
def fake(tmp_path):
    """A small package with one of each violation, to show the checks find them."""
    pkg = tmp_path / PACKAGE
    files = {
        "__init__.py": "__version__ = '0'\n",
        "errors.py": "",
        "envs/__init__.py": "",
        "envs/tasks.py": "def f():\n    from hypersnn_codegen.evaluation.metrics import score  # backwards, in a function\n",
        "model/__init__.py": "",
        "model/_hidden.py": "",
        "model/layers.py": "from . import _hidden\nfrom hypersnn_codegen.model.reference import _private_helper\n",
        "model/reference.py": "import hypersnn_codegen.model.layers\n_private_helper = 1\n",
        "evaluation/__init__.py": "",
        "evaluation/metrics.py": "from hypersnn_codegen.envs import tasks\nfrom hypersnn_codegen.model import _hidden\n"
                                 "from hypersnn_codegen import __version__\nscore = 1\n",
    }
    for name, text in files.items():
        (pkg / name).parent.mkdir(parents=True, exist_ok=True)
        (pkg / name).write_text(text)
    return tmp_path


def test_the_checks_find_each_kind_of_violation(fake):
    _, edges = graph(fake)
    assert sorted(cycles(edges)) == [["hypersnn_codegen.envs.tasks", "hypersnn_codegen.evaluation.metrics"],
                                     ["hypersnn_codegen.model.layers", "hypersnn_codegen.model.reference"]]
    private = private_imports(edges)
    assert any("model.reference._private_helper" in p for p in private)
    assert any("metrics" in p and "private module hypersnn_codegen.model._hidden" in p for p in private)
    assert not any(p.startswith("hypersnn_codegen.model.layers:1 ") for p in private)  # its own package's
    backward = backward_imports(edges)
    assert backward == ["hypersnn_codegen.envs.tasks:2 imports from hypersnn_codegen.evaluation.metrics, "
                        "a later stage: score"]
