"""The house rules of the package, checked on its source: layers, private names, cycles.

* the import-linter contract in ``pyproject.toml`` (pipeline stages: a lower
  layer never imports a higher one) holds;
* no module imports another module's private name (``_name``), neither by
  ``from rcatool.x import _name`` nor as ``x._name`` on an imported module;
* no two rcatool modules import each other, directly or through others
  (imports inside functions count: they are cycles all the same).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "rcatool"


def _modules():
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        yield ".".join(parts), path


def _is_module(dotted: str) -> bool:
    rel = Path(*dotted.split("."))
    return (PKG.parent / rel).with_suffix(".py").exists() or (PKG.parent / rel / "__init__.py").exists()


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def test_layers_contract_is_kept():
    pytest.importorskip("importlinter")
    from importlinter.cli import lint_imports
    assert lint_imports(config_filename=str(PKG.parent / "pyproject.toml")) == 0


def test_no_private_name_is_used_across_modules():
    bad = []
    for mod, path in _modules():
        tree = ast.parse(path.read_text(), filename=str(path))
        aliases = {}      # local name -> imported rcatool module
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
                    and node.module.split(".")[0] == "rcatool":
                for a in node.names:
                    target = f"{node.module}.{a.name}"
                    if _is_module(target):
                        aliases[a.asname or a.name] = target
                        if _private(a.name):
                            bad.append(f"{mod}: imports the private module {target}")
                    elif _private(a.name) and node.module != mod:
                        bad.append(f"{mod}: from {node.module} import {a.name}")
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.split(".")[0] == "rcatool" and a.asname:
                        aliases[a.asname] = a.name
                    if any(_private(p) for p in a.name.split(".")):
                        bad.append(f"{mod}: imports the private module {a.name}")
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                    and node.value.id in aliases and _private(node.attr):
                bad.append(f"{mod}: {node.value.id}.{node.attr} ({aliases[node.value.id]})")
    assert not bad, "private names used across modules:\n" + "\n".join(sorted(set(bad)))


def test_no_import_cycle():
    grimp = pytest.importorskip("grimp")
    graph = grimp.build_graph("rcatool")
    mods = sorted(m for m in graph.modules if m != "rcatool")
    edges = {m: sorted(x for x in graph.find_modules_directly_imported_by(m) if x != "rcatool")
             for m in mods}
    # Tarjan's strongly connected components
    index, low, stack, on, sccs = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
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

    import sys
    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))
    for m in mods:
        if m not in index:
            visit(m)
    assert not sccs, "import cycles: " + "; ".join(" <-> ".join(c) for c in sccs)
