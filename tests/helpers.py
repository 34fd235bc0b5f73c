"""Helpers shared by the tests: paths and small random problems."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mes_bench.actions import build_action_table
from mes_bench.generate import generate_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "instances" / "paper"


def make_instance(n_robots: int, n_sensors: int, m_max: int, seed: int, **kw):
    return generate_instance(n_robots, n_sensors, m_max, seed, **kw)


def make_problem(n_robots: int, n_sensors: int, m_max: int, seed: int, planner: str = "turn-line") -> Problem:
    inst = make_instance(n_robots, n_sensors, m_max, seed)
    table = build_action_table(inst, make_planner(planner, inst), use_cache=False)
    return Problem(table, inst.name)


class CountingPlanner:
    """A planner wrapper that counts ``batch`` calls and the rows they plan."""

    def __init__(self, inner):
        self.inner, self.calls, self.rows = inner, 0, 0
        self.name = inner.name
        self.energy = inner.energy
        self.length_bound = inner.length_bound

    def cache_key(self):
        return self.inner.cache_key()

    def warmup(self):
        """The planner protocol's warm-up: one throwaway segment, through the counted batch."""
        self.batch(np.array([[0.0, 0.0, 0.0]]), np.array([[1.0, 0.5, 0.3]]))

    def batch(self, starts, goals):
        self.calls += 1
        self.rows += len(starts)
        return self.inner.batch(starts, goals)
