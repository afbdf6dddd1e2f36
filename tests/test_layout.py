"""The house rules of the code base, checked on its source with `ast` (no imports, instant):

* no import cycle among the project's modules (a function-level import counts too);
* no upward import: `uvms_jax` imports neither `tuning` nor `sweeps`, `tuning` not `sweeps`;
* data flows one way in `sweeps`: `config/` resolves flags and files, `engine/` imports
  nothing from `config/` (it is given resolved missions and reads no file);
* no function over 80 lines and no file over 450 lines outside tests;
* every module's docstring says what it is for."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("uvms_jax", "tuning", "sweeps")
LAYER = {"uvms_jax": 0, "tuning": 1, "sweeps": 2}


def _modules():
    out = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = f.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = f
    return out


MODULES = _modules()


def _imports(name, path):
    """The project modules `name` imports (absolute and relative, at any depth of the file)."""
    is_pkg = path.name == "__init__.py"
    here = name.split(".") if is_pkg else name.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = (here[: len(here) - node.level + 1] if node.level else []) + (node.module.split(".") if node.module else [])
            base = ".".join(base)
            # `from pkg import sub` imports the submodule; `from pkg import name` the package
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in MODULES:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


GRAPH = {n: _imports(n, f) for n, f in MODULES.items()}


def test_no_upward_import():
    bad = [(a, b) for a, deps in GRAPH.items() for b in deps
           if LAYER[b.split(".")[0]] > LAYER[a.split(".")[0]]]
    assert not bad, bad


def test_engine_imports_nothing_from_config():
    bad = [(a, b) for a, deps in GRAPH.items() if a.startswith("sweeps.engine")
           for b in deps if b.startswith("sweeps.config")]
    assert not bad, bad


def test_no_import_cycle():
    """No strongly connected component of more than one module (Tarjan)."""
    index, low, stack, on, sccs = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                sccs.append(sorted(comp))
    for v in GRAPH:
        if v not in index:
            visit(v)
    assert not sccs, sccs


SOURCES = [f for pkg in PACKAGES + ("benchmarks",) for f in sorted((ROOT / pkg).rglob("*.py"))]


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_sizes_and_docstring(path):
    text = path.read_text()
    tree = ast.parse(text)
    assert len(text.splitlines()) <= 450, f"{path.name}: {len(text.splitlines())} lines"
    long = [(n.name, n.end_lineno - n.lineno + 1) for n in ast.walk(tree)
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.end_lineno - n.lineno + 1 > 80]
    assert not long, long
    doc = ast.get_docstring(tree)
    assert doc and doc.strip(), f"{path}: no module docstring"


def test_the_layer_check_can_fail(tmp_path):
    """The cycle finder sees a two-module cycle."""
    global GRAPH
    saved = GRAPH
    GRAPH = {"a": {"b"}, "b": {"a"}}
    try:
        with pytest.raises(AssertionError):
            test_no_import_cycle()
    finally:
        GRAPH = saved
