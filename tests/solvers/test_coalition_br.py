"""``coalition-br`` with and without the action table: same plans, exact set energies, the pair rule."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from mes_bench.problem import nearest_sets
from mes_bench.registry import get_solver
from mes_bench.solving.contract import Budget
from mes_bench.routes.sets import SetCosts
from mes_bench.solvers.coalition_br import neighbour_pairs
from mes_bench.testing import small_problem

SHAPES = [((3, 6, 3), 1), ((4, 8, 2), 2), ((5, 9, 3), 3)]


@pytest.fixture(scope="module")
def pairs_of_problems():
    """``(with table, without table)`` of each small shape (the same instance)."""
    return [(small_problem(*shape, seed), small_problem(*shape, seed, table=False)) for shape, seed in SHAPES]


@pytest.mark.slow
@pytest.mark.parametrize("presolve", ["none", "bounds", "ruin"])
def test_table_and_oracle_modes_give_the_same_plan(pairs_of_problems, presolve):
    for with_table, without in pairs_of_problems:
        opts = {"restarts": 1, "kicks": 3, "presolve": presolve}  # the same presolve in both modes
        a = get_solver("coalition-br", actions="table", **opts).solve(with_table, seed=5, budget=Budget(time_limit_s=30))
        b = get_solver("coalition-br", actions="oracle", **opts).solve(without, seed=5, budget=Budget(time_limit_s=30))
        assert (a.info["actions"], b.info["actions"]) == ("table", "oracle")
        assert a.tours == b.tours
        assert a.energy_j == b.energy_j
        np.testing.assert_array_equal(a.trace_energy, b.trace_energy)
        assert a.info["nash"] == b.info["nash"]


def test_auto_reads_the_table_only_when_built(pairs_of_problems):
    with_table, without = pairs_of_problems[0]
    assert get_solver("coalition-br").solve(with_table, seed=0, budget=Budget()).info["actions"] == "table"
    assert get_solver("coalition-br").solve(without, seed=0, budget=Budget()).info["actions"] == "oracle"


def test_table_mode_without_a_table_is_skipped_with_a_reason(pairs_of_problems):
    _, without = pairs_of_problems[0]
    solver = get_solver("coalition-br", actions="table")
    assert "needs the action table" in solver.skip(without)
    assert solver.solve(without, seed=0, budget=Budget()).status == "skipped"


@pytest.mark.parametrize("options", [{"actions": "rows"}, {"presolve": "yes"}, {"neighbours": 0},
                                     {"kicks": -1}, {"kick_robots": 1}, {"restarts": 1.5},
                                     {"start": "best"}, {"nearest_kicks": -1}, {"nearest_kicks": 2.5},
                                     {"keep_kicking": "yes"}, {"keep_kicking": True}])
def test_bad_options_raise(options):
    with pytest.raises(ValueError):
        get_solver("coalition-br", **options)


def test_oracle_mode_has_no_sensor_cap():
    """63 sensors (over the table mode's 64-bit sensor sets): a plan visiting each sensor once."""
    problem = small_problem(21, 63, 3, seed=2, table=False)
    sol = get_solver("coalition-br", restarts=1, neighbours=3).solve(problem, seed=0, budget=Budget(time_limit_s=60))
    assert sol.status == "converged" and sol.acceptable
    assert sol.info["actions"] == "oracle" and sol.info["pairs"] < 21 * 20 // 2
    assert sorted(s for t in sol.tours for s in t) == list(range(63))


def test_set_energies_are_the_cheapest_ordering_by_brute_force():
    """SetCosts (bounds, then exact pricing in bound order) = min over every ordering; bounds admissible."""
    problem = small_problem(3, 8, 4, seed=7, table=False)
    oracle = problem.oracle
    sc = SetCosts(oracle)
    rng = np.random.default_rng(0)
    keys = [(int(rng.integers(3)), tuple(sorted(rng.choice(8, size=k, replace=False).tolist())))
            for k in (1, 2, 3, 4, 4, 3)]
    energy = sc.energy(keys)
    lbd = sc.ordering_bound(keys)
    for (r, s), e, lb in zip(keys, energy, lbd):
        perms = np.array(list(itertools.permutations(s)), dtype=np.int64)
        brute = oracle.tour_energies(r, perms)
        assert e == brute.min()
        assert tuple(perms[int(np.argmin(brute))]) == sc.order((r, s))  # first cheapest ordering
        assert lb <= e * (1 + 1e-12)
    # the heading-free pool bound of every subset is below the exact energy of that subset
    pool = np.array([[0, 2, 3, 5, 6]])
    lbp = sc.pool_bounds(pool, np.array([1]))[0]
    for m in range(1, 32):
        sub = tuple(int(pool[0, t]) for t in range(5) if (m >> t) & 1)
        if len(sub) <= 4:
            assert lbp[m] <= sc.energy([(1, sub)])[0] * (1 + 1e-12)
        else:
            assert lbp[m] == np.inf


def test_neighbour_pairs_are_the_k_nearest_homes():
    problem = small_problem(6, 6, 1, seed=3, table=False)
    I, J = neighbour_pairs(problem, 5)
    assert len(I) == 15  # N <= k + 1: every pair
    I, J = neighbour_pairs(problem, 1)
    homes = problem.oracle.instance.robot_poses()[:, :2]
    d = np.linalg.norm(homes[:, None] - homes[None], axis=2) + np.diag(np.full(6, np.inf))
    expect = {tuple(sorted((i, int(np.argmin(d[i]))))) for i in range(6)}
    assert set(zip(I.tolist(), J.tolist())) == expect


def test_oracle_mode_stops_inside_a_cold_pricing_at_its_time_limit():
    """A cold oracle plans segments inside the first pricing of every pair: the clock is checked there."""
    from mes_bench.generate import generate_instance
    from mes_bench.paths import make_planner
    from mes_bench.problem import Problem
    from mes_bench.registry import get_solver
    from mes_bench.routes import RouteOracle
    from mes_bench.solving.contract import Budget

    inst = generate_instance(12, 36, 4, seed=5)

    def solve(budget):
        problem = Problem(None, inst.name, oracle=RouteOracle(inst, make_planner("continuous", inst)))
        return get_solver("coalition-br", actions="oracle", restarts=1).solve(problem, seed=0, budget=budget)

    # pricing the start plan's own tours on a cold oracle takes longer than 0.01 s, so the first
    # round of pair pricing already finds the clock expired and prices no split
    stopped = solve(Budget(time_limit_s=0.01))
    assert stopped.status == "time_limit" and stopped.acceptable
    assert stopped.info["splits_priced"] == 0
    full = solve(Budget(max_iter=1))
    assert full.info["splits_priced"] > 0


def test_the_pair_pricing_bounds_its_pools_in_chunks_and_checks_the_clock_before_each(monkeypatch):
    """The pools' bounds in chunks are the one call's, row for row; an expired clock stops the pricing
    before any chunk, and the plan reached by the bound presolve is kept (no leak past the limit on the
    first pricing of every pair, which at m_max 8 and 200 sensors took 3.2 s in one call)."""
    from mes_bench.solvers.coalition_br import oracle as cbo
    from mes_bench.solvers.coalition_br.common import Stopped
    from mes_bench.solving.stop import Deadline

    problem = small_problem(4, 12, 3, seed=4, table=False)
    pricer = cbo.OraclePricer(problem, SetCosts(problem.oracle))
    rng = np.random.default_rng(2)
    P = np.array([rng.choice(12, size=6, replace=False) for _ in range(7)], dtype=np.int64)
    robots = rng.integers(0, 4, size=7)
    whole = pricer.costs_.pool_bounds(P, robots)
    monkeypatch.setattr(cbo, "POOL_CHUNK_WORK", 2 * (1 << 6) * 36)  # two pools a chunk: four chunks
    calls = []
    real = pricer.costs_.pool_bounds
    monkeypatch.setattr(pricer.costs_, "pool_bounds", lambda *a: calls.append(len(a[0])) or real(*a))
    assert np.array_equal(pricer._pool_bounds(P, robots), whole)
    assert calls == [2, 2, 2, 1]
    pricer.deadline = Deadline(0.0)
    with pytest.raises(Stopped):
        pricer._pool_bounds(P, robots)
    assert calls == [2, 2, 2, 1]
    # through the solve: stopped in the presolve's first pricing, the plan is still whole and priced
    monkeypatch.setattr(cbo.OraclePricer, "_pool_bounds", lambda self, *a: (_ for _ in ()).throw(Stopped))
    sol = get_solver("coalition-br", actions="oracle", presolve="bounds", restarts=0).solve(
        small_problem(4, 12, 3, seed=4, table=False), seed=0, budget=Budget(time_limit_s=30))
    assert sol.status == "time_limit" and sol.acceptable


def test_pool_bounds_are_the_cheapest_ordering_under_the_pair_bounds():
    """The compiled subset DP of ``SetCosts.pool_bounds`` = min over every ordering, summed as it sums.

    Its definition, computed independently: for each subset of each pool, every ordering's
    heading-free tour ``home -> s_1 -> ... -> s_k -> home`` under the oracle's pair bounds, the
    segments added in the DP's order (home leg out, the sensor legs, the home leg back), so the
    minimum is equal bit for bit; ``inf`` beyond ``m_max``, 0 for the empty set. Pools up to the
    largest a pair can pool (``2 m_max``), two robots each.
    """
    problem = small_problem(4, 12, 3, seed=4, table=False)
    sc = SetCosts(problem.oracle)
    p_ss, p_hs = sc.pair_bounds()
    rng = np.random.default_rng(1)
    for p in (1, 3, 6):
        pools = np.array([rng.choice(12, size=p, replace=False) for _ in range(2)], dtype=np.int64)
        robots = np.array([0, 3])
        lbp = sc.pool_bounds(pools, robots)
        assert lbp.shape == (2, 1 << p)
        for b in range(2):
            r = int(robots[b])
            for m in range(1 << p):
                sub = [int(pools[b, t]) for t in range(p) if (m >> t) & 1]
                if not sub:
                    assert lbp[b, m] == 0.0
                    continue
                if len(sub) > 3:
                    assert lbp[b, m] == np.inf
                    continue
                best = np.inf
                for order in itertools.permutations(sub):
                    e = p_hs[r, order[0]]
                    for x, y in zip(order, order[1:]):
                        e = e + p_ss[x, y]
                    best = min(best, e + p_hs[r, order[-1]])
                assert lbp[b, m] == best


def test_nearest_sets_give_each_sensor_to_its_nearest_robot_with_room():
    for shape, seed in SHAPES + [((3, 9, 3), 4), ((6, 4, 2), 5), ((2, 5, 5), 6)]:
        problem = small_problem(*shape, seed, table=False)
        sets = nearest_sets(problem)
        inst = problem.oracle.instance
        homes, xy = inst.robot_poses()[:, :2], inst.sensor_xy()
        d = np.hypot(*(xy[:, None, :] - homes[None, :, :]).transpose(2, 0, 1))
        assert sorted(s for t in sets for s in t) == list(range(problem.n_sensors))
        assert max(len(t) for t in sets) <= problem.m_max
        owner = {s: r for r, t in enumerate(sets) for s in t}
        for s, r in owner.items():  # a nearer robot is full (no room when s was placed)
            nearer = np.flatnonzero(d[s] < d[s, r] - 1e-12)
            assert all(len(sets[q]) == problem.m_max for q in nearer)
    only_table = small_problem(3, 6, 3, 1)
    assert nearest_sets(type(only_table)(only_table.table, "t")) is None


@pytest.mark.parametrize("mode", ["table", "oracle"])
def test_the_nearest_start_is_one_run_more_and_leaves_the_random_restarts_unchanged(pairs_of_problems, mode):
    for with_table, without in pairs_of_problems:
        problem = with_table if mode == "table" else without
        opts = {"restarts": 3, "kicks": 1, "actions": mode}
        rand = get_solver("coalition-br", start="random", **opts).solve(problem, seed=9, budget=Budget(time_limit_s=30))
        near = get_solver("coalition-br", start="nearest", **opts).solve(problem, seed=9, budget=Budget(time_limit_s=30))
        assert (rand.info["restarts_run"], near.info["restarts_run"]) == (3, 4)
        assert near.info["start"] == "nearest" and rand.info["start"] == "random"
        assert near.energy_j <= rand.energy_j + 1e-9  # the same random runs, and one more
        # the nearest run alone (no kicks, nothing random) descends from nearest_sets: never above its energy
        alone = get_solver("coalition-br", start="nearest", restarts=1, kicks=0, nearest_kicks=0, actions=mode)
        one = alone.solve(problem, seed=0, budget=Budget(time_limit_s=30))
        start_energy = sum(problem.oracle.cheapest_order(r, t)[0] for r, t in enumerate(nearest_sets(problem)) if t)
        assert one.energy_j <= start_energy + 1e-9


def test_keep_kicking_changes_nothing_where_the_restarts_fit(pairs_of_problems):
    for with_table, _ in pairs_of_problems:
        auto = get_solver("coalition-br").solve(with_table, seed=3, budget=Budget(time_limit_s=30))
        no = get_solver("coalition-br", keep_kicking="no").solve(with_table, seed=3, budget=Budget(time_limit_s=30))
        assert auto.info["kept_kicking"] is False and no.info["kept_kicking"] is False
        assert auto.tours == no.tours and auto.info["restarts_run"] == no.info["restarts_run"] == 16
        np.testing.assert_array_equal(auto.trace_energy, no.trace_energy)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["table", "oracle"])
