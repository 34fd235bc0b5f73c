"""The learners on the 10 robot x 20 sensor x m_max 3 table (7,241 actions per robot), and
without a table on ``instances/large/big_50x200.json`` (50 x 200, m_max 5, no partition).

* one iteration of each learner (its ``step`` from a seeded random joint action; for
  ``coalition-br`` one pricing of every pair; for ``cbba`` one bundle-and-consensus
  round from empty bundles);
* one iteration of each game learner in **both modes** at 10 x 20 (table: ``step`` on the
  table game; oracle: ``step_routes`` on the game over routes, the oracle seeded from the table,
  so nothing is planned) and in **oracle mode** at 50 x 200: the iteration after
  ``WARM_ITERATIONS`` iterations from the seeded start (a mid-run state, not the trivial first
  move), with the learner's answer cache emptied before every round, so the round pays its
  oracle calls; a warm-up round plans the segments first (the memo is shared by every learner
  of the module, as the runner shares one oracle per instance). ``extra_info``: robots priced,
  oracle seconds and segments planned in the timed round;
* every solver on the same table, side by side in one run, ``extra_info`` holding the
  gap to ``milp`` (median over the rounds' seeds is not taken: one seed per round).

Run: ``pytest benchmarks/test_bench_learners.py --benchmark-only`` (the 50 x 200 group
plans tens of thousands of segments with the continuous planner first: tens of minutes on
2 cores; ``-k "not 50"`` leaves it out).
"""

from __future__ import annotations

import copy
import functools
from pathlib import Path

import numpy as np
import pytest

from mes_bench.actions import build_action_table
from mes_bench.solving.contract import Budget
from mes_bench.game import Game
from mes_bench.instance import load_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem
from mes_bench.registry import get_solver, solver_class, solver_names
from mes_bench.routes import RouteOracle
from mes_bench.problem import sensor_cost_scale
from mes_bench.solving.learner import Learner

INSTANCE = Path(__file__).resolve().parents[1] / "instances" / "random" / "r10x20_m3.json"
BIG = Path(__file__).resolve().parents[1] / "instances" / "large" / "big_50x200.json"
STEP_LEARNERS = [n for n in solver_names("learner") if issubclass(solver_class(n), Learner)
                 and solver_class(n).step is not Learner.step]
#: Iterations run before the timed one (the penalty ramp is under way, the play not yet settled).
WARM_ITERATIONS = 5


@pytest.fixture(scope="module")
def problem():
    inst = load_instance(INSTANCE)
    p = Problem(build_action_table(inst, make_planner("continuous", inst)), inst.name)
    p.pruned  # noqa: B018  (shared view, built once)
    return p


@pytest.fixture(scope="module")
def problem_with_oracle():
    inst = load_instance(INSTANCE)
    planner = make_planner("continuous", inst)
    table = build_action_table(inst, planner)
    return Problem(table, inst.name, oracle=RouteOracle.from_table(inst, planner, table))


@pytest.fixture(scope="module")
def optimum(problem):
    return get_solver("milp").solve(problem, seed=0, budget=Budget(time_limit_s=120)).energy_j


@pytest.mark.benchmark(group="one iteration, 10 x 7241")
@pytest.mark.parametrize("name", STEP_LEARNERS)
def test_one_iteration(benchmark, problem, name):
    solver = get_solver(name)
    rng = np.random.default_rng(0)
    scale = sensor_cost_scale(problem)
    game = Game(problem, solver.options["utility"], penalty=solver.options["penalty"] * scale)
    a = solver.initial(game, rng)
    state = solver.start(game, a, rng, max_iter=int(solver.options["max_iter"]))
    benchmark(lambda: solver.step(game, a, state, 5, rng))


def _mid_run(name: str, problem, mode: str):
    """A learner, its game and state after :data:`WARM_ITERATIONS` iterations from seed 0."""
    from mes_bench.game import RouteGame

    solver = get_solver(name)
    scale = sensor_cost_scale(problem)
    max_iter = int(solver.options["max_iter"])
    game = Game(problem, solver.options["utility"]) if mode == "table" else RouteGame(problem, solver.options["utility"])
    rng = np.random.default_rng(0)
    a = solver.initial(game, rng)
    state = (solver.start if mode == "table" else solver.start_routes)(game, a, rng, max_iter=max_iter)
    step = solver.step if mode == "table" else solver.step_routes
    for t in range(1, WARM_ITERATIONS + 1):
        game.penalty = solver.penalty_at(t, scale, max_iter)
        a = step(game, a, state, t, rng)
    game.penalty = solver.penalty_at(WARM_ITERATIONS + 1, scale, max_iter)
    return game, lambda st, r: step(game, a, st, WARM_ITERATIONS + 1, r), state, rng


