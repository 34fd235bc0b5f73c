"""Every module, file and symbol the documentation names exists: a dotted name ``mes_bench.x.y`` imports
and has its attribute, a repository path is a file or folder of the tree, and ``path.py:Name.attr``
names a definition of that file (docs/paper-map.md maps the paper to the code this way)."""

from __future__ import annotations

import ast
import importlib
import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md", ROOT / "instances" / "README.md",
                                                ROOT / "instances" / "lib" / "README.md"]
_PATH = re.compile(r"((?:mes_bench|scripts|tests|benchmarks|solvers|instances|reports|docs)/[\w./-]*[\w/])(?::([\w.]+))?")
_DOTTED = re.compile(r"`(mes_bench(?:\.\w+)+)")


def _resolves(dotted: str) -> bool:
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            spec = importlib.util.find_spec(".".join(parts[:i]))
        except (ImportError, ValueError):
            spec = None
        if spec is None:
            continue
        obj = importlib.import_module(".".join(parts[:i]))
        for name in parts[i:]:
            if not hasattr(obj, name):
                return False
            obj = getattr(obj, name)
        return True
    return False


def _defines(path: Path, symbol: str) -> bool:
    """Whether ``path`` defines ``symbol`` (``Name`` or ``Class.method``) at the top level."""
    tree = ast.parse(path.read_text())
    scope = tree.body
    for name in symbol.split("."):
        found = None
        for node in scope:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and node.name == name:
                found = node
            elif isinstance(node, (ast.Assign, ast.AnnAssign)):
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                if any(isinstance(t, ast.Name) and t.id == name for t in targets):
                    found = node
        if found is None:
            return False
        scope = getattr(found, "body", [])
    return True


def _references():
    for doc in DOCS:
        text = doc.read_text()
        for m in sorted(set(_DOTTED.findall(text))):
            yield pytest.param(doc.relative_to(ROOT).as_posix(), "name", m, None, id=f"{doc.name}:{m}")
        for path, symbol in sorted(set(_PATH.findall(text))):
            if any(c in path for c in "*<>") or path.endswith("/runs") or "/runs/" in path:
                continue  # patterns and generated run folders, not files of the tree
            yield pytest.param(doc.relative_to(ROOT).as_posix(), "path", path, symbol or None,
                               id=f"{doc.name}:{path}" + (f":{symbol}" if symbol else ""))


@pytest.mark.parametrize("doc, kind, ref, symbol", list(_references()))
def test_a_documented_reference_exists(doc, kind, ref, symbol):
    if kind == "name":
        assert _resolves(ref), f"{doc}: `{ref}` does not import"
        return
    path = ROOT / ref
    assert path.exists(), f"{doc}: {ref} is not in the tree"
    if symbol and path.suffix == ".py":
        assert _defines(path, symbol), f"{doc}: {ref} defines no {symbol}"


def test_the_documents_name_references_at_all():
    assert len(list(_references())) > 100