def test_keep_kicking_spends_the_clock_on_the_nearest_run_when_restarts_cannot_finish(pairs_of_problems, mode):
    with_table, without = pairs_of_problems[2]
    problem = with_table if mode == "table" else without
    # unlimited time: no projection, the kicks are the option's (and the oracle's memo is warm after it)
    free = get_solver("coalition-br", actions=mode, restarts=2).solve(problem, seed=1, budget=Budget(time_limit_s=None))
    # a million restarts cannot finish in 1 s at any pace: the nearest run kicks until the clock
    opts = {"restarts": 1_000_000, "kicks": 2, "actions": mode}
    auto = get_solver("coalition-br", **opts).solve(problem, seed=1, budget=Budget(time_limit_s=1.0))
    assert auto.info["kept_kicking"] is True
    assert auto.info["restarts_run"] == 1 and auto.info["kicks_run"] > 2
    assert auto.status == "time_limit"
    no = get_solver("coalition-br", keep_kicking="no", **opts).solve(problem, seed=1, budget=Budget(time_limit_s=1.0))
    assert no.info["kept_kicking"] is False and no.info["restarts_run"] > 1
    assert free.info["kept_kicking"] is False and free.info["restarts_run"] == 3


def test_keep_kicking_drops_restarts_that_cannot_finish_for_kicks_on_the_best_plan(pairs_of_problems):
    with_table, _ = pairs_of_problems[2]
    # no nearest run: the projection is made after the first random restart, at its pace
    opts = {"start": "random", "kicks": 1, "actions": "table"}
    auto = get_solver("coalition-br", restarts=1_000_000, **opts).solve(with_table, seed=4, budget=Budget(time_limit_s=1.0))
    assert auto.info["kept_kicking"] is True and auto.info["restarts_run"] == 2  # the restart, then the kicking run
    # the first random run alone (the same generator draws): the kicking run only keeps a cheaper plan
    one = get_solver("coalition-br", restarts=1, keep_kicking="no", **opts).solve(
        with_table, seed=4, budget=Budget(time_limit_s=None))
    assert one.info["kept_kicking"] is False
    assert auto.energy_j <= one.energy_j + 1e-9


