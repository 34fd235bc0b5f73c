"""Timings of the energy engines on the same segments, in the same run.

One rest-to-rest line of 5 m and one arc-line-arc path (quarter turns at the default
minimum radius, 0.5 m, their bound set by the default lateral-acceleration limit), both
with the default model and free time: the closed forms (:mod:`mes_bench.energy.piece`,
:mod:`mes_bench.energy.path`) against CasADi/Ipopt at its default intervals, and, for
the line, the cvxpy QP with its free-time search. ``extra_info`` records each engine's
energy and its relative difference to the closed form.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from mes_bench.energy import DEFAULT_ENERGY
from mes_bench.energy.analytic import line_energy
from mes_bench.energy.casadi_engine import solve_path_casadi
from mes_bench.energy.convex import line_qp
from mes_bench.energy.engines import solve_line
from mes_bench.energy.path import arc_speed_bound, path_profile
from mes_bench.instance import DEFAULT_MAX_LATERAL_ACCEL

#: part of the quick subset (`pytest benchmarks --benchmark-only -m quick`)
pytestmark = pytest.mark.quick

MODEL = DEFAULT_ENERGY
LINE_M = 5.0
RADIUS_M = 0.5
ARC_M = math.pi / 2 * RADIUS_M
U_ARC = float(arc_speed_bound(RADIUS_M, MODEL.v_max, DEFAULT_MAX_LATERAL_ACCEL))
PATH = ([ARC_M, LINE_M, ARC_M], [U_ARC, MODEL.v_max, U_ARC])


def _record(benchmark, prof, exact_j: float) -> None:
    benchmark.extra_info["energy_j"] = prof.energy_j
    benchmark.extra_info["duration_s"] = prof.duration_s
    benchmark.extra_info["rel_to_closed_form"] = prof.energy_j / exact_j - 1
    benchmark.extra_info.update({k: v for k, v in getattr(prof, "info", {}).items()
                                 if k in ("iterations", "intervals", "n", "solves")})


@pytest.mark.benchmark(group="energy: line 5 m, rest to rest")
def test_line_closed_form(benchmark):
    prof = benchmark(solve_line, MODEL, LINE_M)
    _record(benchmark, prof, prof.energy_j)


@pytest.mark.benchmark(group="energy: line 5 m, rest to rest")
def test_line_closed_form_vectorised_per_1000(benchmark):
    """1000 lines of 0.1..30 m in one vectorised call (how action tables use the closed form)."""
    lengths = np.linspace(0.1, 30.0, 1000)
    energy, _ = benchmark(line_energy, MODEL, lengths)
    benchmark.extra_info["segments"] = len(lengths)
    assert np.all(np.isfinite(energy))


@pytest.mark.benchmark(group="energy: line 5 m, rest to rest")
def test_line_casadi(benchmark):
    exact = solve_line(MODEL, LINE_M).energy_j
    prof = benchmark.pedantic(solve_path_casadi, args=(MODEL, [LINE_M], [MODEL.v_max]),
                              rounds=10, iterations=1, warmup_rounds=1)
    _record(benchmark, prof, exact)


@pytest.mark.benchmark(group="energy: line 5 m, rest to rest")
def test_line_qp(benchmark):
    exact = solve_line(MODEL, LINE_M).energy_j
    prof = benchmark.pedantic(line_qp, args=(MODEL, LINE_M), rounds=3, iterations=1, warmup_rounds=1)
    _record(benchmark, prof, exact)


@pytest.mark.benchmark(group="energy: arc-line-arc")
def test_path_closed_form(benchmark):
    prof = benchmark(path_profile, MODEL, *PATH)
    _record(benchmark, prof, prof.energy_j)


@pytest.mark.benchmark(group="energy: arc-line-arc")
def test_path_casadi(benchmark):
    exact = path_profile(MODEL, *PATH).energy_j
    prof = benchmark.pedantic(solve_path_casadi, args=(MODEL, *PATH), rounds=10, iterations=1, warmup_rounds=1)
    _record(benchmark, prof, exact)


_FIRST_USE = ("from mes_bench.energy import DEFAULT_ENERGY as m; from mes_bench.energy.path import path_free_time; "
              "from mes_bench.energy.piece import piece_free_time; piece_free_time(m, [1.0], 0.2, 0.1, 1.2); "
              "path_free_time(m, [[0.4, 3.0, 0.6]], [[0.7, 1.2, 0.7]])")


@pytest.mark.benchmark(group="energy: compiled kernels, first use in a new process")
@pytest.mark.parametrize("cache", ["cold", "warm"])
def test_compiled_kernels_first_use(benchmark, cache, tmp_path):
    """A new Python process pricing its first piece and path (imports included).

    ``cold``: an empty numba cache (a fresh environment), so the kernels are compiled;
    ``warm``: the cache that run left, so they are loaded. ``NUMBA_CACHE_DIR`` points at a
    temporary folder, so the repository's own cache is neither used nor disturbed.
    """
    cache_dir = tmp_path / "numba"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache_dir)}

    def run():
        subprocess.run([sys.executable, "-c", _FIRST_USE], env=env, check=True)

    def setup():
        if cache == "cold":
            shutil.rmtree(cache_dir, ignore_errors=True)

    if cache == "warm":
        run()
    benchmark.pedantic(run, setup=setup, rounds=1 if cache == "cold" else 3, iterations=1)
