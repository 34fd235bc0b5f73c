"""Timings of the foundation: action tables, the exact MILP (build and solve), the LP bound.

Sizes: the paper's case 2 (3 robots, 4 sensors, m_max 3) and 10 robots x 20 sensors x
m_max 3 (``instances/random/r10x20_m3.json``).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from mes_bench.actions import build_action_table
from mes_bench.solving.contract import Budget
from mes_bench.instance import load_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem
from mes_bench.registry import get_solver, solver_class

#: part of the quick subset (`pytest benchmarks --benchmark-only -m quick`)
pytestmark = pytest.mark.quick

ROOT = Path(__file__).resolve().parents[1] / "instances"
CASES = {"paper-case2": ROOT / "paper" / "case2.json", "10x20": ROOT / "random" / "r10x20_m3.json"}


def _problem(path) -> Problem:
    inst = load_instance(path)
    return Problem(build_action_table(inst, make_planner("continuous", inst), use_cache=False), inst.name)


@pytest.mark.parametrize("planner", ["continuous", "turn-line"])
@pytest.mark.parametrize("case", list(CASES))
def test_action_table_build(benchmark, case, planner):
    """The whole table, every distinct segment planned (no cache). Target: 10 x 20 under 10 s."""
    inst = load_instance(CASES[case])
    pl = make_planner(planner, inst)
    rounds = 3 if (case == "10x20" and planner == "continuous") else 10
    table = benchmark.pedantic(build_action_table, args=(inst, pl), kwargs={"use_cache": False},
                               rounds=rounds, iterations=1)
    benchmark.extra_info["distinct_segments"] = table.n_segments
    assert table.energy_j.shape[0] == inst.n_robots


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("name", ["milp", "milp-full", "lp-bound", "greedy"])
def test_solver(benchmark, case, name):
    problem = _problem(CASES[case])
    solver_class(name).warmup()
    rounds = 3 if case == "10x20" and name.startswith("milp") else 10
    sol = benchmark.pedantic(lambda: get_solver(name).solve(problem, seed=0, budget=Budget(time_limit_s=120)),
                             rounds=rounds, iterations=1, warmup_rounds=1)
    benchmark.extra_info["build_s"] = sol.build_s
    benchmark.extra_info["solve_s"] = sol.solve_s
    benchmark.extra_info.update({k: v for k, v in sol.info.items() if k in ("highs_s", "mip_node_count")})
    assert sol.status in ("optimal", "done")


@pytest.mark.parametrize("case", list(CASES))
def test_milp_model_build_only(benchmark, case):
    """cvxpy model construction without solving (the 'build' half of the MILP's time)."""
    import cvxpy as cp

    from mes_bench.solvers._setpart import build_data

    problem = _problem(CASES[case])
    problem.pruned  # noqa: B018  (pruning is part of the table view, done once)

    def build():
        data = build_data(problem, prune=True)
        x = cp.Variable(len(data.cost), boolean=True)
        prob = cp.Problem(cp.Minimize(data.cost @ x), [data.a_eq @ x == 1])
        return prob.get_problem_data(cp.HIGHS)

    benchmark.pedantic(build, rounds=5, iterations=1, warmup_rounds=1)
