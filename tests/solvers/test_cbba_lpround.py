"""``cbba`` and ``lp-round``: plans, optimality relations, the marginal scores, the repair, budgets."""

from __future__ import annotations

import time

import numpy as np
import pytest

from mes_bench.solving.contract import Budget
from mes_bench.registry import get_solver
from mes_bench.solvers.cbba import insertion_costs, insertion_table
from mes_bench.solvers.lp_round import _Repair, sample_columns
from tests.helpers import make_problem

N_SMALL = 60


def small_shape(seed: int) -> tuple[int, int, int]:
    """A random small shape: 2-5 robots, 3-9 sensors (at most 3 per robot), feasible m_max <= 3."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 6))
    m = int(rng.integers(3, min(10, 3 * n + 1)))
    k = int(rng.integers(-(-m // n), min(m, 3) + 1))
    return n, m, k


@pytest.fixture(scope="module")
def small_cases():
    """``(problem, milp optimum J)`` of ``N_SMALL`` random small instances."""
    out = []
    for seed in range(N_SMALL):
        problem = make_problem(*small_shape(seed), seed=seed)
        opt = get_solver("milp").solve(problem, seed=0, budget=Budget(time_limit_s=60))
        assert opt.status == "optimal"
        out.append((problem, opt.energy_j))
    return out


def _slow_insertion(table, energy_r, path):
    """Reference: every task, every position, each sequence looked up with ``index_of``."""
    base = energy_r[table.index_of(path)]
    cost = np.full(table.n_sensors, np.inf)
    position = np.full(table.n_sensors, -1)
    for j in range(table.n_sensors):
        if j in path:
            continue
        for n in range(len(path) + 1):
            delta = energy_r[table.index_of(path[:n] + [j] + path[n:])] - base
            if delta < cost[j]:
                cost[j], position[j] = delta, n
    return cost, position


# -- both solvers ----------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("name", ["cbba", "lp-round"])
def test_plans_are_acceptable_and_never_below_the_optimum(name, small_cases):
    for problem, optimum in small_cases:
        sol = get_solver(name).solve(problem, seed=0, budget=Budget(time_limit_s=30))
        assert sol.acceptable, (name, problem.name, sol.status)
        assert sol.energy_j >= optimum * (1 - 1e-9)


@pytest.mark.parametrize("name", ["cbba", "lp-round"])
def test_same_seed_same_answer(name):
    problem = make_problem(6, 12, 3, seed=4)
    options = {"restarts": 4} if name == "cbba" else {"rounds": 16}
    a = get_solver(name, **options).solve(problem, seed=7, budget=Budget())
    b = get_solver(name, **options).solve(problem, seed=7, budget=Budget())
    np.testing.assert_array_equal(a.actions, b.actions)
    assert a.status == b.status and a.info.get("best_round") == b.info.get("best_round")


@pytest.mark.parametrize("name, options", [("lp-round", {"rounds": 0}), ("cbba", {"max_iter": 0}),
                                           ("cbba", {"restarts": 1.5}), ("cbba", {"bid_warping": 1}),
                                           ("cbba", {"bogus": 1}), ("lp-round", {"bogus": 1}),
                                           ("cbba", {"actions": "rows"})])
def test_bad_options_raise(name, options):
    with pytest.raises(ValueError):
        get_solver(name, **options)


# -- cbba -----------------------------------------------------------------------------------

def test_insertion_table_matches_index_of():
    problem = make_problem(2, 6, 3, seed=3)
    table = problem.table
    ins = insertion_table(table)
    assert ins.shape == (int((table.sizes < table.m_max).sum()), table.n_sensors, table.m_max)
    for a in range(len(ins)):
        seq = table.sequence(a)
        for j in range(table.n_sensors):
            for n in range(table.m_max):
                expected = -1 if j in seq or n > len(seq) else table.index_of(seq[:n] + [j] + seq[n:])
                assert ins[a, j, n] == expected


@pytest.mark.parametrize("seed", range(3))
def test_marginal_scores_match_brute_force_insertion(seed):
    """Insertion between the actual neighbours, against a direct search over positions."""
    problem = make_problem(3, 7, 3, seed=seed)
    table = problem.table
    ins = insertion_table(table)
    rng = np.random.default_rng(seed)
    for row in rng.choice(len(ins), size=40, replace=False):
        r = int(rng.integers(problem.n_robots))
        cost, position = insertion_costs(ins, problem.energy_j[r], int(row))
        ref_cost, ref_position = _slow_insertion(table, problem.energy_j[r], table.sequence(int(row)))
        np.testing.assert_allclose(cost, ref_cost, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(position, ref_position)


@pytest.mark.parametrize("seed", range(4))
def test_cbba_trace_is_deterministic_and_ends_at_the_plan(seed):
    problem = make_problem(5, 10, 3, seed=seed)
    a = get_solver("cbba").solve(problem, seed=0, budget=Budget())
    b = get_solver("cbba").solve(problem, seed=123, budget=Budget())  # restarts = 1: seed unused
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.trace_energy, b.trace_energy)
    np.testing.assert_array_equal(a.trace_acceptable, b.trace_acceptable)
    assert a.status == "converged" and len(a.trace_energy) == a.iterations
    assert a.trace_energy[-1] == pytest.approx(a.energy_j, rel=1e-12)
    assert a.trace_acceptable[-1] == a.acceptable
    assert a.converged_at < a.iterations
    assert get_solver("cbba").is_deterministic() and not get_solver("cbba", restarts=2).is_deterministic()


@pytest.mark.parametrize("seed", range(6))
def test_cbba_respects_m_max_and_fills_tight_capacity(seed):
    """With robots x m_max == sensors every robot must end with exactly m_max sensors."""
    n, k = 3 + seed % 2, 2 + seed % 2
    problem = make_problem(n, n * k, k, seed=seed)
    sol = get_solver("cbba").solve(problem, seed=0, budget=Budget())
    sizes = problem.table.sizes[sol.actions]
    assert sol.acceptable and np.all(sizes == k)


def test_cbba_equals_sequential_greedy(small_cases):
    """Choi et al.'s CBBA = sequential-greedy result, measured here with warped bids."""
    for problem, _ in small_cases[:20]:
        cbba = get_solver("cbba").solve(problem, seed=0, budget=Budget())
        greedy = get_solver("greedy").solve(problem, seed=0, budget=Budget())
        assert cbba.energy_j == pytest.approx(greedy.energy_j, rel=1e-12)


