"""best_routes against brute force over the action table: random instances, prizes, constraints, k."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mes_bench.actions import build_action_table
from mes_bench.paths import make_planner
from mes_bench.routes import Cuts, LabelLimitError, Route, RouteOracle
from mes_bench.routes.pricing import completion_bounds
from tests.helpers import make_instance
from tests.routes.brute import brute_best, line_instance


def _sizes(seed: int) -> tuple[int, int, int]:
    rng = np.random.default_rng(1000 + seed)
    M = int(rng.integers(2, 8))
    K = int(rng.integers(1, min(4, M) + 1))
    N = max(int(rng.integers(1, 5)), -(-M // K))
    return N, M, K


def _prizes(rng, scale: float, M: int, kind: str) -> np.ndarray:
    if kind == "normal":
        return rng.normal(scale / 2, scale / 2, M)
    if kind == "tied":  # few distinct values: zero, negative and equal prizes
        return rng.choice([0.0, -scale / 4, scale / 3, scale], size=M)
    if kind == "negative":
        return -rng.uniform(0, scale, M)
    return rng.uniform(scale, 3 * scale, M)  # "large": long routes pay


def _check(got: list[Route], expected: list[tuple[float, tuple]], table, robot: int, tol: float) -> None:
    assert len(got) == len(expected)
    assert [r.value for r in got] == pytest.approx([v for v, _ in expected], rel=1e-9, abs=tol)
    values = [v for v, _ in expected]
    for i, (route, (value, seq)) in enumerate(zip(got, expected)):
        assert route.robot == robot
        assert route.energy_j == pytest.approx(table.energy_j[robot, table.index_of(route.seq)], rel=1e-12, abs=1e-12)
        tied = any(abs(value - w) <= tol for j, w in enumerate(values) if j != i)
        if not tied:
            assert route.seq == seq
        assert len(set(route.seq)) == len(route.seq)


def _setup(inst, planner_name: str, seed: int, bound: str = "auto"):
    """``(table, oracle, rng, scale)``: the brute-force reference, a fresh oracle, the query
    generator and the instance's mean tour energy (the prizes' scale)."""
    planner = make_planner(planner_name, inst)
    table = build_action_table(inst, planner, use_cache=False)
    oracle = RouteOracle(inst, planner, bound=bound)
    return table, oracle, np.random.default_rng(seed), float(table.energy_j[:, 1:].mean())


def _exercise(inst, planner_name: str, seed: int, n_queries: int, bound: str = "auto") -> None:
    table, oracle, rng, scale = _setup(inst, planner_name, seed, bound)
    M, K = inst.n_sensors, inst.m_max
    tol = 1e-9 * scale
    kinds = ["normal", "tied", "negative", "large"]
    for q in range(n_queries):
        robot = int(rng.integers(inst.n_robots))
        prizes = _prizes(rng, scale, M, kinds[q % 4])
        k = int(rng.choice([1, 3, 10]))
        forbidden = [int(s) for s in rng.choice(M, size=int(rng.integers(0, max(1, M // 3) + 1)), replace=False)]
        rest = [s for s in range(M) if s not in forbidden]
        required = []
        if rest and q % 3 == 2:
            required = [int(s) for s in rng.choice(rest, size=int(rng.integers(1, min(2, len(rest)) + 1)),
                                                   replace=False)]
        max_len = int(rng.integers(0, K + 1)) if q % 5 == 4 else None
        min_value = float(rng.choice([-math.inf, 0.0, -scale]))
        got = oracle.best_routes(robot, prizes, k=k, forbidden=forbidden, required=required, max_len=max_len,
                                 min_value=min_value)
        expected = brute_best(table, robot, prizes, k, forbidden, required, max_len, min_value)
        _check(got, expected, table, robot, tol)


@pytest.mark.parametrize("seed", range(24))
def test_best_routes_equal_brute_force_turn_line(seed):
    N, M, K = _sizes(seed)
    _exercise(make_instance(N, M, K, seed), "turn-line", seed, n_queries=10)


@pytest.mark.parametrize("seed", range(3))
def test_best_routes_equal_brute_force_continuous(seed):
    _exercise(make_instance(2, 5, 3, 50 + seed), "continuous", seed, n_queries=8)


@pytest.mark.parametrize("seed", range(4))
def test_best_routes_with_the_weakest_bound_equal_brute_force(seed):
    """Euclidean bounds prune least: the labelling itself must carry exactness."""
    N, M, K = _sizes(100 + seed)
    _exercise(make_instance(N, M, K, 100 + seed), "turn-line", seed, n_queries=8, bound="euclid")


@pytest.mark.parametrize("case", ["one robot", "more robots than sensors", "line", "m_max 1", "m_max 4"])
def test_best_routes_on_special_instances(case):
    inst = {"one robot": lambda: make_instance(1, 5, 5, 3),
            "more robots than sensors": lambda: make_instance(6, 3, 2, 4),
            "line": lambda: line_instance(2, 6, 4),
            "m_max 1": lambda: make_instance(6, 6, 1, 5),
            "m_max 4": lambda: make_instance(2, 6, 4, 6)}[case]()
    _exercise(inst, "turn-line", 7, n_queries=12)


def test_several_robots_at_once_equal_one_at_a_time():
    inst = make_instance(4, 7, 3, 11)
    planner = make_planner("turn-line", inst)
    table = build_action_table(inst, planner, use_cache=False)
    rng = np.random.default_rng(3)
    scale = float(table.energy_j[:, 1:].mean())
    prizes = rng.normal(scale / 2, scale / 2, size=(4, 7))
    forbidden = [[0], [], [1, 2], []]
    required = [[], [3], [], []]
    min_value = np.array([-np.inf, 0.0, -scale, 0.0])
    together = RouteOracle(inst, planner).best_routes([0, 1, 2, 3], prizes, k=3, forbidden=forbidden,
                                                     required=required, min_value=min_value)
    alone = RouteOracle(inst, planner)
    for r in range(4):
        single = alone.best_routes(r, prizes[r], k=3, forbidden=forbidden[r], required=required[r],
                                   min_value=min_value[r])
        assert [x.seq for x in together[r]] == [x.seq for x in single]
        assert [x.value for x in together[r]] == pytest.approx([x.value for x in single], rel=1e-12)
        assert together[r] and together[r] == sorted(together[r], key=lambda x: -x.value)


@pytest.mark.parametrize("seed", range(6))
def test_hints_never_change_the_answer(seed):
    """Hinted routes (good, bad, forbidden or too long for the query) only seed the search."""
    N, M, K = _sizes(seed)
    table, oracle, rng, scale = _setup(make_instance(N, M, K, 40 + seed), "turn-line", seed)
    for q in range(6):
        robot = int(rng.integers(N))
        prizes = _prizes(rng, scale, M, ["normal", "tied", "negative", "large"][q % 4])
        forbidden = [int(s) for s in rng.choice(M, size=int(rng.integers(0, 2)), replace=False)]
        required = [int(rng.integers(M))] if q % 3 == 2 else []
        max_len = int(rng.integers(1, K + 1)) if q % 2 else None
        hints = [tuple(int(x) for x in rng.choice(M, size=int(rng.integers(1, K + 1)), replace=False))
                 for _ in range(4)]
        hints += [r.seq for r in oracle.best_routes(robot, prizes, k=2) if r.seq]  # good ones, unconstrained
        got = oracle.best_routes(robot, prizes, k=3, forbidden=forbidden, required=required, max_len=max_len,
                                 hints=hints)
        expected = brute_best(table, robot, prizes, 3, forbidden, required, max_len, -math.inf)
        _check(got, expected, table, robot, 1e-9 * scale)


@pytest.mark.parametrize("hints, match", [
    ([(0, 0)], "at most once"), ([(7,)], "out of range"), ([[(0,)], [(1,)]], "one list of routes per robot")])
def test_bad_hints_are_named(hints, match):
    inst = make_instance(3, 5, 2, 1)
    oracle = RouteOracle(inst, make_planner("turn-line", inst))
    robots = [0, 1, 2] if match.startswith("one list") else 0
    prizes = np.zeros((3, 5)) if match.startswith("one list") else np.zeros(5)
    with pytest.raises(ValueError, match=match):
        oracle.best_routes(robots, prizes, hints=hints)


def test_empty_route_and_impossible_requirements():
    inst = make_instance(3, 5, 2, 1)
    oracle = RouteOracle(inst, make_planner("turn-line", inst))
    routes = oracle.best_routes(0, np.full(5, -1.0), k=3)
    assert routes[0] == Route(0, (), 0.0, 0.0) and all(r.value < 0 for r in routes[1:])
    assert oracle.best_routes(0, np.full(5, -1.0), min_value=1e-9) == []
    assert oracle.best_routes(0, np.zeros(5), required=[0, 1, 2]) == []  # more than m_max
    assert oracle.best_routes(0, np.zeros(5), required=[1], forbidden=[1]) == []
    assert oracle.best_routes(0, np.zeros(5), max_len=0, k=5) == [Route(0, (), 0.0, 0.0)]
    only = oracle.best_routes(0, np.zeros(5), required=[3], k=10)
    assert only and all(3 in r.seq for r in only)


def test_label_limit_raises_its_own_error():
    inst = make_instance(3, 9, 4, 2)
    oracle = RouteOracle(inst, make_planner("turn-line", inst))
    with pytest.raises(LabelLimitError, match="max_labels"):
        oracle.best_routes(0, np.full(9, 1e4), k=1, max_labels=8)
    assert oracle.best_routes(0, np.full(9, 1e4), k=1)[0].value > 0
    assert isinstance(LabelLimitError("x"), ValueError)


@pytest.mark.parametrize("kwargs, match", [
    ({"prizes": np.zeros(4)}, "prizes must have shape"),
    ({"prizes": np.array([np.nan] * 5)}, "finite"),
    ({"k": 0}, "k must be"),
    ({"forbidden": [7]}, "forbidden sensors"),
    ({"required": np.zeros(3, dtype=bool)}, "required mask"),
    ({"max_len": -1}, "max_len"),
    ({"robot": 9}, "robot indices"),
])
def test_bad_arguments_are_named(kwargs, match):
    inst = make_instance(3, 5, 2, 1)
    oracle = RouteOracle(inst, make_planner("turn-line", inst))
    args = {"robot": 0, "prizes": np.zeros(5)} | kwargs
    with pytest.raises(ValueError, match=match):
        oracle.best_routes(**args)


def test_completion_bound_is_an_upper_bound_on_every_route_value():
    """The backward DP never promises less than an actual route (independent enumeration)."""
    inst = make_instance(2, 6, 3, 8)
    planner = make_planner("turn-line", inst)
    table = build_action_table(inst, planner, use_cache=False)
    oracle = RouteOracle(inst, planner)
    p_ss, p_home = oracle.bounds.pairs()
    rng = np.random.default_rng(0)
    for r in range(2):
        prizes = rng.normal(20, 30, size=(1, 6))
        f1, _, _ = completion_bounds(prizes, np.ones((1, 6), bool), p_ss, p_home[[r]], 3)
        values = [sum(prizes[0, s] for s in table.sequence(a)) - table.energy_j[r, a] for a in range(table.n_actions)]
        for a in range(1, table.n_actions):
            seq = table.sequence(a)
            bound = prizes[0, seq[0]] - p_home[r, seq[0]] + f1[3 - 1, 0, seq[0]]
            assert values[a] <= bound + 1e-9


def test_pricing_counters_and_warm_memo():
    inst = make_instance(3, 8, 3, 9)
    planner = make_planner("turn-line", inst)
    oracle = RouteOracle(inst, planner)
    prizes = np.full(8, 40.0)
    first = oracle.best_routes(1, prizes, k=5)
    planned = oracle.stats()["segments_planned"]
    assert planned > 0 and oracle.last_pricing["segments_planned"] == planned
    again = oracle.best_routes(1, prizes, k=5)
    assert again == first and oracle.last_pricing["segments_planned"] == 0
    stats = oracle.stats()
    assert stats["pricing"]["calls"] == 2 and stats["pricing"]["labels"] >= 2 * oracle.last_pricing["labels"] > 0
    assert 0 < stats["share_of_possible"] <= 1


def test_pricing_plans_a_small_share_of_all_segments():
    """Dual-like prizes at 5 x 15: the bounds leave most segments unplanned (exactness is tested above)."""
    inst = make_instance(5, 15, 3, 0)
    oracle = RouteOracle(inst, make_planner("turn-line", inst))
    H, robots = 15, np.arange(5)
    r, s = np.repeat(robots, 15), np.tile(np.arange(15), 5)
    single = (oracle.segment_energy(r, H, s, H) + oracle.segment_energy(r, s, H, H + 1)).reshape(5, 15).min(axis=0)
    for lam in (0.5, 0.8, 1.0):
        routes = oracle.best_routes(robots, lam * single, k=5)
        assert all(len(x) == 5 for x in routes)
    assert oracle.stats()["share_of_possible"] < 0.25


@pytest.mark.parametrize("seed", range(4))
def test_route_value_bounds_are_never_below_the_best_route(seed):
    """The labelling-free bound is at least every robot's exact best route value (brute force)."""
    N, M, K = _sizes(seed + 7)
    table, oracle, rng, scale = _setup(make_instance(N, M, K, 60 + seed), "continuous", seed)
    for kind in ("normal", "tied", "negative", "large"):
        prizes = _prizes(rng, scale, M, kind)
        forbidden = [int(s) for s in rng.choice(M, size=int(rng.integers(0, 2)), replace=False)]
        upper = oracle.route_value_bounds(np.arange(N), prizes, forbidden=forbidden)
        for r in range(N):
            best = brute_best(table, r, prizes, 1, forbidden, [], None, -math.inf)[0][0]
            assert upper[r] >= best - 1e-9 * scale


