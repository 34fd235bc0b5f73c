"""Issue 23's heuristic targets as benchmarks.

* ``coalition-rr`` on the library's instances of 160-250 sensors, 10 s, seeds 0-2, each case a
  fresh process on a cold route oracle (``scripts/exact_at_scale.py``).
* ``greedy`` in oracle mode at 250 sensors, one generated instance of every family
  (:func:`mes_bench.families.family_instance`, seed 7), a fresh route oracle each round (planner
  kernels loaded first, outside the timing): the target is 1 s; ``extra_info`` holds the solve's
  seconds and the segments it planned.

The target: per instance the median over the three seeds within 1% of the best-known value
(``instances/lib/references.csv``) and every run within 2%; ``meets_target`` in each case's record
says whether its seed's run is within 2%, and the test of the median per instance reads the three.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "exact_at_scale.py"
LIMIT_S = 10.0
SEEDS = (0, 1, 2)


def _instances():
    from mes_bench.library import reference_cases

    return [path for path, _, _ in reference_cases(REPO / "instances" / "lib", min_sensors=160, max_sensors=250)]


INSTANCES = _instances()
_RESULTS: dict = {}


def _run(path, seed):
    cmd = [sys.executable, str(SCRIPT), str(path), "--solver", "coalition-rr", "--time-limit", str(LIMIT_S),
           "--seed", str(seed)]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=LIMIT_S * 3 + 300)
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-2000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.benchmark(group="heuristics on the library, 10 s")
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("path", INSTANCES, ids=lambda p: p.stem)
def test_coalition_rr_within_the_target(benchmark, path, seed):
    from mes_bench.verify import read_references

    result = benchmark.pedantic(lambda: _run(path, seed), rounds=1, iterations=1)
    ref = read_references(REPO / "instances" / "lib" / "references.csv")[path.stem]
    best = float(ref["best_known_j"])
    above = result["energy_j"] / best - 1
    _RESULTS.setdefault(path.stem, {})[seed] = above
    benchmark.extra_info.update({k: v for k, v in result.items() if k != "info"})
    benchmark.extra_info.update({"best_known_j": best, "above_best_known": above, "meets_target": above <= 0.02})
    assert result["status"] in ("converged", "time_limit", "max_iter")
    assert result["wall_s"] <= LIMIT_S + 2.0, "over the budget"
    if ref.get("status") == "proven":  # never below a proven optimum
        assert above >= -1e-9, "a plan below the proven optimum"
    if len(_RESULTS[path.stem]) == len(SEEDS):
        median = float(np.median(list(_RESULTS[path.stem].values())))
        benchmark.extra_info["median_above_best_known"] = median
        benchmark.extra_info["median_meets_target"] = median <= 0.01


GREEDY_SENSORS = 250


def _families():
    from mes_bench.families import FAMILIES

    return list(FAMILIES)


@pytest.mark.benchmark(group="greedy at 250 sensors, cold oracle")
@pytest.mark.parametrize("family", _families())
def test_greedy_at_250_sensors(benchmark, family):
    from mes_bench.families import family_instance
    from mes_bench.paths import make_planner
    from mes_bench.problem import Problem
    from mes_bench.registry import get_solver
    from mes_bench.routes import RouteOracle
    from mes_bench.solving.contract import Budget

    inst = family_instance(family, GREEDY_SENSORS, None, 7)
    make_planner("continuous", inst).warmup()
    runs = []

    def setup():
        problem = Problem(None, inst.name, oracle=RouteOracle(inst, make_planner("continuous", inst)))
        return (problem,), {}

    def run(problem):
        sol = get_solver("greedy").solve(problem, seed=0, budget=Budget(time_limit_s=30))
        runs.append({"solve_s": sol.solve_s, "planned": problem.oracle.stats()["segments_planned"],
                     "energy_j": sol.energy_j})
        return sol

    sol = benchmark.pedantic(run, setup=setup, rounds=3, iterations=1)
    # with battery budgets a construction can paint itself into a corner (``no_solution``: greedy's
    # docstring); it must still end on its own, not on the clock
    assert sol.info["actions"] == "oracle" and sol.status in ("done", "no_solution")
    assert sol.acceptable or inst.has_budgets
    benchmark.extra_info.update({"instance": inst.name, "runs": runs, "status": sol.status,
                                 "median_solve_s": float(np.median([r["solve_s"] for r in runs])),
                                 "within_1s": bool(np.median([r["solve_s"] for r in runs]) <= 1.0)})