@pytest.mark.parametrize("lookup", ["dense", "sorted"])
def test_compiled_table_pricing_is_the_numpy_rule_bit_for_bit(pairs_of_problems, lookup):
    from mes_bench.solvers.coalition_br import TablePricer
    from tests.reference_coalition import price_numpy

    rng = np.random.default_rng(17)
    for with_table, _ in pairs_of_problems:
        pricer = TablePricer(with_table)
        if lookup == "sorted":  # the path of M > 22: binary search over the sorted set masks
            masks = np.flatnonzero(pricer.table >= 0).astype(np.int64)
            ids = pricer.table[masks].astype(np.int64)
            order = np.argsort(masks)
            pricer.table, pricer.sorted, pricer.order = None, masks[order], ids[order]
        N, M, K = with_table.n_robots, with_table.n_sensors, with_table.m_max
        I, J = neighbour_pairs(with_table, 10)
        for _ in range(20):
            owner = rng.permutation(np.repeat(np.arange(N), K))[:M]
            sets = pricer.from_sets([tuple(np.flatnonzero(owner == r)) for r in range(N)])
            cost = pricer.costs(sets, np.arange(N))
            got, want = pricer.price(I, J, sets, cost), price_numpy(pricer, I, J, sets, cost)
            for g, w in zip(got, want):
                np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize("chunk", [1, 2, 64])
