"""branch-price: the same optimum as milp and brute force, valid bounds, honest statuses."""

from __future__ import annotations

import numpy as np
import pytest

from mes_bench.actions import build_action_table
from mes_bench.generate import generate_instance
from mes_bench.instance import parse_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem
from mes_bench.registry import get_solver
from mes_bench.routes import RouteOracle
from mes_bench.solving.contract import Budget
from mes_bench.solvers.branch_price import BranchPrice as BranchPriceCls, nearest_start


def _pair(inst, planner="turn-line"):
    """(table problem, oracle-only problem) of one instance."""
    pl = make_planner(planner, inst)
    table = build_action_table(inst, pl, use_cache=False)
    return Problem(table, inst.name), Problem(None, inst.name, oracle=RouteOracle(inst, pl))


def _shapes():
    """At least 30 small instances: m_max 1 to 4, one robot, more robots than sensors, a line."""
    rng = np.random.default_rng(2024)
    out = []
    while len(out) < 30:
        n = int(rng.integers(1, 5))
        m = int(rng.integers(1, 8))
        lo = -(-m // n)
        if lo > 4:
            continue
        k = int(rng.integers(lo, min(m, 4) + 1))
        out.append((n, m, k, int(rng.integers(10_000))))
    out += [(1, 4, 4, 7), (1, 3, 3, 8), (5, 2, 1, 9), (6, 3, 2, 10), (3, 6, 2, 11), (2, 6, 4, 12)]
    return out


def _line(n_sensors: int, m_max: int, robots: int = 2):
    data = {"schema_version": 1, "name": "line",
            "robots": [{"id": f"A{i}", "x": 0.0, "y": 3.0 * i, "theta": 0.0} for i in range(robots)],
            "sensors": [{"id": f"T{j}", "x": 2.0 + 2.5 * j, "y": 1.0} for j in range(n_sensors)],
            "m_max": m_max}
    return parse_instance(data, "line.json")


#: The tree alone: the nearest-robot start, no cuts, no enumeration (so the branching is what proves).
TREE = {"start": "nearest", "enumerate_columns": 0, "max_cuts": 0}
#: The tree under the root's subset-row cuts (their duals priced at every node).
CUT_TREE = {"start": "nearest", "enumerate_columns": 0}


@pytest.mark.slow
@pytest.mark.parametrize("options", [{}, TREE, CUT_TREE], ids=["default", "tree", "cut-tree"])
@pytest.mark.parametrize("n,m,k,seed", _shapes())
def test_branch_price_equals_milp_and_brute_force(n, m, k, seed, options):
    inst = generate_instance(n, m, k, seed)
    with_table, oracle_only = _pair(inst)
    milp = get_solver("milp").solve(with_table, seed=0, budget=Budget(time_limit_s=60))
    bp = get_solver("branch-price", **options).solve(oracle_only, seed=0, budget=Budget(time_limit_s=60))
    assert milp.status == "optimal" and bp.status == "optimal" and bp.acceptable
    assert bp.energy_j == pytest.approx(milp.energy_j, rel=1e-9)
    assert bp.lower_bound_j <= bp.energy_j * (1 + 1e-12)
    assert bp.lower_bound_j == pytest.approx(milp.energy_j, rel=1e-6)
    brute = get_solver("brute-force", max_joint=3_000_000).solve(with_table, seed=0, budget=Budget())
    if brute.status == "optimal":
        assert bp.energy_j == pytest.approx(brute.energy_j, rel=1e-9)
    # the plan's energy is the table's: tours priced by the oracle agree with the enumeration
    table = with_table.table
    assert bp.energy_j == pytest.approx(sum(table.energy_j[r, table.index_of(t)] for r, t in enumerate(bp.tours)),
                                        rel=1e-12)


@pytest.mark.parametrize("m_max", [1, 2, 3])
def test_sensors_in_a_line(m_max):
    inst = _line(5, m_max, robots=5 if m_max == 1 else 3)
    with_table, oracle_only = _pair(inst, "continuous")
    milp = get_solver("milp").solve(with_table, seed=0, budget=Budget(time_limit_s=60))
    bp = get_solver("branch-price").solve(oracle_only, seed=0, budget=Budget(time_limit_s=60))
    assert bp.status == "optimal" and bp.energy_j == pytest.approx(milp.energy_j, rel=1e-9)


def test_it_never_builds_the_table_and_plans_a_share_of_the_segments():
    inst = generate_instance(5, 9, 3, seed=4)
    _, problem = _pair(inst)
    sol = get_solver("branch-price").solve(problem, seed=0, budget=Budget(time_limit_s=60))
    assert sol.status == "optimal" and not problem.table_built
    assert 0 < sol.info["segments_planned"] and sol.info["share_of_possible_segments"] < 1
    for key in ("rounds", "columns", "nodes", "pricing_s", "lp_s", "mip_s", "planning_s", "proven_gap"):
        assert key in sol.info
    assert sol.info["proven_gap"] == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("options", [{}, TREE, {"enumerate_time_share": 0.01}], ids=["default", "tree", "enum"])
def test_a_time_limited_run_never_calls_an_unproven_plan_optimal(options):
    """Stopped by the clock anywhere (start plan, root, cuts, enumeration, its MIP, the tree): the
    incumbent is a plan and the bound, and every bound of the gap trace, is at most milp's optimum."""
    inst = generate_instance(8, 16, 3, seed=21)
    opt = get_solver("milp").solve(_pair(inst)[0], seed=0, budget=Budget(time_limit_s=60)).energy_j
    for limit in (0.05, 0.2, 0.6, 1.5):
        _, problem = _pair(inst)
        sol = get_solver("branch-price", **options).solve(problem, seed=0, budget=Budget(time_limit_s=limit))
        assert sol.acceptable  # the start plan is an incumbent from the first second
        assert sol.energy_j >= opt * (1 - 1e-9)
        assert sol.lower_bound_j is None or sol.lower_bound_j <= opt * (1 + 1e-9)
        assert all(lb is None or lb <= opt * (1 + 1e-9) for _, _, lb in sol.info["gap_trace"])
        if sol.status == "optimal":
            assert sol.lower_bound_j == pytest.approx(sol.energy_j, rel=1e-9)
        else:
            assert sol.status == "time_limit"
            assert sol.info["proven_gap"] is None or sol.info["proven_gap"] >= 0


def test_the_start_plan_is_feasible():
    for seed in range(5):
        inst = generate_instance(4, 9, 3, seed)
        _, problem = _pair(inst)
        tours = nearest_start(problem)
        assert problem.tours_acceptable(tours) and all(len(t) <= inst.m_max for t in tours)


def test_the_start_plan_orders_its_sets_in_slices_under_a_clock_and_falls_back_to_insertion_orders(monkeypatch):
    """Under a clock that does not bind, the slices give the one call's plan; once it has run out, the
    robots left fly their sets in insertion order on the pair bounds: the same sets, a feasible plan."""
    from mes_bench.solvers import branch_price as bp
    from mes_bench.solvers._ruin import insertion_order
    from mes_bench.solving.stop import Deadline

    monkeypatch.setattr(bp, "NEAREST_SLICE", 2)  # one robot a slice at m_max 5
    inst = generate_instance(6, 22, 5, 3)

    def fresh():
        return Problem(None, inst.name, oracle=RouteOracle(inst, make_planner("turn-line", inst)))

    whole = nearest_start(fresh())
    assert nearest_start(fresh(), Deadline(None)) == whole
    problem = fresh()
    late = nearest_start(problem, Deadline(0.0))
    assert [sorted(t) for t in late] == [sorted(t) for t in whole]
    D, H = problem.oracle.set_costs.pair_bounds()
    assert late == [tuple(insertion_order(D, H, r, t)) for r, t in enumerate(whole)]
    assert problem.tours_acceptable(late)
    assert late != whole  # the cheapest orders differ from the insertion orders somewhere here


@pytest.mark.slow
@pytest.mark.parametrize("n,m,k,seed", [(5, 12, 3, 0), (6, 14, 3, 1), (4, 12, 4, 2), (7, 16, 3, 3), (3, 12, 5, 4)])
def test_enumeration_closes_at_milps_optimum(n, m, k, seed):
    """Routes within the root's gap, then HiGHS over them: the same optimum as milp and the tree.

    With a column budget too small for the routes within the gap, the enumeration says so and
    the tree proves the optimum instead.
    """
    inst = generate_instance(n, m, k, seed)
    with_table, _ = _pair(inst)
    opt = get_solver("milp").solve(with_table, seed=0, budget=Budget(time_limit_s=60)).energy_j
    runs = {name: get_solver("branch-price", **{"start": "nearest", **o}).solve(_pair(inst)[1], seed=0,
                                                                           budget=Budget(time_limit_s=60))
            for name, o in (("enumerate", {}), ("small", {"enumerate_columns": 1}), ("tree", TREE))}
    for sol in runs.values():
        assert sol.status == "optimal" and sol.energy_j == pytest.approx(opt, rel=1e-9)
        assert sol.lower_bound_j == pytest.approx(opt, rel=1e-6)
    e = runs["enumerate"].info
    if e["enumerations"]:  # the root LP was not integral at the start plan's energy
        assert e["enumeration"].startswith("closed") and e["nodes"] == 1
        assert runs["small"].info["enumeration"].startswith("more than enumerate_columns")
    assert runs["tree"].info["enumerations"] == 0


def test_the_ruin_start_is_never_worse_than_the_nearest_robot_plan():
    for seed in range(3):
        inst = generate_instance(6, 18, 3, seed)
        sol = get_solver("branch-price").solve(_pair(inst)[1], seed=0, budget=Budget(time_limit_s=30))
        assert sol.status == "optimal"
        assert sol.info["start_energy_j"] <= sol.info["nearest_start_energy_j"] * (1 + 1e-12)
        assert sol.energy_j <= sol.info["start_energy_j"] * (1 + 1e-12)


def test_the_label_limit_stops_the_search_honestly():
    """Pricing's memory budget stops branch-price like the clock: an incumbent, never 'optimal'."""
    inst = generate_instance(4, 9, 4, seed=3)
    _, problem = _pair(inst)
    sol = get_solver("branch-price", max_labels=5).solve(problem, seed=0, budget=Budget(time_limit_s=60))
    assert sol.status == "time_limit" and sol.acceptable
    assert sol.info["stopped_by"].startswith("label limit")
    assert sol.lower_bound_j is None or sol.lower_bound_j <= sol.energy_j * (1 + 1e-12)
    ok = get_solver("branch-price").solve(_pair(inst)[1], seed=0, budget=Budget(time_limit_s=60))
    assert ok.status == "optimal" and ok.info["stopped_by"] is None
    assert ok.energy_j <= sol.energy_j * (1 + 1e-12)


def test_a_label_limit_still_gives_a_valid_bound():
    """Stopped by the label limit after some rounds, the bound is never above the optimum."""
    inst = generate_instance(4, 9, 3, seed=8)
    with_table, _ = _pair(inst)
    opt = get_solver("milp").solve(with_table, seed=0, budget=Budget(time_limit_s=60)).energy_j
    for max_labels in (5, 40, 200):
        sol = get_solver("branch-price", max_labels=max_labels).solve(_pair(inst)[1], seed=0,
                                                                      budget=Budget(time_limit_s=60))
        if sol.status == "optimal":
            assert sol.energy_j == pytest.approx(opt, rel=1e-9)
            continue
        assert sol.info["stopped_by"].startswith("label limit")
        assert sol.lower_bound_j is not None and sol.lower_bound_j <= opt * (1 + 1e-9)


@pytest.mark.slow
def test_cheap_artificials_keep_the_duals_and_the_labelling_small():
    """Degenerate first rounds price at the artificials' cost: a big M there exhausts the labels.

    3 x 14 with ``m_max`` 7 under a 20,000-label budget: artificials at the textbook big M (ten
    times the start plan's energy; ``artificial_cost`` is per sensor, so ``10 M``) put every
    sensor's dual at that cap and pricing runs over the label budget (the fallbacks of
    ``_price`` carry the search on to the same proof); the default cheap artificials, raised
    only where a converged LP still uses them, never meet the limit and prove the optimum,
    the same one as a run with an ample label budget.
    """
    inst = generate_instance(3, 14, 7, seed=3)
    budget = Budget(time_limit_s=120)

    def fresh():  # no table could hold it: 19.7 million ordered sequences per robot
        return Problem(None, inst.name, oracle=RouteOracle(inst, make_planner("turn-line", inst)))
    big_m = get_solver("branch-price", artificial_cost=10.0 * inst.n_sensors, max_labels=20_000)
    stuck = big_m.solve(fresh(), seed=0, budget=budget)
    assert stuck.info["label_limit_hits"] > 0
    cheap = get_solver("branch-price", max_labels=20_000).solve(fresh(), seed=0, budget=budget)
    assert cheap.status == "optimal" and cheap.info["stopped_by"] is None
    assert cheap.info["label_limit_hits"] == 0
    ample = get_solver("branch-price", max_labels=10**7).solve(fresh(), seed=0, budget=budget)
    assert ample.status == "optimal"
    assert cheap.energy_j == pytest.approx(ample.energy_j, rel=1e-9)
    assert cheap.lower_bound_j == pytest.approx(cheap.energy_j, rel=1e-9)
    # past the limit the search goes on: proven the same, or stopped with a valid bound
    assert stuck.lower_bound_j <= ample.energy_j * (1 + 1e-9)
    if stuck.status == "optimal":
        assert stuck.energy_j == pytest.approx(ample.energy_j, rel=1e-9)


def test_the_dive_finds_plans_and_leaves_the_proof_unchanged():
    """Price-and-dive only adds plans and columns: with or without it, the same proven optimum."""
    dived = 0
    for seed in range(4):
        inst = generate_instance(5, 12, 3, seed=seed)
        runs = {share: get_solver("branch-price", dive_time_share=share, **TREE).solve(
            _pair(inst)[1], seed=0, budget=Budget(time_limit_s=60)) for share in (0.0, 0.3)}
        assert all(sol.status == "optimal" and sol.acceptable for sol in runs.values())
        assert runs[0.3].energy_j == pytest.approx(runs[0.0].energy_j, rel=1e-9)
        assert runs[0.0].info["dive_nodes"] == 0
        dived += runs[0.3].info["dive_nodes"]
    assert dived > 0  # some root LP was fractional, and the dive ran there


@pytest.mark.slow
@pytest.mark.parametrize("n,m,k,seed", [(4, 8, 4, 92), (4, 11, 4, 215), (5, 10, 3, 41), (6, 11, 2, 17)])
@pytest.mark.parametrize("columns", [1, 3])
def test_required_sensors_branches_price_with_the_right_sign(n, m, k, seed, columns):
    """Below a must-visit branch a robot's empty route is gone and its row's dual can turn positive.

    A route of robot r prices out when its value (prizes minus energy) exceeds minus that dual;
    reading the dual with the wrong sign made pricing miss such routes there, so column
    generation stopped early, the node's bound exceeded a plan it contained, and branch-price
    called a worse plan optimal: 527.17 J against milp's 526.69 J on 4 x 8 (m_max 4, seed 92),
    with one or few columns per round (the first two cases here).
    """
    with_table, oracle_only = _pair(generate_instance(n, m, k, seed))
    opt = get_solver("milp").solve(with_table, seed=0, budget=Budget(time_limit_s=60))
    sol = get_solver("branch-price", columns=columns, **TREE).solve(oracle_only, seed=0,
                                                                    budget=Budget(time_limit_s=60))
    assert opt.status == sol.status == "optimal"
    assert sol.energy_j == pytest.approx(opt.energy_j, rel=1e-9)
    for t, inc, lb in sol.info["gap_trace"]:
        assert lb is None or lb <= opt.energy_j * (1 + 1e-9)


def _stress_shapes(count: int = 16):
    """Instances with room for must-visit branches: 3-6 robots, 6-11 sensors, m_max 2-4."""
    rng = np.random.default_rng(7)
    out = []
    while len(out) < count:
        n, m, k = int(rng.integers(3, 7)), int(rng.integers(6, 12)), int(rng.integers(2, 5))
        seed = int(rng.integers(1000))
        if n * k >= m:
            out.append((n, m, k, seed))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("n,m,k,seed", _stress_shapes())
def test_one_column_a_round_still_proves_milps_optimum(n, m, k, seed):
    """One column per robot and round: the longest column generation and the deepest trees."""
    with_table, oracle_only = _pair(generate_instance(n, m, k, seed))
    opt = get_solver("milp").solve(with_table, seed=0, budget=Budget(time_limit_s=60)).energy_j
    sol = get_solver("branch-price", columns=1, **TREE).solve(oracle_only, seed=0, budget=Budget(time_limit_s=60))
    assert sol.status == "optimal" and sol.energy_j == pytest.approx(opt, rel=1e-9)


def test_a_master_lp_that_ends_unknown_is_solved_again_from_scratch(monkeypatch):
    """HiGHS can end a warm-started LP with status Unknown (seen on a 67 x 200 depot instance):
    the master solves it again without the basis instead of failing the whole solve."""
    import highspy

    inst = generate_instance(4, 9, 3, seed=5)
    problem = Problem(None, inst.name, oracle=RouteOracle(inst, make_planner("turn-line", inst)))
    clean = get_solver("branch-price").solve(problem, seed=0, budget=Budget(time_limit_s=60))
    assert clean.status == "optimal" and clean.info["lp_retries"] == 0

    class Flaky(highspy.Highs):
        runs = 0
        faked = 0

        def run(self):
            Flaky.runs += 1
            return super().run()

        def getModelStatus(self):
            if Flaky.runs == 3 and not Flaky.faked:  # the third LP of the solve "fails" once
                Flaky.faked += 1
                return highspy.HighsModelStatus.kUnknown
            return super().getModelStatus()

    monkeypatch.setattr(highspy, "Highs", Flaky)
    problem = Problem(None, inst.name, oracle=RouteOracle(inst, make_planner("turn-line", inst)))
    again = get_solver("branch-price").solve(problem, seed=0, budget=Budget(time_limit_s=60))
    assert Flaky.faked == 1 and again.info["lp_retries"] == 1
    assert again.status == "optimal" and again.energy_j == pytest.approx(clean.energy_j, rel=1e-12)


def test_separated_cuts_are_violated_by_the_lp_and_hold_for_every_plan():
    """Separation against brute force on LP points (mixtures of plans, so every sensor's flow is 1):
    each triple's left side is the flow of the columns visiting two of its sensors; every triple
    violated by at least the threshold is found, and none below; no plan violates a cut."""
    from itertools import combinations

    from mes_bench.solvers.branch_price import CUT_MIN_VIOLATION, _Master

    rng = np.random.default_rng(11)

    def plan(M, N):
        perm = rng.permutation(M)
        cuts_at = np.sort(rng.choice(np.arange(1, M), min(N - 1, M - 1), replace=False))
        return [tuple(int(s) for s in p) for p in np.split(perm, cuts_at)]

    found = 0
    for trial in range(30):
        N, M = int(rng.integers(2, 5)), int(rng.integers(4, 10))
        plans = [plan(M, N) for _ in range(int(rng.integers(2, 4)))]
        weights = list(rng.dirichlet(np.ones(len(plans))))
        master = _Master(N + 3, M, art_cost=1.0)
        flow: dict = {}
        for p, w in zip(plans, weights):
            for r, route in enumerate(p):
                master.add(r, route, 1.0)
                key = (r, frozenset(route))
                flow[key] = flow.get(key, 0.0) + w
        if trial % 2:  # the odd cycle of the set-partitioning polytope: {a, b}, {b, c}, {a, c} at 1/2
            a, b, c = (int(v) for v in rng.choice(M, 3, replace=False))
            plans = []
            master = _Master(N + 3, M, art_cost=1.0)
            flow = {}
            for r, route in zip(range(N, N + 3), ((a, b), (b, c), (a, c))):
                master.add(r, route, 1.0)
                flow[(r, frozenset(route))] = 0.5
            for v in range(M):
                if v not in (a, b, c):
                    master.add(0, (v,), 1.0)
                    flow[(0, frozenset((v,)))] = 1.0
        x = np.array([flow[(r, S)] for r, S in zip(master.robots, master.sets)])
        got = BranchPriceCls._separate(master, x, 1000)
        lhs = {t: sum(x[j] for j, S in enumerate(master.sets) if len(S & set(t)) >= 2)
               for t in combinations(range(M), 3)}
        violated = sorted((t for t, v in lhs.items() if v - 1 >= CUT_MIN_VIOLATION + 1e-9), key=lambda t: -lhs[t])
        assert all(lhs[t] - 1 >= CUT_MIN_VIOLATION - 1e-9 for t in got)
        assert set(violated[:100]) <= set(got) or len(violated) > 100
        found += len(got)
        for p in plans:  # validity: a plan never visits two sensors of a triple in two routes
            for t in combinations(range(M), 3):
                assert sum(len(set(route) & set(t)) >= 2 for route in p) <= 1
    assert found > 0
