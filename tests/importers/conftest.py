"""Paths of the hand-written fixture files and a CLI runner."""

from __future__ import annotations

from pathlib import Path

import pytest

from mes_bench.cli import main

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
CORDEAU = FIXTURES / "cordeau"
VRPLIB = FIXTURES / "vrplib"


def run_cli(*args) -> int:
    return main([str(a) for a in args])


@pytest.fixture
def cli():
    return run_cli
