"""Limits (issues 12 and 25): every default solver's wall time within 1.2 x the time limit + 0.5 s
at limits of 0.05 s, 1 s and 10 s (every other solver at 1 s), on instances with and without an
action table, and memory estimates against measured peaks. Each case runs in a fresh process and
goes through the run's own path (``prepare``, the solver's and the planner's warm-ups, then
``run_cell`` from a cold route oracle), and the time measured is the whole ``run_cell`` call: the
cell's own oracle and table views, the solve, and pricing its plan afterwards. Its JSON line goes
to ``extra_info``::

    pytest benchmarks/test_bench_limits.py --benchmark-only --benchmark-json=BENCH.json

The instances are the largest the default memory limit lets each solver run on, and smaller
ones; the continuous planner prices them (the run's default). Memory is what the cell adds to
a process that has imported the stack, built the table and loaded the planner's kernels, which is
what the estimates of :mod:`mes_bench.bench.memory` count. Timings depend on the machine and its
load.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mes_bench.bench.config import all_solvers, default_solvers

#: The issue's limits for the main panel (and ``milp-full``, whose compile cannot be interrupted);
#: every other solver at the middle one.
LIMITS_S = (0.05, 1.0, 10.0)
PANEL = [*default_solvers(), "milp-full"]
#: With a table: the issue's cases (4 x 20 with m_max 5 ran 100 s under a 1 s limit), smaller ones,
#: and 4 x 14 (m_max 5), whose full model (1.07 million columns) took 3.4 s to start at a 1 s limit;
#: without one: 50 x 200 (m_max 5) and 34 x 200 (m_max 8, pairs pool up to 16 sensors: the first pricing
#: of every pair took 3.2 s in one uninterrupted call), from a cold oracle.
SIZES = {"4x12_m4": (4, 12, 4, 1), "4x20_m5": (4, 20, 5, 2), "3x11_m5": (3, 11, 5, 1), "4x14_m5": (4, 14, 5, 1),
         "50x200_m5": (50, 200, 5, 1), "34x200_m8": (34, 200, 8, 1)}

_CASE = r"""
import json, sys, time
from pathlib import Path
from mes_bench.bench.cell import run_job, solver_for
from mes_bench.bench.config import RunConfig
from mes_bench.bench.memory import peak_rss_bytes, reset_peak_rss, rss_bytes, solver_bytes
from mes_bench.bench.runner import prepare
from mes_bench.generate import generate_instance
from mes_bench.solving.sizes import Sizes

N, M, K, seed, name, limit, cache = sys.argv[1:8]
inst = generate_instance(int(N), int(M), int(K), int(seed))
config = RunConfig(solvers=[name], planner="continuous", figures=False, time_limit_s=float(limit), cache_dir=cache)
solver = solver_for(name, config)
prep = prepare([(Path("case.json"), inst)], config, need_table=True, solvers=[solver])[0]
problem = prep.problem
sizes = Sizes.of(inst)
out = {"solver": name, "sizes": [sizes.n_robots, sizes.n_sensors, sizes.m_max], "time_limit_s": float(limit),
       "table": problem.table_built}
# the run's warm-ups (the solver's, the planner's kernels) happen before a cell's clock, once per process:
# a first cell on a tiny instance pays them here
tiny = generate_instance(2, 3, 2, 1)
run_job(prepare([(Path("tiny.json"), tiny)], config, need_table=True, solvers=[solver])[0], name, 0, config)
out["estimate_bytes"] = solver_bytes(solver, sizes, has_table=problem.has_table, time_limit_s=float(limit))
base = rss_bytes(); reset_peak_rss()
t0 = time.perf_counter()
row = run_job(prep, name, 0, config)
out.update(wall_s=time.perf_counter() - t0, row_wall_s=row["wall_s"], status=row["status"],
           peak_bytes=peak_rss_bytes() - base)
if row["status"] == "skipped":
    out["skipped"] = json.loads(row["info"]).get("reason", "skipped")
print(json.dumps(out))
"""


def _cases():
    for solver in all_solvers():
        for limit in (LIMITS_S if solver in PANEL else (1.0,)):
            for size in SIZES:
                yield pytest.param(size, solver, limit, id=f"{solver}-{size}-{limit:g}s")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """One table cache for the module's cases (a table is built once, then read as a run reads it)."""
    return str(tmp_path_factory.mktemp("tables"))


def _run(size: str, solver: str, limit: float, cache: str) -> dict:
    n, m, k, seed = SIZES[size]
    proc = subprocess.run([sys.executable, "-c", _CASE, str(n), str(m), str(k), str(seed), solver, str(limit), cache],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("size, solver, limit", list(_cases()))
def test_wall_time_within_the_limit_and_memory_within_the_estimate(benchmark, cache, size, solver, limit):
    result = benchmark.pedantic(_run, args=(size, solver, limit, cache), rounds=1, iterations=1)
    benchmark.extra_info.update(result)
    if "skipped" in result:
        pytest.skip(result["skipped"])
    assert result["wall_s"] <= 1.2 * limit + 0.5, result
    assert result["peak_bytes"] <= result["estimate_bytes"], result
