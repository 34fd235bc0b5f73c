"""The learners in oracle mode (no action table) against table mode, on the same seeds.

Deterministic learners (best response under every reading, fictitious play and the geometric
FPs under ``marginal``) and JSFP of Marden et al. (whose draws are the same in both modes) must
follow the same trajectory: the same trace of team energies, iteration for iteration, the same
final plan and status. To keep the suite cheap each learner runs on one of the small shapes (the
shapes rotate over the learners) with a short penalty ramp and patience (:data:`FAST`): the
comparison is as strict, the runs shorter. The softmax learners (``jsfp-inertia``, ``log-linear``) draw over the
``top_k`` best routes in oracle mode: with ``top_k`` covering every action they too follow the
table mode's trajectory, which checks the candidates' order and the draw. Each learner's first
move is also checked against brute force over the table.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mes_bench.actions import build_action_table
from mes_bench.game import Game, RouteGame
from mes_bench.instance import load_instance
from mes_bench.paths import make_planner
from mes_bench.problem import NoTableError, Problem, sensor_cost_scale
from mes_bench.registry import get_solver, solver_names, solver_spec
from mes_bench.routes import RouteOracle
from mes_bench.solving.contract import Budget
import mes_bench.solving.learner as learner_module
from mes_bench.solving.learner import Learner
from mes_bench.testing import small_problem
from tests.helpers import PAPER

#: cbba and the coalition-br family (coalition-br, coalition-rr) have tests of their own (no patience or ramp).
LEARNERS = [n for n in solver_names("learner") if n != "cbba" and solver_spec(n).cls.__name__ != "CoalitionBR"]
DETERMINISTIC = ["best-response", "fictitious-play", "geometric-fp-0.3", "geometric-fp-0.1", "geometric-fp-0.05"]
SAME_DRAWS = ["jsfp-marden", "jsfp-marden-fading"]
SOFTMAX = ["jsfp-inertia", "log-linear"]
SHAPES = [(3, 5, 2, 21), (4, 7, 2, 22), (3, 6, 3, 23)]
#: Short runs: the ramp ends at iteration 4, convergence after 3 unchanged iterations.
FAST = {"penalty_ramp": 4, "patience": 3}


@pytest.fixture(scope="module")
def problems():
    return [small_problem(*s[:3], seed=s[3]) for s in SHAPES]


@pytest.fixture(scope="module")
def paper_cases():
    out = []
    for case in ("case1", "case2"):
        inst = load_instance(PAPER / f"{case}.json")
        planner = make_planner("continuous", inst)
        oracle = RouteOracle(inst, planner)
        out.append(Problem(build_action_table(inst, planner, use_cache=False, oracle=oracle), inst.name, oracle=oracle))
    return out


def _both(name, problem, seed, **options):
    options = {**FAST, **options}
    budget = Budget(time_limit_s=120, max_iter=40)
    table = get_solver(name, actions="table", **options).solve(problem, seed=seed, budget=budget)
    oracle = get_solver(name, actions="oracle", **options).solve(problem, seed=seed, budget=budget)
    return table, oracle


def _assert_same_run(table, oracle):
    assert table.info["actions"] == "table" and oracle.info["actions"] == "oracle"
    np.testing.assert_array_equal(oracle.trace_energy, table.trace_energy)
    np.testing.assert_array_equal(oracle.trace_acceptable, table.trace_acceptable)
    assert oracle.tours == table.tours
    assert (oracle.status, oracle.iterations, oracle.converged_at) == (table.status, table.iterations, table.converged_at)
    assert oracle.energy_j == table.energy_j and oracle.info["nash"] == table.info["nash"]


@pytest.mark.parametrize("k,name", list(enumerate(DETERMINISTIC + SAME_DRAWS)))
def test_oracle_mode_follows_the_table_modes_trajectory(k, name, problems):
    _assert_same_run(*_both(name, problems[k % len(problems)], seed=k))


@pytest.mark.parametrize("k,utility", list(enumerate(["paper", "paper-gated", "paper-global"])))
def test_best_response_follows_the_table_under_the_papers_readings(k, utility, problems):
    _assert_same_run(*_both("best-response", problems[k], seed=k, utility=utility))


@pytest.mark.parametrize("k,name", list(enumerate(["fictitious-play", "geometric-fp-0.1"])))
def test_fictitious_play_with_the_random_play_prior_follows_the_table(k, name, problems):
    _assert_same_run(*_both(name, problems[k], seed=k, prior="random-play"))


@pytest.mark.parametrize("k,name", list(enumerate(["best-response", "fictitious-play", "geometric-fp-0.1",
                                                   "jsfp-marden"])))
def test_the_paper_cases_give_the_same_runs_in_both_modes(k, name, paper_cases):
    _assert_same_run(*_both(name, paper_cases[k % 2], seed=k))


@pytest.mark.parametrize("k,name", list(enumerate(SOFTMAX)))
def test_softmax_learners_over_every_action_draw_as_the_table_does(k, name, problems):
    """``top_k`` at least the number of actions: the candidates are every action, in row order."""
    problem = problems[k]
    _assert_same_run(*_both(name, problem, seed=k, top_k=problem.n_actions))


@pytest.mark.parametrize("name", SOFTMAX)
def test_softmax_learners_with_few_candidates_still_return_valid_runs(name, problems):
    """The default ``top_k`` is an approximation: a valid, reproducible run, its own energy right."""
    problem = problems[2]
    budget = Budget(time_limit_s=60, max_iter=20)
    a = get_solver(name, actions="oracle", **FAST).solve(problem, seed=5, budget=budget)
    b = get_solver(name, actions="oracle", **FAST).solve(problem, seed=5, budget=budget)
    assert a.tours == b.tours and np.array_equal(a.trace_energy, b.trace_energy)
    assert a.energy_j == pytest.approx(problem.tours_energy(a.tours), rel=1e-12)
    assert len(a.trace_energy) == a.iterations and a.status in ("converged", "max_iter")


@pytest.mark.parametrize("utility", ["marginal", "paper", "paper-gated", "paper-global"])
def test_the_first_best_response_is_a_brute_force_maximiser(utility, problems):
    """One step in oracle mode: each robot's new route maximises its utility over the whole table."""
    solver = get_solver("best-response", utility=utility)
    for problem in problems:
        scale = sensor_cost_scale(problem)
        table_game = Game(problem, utility, penalty=solver.penalty_at(1, scale, 200))
        game = RouteGame(problem, utility, penalty=table_game.penalty)
        rng = np.random.default_rng(0)
        a = rng.integers(problem.n_actions, size=problem.n_robots)
        new = solver.step_routes(game, game.initial(a), {}, 1, rng)
        for i, route in enumerate(new):
            u = table_game.utilities(i, a)
            assert u[problem.table.index_of(route)] >= u.max() - 1e-12 * max(1.0, abs(u.max()))


