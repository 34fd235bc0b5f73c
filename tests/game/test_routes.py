"""The game over routes against the game over table rows, brute force and enumeration.

Every quantity of :class:`mes_bench.game.RouteGame` is checked against an independent
computation: ranks against the table's own row order, the uniform prior's closed form against
counting the table, the Poisson-binomial expectation against enumerating the opponents' joint
plays, and values, best replies, candidates and the Nash check against the table game's
vectorised utilities of *every* action (:class:`mes_bench.game.Game`).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from mes_bench.actions import count_actions, enumerate_sequences
from mes_bench.game import UTILITIES, Game, OutOfTime, RouteGame
from mes_bench.game import routes as game_routes
from mes_bench.game.routes import (expected_sensor_terms, leave_one_out_counts, rank, uniform_visit_probability,
                                   unrank, visit_count)
from mes_bench.instance import load_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem
from mes_bench.routes import RouteOracle
from mes_bench.testing import small_problem
from tests.helpers import PAPER

SHAPES = [(3, 5, 2, 1), (3, 6, 3, 2), (2, 4, 4, 4), (4, 3, 1, 5)]


@pytest.fixture(scope="module", params=SHAPES, ids=lambda s: "x".join(map(str, s[:3])))
def problem(request):
    return small_problem(*request.param[:3], seed=request.param[3])


def _joints(problem, rng, count):
    """Random joint actions (table rows), with a few structured ones: all empty, a partition."""
    out = [rng.integers(problem.n_actions, size=problem.n_robots) for _ in range(count)]
    out.append(np.zeros(problem.n_robots, dtype=np.int64))
    t = problem.table
    parts = [[] for _ in range(problem.n_robots)]
    for s in range(problem.n_sensors):
        parts[s % problem.n_robots].append(s)
    if all(len(p) <= problem.m_max for p in parts):
        out.append(np.array([t.index_of(p) for p in parts]))
    return out


# -- ranks and the uniform prior --------------------------------------------------------------------
@pytest.mark.parametrize("M,m", [(1, 1), (3, 1), (4, 4), (5, 3), (6, 2), (7, 3)])
def test_unrank_and_rank_follow_the_tables_row_order(M, m):
    seqs = enumerate_sequences(M, m)
    assert len(seqs) == count_actions(M, m)
    for row, seq in enumerate(seqs):
        route = tuple(int(s) for s in seq if s >= 0)
        assert unrank(row, M, m) == route
        assert rank(route, M, m) == row
    with pytest.raises(ValueError, match="not an action row"):
        unrank(len(seqs), M, m)
    with pytest.raises(ValueError, match="distinct sensors"):
        rank((0, 0), M, m)


def test_ranks_are_exact_beyond_64_bits():
    M, m = 200, 12
    n = count_actions(M, m)
    assert n > 2**64
    for row in (0, 1, 200, n // 3, n - 1):
        assert rank(unrank(row, M, m), M, m) == row
    assert unrank(n - 1, M, m) == tuple(range(M - 1, M - 1 - m, -1))  # the last permutation


@pytest.mark.parametrize("M,m", [(1, 1), (4, 2), (4, 3), (6, 3), (5, 5)])
def test_uniform_visit_probability_counts_the_table(M, m):
    seqs = enumerate_sequences(M, m)
    for s in range(M):
        assert int(np.sum(np.any(seqs == s, axis=1))) == visit_count(M, m)
    assert uniform_visit_probability(M, m) == visit_count(M, m) / len(seqs)


# -- expectations against independent opponents --------------------------------------------------------
def test_leave_one_out_counts_equal_enumeration_of_the_others_visits():
    rng = np.random.default_rng(0)
    p = rng.random((5, 4))
    p[1, 0] = 1.0  # certain visits and certain absences, where division-based formulas fail
    p[2, 0] = 1.0
    p[3, 1] = 0.0
    p[0, 2] = 1.0
    none, one = leave_one_out_counts(p)
    N, M = p.shape
    for i in range(N):
        others = [j for j in range(N) if j != i]
        for s in range(M):
            p0 = p1 = 0.0
            for visits in itertools.product((0, 1), repeat=len(others)):
                w = math.prod(p[j, s] if v else 1.0 - p[j, s] for j, v in zip(others, visits))
                p0 += w * (sum(visits) == 0)
                p1 += w * (sum(visits) == 1)
            assert none[i, s] == pytest.approx(p0, abs=1e-14)
            assert one[i, s] == pytest.approx(p1, abs=1e-14)


def test_expected_sensor_terms_equal_enumeration_of_the_opponents_joint_plays(problem):
    """E[g_i(s)] from route beliefs p_j(s) = sigma_j(routes containing s) vs every joint play."""
    rng = np.random.default_rng(1)
    t = problem.table
    N, M = problem.n_robots, problem.n_sensors
    beliefs = []  # sparse mixed strategies: 1 to 3 routes each
    for _ in range(N):
        rows = rng.choice(problem.n_actions, size=rng.integers(1, 4), replace=False)
        w = rng.random(len(rows))
        beliefs.append(dict(zip(rows.tolist(), (w / w.sum()).tolist())))
    p = np.zeros((N, M))
    for j, b in enumerate(beliefs):
        for row, w in b.items():
            p[j, t.sequence(row)] += w
    terms = expected_sensor_terms(p)
    for i in range(N):
        others = [j for j in range(N) if j != i]
        expected = np.zeros(M)
        for combo in itertools.product(*(beliefs[j].items() for j in others)):
            w = math.prod(x[1] for x in combo)
            c = np.zeros(M, dtype=int)
            for row, _ in combo:
                c[t.sequence(row)] += 1
            expected += w * np.where(c == 0, 1.0, np.where(c == 1, -1.0, 0.0))
        np.testing.assert_allclose(terms[i], expected, rtol=0, atol=1e-12)


# -- the game against the table game ---------------------------------------------------------------------
def test_initial_routes_and_team_quantities_equal_the_table_games(problem):
    rng = np.random.default_rng(2)
    table_game, game = Game(problem), RouteGame(problem)
    for a in _joints(problem, rng, 20):
        routes = game.initial(a)
        assert list(routes) == problem.tours_of(a)
        np.testing.assert_array_equal(game.counts(routes), table_game.counts(a))
        assert game.energy(routes) == table_game.energy(a)  # bit for bit: the same segments, summed alike
        assert game.acceptable(routes) == table_game.acceptable(a)
        for i in range(problem.n_robots):
            np.testing.assert_array_equal(game.others(i, routes), table_game.others(i, a))
        np.testing.assert_array_equal(game.others_all(routes), [table_game.others(i, a) for i in range(problem.n_robots)])


@pytest.mark.parametrize("utility", UTILITIES)
def test_values_best_replies_candidates_and_nash_equal_the_table_games(problem, utility):
    """Against the table game's utilities of every action: exact, under every reading."""
    rng = np.random.default_rng(3)
    penalty = 40.0
    table_game = Game(problem, utility, penalty=penalty)
    game = RouteGame(problem, utility, penalty=penalty)
    np.testing.assert_array_equal(game.P, table_game.P)
    assert game.P_exact
    seqs = [tuple(problem.table.sequence(x)) for x in range(problem.n_actions)]
    for n, a in enumerate(_joints(problem, rng, 4)):
        routes = game.initial(a)
        assert game.is_nash(routes) == table_game.is_nash(a)
        assert game.potential(routes) == pytest.approx(table_game.potential(a), rel=1e-12, abs=1e-12)
        for i in range(problem.n_robots):
            u = table_game.utilities(i, a)
            for x in rng.choice(problem.n_actions, size=6):
                assert game.utility_of(i, seqs[x], routes) == pytest.approx(u[x], rel=1e-12, abs=1e-12)
            best, value, cur = game.best_reply(i, routes)
            assert cur == pytest.approx(u[a[i]], rel=1e-12, abs=1e-12)
            assert value == pytest.approx(u.max(), rel=1e-12, abs=1e-12)
            assert u[problem.table.index_of(best)] == pytest.approx(u.max(), rel=1e-12, abs=1e-12)
            if n > 1:  # candidates on two joint actions (each robot's top_routes: several queries)
                continue
            k = min(4, problem.n_actions)
            top = game.top_routes(i, routes, k)
            assert len(top) == k and len({r for r, _ in top}) == k
            np.testing.assert_allclose([v for _, v in top], np.sort(u)[::-1][:k], rtol=1e-12, atol=1e-12)
            for r, v in top:
                assert u[problem.table.index_of(r)] == pytest.approx(v, rel=1e-12, abs=1e-12)


