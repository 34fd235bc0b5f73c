"""Limits (issue 12): every default solver's wall time within 1.2 x the time limit + 0.5 s, and
memory estimates against measured peaks. Each case runs in a fresh process (cold imports
excluded: solvers warm up before the clock starts), and its JSON line goes to ``extra_info``::

    pytest benchmarks/test_bench_limits.py --benchmark-only --benchmark-json=BENCH.json

The instances are the largest the default memory limit lets each solver run on, and smaller
ones; the continuous planner prices them (the run's default). Memory is what the cell adds to
a process that has imported the stack and loaded the planner's kernels (code, measured once:
about 130 MiB), which is what the estimates of :mod:`mes_bench.bench.memory` count. Timings depend on the machine
and its load.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mes_bench.bench.config import all_solvers

TIME_LIMIT_S = 1.0
#: The issue's cases (4 x 20 with m_max 5 ran 100 s under a 1 s limit), a smaller one, and a team no
#: table could hold (50 x 200, m_max 5: the oracle solvers alone, from a cold oracle).
SIZES = {"4x12_m4": (4, 12, 4, 1), "4x20_m5": (4, 20, 5, 2), "3x11_m5": (3, 11, 5, 1), "50x200_m5": (50, 200, 5, 1)}

_CASE = r"""
import json, sys, time
from mes_bench.actions import build_action_table
from mes_bench.bench.memory import (peak_rss_bytes, reset_peak_rss, rss_bytes, skip_reason, solver_bytes,
                                    table_build_bytes, DEFAULT_MEMORY_LIMIT)
from mes_bench.solving.sizes import Sizes
from mes_bench.generate import generate_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem
from mes_bench.registry import get_solver
from mes_bench.routes import RouteOracle
from mes_bench.solving.contract import Budget

N, M, K, seed, name, limit = sys.argv[1:7]
inst = generate_instance(int(N), int(M), int(K), int(seed))
solver = get_solver(name)
type(solver).warmup()
sizes = Sizes.of(inst)
out = {"solver": name, "sizes": [sizes.n_robots, sizes.n_sensors, sizes.m_max], "time_limit_s": float(limit)}
planner = make_planner("continuous", inst)
# code, not data: the planner's compiled kernels (about 130 MiB of LLVM code) load once per process,
# like the imports, before anything is measured; a run warms them before a cell's clock too
import numpy as np
planner.batch(np.array([[0.0, 0.0, 0.0]]), np.array([[1.0, 0.5, 0.3]]))
from mes_bench.paths.dubins import warm_kernels
warm_kernels()  # the segment bounds' kernel, as the run's warm-up does
oracle = RouteOracle(inst, planner)
table = None
if solver.needs_table or solver.prefers_table:
    if skip_reason(table_build_bytes(sizes), DEFAULT_MEMORY_LIMIT, "table") is None:
        base = rss_bytes(); reset_peak_rss()
        table = build_action_table(inst, planner, use_cache=False, oracle=oracle)
        out.update(table_build_peak_bytes=peak_rss_bytes() - base, table_build_estimate_bytes=table_build_bytes(sizes))
problem = Problem(table, inst.name, oracle=oracle)
need = solver_bytes(solver, sizes, has_table=problem.has_table)
out["estimate_bytes"] = need
why = solver.skip(problem) or skip_reason(need, DEFAULT_MEMORY_LIMIT, name)
if why is None and not (solver.needs_table and not problem.has_table):
    base = rss_bytes(); reset_peak_rss()
    t0 = time.perf_counter()
    sol = solver.solve(problem, seed=0, budget=Budget(time_limit_s=float(limit)))
    out.update(wall_s=time.perf_counter() - t0, status=sol.status, solve_peak_bytes=peak_rss_bytes() - base)
else:
    out["skipped"] = why or "no table"
print(json.dumps(out))
"""


def _run(size: str, solver: str) -> dict:
    n, m, k, seed = SIZES[size]
    proc = subprocess.run([sys.executable, "-c", _CASE, str(n), str(m), str(k), str(seed), solver, str(TIME_LIMIT_S)],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("size", list(SIZES))
@pytest.mark.parametrize("solver", all_solvers())
def test_wall_time_within_the_limit_and_memory_within_the_estimate(benchmark, size, solver):
    result = benchmark.pedantic(_run, args=(size, solver), rounds=1, iterations=1)
    benchmark.extra_info.update(result)
    if "skipped" in result:
        pytest.skip(result["skipped"])
    assert result["wall_s"] <= 1.2 * TIME_LIMIT_S + 0.5, result
    assert result["solve_peak_bytes"] <= result["estimate_bytes"], result
    if "table_build_peak_bytes" in result:
        assert result["table_build_peak_bytes"] <= result["table_build_estimate_bytes"], result
