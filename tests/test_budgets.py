"""Instance format v2: battery budgets and time at the sensors (issue 26, items 1, 2 in part, 5).

Independent checks: a stop's energy is idle power times its dwell, added to the tour (against the
same tour of the v1 instance); with budgets, ``milp`` equals brute force on random small instances
and every plan keeps its tours within the budgets; what no plan can do is refused before solving,
with the sensors named; a v1 file means what it meant.
"""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from mes_bench.actions import build_action_table
from mes_bench.cli import main
from mes_bench.errors import InputError
from mes_bench.instance import parse_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem
from mes_bench.registry import get_solver
from mes_bench.routes import RouteOracle
from mes_bench.routes.budgets import budget_issues, servable
from mes_bench.solving.contract import Budget
from tests.helpers import make_instance


def v2(inst, *, batteries=None, dwell=None, data_mb=None, rate=None):
    """``inst`` (v1) as a v2 instance with the given budgets (per robot), dwells or data (per sensor)."""
    data = inst.model_dump(mode="json", exclude_none=True)
    data["schema_version"] = 2
    for i, r in enumerate(data["robots"]):
        if batteries is not None and batteries[i] is not None:
            r["battery_j"] = float(batteries[i])
    for j, s in enumerate(data["sensors"]):
        if dwell is not None:
            s["dwell_s"] = float(dwell[j])
        if data_mb is not None:
            s["data_mb"] = float(data_mb[j])
    if rate is not None:
        data["download_mbps"] = float(rate)
    return parse_instance(data)


def problem_of(inst, planner="turn-line"):
    pl = make_planner(planner, inst)
    oracle = RouteOracle(inst, pl)
    table = build_action_table(inst, pl, use_cache=False, oracle=oracle)
    return Problem(table, inst.name, oracle=oracle)


# -- the format --------------------------------------------------------------------------------

def test_v2_fields_are_refused_in_a_v1_file_with_the_field_named():
    data = make_instance(2, 3, 2, seed=1).model_dump(mode="json", exclude_none=True)
    data["robots"][1]["battery_j"] = 50.0
    data["sensors"][2]["dwell_s"] = 3.0
    with pytest.raises(InputError) as exc:
        parse_instance(data)
    fields = [i.field for i in exc.value.issues]
    assert fields == ["robots[1].battery_j", "sensors[2].dwell_s"]
    assert "schema_version 2" in exc.value.issues[0].reason


@pytest.mark.parametrize("edit, field, reason", [
    (lambda d: d["robots"][0].update(battery_j=0.0), "robots[0].battery_j", "greater than 0"),
    (lambda d: d["sensors"][0].update(dwell_s=-1.0), "sensors[0].dwell_s", "greater than or equal to 0"),
    (lambda d: d["sensors"][1].update(dwell_s=2.0, data_mb=1.0), "sensors[1]", "gives both dwell_s and data_mb"),
    (lambda d: d["sensors"][2].update(data_mb=1.0), "sensors[2].data_mb", "no download_mbps"),
    (lambda d: d.update(download_mbps=0.0), "download_mbps", "greater than or equal to"),
])
def test_bad_v2_fields_name_field_and_reason(edit, field, reason):
    data = make_instance(2, 3, 2, seed=1).model_dump(mode="json", exclude_none=True)
    data["schema_version"] = 2
    edit(data)
    with pytest.raises(InputError) as exc:
        parse_instance(data)
    assert any(i.field == field and reason in i.reason for i in exc.value.issues), exc.value.issues


def test_a_v1_instance_hashes_and_serialises_as_before_and_v2_without_fields_means_the_same():
    inst = make_instance(3, 5, 2, seed=2)
    text = inst.to_json()
    assert "battery_j" not in text and "dwell_s" not in text and "download_mbps" not in text
    same = v2(inst)
    assert np.all(same.dwell_s() == 0) and np.all(np.isinf(same.batteries_j())) and not same.has_budgets
    p1, p2 = problem_of(inst), problem_of(same)
    assert np.array_equal(p1.energy_j, p2.energy_j)  # bit for bit: no stop, no budget


# -- time at the sensors -------------------------------------------------------------------------