def test_best_linear_is_the_argmax_over_the_table_for_any_terms(problem):
    """Averaged or expected terms (any real numbers): the best route is a table maximiser."""
    rng = np.random.default_rng(4)
    C = 30.0
    table_game, game = Game(problem), RouteGame(problem)
    for _ in range(5):
        terms = rng.uniform(-1, 1, size=(problem.n_robots, problem.n_sensors))
        a = rng.integers(problem.n_actions, size=problem.n_robots)
        routes = game.initial(a)
        for i, (best, value, cur) in enumerate(game.best_linear(routes, terms, C)):
            u = table_game.marginal_from_terms(i, terms[i], C)
            assert cur == pytest.approx(u[a[i]], rel=1e-12, abs=1e-9)
            assert value == pytest.approx(u.max(), rel=1e-12, abs=1e-9)
            assert u[problem.table.index_of(best)] == pytest.approx(u.max(), rel=1e-12, abs=1e-9)
        tops = game.top_linear(range(problem.n_robots), terms, C, 3)
        for i, top in enumerate(tops):
            u = table_game.marginal_from_terms(i, terms[i], C)
            np.testing.assert_allclose([v for _, v in top], np.sort(u)[::-1][:3], rtol=1e-12, atol=1e-9)


def test_the_paper_cases_best_replies_equal_the_tables_under_every_reading():
    for case in ("case1", "case2"):
        inst = load_instance(PAPER / f"{case}.json")
        planner = make_planner("continuous", inst)
        oracle = RouteOracle(inst, planner)
        from mes_bench.actions import build_action_table

        problem = Problem(build_action_table(inst, planner, use_cache=False, oracle=oracle), inst.name, oracle=oracle)
        rng = np.random.default_rng(5)
        for utility in UTILITIES:
            table_game, game = Game(problem, utility, penalty=100.0), RouteGame(problem, utility, penalty=100.0)
            for a in _joints(problem, rng, 2):
                routes = game.initial(a)
                assert game.is_nash(routes) == table_game.is_nash(a)
                for i in range(problem.n_robots):
                    u = table_game.utilities(i, a)
                    best, value, _ = game.best_reply(i, routes)
                    assert value == pytest.approx(u.max(), rel=1e-12, abs=1e-12)
                    assert u[problem.table.index_of(best)] == pytest.approx(u.max(), rel=1e-12, abs=1e-12)