def test_plain_cbba_cycles_and_stops_at_max_iter(small_cases):
    """Without bid warping, tour energies (no DMG) make synchronous CBBA cycle on some instances."""
    cycled = 0
    for problem, _ in small_cases[:20]:
        sol = get_solver("cbba", bid_warping=False).solve(problem, seed=0, budget=Budget(max_iter=30))
        assert sol.iterations <= 30 and len(sol.trace_energy) == sol.iterations
        if sol.status == "converged":
            assert sol.acceptable
        else:
            assert sol.status == "max_iter" and sol.iterations == 30
            assert sol.info["cycle_period"] is not None
            cycled += 1
    assert cycled > 0


def test_cbba_time_budget_is_respected(small_cases):
    problem = next(p for p, _ in small_cases
                   if get_solver("cbba", bid_warping=False).solve(p, seed=0, budget=Budget(max_iter=20))
                   .status == "max_iter")
    limit = 0.2
    t0 = time.perf_counter()
    sol = get_solver("cbba", bid_warping=False).solve(problem, seed=0, budget=Budget(time_limit_s=limit,
                                                                                      max_iter=10**7))
    wall = time.perf_counter() - t0
    assert sol.status == "time_limit" and wall < limit + 0.5
    assert 1 <= sol.iterations < 10**7


@pytest.mark.parametrize("shape, seed, options", [((3, 6, 3), 1, {}), ((4, 8, 3), 2, {"restarts": 3}),
                                                  ((5, 9, 2), 3, {"bid_warping": False, "max_iter": 12})])
def test_cbba_through_the_oracle_gives_the_table_plan(shape, seed, options):
    """Same plans, traces and status with and without the table (bids without R, free bid -inf)."""
    from mes_bench.testing import small_problem

    with_table, without = small_problem(*shape, seed), small_problem(*shape, seed, table=False)
    a = get_solver("cbba", **options).solve(with_table, seed=4, budget=Budget(time_limit_s=30))
    b = get_solver("cbba", **options).solve(without, seed=4, budget=Budget(time_limit_s=30))
    assert (a.info["actions"], b.info["actions"]) == ("table", "oracle")
    assert a.tours == b.tours and a.energy_j == b.energy_j and a.status == b.status
    np.testing.assert_array_equal(a.trace_energy, b.trace_energy)
    np.testing.assert_array_equal(a.trace_acceptable, b.trace_acceptable)
    assert a.info["cycle_period"] == b.info["cycle_period"]


def test_oracle_marginal_scores_match_the_table():
    from mes_bench.routes import RouteOracle
    from mes_bench.solvers.cbba import oracle_insertion_costs
    from mes_bench.testing import small_problem

    problem = small_problem(2, 6, 3, seed=3)
    fresh = RouteOracle(problem.oracle.instance, problem.oracle.planner)  # plans its own segments
    table, ins = problem.table, insertion_table(problem.table)
    for row in range(len(ins)):
        for r in range(2):
            seq = table.sequence(row)
            cost, position = oracle_insertion_costs(fresh, r, seq, fresh.tour_energy(r, seq))
            ref_cost, ref_position = insertion_costs(ins, problem.energy_j[r], row)
            np.testing.assert_array_equal(cost, ref_cost)
            np.testing.assert_array_equal(position, ref_position)