def test_compiled_table_descent_across_chunks_and_move_caps_is_the_python_loop(pairs_of_problems, monkeypatch, chunk):
    import mes_bench.solvers.coalition_br.run as cb

    monkeypatch.setattr(cb, "TABLE_CHUNK", chunk)
    for with_table, without in pairs_of_problems:
        for max_iter in (1, 2, 100):
            opts = {"restarts": 2, "kicks": 2, "max_iter": max_iter}
            a = get_solver("coalition-br", actions="table", **opts).solve(with_table, seed=3, budget=Budget(time_limit_s=30))
            b = get_solver("coalition-br", actions="oracle", **opts).solve(without, seed=3, budget=Budget(time_limit_s=30))
            assert a.tours == b.tours and a.status == b.status
            np.testing.assert_array_equal(a.trace_energy, b.trace_energy)
            assert (a.info["moves"], a.converged_at) == (b.info["moves"], b.converged_at)


def test_info_says_which_parameters_were_used_and_where_each_came_from():
    from mes_bench.testing import small_problem

    problem = small_problem(3, 6, 3, seed=2, table=False)
    sol = get_solver("coalition-rr", ruin_t1=0.01).solve(problem, seed=0, budget=Budget(time_limit_s=5))
    params, source = sol.info["parameters"], sol.info["parameters_from"]
    assert params["ruin_t1"] == 0.01 and params["presolve"] == "ruin" and params["ruin_q"] == [5, 15]
    assert source["ruin_t1"] == "given" and source["presolve"] == "given"       # coalition-rr's preset sets it
    assert "scripts/tune_ruin.py" in source["ruin_t0"] and source["kicks"] == "default"
    assert "docs/ruin-removal.md" in source["ruin_q"]                              # tuned, and where
    json.dumps(sol.info)                                                           # it goes into results.csv


