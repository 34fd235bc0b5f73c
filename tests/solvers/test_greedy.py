"""``greedy``: cheapest insertion through the table and through the oracle, against a slow reference."""

from __future__ import annotations

import math

import pytest

from mes_bench.registry import get_solver
from mes_bench.solving.contract import Budget
from mes_bench.testing import small_problem

SHAPES = [((3, 6, 3), 1), ((4, 8, 3), 2), ((5, 9, 2), 3), ((2, 5, 3), 4)]


def slow_greedy(oracle, N, M, K):
    """Reference: every robot, sensor and position tried in that order, each tour priced alone."""
    seqs = [[] for _ in range(N)]
    left = set(range(M))
    while left:
        best = (math.inf, -1, -1, -1)
        for r in range(N):
            if len(seqs[r]) >= K:
                continue
            base = oracle.tour_energy(r, seqs[r])
            for s in sorted(left):
                for pos in range(len(seqs[r]) + 1):
                    delta = oracle.tour_energy(r, seqs[r][:pos] + [s] + seqs[r][pos:]) - base
                    if delta < best[0]:
                        best = (delta, r, s, pos)
        _, r, s, pos = best
        seqs[r].insert(pos, s)
        left.discard(s)
    return [tuple(t) for t in seqs]


@pytest.mark.parametrize("shape, seed", SHAPES)
def test_table_oracle_and_reference_agree(shape, seed):
    with_table = small_problem(*shape, seed)
    without = small_problem(*shape, seed, table=False)
    a = get_solver("greedy").solve(with_table, seed=0, budget=Budget())
    b = get_solver("greedy").solve(without, seed=0, budget=Budget())
    assert (a.info["actions"], b.info["actions"]) == ("table", "oracle")
    assert a.status == b.status == "done" and a.acceptable and b.acceptable
    assert a.tours == b.tours == slow_greedy(without.oracle, *shape)
    assert a.energy_j == b.energy_j
    assert a.iterations == shape[1]


@pytest.mark.slow
def test_oracle_mode_plans_only_insertions_that_could_win():
    """Lazy pricing: on 60 spread sensors, the oracle plans fewer segments than the eager first
    round alone would (every robot's single-sensor tours: ``2 N M`` segments), and the plan is
    still the reference's."""
    N, M, K = 20, 60, 3
    problem = small_problem(N, M, K, seed=5, table=False)
    sol = get_solver("greedy").solve(problem, seed=0, budget=Budget())
    planned = problem.oracle.stats()["segments_planned"]
    assert sol.acceptable and planned < 2 * N * M
    assert sol.tours == slow_greedy(problem.oracle, N, M, K)


def test_forced_table_mode_without_a_table_is_skipped():
    problem = small_problem(2, 4, 2, seed=0, table=False)
    sol = get_solver("greedy", actions="table").solve(problem, seed=0, budget=Budget())
    assert sol.status == "skipped" and "needs the action table" in sol.info["reason"]


def test_bad_actions_option_raises():
    with pytest.raises(ValueError, match="actions"):
        get_solver("greedy", actions="tables")


def test_the_clock_is_checked_every_step():
    """A budget already spent: no insertion is made, status time_limit, the plan is not acceptable."""
    problem = small_problem(3, 6, 3, seed=1, table=False)
    sol = get_solver("greedy").solve(problem, seed=0, budget=Budget(time_limit_s=1e-9))
    assert sol.status == "time_limit" and not sol.acceptable
    assert sol.iterations < 6
