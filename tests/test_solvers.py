"""Conformance suite over every registered solver, and exactness checks of the exact ones."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from mes_bench.solving.contract import Budget, Solution
from mes_bench.registry import get_solver, solver_class, solver_names
from tests.helpers import make_problem

ALL = solver_names()
PLAN_KINDS = ("exact", "heuristic", "learner")


@pytest.fixture(scope="module")
def small():
    return make_problem(3, 5, 2, seed=11)


@pytest.fixture(scope="module")
def medium():
    return make_problem(6, 10, 3, seed=5)


def test_registry_lists_the_foundation_solvers():
    assert {"milp", "milp-full", "brute-force", "lp-bound", "greedy"} <= set(ALL)
    assert solver_class("milp").kind == solver_class("milp-full").kind == "exact"
    assert solver_class("lp-bound").kind == "bound"
    with pytest.raises(KeyError, match="registered"):
        get_solver("no-such-solver")
    with pytest.raises(ValueError, match="unknown option"):
        get_solver("milp", bogus=1)


@pytest.mark.parametrize("name", ALL)
def test_solution_is_consistent_with_the_table(name, small):
    sol = get_solver(name).solve(small, seed=0, budget=Budget(time_limit_s=30))
    assert isinstance(sol, Solution) and sol.solver == name and sol.kind == solver_class(name).kind
    if sol.actions is None:
        assert sol.kind == "bound" or sol.status in ("skipped", "no_solution", "infeasible")
        assert math.isnan(sol.energy_j) and not sol.acceptable
        return
    a = sol.actions
    assert a.shape == (small.n_robots,) and a.min() >= 0 and a.max() < small.n_actions
    expected = sum(small.energy_j[r, a[r]] for r in range(small.n_robots))
    assert sol.energy_j == pytest.approx(expected, rel=1e-12)
    visits = np.zeros(small.n_sensors, int)
    for r in range(small.n_robots):
        for s in small.table.sequence(a[r]):
            visits[s] += 1
    assert sol.acceptable == bool(np.all(visits == 1))


@pytest.mark.parametrize("name", ALL)
def test_same_seed_same_answer(name, medium):
    s1 = get_solver(name).solve(medium, seed=3, budget=Budget(time_limit_s=30))
    s2 = get_solver(name).solve(medium, seed=3, budget=Budget(time_limit_s=30))
    assert s1.status == s2.status
    if s1.actions is None:
        assert s2.actions is None
    else:
        np.testing.assert_array_equal(s1.actions, s2.actions)
    if s1.lower_bound_j is not None:
        assert s1.lower_bound_j == pytest.approx(s2.lower_bound_j, rel=1e-9)


@pytest.mark.parametrize("name", ALL)
def test_time_budget_is_respected(name):
    problem = make_problem(8, 12, 3, seed=2)
    limit = 0.5
    t0 = time.perf_counter()
    sol = get_solver(name).solve(problem, seed=0, budget=Budget(time_limit_s=limit))
    wall = time.perf_counter() - t0
    assert wall <= limit + 1.0, f"{name} took {wall:.2f} s on a {limit} s budget"
    if sol.status == "optimal" and sol.kind == "exact":
        assert sol.acceptable


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("shape", [(1, 3, 3), (2, 1, 1), (1, 1, 1)])
def test_one_robot_and_one_sensor_instances(name, shape):
    problem = make_problem(*shape, seed=1)
    sol = get_solver(name).solve(problem, seed=0, budget=Budget(time_limit_s=30))
    if sol.kind == "exact":
        assert sol.status == "optimal" and sol.acceptable
    if sol.kind == "heuristic":
        assert sol.acceptable
    if sol.kind == "bound":
        assert sol.lower_bound_j is not None and sol.lower_bound_j > 0


@pytest.mark.parametrize("seed", range(20))
def test_milp_equals_brute_force_on_small_instances(seed):
    rng = np.random.default_rng(1000 + seed)
    n = int(rng.integers(2, 4))
    m = int(rng.integers(2, 6))
    k = int(rng.integers(max(1, -(-m // n)), min(m, 3) + 1))
    problem = make_problem(n, m, k, seed=seed)
    brute = get_solver("brute-force").solve(problem, seed=0, budget=Budget())
    assert brute.status == "optimal", brute.info
    for name in ("milp", "milp-full"):
        milp = get_solver(name).solve(problem, seed=0, budget=Budget(time_limit_s=60))
        assert milp.status == "optimal" and milp.acceptable
        assert milp.energy_j == pytest.approx(brute.energy_j, rel=1e-9)
        assert milp.lower_bound_j == pytest.approx(brute.energy_j, rel=1e-6)
    lp = get_solver("lp-bound").solve(problem, seed=0, budget=Budget())
    assert lp.lower_bound_j <= brute.energy_j * (1 + 1e-9)
    # brute force's optimum is below every acceptable joint action we can sample
    for _ in range(200):
        a = rng.integers(problem.n_actions, size=n)
        if problem.is_acceptable(a):
            assert problem.team_energy(a) >= brute.energy_j - 1e-9


@pytest.mark.parametrize("seed", range(4))
def test_lp_bound_below_milp_at_scale(seed):
    problem = make_problem(8, 12, 3, seed=seed)
    milp = get_solver("milp").solve(problem, seed=0, budget=Budget(time_limit_s=60))
    lp = get_solver("lp-bound").solve(problem, seed=0, budget=Budget(time_limit_s=60))
    assert milp.status == "optimal" and lp.status == "optimal"
    assert lp.lower_bound_j <= milp.energy_j * (1 + 1e-9)
    assert isinstance(lp.info["integral"], bool)
    full = get_solver("milp-full").solve(problem, seed=0, budget=Budget(time_limit_s=60))
    assert full.energy_j == pytest.approx(milp.energy_j, rel=1e-9)


def test_brute_force_refuses_large_joint_spaces():
    problem = make_problem(4, 8, 3, seed=0)
    sol = get_solver("brute-force", max_joint=1000).solve(problem, seed=0, budget=Budget())
    assert sol.status == "skipped" and "exceeds max_joint" in sol.info["reason"]


def test_greedy_is_acceptable_and_not_below_the_optimum(medium):
    g = get_solver("greedy").solve(medium, seed=0, budget=Budget())
    m = get_solver("milp").solve(medium, seed=0, budget=Budget(time_limit_s=60))
    assert g.acceptable and g.energy_j >= m.energy_j * (1 - 1e-12)


def test_milp_never_reports_a_zero_vector_as_a_plan():
    """A time limit that fires before an incumbent must give no_solution, not a plan."""
    from mes_bench.solvers._setpart import build_data

    problem = make_problem(3, 4, 2, seed=0)
    data = build_data(problem, prune=True)
    assert data.decode(np.zeros(len(data.cost))) is None
    assert data.decode(None) is None
    big = make_problem(10, 20, 3, seed=1)
    sol = get_solver("milp-full").solve(big, seed=0, budget=Budget(time_limit_s=0.01))
    assert sol.status in ("no_solution", "time_limit", "optimal")
    if sol.status == "no_solution":
        assert sol.actions is None and math.isnan(sol.energy_j)
    else:
        assert sol.acceptable


def test_milp_guard_with_a_simulated_user_limit(monkeypatch):
    """cvxpy's user_limit with an all-zero x and no HiGHS incumbent is reported as no_solution."""
    import cvxpy as cp

    import mes_bench.solvers._setpart as setpart

    problem = make_problem(3, 4, 2, seed=0)

    def fake_solve(self, *args, **kwargs):
        for v in self.variables():
            v.value = np.zeros(v.shape)
        self._status = cp.USER_LIMIT
        return 0.0

    monkeypatch.setattr(cp.Problem, "solve", fake_solve)
    monkeypatch.setattr(setpart, "highs_info", lambda prob: {"primal_solution_status": 0})
    sol = get_solver("milp").solve(problem, seed=0, budget=Budget(time_limit_s=1))
    assert sol.status == "no_solution" and sol.actions is None and math.isnan(sol.energy_j)
    assert "without a feasible plan" in sol.info["reason"]
    # even if HiGHS claimed an incumbent, a constraint-violating vector is not a plan
    monkeypatch.setattr(setpart, "highs_info", lambda prob: {"primal_solution_status": 2})
    sol = get_solver("milp").solve(problem, seed=0, budget=Budget(time_limit_s=1))
    assert sol.status == "no_solution" and sol.actions is None