def test_a_deadline_stops_a_long_planner_batch_between_chunks(monkeypatch):
    """Inside best_routes the planner works in chunks and the deadline is checked between them."""
    import mes_bench.routes.oracle as oracle_module
    from mes_bench.routes import PricingTimeout

    monkeypatch.setattr(oracle_module, "PLAN_CHUNK", 4)
    inst = make_instance(3, 9, 3, 5)
    planner = make_planner("turn-line", inst)
    calls = []
    batch = planner.batch

    def counting(starts, goals):
        calls.append(len(starts))
        return batch(starts, goals)

    monkeypatch.setattr(planner, "batch", counting)

    class AfterFirstBatch:  # expires as soon as the planner has been called once
        def expired(self):
            return bool(calls)

    oracle = RouteOracle(inst, planner)
    prizes = np.full(9, 1e3)
    with pytest.raises(PricingTimeout):
        oracle.best_routes([0, 1, 2], prizes, k=3, deadline=AfterFirstBatch())
    assert calls == [4]  # one chunk planned, then the check stopped the batch
    # nothing half-stored: the same oracle answers as a fresh one
    got = oracle.best_routes([0, 1, 2], prizes, k=3)
    fresh = RouteOracle(inst, make_planner("turn-line", inst)).best_routes([0, 1, 2], prizes, k=3)
    assert [[(r.seq, r.value) for r in rs] for rs in got] == [[(r.seq, r.value) for r in rs] for rs in fresh]
    assert oracle._deadline is None  # the search's deadline does not outlive it