def test_a_stop_costs_idle_power_times_its_dwell_on_every_tour_through_it():
    inst = make_instance(2, 4, 3, seed=3)
    dwell = np.array([0.0, 2.5, 10.0, 1.0])
    with_stops = v2(inst, dwell=dwell)
    base, stops = problem_of(inst), problem_of(with_stops)
    c4 = inst.energy.c4
    table = base.table
    added = np.array([c4 * dwell[[s for s in seq if s >= 0]].sum() for seq in table.seqs])
    assert np.allclose(stops.energy_j, base.energy_j + added[None, :], rtol=1e-12, atol=1e-9)
    # data to download: 8 bits a byte at the instance's rate, the same stop
    mb = dwell * 4.0 / 8.0  # at 4 Mbit/s: the same seconds
    assert np.allclose(v2(inst, data_mb=mb, rate=4.0).dwell_s(), dwell, rtol=1e-15)
    # the oracle's bounds stay below the energies with the stops in both
    oracle = stops.oracle
    lb, _ = oracle.trusted_tour_lower_bounds(np.zeros(len(table.seqs), dtype=np.int64),
                                             table.seqs.astype(np.int64))
    assert np.all(lb <= stops.energy_j[0] * (1 + 1e-12))


def test_the_heading_free_bounds_count_the_stops_and_stay_below_the_energies():
    """With stops, the pool bound of a sensor set is its bound without stops plus the stops of its
    sensors, still below the set's exact energy; pricing's planning-free value bound stays above the best
    route's value (a bound that left the stops out would sit a whole stop above every prize)."""
    from mes_bench.routes.sets import SetCosts

    inst = make_instance(3, 8, 4, seed=5)
    stops = np.linspace(5.0, 60.0, 8)
    plain, dwelt = problem_of(inst), problem_of(v2(inst, dwell=stops))
    pool = np.array([[0, 2, 3, 5, 6]])
    lb0 = SetCosts(plain.oracle).pool_bounds(pool, np.array([1]))[0]
    sc = SetCosts(dwelt.oracle)
    lb1 = sc.pool_bounds(pool, np.array([1]))[0]
    c4 = dwelt.oracle.dwell_j[0] / stops[0]
    for m in range(1, 32):
        sub = tuple(int(pool[0, t]) for t in range(5) if (m >> t) & 1)
        if len(sub) <= 4:
            assert lb1[m] == pytest.approx(lb0[m] + c4 * stops[list(sub)].sum(), rel=1e-12)
            assert lb1[m] <= sc.energy([(1, sub)])[0] * (1 + 1e-12)
    rng = np.random.default_rng(1)
    for _ in range(5):
        prizes = rng.uniform(0, 3, 8) * float(dwelt.table.energy_j[:, 1:].mean())
        best = [dwelt.oracle.best_routes(r, prizes)[0].value for r in range(3)]
        assert np.all(dwelt.oracle.route_value_bounds(range(3), prizes) >= np.array(best) - 1e-9)


# -- budgets ---------------------------------------------------------------------------------

def budgeted(seed, share=0.7, dwell=False):
    """A small instance whose budgets bind: each robot's budget ``share`` of the dearest tour of the
    unbudgeted optimum (so that plan breaks some budget)."""
    inst = make_instance(3, 6, 3, seed=seed)
    base = problem_of(inst)
    opt = get_solver("milp").solve(base, seed=0, budget=Budget(time_limit_s=60))
    dearest = float(base.tour_energies(opt.tours).max())
    stops = np.linspace(0.0, 3.0, inst.n_sensors) if dwell else None
    return v2(inst, batteries=[share * dearest + (c4_stops(inst, stops) if dwell else 0.0)] * inst.n_robots,
              dwell=stops), opt


