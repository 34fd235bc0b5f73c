"""The learners on small potential games: equilibria, optimum rates, determinism, traces."""

from __future__ import annotations

import numpy as np
import pytest

from mes_bench.game.analysis import pure_nash_equilibria
from mes_bench.solving.contract import Budget
from mes_bench.game import Game
from mes_bench.registry import get_solver, solver_class, solver_names, solver_spec
from mes_bench.problem import sensor_cost_scale
from tests.helpers import make_problem

#: Table-only problems here; ``coalition-rr`` needs the route oracle's bounds (tests/solvers/test_ruin.py).
LEARNERS = [n for n in solver_names("learner") + solver_names("local-search")
            if solver_spec(n).defaults.get("presolve") != "ruin"]
#: Learners whose theory promises convergence to a pure Nash equilibrium in potential games
#: (Marden et al. 2009 for JSFP with inertia; Monderer and Shapley 1996 for FP; log-linear
#: freezes at a potential maximiser as the temperature falls).
PROMISE_NE = [n for n in LEARNERS if getattr(solver_class(n), "stop_at_equilibrium", False)]
SHAPES = [(3, 4, 2), (3, 4, 3), (3, 5, 2), (2, 4, 3), (4, 5, 2)]


@pytest.fixture(scope="module")
def small_games():
    out = []
    for k, shape in enumerate(SHAPES):
        for s in range(2):
            problem = make_problem(*shape, seed=40 + 10 * k + s)
            opt = get_solver("milp").solve(problem, seed=0, budget=Budget(time_limit_s=30)).energy_j
            out.append((problem, opt))
    return out


def test_the_promise_list_is_what_we_think():
    assert {"jsfp-marden", "jsfp-marden-fading", "fictitious-play", "log-linear"} <= set(PROMISE_NE)
    assert "best-response" not in PROMISE_NE and "jsfp-inertia" not in PROMISE_NE


@pytest.mark.slow
@pytest.mark.parametrize("name", PROMISE_NE)
def test_learners_that_promise_it_reach_an_enumerated_pure_equilibrium(name, small_games):
    """The final joint action is one of the pure NE found by enumerating the joint space."""
    converged = 0
    for problem, _ in small_games:
        sol = get_solver(name).solve(problem, seed=1, budget=Budget(time_limit_s=30))
        learner = get_solver(name)
        penalty = learner.penalty_at(learner.options["max_iter"], sensor_cost_scale(problem),
                                     learner.options["max_iter"])
        ne = {tuple(r) for r in pure_nash_equilibria(Game(problem, learner.options["utility"], penalty))}
        if sol.status == "converged":
            converged += 1
            assert tuple(sol.actions) in ne
            assert sol.info["nash"]
    assert converged >= len(small_games) - 1  # at most one run may exhaust max_iter


@pytest.mark.slow
@pytest.mark.parametrize("name", ["jsfp-marden", "log-linear"])
def test_marginal_learners_reach_the_milp_optimum_on_most_small_instances(name, small_games):
    """With 10 restarts: at least half the runs end at the optimum.

    Measured on these 10 instances x 2 seeds (``scripts/tune_learners.py``,
    ``docs/learner-tuning.md``): jsfp-marden 65%, log-linear 55%; single runs 15-25%. The
    pure Nash equilibria they stop at include every well-ordered partition, so one run
    often stops above the optimum; restarts are the remedy.
    """
    hits, runs = 0, 0
    for problem, opt in small_games:
        for seed in range(2):
            sol = get_solver(name, restarts=10).solve(problem, seed=seed, budget=Budget(time_limit_s=30))
            runs += 1
            hits += bool(sol.acceptable and sol.energy_j <= opt * (1 + 1e-9))
    assert hits / runs >= 0.5, f"{name}: optimum in {hits}/{runs} runs"


@pytest.mark.parametrize("name", LEARNERS)
def test_same_seed_same_trace(name):
    problem = make_problem(4, 7, 2, seed=3)
    a = get_solver(name).solve(problem, seed=9, budget=Budget(time_limit_s=30))
    b = get_solver(name).solve(problem, seed=9, budget=Budget(time_limit_s=30))
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.trace_energy, b.trace_energy)
    np.testing.assert_array_equal(a.trace_acceptable, b.trace_acceptable)
    assert a.iterations == b.iterations and a.converged_at == b.converged_at


@pytest.mark.parametrize("name", LEARNERS)
def test_trace_describes_the_run(name):
    problem = make_problem(4, 7, 2, seed=5)
    sol = get_solver(name).solve(problem, seed=2, budget=Budget(time_limit_s=30))
    assert len(sol.trace_energy) == len(sol.trace_acceptable) == sol.iterations
    assert 0 <= sol.converged_at <= sol.iterations
    if sol.iterations:
        assert sol.trace_energy[-1] == pytest.approx(sol.energy_j, rel=1e-12)
        assert bool(sol.trace_acceptable[-1]) == sol.acceptable
    assert sol.status in ("converged", "max_iter", "time_limit")


@pytest.mark.parametrize("utility", ["paper", "paper-gated", "marginal"])
def test_every_utility_runs_for_every_game_learner(utility):
    problem = make_problem(3, 4, 2, seed=8)
    for name in LEARNERS:
        if "utility" not in get_solver(name).options:
            continue
        sol = get_solver(name, utility=utility).solve(problem, seed=0, budget=Budget(time_limit_s=30))
        assert sol.info["utility"] == utility and sol.actions.shape == (3,)


def test_coalition_moves_end_pair_stable():
    """No pair of robots can re-split its sensors more cheaply (brute force over pairs)."""
    from itertools import combinations

    problem = make_problem(5, 9, 3, seed=4)
    sol = get_solver("coalition-br").solve(problem, seed=0, budget=Budget())
    pr = problem.pruned
    key = {tuple(int(s) for s in row if s >= 0): k for k, row in enumerate(pr.set_seqs)}
    sets = [sorted(problem.table.sequence(int(a))) for a in sol.actions]
    K = problem.table.m_max
    for i, j in combinations(range(problem.n_robots), 2):
        pool = sets[i] + sets[j]
        now = pr.energy_j[i, key[tuple(sets[i])]] + pr.energy_j[j, key[tuple(sets[j])]]
        for r in range(len(pool) + 1):
            for A in combinations(sorted(pool), r):
                B = tuple(sorted(set(pool) - set(A)))
                if len(A) <= K and len(B) <= K:
                    assert pr.energy_j[i, key[A]] + pr.energy_j[j, key[B]] >= now - 1e-9 * now


def test_bad_learner_options():
    with pytest.raises(ValueError, match="utility"):
        get_solver("jsfp-marden", utility="nope")
    with pytest.raises(ValueError, match="alpha"):
        get_solver("jsfp-marden", alpha=1.0)
    with pytest.raises(ValueError, match="restarts"):
        get_solver("fictitious-play", restarts=0)
