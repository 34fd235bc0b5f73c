"""Exactness checks of the exact solvers and the bound: against brute force and each other."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mes_bench.registry import get_solver
from mes_bench.solving.contract import Budget
from tests.helpers import make_problem


@pytest.fixture(scope="module")
def medium():
    return make_problem(6, 10, 3, seed=5)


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

    def fake_unpack(self, *args, **kwargs):  # what cvxpy leaves after HiGHS' time limit
        for v in self.variables():
            v.value = np.zeros(v.shape)
        self._status = cp.USER_LIMIT

    monkeypatch.setattr(cp.Problem, "unpack_results", fake_unpack)
    monkeypatch.setattr(setpart, "highs_info", lambda prob: {"primal_solution_status": 0})
    sol = get_solver("milp").solve(problem, seed=0, budget=Budget(time_limit_s=1))
    assert sol.status == "no_solution" and sol.actions is None and math.isnan(sol.energy_j)
    assert "without a feasible plan" in sol.info["reason"]
    # even if HiGHS claimed an incumbent, a constraint-violating vector is not a plan
    monkeypatch.setattr(setpart, "highs_info", lambda prob: {"primal_solution_status": 2})
    sol = get_solver("milp").solve(problem, seed=0, budget=Budget(time_limit_s=1))
    assert sol.status == "no_solution" and sol.actions is None


def test_highs_is_handed_the_time_left_after_its_handoff(monkeypatch):
    """HiGHS gets the budget minus building, compiling and the estimated handoff
    (``HANDOFF_SHARE`` of the compile time), and is not started when that leaves nothing."""
    import mes_bench.solvers._setpart as setpart

    problem = make_problem(3, 6, 2, seed=1)
    monkeypatch.setattr(setpart, "HANDOFF_SHARE", 0.0)
    sol = get_solver("milp").solve(problem, seed=0, budget=Budget(time_limit_s=30))
    assert sol.status == "optimal"
    given = sol.info["highs_time_limit_s"]
    assert 30 - sol.build_s - sol.info["compile_s"] - 1e-6 <= given <= 30 - sol.info["compile_s"]
    # a handoff estimated above the whole budget: HiGHS is never started, and no plan is claimed
    monkeypatch.setattr(setpart, "HANDOFF_SHARE", 1e9)
    sol = get_solver("milp").solve(problem, seed=0, budget=Budget(time_limit_s=30))
    assert sol.status == "no_solution" and sol.actions is None
    assert "highs_time_limit_s" not in sol.info
    assert "ran out while the model was built" in sol.info["reason"]
