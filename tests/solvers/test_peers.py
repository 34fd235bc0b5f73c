"""The PyVRP and OR-Tools peers: their graphs against the route oracle, repair, pricing, skips.

Independent checks: arc-state routes are priced by summing the graph's arcs and compared with
the oracle's tour energies; the line graph with the analytic line energy; repairs and
direction choices with brute force over the candidates; the peers' plans with ``milp``.
"""

from __future__ import annotations

import itertools
import sys
import time

import numpy as np
import pytest

from mes_bench.energy.analytic import line_energy
from mes_bench.registry import get_solver
from mes_bench.solvers import _peers
from mes_bench.solving.contract import Budget
from mes_bench.testing import small_problem

NO_PYVRP = _peers.missing_package("pyvrp", "pyvrp")
NO_ORTOOLS = _peers.missing_package("ortools.constraint_solver.pywrapcp", "ortools")
needs_pyvrp = pytest.mark.skipif(NO_PYVRP is not None, reason=str(NO_PYVRP))
needs_ortools = pytest.mark.skipif(NO_ORTOOLS is not None, reason=str(NO_ORTOOLS))
PEERS = [pytest.param("pyvrp", marks=needs_pyvrp), pytest.param("ortools", marks=needs_ortools)]


def _arc_state(problem):
    o = problem.oracle
    lay = _peers.arc_state_layout(problem.n_robots, problem.n_sensors, problem.m_max)
    segs, inv = _peers.unique_segments(lay)
    return _peers.arc_state_graph(o, lay, segs, inv)


def _random_plan(rng, N, M, m_max):
    """A random plan: each sensor to a robot with room, random orders."""
    slots = rng.permutation(np.repeat(np.arange(N), m_max))[:M]
    tours = [[] for _ in range(N)]
    for s, r in zip(rng.permutation(M), slots):
        tours[int(r)].append(int(s))
    return tours