def c4_stops(inst, stops):
    return inst.energy.c4 * float(np.max(stops)) * inst.m_max


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("dwell", [False, True])
def test_with_budgets_milp_branch_price_and_brute_force_agree_and_keep_every_tour_within_its_budget(seed, dwell):
    inst, unbudgeted = budgeted(seed, dwell=dwell)
    p = problem_of(inst)
    if budget_issues(inst, p.oracle):
        pytest.skip("this draw is provably infeasible")
    m = get_solver("milp").solve(p, seed=0, budget=Budget(time_limit_s=60))
    b = get_solver("brute-force").solve(p, seed=0, budget=Budget(time_limit_s=60))
    # branch-price on a fresh oracle: the labelling's budget pruning, not the table's filter
    bp = get_solver("branch-price").solve(problem_of(inst), seed=0, budget=Budget(time_limit_s=60))
    assert m.status == b.status == bp.status
    if m.status == "infeasible":
        assert bp.tours is None and bp.lower_bound_j is None
        return
    assert m.status == "optimal" and m.acceptable and b.acceptable and bp.acceptable
    assert m.energy_j == pytest.approx(b.energy_j, rel=1e-9)
    assert bp.energy_j == pytest.approx(m.energy_j, rel=1e-9)
    assert bp.lower_bound_j == pytest.approx(bp.energy_j, rel=1e-9)
    for sol in (m, b, bp):
        assert np.all(p.tour_energies(sol.tours) <= p.batteries_j)
        assert p.budget_violations(sol.tours) == []
    if not dwell:  # the budget binds: the unbudgeted optimum breaks it, and the budgeted one costs more
        assert p.budget_violations(unbudgeted.tours)
        assert m.energy_j >= unbudgeted.energy_j - 1e-9
    # the LP bound is a bound of the budgeted problem
    lb = get_solver("lp-bound").solve(p, seed=0, budget=Budget(time_limit_s=60))
    assert lb.lower_bound_j <= m.energy_j * (1 + 1e-9)


