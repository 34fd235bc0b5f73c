"""``greedy``: cheapest insertion through the table and through the oracle, against a slow reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mes_bench.families import FAMILIES, family_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem
from mes_bench.registry import get_solver
from mes_bench.routes import RouteOracle
from mes_bench.solvers.greedy import PAIR_SLACK, pair_bounds
from mes_bench.solving.contract import Budget
from mes_bench.testing import small_problem

SHAPES = [((3, 6, 3), 1), ((4, 8, 3), 2), ((5, 9, 2), 3), ((2, 5, 3), 4)]


def slow_greedy(oracle, N, M, K, budgets=None):
    """Reference: every robot, sensor and position tried in that order, each tour priced alone; with
    ``budgets`` a tour over its robot's is no insertion (``None``: no insertion is left)."""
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
                    energy = oracle.tour_energy(r, seqs[r][:pos] + [s] + seqs[r][pos:])
                    if budgets is not None and energy > budgets[r]:
                        continue
                    if energy - base < best[0]:
                        best = (energy - base, r, s, pos)
        if best[1] < 0:
            return None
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


@pytest.mark.parametrize("family", FAMILIES)
def test_oracle_mode_follows_the_reference_on_every_family(family):
    """The lazy tiers (pair bounds, segment bounds, planned energies) take the reference's steps on every
    family's shape: one depot, stops at the sensors (mule), battery budgets (budget, mule; there the
    reference may end without a plan too)."""
    inst = family_instance(family, 14, None, 2)
    problem = Problem(None, inst.name, oracle=RouteOracle(inst, make_planner("turn-line", inst)))
    sol = get_solver("greedy").solve(problem, seed=0, budget=Budget())
    want = slow_greedy(problem.oracle, problem.n_robots, problem.n_sensors, problem.m_max,
                       problem.batteries_j if problem.has_budgets else None)
    if want is None:
        assert sol.status == "no_solution"
    else:
        assert sol.status == "done" and sol.tours == want


@pytest.mark.parametrize("family", ["uniform", "depot", "mule"])
def test_pair_bounds_are_below_every_insertion_energy(family):
    """:func:`pair_bounds` of every insertion into a tour is at most the new tour's energy (stops included),
    and is the pair bounds' sum of the new tour, less the slack."""
    inst = family_instance(family, 12, None, 4)
    problem = Problem(None, inst.name, oracle=RouteOracle(inst, make_planner("turn-line", inst)))
    oracle, M, K = problem.oracle, problem.n_sensors, problem.m_max
    into, out, back = oracle.stop_pair_bounds()
    rng = np.random.default_rng(0)
    for r in range(min(3, problem.n_robots)):
        seq = [int(x) for x in rng.choice(M, size=r % K, replace=False)]
        bound = pair_bounds(into, out[r], back[r], seq)
        assert bound.shape == (M, len(seq) + 1)
        for s in sorted(set(range(M)) - set(seq)):
            for pos in range(len(seq) + 1):
                tour = seq[:pos] + [s] + seq[pos:]
                whole = out[r, tour[0]] + back[r, tour[-1]] + sum(into[a, b] for a, b in zip(tour, tour[1:]))
                assert bound[s, pos] <= oracle.tour_energy(r, tour)
                assert bound[s, pos] == pytest.approx(whole * (1 - PAIR_SLACK), rel=1e-12)


def test_the_clock_is_checked_while_a_step_settles(monkeypatch):
    """A clock that runs out after the first pricing of every robot and the first step's check: the step's
    settling stops before any insertion (at 1,000 sensors one settling prices hundreds of thousands of
    candidates)."""
    from mes_bench.solving import stop

    problem = small_problem(4, 10, 3, seed=2, table=False)
    calls = []

    def expired(self):
        calls.append(1)
        return len(calls) > problem.n_robots + 1

    monkeypatch.setattr(stop.Deadline, "expired", expired)
    sol = get_solver("greedy").solve(problem, seed=0, budget=Budget(time_limit_s=60))
    assert sol.status == "time_limit" and sol.iterations == 0 and not sol.acceptable
