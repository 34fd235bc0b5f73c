"""The layout's rules, checked statically: no import cycle, the core never imports a plug-in's
private module, and pyproject.toml lists every package."""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import networkx as nx

REPO = Path(__file__).resolve().parents[1]


def _modules() -> dict[str, Path]:
    """Dotted module name -> file, for mes_bench/ and solvers/ (installed as mes_bench.solvers)."""
    out = {}
    for root, prefix in ((REPO / "mes_bench", "mes_bench"), (REPO / "solvers", "mes_bench.solvers")):
        for path in root.rglob("*.py"):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([prefix, *parts])] = path
    return out


def _imports(path: Path, module: str, known: set[str]) -> set[str]:
    """Every mes_bench module ``module`` imports, at any depth of the file (function-level too)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            # ``from pkg import submodule`` imports the submodule (import-linter's reading);
            # ``from module import name`` imports the module
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        for name in names:
            while name and name not in known:
                name = name.rpartition(".")[0]
            if name and name != module:
                found.add(name)
    return found


def _graph() -> nx.DiGraph:
    mods = _modules()
    g = nx.DiGraph()
    g.add_nodes_from(mods)
    for name, path in mods.items():
        for target in _imports(path, name, set(mods)):
            g.add_edge(name, target)
    return g


def test_no_import_cycle():
    g = _graph()
    # a package's __init__ importing its own submodules is how packages re-export; a
    # submodule importing its package's __init__ back would close a loop, and is caught
    cycles = [c for c in nx.simple_cycles(g) if len(c) > 1]
    assert not cycles, f"import cycles: {cycles[:5]}"
    assert g.number_of_edges() > 50  # the scan sees the imports at all


def test_the_core_never_imports_private_plugin_modules():
    g = _graph()
    bad = [(a, b) for a, b in g.edges
           if not a.startswith("mes_bench.solvers") and b.startswith("mes_bench.solvers.")
           and b.rpartition(".")[2].startswith("_")]
    assert not bad, f"core modules import private solver modules: {bad}"


def test_plugins_do_not_import_the_registry():
    g = _graph()
    bad = [a for a, b in g.edges if a.startswith("mes_bench.solvers") and b == "mes_bench.registry"]
    assert not bad, f"solvers import the registry (the registry imports them): {bad}"


def test_pyproject_lists_every_package():
    config = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    listed = set(config["tool"]["setuptools"]["packages"])
    on_disk = {".".join(p.parent.relative_to(REPO).parts) for p in (REPO / "mes_bench").rglob("__init__.py")}
    on_disk.add("mes_bench.solvers")
    assert listed == on_disk, f"missing from pyproject: {sorted(on_disk - listed)}; not on disk: {sorted(listed - on_disk)}"
    assert config["tool"]["setuptools"]["package-dir"]["mes_bench.solvers"] == "solvers"