def test_an_expired_deadline_stops_best_routes_before_its_bounds_and_plans_nothing():
    """The deadline is checked in the completion bounds and the seeding beam too, not only between levels:
    at 334 x 1000 the bounds and the beam took 1.7 s of a learner's 1 s before the first check."""
    from mes_bench.routes import PricingTimeout
    import mes_bench.routes.pricing as pricing_module

    class Expired:
        def expired(self):
            return True

    inst = make_instance(3, 9, 3, 5)
    oracle = RouteOracle(inst, make_planner("turn-line", inst))
    with pytest.raises(PricingTimeout, match="completion bounds"):
        oracle.best_routes([0, 1, 2], np.full(9, 1e3), k=2, deadline=Expired())
    assert oracle.stats()["segments_planned"] == 0

    class AfterBounds:  # expires once the completion bounds are done: the beam's first check stops it
        def __init__(self):
            self.calls = 0

        def expired(self):
            self.calls += 1
            return self.calls > 1

    with pytest.raises(PricingTimeout, match="seeding beam"):
        oracle.best_routes([0], np.full(9, 1e3), k=2, deadline=AfterBounds())
    assert oracle.stats()["segments_planned"] == 0
    f1, _, _ = pricing_module.completion_bounds(np.ones((1, 3)), np.ones((1, 3), dtype=bool),
                                                np.full((3, 3), 0.5), np.zeros((1, 3)), 2)  # no deadline: runs
    assert f1.shape == (2, 1, 3)


