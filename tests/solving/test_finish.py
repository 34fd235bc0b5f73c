"""The learners' ``finish`` (mes_bench.solving.learner): an unacceptable end is finished by better replies.

Without it, simultaneous best response locks into a two-cycle on small random instances (robots
grab the same free sensors, then all drop them), and the memory-based learners can stop at an
unacceptable pure equilibrium (a free sensor that every robot with spare capacity finds dearer
than the penalty). The cases below are such ends, found with ``finish="none"``; the default
finish must turn each into a plan that visits every sensor once, the same in table and oracle mode.
"""

from __future__ import annotations

import numpy as np
import pytest

from mes_bench.problem import Problem
from mes_bench.registry import get_solver
from mes_bench.solving.contract import Budget
from mes_bench.testing import small_problem

#: (learner, shape (robots, sensors, m_max, instance seed), learner seed): unacceptable with finish="none"
CASES = [
    ("best-response", (4, 7, 2, 0), 0),    # a two-cycle until max_iter
    ("best-response", (5, 10, 2, 3), 1),
    ("jsfp-inertia", (5, 9, 2, 1), 1),     # an unacceptable equilibrium: the penalty is raised
    ("geometric-fp-0.3", (5, 9, 2, 2), 0),
    ("geometric-fp-0.1", (5, 9, 2, 2), 1),
]


@pytest.fixture(scope="module")
def problems():
    return {shape: small_problem(*shape) for _, shape, _ in CASES}


@pytest.mark.parametrize("name,shape,seed", CASES)
def test_the_finish_makes_an_unacceptable_end_acceptable(problems, name, shape, seed):
    problem = problems[shape]
    budget = Budget(time_limit_s=30)
    bare = get_solver(name, finish="none").solve(problem, seed=seed, budget=budget)
    assert not bare.acceptable  # the case is what it claims to be
    assert bare.info["finish_rounds"] == 0
    sol = get_solver(name).solve(problem, seed=seed, budget=budget)
    assert sol.acceptable
    assert sol.info["finish_rounds"] >= 1 and sol.info["finish_moves"] >= sol.info["finish_rounds"]
    # the learning phase is the same run; the finish rounds are extra iterations of the trace
    assert sol.iterations == bare.iterations + sol.info["finish_rounds"]
    np.testing.assert_array_equal(sol.trace_energy[: bare.iterations], bare.trace_energy)
    assert len(sol.trace_energy) == sol.iterations and sol.trace_energy[-1] == pytest.approx(sol.energy_j)
    assert bool(sol.trace_acceptable[-1])
    # oracle mode finishes the same way
    oracle = get_solver(name, actions="oracle").solve(Problem(None, problem.name, oracle=problem.oracle),
                                                      seed=seed, budget=budget)
    assert oracle.info["actions"] == "oracle" and oracle.acceptable
    assert oracle.energy_j == pytest.approx(sol.energy_j, rel=1e-9)
    assert oracle.info["finish_rounds"] == sol.info["finish_rounds"]


def test_a_two_cycle_is_finished_at_an_equilibrium_without_raising_the_penalty(problems):
    problem = problems[(4, 7, 2, 0)]
    sol = get_solver("best-response").solve(problem, seed=0, budget=Budget(time_limit_s=30))
    assert sol.acceptable and sol.info["finish_penalty_raises"] == 0
    assert sol.info["nash"] is True  # better replies end at a pure equilibrium of the final game


def test_an_unacceptable_equilibrium_needs_a_larger_penalty(problems):
    problem = problems[(5, 9, 2, 1)]
    bare = get_solver("jsfp-inertia", finish="none").solve(problem, seed=1, budget=Budget(time_limit_s=30))
    assert bare.info["nash"] is True and not bare.acceptable  # stuck: no single robot gains by covering
    sol = get_solver("jsfp-inertia").solve(problem, seed=1, budget=Budget(time_limit_s=30))
    assert sol.acceptable and sol.info["finish_penalty_raises"] >= 1
    assert sol.info["finish_penalty_j"] == pytest.approx(
        sol.info["penalty_final_j"] * 2.0 ** sol.info["finish_penalty_raises"])


def test_an_acceptable_end_is_left_alone():
    problem = small_problem(4, 7, 2, 1)
    for name in ("fictitious-play", "jsfp-marden"):
        bare = get_solver(name, finish="none").solve(problem, seed=0, budget=Budget(time_limit_s=30))
        sol = get_solver(name).solve(problem, seed=0, budget=Budget(time_limit_s=30))
        if bare.acceptable:
            assert sol.info["finish_rounds"] == 0
            np.testing.assert_array_equal(sol.actions, bare.actions)


def test_the_finish_is_only_for_the_marginal_utility(problems):
    problem = problems[(4, 7, 2, 0)]
    for utility in ("paper", "paper-gated"):
        bare = get_solver("best-response", utility=utility, finish="none").solve(problem, seed=0,
                                                                                 budget=Budget(time_limit_s=30))
        sol = get_solver("best-response", utility=utility).solve(problem, seed=0, budget=Budget(time_limit_s=30))
        np.testing.assert_array_equal(sol.actions, bare.actions)
        assert sol.info["finish_rounds"] == 0


def test_bad_finish_is_refused():
    with pytest.raises(ValueError, match="finish must be one of"):
        get_solver("best-response", finish="repair")


@pytest.mark.slow
def test_the_finish_has_time_left_under_a_time_limit():
    """The learning phase stops by the clock at 80% of the limit, and the finish uses the rest.

    A cold oracle at 8 x 24 (``m_max`` 4) with the iteration cap out of reach: best response cycles
    until the clock stops it; without the finish the plan is not acceptable.
    """
    def solve(**options):
        problem = small_problem(8, 24, 4, seed=3, table=False)
        return get_solver("best-response", **options).solve(problem, seed=0,
                                                            budget=Budget(time_limit_s=1.0, max_iter=10 ** 7))

    bare = solve(finish="none")
    assert bare.status == "time_limit" and not bare.acceptable
    sol = solve()
    assert sol.acceptable and sol.info["finish_rounds"] >= 1
    assert sol.solve_s + sol.build_s < 1.0 + 1.0  # the limit, and the iteration under way at it
