"""PyVRP and OR-Tools as peers: gap to ``milp``'s optimum and wall time at equal time limits.

On every ``instances/random/*.json`` (continuous planner, the action table built once per
instance and the route oracle seeded from it, as the runner does), each peer with its
default options (``cost_model="auto"``) and, for comparison, ``cost_model="line"``, at
time limits 0.1, 1 and 5 s; one round each (a solve is the measurement, not a kernel).
``extra_info`` holds the gap to ``milp``'s optimum, the cost model used and why, what
stopped the peer, and whether its plan needed repair. Each solve gets a fresh problem
over the same table, so no run profits from segments an earlier run planned.

Run: ``pytest benchmarks/test_bench_peers.py --benchmark-only`` (docs/peers.md has the
table of one run).
"""

from __future__ import annotations

import functools
from pathlib import Path

import pytest

from mes_bench.actions import build_action_table
from mes_bench.instance import load_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem
from mes_bench.registry import get_solver
from mes_bench.routes import RouteOracle
from mes_bench.solvers._peers import missing_package
from mes_bench.solving.contract import Budget

INSTANCES = sorted((Path(__file__).resolve().parents[1] / "instances" / "random").glob("*.json"))
LIMITS = (0.1, 1.0, 5.0)
RUNS = [("pyvrp", "auto"), ("pyvrp", "line"), ("ortools", "auto"), ("ortools", "line")]


@functools.lru_cache(maxsize=None)
def _base(path: Path):
    inst = load_instance(path)
    planner = make_planner("continuous", inst)
    table = build_action_table(inst, planner)
    opt = get_solver("milp").solve(Problem(table, inst.name), seed=0, budget=Budget(time_limit_s=300))
    assert opt.status == "optimal"
    return inst, planner, table, opt.energy_j


def _fresh(path: Path) -> tuple[Problem, float]:
    inst, planner, table, opt = _base(path)
    return Problem(table, inst.name, oracle=RouteOracle.from_table(inst, planner, table)), opt


@pytest.mark.parametrize("limit", LIMITS)
@pytest.mark.parametrize("name,cost_model", RUNS)
@pytest.mark.parametrize("path", INSTANCES, ids=[p.stem for p in INSTANCES])
def test_peer_gap_and_time(benchmark, path, name, cost_model, limit):
    solver = get_solver(name, cost_model=cost_model)
    if missing_package(*solver.package):
        pytest.skip(f"{name} is not installed")
    benchmark.group = f"peers, {path.stem}, {limit} s"
    solver.warmup()
    problem, opt = _fresh(path)
    sol = benchmark.pedantic(lambda: solver.solve(problem, seed=0, budget=Budget(time_limit_s=limit)),
                             rounds=1, iterations=1)
    info = sol.info
    benchmark.extra_info.update({
        "above_opt": (sol.energy_j / opt - 1) if sol.acceptable else None, "status": sol.status,
        "cost_model": info.get("cost_model"), "cost_model_why": info.get("cost_model_why"),
        "stopped_by": info.get("stopped_by"), "peer_plan_valid": info.get("peer_plan_valid"),
        "wall_s": sol.build_s + sol.solve_s})
    assert sol.build_s + sol.solve_s <= limit * 1.5 + 0.5  # the budget, with room for a loaded machine