def _time_step(benchmark, problem, name: str, mode: str, rounds: int) -> None:
    game, step, state, rng = _mid_run(name, problem, mode)
    oracle = problem.oracle

    def fresh():
        if mode == "oracle":
            game._cache.clear()  # the round pays its oracle calls
        return (copy.deepcopy(state), copy.deepcopy(rng)), {}

    before = {}

    def timed(st, r):
        if mode == "oracle":
            before.update(priced=game.counters["robots_priced"], oracle_s=game.counters["oracle_s"],
                          planned=oracle.stats()["segments_planned"])
        return step(st, r)

    benchmark.pedantic(timed, setup=fresh, rounds=rounds, iterations=1, warmup_rounds=1)
    if mode == "oracle":
        benchmark.extra_info.update(robots_priced=game.counters["robots_priced"] - before["priced"],
                                    oracle_s=game.counters["oracle_s"] - before["oracle_s"],
                                    segments_planned=oracle.stats()["segments_planned"] - before["planned"])


@pytest.mark.benchmark(group="one iteration, 10 x 20 x 3, table and oracle")
@pytest.mark.parametrize("mode", ["table", "oracle"])
@pytest.mark.parametrize("name", STEP_LEARNERS)
def test_one_iteration_both_modes(benchmark, problem_with_oracle, name, mode):
    _time_step(benchmark, problem_with_oracle, name, mode, rounds=5)


@functools.cache
def _big_problem():
    inst = load_instance(BIG)
    oracle = RouteOracle(inst, make_planner("continuous", inst))
    return Problem(None, inst.name, oracle=oracle)


@pytest.mark.benchmark(group="one iteration, 50 x 200 x 5, oracle")
@pytest.mark.parametrize("name", STEP_LEARNERS)
def test_one_iteration_50x200_oracle(benchmark, name):
    _time_step(benchmark, _big_problem(), name, "oracle", rounds=3)


@pytest.mark.benchmark(group="one iteration, 10 x 7241")
def test_one_iteration_coalition_br(benchmark, problem):
    from mes_bench.solvers.coalition_br import TablePricer

    pricer = TablePricer(problem)
    rng = np.random.default_rng(0)
    masks = np.zeros(problem.n_robots, dtype=np.int64)
    for k, s in enumerate(rng.permutation(problem.n_sensors)):
        masks[k % problem.n_robots] |= np.int64(1) << np.int64(s)
    cost = pricer.costs(masks, np.arange(problem.n_robots))
    I, J = np.triu_indices(problem.n_robots, k=1)
    benchmark(pricer.price, I, J, masks, cost)


@pytest.mark.benchmark(group="one iteration, 10 x 7241")
def test_one_iteration_cbba(benchmark, problem):
    from mes_bench.solvers.cbba import _Market, insertion_table

    ins = insertion_table(problem.table)
    reward = float(problem.energy_j.max() + sensor_cost_scale(problem))
    N, M = problem.n_robots, problem.n_sensors

    def one_round():
        market = _Market(problem, ins, reward, True, np.arange(N), np.arange(M))
        for i in range(N):
            market.build_bundle(i)
        market.consensus()

    benchmark(one_round)


SIDE_BY_SIDE = [n for n in solver_names() if n != "brute-force"]
#: The limit of a solver that runs until its limit whatever it has found (the peers, by default): the
#: others get 120 s, which none needs here.
ANYTIME_LIMIT_S = 1.0


@pytest.mark.benchmark(group="10 x 20 x 3, every solver")
@pytest.mark.parametrize("name", SIDE_BY_SIDE)
def test_solver_side_by_side(benchmark, problem_with_oracle, optimum, name):
    problem = problem_with_oracle  # the table and an oracle seeded from it: the oracle's solvers run too
    solver_class(name).warmup()
    seeds = iter(range(1000))
    slow = name.startswith("milp") or name in ("log-linear", "best-response")
    limit = ANYTIME_LIMIT_S if get_solver(name).is_anytime() else 120.0
    sol = benchmark.pedantic(lambda: get_solver(name).solve(problem, seed=next(seeds), budget=Budget(time_limit_s=limit)),
                             rounds=3 if slow else 5, iterations=1, warmup_rounds=0)
    benchmark.extra_info["time_limit_s"] = limit
    if sol.actions is not None and sol.acceptable:
        benchmark.extra_info["delta"] = abs(sol.energy_j - optimum) / max(sol.energy_j, optimum)
    benchmark.extra_info["acceptable"] = bool(sol.acceptable)
    benchmark.extra_info["status"] = sol.status
