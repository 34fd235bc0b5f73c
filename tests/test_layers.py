"""The layout's rules, checked statically (function-level imports included): the stack of
:data:`STACK` (every import between two units points down it), no import cycle, the core never
imports a plug-in's private module, no plug-in reads a private member of the core, and
pyproject.toml lists every package."""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import networkx as nx

REPO = Path(__file__).resolve().parents[1]

#: The stack, bottom first. A unit is a top-level module or a package of ``mes_bench``
#: (``solvers`` is the plug-in folder, installed as ``mes_bench.solvers``; ``mes_bench`` its
#: ``__init__``). A unit may import only units of lower layers (and itself): never one of its
#: own layer, never one above.
STACK = [
    ("mes_bench",),                                      # the version
    ("errors", "fileio", "progress", "provenance"),      # plumbing
    ("energy",),                                         # the energy model, closed forms, engines
    ("paths",),                                          # segment planners
    ("instance", "tours"),                               # the instance format; the heading rule
    ("generate", "partition", "importers"),              # random instances, groups, other formats
    ("routes",),                                         # the route oracle
    ("actions",),                                        # action tables
    ("problem",),                                        # what a solver sees
    ("families",),                                       # instance families (on generate; budgets priced)
    ("game",),                                           # utilities, games, equilibria
    ("solving",),                                        # the solver contract and shared loops
    ("solvers",),                                        # the plug-ins
    ("registry",),                                       # the table of solvers
    ("testing", "results"),                              # the conformance kit; the results table
    ("verify",),                                         # plans made elsewhere, checked
    ("bench",),                                          # runs
    ("library",),                                        # the benchmark library and its references
    ("plotting",),                                       # figures
    ("report",),                                         # reports
    ("studies",),                                        # the reproduction, the scale study
    ("cli",),
    ("__main__",),
]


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


def _unit(module: str) -> str:
    parts = module.split(".")
    return "mes_bench" if len(parts) == 1 else parts[1]


def test_the_stack_names_every_unit_once():
    units = [u for layer in STACK for u in layer]
    assert len(units) == len(set(units))
    assert {_unit(m) for m in _modules()} == set(units)


def test_every_import_points_down_the_stack():
    level = {u: k for k, layer in enumerate(STACK) for u in layer}
    bad = sorted({(a, b) for a, b in _graph().edges
                  if _unit(a) != _unit(b) and level[_unit(b)] >= level[_unit(a)]})
    assert not bad, "imports that do not point down the stack (importer, imported): " + ", ".join(
        f"{a} -> {b}" for a, b in bad[:10])


def test_the_stack_test_sees_an_upward_import(tmp_path):
    # the check itself: an import from bench into report is found (the layer rule would fail)
    level = {u: k for k, layer in enumerate(STACK) for u in layer}
    assert level["report"] > level["bench"] and level["bench"] > level["solvers"] > level["solving"]
    fake = tmp_path / "fake.py"
    fake.write_text("def f():\n    from mes_bench.report.run import write_report\n", encoding="utf-8")
    found = _imports(fake, "mes_bench.bench.fake", set(_modules()))
    assert "mes_bench.report.run" in found


def _private_core_members() -> set[str]:
    """Private names the core defines: methods, functions and attributes set on ``self``."""
    names = set()
    for path in (REPO / "mes_bench").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names.add(node.name)
            elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "self":
                names.add(node.attr)
    return {n for n in names if n.startswith("_") and not n.startswith("__")}


def test_no_plugin_reads_a_private_member_of_the_core():
    private = _private_core_members()
    assert "_tour_energies" in private and "_bound" in private  # the scan sees the core's privates
    bad = []
    for path in sorted((REPO / "solvers").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (isinstance(node, ast.Attribute) and node.attr in private
                    and not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"))):
                bad.append(f"{path.name}:{node.lineno}: {ast.unparse(node)}")
    assert not bad, f"plug-ins read private members of the core: {bad[:10]}"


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
    on_disk |= {".".join(["mes_bench", *p.parent.relative_to(REPO).parts]) for p in (REPO / "solvers").rglob("*/__init__.py")}
    assert listed == on_disk, f"missing from pyproject: {sorted(on_disk - listed)}; not on disk: {sorted(listed - on_disk)}"
    assert config["tool"]["setuptools"]["package-dir"]["mes_bench.solvers"] == "solvers"