@pytest.mark.parametrize("seed", range(16))
def test_best_routes_with_subset_row_cuts_equal_brute_force(seed):
    """Cut penalties depend on the visited set: the labelling stays exact against brute force."""
    rng = np.random.default_rng(500 + seed)
    M, K = int(rng.integers(4, 9)), int(rng.integers(2, 5))
    inst = make_instance(max(int(rng.integers(1, 4)), -(-M // K)), M, K, seed=seed)
    table, oracle, rng, scale = _setup(inst, "turn-line", seed)
    tol = 1e-9 * scale
    for q in range(6):
        n_cuts = int(rng.integers(1, 8))
        trios = [tuple(int(x) for x in rng.choice(M, 3, replace=False)) for _ in range(n_cuts)]
        duals = -rng.uniform(0, scale, n_cuts) * (rng.random(n_cuts) < 0.8)  # some of dual 0
        cuts = Cuts(np.array(trios), duals, M)
        robot = int(rng.integers(inst.n_robots))
        prizes = _prizes(rng, scale, M, ["normal", "large", "tied"][q % 3])
        k = int(rng.choice([1, 3, 10]))
        required = [int(rng.integers(M))] if q % 3 == 2 else []
        got = oracle.best_routes(robot, prizes, k=k, required=required, cuts=cuts)
        expected = brute_best(table, robot, prizes, k, (), required, None, -math.inf, list(zip(trios, duals)))
        _check(got, expected, table, robot, tol)


def test_bad_cuts_are_named():
    with pytest.raises(ValueError, match="<= 0"):
        Cuts(np.array([[0, 1, 2]]), np.array([1.0]), 4)
    with pytest.raises(ValueError, match="distinct"):
        Cuts(np.array([[0, 1, 1]]), np.array([-1.0]), 4)
    with pytest.raises(ValueError, match="triples"):
        Cuts(np.array([[0, 1, 2]]), np.array([-1.0, -2.0]), 4)


@pytest.mark.parametrize("seed", range(16))
def test_best_routes_within_battery_budgets_equal_brute_force(seed):
    """Energy as a resource (v2 budgets, with stops at the sensors in half the cases): the labelling's
    budget pruning and dominance stay exact against brute force over the budget-filtered table, for
    budgets from below the cheapest tour to above the dearest, including one equal to a tour's energy."""
    from tests.test_budgets import v2

    rng = np.random.default_rng(900 + seed)
    M = int(rng.integers(3, 8))
    K = int(rng.integers(2, min(4, M) + 1))
    N = max(int(rng.integers(1, 4)), -(-M // K))
    base = make_instance(N, M, K, seed=seed)
    dwell = rng.uniform(0, 20, M) if seed % 2 else None
    plain = v2(base, dwell=dwell)
    table0, _, _, scale = _setup(plain, "turn-line", seed)
    e = table0.energy_j[:, 1:]
    batteries = [float(rng.choice([np.quantile(e[r], q) for q in (0.0, 0.2, 0.5, 0.9)] + [e[r].max() * 2]))
                 for r in range(N)]
    batteries[0] = float(table0.energy_j[0, int(rng.integers(1, table0.n_actions))])  # a budget met exactly
    inst = v2(base, batteries=batteries, dwell=dwell)
    table, oracle, rng, scale = _setup(inst, "turn-line", seed)
    assert np.array_equal(table.energy_j, table0.energy_j)  # budgets change no energy
    tol = 1e-9 * scale
    pruned = 0
    for q in range(8):
        robot = int(rng.integers(N))
        prizes = _prizes(rng, scale, M, ["normal", "large", "tied", "negative"][q % 4])
        k = int(rng.choice([1, 3, 10]))
        required = [int(rng.integers(M))] if q % 4 == 2 else []
        got = oracle.best_routes(robot, prizes, k=k, required=required)
        pruned += oracle.last_pricing["pruned_budget"]
        expected = brute_best(table, robot, prizes, k, (), required, None, -math.inf, budget=batteries[robot])
        _check(got, expected, table, robot, tol)
        assert all(r.energy_j <= batteries[robot] for r in got)
    if seed == 0:
        assert pruned > 0  # the resource bound does prune on these budgets
