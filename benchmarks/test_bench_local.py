"""The local-search and market solvers with and without the action table.

* ``coalition-br`` on ``instances/random/r10x20_m3.json`` (continuous planner), seeds
  0-19, one seed per round: table mode, and oracle mode on an oracle seeded from the
  table (every segment known: what oracle mode costs beyond planning); ``extra_info``
  holds the median and largest gap to ``milp`` over the rounds run.
* ``greedy`` and ``cbba`` there, both modes.
* One pricing of every candidate pair of ``coalition-br`` in oracle mode on
  ``instances/large/big_50x200.json`` (m_max 5, no partition; warm: the same pricing run
  once untimed; the pair answers are forgotten before each round, the set energies are
  not), from a seeded random acceptable partition; ``extra_info`` holds the pricer's work
  counters per round.
* ``coalition-br`` on a cold ``big_50x200`` (no partition, oracle, a fresh route oracle each
  round) under a 5 s time limit: the solve's wall time must stay within ``1.2 x 5 + 0.5`` s
  (issue 11); ``extra_info`` holds the energy, the moves and the restarts of each round.
* ``coalition-rr`` (coalition-br with the ruin-and-recreate presolve) on a cold ``big_50x200``,
  seeds 0-4, one per round (a fresh route oracle each), 60 s limit: ``extra_info`` holds each
  round's wall, energy and its gap (Delta) to :data:`BIG_OPTIMUM_J`, ``branch-price``'s proven
  optimum of that instance (README, "Exact methods without enumeration": 532 s to prove, so not
  re-proved here; ``benchmarks/test_bench_exact.py`` times its proof of 1%).

Run: ``pytest benchmarks/test_bench_local.py --benchmark-only``.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from mes_bench.actions import build_action_table
from mes_bench.bench.cell import warm_oracle
from mes_bench.instance import load_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem
from mes_bench.registry import get_solver
from mes_bench.routes import RouteOracle
from mes_bench.solving.contract import Budget
from tests.helpers import REPO

R10 = REPO / "instances" / "random" / "r10x20_m3.json"
BIG = REPO / "instances" / "large" / "big_50x200.json"
SEEDS = 20
#: ``branch-price``'s proven optimum of ``big_50x200`` without the partition, J (README).
BIG_OPTIMUM_J = 10672.19


@functools.cache
def r10() -> dict:
    inst = load_instance(R10)
    planner = make_planner("continuous", inst)
    table = build_action_table(inst, planner)
    with_table = Problem(table, inst.name, oracle=RouteOracle.from_table(inst, planner, table))
    without = Problem(None, inst.name, oracle=RouteOracle.from_table(inst, planner, table))
    optimum = get_solver("milp").solve(with_table, seed=0, budget=Budget(time_limit_s=120)).energy_j
    return {"table": with_table, "oracle": without, "optimum": optimum}


def _gaps(benchmark, gaps):
    """The runs' ratios ``E / opt - 1`` (docs/running.md), median and largest."""
    benchmark.extra_info["median_above_opt"] = float(np.median(gaps))
    benchmark.extra_info["max_above_opt"] = float(np.max(gaps))


@pytest.mark.benchmark(group="r10x20_m3, table vs oracle")
@pytest.mark.parametrize("mode", ["table", "oracle"])
@pytest.mark.parametrize("name", ["coalition-br", "greedy", "cbba"])
def test_r10x20(benchmark, name, mode):
    case = r10()
    problem, optimum = case[mode], case["optimum"]
    seeds = iter(range(SEEDS))
    gaps = []

    def run():
        sol = get_solver(name, actions=mode).solve(problem, seed=next(seeds), budget=Budget(time_limit_s=60))
        gaps.append(sol.energy_j / optimum - 1)
        return sol

    rounds = SEEDS if name == "coalition-br" else 3
    benchmark.pedantic(run, rounds=rounds, iterations=1, warmup_rounds=0)
    _gaps(benchmark, gaps)