def test_the_set_store_is_shared_by_the_solves_of_one_oracle_and_changes_no_plan():
    """The compiled store of set costs lives per route oracle: a second solve on the same oracle asks
    :class:`SetCosts` for fewer sets (the store already holds what the first priced) and returns the
    same plan as a solve on a fresh oracle of the same instance."""
    from mes_bench.solvers.coalition_br.oracle import _STORES

    shared = small_problem(6, 14, 3, seed=3, table=False)
    solver = get_solver("coalition-br", actions="oracle")
    budget = Budget(time_limit_s=60)
    first = solver.solve(shared, seed=0, budget=budget)
    store = _STORES[shared.oracle.set_costs]
    assert store.size > 0 and first.info["set_requests"] > 0  # filled by the first solve
    second = solver.solve(shared, seed=1, budget=budget)
    fresh = solver.solve(small_problem(6, 14, 3, seed=3, table=False), seed=1, budget=budget)
    assert second.tours == fresh.tours and second.energy_j == fresh.energy_j
    assert second.info["set_requests"] < fresh.info["set_requests"]


def test_the_request_quota_changes_the_work_not_the_plan(monkeypatch):
    """A pending pair's first round of requests (REQUEST_QUOTA) sets how many sets are priced, never the plan:
    one split at a time and every candidate at once give the same tours, energy and trace."""
    from mes_bench.solvers.coalition_br import oracle as cbo

    out = {}
    for quota in (1, 1 << 20):
        monkeypatch.setattr(cbo, "REQUEST_QUOTA", quota)
        sol = get_solver("coalition-br", actions="oracle", restarts=2).solve(
            small_problem(6, 14, 3, seed=5, table=False), seed=0, budget=Budget(time_limit_s=60))
        out[quota] = sol
    a, b = out.values()
    assert a.tours == b.tours and a.energy_j == b.energy_j
    np.testing.assert_array_equal(a.trace_energy, b.trace_energy)
    assert a.info["set_requests"] < b.info["set_requests"]