def test_the_first_fictitious_play_move_is_the_best_reply_to_uniform_opponents(problems):
    """Against a brute-force expectation over every joint action of uniformly playing opponents."""
    problem = problems[0]
    # the learning rule's first move itself: no finishing rounds after the single iteration
    solver = get_solver("fictitious-play", penalty_schedule="fixed", finish="none")
    C = solver.options["penalty"] * sensor_cost_scale(problem)
    t = problem.table
    n, N, M = problem.n_actions, problem.n_robots, problem.n_sensors
    visits = np.zeros((n, M))
    for x in range(n):
        visits[x, t.sequence(x)] = 1
    expected = []
    for i in range(N):  # E[g(s)] over every joint action of the others, each of weight n^-(N-1)
        g = np.zeros(M)
        for combo in itertools.product(range(n), repeat=N - 1):
            c = visits[list(combo)].sum(axis=0)
            g += np.where(c == 0, 1.0, np.where(c == 1, -1.0, 0.0))
        g /= n ** (N - 1)
        u = -t.energy_j[i] + C * (visits @ g)
        expected.append(tuple(t.sequence(int(np.argmax(u)))))
    sol = solver.solve(Problem(None, problem.name, oracle=problem.oracle), seed=0, budget=Budget(max_iter=1))
    assert sol.info["actions"] == "oracle" and sol.tours == expected


def test_modes_flags_and_reasons(problems):
    problem = problems[0]
    bare = Problem(None, problem.name, oracle=problem.oracle)
    auto, table, oracle = (get_solver("jsfp-marden", actions=m) for m in ("auto", "table", "oracle"))
    assert (auto.needs_table, auto.prefers_table) == (False, True)
    assert (table.needs_table, table.prefers_table) == (True, False)
    assert (oracle.needs_table, oracle.prefers_table) == (False, False)
    assert auto.mode(problem) == "table" and auto.mode(bare) == "oracle" and oracle.mode(problem) == "oracle"
    with pytest.raises(NoTableError):
        table.mode(bare)
    assert "no action table" in table.skip(bare)
    with pytest.raises(ValueError, match="actions must be one of"):
        get_solver("log-linear", actions="rows")
    with pytest.raises(ValueError, match="top_k"):
        get_solver("jsfp-inertia", top_k=0)
    for name in ("best-response", "log-linear"):
        assert get_solver(name, utility="paper-gated").skip(bare) is None