@pytest.mark.benchmark(group="big_50x200, one pricing of every candidate pair (oracle)")
def test_pair_pricing_big(benchmark):
    from mes_bench.solvers.coalition_br import OraclePricer, neighbour_pairs
    from mes_bench.solvers.coalition_br.store import SetStore

    inst = load_instance(BIG)
    problem = Problem(None, inst.name, oracle=RouteOracle(inst, make_planner("continuous", inst)))
    N, M, K = problem.n_robots, problem.n_sensors, problem.m_max
    rng = np.random.default_rng(0)
    owner = rng.permutation(np.repeat(np.arange(N), K))[:M]
    pricer = OraclePricer(problem)
    sets = pricer.from_sets([tuple(np.flatnonzero(owner == r).tolist()) for r in range(N)])
    cost = pricer.costs(sets, np.arange(N))
    I, J = neighbour_pairs(problem, 10)
    pricer.price(I, J, sets, cost)  # warm: segments planned, set energies memoised by SetCosts

    def fresh_store():  # each round decides every split again: only SetCosts' energies are warm
        pricer.store = SetStore(K)

    before = dict(pricer.stats())
    benchmark.pedantic(pricer.price, args=(I, J, sets, cost), setup=fresh_store, rounds=5, iterations=1)
    after = pricer.stats()
    benchmark.extra_info.update({"pairs": int(len(I)), **{k: (v - before[k]) / 5 for k, v in after.items()}})


@pytest.mark.benchmark(group="big_50x200, coalition-br under a 5 s limit (cold oracle)")
def test_coalition_br_big_time_limit(benchmark):
    from mes_bench.registry import solver_class

    inst = load_instance(BIG)
    solver_class("coalition-br").warmup()
    warm_oracle(RouteOracle(inst, make_planner("continuous", inst)))  # the planner's kernels, outside the rounds
    walls, runs = [], []

    def run():
        problem = Problem(None, inst.name, oracle=RouteOracle(inst, make_planner("continuous", inst)))
        sol = get_solver("coalition-br", actions="oracle").solve(problem, seed=0, budget=Budget(time_limit_s=5))
        walls.append(sol.build_s + sol.solve_s)
        runs.append({"energy_j": sol.energy_j, "moves": sol.info["moves"], "restarts_run": sol.info["restarts_run"]})
        return sol

    sol = benchmark.pedantic(run, rounds=2, iterations=1, warmup_rounds=0)
    benchmark.extra_info.update({"walls_s": walls, "runs": runs})
    assert sol.acceptable
    assert max(walls) <= 1.2 * 5 + 0.5


@pytest.mark.benchmark(group="big_50x200, coalition-rr (cold oracle, 60 s limit)")
def test_coalition_rr_big(benchmark):
    from mes_bench.registry import solver_class

    inst = load_instance(BIG)
    solver_class("coalition-rr").warmup()
    warm_oracle(RouteOracle(inst, make_planner("continuous", inst)))  # the planner's kernels, outside the rounds
    walls, runs = [], []
    seeds = iter(range(5))

    def run():
        seed = next(seeds)
        problem = Problem(None, inst.name, oracle=RouteOracle(inst, make_planner("continuous", inst)))
        sol = get_solver("coalition-rr").solve(problem, seed=seed, budget=Budget(time_limit_s=60))
        walls.append(sol.build_s + sol.solve_s)
        assert sol.energy_j >= BIG_OPTIMUM_J - 0.01  # below the proven optimum would be a pricing bug
        gap = sol.energy_j / BIG_OPTIMUM_J - 1
        runs.append({"seed": seed, "energy_j": sol.energy_j, "above_opt": gap, "status": sol.status,
                     "ruin_steps": sol.info["ruin_steps"], "moves": sol.info["moves"]})
        assert sol.acceptable
        return sol

    benchmark.pedantic(run, rounds=5, iterations=1, warmup_rounds=0)
    gaps = [r["above_opt"] for r in runs]
    benchmark.extra_info.update({"walls_s": walls, "runs": runs})
    _gaps(benchmark, gaps)
