"""The learners on the 10 robot x 20 sensor x m_max 3 table (7,241 actions per robot).

* one iteration of each learner (its ``step`` from a seeded random joint action; for
  ``coalition-br`` one pricing of every pair; for ``cbba`` one bundle-and-consensus
  round from empty bundles);
* every solver on the same table, side by side in one run, ``extra_info`` holding the
  gap to ``milp`` (median over the rounds' seeds is not taken: one seed per round).

Run: ``pytest benchmarks/test_bench_learners.py --benchmark-only``.
"""

from __future__ import annotations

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
from mes_bench.problem import sensor_cost_scale
from mes_bench.solving.learner import Learner

INSTANCE = Path(__file__).resolve().parents[1] / "instances" / "random" / "r10x20_m3.json"
STEP_LEARNERS = [n for n in solver_names("learner") if issubclass(solver_class(n), Learner)
                 and solver_class(n).step is not Learner.step]


@pytest.fixture(scope="module")
def problem():
    inst = load_instance(INSTANCE)
    p = Problem(build_action_table(inst, make_planner("continuous", inst)), inst.name)
    p.pruned  # noqa: B018  (shared view, built once)
    return p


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


@pytest.mark.benchmark(group="one iteration, 10 x 7241")
def test_one_iteration_coalition_br(benchmark, problem):
    from mes_bench.solvers.coalition_br import _TablePricer

    pricer = _TablePricer(problem)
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


@pytest.mark.benchmark(group="10 x 20 x 3, every solver")
@pytest.mark.parametrize("name", SIDE_BY_SIDE)
def test_solver_side_by_side(benchmark, problem, optimum, name):
    solver_class(name).warmup()
    seeds = iter(range(1000))
    slow = name.startswith("milp") or name in ("log-linear", "best-response")
    sol = benchmark.pedantic(lambda: get_solver(name).solve(problem, seed=next(seeds), budget=Budget(time_limit_s=120)),
                             rounds=3 if slow else 5, iterations=1, warmup_rounds=0)
    if sol.actions is not None and sol.acceptable:
        benchmark.extra_info["gap"] = abs(sol.energy_j - optimum) / max(sol.energy_j, optimum)
    benchmark.extra_info["acceptable"] = bool(sol.acceptable)
    benchmark.extra_info["status"] = sol.status