# -- the arc-state graph ---------------------------------------------------------------------
@pytest.mark.parametrize("n,m,k,seed", [(3, 6, 3, 1), (3, 5, 2, 2), (4, 4, 1, 3), (2, 7, 4, 4)])
def test_arc_state_consistent_routes_cost_their_tour_energy(n, m, k, seed):
    problem = small_problem(n, m, k, seed=seed, table=False)
    g = _arc_state(problem)
    assert g.n == (n + n * m + (m * (m - 1) if k >= 2 else 0))
    rng = np.random.default_rng(seed)
    for _ in range(10):
        tours = _random_plan(rng, n, m, k)
        for r, tour in enumerate(tours):
            route = _peers.arc_state_route(n, m, r, tour)
            assert [int(g.head[v]) for v in route] == tour
            assert _peers.route_cost(g.cost, r, route) == pytest.approx(problem.oracle.tour_energy(r, tour),
                                                                        rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("n,m,k,seed", [(3, 6, 3, 5), (3, 5, 2, 6), (4, 4, 1, 7)])
def test_arc_state_any_route_costs_at_least_the_energy_of_its_tour(n, m, k, seed):
    """The inconsistency penalty: a route of arbitrary copies never costs less than what it decodes to."""
    problem = small_problem(n, m, k, seed=seed, table=False)
    g = _arc_state(problem)
    rng = np.random.default_rng(seed)
    strict = 0
    for _ in range(60):
        tours = _random_plan(rng, n, m, k)
        for r, tour in enumerate(tours):
            route = [int(rng.choice(g.groups[s])) for s in tour]  # any copy of each sensor
            consistent = route == _peers.arc_state_route(n, m, r, tour)
            cost = _peers.route_cost(g.cost, r, route)
            energy = problem.oracle.tour_energy(r, tour)
            if consistent:
                assert cost == pytest.approx(energy, rel=1e-12, abs=1e-12)
            else:
                assert cost >= energy - 1e-9
                strict += cost > energy + g.penalty * 0.5
    assert strict > 0  # inconsistent routes were drawn and paid


def test_arc_state_needs_only_the_segments_a_consistent_route_uses():
    for k, kinds in ((1, {"first", "back"}), (2, {"first", "back", "last"}), (3, {"first", "back", "last", "interior"})):
        lay = _peers.arc_state_layout(2, 4, k)
        M = 4
        a, b, c = lay.seg[:, 1], lay.seg[:, 2], lay.seg[:, 3]
        found = set()
        found |= {"first"} if np.any(a == M) else set()
        found |= {"back"} if np.any(b == M) else set()
        found |= {"last"} if np.any((c == M) & (a < M)) else set()
        found |= {"interior"} if np.any((a < M) & (b < M) & (c < M)) else set()
        assert found == kinds


def test_line_graph_is_the_straight_line_energy_and_a_relaxation():
    problem = small_problem(3, 6, 3, seed=8, table=False)
    o = problem.oracle
    g = _peers.line_graph(o)
    xy = np.vstack([o.homes[:, :2], o.sensor_xy])
    model = o.planner.energy
    for i, j in [(0, 3), (3, 0), (4, 7), (8, 5), (1, 6)]:
        d = float(np.hypot(*(xy[i] - xy[j])))
        assert g.cost[i, j] == pytest.approx(float(line_energy(model, [d])[0][0]), rel=1e-12)
        assert g.cost[i, j] == g.cost[j, i]
    # every real tour costs at least its straight-line price
    rng = np.random.default_rng(0)
    for _ in range(20):
        for r, tour in enumerate(_random_plan(rng, 3, 6, 3)):
            if tour:
                assert _peers.route_cost(g.cost, r, [3 + s for s in tour]) <= o.tour_energy(r, tour) * (1 + 1e-9)


def test_integer_costs_rounding_stays_within_the_stated_bound():
    problem = small_problem(3, 6, 3, seed=9, table=False)
    for g in (_peers.line_graph(problem.oracle), _arc_state(problem)):
        ic = _peers.integer_costs(g, 3, 6)
        assert ic.bound_j == pytest.approx((3 + 6) / ic.scale)
        finite = np.isfinite(g.cost) & ~np.eye(g.n, dtype=bool)  # no route uses a loop
        assert np.all(np.diag(ic.matrix) == 0)
        assert np.all(np.abs(ic.matrix[finite] / ic.scale - g.cost[finite]) <= 0.5 / ic.scale + 1e-12)
        rng = np.random.default_rng(1)
        for _ in range(50):
            tours = _random_plan(rng, 3, 6, 3)
            routes = [(_peers.arc_state_route(3, 6, r, t) if g.model == "arc-state" else [3 + s for s in t])
                      for r, t in enumerate(tours)]
            exact = sum(_peers.route_cost(g.cost, r, nodes) for r, nodes in enumerate(routes))
            rounded = sum(_peers.route_cost(ic.matrix.astype(float), r, nodes) for r, nodes in enumerate(routes))
            assert abs(rounded / ic.scale - exact) <= ic.bound_j / 2 + 1e-9


# -- repair and directions --------------------------------------------------------------------
def test_cheaper_directions_keeps_the_cheaper_of_both():
    problem = small_problem(3, 7, 3, seed=10, table=False)
    o = problem.oracle
    tours = [[0, 1, 2], [3, 4], [5, 6]]
    out, n_rev, both = _peers.cheaper_directions(o, tours)
    for r, t in enumerate(tours):
        fwd, rev = o.tour_energy(r, t), o.tour_energy(r, t[::-1])
        assert both[r].tolist() == pytest.approx([fwd, rev], rel=1e-12)
        assert list(out[r]) == (t[::-1] if rev < fwd else t)
    assert n_rev == sum(o.tour_energy(r, t[::-1]) < o.tour_energy(r, t) for r, t in enumerate(tours))


def test_repair_fixes_duplicates_overfull_tours_and_missing_sensors_at_least_cost():
    problem = small_problem(2, 6, 3, seed=12, table=False)
    o = problem.oracle
    broken = [[0, 1, 2, 3], [3, 4]]  # robot 0 overfull, 3 twice, 5 missing
    fixed, what = _peers.repair(o, broken, 3)
    assert what == {"duplicates": 1, "dropped": 1, "inserted": 2}
    assert sorted(s for t in fixed for s in t) == list(range(6)) and all(len(t) <= 3 for t in fixed)
    # the drop: robot 0 loses the sensor whose removal saves the most
    drops = {i: o.tour_energy(0, [s for j, s in enumerate([0, 1, 2, 3]) if j != i]) for i in range(4)}
    kept = [s for j, s in enumerate([0, 1, 2, 3]) if j != min(drops, key=drops.get)]
    # the inserts: brute force over all positions of all robots with room, lowest sensor first
    tours = [kept, [4]]
    for s in sorted({0, 1, 2, 3, 4, 5} - set(kept) - {4}):
        best = None
        for r in range(2):
            if len(tours[r]) < 3:
                for pos in range(len(tours[r]) + 1):
                    cand = tours[r][:pos] + [s] + tours[r][pos:]
                    d = o.tour_energy(r, cand) - o.tour_energy(r, tours[r])
                    if best is None or d < best[0] - 1e-12:
                        best = (d, r, cand)
        tours[best[1]] = best[2]
    assert fixed == tours


def test_repair_leaves_a_valid_plan_alone():
    problem = small_problem(2, 5, 3, seed=13, table=False)
    plan = [[4, 0], [1, 2, 3]]
    fixed, what = _peers.repair(problem.oracle, plan, 3)
    assert fixed == plan and what == {"duplicates": 0, "dropped": 0, "inserted": 0}


# -- the solvers ------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["pyvrp", "ortools"])
def test_options_are_validated(name):
    with pytest.raises(ValueError, match="cost_model"):
        get_solver(name, cost_model="euclid")
    with pytest.raises(ValueError, match="warm_start"):
        get_solver(name, warm_start="yes")


def test_pyvrp_and_ortools_options():
    with pytest.raises(ValueError, match="demand"):
        get_solver("pyvrp", demand=0)
    with pytest.raises(ValueError, match="no_improvement"):
        get_solver("pyvrp", no_improvement=0)
    with pytest.raises(ValueError, match="metaheuristic"):
        get_solver("ortools", metaheuristic="annealing")
    with pytest.raises(ValueError, match="solution_limit"):
        get_solver("ortools", solution_limit=-1)
    assert get_solver("ortools").is_deterministic() and not get_solver("pyvrp").is_deterministic()


@pytest.mark.parametrize("name,module", [("pyvrp", "pyvrp"), ("ortools", "ortools.constraint_solver.pywrapcp")])
def test_skip_names_the_package_and_the_extra_when_it_is_missing(name, module, monkeypatch):
    monkeypatch.setitem(sys.modules, module, None)  # import raises ImportError
    reason = get_solver(name).skip(small_problem(2, 3, 2, seed=1))
    assert reason is not None and name in reason and ".[peers]" in reason


@pytest.mark.parametrize("name", ["pyvrp", "ortools"])
def test_skip_without_an_oracle(name):
    if _peers.missing_package(*get_solver(name).package):
        pytest.skip("package missing")
    problem = small_problem(2, 3, 2, seed=1)
    problem.oracle = None
    assert "route oracle" in get_solver(name).skip(problem)


@pytest.mark.parametrize("name", PEERS)
@pytest.mark.parametrize("n,m,k,seed", [(2, 5, 3, 21), (3, 6, 2, 22), (3, 7, 3, 23)])
def test_arc_state_reaches_the_milp_optimum_on_small_instances(name, n, m, k, seed):
    problem = small_problem(n, m, k, seed=seed)
    opt = get_solver("milp").solve(problem, seed=0, budget=Budget(time_limit_s=60))
    sol = get_solver(f"{name}-capped", cost_model="arc-state").solve(problem, seed=0, budget=Budget(time_limit_s=20))
    assert sol.info["cost_model"] == "arc-state" and sol.acceptable and sol.info["peer_plan_valid"]
    assert sol.energy_j <= opt.energy_j * (1 + 1e-9) + sol.info["rounding_bound_j"]
    assert sol.energy_j >= opt.energy_j * (1 - 1e-9)
    # the peer's objective bounds the energy of what it returned (inconsistency penalty)
    assert sol.info["peer_objective_j"] >= sol.info["energy_as_returned_j"] - sol.info["rounding_bound_j"]


@pytest.mark.parametrize("name", PEERS)
def test_line_model_tours_are_priced_by_the_oracle_in_their_cheaper_direction(name):
    problem = small_problem(5, 10, 3, seed=31, table=False)
    sol = get_solver(f"{name}-capped", cost_model="line").solve(problem, seed=0, budget=Budget(time_limit_s=10))
    o = problem.oracle
    assert sol.info["cost_model"] == "line" and sol.acceptable
    assert sol.energy_j == pytest.approx(sum(o.tour_energy(r, t) for r, t in enumerate(sol.tours)), rel=1e-12)
    for r, t in enumerate(sol.tours):
        assert o.tour_energy(r, t) <= o.tour_energy(r, t[::-1]) * (1 + 1e-12)
    assert sol.info["reversed_tours"] >= 1  # on this instance the direction mattered
    assert sol.info["energy_as_returned_j"] > sol.energy_j
    # straight lines underestimate the energy of the plan
    assert sol.info["peer_objective_j"] < sol.info["energy_as_returned_j"]


@needs_pyvrp
def test_pyvrp_unit_demand_breaks_capacity_and_the_plan_is_repaired():
    """The issue's fact: with unit demand PyVRP returns overfull routes (penalties too small next to
    our arc costs); demand 1000 avoids it. Whatever it returns, the plan we report is valid."""
    problem = small_problem(8, 12, 3, seed=2, table=False)
    unit = [get_solver("pyvrp", cost_model="line", demand=1, no_improvement=300).solve(
        problem, seed=s, budget=Budget(time_limit_s=10)) for s in range(3)]
    assert any(not s.info["peer_feasible"] for s in unit)
    for s in unit:
        assert s.acceptable
        assert s.info["peer_plan_valid"] == s.info["peer_feasible"]
        assert s.info["peer_plan_valid"] or s.info["repaired"]["dropped"] > 0
    scaled = [get_solver("pyvrp", cost_model="line", no_improvement=300).solve(
        problem, seed=s, budget=Budget(time_limit_s=10)) for s in range(3)]
    assert all(s.info["peer_feasible"] and s.info["peer_plan_valid"] for s in scaled)


@pytest.mark.parametrize("name", PEERS)
def test_cost_model_choice_follows_the_time_left(name):
    problem = small_problem(6, 10, 3, seed=5)
    tiny = Budget(time_limit_s=0.01)
    asked = get_solver(name, cost_model="arc-state").solve(problem, seed=0, budget=tiny)
    assert asked.status == "no_solution" and not asked.has_plan and "predicted" in asked.info["cost_model_why"]
    auto = get_solver(f"{name}-capped").solve(problem, seed=0, budget=Budget(time_limit_s=10))
    assert auto.info["cost_model"] == "arc-state" and auto.info["cost_model_option"] == "auto"
    assert auto.info["variant"] == "cost model arc-state"
    big = small_problem(10, 40, 4, seed=1, table=False)  # 10 + 400 + 1560 nodes
    assert get_solver(name)._choose(big, _deadline(10))[0] == "line"
    small = small_problem(2, 3, 2, seed=1, table=False)
    assert get_solver(name)._choose(small, _deadline(10))[0] == "arc-state"
    assert get_solver(name)._choose(small, _deadline(0.9 * _peers.AUTO_MIN_TIME_S))[0] == "line"


def _deadline(s):
    from mes_bench.solving.stop import Deadline

    return Deadline(s)


@pytest.mark.parametrize("name", PEERS)
def test_cost_model_choice_reads_neither_the_clock_nor_the_oracle(name):
    """The same choice on a cold oracle and on one that holds every segment, and the planner's declared
    speed (not a measured one) decides whether the arc-state graph fits."""
    cold = small_problem(6, 10, 3, seed=5, table=False)
    warm = small_problem(6, 10, 3, seed=5)  # its oracle is seeded from the full table
    solver = get_solver(name)
    a, b = solver._choose(cold, _deadline(10)), solver._choose(warm, _deadline(10))
    assert a[:2] == b[:2] and a[0] == "arc-state"
    assert cold.oracle.stats()["segments_planned"] == 0  # choosing planned nothing

    class Slow:  # the same planner, declared a thousand times slower
        def __init__(self, inner):
            self.inner = inner
            self.segment_s = 1000 * inner.segment_s

        def __getattr__(self, key):
            return getattr(self.inner, key)

    cold.oracle.planner = Slow(cold.oracle.planner)
    model, why, _ = solver._choose(cold, _deadline(10))
    assert model == "line" and "declares" in why


@pytest.mark.slow
@pytest.mark.parametrize("name", PEERS)
def test_default_peers_use_their_whole_budget_and_capped_ones_stop_early(name):
    assert get_solver(name).is_anytime() and not get_solver(f"{name}-capped").is_anytime()
    problem = small_problem(5, 10, 3, seed=31, table=False)
    limit = 3.0
    t = time.perf_counter()
    whole = get_solver(name, cost_model="line").solve(problem, seed=0, budget=Budget(time_limit_s=limit))
    wall = time.perf_counter() - t
    assert whole.acceptable and whole.info["stopped_by"] == "time_limit"
    assert 0.6 * limit <= wall <= limit + 1.0
    capped = get_solver(f"{name}-capped", cost_model="line").solve(problem, seed=0, budget=Budget(time_limit_s=limit))
    assert capped.acceptable and capped.info["stopped_by"] != "time_limit"
    # the same search, seed and start, stopped earlier: the whole budget's best is never worse
    assert capped.energy_j >= whole.energy_j * (1 - 1e-9)
    none = get_solver(name).solve(problem, seed=0, budget=Budget())
    assert none.status == "skipped" and f"{name}-capped" in none.info["reason"]


@pytest.mark.parametrize("name", PEERS)
def test_all_robots_idle_or_one_robot(name):
    for shape in ((1, 4, 4), (4, 2, 1)):
        problem = small_problem(*shape, seed=3)
        for cm in ("line", "arc-state"):
            sol = get_solver(f"{name}-capped", cost_model=cm).solve(problem, seed=0, budget=Budget(time_limit_s=10))
            assert sol.acceptable, (shape, cm)
            opt = get_solver("brute-force").solve(problem, seed=0, budget=Budget())
            assert sol.energy_j >= opt.energy_j * (1 - 1e-9)


def test_arc_state_route_numbering_matches_the_layout():
    lay = _peers.arc_state_layout(3, 5, 3)
    for r, s in itertools.product(range(3), range(5)):
        v = int(lay.first(r, s))
        assert (lay.tail[v], lay.head[v], lay.robot[v]) == (5 + r, s, r)
    for s, t in itertools.permutations(range(5), 2):
        v = int(lay.pair(s, t))
        assert (lay.tail[v], lay.head[v]) == (s, t)
    assert len({int(lay.pair(s, t)) for s, t in itertools.permutations(range(5), 2)}) == 20


# -- the distance regime ----------------------------------------------------------------------
def _distance_problem(n, m, k, seed, *, table):
    """A random instance where energy is path length: c1 = c4 = 1e-6 (their least), c2 = 0, c3 = 1, v_max = 1, R = 1 mm."""
    import json

    from mes_bench.actions import build_action_table
    from mes_bench.generate import generate_instance
    from mes_bench.instance import parse_instance
    from mes_bench.paths import make_planner
    from mes_bench.problem import Problem
    from mes_bench.routes import RouteOracle

    data = json.loads(generate_instance(n, m, k, seed).to_json())
    data["energy"] = {"c1": 1e-6, "c2": 0.0, "c3": 1.0, "c4": 1e-6, "v_max": 1.0}  # c4 at its least: energy ~ c3 L
    data["vehicle"] = {"min_turn_radius": 0.001}
    inst = parse_instance(data, source="distance regime")
    planner = make_planner("turn-line", inst)
    if not table:
        return Problem(None, inst.name, oracle=RouteOracle(inst, planner))
    t = build_action_table(inst, planner, use_cache=False)
    return Problem(t, inst.name, oracle=RouteOracle.from_table(inst, planner, t))


@needs_pyvrp
@needs_ortools
@pytest.mark.parametrize("n,m,k,seed,exact", [(3, 6, 3, 1, "milp"), (10, 20, 3, 2, "branch-price")])
def test_distance_regime_exact_optimum_equals_the_peers_best(n, m, k, seed, exact):
    """Where energy is path length the problem is a plain multi-depot VRP, the peers' home ground:
    their best equals the exact optimum within 1e-3 and never beats it. The line model is the
    exact cost here (straight-line energy = distance within 0.3%, checked), so it is the one run."""
    problem = _distance_problem(n, m, k, seed, table=(exact == "milp"))
    g = _peers.line_graph(problem.oracle)
    xy = g.xy
    d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    off = np.isfinite(g.cost) & (d > 0)
    assert np.all(np.abs(g.cost[off] / d[off] - 1) <= 3e-3)
    opt = get_solver(exact).solve(problem, seed=0, budget=Budget(time_limit_s=60))
    assert opt.status == "optimal"
    peers = [get_solver("pyvrp-capped", cost_model="line").solve(problem, seed=0, budget=Budget(time_limit_s=20)),
             get_solver("ortools", cost_model="line", solution_limit=100).solve(problem, seed=0,
                                                                                budget=Budget(time_limit_s=20))]
    for sol in peers:
        assert sol.acceptable and sol.energy_j >= opt.energy_j * (1 - 1e-9), sol.solver
    assert all(s.energy_j <= opt.energy_j * (1 + 1e-3) for s in peers)


def test_the_report_row_names_the_cost_model():
    """The report shows a solver's ``info["variant"]`` in its row: the peers put their cost model there."""
    import json

    import pandas as pd

    from mes_bench.report.run import _variants

    rows = pd.DataFrame({"info": [json.dumps({"variant": "cost model line"}), json.dumps({"variant": "cost model arc-state"}),
                                  json.dumps({"variant": "cost model line"}), "", json.dumps({})]})
    assert _variants(rows) == "cost model line, cost model arc-state"
    assert _variants(rows.iloc[3:]) == ""