def test_runs_from_the_nearest_start_follow_the_option_the_limit_and_the_restarts():
    """``ruin_runs = "auto"``: up to MAX_RUNS under a limit (each on the time left), one without a limit
    or with random restarts; a given number as given; bad values refused."""
    from mes_bench.solvers.coalition_br import solver as cbs
    from mes_bench.solving.stop import Deadline

    problem = small_problem(4, 12, 3, seed=4, table=False)
    rr = get_solver("coalition-rr")
    assert rr.nearest_runs(problem, Deadline(None)) == 1
    assert rr.nearest_runs(problem, Deadline(0.01)) == rr.nearest_runs(problem, Deadline(1e6)) == cbs.MAX_RUNS
    assert get_solver("coalition-rr", restarts=2).nearest_runs(problem, Deadline(10.0)) == 1
    assert get_solver("coalition-rr", ruin_runs=5).nearest_runs(problem, Deadline(None)) == 5
    assert get_solver("coalition-br").nearest_runs(problem, Deadline(1e6)) == 1  # no ruin stage
    for bad in (0, -1, 1.5, "two", True):
        with pytest.raises(ValueError, match="ruin_runs"):
            get_solver("coalition-rr", ruin_runs=bad)


def test_more_runs_from_the_nearest_start_keep_the_first_and_take_the_best(pairs_of_problems):
    """Where no clock binds, run 0 of several is the one run of ``ruin_runs = 1`` (the same generator),
    so the best of three is never worse; the auto rule's runs end once AGREE in a row re-find the best."""
    for with_table, without in pairs_of_problems:
        for problem in (with_table, without):
            one = get_solver("coalition-rr", ruin_runs=1).solve(problem, seed=3, budget=Budget())
            three = get_solver("coalition-rr", ruin_runs=3).solve(problem, seed=3, budget=Budget())
            assert three.info["nearest_runs"] == 3 and three.info["restarts_run"] == 3
            assert three.energy_j <= one.energy_j * (1 + 1e-12)
    from mes_bench.solvers.coalition_br.solver import AGREE, MAX_RUNS

    tiny = small_problem(2, 3, 2, seed=1, table=False)  # every run finds the optimum: the runs after it agree
    auto = get_solver("coalition-rr").solve(tiny, seed=0, budget=Budget(time_limit_s=60))
    assert auto.info["nearest_runs"] == MAX_RUNS and auto.info["restarts_run"] == AGREE + 1


def test_the_quick_plan_orders_each_set_by_its_least_lower_bound_and_prices_it_as_it_is():
    """A run whose clock ran out before its plan was priced: each set in the order with the least lower
    bound over every ordering (the cheapest order where already known), the same sensors, energies of
    those very tours."""
    from mes_bench.solvers.coalition_br.oracle import OraclePricer

    problem = small_problem(4, 12, 3, seed=4, table=False)
    sets = [tuple(t) for t in nearest_sets(problem)]
    expected = {}  # on a fresh oracle of the same instance, before anything is planned
    fresh = small_problem(4, 12, 3, seed=4, table=False).oracle
    for r, t in enumerate(sets[1:], start=1):
        if t:
            perms = list(itertools.permutations(t))
            lb, _ = fresh.trusted_tour_lower_bounds(np.full(len(perms), r), np.array(perms, dtype=np.int64))
            expected[r] = perms[int(np.argmin(lb))]
    pricer = OraclePricer(problem, SetCosts(problem.oracle))
    pricer.costs_.energy([(0, sets[0])])  # robot 0's cheapest order is known
    tours, energy = pricer.quick_plan(sets)
    assert tours[0] == tuple(pricer.costs_.order((0, sets[0])))
    assert {r: tours[r] for r in expected} == expected
    for r, t in enumerate(sets):
        assert sorted(tours[r]) == sorted(t)
        assert energy[r] == pytest.approx(problem.oracle.tour_energy(r, tours[r]), rel=1e-12)


@pytest.mark.parametrize("k", [1, 10])
def test_candidate_pairs_are_contiguous_int64_whichever_the_rule(k):
    """Both rules (every pair; the nearest homes) give the layout the compiled descent was warmed up for."""
    from mes_bench.solvers.coalition_br.common import neighbour_pairs

    I, J = neighbour_pairs(small_problem(4, 8, 2, 2, table=False), k)
    for x in (I, J):
        assert x.dtype == np.int64 and x.flags.c_contiguous
    assert len(I) and np.all(I < J)