@pytest.mark.parametrize("seed", range(12))
def test_branch_price_with_budgets_equals_milp_and_brute_force_on_random_shapes(seed):
    """Random sizes, budgets at random quantiles of each robot's tour energies (some robots without one),
    stops in half the draws: branch-price's status and energy equal milp's (optimal or infeasible) and,
    where it runs, brute force's."""
    rng = np.random.default_rng(2600 + seed)
    M = int(rng.integers(4, 9))
    K = int(rng.integers(2, min(4, M) + 1))
    N = max(int(rng.integers(2, 4)), -(-M // K))
    inst = make_instance(N, M, K, seed=seed)
    e = problem_of(inst).table.energy_j[:, 1:]
    q = float(rng.choice([0.05, 0.2, 0.4, 0.7]))
    batteries = [float(np.quantile(e[r], q)) if rng.random() < 0.8 else None for r in range(N)]
    inst = v2(inst, batteries=batteries, dwell=rng.uniform(0, 10, M) if seed % 2 else None)
    p = problem_of(inst)
    if budget_issues(inst, p.oracle):
        pytest.skip("this draw is refused before solving")
    m = get_solver("milp").solve(p, seed=0, budget=Budget(time_limit_s=60))
    bp = get_solver("branch-price").solve(problem_of(inst), seed=0, budget=Budget(time_limit_s=60))
    assert bp.status == m.status and m.status in ("optimal", "infeasible")
    b = get_solver("brute-force").solve(p, seed=0, budget=Budget(time_limit_s=60))
    if b.status != "skipped":
        assert b.status == m.status
    if m.status == "optimal":
        assert bp.energy_j == pytest.approx(m.energy_j, rel=1e-9) and bp.acceptable
        assert p.budget_violations(bp.tours) == []
        if b.status != "skipped":
            assert b.energy_j == pytest.approx(m.energy_j, rel=1e-9)


@pytest.mark.parametrize("seed", range(12))
def test_the_local_searches_keep_the_budgets_and_never_beat_the_budgeted_optimum(seed):
    """coalition-br (table and oracle modes) and coalition-rr price tours over a budget with a penalty:
    on binding budgets each ends within every budget (re-checked here) and no lower than milp's optimum."""
    inst, unbudgeted = budgeted(seed, share=0.8)
    p = problem_of(inst)
    if budget_issues(inst, p.oracle):
        pytest.skip("this draw is refused before solving")
    opt = get_solver("milp").solve(p, seed=0, budget=Budget(time_limit_s=60))
    if opt.status != "optimal":
        pytest.skip("no plan keeps these budgets")
    assert p.budget_violations(unbudgeted.tours)  # the budgets bind
    for name, options in (("coalition-br", {"actions": "table"}), ("coalition-br", {"actions": "oracle"}),
                          ("coalition-rr", {}), ("greedy", {"actions": "table"}), ("greedy", {"actions": "oracle"})):
        sol = get_solver(name, **options).solve(problem_of(inst), seed=seed, budget=Budget(time_limit_s=5))
        if name == "greedy" and sol.status == "no_solution":  # a construction may paint itself into a corner
            assert sol.tours is None and "battery budget" in sol.info["reason"]
            continue
        assert sol.acceptable and p.budget_violations(sol.tours) == [], (name, options)
        assert sol.energy_j >= opt.energy_j * (1 - 1e-9), (name, options)
        assert sol.info["tours_over_budget"] == 0


@pytest.mark.parametrize("name", ["pyvrp", "ortools"])
def test_the_peers_carry_the_budgets_and_mend_or_flag_their_plans(name):
    """The peers get the budgets as a capacity on their costs; their plans, re-priced, are mended by
    moving sensors where another robot has room and budget, and any plan marked acceptable keeps every
    budget (re-checked here) and costs no less than milp's budgeted optimum."""
    pytest.importorskip(name)
    done = 0
    for seed in range(12):
        inst, _ = budgeted(seed, share=0.9)
        p = problem_of(inst)
        if budget_issues(inst, p.oracle):
            continue
        opt = get_solver("milp").solve(p, seed=0, budget=Budget(time_limit_s=60))
        if opt.status != "optimal":
            continue
        sol = get_solver(name).solve(problem_of(inst), seed=0, budget=Budget(time_limit_s=1))
        assert "budget_dropped" in sol.info["repaired"]
        if sol.acceptable:
            assert p.budget_violations(sol.tours) == [] and sol.energy_j >= opt.energy_j * (1 - 1e-9)
            done += 1
        else:
            assert sol.info["tours_over_budget"] > 0 or not np.all(p.tour_visits(sol.tours) == 1)
    assert done >= 3


def test_budget_repair_moves_a_sensor_off_a_tour_over_its_budget():
    from mes_bench.solvers._peers import budget_repair

    need, oracle = legs(line_instance([None, None]))
    # A flies T0, T1, T2 (m_max 3); its budget allows two of them, B (unlimited, empty) takes the third
    inst = line_instance([None, None], m_max=3)
    _, oracle = legs(inst)
    full = oracle.tour_energy(0, (0, 1, 2))
    two = min(oracle.tour_energy(0, t) for t in ((0, 1), (1, 2), (0, 2)))
    tours, fix = budget_repair(oracle, [(0, 1, 2), (3,)], 3, np.array([0.5 * (full + two), np.inf]))
    assert fix == {"budget_dropped": 1, "budget_unplaced": 0, "budget_stopped": False}
    assert len(tours[0]) == 2 and len(tours[1]) == 2 and sorted(tours[0] + tours[1]) == [0, 1, 2, 3]
    assert oracle.tour_energy(0, tours[0]) <= 0.5 * (full + two)

    class AfterCalls:  # expires after n checks: the repair stops and hands back the plan it was given
        def __init__(self, n):
            self.n = n

        def expired(self):
            self.n -= 1
            return self.n < 0

    budgets = np.array([0.5 * (full + two), np.inf])
    for n in (0, 1):  # before the drop, and before the drop's re-insertion
        back, fix = budget_repair(oracle, [(0, 1, 2), (3,)], 3, budgets, AfterCalls(n))
        assert back == [(0, 1, 2), (3,)] and fix["budget_stopped"] and fix["budget_dropped"] == 0
    assert budget_repair(oracle, [(0, 1, 2), (3,)], 3, budgets, AfterCalls(2))[0] == tours  # time enough


def test_a_plan_over_a_budget_is_not_acceptable_and_solvers_that_ignore_budgets_are_skipped():
    inst, unbudgeted = budgeted(0)
    p = problem_of(inst)
    assert not p.tours_acceptable(unbudgeted.tours) and p.budget_violations(unbudgeted.tours)
    assert not p.is_acceptable(p.rows_of(unbudgeted.tours))  # the table's check says the same
    from mes_bench.registry import solver_names, solver_spec
    from mes_bench.solving.base import SolverBase, skip_reason

    assert all(solver_spec(n).cls.honours_budgets for n in solver_names())  # every registered solver keeps them

    class Blind(SolverBase):  # a solver that does not say it keeps budgets is skipped on them, with the reason
        name, kind = "blind", "heuristic"

    reason = skip_reason(Blind(), p)
    assert reason is not None and "battery budgets" in reason
    assert skip_reason(Blind(), problem_of(make_instance(3, 6, 3, seed=0))) is None


@pytest.mark.parametrize("dwell", [False, True])
def test_milp_compact_with_budgets_equals_milp(dwell):
    """The compact MILP's budget rows (B) are each robot's share of its objective: the same optimum as
    milp's filtered columns, or the same proof that no plan exists, with stops or without."""
    seen = set()
    for seed in range(6):
        inst, _ = budgeted(seed, share=0.9, dwell=dwell)
        p = problem_of(inst)
        if budget_issues(inst, p.oracle):
            continue
        m = get_solver("milp").solve(p, seed=0, budget=Budget(time_limit_s=60))
        c = get_solver("milp-compact").solve(p, seed=0, budget=Budget(time_limit_s=60))
        assert c.status == m.status, seed
        seen.add(m.status)
        if m.status == "optimal":
            assert c.energy_j == pytest.approx(m.energy_j, rel=1e-7) and p.budget_violations(c.tours) == []
    assert "optimal" in seen


@pytest.mark.parametrize("name,mode", [("cbba", "table"), ("cbba", "oracle"), ("lp-round", None)])
def test_cbba_and_lp_round_keep_every_tour_within_its_budget(name, mode):
    """cbba offers no insertion over a budget and lp-round's LP and repair keep them: every plan they
    return is within every budget (re-checked here) and no acceptable one beats milp's optimum."""
    options = {} if mode is None else {"actions": mode}
    done = 0
    for inst, p, opt in binding_cases(4):
        sol = get_solver(name, **options).solve(p, seed=1, budget=Budget(time_limit_s=30))
        if sol.tours is None:
            assert sol.status == "no_solution" and "battery budgets" in sol.info["reason"]
            continue
        assert p.budget_violations(sol.tours) == [], inst.name
        if sol.acceptable:
            assert sol.energy_j >= opt.energy_j * (1 - 1e-9)
            done += 1
    assert done >= 1


# -- the learners ------------------------------------------------------------------------------

LEARNERS = ["best-response", "fictitious-play", "geometric-fp-0.3", "jsfp-inertia", "jsfp-marden", "log-linear"]
#: short runs (the ramp ends at iteration 4, convergence after 3 unchanged iterations)
FAST = {"penalty_ramp": 4, "patience": 3}


def binding_cases(count, share=0.9):
    """The first ``count`` budgeted draws whose budgets bind and leave a plan, with their optima."""
    out = []
    for seed in range(40):
        inst, unbudgeted = budgeted(seed, share=share)
        p = problem_of(inst)
        if budget_issues(inst, p.oracle) or not p.budget_violations(unbudgeted.tours):
            continue
        opt = get_solver("milp").solve(p, seed=0, budget=Budget(time_limit_s=60))
        if opt.status == "optimal":
            out.append((inst, p, opt))
        if len(out) == count:
            return out
    pytest.fail(f"fewer than {count} of 40 draws have binding, feasible budgets")


@pytest.fixture(scope="module")
def cases():
    return binding_cases(3)


@pytest.mark.parametrize("utility", ["marginal", "paper", "paper-gated", "paper-global"])
@pytest.mark.parametrize("name", LEARNERS)
def test_every_learner_keeps_every_tour_within_its_budget_in_both_modes(name, utility, cases):
    """Over-budget actions are no actions: under every reading, from the random start to the finish, no
    learner ends with a tour over its budget (re-checked here), and an acceptable plan costs no less than
    milp's budgeted optimum. Without the budgets, the same runs break them (so the test can fail)."""
    if utility != "marginal" and name in ("jsfp-inertia", "jsfp-marden"):
        modes = ["table"]  # the paper's readings have no oracle mode for the JSFPs
    else:
        modes = ["table", "oracle"]
    broke = 0
    for k, (inst, p, opt) in enumerate(cases):
        for mode in modes:
            sol = get_solver(name, actions=mode, utility=utility, **FAST).solve(
                p, seed=k, budget=Budget(time_limit_s=60, max_iter=30))
            assert sol.tours is not None and p.budget_violations(sol.tours) == [], (k, mode)
            assert sol.info["tours_over_budget"] == 0
            if sol.acceptable:
                assert sol.energy_j >= opt.energy_j * (1 - 1e-9), (k, mode)
        free = get_solver(name, actions="table", utility=utility, **FAST).solve(
            problem_of(inst.model_copy(update={"schema_version": 1, "robots": [
                r.model_copy(update={"battery_j": None}) for r in inst.robots]})),
            seed=k, budget=Budget(time_limit_s=60, max_iter=30))
        broke += bool(p.budget_violations(free.tours))
    if utility == "marginal":  # the other readings may stay within the budgets by themselves
        assert broke >= 1


@pytest.mark.parametrize("name", ["best-response", "fictitious-play", "jsfp-marden"])
def test_with_budgets_oracle_mode_still_follows_the_table_modes_trajectory(name, cases):
    """The oracle's best routes keep the budgets and the table game masks the actions over them: the
    same game, so the same trace, iteration for iteration, the same plan and status (the random start
    cut to its longest prefix within budget in both modes)."""
    for k, (_, p, _) in enumerate(cases):
        budget = Budget(time_limit_s=120, max_iter=30)
        t = get_solver(name, actions="table", **FAST).solve(p, seed=k, budget=budget)
        o = get_solver(name, actions="oracle", **FAST).solve(p, seed=k, budget=budget)
        np.testing.assert_array_equal(o.trace_energy, t.trace_energy)
        assert o.tours == t.tours and (o.status, o.iterations) == (t.status, t.iterations)


def test_the_random_start_is_the_draw_cut_to_its_longest_prefix_within_budget(cases):
    from mes_bench.game import Game, RouteGame

    learner = get_solver("best-response")
    for k, (_, p, _) in enumerate(cases):
        game, routes = Game(p), RouteGame(p)
        a = learner.initial(game, np.random.default_rng(k))
        draw = np.random.default_rng(k).integers(game.n, size=game.N)
        assert learner.initial(routes, np.random.default_rng(k)) == tuple(p.tours_of(a))  # the same in both modes
        E = p.table.energy_j
        cut = 0
        for i in range(game.N):
            start, drawn = p.table.sequence(int(a[i])), p.table.sequence(int(draw[i]))
            assert E[i, a[i]] <= p.batteries_j[i] and tuple(drawn[:len(start)]) == tuple(start)
            if len(start) < len(drawn):  # cut: the next longer prefix is over the budget
                cut += 1
                assert E[i, p.table.index_of(drawn[:len(start) + 1])] > p.batteries_j[i]
        assert 0 < cut


# -- what no plan can do ---------------------------------------------------------------------

def line_instance(batteries, m_max=2):
    """Robots A (0, 0) and B (0, 1), sensors on the x axis at 4, 8, 12, 40 m."""
    data = {"schema_version": 2, "name": "line", "m_max": m_max,
            "robots": [{"id": "A", "x": 0.0, "y": 0.0, "theta": 0.0}, {"id": "B", "x": 0.0, "y": 1.0, "theta": 0.0}],
            "sensors": [{"id": f"T{k}", "x": float(x), "y": 0.0} for k, x in enumerate((4, 8, 12, 40))]}
    for r, b in zip(data["robots"], batteries):
        if b is not None:
            r["battery_j"] = float(b)
    return parse_instance(data)


def legs(inst):
    oracle = RouteOracle(inst, make_planner("turn-line", inst))
    return 2 * oracle.bounds.pairs()[1], oracle


def test_a_sensor_no_robot_can_reach_within_its_budget_is_named():
    need, _ = legs(line_instance([None, None]))
    cap = float(need[:, 2].max() * 1.01)  # both reach T0-T2 on straight legs, neither T3 at 40 m
    inst = line_instance([cap, cap])
    _, oracle = legs(inst)
    ok = servable(inst, oracle)
    assert ok[:, :3].all() and not ok[:, 3].any()
    issues = budget_issues(inst, oracle)
    assert [i.field for i in issues] == ["sensors[3]"] and "'T3'" in issues[0].reason


def test_a_team_whose_budgets_cannot_cover_every_sensor_within_m_max_is_refused():
    need, _ = legs(line_instance([None, None]))
    # A reaches every sensor, B only T0: B serves at most 1 and A at most m_max = 2, so 3 of 4
    inst = line_instance([float(need[0].max() * 1.01), float(need[1, 0] * 1.01)])
    _, oracle = legs(inst)
    ok = servable(inst, oracle)
    assert ok[0].all() and ok[1].tolist() == [True, False, False, False]
    issues = budget_issues(inst, oracle)
    assert len(issues) == 1 and "at most 3 of the 4 sensors" in issues[0].reason
    assert budget_issues(line_instance([float(need[0].max() * 1.01), None]), oracle) == []  # B unlimited


def test_budgets_that_pass_the_checks_but_leave_no_plan_are_proven_infeasible_by_every_exact_solver():
    """Budgets of the straight legs to the farthest sensor pass both checks (they are necessary conditions),
    but the turns at the sensors cost more: milp, brute force and branch-price (whose nearest start then
    breaks a budget, so it searches without an incumbent) all prove that no plan exists."""
    need, _ = legs(line_instance([None, None]))
    cap = float(need.max() * 1.0001)
    inst = line_instance([cap, cap])
    assert budget_issues(inst, legs(inst)[1]) == []
    for name in ("milp", "brute-force", "branch-price"):
        sol = get_solver(name).solve(problem_of(inst), seed=0, budget=Budget(time_limit_s=30))
        assert sol.status == "infeasible" and sol.tours is None and sol.lower_bound_j is None, name
    assert sol.info["nearest_start_over_budget"] > 0 and sol.info["infeasible_nodes"] >= 1


def test_run_refuses_an_instance_no_plan_can_serve_before_any_solving(tmp_path, capsys):
    need, _ = legs(line_instance([None, None]))
    cap = float(need[:, 2].max() * 1.01)
    path = tmp_path / "line.json"
    path.write_text(line_instance([cap, cap]).to_json())
    out = tmp_path / "out"
    assert main(["run", str(path), "--solvers", "milp", "--planner", "turn-line", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"{path}: sensors[3]: no robot can serve sensor 'T3'" in err
    assert not out.exists() or not any(out.iterdir())


def test_verify_names_a_tour_over_its_budget(tmp_path, capsys):
    inst, unbudgeted = budgeted(1)
    p = problem_of(inst)
    over = p.budget_violations(unbudgeted.tours)
    assert over
    ipath, plan = tmp_path / "i.json", tmp_path / "p.json"
    ipath.write_text(inst.to_json())
    plan.write_text(json.dumps({"routes": p.routes_of(unbudgeted.tours)}))
    assert main(["verify", str(ipath), str(plan), "--planner", "turn-line"]) == 1
    out = capsys.readouterr().out
    for r in over:
        assert f"robot {inst.robot_ids[r]!r}: its tour uses" in out and "over its battery budget" in out
    assert math.isfinite(p.batteries_j[over[0]])


def test_a_run_on_a_budgeted_instance_says_whether_the_budgets_bind_and_no_row_breaks_one(tmp_path):
    """`mes-bench run` on a budget instance: exact solvers agree, the skipped ones say why, no acceptable
    row breaks a budget (each plan re-checked here through a fresh oracle), and the report says the budgets bind."""
    import pandas as pd

    for seed in range(10):  # the first draw whose budgets bind and leave a plan
        inst, unbudgeted = budgeted(seed)
        p = problem_of(inst)
        if p.budget_violations(unbudgeted.tours) and get_solver("milp").solve(
                p, seed=0, budget=Budget(time_limit_s=60)).status == "optimal":
            break
    else:
        pytest.fail("no draw of ten has binding, feasible budgets")
    path = tmp_path / "b.json"
    path.write_text(inst.to_json())
    out = tmp_path / "out"
    assert main(["run", str(path), "--solvers", "milp,brute-force,greedy,fictitious-play", "--planner", "turn-line",
                 "--no-figures", "--quiet", "--out", str(out)]) == 0
    df = pd.read_csv(out / "results.csv")
    rows = {r["solver"]: r for _, r in df.iterrows()}
    assert rows["milp"]["status"] == rows["brute-force"]["status"] == "optimal"
    assert rows["milp"]["energy_j"] == pytest.approx(rows["brute-force"]["energy_j"], rel=1e-9)
    assert rows["fictitious-play"]["status"] != "skipped"  # the learners keep the budgets
    fresh = problem_of(inst)
    index = {s: j for j, s in enumerate(inst.sensor_ids)}
    for _, r in df[df["acceptable"].astype(bool)].iterrows():
        routes = json.loads(r["routes"])
        tours = [tuple(index[s] for s in routes.get(rid, [])) for rid in inst.robot_ids]
        assert fresh.budget_violations(tours) == []
    near = json.loads(rows["milp"]["info"])["tours_within_1pct_of_budget"]
    text = (out / "report.md").read_text()
    assert f"Battery budgets: {near} of the best plan's tours" in text


def test_plan_prints_the_stops_and_a_total_equal_to_the_oracles(tmp_path, capsys):
    inst = v2(make_instance(2, 4, 3, seed=3), dwell=[0.0, 2.5, 10.0, 1.0], batteries=[1e6, None])
    path = tmp_path / "d.json"
    path.write_text(inst.to_json())
    route = [inst.sensor_ids[j] for j in (2, 0, 1)]
    assert main(["plan", str(path), "--robot", inst.robot_ids[0], "--route", ",".join(route),
                 "--planner", "turn-line"]) == 0
    out = capsys.readouterr().out
    stops = next(x for x in out.splitlines() if x.startswith("stops"))
    assert float(stops.split()[1]) == pytest.approx(12.5)
    total = float(next(x for x in out.splitlines() if x.startswith("total")).split()[-1])
    oracle = RouteOracle(inst, make_planner("turn-line", inst))
    assert total == pytest.approx(oracle.tour_energy(0, [2, 0, 1]), rel=1e-6)
    assert "battery budget 1,000,000.000 J" in out


@pytest.mark.parametrize("utility", ["marginal", "paper", "paper-gated", "paper-global"])
def test_the_route_game_values_every_action_as_the_masked_table_game_does(utility, cases):
    """Both games give an action over its robot's budget OVER_BUDGET and every other its utility: the
    same value for every row of the table, against a random joint action within budget."""
    from mes_bench.game import Game, RouteGame
    from mes_bench.game.utilities import OVER_BUDGET

    learner = get_solver("best-response")
    for k, (_, p, _) in enumerate(cases):
        table, routes = Game(p, utility, penalty=50.0), RouteGame(p, utility, penalty=50.0)
        a = learner.initial(table, np.random.default_rng(k))
        ra = tuple(p.tours_of(a))
        for i in range(p.n_robots):
            u = table.utilities(i, a)
            over = p.table.energy_j[i] > p.batteries_j[i]
            assert over.any() and np.all(u[over] == OVER_BUDGET) and np.all(u[~over] > OVER_BUDGET)
            got = np.array([routes.utility_of(i, p.table.sequence(x), ra) for x in range(p.n_actions)])
            np.testing.assert_allclose(got, u, rtol=1e-12)
            best, value, _ = routes.best_reply(i, ra)
            assert value == pytest.approx(u.max(), rel=1e-12) and not routes.over_budget(i, best)


def test_the_ruin_stages_budgets_are_calibrated_on_each_robots_last_tour():
    """Between coalition-rr's nearest runs, a robot flying a tour gets its budget times that tour's own ratio of
    bound to exact energy (at most its budget); a robot without a tour, or without a budget, keeps its
    previous one. The ratio is recomputed here from the pair bounds, independently of the solver's code."""
    from mes_bench.solvers.coalition_br.solver import calibrated_penalty, ruin_penalty

    inst, _ = budgeted(0, share=0.9)
    p = problem_of(inst)
    D, H = p.oracle.set_costs.pair_bounds()
    first = ruin_penalty(p, D, H)
    assert np.allclose(first.budget / p.batteries_j, first.budget[0] / p.batteries_j[0])  # one ratio for all
    sets = [(0, 1), (), (2, 3, 4, 5)]
    energies = p.oracle.set_costs.energy([(r, t) for r, t in enumerate(sets)])
    new = calibrated_penalty(p, first, sets, energies)
    assert new.budget[1] == first.budget[1] and (new.charge, new.weight) == (first.charge, first.weight)
    for r in (0, 2):
        best = min(H[r, o[0]] + H[r, o[-1]] + sum(D[a, b] for a, b in zip(o, o[1:]))
                   for o in itertools.permutations(sets[r]))  # the cheapest bound ordering bounds insertion's
        ratio = new.budget[r] / p.batteries_j[r]
        assert best / energies[r] - 1e-12 <= ratio <= 1.0
        assert ratio != pytest.approx(first.budget[r] / p.batteries_j[r], rel=1e-6)  # it did change
