"""The solver contract: Budget validation and make_solution (energy and acceptability from the table)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from mes_bench.actions import ActionTable
from mes_bench.problem import Problem
from mes_bench.solving.contract import KINDS, STATUSES, Budget, Solution, Stopwatch, make_solution

#: Two robots, two sensors, m_max 1: actions (), (s0), (s1); energies chosen by hand.
ENERGY = [[0.0, 3.0, 5.0],
          [0.0, 4.0, 1.5]]


@pytest.fixture
def problem() -> Problem:
    seqs = np.array([[-1], [0], [1]], dtype=np.int32)
    table = ActionTable(robot_ids=["r1", "r2"], sensor_ids=["s1", "s2"], m_max=1, seqs=seqs,
                        energy_j=np.array(ENERGY))
    return Problem(table, "two-by-two")


class Fake:
    name, kind = "fake-solver", "heuristic"


def test_budget_accepts_positive_finite_limits_and_none():
    assert Budget() == Budget(None, None)
    b = Budget(time_limit_s=0.5, max_iter=1)
    assert (b.time_limit_s, b.max_iter) == (0.5, 1)
    assert Budget(time_limit_s=1e-6).time_limit_s == 1e-6


@pytest.mark.parametrize("limit", [0, 0.0, -1.0, math.inf, -math.inf, math.nan])
def test_budget_rejects_a_time_limit_that_is_not_positive_and_finite(limit):
    with pytest.raises(ValueError, match="time_limit_s"):
        Budget(time_limit_s=limit)


@pytest.mark.parametrize("max_iter", [0, -3])
def test_budget_rejects_fewer_than_one_iteration(max_iter):
    with pytest.raises(ValueError, match="max_iter"):
        Budget(max_iter=max_iter)


def test_budget_is_immutable():
    b = Budget(1.0, 10)
    with pytest.raises(AttributeError):
        b.time_limit_s = 2.0


@pytest.mark.parametrize("actions, energy, acceptable", [
    ([1, 2], 3.0 + 1.5, True),
    ([2, 1], 5.0 + 4.0, True),
    ([1, 1], 3.0 + 4.0, False),   # s1 twice, s2 never
    ([0, 0], 0.0, False),
    ([0, 2], 1.5, False),
])
def test_make_solution_prices_the_plan_from_the_table(problem, actions, energy, acceptable):
    sol = make_solution(Fake(), problem, "done", np.array(actions, dtype=np.int32), iterations=7)
    assert isinstance(sol, Solution)
    assert (sol.solver, sol.kind, sol.status, sol.iterations) == ("fake-solver", "heuristic", "done", 7)
    assert sol.energy_j == pytest.approx(energy, abs=1e-12)
    assert sol.acceptable is acceptable
    assert sol.has_plan and sol.actions.dtype == np.int64
    np.testing.assert_array_equal(sol.actions, actions)


def test_make_solution_without_a_plan(problem):
    sol = make_solution(Fake(), problem, "no_solution", None, info={"reason": "ran out of time"})
    assert not sol.has_plan and sol.actions is None
    assert math.isnan(sol.energy_j) and sol.acceptable is False
    assert sol.info == {"reason": "ran out of time"}


def test_a_solver_cannot_report_its_own_energy_or_acceptability(problem):
    with pytest.raises(TypeError):
        make_solution(Fake(), problem, "done", [1, 2], energy_j=0.0)
    with pytest.raises(TypeError):
        make_solution(Fake(), problem, "done", [1, 1], acceptable=True)


@pytest.mark.parametrize("status", ["finished", "OPTIMAL", "", "timeout"])
def test_make_solution_rejects_an_unknown_status(problem, status):
    with pytest.raises(ValueError, match="unknown status"):
        make_solution(Fake(), problem, status, [1, 2])


@pytest.mark.parametrize("actions, needle", [
    ([1], "one entry per robot"),
    ([1, 2, 0], "one entry per robot"),
    ([1.0, 2.0], "integers"),
    ([3, 0], "lie in"),
    ([0, -1], "lie in"),
])
def test_make_solution_rejects_bad_joint_actions(problem, actions, needle):
    with pytest.raises(ValueError, match=needle):
        make_solution(Fake(), problem, "done", np.array(actions))


def test_every_status_of_the_table_is_accepted(problem):
    # the statuses documented in the module docstring, typed out independently
    documented = {"optimal", "time_limit", "no_solution", "infeasible", "converged", "max_iter", "done",
                  "skipped", "error"}
    assert set(STATUSES) == documented
    assert set(KINDS) == {"learner", "local-search", "exact", "bound", "heuristic"}
    for status in documented:
        assert make_solution(Fake(), problem, status, None).status == status


def test_stopwatch_measures_wall_time():
    with Stopwatch() as sw:
        time.sleep(0.02)
        mid = sw.elapsed()
    assert 0.02 <= mid <= sw.s
    assert sw.s < 5.0
