"""History belongs in CHANGELOG.md and the reports: the README and the docstrings hold no dates, no
commit hashes and no session words ("this round", "that afternoon"); docstrings may say "round" of an
algorithm, so for them only dates, hashes and session words other than rounds count."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DATE = re.compile(r"\b20\d\d-\d\d-\d\d\b")
#: a word of 7-40 hex digits with at least one letter and one digit (a commit hash, not a number or a word)
HASH = re.compile(r"(?<![\w-])(?=[0-9a-f]*[a-f])(?=[0-9a-f]*\d)[0-9a-f]{7,40}(?![\w-])")
SESSION = re.compile(r"\b(this|that|last|next) (session|afternoon|morning|evening|machine)\b|\byesterday\b|\btoday\b",
                     re.I)
README_ONLY = re.compile(r"\b(this|last|next) round\b|\bissue \d+\b", re.I)


def _history(text: str, readme: bool) -> list[str]:
    found = [m.group(0) for pat in (DATE, HASH, SESSION) for m in pat.finditer(text)]
    if readme:
        found += [m.group(0) for m in README_ONLY.finditer(text)]
    return found


def _docstrings():
    for p in sorted([*(ROOT / "mes_bench").rglob("*.py"), *(ROOT / "solvers").rglob("*.py")]):
        tree = ast.parse(p.read_text())
        for node in ast.walk(tree):
            if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                doc = ast.get_docstring(node)
                if doc:
                    yield f"{p.relative_to(ROOT)}:{getattr(node, 'name', '<module>')}", doc


def test_the_readme_holds_no_history():
    assert _history((ROOT / "README.md").read_text(), readme=True) == []


def test_no_docstring_holds_history():
    bad = {where: found for where, doc in _docstrings() if (found := _history(doc, readme=False))}
    assert bad == {}


@pytest.mark.parametrize("text", ["measured 2026-12-24", "at commit `5e776bc`", "as this round showed",
                                  "that afternoon's machine", "see issue 12"])
def test_the_check_sees_history(text):
    assert _history(text, readme=True)


@pytest.mark.parametrize("text", ["the last round priced every robot", "1e-6 W", "deadbeef is a word",
                                  "0.5 s", "x86_64", "a 1234567 J sum"])
def test_the_check_leaves_other_words(text):
    assert _history(text, readme=False) == []
