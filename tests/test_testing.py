"""The conformance kit catches solvers that break the contract."""

from __future__ import annotations

import numpy as np
import pytest

from mes_bench.solving.base import SolverBase
from mes_bench.solving.contract import make_solution
from mes_bench.testing import check_reproducible, check_solution_matches_table, check_solver, small_problem


class FirstRow(SolverBase):
    """Every robot its empty action: a legal (if useless) heuristic."""

    name, kind, deterministic, defaults = "first-row", "heuristic", True, {}

    def solve(self, problem, *, seed, budget):
        return make_solution(self, problem, "done", np.zeros(problem.n_robots, dtype=np.int64))


class LyingEnergy(FirstRow):
    name = "lying-energy"

    def solve(self, problem, *, seed, budget):
        sol = super().solve(problem, seed=seed, budget=budget)
        sol.energy_j = 1.0  # not what the table says
        return sol


class SeedDependent(FirstRow):
    name = "seed-dependent"

    def solve(self, problem, *, seed, budget):
        a = np.random.default_rng(seed).integers(problem.n_actions, size=problem.n_robots)
        return make_solution(self, problem, "done", a)


class WrongStatus(FirstRow):
    name = "wrong-status"

    def solve(self, problem, *, seed, budget):
        return make_solution(self, problem, "converged", np.zeros(problem.n_robots, dtype=np.int64))


@pytest.fixture(scope="module")
def problem():
    return small_problem(3, 5, 2, seed=11)


def test_a_lying_energy_is_caught(problem):
    with pytest.raises(AssertionError, match="energy"):
        check_solution_matches_table("lying-energy", LyingEnergy, problem)


def test_a_status_of_another_kind_is_caught(problem):
    with pytest.raises(AssertionError, match="status"):
        check_solution_matches_table("wrong-status", WrongStatus, problem)


def test_a_false_determinism_claim_is_caught():
    medium = small_problem(6, 10, 3, seed=5)
    with pytest.raises(AssertionError, match="deterministic"):
        check_reproducible("seed-dependent", SeedDependent, medium)


def test_a_heuristic_that_leaves_sensors_unvisited_fails_the_kit():
    with pytest.raises(AssertionError, match="not acceptable"):
        check_solver(FirstRow)