@pytest.mark.parametrize("name", ["fictitious-play", "geometric-fp-0.3", "jsfp-marden", "jsfp-inertia"])
def test_readings_without_a_route_best_response_enumerate_routes_through_the_oracle(problems, name, monkeypatch):
    """The paper's readings of FP, GFP and the JSFPs in oracle mode: every route enumerated through
    the oracle (no table read), the table mode's game, so the same run; past the limit a reason."""
    problem = problems[0]
    bare = Problem(None, problem.name, oracle=problem.oracle)
    solver = get_solver(name, utility="paper", actions="oracle")
    assert solver.skip(problem) is None and solver.skip(bare) is None and solver.enumerates(bare)
    budget = Budget(max_iter=30)
    on_oracle = solver.solve(bare, seed=4, budget=budget)
    on_table = get_solver(name, utility="paper", actions="table").solve(problem, seed=4, budget=budget)
    assert not bare.table_built and on_oracle.info["enumerated"] and on_oracle.info["actions"] == "oracle"
    assert on_oracle.tours == on_table.tours and on_oracle.energy_j == on_table.energy_j
    assert on_oracle.iterations == on_table.iterations and on_oracle.status == on_table.status
    assert list(on_oracle.trace_energy) == list(on_table.trace_energy)
    assert not get_solver(name, utility="marginal", actions="oracle").enumerates(bare)
    monkeypatch.setattr(learner_module, "ENUMERATE_LIMIT", bare.n_robots * bare.n_actions - 1)
    reason = solver.skip(bare)
    assert reason and "not linear" in reason and "robot-routes" in reason
    with pytest.raises(ValueError, match="no route best response"):
        solver.solve(bare, seed=0, budget=Budget(max_iter=2))


@pytest.mark.parametrize("name", LEARNERS)
def test_every_learner_runs_without_a_table_and_reports_its_oracle_use(name):
    problem = small_problem(3, 7, 3, seed=31, table=False)
    sol = get_solver(name, **FAST).solve(problem, seed=2, budget=Budget(time_limit_s=60, max_iter=15))
    assert not problem.table_built and sol.actions is None and len(sol.tours) == problem.n_robots
    assert sol.info["actions"] == "oracle"
    assert sol.energy_j == pytest.approx(problem.tours_energy(sol.tours), rel=1e-12)
    assert sol.acceptable == problem.tours_acceptable(sol.tours)
    use = sol.info["oracle"]
    assert use["robots_priced"] >= 1 and use["oracle_s"] >= 0 and use["segments_planned"] > 0
    assert isinstance(sol.info["nash"], bool)
    if sol.info["nash"]:  # an independent check of the claim: brute force over the table
        table = build_action_table(problem.oracle.instance, make_planner("turn-line", problem.oracle.instance),
                                   use_cache=False)
        full = Problem(table, problem.name)
        solver = get_solver(name, **FAST)
        penalty = solver.penalty_at(15, sensor_cost_scale(full), 15)
        assert Game(full, solver.options["utility"], penalty).is_nash(full.rows_of(sol.tours))


@pytest.mark.parametrize("name", ["best-response", "log-linear"])
def test_oracle_mode_respects_the_time_limit(name):
    """A cold oracle at 8 x 24 (m_max 4): the run stops at the limit with the last whole iteration.

    The iteration cap is out of reach (a cycling best response answers from the oracle's
    cache: 200 iterations take 0.2 s here), so the clock is what stops the run.
    """
    import time

    problem = small_problem(8, 24, 4, seed=3, table=False)
    t0 = time.perf_counter()
    sol = get_solver(name).solve(problem, seed=0, budget=Budget(time_limit_s=0.5, max_iter=10 ** 7))
    wall = time.perf_counter() - t0
    assert sol.status in ("time_limit", "converged") and len(sol.trace_energy) == sol.iterations
    # the sensor cost scale and the iteration under way are not interruptible
    assert wall < 0.5 + 10.0, wall
    assert sol.energy_j == pytest.approx(problem.tours_energy(sol.tours), rel=1e-12)


def test_learner_subclasses_without_an_oracle_step_say_so():
    class TableOnly(Learner):
        name = "table-only"

        def step(self, game, a, state, t, rng):
            return a

    problem = small_problem(2, 3, 2, seed=1, table=False)
    with pytest.raises(NotImplementedError):
        TableOnly().solve(problem, seed=0, budget=Budget(max_iter=2))


def test_an_enumeration_through_the_oracle_stops_at_the_time_limit():
    """The paper's reading in oracle mode on a cold oracle: planning the routes stops between
    planner chunks once the limit has passed, status ``time_limit`` and no plan."""
    cold = small_problem(8, 24, 3, seed=8, table=False)
    sol = get_solver("fictitious-play", utility="paper", actions="oracle").solve(
        cold, seed=0, budget=Budget(time_limit_s=1e-3))
    assert sol.status == "time_limit" and sol.tours is None and sol.info["enumerated"]
    assert "enumerating routes" in sol.info["reason"]
    full = small_problem(8, 24, 3, seed=8, table=False)
    build_action_table(full.oracle.instance, full.oracle.planner, use_cache=False, oracle=full.oracle)
    assert cold.oracle.stats()["segments_planned"] < full.oracle.stats()["segments_planned"]