def test_p_hat_is_a_real_routes_energy_below_the_maximum(monkeypatch):
    problem = small_problem(3, 6, 3, seed=7)
    exact = RouteGame(problem, "paper").P
    monkeypatch.setattr(game_routes, "P_EXACT_LIMIT", 0)
    game = RouteGame(problem, "paper")
    p_hat = game.P
    assert game.P_exact is False
    E = problem.table.energy_j
    for i in range(problem.n_robots):
        assert 0 < p_hat[i] <= exact[i]
        assert np.any(E[i] == p_hat[i])           # the exact energy of some action
        assert p_hat[i] >= np.median(E[i])          # and an expensive one


def test_answers_are_cached_and_the_deadline_stops_only_new_queries():
    problem = small_problem(3, 6, 3, seed=8)

    class Expired:
        value = False

        def expired(self):
            return self.value

    deadline = Expired()
    game = RouteGame(problem, penalty=50.0, deadline=deadline)
    routes = game.initial(np.array([1, 2, 3]))
    first = game.best_replies(routes)
    calls = game.counters["oracle_calls"]
    assert game.best_replies(routes) == first and game.counters["oracle_calls"] == calls
    assert game.counters["cache_hits"] >= problem.n_robots
    deadline.value = True
    assert game.is_nash(routes) in (True, False)  # cached: answered past the deadline
    with pytest.raises(OutOfTime):
        game.best_replies(game.initial(np.array([4, 5, 6])))


def test_a_problem_without_an_oracle_has_no_route_game():
    problem = small_problem(2, 3, 2, seed=1)
    with pytest.raises(ValueError, match="route oracle"):
        RouteGame(Problem(problem.table, "bare"))


def test_a_deadline_that_expires_inside_an_oracle_query_stops_it():
    """The game hands its deadline down to the oracle's search (checked before each level of routes).

    A clock that is still running when the game checks it, and has run out by the first level of
    the search: the query raises ``OutOfTime`` (before: it ran to its end, however long).
    """
    class RunsOutAfter:
        def __init__(self, checks):
            self.checks = checks

        def expired(self):
            self.checks -= 1
            return self.checks < 0

    problem = small_problem(3, 6, 3, seed=2, table=False)
    prizes = np.full((1, problem.n_sensors), 500.0)
    game = RouteGame(problem, "marginal", penalty=1.0, deadline=RunsOutAfter(1))
    with pytest.raises(OutOfTime, match="inside an oracle query"):
        game.best_prized([0], prizes)
    # with time left throughout, the same query answers
    assert RouteGame(problem, "marginal", penalty=1.0, deadline=RunsOutAfter(10 ** 6)).best_prized([0], prizes)[0]