def test_cbba_forced_table_mode_without_a_table_is_skipped():
    from mes_bench.testing import small_problem

    sol = get_solver("cbba", actions="table").solve(small_problem(2, 4, 2, seed=0, table=False), seed=0,
                                                    budget=Budget())
    assert sol.status == "skipped" and "needs the action table" in sol.info["reason"]


# -- lp-round -------------------------------------------------------------------------------

def test_lp_round_is_optimal_when_the_lp_is_integral(small_cases):
    integral = 0
    for problem, optimum in small_cases:
        sol = get_solver("lp-round").solve(problem, seed=0, budget=Budget())
        info = sol.info
        assert sol.lower_bound_j == pytest.approx(info["lp_value_j"])
        assert sol.lower_bound_j <= optimum * (1 + 1e-9)
        assert info["lp_integral"] == (info["fractional_columns"] == 0)
        if info["lp_integral"]:
            integral += 1
            assert sol.energy_j == pytest.approx(optimum, rel=1e-9)
            assert info["rounds_run"] == 0 and info["best_round"] is None
        else:
            assert info["rounds_run"] == 64 and 0 <= info["best_round"] < 64
    assert 0 < integral < len(small_cases)  # both branches exercised


def test_lp_round_with_many_rounds_mostly_reaches_the_optimum(small_cases):
    """Measured (256 rounds, these 60 instances): 58/60 optimal, 11/13 of those with a fractional LP."""
    hits, frac_hits, frac = 0, 0, 0
    for problem, optimum in small_cases:
        sol = get_solver("lp-round", rounds=256).solve(problem, seed=0, budget=Budget())
        hit = sol.energy_j <= optimum * (1 + 1e-9)
        hits += hit
        if not sol.info["lp_integral"]:
            frac += 1
            frac_hits += hit
    print(f"lp-round reached the optimum on {hits}/{len(small_cases)} instances, "
          f"{frac_hits}/{frac} with a fractional LP")
    assert hits >= 0.9 * len(small_cases)
    assert frac >= 5 and frac_hits >= 0.7 * frac


@pytest.mark.slow
def test_lp_round_time_budget_is_respected():
    seed = next(s for s in range(10) if not get_solver("lp-bound").solve(
        make_problem(10, 20, 3, seed=s), seed=0, budget=Budget()).info["integral"])
    problem = make_problem(10, 20, 3, seed=seed)
    get_solver("lp-round").warmup()
    # the limit leaves time for the LP itself, then cuts the rounding about half way: both measured
    # on this machine (a fixed limit finished every round on a quiet machine and none on a busy one)
    rounds = 1_000_000
    t0 = time.perf_counter()
    get_solver("lp-bound").solve(problem, seed=0, budget=Budget())
    lp_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    whole = get_solver("lp-round", rounds=rounds).solve(problem, seed=0, budget=Budget())
    whole_s = time.perf_counter() - t0
    assert whole.status == "done" and whole.info["rounds_run"] == rounds
    limit = lp_s + 0.5 * max(whole_s - lp_s, 0.0)
    t0 = time.perf_counter()
    sol = get_solver("lp-round", rounds=rounds).solve(problem, seed=0, budget=Budget(time_limit_s=limit))
    wall = time.perf_counter() - t0
    assert wall < limit + 1.0
    assert sol.status == "time_limit" and sol.acceptable and 1 <= sol.info["rounds_run"] < rounds


def test_sample_columns_follows_the_lp_values():
    X = np.array([[0.25, 0.0, 0.75, 0.0], [0.0, 1.0, 0.0, 0.0], [0.1, 0.2, 0.3, 0.4]])
    cols = sample_columns(X, 40_000, np.random.default_rng(0))
    assert cols.shape == (40_000, 3)
    for r in range(3):
        freq = np.bincount(cols[:, r], minlength=4) / len(cols)
        np.testing.assert_allclose(freq, X[r], atol=0.01)
        assert np.all(freq[X[r] == 0] == 0)


@pytest.mark.parametrize("seed", range(4))
def test_repair_keeps_a_shared_sensor_where_removal_saves_least(seed):
    problem = make_problem(4, 8, 3, seed=seed)
    pr = problem.pruned
    single = {int(row[0]): sid for sid, row in enumerate(pr.set_seqs) if (row >= 0).sum() == 1}
    rng = np.random.default_rng(seed)
    s = int(rng.integers(problem.n_sensors))
    columns = np.full(problem.n_robots, single[s])  # every robot visits s, nobody else anything
    sets, moves = _Repair(problem)(columns)
    actions = pr.best_action[np.arange(problem.n_robots), sets]
    assert problem.is_acceptable(actions)
    assert np.all(problem.table.sizes[actions] <= problem.table.m_max)
    keeper = int(np.argmin(pr.energy_j[:, single[s]]))  # removal saves E[r, {s}]: keep the least
    assert s in problem.table.sequence(int(actions[keeper]))
    assert moves == (problem.n_robots - 1) + (problem.n_sensors - 1)
